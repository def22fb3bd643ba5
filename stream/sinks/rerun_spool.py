"""Entry point of the Rerun logging child: the pipe is read into memory while Rerun imports.

Importing ``rerun`` (and pyarrow with it) takes the child 0.5-0.8 s of CPU, more at its lower
priority on a busy machine (:data:`stream.sinks.rerun_start.CHILD_NICE`).  Meanwhile the sink
goes on writing frames: the pipe (1 MiB, about six 640x480 frames) and the sink's queue (16
frames) were full after about 0.7 s at 30 fps, and then the pipeline itself waited on them.
On the README's sample (40 frames at 30 fps, played in real time, both sinks) that stall cost
2-12 frames, dropped live-style, in 4 of 6 runs.  So, before anything heavy is imported, a
thread starts reading the pipe into memory (up to :data:`SPOOL_BYTES`, then it waits, which
is the back-pressure the pipe gave before), and the logger reads its messages from there.
End of input is still the stop signal: the spool reports it once everything before it has
been read.

The spool starts before anything heavy is imported, ``numpy`` included: ``python -m`` imports the
``stream.sinks`` package first, which therefore imports only light modules at run time.  Before, it
imported numpy (through ``stream.stage``), and the spool started 0.1-0.5 s after the spawn at the
child's lower priority; meanwhile the pipe and the sink's queue filled and the pipeline loop
waited on the Rerun sink for 130-630 ms once a run (realtime at 52 fps, load ~4).
"""

from __future__ import annotations

import collections
import os
import signal
import sys
import threading
from typing import BinaryIO

#: Most bytes held in memory ahead of the logger (about 1,600 frames at 640x480).
SPOOL_BYTES = 256 << 20
#: Largest single read from the pipe: the pipe's whole size as the sink sets it
#: (:data:`stream.sinks.rerun_start.PIPE_BYTES`), so one pass of the thread drains a full pipe.  While
#: Rerun imports, the thread may get the interpreter lock only once per switch interval (5 ms): at
#: 64 KiB a read that is at most ~13 MB/s, against ~9 MB/s of 640x480 frames at 52 fps.
READ_BYTES = 1 << 20


class Spool:
    """A reader of ``source``'s file descriptor that keeps reading into memory in a thread.

    Offers ``readinto`` (what :func:`stream.sinks.rerun_sink.read_message` uses); returns 0 at
    the end of the input, or when reading it failed.
    """

    def __init__(self, source: BinaryIO, *, limit: int = SPOOL_BYTES) -> None:
        if limit < 1:
            raise ValueError(f"limit must be >= 1 byte, got {limit!r}")
        self._fd = source.fileno()
        self._limit = limit
        self._chunks: collections.deque[memoryview] = collections.deque()
        self._held = 0
        self._ended = False
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._fill, name="oralstream-rerun-spool", daemon=True)
        self._thread.start()

    @property
    def held(self) -> int:
        """Bytes read from the pipe and not yet handed on."""
        with self._changed:
            return self._held

    def _fill(self) -> None:
        while True:
            with self._changed:
                while self._held >= self._limit:
                    self._changed.wait()
            try:
                data = os.read(self._fd, READ_BYTES)
            except OSError:
                data = b""  # a broken input ends it, as the end of input does
            with self._changed:
                if not data:
                    self._ended = True
                else:
                    self._chunks.append(memoryview(data))
                    self._held += len(data)
                self._changed.notify_all()
            if not data:
                return

    def readinto(self, view: memoryview) -> int:
        """Copy up to ``len(view)`` bytes into ``view``, waiting for some; 0 at the end."""
        with self._changed:
            while not self._chunks and not self._ended:
                self._changed.wait()
            if not self._chunks:
                return 0
            chunk = self._chunks[0]
            count = min(len(view), len(chunk))
            view[:count] = chunk[:count]
            if count == len(chunk):
                self._chunks.popleft()
            else:
                self._chunks[0] = chunk[count:]
            self._held -= count
            self._changed.notify_all()
            return count


def main(argv: list[str]) -> int:
    """Ignore the stop signals, keep stdout for the replies, spool stdin, lower the priority, import and serve.

    ``argv``: empty, or the nice value to run at once the spool thread reads the pipe
    (:data:`stream.sinks.rerun_start.CHILD_NICE` below the pipeline).  The spool thread keeps the
    priority the child started at, so the pipe is read while Rerun imports however busy the machine
    is; this thread, and the threads it starts (Rerun's), run at ``nice``.
    """
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(signum, signal.SIG_IGN)
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    spool = Spool(sys.stdin.buffer)
    if argv:
        lower_priority(int(argv[0]))
    # Imported now, while the spool reads: this is the slow part.
    from stream.sinks.rerun_child import serve

    return serve(spool, replies)  # type: ignore[arg-type]


def lower_priority(nice: int) -> None:
    """Run the calling thread, and the threads it starts from now on, at ``nice`` (never higher than now).

    Linux keeps a nice value per thread: ``setpriority(PRIO_PROCESS, 0)`` sets the calling thread's,
    and a new thread inherits its creator's.  Refused (a sandbox): the child runs as it is.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, 0, max(nice, os.getpriority(os.PRIO_PROCESS, 0)))
    except OSError:
        pass


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
