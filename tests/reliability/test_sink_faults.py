"""A full disk or a failing write in a sink: one clear report, the other sink goes on, what was written stays readable.

Three ways to fail a write, all real: ``/dev/full`` (every write is ``ENOSPC``), a file
size limit on the process (``RLIMIT_FSIZE``; writes past it fail with ``EFBIG``), and a
file object that starts failing after a given number of bytes.
"""

from __future__ import annotations

import errno
import resource
import signal
from pathlib import Path

import numpy as np
import pytest

from stream.cli import EXIT_ERROR, main
from stream.config import AppConfig, PipelineConfig, SinkConfig
from stream.frame import Frame
from stream.mcap_schema import (
    TOPIC_CAMERA_CALIBRATION,
    TOPIC_DEPTH,
    TOPIC_DEPTH_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
)
from stream.mcap_tools import recover_mcap
from stream.pipeline import EXIT_SINK_FAILED, run_pipeline
from stream.sinks import RerunTargets
from stream.sinks.mcap_sink import CHUNK_SPAN_NS, McapSink
from stream.sinks.rerun_sink import RerunSink
from tests.conftest import endoscope_frame
from tests.reliability.helpers import assert_one_error_line, rrd_frames, rrd_rows, run_cli, topic_counts

FPS = 20.0
FRAMES = 60
TOPICS = (TOPIC_IMAGE, TOPIC_DEPTH, TOPIC_NAV, TOPIC_LATENCY, TOPIC_CAMERA_CALIBRATION, TOPIC_DEPTH_CALIBRATION)
FRAMES_PER_CHUNK = round(CHUNK_SPAN_NS * FPS / 1e9)
RUN = ("--headless", "--pace", "asap", "--quiet")


@pytest.fixture
def clip(make_clip) -> Path:
    return make_clip(frames=FRAMES, size=(160, 120), fps=FPS)


def warnings_in(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("oralstream: warning: ")]


def summary_line(err: str, label: str) -> str:
    """The summary's ``wrote`` or ``FAILED`` line(s), joined; empty when there is none."""
    return "\n".join(line for line in err.splitlines() if line.startswith(f"  {label} "))


