"""The JPEG cache the sinks share: one encoding per frame, bounded, the same bytes as a fresh encoding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stream.mcap_schema import compress_image
from stream.sinks.jpeg import JpegCache
from tests.stream.test_mcap_sink import make_frames


def test_a_frame_is_encoded_once_and_decodes_to_its_image() -> None:
    cache = JpegCache(quality=90)
    frame = make_frames(1)[0]
    first = cache.jpeg(frame)
    assert cache.jpeg(frame) is first
    assert first == compress_image(frame.image, jpeg_quality=90)
    decoded = cv2.imdecode(np.frombuffer(first, np.uint8), cv2.IMREAD_COLOR)
    # JPEG at quality 90 of a smooth 8-bit image: within a few grey levels on average.
    assert np.abs(decoded.astype(int) - frame.image.astype(int)).mean() < 3.0


def test_only_the_newest_frames_are_kept() -> None:
    cache = JpegCache(quality=80, capacity=3)
    frames = make_frames(5)
    first = cache.jpeg(frames[0])
    for frame in frames[1:4]:
        cache.jpeg(frame)
    again = cache.jpeg(frames[0])  # forgotten after three newer frames: encoded anew
    assert again is not first and again == first
    newest = cache.jpeg(frames[3])
    assert cache.jpeg(frames[3]) is newest


@pytest.mark.parametrize("quality", [0, 101])
def test_quality_out_of_range_is_refused(quality: int) -> None:
    with pytest.raises(ValueError, match="quality"):
        JpegCache(quality=quality)


def test_capacity_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="capacity"):
        JpegCache(quality=90, capacity=0)


def test_a_frame_with_its_camera_jpeg_is_stored_as_those_bytes() -> None:
    frame = make_frames(1)[0]
    camera_jpeg = compress_image(frame.image, jpeg_quality=75)  # as a camera would have sent it
    assert JpegCache(quality=90).jpeg(frame.with_(camera_jpeg=camera_jpeg)) is camera_jpeg


def test_camera_jpeg_encode_mode_encodes_even_a_frame_that_has_its_own() -> None:
    # SinkConfig.camera_jpeg = "encode": the camera's JPEG (here a quality-30 one) is not kept; the frame
    # is encoded at the configured quality, so the stored bytes differ and decode close to the image.
    frame = make_frames(1)[0]
    camera_jpeg = compress_image(frame.image, jpeg_quality=30)
    stored = JpegCache(quality=95, use_camera_jpeg=False).jpeg(frame.with_(camera_jpeg=camera_jpeg))
    assert stored != camera_jpeg and stored == compress_image(frame.image, jpeg_quality=95)
    decoded = cv2.imdecode(np.frombuffer(stored, np.uint8), cv2.IMREAD_UNCHANGED)
    assert cv2.absdiff(decoded, frame.image).mean() < cv2.absdiff(
        cv2.imdecode(np.frombuffer(camera_jpeg, np.uint8), cv2.IMREAD_UNCHANGED), frame.image).mean()


def test_camera_jpeg_mode_is_checked() -> None:
    from stream.config import SinkConfig
    from stream.errors import ConfigError

    assert SinkConfig(camera_jpeg="encode").camera_jpeg == "encode"
    with pytest.raises(ConfigError, match=r"sinks\.camera_jpeg must be one of 'source', 'encode', got 'raw'"):
        SinkConfig(camera_jpeg="raw")
