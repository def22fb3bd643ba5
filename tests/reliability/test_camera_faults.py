"""A live camera that stalls, returns garbage or disappears mid-run, through the whole pipeline.

The camera is :class:`~stream.sources.v4l2.V4L2Source` over a fake ``cv2.VideoCapture``
(each open of the device plays the next scripted session), feeding the default SFS and nav
stages and a sink.  The stated timeout is ``SourceConfig.stall_timeout_s`` (0.3 s here):
each fault must be reported within it (plus :data:`MARGIN_S` for a loaded machine), the
camera reopened with a doubling backoff, and the stream must go on with new frames.
"""

from __future__ import annotations

import itertools
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from stream.config import AppConfig, PipelineConfig, SourceConfig
from stream.frame import Frame
from stream.mcap_schema import TOPIC_IMAGE
from stream.mcap_tools import inspect_mcap
from stream.pipeline import run_pipeline
from stream.sinks.mcap_sink import McapSink
from stream.sources.v4l2 import V4L2Source
from tests.conftest import endoscope_frame
from tests.reliability.helpers import RecordingSink

STALL_TIMEOUT_S = 0.3
BACKOFF_S = 0.05
#: Slack on top of the stated timeout for a loaded 2-core machine.
MARGIN_S = 0.7
CAMERA = SourceConfig(stall_timeout_s=STALL_TIMEOUT_S, reopen_backoff_s=BACKOFF_S)
#: A run that has not ended after this long is stopped (and fails).
WATCHDOG_S = 30.0
#: The fake camera's frame period (50 fps).
PERIOD_S = 0.02

# A read is ("frame", k), ("same",) (the driver repeats its last buffer), ("garbage", object)
# or ("silent",) (no frame until the read timeout).  A session that runs out is a device
# that went away: every further read fails at once.
Read = tuple


def good(start: int, count: int | None = None) -> Iterator[Read]:
    ks = itertools.count(start) if count is None else range(start, start + count)
    return (("frame", k) for k in ks)


def forever(read: Read) -> Iterator[Read]:
    return itertools.repeat(read)


GARBAGE = (None, np.zeros((120, 160, 3), np.float32), np.zeros((0, 0, 3), np.uint8), np.zeros((120, 160, 2), np.uint8),
           "not an image")


class FakeCapture:
    def __init__(self, camera: FakeCamera, session: Iterator[Read] | None) -> None:
        self._camera, self._session = camera, session
        self._settings: dict[int, float] = {}
        self._last: np.ndarray | None = None
        self.reads = 0

    def isOpened(self) -> bool:  # OpenCV's name
        return self._session is not None

    def set(self, prop: int, value: float) -> bool:
        self._settings[prop] = value
        return True

    def get(self, prop: int) -> float:
        return self._settings.get(prop, 0.0)

    def read(self) -> tuple[bool, object]:
        self.reads += 1
        step = next(self._session, ("gone",)) if self._session is not None else ("gone",)
        if step[0] == "gone":
            return False, None
        if step[0] == "silent":
            time.sleep(self._settings[cv2.CAP_PROP_READ_TIMEOUT_MSEC] / 1000.0)
            return False, None
        time.sleep(PERIOD_S)
        if step[0] == "frame":
            self._last = endoscope_frame(step[1] % 160)
            self._camera.delivered.append((time.monotonic(), self._camera.session_index))
            return True, self._last
        if step[0] == "same":
            return True, self._last
        return True, step[1]

    def release(self) -> None:
        self._session = None


class FakeCamera:
    """The device: open number ``i`` plays ``sessions[i]``; ``None``, or past the list, fails to open."""

    def __init__(self, sessions: list[Iterator[Read] | None]) -> None:
        self._sessions = sessions
        self.opens: list[float] = []
        self.captures: list[FakeCapture] = []
        self.delivered: list[tuple[float, int]] = []
        self.session_index = -1

    def factory(self, device: int | str) -> FakeCapture:
        self.opens.append(time.monotonic())
        self.session_index = len(self.opens) - 1
        session = self._sessions[self.session_index] if self.session_index < len(self._sessions) else None
        capture = FakeCapture(self, session)
        self.captures.append(capture)
        return capture


class TimedLog:
    """Collects warnings with the time each arrived."""

    def __init__(self) -> None:
        self.lines: list[tuple[float, str]] = []

    def __call__(self, line: str) -> None:
        self.lines.append((time.monotonic(), line))

    def first(self, text: str) -> float:
        return next(at for at, line in self.lines if text in line)

    def count(self, text: str) -> int:
        return sum(text in line for _, line in self.lines)


def run_camera(camera: FakeCamera, *, max_frames: int, sinks: list | None = None) -> tuple[TimedLog, list, str]:
    log = TimedLog()
    source = V4L2Source(0, uri="v4l2:0", config=CAMERA, log=log, capture_factory=camera.factory)
    recorder = RecordingSink()
    config = AppConfig(source=CAMERA, pipeline=PipelineConfig(max_frames=max_frames))
    # A camera that is never reopened would hang the run: the watchdog stops it, and the
    # stop reason fails the test.
    watchdog = threading.Timer(WATCHDOG_S, os.kill, args=(os.getpid(), signal.SIGINT))
    watchdog.start()
    try:
        result = run_pipeline(config, source=source, sinks=[recorder, *(sinks or [])], log=log)
    finally:
        watchdog.cancel()
    return log, recorder.frames, result.stop_reason