def test_mcap_on_a_full_disk_is_reported_once_exits_1_and_the_rrd_gets_every_frame(
        clip: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "run.rrd"
    status = main(["--source", str(clip), "--mcap", "/dev/full", "--rrd", str(rrd), "--headless", "--pace", "asap"])
    assert status == EXIT_SINK_FAILED
    err = capfd.readouterr().err
    assert "Traceback" not in err
    failures = [line for line in warnings_in(err) if "write failed" in line]
    assert len(failures) == 1 and "No space left on device" in failures[0] and "/dev/full" in failures[0]
    # The summary lists the .rrd as written and the MCAP as failed, with the frames it lost:
    # ENOSPC hits when the first chunk (frames 0..FRAMES_PER_CHUNK-1) is flushed.
    assert summary_line(err, "wrote").endswith(str(rrd))
    failed = summary_line(err, "FAILED")
    assert failed.startswith("  FAILED      /dev/full: write failed at frame") and "No space left on device" in failed
    assert f"at least {FRAMES - FRAMES_PER_CHUNK} of {FRAMES} frames lost" in failed
    assert rrd_frames(rrd)["/camera/image"] == set(range(FRAMES))


def test_rrd_on_a_full_disk_is_one_failure_line_and_the_other_sinks_go_on(
        clip: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    # The Rerun child opens the .rrd while the first frames are computed (a quick start), so a
    # full disk shows as that sink's failure, reported once; the MCAP gets every frame.
    mcap = tmp_path / "run.mcap"
    assert main(["--source", str(clip), "--mcap", str(mcap), "--rrd", "/dev/full", *RUN]) == EXIT_SINK_FAILED
    err = capfd.readouterr().err
    failures = [line for line in warnings_in(err) if "Rerun output" in line]
    assert len(failures) == 1 and "No space left on device" in failures[0]
    assert "Traceback" not in err
    assert topic_counts(mcap) == dict.fromkeys(TOPICS, FRAMES)


def test_stats_json_on_a_full_disk_is_one_error_line_after_the_outputs_are_complete(
        clip: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    mcap = tmp_path / "run.mcap"
    status = main(["--source", str(clip), "--mcap", str(mcap), "--stats-json", "/dev/full", *RUN])
    assert status == EXIT_ERROR
    assert_one_error_line(capfd.readouterr().err, "--stats-json", "/dev/full")
    assert topic_counts(mcap) == dict.fromkeys(TOPICS, FRAMES)


def _limit_file_size(limit: int) -> None:
    # Without SIG_IGN the kernel kills the process with SIGXFSZ at the limit; ignored,
    # the write fails with EFBIG, as a full disk fails with ENOSPC.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_file_size_limit_mid_run_keeps_what_was_written_readable(clip: Path, tmp_path: Path) -> None:
    mcap, rrd, fixed = tmp_path / "run.mcap", tmp_path / "run.rrd", tmp_path / "fixed.mcap"
    limit = 700_000  # about one and a half MCAP chunks and some 18 frames of .rrd at 160x120
    # The Rerun child sends each entity's batch of frames as one chunk, camera images first and
    # stage timings last, so the cut leaves the first entities of a batch whole and not the last.
    result = run_cli("--source", str(clip), "--mcap", str(mcap), "--rrd", str(rrd), "--headless", "--pace", "asap",
                     preexec_fn=lambda: _limit_file_size(limit))
    assert result.returncode == EXIT_SINK_FAILED, result.stderr
    assert "Traceback" not in result.stderr
    failed = summary_line(result.stderr, "FAILED")
    # The limit cuts the MCAP's second chunk: written while the frames go on, or, when the writer's
    # queue lags behind on a loaded machine, while the sink finishes after the last frame.
    assert (f"  FAILED      {mcap}: write failed at frame" in failed or f"  FAILED      {mcap}: finalizing failed"
            in failed) and ("File too large" in failed or "[Errno 27]" in failed), failed
    assert str(mcap) not in summary_line(result.stderr, "wrote")
    if "write failed at frame" in failed:
        mcap_failures = [line for line in warnings_in(result.stderr) if line.startswith("oralstream: warning: mcap")
                         and "write failed" in line]
        assert len(mcap_failures) == 1 and "File too large" in mcap_failures[0]
    assert any("rerun:" in line for line in warnings_in(result.stderr))
    assert mcap.stat().st_size == limit and rrd.stat().st_size == limit

    # Every chunk that reached the disk whole is recovered; the one the limit cut is lost.
    recovered = recover_mcap(mcap, fixed)
    assert recovered.source.problem is not None and "truncated" in recovered.source.problem
    counts = topic_counts(fixed)
    assert FRAMES_PER_CHUNK <= counts[TOPIC_IMAGE] < FRAMES
    assert all(counts[topic] == counts[TOPIC_IMAGE] for topic in TOPICS)
    # Rerun's own reader loads the .rrd up to the cut, which lost the tail.
    assert rrd_rows(rrd, "/camera/image") > 0 and rrd_rows(rrd, "/metrics/stage_ms") < FRAMES


class FailingFile:
    """A real file that fails every write with ENOSPC once ``limit`` bytes are in it."""

    def __init__(self, path: Path, limit: int) -> None:
        self._file = path.open("wb")
        self._limit = limit
        self.name = str(path)

    def write(self, data: bytes) -> int:
        if self._file.tell() + len(data) > self._limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._file.write(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class ClipSource:
    """``FRAMES`` endoscope frames at ``FPS``, as a file source delivers them."""

    live = False
    fps = FPS
    uri = "synthetic"

    def __init__(self) -> None:
        self._next = 0

    def read(self) -> Frame | None:
        if self._next >= FRAMES:
            return None
        index, self._next = self._next, self._next + 1
        return Frame(index=index, timestamp_ns=round(index * 1e9 / FPS), image=endoscope_frame(index),
                     source=self.uri)

    def close(self) -> None:
        pass


def test_a_failing_mcap_file_object_stops_that_sink_only(tmp_path: Path) -> None:
    mcap_path, rrd = tmp_path / "run.mcap", tmp_path / "run.rrd"
    failing = FailingFile(mcap_path, limit=600_000)  # the first chunk (~430 kB) fits, the second does not
    logs: list[str] = []
    config = AppConfig(pipeline=PipelineConfig(pace="asap"), sinks=SinkConfig(headless=True))
    # The writer queues are as deep as the clip: this test is about failures, not overflow.
    sinks = [McapSink(failing, log=logs.append, queue_size=FRAMES),
             RerunSink(RerunTargets(rrd=str(rrd)), config=config, log=logs.append, queue_size=FRAMES)]
    result = run_pipeline(config, source=ClipSource(), sinks=sinks, log=logs.append)
    failing.close()

    assert result.stop_reason == "end" and result.stats["frames"] == FRAMES
    assert result.exit_code == EXIT_SINK_FAILED
    (sink_failure,) = result.sink_failures  # the MCAP only: Rerun completed
    assert sink_failure.sink == "mcap" and "No space left on device" in sink_failure.reason
    failures = [line for line in logs if "write failed" in line]
    assert len(failures) == 1 and "No space left on device" in failures[0]
    mcap_stats = sinks[0].stats()
    assert mcap_stats.errors > 0 and mcap_stats.written + mcap_stats.errors == FRAMES
    assert (sink_failure.written, sink_failure.lost, sink_failure.given) == (mcap_stats.written, mcap_stats.errors,
                                                                             FRAMES)
    assert sinks[1].stats().written == FRAMES
    assert rrd_frames(rrd)["/camera/image"] == set(range(FRAMES))
    kept = recover_mcap(mcap_path, tmp_path / "fixed.mcap").messages // len(TOPICS)
    assert kept >= FRAMES_PER_CHUNK
    assert np.all(np.diff(sorted(topic_counts(tmp_path / "fixed.mcap").values())) == 0)
