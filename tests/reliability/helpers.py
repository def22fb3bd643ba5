"""Helpers of the fault-injection suite: run ``oralstream`` as a real process, read what it left behind.

The command runs as ``python -m stream`` with the repository on ``PYTHONPATH`` (the project
is not installed in the dev venv).  :class:`Child` gives the child's stderr a pseudo-terminal,
so the progress line is refreshed four times a second and a test always knows how many
frames were processed when it sends a signal.
"""

from __future__ import annotations

import json
import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path

import rerun_cli
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from stream.frame import Frame
from stream.mcap_schema import TOPIC_NAV
from stream.mcap_tools import inspect_mcap

REPO = Path(__file__).resolve().parents[2]
#: What every error of the command starts with (``stream.cli``).
ERROR_PREFIX = "oralstream: error: "
#: Generous limit on any one command of this suite: a bad input must fail in seconds, so a
#: run that reaches it is hung, not slow.
HANG_S = 60.0

#: libpng writes "libpng error: ..." to stderr before OpenCV returns the failed decode.
LIBPNG_LOG = re.compile(r"libpng (error|warning): ")
#: FFmpeg's own log lines, "[mov,mp4,m4a @ 0x55e9...] moov atom not found".
FFMPEG_LOG = re.compile(r"\[[\w,]+ @ 0x[0-9a-f]+\] ")
_PROGRESS = re.compile(r"oralstream: (\d+) frames +[\d.]+ fps")
_RERUN = Path(rerun_cli.__file__).parent / "rerun"


def command(*args: str) -> list[str]:
    """The argv of ``oralstream ARGS`` run from the repository."""
    return [sys.executable, "-m", "stream", *args]


