"""A writer thread behind a bounded queue: keeps encoding and I/O off the pipeline loop.

A sink's ``write`` hands the frame to :meth:`BackgroundWriter.submit`.  When the queue
is full (the disk or the encoder is slower than the stream) the policy depends on the
source:

- a file or a replay (the default) **waits** for room: the loop slows to the sink's
  pace and no frame is ever lost (backpressure);
- a live camera (``drop_when_full=True``) must not be held: the frame is dropped,
  counted, reported once at once and again, with the count, at close.
The thread calls the sink's ``handle`` once per frame and ``finish`` once at the end,
so all state of the underlying writer is touched by that one thread only.

Two kinds of error, both reported through ``log``, neither raised into the pipeline:

- *fatal* (e.g. ``OSError`` from a full disk): reported once; the thread calls
  ``finish`` to finalize what it can and then refuses every further frame;
- *transient* (a frame the target cannot take): the first is reported, all are
  counted, the next frame is tried normally.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from stream.frame import Frame

#: Seconds ``close`` waits, by default, for the thread to drain and finalize before giving up on it.
CLOSE_TIMEOUT_S = 30.0
#: How often a waiting ``submit`` checks that the writer thread is still alive.
_WAIT_POLL_S = 0.5
#: Niceness added to each writer thread (Linux schedules threads one by one): with two
#: cores shared by SFS, two writer threads and Rerun's own, the frame being computed
#: gets the CPU first, so a writer's burst does not become capture-to-command latency.
WRITER_NICENESS = 5


@dataclass(frozen=True, slots=True)
class WriterStats:
    """What happened to the frames a sink was given.

    Attributes
    ----------
    written : int
        Frames handed to the output completely (for a file written in chunks, those in
        the chunk open at a fatal error are lost with it).
    dropped_overflow : int
        Frames dropped because the queue was full.
    errors : int
        Frames lost to an error: transient failures, the frame a fatal error hit, and
        every frame refused after it.
    failure : str or None
        Why the output stopped for good (a fatal write or finalize error, a crashed
        thread, a close that gave up waiting), e.g. ``"write failed at frame 20: [Errno
        28] No space left on device"``; None while the output is whole.
    """

    written: int = 0
    dropped_overflow: int = 0
    errors: int = 0
    failure: str | None = None


def latency_ms(frame: Frame, arrival_ns: int) -> float | None:
    """Capture-to-sink latency of ``frame`` in ms; None when the source set no ``capture_ns``."""
    if frame.capture_ns <= 0:
        return None
    return (arrival_ns - frame.capture_ns) / 1e6


class BackgroundWriter:
    """Run ``handle(frame, arrival_ns)`` for each submitted frame on one writer thread.

    Parameters
    ----------
    name : str
        Used in every message, e.g. ``"mcap run.mcap"``.
    handle : callable (Frame, int) -> None
        Writes one frame; ``arrival_ns`` is ``time.monotonic_ns()`` at ``submit``.
    finish : callable () -> None
        Flushes and finalizes the output; called once, on the thread, after the last frame.
    log : callable (str) -> None
        Where reports go.
    fatal : tuple of exception types
        Errors after which the output is lost for good.
    transient : tuple of exception types
        Errors that lose one frame only.
    queue_size : int
        Frames that may wait for the thread.
    drop_when_full : bool
        Drop (and count) a frame that finds the queue full, rather than wait for room:
        for live sources only (see the module docstring).
    close_timeout_s : float
        How long ``close`` waits for the thread to drain and finalize before giving up on it.
    """

    def __init__(self, name: str, handle: Callable[[Frame, int], None], *, finish: Callable[[], None],
                 log: Callable[[str], None], fatal: tuple[type[Exception], ...] = (OSError,),
                 transient: tuple[type[Exception], ...] = (), queue_size: int = 32,
                 drop_when_full: bool = False, close_timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ValueError(f"queue_size must be an integer >= 1, got {queue_size!r}")
        if not close_timeout_s > 0:
            raise ValueError(f"close_timeout_s must be > 0 seconds, got {close_timeout_s!r}")
        self.name = name
        self._handle = handle
        self._finish = finish
        self._log = log
        self._fatal = fatal
        self._transient = transient
        self._drop_when_full = drop_when_full
        self._close_timeout_s = close_timeout_s
        self._queue: queue.Queue[tuple[Frame, int] | None] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._written = 0
        self._dropped = 0
        self._errors = 0
        self._failure: str | None = None
        self._closed = False
        self._reported_transient = False
        self._thread = threading.Thread(target=self._run, name=f"oralstream-{name}", daemon=True)
        self._thread.start()

    @property
    def accepting(self) -> bool:
        """False once closed or after a fatal error."""
        return not (self._closed or self._failure is not None)

    @property
    def running(self) -> bool:
        """True while the writer thread is alive (after ``close``: it is stuck and was given up on)."""
        return self._thread.is_alive()

    def stats(self) -> WriterStats:
        """Counts so far (safe to call from any thread)."""
        with self._lock:
            return WriterStats(written=self._written, dropped_overflow=self._dropped, errors=self._errors,
                               failure=self._failure)

    def _fail(self, failure: str) -> bool:
        """Record why the output stopped for good; the first reason is the one reported (returns True for it)."""
        with self._lock:
            first = self._failure is None
            self._failure = self._failure or failure
        return first

    def fail(self, failure: str) -> None:
        """Stop the output for good from outside the thread, e.g. when the process it writes to ended.

        Reported once, as a fatal write error is; frames after it count as errors.
        """
        if self._fail(failure):
            self._log(f"{self.name}: {failure}; this output stops, the other sinks go on")

    def lost_downstream(self, index: int, reason: str) -> None:
        """Count frame ``index``, which ``handle`` passed on, as lost further down (in another process).

        It moves from written to errors; the first such loss is reported as a transient error is.
        """
        with self._lock:
            self._written -= 1
            self._errors += 1
            report, self._reported_transient = not self._reported_transient, True
        if report:
            self._log(f"{self.name}: frame {index} could not be logged: {reason} (later failures are only counted)")

    def submit(self, frame: Frame) -> None:
        """Queue ``frame`` for the thread; never raises for a full queue.

        With a full queue it waits for room, or drops the frame with ``drop_when_full``.
        """
        arrival_ns = time.monotonic_ns()
        if not self.accepting:
            with self._lock:
                self._errors += 1
            return
        if not self._drop_when_full:
            self._wait_and_put((frame, arrival_ns))
            return
        try:
            self._queue.put_nowait((frame, arrival_ns))
        except queue.Full:
            with self._lock:
                self._dropped += 1
                first = self._dropped == 1
            if first:
                self._log(f"{self.name}: writer queue full ({self._queue.maxsize} frames): dropping frames; the "
                          f"output is slower than the stream (the count is reported at close)")

    def _wait_and_put(self, item: tuple[Frame, int]) -> None:
        """Put ``item`` once there is room; a thread that died meanwhile loses it as an error."""
        while self._thread.is_alive():
            try:
                self._queue.put(item, timeout=_WAIT_POLL_S)
                return
            except queue.Full:
                continue
        with self._lock:
            self._errors += 1

    def close(self) -> WriterStats:
        """Let the thread write what is queued, finalize the output and stop; idempotent."""
        if self._closed:
            return self.stats()
        self._closed = True
        deadline = time.monotonic() + self._close_timeout_s
        stuck = False
        if self._thread.is_alive():
            try:
                self._queue.put(None, timeout=self._close_timeout_s)
            except queue.Full:
                stuck = True
            else:
                self._thread.join(timeout=max(0.0, deadline - time.monotonic()))
                stuck = self._thread.is_alive()
        if stuck:
            self._fail(f"still writing after {self._close_timeout_s:g} s, given up")
            self._log(f"{self.name}: still writing after {self._close_timeout_s:g} s; giving up on it (the output "
                      f"may lack its index; chunks already on disk stay readable)")
        stats = self.stats()
        if stats.dropped_overflow or stats.errors:
            self._log(f"{self.name}: {stats.written} frames written, {stats.dropped_overflow} dropped (queue full), "
                      f"{stats.errors} lost to errors")
        return stats

    def _run(self) -> None:
        _lower_priority()
        try:
            self._consume()
        except BaseException:
            # A bug, not an I/O problem: stop taking frames so nothing piles up behind a
            # dead thread, say so, and let the traceback reach stderr.
            self._fail("writer thread crashed")
            self._log(f"{self.name}: writer thread crashed (traceback on stderr); this output stops, the other "
                      f"sinks go on")
            raise

    def _consume(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self._failure is not None:
                with self._lock:
                    self._errors += 1
                continue
            self._write_one(*item)
        if self._failure is None:
            try:
                self._finish()
            except self._fatal as exc:
                self._fail(f"finalizing failed: {exc}")
                self._log(f"{self.name}: finalizing failed: {exc}; frames already on disk stay readable")

    def _write_one(self, frame: Frame, arrival_ns: int) -> None:
        try:
            self._handle(frame, arrival_ns)
        except self._fatal as exc:
            first = self._fail(f"write failed at frame {frame.index}: {exc}")
            with self._lock:
                self._errors += 1
            if not first:
                return  # the output already stopped for a reason reported through fail()
            self._log(f"{self.name}: write failed at frame {frame.index}: {exc}; this output stops, the other sinks "
                      f"go on; what reached the disk before stays readable; {self._finalize_after_failure()}")
        except self._transient as exc:
            with self._lock:
                self._errors += 1
                report, self._reported_transient = not self._reported_transient, True
            if report:
                self._log(f"{self.name}: frame {frame.index} could not be logged: {exc} (later failures are only "
                          f"counted)")
        else:
            with self._lock:
                self._written += 1

    def _finalize_after_failure(self) -> str:
        try:
            self._finish()
        except self._fatal as exc:
            return f"finalizing failed too ({exc})"
        return "the output was finalized"


def _lower_priority() -> None:
    """Make the calling thread :data:`WRITER_NICENESS` nicer; a no-op where threads cannot be reniced."""
    if not hasattr(os, "setpriority"):
        return
    thread_id = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, thread_id, min(19, os.getpriority(os.PRIO_PROCESS, thread_id)
                                                       + WRITER_NICENESS))
    except OSError:
        # A sandbox may refuse even lowering a priority; the writer then runs as it is.
        return
