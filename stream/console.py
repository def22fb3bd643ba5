"""What a run prints on the terminal: warnings, a progress line and a summary.

Everything goes to one text stream (stderr in the CLI).  On a terminal the progress is
one line rewritten in place a few times a second; otherwise (a log file, a pipe) a
plain line is printed for the first frame and then every :data:`PIPE_INTERVAL_S`
seconds, so logs stay readable.

A stream that can no longer be written (its reader went away: ``oralstream ... 2>&1 | head -1``,
a closed ``tee``; a log file on a full disk) ends the printing, never the run: the console goes
silent (its file descriptor is pointed at ``/dev/null``, so nothing else in the process fails on
it either) and the run goes on to finish its files and keep steering the robot.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from typing import Any, TextIO

from stream.stats import RunStats

#: Seconds between progress updates on a terminal and in a pipe or file.
TTY_INTERVAL_S = 0.25
PIPE_INTERVAL_S = 5.0

_CLEAR_LINE = "\r\x1b[K"


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f} ms"


def format_summary(stats: dict[str, Any], *, stop_reason: str, source: str, outputs: Sequence[str],
                   failed: Mapping[str, str] | None = None) -> str:
    """The end-of-run summary, a few lines.

    Parameters
    ----------
    stats : dict
        The ``--stats-json`` report (:meth:`stream.stats.RunStats.to_json_dict`); each of its
        ``"sinks"`` gets a line with the same counts.
    stop_reason : str
        Why the run stopped (:attr:`stream.pipeline.RunResult.stop_reason`).
    source : str
        The ``--source`` given.
    outputs : sequence of str
        Files written, in the order to list them.
    failed : mapping of str to str, or None
        Outputs that were lost -> what happened to them, one ``FAILED`` line each.
    """
    why = {"end": "end of stream", "max_frames": "--max-frames reached"}.get(stop_reason, stop_reason)
    latency = stats["latency_ms"]
    lines = [
        f"oralstream: {stats['frames']} frames from {source} ({why})",
        f"  throughput  {stats['fps']:.1f} fps, {stats['dropped']} dropped",
        f"  latency     p50 {_ms(latency['p50'])}  p95 {_ms(latency['p95'])}  p99 {_ms(latency['p99'])}  "
        f"max {_ms(latency['max'])}",
    ]
    for name, stage in stats["stages_ms"].items():
        lines.append(f"  stage {name:<5} p50 {_ms(stage['p50'])}  p95 {_ms(stage['p95'])}  max {_ms(stage['max'])}")
    for name, sink in stats["sinks"].items():
        # The reason of a failure is on its FAILED line, under the output's own name.
        state = "" if sink["failure"] is None else ", failed"
        lines.append(f"  sink  {name:<5} {sink['written']} of {sink['given']} written, {sink['dropped']} dropped, "
                     f"{sink['errors']} errors{state}")
    if outputs:
        lines.append(f"  wrote       {', '.join(outputs)}")
    for output, what in (failed or {}).items():
        lines.append(f"  FAILED      {output}: {what}")
    return "\n".join(lines)


class Console:
    """Warnings, progress and the summary on one stream.

    Parameters
    ----------
    stream : text stream
        Where to write (the CLI passes ``sys.stderr``).
    quiet : bool
        No progress and no summary; warnings still show.
    """

    def __init__(self, stream: TextIO, *, quiet: bool = False) -> None:
        self._stream = stream
        #: Set once a write found the stream's reader gone; nothing is written after that.
        self.lost = False
        self._quiet = quiet
        self._tty = stream.isatty()
        self._interval_s = TTY_INTERVAL_S if self._tty else PIPE_INTERVAL_S
        self._last_update = -float("inf")
        self._line_shown = False

    def end_line(self) -> None:
        """Finish the progress line on a terminal, so the next output starts on its own line."""
        if self._line_shown:
            self._write("\n")
            self._line_shown = False

    def warn(self, message: str) -> None:
        """Print one warning line (above the progress line on a terminal)."""
        if self._line_shown:
            self._write(_CLEAR_LINE)
            self._line_shown = False
        self._write(f"oralstream: warning: {message}\n")

    def info(self, message: str) -> None:
        """Print one notice line, e.g. where the data goes (above the progress line); nothing when quiet."""
        if self._quiet:
            return
        if self._line_shown:
            self._write(_CLEAR_LINE)
            self._line_shown = False
        self._write(f"oralstream: {message}\n")

    def progress(self, stats: RunStats) -> None:
        """Show frames, rate and drops, at most every ``interval`` seconds (and for the first frame)."""
        now = time.monotonic()
        if self._quiet or (stats.frames > 1 and now - self._last_update < self._interval_s):
            return
        self._show(f"oralstream: {stats.frames} frames  {stats.fps:5.1f} fps  {stats.dropped} dropped", now)

    def status(self, line: str, *, force: bool = False) -> None:
        """Show a progress ``line`` of another kind (``oralstream batch``), throttled like :meth:`progress`.

        ``force`` shows it now (a first or a final state).
        """
        now = time.monotonic()
        if self._quiet or (not force and now - self._last_update < self._interval_s):
            return
        self._show(line, now)

    def _show(self, line: str, now: float) -> None:
        self._last_update = now
        if self._tty:
            self._write(f"{_CLEAR_LINE}{line}")
            self._line_shown = True
        else:
            self._write(f"{line}\n")

    def summary(self, stats: dict[str, Any], *, stop_reason: str, source: str, outputs: Sequence[str],
                failed: Mapping[str, str] | None = None) -> None:
        """End the progress line and print :func:`format_summary` (unless quiet)."""
        self.end_line()
        if not self._quiet:
            self._write(format_summary(stats, stop_reason=stop_reason, source=source, outputs=outputs,
                                       failed=failed) + "\n")

    def _write(self, text: str) -> None:
        """Write and flush ``text``; a reader that went away silences the console (module docstring)."""
        if self.lost:
            return
        try:
            self._stream.write(text)
            self._stream.flush()
        except OSError:
            # A closed pipe (EPIPE), a full disk under a log file (ENOSPC), an I/O error: there is
            # nowhere left to say anything, and the run's files and the robot's commands matter more
            # than its log.  As a C program's stderr, the console just stops.
            self.lost = True
            self._silence()

    def _silence(self) -> None:
        """Point the stream's descriptor at /dev/null, so its buffered text and later writes go nowhere."""
        try:
            fd = self._stream.fileno()
        except (OSError, ValueError, AttributeError):
            return  # not a file (a StringIO): nothing else writes to it
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
