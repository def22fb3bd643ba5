"""Shutdown of a real ``oralstream`` process: SIGINT and SIGTERM, SIGKILL, and a second SIGINT.

Each test runs the command in real time on a 20 fps clip, waits until the progress line
shows frames going through, then signals it.  The bounds are the issue's: a clean stop
within 5 s with every file finalized and every processed frame on every topic; after
SIGKILL, everything up to the last completed MCAP chunk (1 s of media) recoverable; a
second SIGINT forcing the exit even when the clean stop is stuck.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from stream.cli import main
from stream.mcap_schema import (
    TOPIC_CAMERA_CALIBRATION,
    TOPIC_DEPTH,
    TOPIC_DEPTH_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
)
from stream.mcap_tools import inspect_mcap
from stream.sinks.mcap_sink import CHUNK_SPAN_NS
from tests.reliability.helpers import Child, rrd_frames, topic_counts

FPS = 20.0
TOPICS = (TOPIC_IMAGE, TOPIC_DEPTH, TOPIC_NAV, TOPIC_LATENCY, TOPIC_CAMERA_CALIBRATION, TOPIC_DEPTH_CALIBRATION)
#: Rerun entities logged for every frame, whatever the depth and the command hold.
EVERY_FRAME_ENTITIES = ("/camera/image", "/camera/depth", "/sfs/brightness", "/metrics/latency_ms",
                        "/metrics/stage_ms")
#: The issue's bound on a clean stop after SIGINT or SIGTERM.
CLEAN_STOP_S = 5.0
#: How long a forced exit (second SIGINT) may take.
FORCED_EXIT_S = 2.0


@pytest.fixture
def clip(make_clip) -> Path:
    # 15 s at 20 fps: every test signals well before the end.
    return make_clip(frames=300, size=(160, 120), fps=FPS)


# SIGUSR1 and SIGXCPU (a CPU-time limit) stand for the signals whose default action would kill the
# run: stream.pipeline.DEFAULT_FATAL_SIGNALS.
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGXCPU],
                         ids=["SIGINT", "SIGTERM", "SIGUSR1", "SIGXCPU"])
def test_a_signal_stops_within_5_s_with_every_file_finalized(signum: int, clip: Path, tmp_path: Path) -> None:
    mcap, rrd, stats_json = tmp_path / "run.mcap", tmp_path / "run.rrd", tmp_path / "stats.json"
    child = Child(["--source", str(clip), "--headless", "--mcap", str(mcap), "--rrd", str(rrd),
                   "--stats-json", str(stats_json)])
    child.wait_for_frames(10)
    child.signal(signum)
    status = child.wait(timeout=CLEAN_STOP_S)

    assert status == 128 + signum
    assert "Traceback" not in child.stderr
    stats = json.loads(stats_json.read_text())
    frames = stats["frames"]
    assert 10 <= frames < 300
    info = inspect_mcap(mcap)
    assert info.complete and info.has_summary
    assert topic_counts(mcap) == dict.fromkeys(TOPICS, frames)
    logged = rrd_frames(rrd)
    # On a loaded machine a real-time run drops source frames it cannot keep up with (live-style,
    # counted in "dropped"), so the processed frames' indices may skip; and the Rerun writer may
    # drop a frame, counted too: every processed frame is logged or counted, none lost unseen.
    rerun = stats["sinks"]["rerun"]
    assert rerun["errors"] == 0 and rerun["written"] + rerun["dropped"] == frames
    for entity in EVERY_FRAME_ENTITIES:
        assert logged[entity] <= set(range(frames + stats["dropped"])), entity
        assert len(logged[entity]) == rerun["written"], entity
    # Rerun's own check, footer (the index of every chunk) included.
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_sigkill_leaves_everything_but_the_open_chunk_recoverable(clip: Path, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    mcap, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    child = Child(["--source", str(clip), "--headless", "--mcap", str(mcap)])
    child.wait_for_frames(50)  # 2.5 s of media: two closed chunks and an open one
    processed = child.frames  # a progress line is at most 0.25 s old: a lower bound
    child.kill()

    # The run wrote under the temporary name, renamed only at a clean end (stream.outputs).
    part = mcap.with_name(mcap.name + ".part")
    assert not mcap.exists()
    assert main(["inspect", str(part)]) == 1
    assert "INCOMPLETE" in capsys.readouterr().out
    assert main(["recover", str(part), "--out", str(fixed)]) == 0
    assert inspect_mcap(fixed).complete
    counts = topic_counts(fixed)
    kept = counts[TOPIC_IMAGE]
    assert all(counts[topic] == kept for topic in TOPICS)  # a frame's messages share a chunk
    # Lost: the open chunk (< 1 s of media) and the few frames the writer thread had queued.
    frames_per_chunk = round(CHUNK_SPAN_NS * FPS / 1e9)
    queued = 5
    assert processed - frames_per_chunk - queued <= kept <= processed + 10


def _unused_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_a_sigint_with_an_unreachable_viewer_stops_within_5_s_with_the_mcap_complete(clip: Path,
                                                                                      tmp_path: Path) -> None:
    # Rerun waits for a viewer that is not there both in its flush and in its disconnect
    # (5 s, not configurable); the Rerun sink bounds its close for a --connect target.
    viewer = f"rerun+http://127.0.0.1:{_unused_port()}/proxy"
    mcap = tmp_path / "run.mcap"
    child = Child(["--source", str(clip), "--connect", viewer, "--mcap", str(mcap)])
    child.wait_for_frames(10)
    child.signal(signal.SIGINT)
    status = child.wait(timeout=CLEAN_STOP_S)

    assert status == 130
    assert "Traceback" not in child.stderr
    assert f"FAILED      {viewer}: " in child.stderr  # the viewer got nothing: the summary says so
    info = inspect_mcap(mcap)
    assert info.complete and info.has_summary
    frames = int(re.search(r"oralstream: (\d+) frames from", child.stderr).group(1))
    assert frames >= 10 and topic_counts(mcap) == dict.fromkeys(TOPICS, frames)


def test_a_second_sigint_forces_the_exit_while_the_clean_stop_is_stuck(clip: Path, tmp_path: Path) -> None:
    # A viewer that hangs (accepts the connection, never answers): on the clean stop the Rerun
    # sink waits (up to its bound) to flush to it.
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as hung:
        hung.bind(("127.0.0.1", 0))
        hung.listen()
        viewer = f"rerun+http://127.0.0.1:{hung.getsockname()[1]}/proxy"
        mcap = tmp_path / "run.mcap"
        child = Child(["--source", str(clip), "--connect", viewer, "--mcap", str(mcap)])
        child.wait_for_frames(5)
        child.signal(signal.SIGINT)
        with pytest.raises(subprocess.TimeoutExpired):
            child.process.wait(timeout=0.5)  # the clean stop is stuck, as this test needs
        child.signal(signal.SIGINT)
        status = child.wait(timeout=FORCED_EXIT_S)

    assert status == 130
    assert "oralstream: interrupted" in child.stderr
    assert "Traceback" not in child.stderr
    # The MCAP sink is closed before the Rerun sink is waited for: the file is still complete.
    assert inspect_mcap(mcap).complete