def assert_stream_went_on(frames: list[Frame], reopened_at: float) -> None:
    """Frames from before and after the reopen were processed, in order, each with depth and a command."""
    before = [f for f in frames if f.capture_ns / 1e9 < reopened_at]
    after = [f for f in frames if f.capture_ns / 1e9 >= reopened_at]
    assert before and after
    assert all(f.depth is not None and f.nav is not None for f in frames)
    assert np.all(np.diff([f.timestamp_ns for f in frames]) > 0)
    assert np.all(np.diff([f.index for f in frames]) > 0)


def test_a_silent_camera_is_reopened_after_the_read_timeout_and_the_stream_goes_on() -> None:
    camera = FakeCamera([itertools.chain(good(0, 10), forever(("silent",))), good(100)])
    log, frames, reason = run_camera(camera, max_frames=20)
    assert reason == "max_frames"
    last_good = max(at for at, session in camera.delivered if session == 0)
    detected = log.first("reopening")
    assert "read failed" in next(line for _, line in log.lines if "reopening" in line)
    assert detected - last_good <= STALL_TIMEOUT_S + MARGIN_S
    assert log.count("reopened") == 1
    assert_stream_went_on(frames, log.first("reopened"))


def test_a_frozen_driver_repeating_its_buffer_is_a_stall() -> None:
    camera = FakeCamera([itertools.chain(good(0, 10), forever(("same",))), good(100)])
    log, frames, reason = run_camera(camera, max_frames=20)
    assert reason == "max_frames"
    last_good = max(at for at, session in camera.delivered if session == 0)
    assert log.first("no new usable image") - last_good <= STALL_TIMEOUT_S + MARGIN_S
    assert_stream_went_on(frames, log.first("reopened"))
    assert len({f.image.tobytes() for f in frames}) == len(frames)  # no repeated buffer was processed


def test_garbage_images_are_never_processed_and_end_in_a_reopen() -> None:
    garbage = itertools.cycle([("garbage", item) for item in GARBAGE])
    camera = FakeCamera([itertools.chain(good(0, 10), garbage), good(100)])
    log, frames, reason = run_camera(camera, max_frames=20)
    assert reason == "max_frames"
    last_good = max(at for at, session in camera.delivered if session == 0)
    assert log.first("no new usable image") - last_good <= STALL_TIMEOUT_S + MARGIN_S
    assert all(f.image.dtype == np.uint8 and f.image.shape == (120, 160, 3) for f in frames)
    assert_stream_went_on(frames, log.first("reopened"))


def test_an_unplugged_camera_is_reopened_with_a_doubling_backoff_and_recorded_across(tmp_path: Path) -> None:
    gone_for = 3  # failed opens before the camera is back
    camera = FakeCamera([good(0, 10), *([None] * gone_for), good(100)])
    mcap = tmp_path / "run.mcap"
    log, frames, reason = run_camera(camera, max_frames=20, sinks=[McapSink(mcap, log=lambda line: None)])
    assert reason == "max_frames"
    assert "read failed" in next(line for _, line in log.lines if "reopening" in line)
    assert log.count("reopened") == 1
    # No busy loop: exactly one open per backoff step, and each waited at least its step.
    assert len(camera.opens) == 1 + gone_for + 1
    waits = np.diff([log.first("reopening"), *camera.opens[1:]])
    steps = BACKOFF_S * 2.0 ** np.arange(len(waits))
    assert np.all(waits >= 0.9 * steps), waits
    assert all(capture.reads == 0 for capture in camera.captures[1:1 + gone_for])
    assert_stream_went_on(frames, log.first("reopened"))
    assert inspect_mcap(mcap).complete
    assert {t.topic: t.message_count for t in inspect_mcap(mcap).topics}[TOPIC_IMAGE] == len(frames)


def test_a_camera_gone_for_good_still_stops_on_sigint() -> None:
    camera = FakeCamera([good(0, 10)])  # every later open fails
    log = TimedLog()
    source = V4L2Source(0, uri="v4l2:0", config=CAMERA, log=log, capture_factory=camera.factory)
    recorder = RecordingSink()

    def interrupt_once_reopening() -> None:
        deadline = time.monotonic() + 30.0
        while log.count("reopening") == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(4 * BACKOFF_S)  # let a few reopen attempts fail
        os.kill(os.getpid(), signal.SIGINT)

    interrupter = threading.Thread(target=interrupt_once_reopening)
    interrupter.start()
    result = run_pipeline(AppConfig(source=CAMERA), source=source, sinks=[recorder], log=log)
    interrupter.join()
    assert result.stop_reason == "SIGINT"
    assert 1 <= len(recorder.frames) <= 10
    assert log.count("reopened") == 0
    # The source is closed last; its reader thread then leaves the reopen loop.
    readers = [thread for thread in threading.enumerate() if thread.name == "oralstream-reader"]
    for reader in readers:
        reader.join(timeout=5.0)
    assert not any(reader.is_alive() for reader in readers)
