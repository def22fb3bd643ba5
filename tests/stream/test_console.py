"""Terminal output: a rewritten progress line on a TTY, sparse plain lines in a pipe, and the summary."""

from __future__ import annotations

import io

from stream.console import Console, format_summary
from stream.sinks.writer import WriterStats
from stream.stats import RunStats


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def stats_after(frames: int) -> RunStats:
    stats = RunStats()
    for k in range(frames):
        stats.add_frame(start_ns=k * 1_000_000, end_ns=(k + 1) * 1_000_000, latency_ns=2_000_000,
                        timings_ns={"sfs": 1_000_000})
    return stats


def test_pipe_gets_the_first_frame_then_rate_limited_lines() -> None:
    out = io.StringIO()
    console = Console(out)
    for frames in range(1, 50):
        console.progress(stats_after(frames))
    lines = out.getvalue().splitlines()
    # 49 updates within far less than the pipe interval: only the first one is printed.
    assert len(lines) == 1 and lines[0].startswith("oralstream: 1 frames")
    assert "\r" not in out.getvalue()


def test_terminal_line_is_rewritten_and_warnings_start_on_a_clean_line() -> None:
    out = Terminal()
    console = Console(out)
    console.progress(stats_after(1))
    console.warn("camera stalled")
    console.end_line()
    text = out.getvalue()
    assert text.startswith("\r\x1b[K") and "\r\x1b[Koralstream: warning: camera stalled\n" in text


def test_quiet_prints_warnings_only() -> None:
    out = io.StringIO()
    console = Console(out, quiet=True)
    console.progress(stats_after(3))
    console.warn("w")
    console.summary(stats_after(3).to_json_dict(), stop_reason="end", source="clip.avi", outputs=[])
    assert out.getvalue() == "oralstream: warning: w\n"


def test_summary_states_the_figures() -> None:
    report = stats_after(10).to_json_dict()
    text = format_summary(report, stop_reason="SIGINT", source="clip.avi", outputs=["run.mcap"])
    assert "10 frames from clip.avi (SIGINT)" in text
    assert "1000.0 fps, 0 dropped" in text  # 10 frames in 10 ms
    assert "p50 2.0 ms" in text and "stage sfs" in text and "run.mcap" in text
    assert len(text.splitlines()) <= 24  # one screen


def test_summary_gives_each_sink_the_counts_of_the_report() -> None:
    stats = stats_after(10)
    stats.add_sink("mcap", WriterStats(written=10))
    stats.add_sink("rerun", WriterStats(written=4, dropped_overflow=1, errors=5, failure="write failed at frame 5"))
    report = stats.to_json_dict()
    text = format_summary(report, stop_reason="end", source="clip.avi", outputs=["run.mcap"],
                          failed={"run.rrd": "write failed at frame 5; at least 6 of 10 frames lost"})
    lines = text.splitlines()
    for name, sink in report["sinks"].items():
        (line,) = [line for line in lines if line.startswith(f"  sink  {name} ")]
        counts = f"{sink['written']} of {sink['given']} written, {sink['dropped']} dropped, {sink['errors']} errors"
        assert counts in line
        assert line.endswith(", failed") == (sink["failure"] is not None)
    assert "  FAILED      run.rrd: write failed at frame 5; at least 6 of 10 frames lost" in lines


class GonePipe(io.StringIO):
    """A stream whose reader went away: every flush fails as a closed pipe does."""

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


class FullDisk(io.StringIO):
    def flush(self) -> None:
        raise OSError(28, "No space left on device")


def test_a_reader_that_went_away_silences_the_console_without_an_error() -> None:
    console = Console(GonePipe())
    console.warn("first")
    assert console.lost
    console.progress(stats_after(3))
    console.info("later")
    console.summary(stats_after(3).to_json_dict(), stop_reason="end", source="clip.avi", outputs=["run.mcap"])
    assert console.lost


def test_a_full_disk_under_the_log_silences_it_too() -> None:
    console = Console(FullDisk())
    console.warn("x")
    console.progress(stats_after(1))
    assert console.lost
