"""The command link's safety contract on every exit path, with real sockets on loopback.

Contract (README "Command link"): the last datagram of every run is a final stop, sent
once, after every frame's command; while no frame is processed (start-up, a stalled or
unplugged camera) a heartbeat hold goes out at 10 Hz or more, so the reference receiver's
200 ms watchdog never fires on a live run.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from examples.robot_receiver import Receiver
from stream import pipeline as pipeline_module
from stream import sinks as sinks_module
from stream.cli import main
from stream.config import AppConfig, PipelineConfig, SinkConfig
from stream.errors import SinkError, SourceError
from stream.frame import Frame
from stream.pipeline import run_pipeline
from stream.sources.v4l2 import V4L2Source
from tests.reliability.helpers import REPO, Child
from tests.reliability.test_camera_faults import CAMERA, FakeCamera, TimedLog, forever, good
from tests.stream.command_link import Listener, assert_ends_with_one_final_stop, free_udp_url
from tests.stream.test_pipeline import DiskFullSink, ListSource, Stage


@pytest.fixture
def listener() -> Iterator[Listener]:
    receiver = Listener()
    yield receiver
    receiver.close()


def link_config(url: str, **pipeline: object) -> AppConfig:
    return AppConfig(source=CAMERA, pipeline=PipelineConfig(**({"pace": "asap"} | pipeline)),
                     sinks=SinkConfig(headless=True, command_out=(url,)))


def frame_datagrams(datagrams: list[dict]) -> list[dict]:
    return [d for d in datagrams if not d["heartbeat"] and not d["final"]]


def heartbeat_rate(listener: Listener, first: int, last: int) -> float:
    """Heartbeats per second strictly between datagrams ``first`` and ``last`` (by arrival)."""
    beats = sum(d["heartbeat"] for d in listener.datagrams[first + 1:last])
    return beats / (listener.arrivals[last] - listener.arrivals[first])


def _raise_at(index: int, error: BaseException) -> Callable[[Frame], None]:
    def action(frame: Frame) -> None:
        if frame.index == index:
            raise error
    return action


def _signal_at(index: int, *signums: int) -> Callable[[Frame], None]:
    def action(frame: Frame) -> None:
        if frame.index == index:
            for signum in signums:
                os.kill(os.getpid(), signum)
    return action


class BrokenSink:
    """A sink whose output is lost for good at frame ``fail_at``: ``write`` raises, as the protocol allows."""

    name = "broken"

    def write(self, frame: Frame) -> None:
        if frame.index == 3:
            raise SinkError("broken: output lost at frame 3")

    def close(self) -> None:
        pass


# (id, source, stage action, other sinks, expected exception, expected stop reason, frames processed)
PATHS = [
    ("end", lambda: ListSource(6), None, [], None, "end", 6),
    ("max-frames", lambda: ListSource(50), None, [], None, "max_frames", 5),
    ("stage-raises", lambda: ListSource(50), _raise_at(3, ValueError("stage bug at frame 3")), [], ValueError,
     None, 3),
    ("source-lost", lambda: ListSource(50, fail_at=4), None, [], SourceError, None, 4),
    # The command link is written first: frame 3's command went out before the broken sink raised.
    ("sink-raises", lambda: ListSource(50), None, [BrokenSink], SinkError, None, 4),
    ("sink-fails-reported", lambda: ListSource(8), None, [lambda: DiskFullSink(fail_at=2)], None, "end", 8),
    ("SIGINT", lambda: ListSource(500), _signal_at(2, signal.SIGINT), [], None, "SIGINT", 3),
    ("SIGTERM", lambda: ListSource(500), _signal_at(2, signal.SIGTERM), [], None, "SIGTERM", 3),
    ("second-SIGINT", lambda: ListSource(500), _signal_at(2, signal.SIGINT, signal.SIGINT), [], KeyboardInterrupt,
     None, 2),
]


@pytest.mark.parametrize(("source", "action", "others", "error", "reason", "frames"),
                         [path[1:] for path in PATHS], ids=[path[0] for path in PATHS])
def test_every_exit_path_ends_with_one_final_stop_after_every_command(listener, monkeypatch, source, action,
                                                                       others, error, reason, frames) -> None:
    extra = [make() for make in others]
    monkeypatch.setattr(sinks_module, "open_sinks", lambda config, log, live, info=None: extra)
    config = link_config(listener.url, max_frames=5) if reason == "max_frames" else link_config(listener.url)
    stage = Stage(action=action)
    if error is None:
        result = run_pipeline(config, source=source(), stages=[stage], log=lambda line: None)
        assert result.stop_reason == reason
    else:
        with pytest.raises(error):
            run_pipeline(config, source=source(), stages=[stage], log=lambda line: None)
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    commands = frame_datagrams(datagrams)
    assert [d["frame"] for d in commands] == list(range(frames))
    # Nothing follows the final stop: the heartbeat thread is gone.
    time.sleep(0.15)
    assert len(listener.datagrams) == len(datagrams)


def test_holds_go_out_while_the_source_is_still_opening(listener, monkeypatch) -> None:
    def slow_open(uri: str, config: object, *, log: object) -> ListSource:
        time.sleep(0.5)  # a camera that takes its time to open
        return ListSource(3)

    monkeypatch.setattr(pipeline_module, "open_source", slow_open)
    run_pipeline(link_config(listener.url), source="slow-camera", stages=[], sinks=None, log=lambda line: None)
    datagrams = listener.wait_for_final()
    first_frame = next(i for i, d in enumerate(datagrams) if not d["heartbeat"])
    assert first_frame >= 5  # 0.5 s at >= 10 Hz
    assert all(d["valid"] is False and d["advance"] is False for d in datagrams[:first_frame])
    assert heartbeat_rate(listener, 0, first_frame) >= 10.0


def test_a_stalled_camera_gets_heartbeats_at_10_hz_or_more(listener) -> None:
    # Ten frames, then reads that block until the read timeout (0.3 s), a failed reopen, then frames again.
    camera = FakeCamera([itertools.chain(good(0, 10), forever(("silent",))), None, good(100)])
    log = TimedLog()
    source = V4L2Source(0, uri="v4l2:0", config=CAMERA, log=log, capture_factory=camera.factory)
    result = run_pipeline(link_config(listener.url, max_frames=20), source=source, log=log)
    assert result.stop_reason == "max_frames"
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    # The stall is the longest wait between two frame commands (a loaded machine may drop frames around it).
    commands = [i for i, d in enumerate(datagrams) if not d["heartbeat"] and not d["final"]]
    arrivals = listener.arrivals
    before, after = max(itertools.pairwise(commands), key=lambda pair: arrivals[pair[1]] - arrivals[pair[0]])
    assert arrivals[after] - arrivals[before] >= CAMERA.stall_timeout_s  # it really stalled
    assert all(d["valid"] is False and d["advance"] is False for d in datagrams[before + 1:after])
    assert heartbeat_rate(listener, before, after) >= 10.0


def test_a_camera_that_disappears_gets_heartbeats_until_sigint_then_the_final_stop(listener) -> None:
    camera = FakeCamera([good(0, 10)])  # unplugged after ten frames, never back
    log = TimedLog()
    source = V4L2Source(0, uri="v4l2:0", config=CAMERA, log=log, capture_factory=camera.factory)

    def interrupt_once_reopening() -> None:
        deadline = time.monotonic() + 30.0
        while log.count("reopening") == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.6)
        os.kill(os.getpid(), signal.SIGINT)

    interrupter = threading.Thread(target=interrupt_once_reopening)
    interrupter.start()
    result = run_pipeline(link_config(listener.url), source=source, log=log)
    interrupter.join()
    assert result.stop_reason == "SIGINT"
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    commands = frame_datagrams(datagrams)
    assert 1 <= len(commands) <= 10
    last_command = max(i for i, d in enumerate(datagrams) if d in commands)
    assert heartbeat_rate(listener, last_command, len(datagrams) - 1) >= 10.0  # holds while the camera is gone


def _receiver_process(url: str) -> subprocess.Popen[str]:
    process = subprocess.Popen([sys.executable, "examples/robot_receiver.py", "--listen", url, "--timeout", "60"],
                               cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "listening" in process.stdout.readline()
    return process


def test_the_reference_receiver_beside_the_cli_prints_commands_and_exits_0_on_the_final_stop(tmp_path) -> None:
    url = free_udp_url()
    receiver = _receiver_process(url)
    try:
        sample = REPO / "recordings" / "oral_elbow_pass.avi"
        assert main(["--source", str(sample), "--headless", "--quiet", "--max-frames", "10",
                     "--command-out", url]) == 0
        out, err = receiver.communicate(timeout=30)
    finally:
        receiver.kill()
    assert receiver.returncode == 0, err
    lines = out.splitlines()
    assert sum(": frame " in line for line in lines) == 10
    assert lines[-2].endswith("FINAL STOP (the run ended)")
    assert "0 gaps" in lines[-1] and "final stop received" in lines[-1]


def test_the_reference_receiver_exits_3_when_its_timeout_ends_it_without_a_final_stop() -> None:
    result = subprocess.run([sys.executable, "-m", "examples.robot_receiver", "--listen", free_udp_url(),
                             "--timeout", "0.3"], cwd=REPO, capture_output=True, text=True, timeout=30)
    assert result.returncode == 3
    assert "timeout after 0.3 s without a final stop" in result.stdout


def test_the_receiver_watchdog_says_stop_once_per_silence_and_reports_gaps() -> None:
    lines: list[str] = []
    receiver = Receiver(lines.append, quiet=True)

    def datagram(seq: int, **fields: object) -> bytes:
        return json.dumps({"schema": "oralstream.command/1", "seq": seq, "final": False, "heartbeat": True,
                           "valid": False, "advance": False} | fields).encode()

    receiver.handle(datagram(0), 0.0)
    for now in (0.1, 0.19, 0.21, 0.3, 0.5):
        receiver.tick(now)
    receiver.handle(datagram(3), 0.6)  # seq 1 and 2 lost
    receiver.handle(datagram(2), 0.61)  # late: out of order
    receiver.tick(0.9)
    receiver.handle(datagram(4, final=True, heartbeat=False), 0.95)
    receiver.tick(2.0)  # after the final stop the watchdog is quiet
    assert [line for line in lines if line.startswith("STOP (watchdog)")] == \
        ["STOP (watchdog): no datagram for 200 ms"] * 2
    assert any("gap: seq 0 -> 3 (2 lost)" in line for line in lines)
    assert any("out of order" in line for line in lines)
    assert receiver.tally.final and receiver.tally.gaps == 1 and receiver.tally.lost == 2


@pytest.mark.parametrize(("signals", "status"), [((signal.SIGTERM,), 143), ((signal.SIGINT, signal.SIGINT), 130)],
                         ids=["SIGTERM", "second-SIGINT"])
def test_a_real_process_stopped_by_signals_sends_its_final_stop(listener, make_clip, tmp_path: Path, signals,
                                                                status) -> None:
    clip = make_clip(frames=300, fps=20.0)
    mcap = tmp_path / "run.mcap"
    child = Child(["--source", str(clip), "--headless", "--mcap", str(mcap), "--command-out", listener.url])
    try:
        child.wait_for_frames(5)
        for signum in signals:
            child.signal(signum)
        assert child.wait(timeout=10.0) == status
    finally:
        child.kill()
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    assert len(frame_datagrams(datagrams)) >= 5
    assert "Traceback" not in child.stderr


def test_a_bad_output_path_after_the_link_opened_still_ends_with_the_final_stop(listener, tmp_path: Path) -> None:
    config = AppConfig(sinks=SinkConfig(headless=True, command_out=(listener.url,),
                                        mcap=str(tmp_path / "missing" / "run.mcap")))
    with pytest.raises(SinkError, match="does not exist"):
        run_pipeline(config, source=ListSource(5), stages=[], log=lambda line: None)
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    assert frame_datagrams(datagrams) == []


def test_the_receiver_holds_on_a_stale_command_and_moves_only_on_a_fresh_valid_one() -> None:
    # A valid command older than max_age_ms (its capture-to-send age, the sender's own clock)
    # describes where the lumen was: a hold, counted.  NaN or inf ages are stale too.
    lines: list[str] = []
    receiver = Receiver(lines.append, max_age_ms=150.0)

    def command(seq: int, **fields: object) -> bytes:
        return json.dumps({"schema": "oralstream.command/1", "seq": seq, "final": False, "heartbeat": False,
                           "valid": True, "advance": True, "frame": seq, "steer_x": 0.1, "steer_y": -0.2,
                           "confidence": 0.8} | fields).encode()

    moves = []
    for seq, age in enumerate([20.0, 149.9, 150.1, 900.0, None, 30.0]):
        receiver.handle(command(seq, age_ms=age), 0.01 * seq)
        moves.append(receiver.may_move(0.01 * seq))
    assert moves == [True, True, False, False, True, True]
    assert receiver.tally.stale == 2
    assert sum("hold (stale: age" in line for line in lines) == 2
    # Age keeps growing after receipt: 30 ms old on arrival at 0.05 s, stale from 0.17 s on.
    assert receiver.may_move(0.169) and not receiver.may_move(0.171)
    receiver.handle(command(6, valid=False, age_ms=10.0), 0.07)
    assert not receiver.may_move(0.07)  # an invalid command is a hold whatever its age
    receiver.tick(1.0)
    receiver.handle(command(7, age_ms=10.0), 1.0)
    assert receiver.may_move(1.0)  # the link is back
    receiver.tick(1.5)
    assert not receiver.may_move(1.5)  # the watchdog stopped it
