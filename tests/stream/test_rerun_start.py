"""The Rerun child started before the command's imports (stream.sinks.rerun_start): taken by the sink, or killed."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from stream.config import AppConfig
from stream.sinks import RerunTargets, rerun_start
from stream.sinks.rerun_sink import RerunSink
from stream.sinks.rerun_start import CHILD_NICE, prestart_for, take_prestarted, wants_rerun
from tests.stream.test_mcap_sink import make_frames, write_all


@pytest.mark.parametrize(("argv", "expected"), [
    (["--source", "v.avi", "--rrd", "out.rrd"], True),
    (["run", "--source", "v.avi", "--rrd=out.rrd", "--headless"], True),
    (["--source", "v.avi", "--connect", "rerun+http://127.0.0.1:9876/proxy"], True),
    (["--source", "v.avi", "--serve"], True),
    (["--source", "v.avi", "--headless", "--mcap", "out.mcap"], False),  # no Rerun target on the command line
    (["--source", "v.avi", "--rrdx", "out.rrd"], False),
    (["regress", "--rrd", "out.rrd"], False),  # another subcommand: no Rerun sink of its own
    (["--source", "v.avi", "--rrd", "out.rrd", "--help"], False),
    ([], False),
])
def test_a_run_that_names_a_rerun_target_wants_its_child(argv: list[str], expected: bool) -> None:
    assert wants_rerun(argv) is expected


def test_the_sink_takes_the_child_started_early_and_logs_through_it(tmp_path: Path) -> None:
    prestart_for(["--source", "v.avi", "--rrd", str(tmp_path / "early.rrd")])
    early = rerun_start._prestarted[0]
    path = tmp_path / "early.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    try:
        assert sink._process is early and take_prestarted() is None  # taken, once
        write_all(sink, make_frames(4), wait=True)
        deadline = time.monotonic() + 30.0  # until Rerun's threads run: the child lowered itself before them
        while len(list(Path(f"/proc/{early.pid}/task").iterdir())) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        # It logs at the priority of a child the sink starts itself.
        assert os.getpriority(os.PRIO_PROCESS, early.pid) == min(19, os.getpriority(os.PRIO_PROCESS, 0) + CHILD_NICE)
    finally:
        sink.close()
    assert early.returncode == 0 and sink.stats().written == 4
    frames = {row for chunk in RrdReader(path).stream() if chunk.entity_path == "/camera/image"
              and not chunk.is_static and "frame" in chunk.timeline_names
              for row in chunk.to_record_batch().column("frame").to_pylist()}
    assert frames == {0, 1, 2, 3}
    # A second sink starts its own.
    other = RerunSink(RerunTargets(rrd=str(tmp_path / "other.rrd")), config=AppConfig(), log=lambda line: None)
    try:
        assert other._process is not None and other._process is not early
    finally:
        other.close()


def test_a_child_started_early_and_never_taken_is_killed_at_exit() -> None:
    # A run that stops before its sinks are built (a settings error) leaves no child behind.
    code = ("import sys; from stream.sinks import rerun_start; rerun_start.prestart_for(['--rrd', 'x.rrd']); "
            "process = rerun_start._prestarted[0]; print(process.pid, flush=True); rerun_start._discard(); "
            "print(process.returncode)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    assert out[1] == "-9"  # SIGKILL, reaped: not left to finish its imports
    assert not Path(f"/proc/{out[0]}").exists()
