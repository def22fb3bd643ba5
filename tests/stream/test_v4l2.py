"""The live V4L2 source against a scripted fake camera: format, stamps, stalls, garbage, unplug and replug."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import pytest

from stream.config import SourceConfig
from stream.errors import NoFramesError, SourceError
from stream.sources.v4l2 import V4L2Source
from tests.conftest import endoscope_frame

# Short timings so the stall paths run in a fraction of a second.
FAST = SourceConfig(stall_timeout_s=0.2, reopen_backoff_s=0.01)


@dataclass
class Read:
    """One scripted read: frame ``k`` (or ``image`` as given), after ``delay_s``, with a driver time."""

    k: int | None = None
    image: object = None
    ok: bool = True
    delay_s: float = 0.0
    driver_ms: float = 0.0


@dataclass
class FakeDevice:
    """A camera whose every open plays the next session: a list of reads, or None for a failed open.

    A session that runs out of reads fails every further read (the device went away).
    """

    sessions: list[list[Read] | None]
    reported: dict[int, float] = field(default_factory=dict)
    opens: int = 0
    settings: list[dict[int, float]] = field(default_factory=list)
    reads: int = 0

    def factory(self, device: int | str) -> FakeCapture:
        session = self.sessions[self.opens] if self.opens < len(self.sessions) else None
        self.opens += 1
        return FakeCapture(self, session)


class FakeCapture:
    def __init__(self, device: FakeDevice, session: list[Read] | None) -> None:
        self._device = device
        self._session = None if session is None else list(session)
        self._set: dict[int, float] = {}
        self._driver_ms = 0.0
        self.released = False
        device.settings.append(self._set)

    def isOpened(self) -> bool:
        return self._session is not None and not self.released

    def set(self, prop: int, value: float) -> bool:
        self._set[prop] = value
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self._driver_ms
        return self._device.reported.get(prop, self._set.get(prop, 0.0))

    def read(self) -> tuple[bool, object]:
        self._device.reads += 1
        if not self._session:
            return False, None
        step = self._session.pop(0)
        if step.delay_s:
            time.sleep(step.delay_s)
        self._driver_ms = step.driver_ms
        image = endoscope_frame(step.k) if step.k is not None else step.image
        return step.ok, image

    def release(self) -> None:
        self.released = True


def frame_id(frame) -> int:
    """Which scripted frame k an image is (``endoscope_frame(k)`` is ``k`` pixels of roll)."""
    return next(k for k in range(64) if np.array_equal(frame.image, endoscope_frame(k)))


def open_fake(device: FakeDevice, config: SourceConfig = FAST, **kwargs) -> tuple[V4L2Source, list[str]]:
    warnings: list[str] = []
    source = V4L2Source(0, uri="v4l2:0", config=config, log=warnings.append, capture_factory=device.factory,
                        **kwargs)
    return source, warnings


def test_requests_mjpg_size_rate_and_a_one_frame_buffer() -> None:
    device = FakeDevice([[Read(0), Read(1), Read(2)]])
    config = SourceConfig(width=320, height=240, fps=30.0, stall_timeout_s=0.2, reopen_backoff_s=0.01)
    source, warnings = open_fake(device, config)
    frames = [source.read() for _ in range(3)]
    source.close()
    requested = device.settings[0]
    assert requested[cv2.CAP_PROP_FOURCC] == cv2.VideoWriter_fourcc(*"MJPG")
    assert (requested[cv2.CAP_PROP_FRAME_WIDTH], requested[cv2.CAP_PROP_FRAME_HEIGHT]) == (320, 240)
    assert requested[cv2.CAP_PROP_FPS] == 30.0 and requested[cv2.CAP_PROP_BUFFERSIZE] == 1
    assert warnings == []  # the fake gave what was asked
    assert source.live is True and source.fps == 30.0
    assert [f.index for f in frames] == [0, 1, 2] and [frame_id(f) for f in frames] == [0, 1, 2]
    stamps = [f.timestamp_ns for f in frames]
    assert stamps[0] == 0 and stamps[0] < stamps[1] < stamps[2]
    assert frames[0].capture_ns < frames[1].capture_ns < frames[2].capture_ns


def test_warns_when_the_camera_gives_another_format() -> None:
    yuyv = cv2.VideoWriter_fourcc(*"YUYV")
    device = FakeDevice([[Read(0)]], reported={cv2.CAP_PROP_FOURCC: yuyv, cv2.CAP_PROP_FRAME_WIDTH: 640,
                                               cv2.CAP_PROP_FRAME_HEIGHT: 480, cv2.CAP_PROP_FPS: 15.0})
    config = SourceConfig(width=1280, height=720, fps=30.0, stall_timeout_s=0.2, reopen_backoff_s=0.01)
    source, warnings = open_fake(device, config)
    source.close()
    assert len(warnings) == 1
    assert "YUYV" in warnings[0] and "640x480 instead of 1280x720" in warnings[0] and "15 fps" in warnings[0]
    assert source.fps == 15.0  # what the device gave, not what was asked


def test_driver_buffer_times_become_timestamps() -> None:
    driver_ms = [5000.0, 5033.25, 5066.5]
    device = FakeDevice([[Read(k, driver_ms=ms) for k, ms in enumerate(driver_ms)]])
    source, _ = open_fake(device)
    stamps = [source.read().timestamp_ns for _ in driver_ms]
    source.close()
    assert stamps == [round((ms - driver_ms[0]) * 1e6) for ms in driver_ms]


def test_repeated_frames_are_a_stall_and_the_camera_is_reopened() -> None:
    device = FakeDevice([[Read(0), *[Read(0)] * 5], [Read(1)]])
    source, warnings = open_fake(device, max_repeats=5)
    first, second = source.read(), source.read()
    source.close()
    assert (frame_id(first), frame_id(second)) == (0, 1)
    assert (first.index, second.index) == (0, 1)
    assert device.opens == 2 and source.reopens == 1
    assert any("no new usable image for 5 reads" in w for w in warnings)


def test_no_new_frame_within_the_timeout_is_a_stall() -> None:
    slow_repeats = [Read(0, delay_s=0.05)] * 40
    device = FakeDevice([[Read(0), *slow_repeats], [Read(1)]])
    source, _ = open_fake(device, max_repeats=1000)
    source.read()
    assert frame_id(source.read()) == 1
    source.close()
    # 0.2 s of timeout at 0.05 s per read: reopened long before the 40 repeats ran out.
    assert device.opens == 2 and device.reads < 20


def test_garbage_images_are_skipped() -> None:
    garbage = [Read(image=None), Read(image=np.zeros((0, 0, 3), np.uint8)),
               Read(image=np.zeros((120, 160, 3), np.float32)), Read(image=np.zeros((120, 160, 2), np.uint8))]
    device = FakeDevice([[Read(0), *garbage, Read(1)]])
    source, _ = open_fake(device)
    frames = [source.read(), source.read()]
    source.close()
    assert [frame_id(f) for f in frames] == [0, 1] and device.opens == 1


def test_unplugged_camera_is_reopened_with_backoff_until_it_comes_back() -> None:
    device = FakeDevice([[Read(0)], None, None, [Read(1)]])
    source, warnings = open_fake(device)
    source.read()
    started = time.monotonic()
    frame = source.read()
    elapsed = time.monotonic() - started
    source.close()
    assert frame_id(frame) == 1 and frame.index == 1
    assert device.opens == 4  # two failed attempts, then the camera is back: no busy retry loop
    assert elapsed >= 0.9 * (0.01 + 0.02 + 0.04)  # backoff doubles: 0.01, 0.02, 0.04 s
    assert any("read failed" in w for w in warnings) and any("reopened" in w for w in warnings)


def test_close_from_another_thread_ends_a_read_waiting_for_a_gone_camera() -> None:
    device = FakeDevice([[Read(0)]])  # then never opens again
    source, _ = open_fake(device)
    source.read()
    results = []
    reader = threading.Thread(target=lambda: results.append(source.read()))
    reader.start()
    time.sleep(0.1)
    source.close()
    reader.join(5.0)
    assert not reader.is_alive() and results == [None]


def test_a_camera_that_cannot_be_opened_fails_at_once() -> None:
    with pytest.raises(SourceError, match="cannot be opened"):
        open_fake(FakeDevice([None]))


def test_a_camera_that_gives_no_frame_is_no_frames() -> None:
    with pytest.raises(NoFramesError, match="no usable frame"):
        open_fake(FakeDevice([[Read(ok=False)] * 3]))


def _jpeg_buffer(k: int, *, huffman_tables: bool = True) -> np.ndarray:
    """Frame ``k`` as a driver's MJPG buffer (one row of bytes), with or without its DHT segments."""
    data = cv2.imencode(".jpg", endoscope_frame(k), [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
    if not huffman_tables:
        kept, at = bytearray(data[:2]), 2
        while data[at + 1] != 0xDA:  # segments up to the scan; the scan and EOI follow as they are
            length = int.from_bytes(data[at + 2:at + 4], "big")
            if data[at + 1] != 0xC4:
                kept += data[at:at + 2 + length]
            at += 2 + length
        data = bytes(kept + data[at:])
    return np.frombuffer(data, np.uint8).reshape(1, -1)


class MjpgCapture(FakeCapture):
    """A V4L2-like MJPG camera: with CONVERT_RGB off, each read is the driver's JPEG buffer of the scripted frame."""

    def __init__(self, device: FakeDevice, session: list[Read] | None, *, huffman_tables: bool) -> None:
        super().__init__(device, session)
        self._huffman_tables = huffman_tables

    def read(self) -> tuple[bool, object]:
        step = self._session[0] if self._session else None
        ok, image = super().read()
        if ok and step is not None and step.k is not None and self._set.get(cv2.CAP_PROP_CONVERT_RGB) == 0:
            return ok, _jpeg_buffer(step.k, huffman_tables=self._huffman_tables)
        return ok, image


@pytest.mark.parametrize("huffman_tables", [True, False])
def test_an_mjpg_camera_is_read_raw_and_its_jpeg_handed_to_the_sinks(huffman_tables) -> None:
    device = FakeDevice([[Read(0), Read(1), Read(2)]])
    source = V4L2Source(0, uri="v4l2:0", config=FAST, log=lambda line: None,
                        capture_factory=lambda _: MjpgCapture(device, device.sessions[0],
                                                              huffman_tables=huffman_tables))
    frames = [source.read() for _ in range(3)]
    source.close()
    for k, frame in enumerate(frames):
        buffer = _jpeg_buffer(k, huffman_tables=huffman_tables)
        # The image is what OpenCV's V4L2 backend makes of the buffer when it decodes it itself.
        np.testing.assert_array_equal(frame.image, cv2.imdecode(buffer.reshape(-1), cv2.IMREAD_COLOR))
        # The file goes to the sinks only when it carries its Huffman tables.
        assert frame.camera_jpeg == (buffer.tobytes() if huffman_tables else None)


def test_a_camera_of_another_format_is_not_read_raw() -> None:
    device = FakeDevice([[Read(0)]], reported={cv2.CAP_PROP_FOURCC: cv2.VideoWriter_fourcc(*"YUYV")})
    source, _ = open_fake(device)
    frame = source.read()
    source.close()
    assert cv2.CAP_PROP_CONVERT_RGB not in device.settings[0]
    assert frame.camera_jpeg is None and frame_id(frame) == 0


def test_a_raw_buffer_that_is_not_a_jpeg_is_garbage() -> None:
    device = FakeDevice([[Read(image=np.arange(64, dtype=np.uint8).reshape(1, -1)), Read(1)]])
    source, _ = open_fake(device)
    frame = source.read()
    source.close()
    assert frame_id(frame) == 1 and frame.camera_jpeg is None