def child_env() -> dict[str, str]:
    """The environment of a child ``oralstream``: the repository importable, no display."""
    env = {key: value for key, value in os.environ.items() if key not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(REPO)
    return env


def run_cli(*args: str, timeout: float = HANG_S, preexec_fn: Callable[[], None] | None = None,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``oralstream ARGS`` to the end (``env`` added to :func:`child_env`); stdout and stderr captured as text."""
    return subprocess.run(command(*args), cwd=REPO, env=child_env() | (env or {}), capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL, preexec_fn=preexec_fn)


def assert_one_error_line(stderr: str, *quoted: str, ignore: re.Pattern[str] = LIBPNG_LOG) -> str:
    """Check ``stderr`` is one ``oralstream: error:`` line without a traceback, quoting each of ``quoted``.

    Lines matching ``ignore`` (by default libpng's own complaint about a damaged PNG, which
    it prints to stderr itself) do not count.
    """
    lines = [line for line in stderr.splitlines() if line.strip() and not ignore.match(line)]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, f"expected one error line, got {len(lines)}:\n{stderr}"
    line = lines[0]
    assert line.startswith(ERROR_PREFIX), line
    for text in quoted:
        assert text in line, f"{text!r} not in {line!r}"
    return line


class Child:
    """``oralstream ARGS`` running in the background, its stderr on a pseudo-terminal.

    Parameters
    ----------
    args : sequence of str
        Arguments of ``oralstream``.
    """

    def __init__(self, args: Sequence[str]) -> None:
        master, replica = pty.openpty()
        self._master = master
        self._text: list[str] = []
        self._changed = threading.Condition()
        self.process = subprocess.Popen(command(*args), cwd=REPO, env=child_env(), stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, stderr=replica, start_new_session=True)
        os.close(replica)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self._master, 4096)
            except OSError:  # EIO: the child closed its side of the terminal
                break
            if not data:
                break
            with self._changed:
                self._text.append(data.decode("utf-8", "replace"))
                self._changed.notify_all()
        os.close(self._master)

    @property
    def stderr(self) -> str:
        """Everything the child wrote to stderr so far (terminal control codes included)."""
        with self._changed:
            return "".join(self._text)

    @property
    def frames(self) -> int:
        """Frames processed according to the child's latest progress line (0 before the first)."""
        counts = _PROGRESS.findall(self.stderr)
        return int(counts[-1]) if counts else 0

    def wait_for_frames(self, count: int, timeout: float = HANG_S) -> int:
        """Wait until the child has reported ``count`` processed frames; returns the latest count."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while self.frames < count:
                assert self.process.poll() is None, f"oralstream ended early:\n{''.join(self._text)}"
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"no {count} frames within {timeout:g} s:\n{''.join(self._text)}"
                self._changed.wait(min(remaining, 0.1))
        return self.frames

    def signal(self, signum: int) -> float:
        """Send ``signum`` to the child; returns ``time.monotonic()`` at the send."""
        self.process.send_signal(signum)
        return time.monotonic()

    def wait(self, timeout: float) -> int:
        """Wait for the exit, at most ``timeout`` s (killing the child on a timeout); returns the status."""
        try:
            status = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"oralstream did not exit within {timeout:g} s:\n{self.stderr}") from None
        self._reader.join(5.0)
        return status

    def kill(self) -> None:
        """SIGKILL the child (if still running) and reap it."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
        self.process.wait()


def topic_counts(path: Path) -> dict[str, int]:
    """Messages per topic of an MCAP file, read front to back (works on a cut file)."""
    return {topic.topic: topic.message_count for topic in inspect_mcap(path).topics}


def nav_commands(path: Path) -> list[dict]:
    """The ``/nav/command`` payloads of a finalized MCAP file, in log-time order."""
    with path.open("rb") as file:
        reader = make_reader(file)
        return [json.loads(message.data) for _, _, message in reader.iter_messages(topics=[TOPIC_NAV])]


def rrd_rows(path: Path, entity: str) -> int:
    """Rows logged to ``entity`` in an .rrd file, as Rerun's own ``rerun rrd print`` reads it.

    Unlike :class:`rerun.chunk.RrdReader`, ``rerun rrd print`` reads a file cut by a crash
    or a full disk up to the cut, which is how the viewer loads it.
    """
    result = subprocess.run([str(_RERUN), "rrd", "print", str(path)], capture_output=True, text=True,
                            timeout=HANG_S)
    pattern = re.compile(rf"with (\d+) rows? \([^)]*\) - {re.escape(entity)} - ")
    return sum(int(rows) for rows in pattern.findall(result.stdout))


def rrd_frames(path: Path) -> dict[str, set[int]]:
    """``{entity path: frame indices}`` of the temporal data in a complete .rrd file."""
    logged: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        if not chunk.is_static and "frame" in chunk.timeline_names:
            logged[chunk.entity_path].update(chunk.to_record_batch().column("frame").to_pylist())
    return logged


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    try:
        entries = list(fd_dir.iterdir())
    except FileNotFoundError:
        return inodes
    for entry in entries:
        try:
            target = os.readlink(entry)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    return inodes


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it."""
    found, queue = [], [pid]
    while queue:
        current = queue.pop()
        found.append(current)
        try:
            children = Path(f"/proc/{current}/task/{current}/children").read_text().split()
        except FileNotFoundError:
            continue
        queue.extend(int(child) for child in children)
    return found


def _address(hex_address: str) -> str:
    host, port = hex_address.split(":")
    if len(host) == 8:
        octets = bytes.fromhex(host)[::-1]
        ip = ".".join(str(b) for b in octets)
    else:
        words = [bytes.fromhex(host[i:i + 8])[::-1].hex() for i in range(0, 32, 8)]
        joined = "".join(words)
        ip = ":".join(joined[i:i + 4] for i in range(0, 32, 4))
    return f"{ip}:{int(port, 16)}"


def listening_sockets(pid: int) -> set[str]:
    """``"address:port"`` of every TCP socket listening, or UDP socket bound, in ``pid`` or its children.

    Read from ``/proc/net/{tcp,tcp6,udp,udp6}`` matched to the sockets among the processes'
    open file descriptors.
    """
    inodes: set[str] = set()
    for process in _descendants(pid):
        inodes |= _socket_inodes(process)
    found = set()
    for table, listening in (("tcp", "0A"), ("tcp6", "0A"), ("udp", None), ("udp6", None)):
        try:
            rows = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for row in rows:
            fields = row.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if inode in inodes and (listening is None or state == listening):
                found.add(_address(local))
    return found


class RecordingSink:
    """A sink that keeps every frame it is handed, in order (the Sink protocol, no output)."""

    name = "record"

    def __init__(self) -> None:
        self.frames: list[Frame] = []

    def write(self, frame: Frame) -> None:
        self.frames.append(frame)

    def close(self) -> None:
        pass
