"""A live camera through Video4Linux2.

The camera is asked for MJPG at ``--width``/``--height``/``--fps`` (MJPG is what USB
endoscopes deliver at full rate); what the driver actually gave is read back and any
difference reported through ``log``.  The driver buffer is one frame deep so a read
returns the newest image, not a queued one.

Frames are stamped when the read returns: ``capture_ns`` is ``time.monotonic_ns()``,
``timestamp_ns`` counts from the first frame.  When the driver reports its own buffer
time (``CAP_PROP_POS_MSEC``) that time is used instead, shifted so that it continues
the capture clock; it is exact to the driver's clock rather than to when Python woke.

A camera stalls when a read fails, or when no *new* image arrives for
``stall_timeout_s`` or for ``max_repeats`` reads in a row (a frozen driver repeats its
last buffer; unusable images count the same).  The camera is then released and
reopened, waiting ``reopen_backoff_s`` first and doubling the wait after each failed
attempt up to 8x; the wait returns at once when the source is closed.  Reopening goes
on until it succeeds or the source is closed: an unplugged endoscope is usually
plugged back in.

OpenCV's V4L2 read blocks until a frame arrives or its read timeout (set to
``stall_timeout_s`` where the backend supports ``CAP_PROP_READ_TIMEOUT_MSEC``) expires.

An MJPG camera is read raw (``CAP_PROP_CONVERT_RGB = 0``: the driver's buffer, a JPEG file)
and decoded here with ``cv2.imdecode(..., IMREAD_COLOR)``, which is what OpenCV's V4L2
backend does with it otherwise, so the image is the same; the file itself goes on to the
sinks (``Frame.camera_jpeg``), which store it instead of encoding the image again, when it
is complete and carries its own Huffman tables (many USB cameras leave them out, as MJPG
allows; such frames are decoded all the same and the sinks encode them).  A backend or
driver that keeps delivering decoded images is read as before.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Protocol

import cv2
import numpy as np

from stream.config import SourceConfig
from stream.errors import ConfigError, NoFramesError, SourceError
from stream.frame import Frame
from stream.sources.images import to_frame_image
from stream.sources.video import is_jpeg_file


class Capture(Protocol):
    """The part of ``cv2.VideoCapture`` this source uses (a fake one in tests)."""

    def isOpened(self) -> bool: ...

    def read(self) -> tuple[bool, object]: ...

    def set(self, prop_id: int, value: float) -> bool: ...

    def get(self, prop_id: int) -> float: ...

    def release(self) -> None: ...


def open_v4l2_capture(device: int | str) -> Capture:
    """Open ``device`` (an index N for /dev/videoN, or a device path) with the V4L2 backend."""
    return cv2.VideoCapture(device, cv2.CAP_V4L2)


def _fourcc_text(code: float) -> str:
    value = int(code)
    return "".join(chr((value >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00") or "unknown"


class V4L2Source:
    """Frames from a live V4L2 camera, with stall detection and reopening.

    The camera is opened and a first frame read in the constructor, so a device that
    cannot be opened or gives nothing fails before the pipeline starts.  ``close`` may
    be called from another thread while ``read`` is waiting; ``read`` then returns
    ``None``.

    Parameters
    ----------
    device : int or str
        ``N`` for ``/dev/videoN``, or a device path such as ``/dev/v4l/by-id/...``.
    uri : str
        What the user passed to ``--source``.
    config : SourceConfig
        Requested format and the stall / reopen timing.
    log : callable
        Receives one-line warnings (format mismatch, stall, reopen).
    capture_factory : callable
        ``capture_factory(device)`` returns an object like ``cv2.VideoCapture``;
        tests pass a fake camera.
    max_repeats : int
        Reads in a row without a new, usable image after which the camera counts as
        stalled even before ``stall_timeout_s``.

    Raises
    ------
    SourceError
        The device exists but cannot be opened (busy, no permission, not a camera).
    NoFramesError
        The device opened but gave no usable frame within ``stall_timeout_s``.
    """

    live = True

    def __init__(self, device: int | str, *, uri: str, config: SourceConfig, log: Callable[[str], None],
                 capture_factory: Callable[[int | str], Capture] = open_v4l2_capture, max_repeats: int = 30) -> None:
        if max_repeats < 1:
            raise ConfigError(f"max_repeats must be >= 1, got {max_repeats!r}")
        self.uri = uri
        self.reopens = 0
        self._device = device
        self._config = config
        self._log = log
        self._capture_factory = capture_factory
        self._max_repeats = max_repeats
        self._closed = threading.Event()
        # Guards the capture: close() may run on another thread while read() is inside it.
        self._lock = threading.Lock()
        self._backoff_s = config.reopen_backoff_s
        self._index = 0
        self._previous_image: np.ndarray | None = None
        self._first_capture_ns: int | None = None
        self._last_timestamp_ns = -1
        self._driver_offset_ns: int | None = None
        self._capture = self._open()
        if self._capture is None:
            raise SourceError(f"camera {uri!r} exists but cannot be opened (busy in another program, no "
                              "permission, or not a capture device); close other camera programs or add "
                              "yourself to the 'video' group")
        self._pending = self._first_frame()

    def _open(self) -> Capture | None:
        capture = self._capture_factory(self._device)
        if not capture.isOpened():
            capture.release()
            return None
        config = self._config
        capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))
        if config.width is not None:
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, config.width)
        if config.height is not None:
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, config.height)
        if config.fps is not None:
            capture.set(cv2.CAP_PROP_FPS, config.fps)
        capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        capture.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, config.stall_timeout_s * 1000.0)
        if self._read_back_format(capture) == "MJPG":
            # The driver's JPEG buffers, decoded in _grab (see the module docstring).
            capture.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        return capture

    def _read_back_format(self, capture: Capture) -> str:
        """Set ``fps`` from what the driver gave and warn about anything not as requested; returns the fourcc."""
        config = self._config
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = capture.get(cv2.CAP_PROP_FPS)
        fourcc = _fourcc_text(capture.get(cv2.CAP_PROP_FOURCC))
        self.fps = float(fps) if math.isfinite(fps) and fps > 0 else config.fps
        mismatches = []
        if fourcc != "MJPG":
            mismatches.append(f"format {fourcc} instead of MJPG")
        if (config.width is not None and width != config.width) or (
                config.height is not None and height != config.height):
            mismatches.append(f"{width}x{height} instead of {config.width or width}x{config.height or height}")
        if config.fps is not None and (self.fps is None or abs(self.fps - config.fps) > 0.5):
            mismatches.append(f"{fps:g} fps instead of {config.fps:g}")
        if mismatches:
            self._log(f"camera {self.uri!r} gave {', '.join(mismatches)}; continuing with what it gave")
        return fourcc

    def _grab(self) -> tuple[bool, np.ndarray | None, float, bytes | None]:
        """One read: (read succeeded, usable image or None, driver time in ms, the camera's JPEG file or None)."""
        with self._lock:
            if self._capture is None:
                return False, None, math.nan, None
            ok, image = self._capture.read()
            driver_ms = self._capture.get(cv2.CAP_PROP_POS_MSEC) if ok else math.nan
        if not ok:
            return False, None, driver_ms, None
        camera_jpeg = None
        if isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim <= 2 and image.size and (
                image.ndim == 1 or image.shape[0] == 1):
            # A raw driver buffer (one row of bytes): a JPEG file, or garbage.
            data = image.tobytes()
            image = cv2.imdecode(image.reshape(-1), cv2.IMREAD_COLOR) if data[:2] == b"\xff\xd8" else None
            camera_jpeg = data if image is not None and is_jpeg_file(data) else None
        return True, to_frame_image(image), driver_ms, camera_jpeg

    def _first_frame(self) -> Frame:
        deadline = time.monotonic() + self._config.stall_timeout_s
        while time.monotonic() < deadline:
            ok, image, driver_ms, camera_jpeg = self._grab()
            if image is not None:
                return self._stamp(image, driver_ms, camera_jpeg)
            if not ok:
                # A camera that just opened may fail its first reads; wait instead of spinning.
                self._closed.wait(min(self._config.reopen_backoff_s, max(0.0, deadline - time.monotonic())))
        self.close()
        raise NoFramesError(f"camera {self.uri!r} opened but gave no usable frame within "
                            f"{self._config.stall_timeout_s:g} s; check the cable and that no other program "
                            "holds it, or raise source.stall_timeout_s")

    def _stamp(self, image: np.ndarray, driver_ms: float, camera_jpeg: bytes | None) -> Frame:
        capture_ns = time.monotonic_ns()
        if self._first_capture_ns is None:
            self._first_capture_ns = capture_ns
        since_first_ns = capture_ns - self._first_capture_ns
        if math.isfinite(driver_ms) and driver_ms > 0.0:
            driver_ns = round(driver_ms * 1e6)
            if self._driver_offset_ns is None:
                # First frame of this open: tie the driver clock to the capture clock.
                self._driver_offset_ns = since_first_ns - driver_ns
            timestamp_ns = driver_ns + self._driver_offset_ns
        else:
            timestamp_ns = since_first_ns
        timestamp_ns = max(timestamp_ns, self._last_timestamp_ns + 1)
        self._last_timestamp_ns = timestamp_ns
        self._previous_image = image
        self._backoff_s = self._config.reopen_backoff_s
        frame = Frame(index=self._index, timestamp_ns=timestamp_ns, image=image, source=self.uri,
                      capture_ns=capture_ns, camera_jpeg=camera_jpeg)
        self._index += 1
        return frame

    def _is_repeat(self, image: np.ndarray) -> bool:
        previous = self._previous_image
        return previous is not None and previous.shape == image.shape and np.array_equal(previous, image)

    def _reopen(self, reason: str) -> None:
        """Release the camera and open it again, backing off; returns early when closed."""
        self._log(f"camera {self.uri!r} {reason}; reopening")
        with self._lock:
            if self._capture is not None:
                self._capture.release()
                self._capture = None
        self._driver_offset_ns = None
        self._previous_image = None
        while not self._closed.wait(self._backoff_s):
            self._backoff_s = min(2.0 * self._backoff_s, 8.0 * self._config.reopen_backoff_s)
            capture = self._open()
            if capture is None:
                continue
            with self._lock:
                if self._closed.is_set():
                    capture.release()
                    return
                self._capture = capture
            self.reopens += 1
            self._log(f"camera {self.uri!r} reopened")
            return

    def read(self) -> Frame | None:
        """Return the newest frame, reopening a stalled camera; ``None`` once closed."""
        if self._pending is not None:
            frame, self._pending = self._pending, None
            return frame
        last_new = time.monotonic()
        unusable = 0
        while not self._closed.is_set():
            ok, image, driver_ms, camera_jpeg = self._grab()
            if self._closed.is_set():
                return None
            if not ok:
                self._reopen("read failed (unplugged, or no frame within the read timeout)")
                last_new, unusable = time.monotonic(), 0
                continue
            if image is not None and not self._is_repeat(image):
                return self._stamp(image, driver_ms, camera_jpeg)
            unusable += 1
            stalled_s = time.monotonic() - last_new
            if unusable >= self._max_repeats or stalled_s > self._config.stall_timeout_s:
                self._reopen(f"gave no new usable image for {unusable} reads ({stalled_s:.1f} s)")
                last_new, unusable = time.monotonic(), 0
        return None

    def close(self) -> None:
        """Stop reading and release the camera; safe to call from another thread, idempotent."""
        self._closed.set()
        with self._lock:
            if self._capture is not None:
                self._capture.release()
                self._capture = None
        self._pending = None
