"""What an oralstream MCAP recording holds: topics, schemas and their encoders/decoders.

Shared by the MCAP sink (writing), the replay source (reading) and the ``inspect`` /
``recover`` tools, so a topic name or an encoding is defined once.

Topics, one message per frame each, ``log_time = publish_time = frame.timestamp_ns``:

========================  ============================  ==================================
topic                     schema (encoding)             content
========================  ============================  ==================================
``/camera/image``         foxglove.CompressedImage      the input frame, JPEG (or PNG for a
                          (protobuf)                    lossless recording)
``/sfs/depth``            foxglove.RawImage (protobuf)  normalized depth at SFS's working
                                                        size, ``16UC1``: 0 where there is
                                                        no estimate, else 1 + depth x
                                                        levels (:data:`DEPTH_LEVELS`, in the
                                                        channel's metadata)
``/camera/calibration``   foxglove.CameraCalibration    the camera's pinhole at the input
                          (protobuf)                    size (Foxglove projects
                                                        ``/camera/image`` with it)
``/sfs/depth/calibration`` foxglove.CameraCalibration   the same camera at the depth's
                          (protobuf)                    size (its own fx, fy, cx, cy)
``/nav/command``          oralstream.NavCommand (json)  :class:`nav.command.NavCommand`;
                                                        only frames that have one
``/pipeline/latency``     oralstream.PipelineLatency    per-stage wall time and the
                          (json)                        capture-to-sink latency
========================  ============================  ==================================
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp

from nav.command import REASONS, NavCommand
from stream.errors import StreamError

TOPIC_IMAGE = "/camera/image"
TOPIC_DEPTH = "/sfs/depth"
TOPIC_NAV = "/nav/command"
TOPIC_LATENCY = "/pipeline/latency"
TOPIC_CAMERA_CALIBRATION = "/camera/calibration"
TOPIC_DEPTH_CALIBRATION = "/sfs/depth/calibration"

#: ``frame_id`` of the camera's optical frame in every image message.
CAMERA_FRAME_ID = "camera"
NAV_SCHEMA_NAME = "oralstream.NavCommand"
LATENCY_SCHEMA_NAME = "oralstream.PipelineLatency"
#: CompressedImage formats this module writes and reads back.
IMAGE_FORMATS = ("jpeg", "png")
#: Foxglove's encoding of a single-channel 16-bit image (little-endian), which ``/sfs/depth`` uses.
DEPTH_ENCODING = "16UC1"
#: Older recordings' depth: float32, NaN without estimate, at the input size; still read.
DEPTH_ENCODING_FLOAT = "32FC1"
#: A stored depth pixel ``v`` is ``(v - 1) / levels`` of the normalized range, 0 none, where
#: ``levels`` is the depth channel's :data:`DEPTH_LEVELS_KEY` metadata.  Written: 10 bits, a step
#: of 9.8e-4, 1/100 of a contour level of the default 10 and ~1/60 of the default model's RMSE
#: against truth on the rendered elbows (README, Accuracy).  Measured side by side on bench_perf's
#: ratio clip (benchmarks/bench_depth_storage.py): 30.4 KiB a frame against 39.5 at 12 bits and
#: 45.9 at 16 (zstd chunks, the same writer CPU), and the stored depth's Pearson r against the
#: renderer's truth 0.9725 at 10, 12 bits and float alike (to 4 decimals).
DEPTH_LEVELS = 1023
#: Key of the ``/sfs/depth`` channel's metadata that states its ``levels`` (decimal).
DEPTH_LEVELS_KEY = "depth_levels"
#: The levels of recordings written before the channel stated them (12 bits).
LEGACY_DEPTH_LEVELS = 4095
#: Levels a reader accepts: at least 1 bit, and 0 plus ``levels + 1`` codes fit in 16 bits.
MAX_DEPTH_LEVELS = 65534

_JSON_TYPES: dict[type, dict[str, Any]] = {
    bool: {"type": "boolean"},
    int: {"type": "integer"},
    # NavCommand.to_json_dict writes NaN as null: JSON has no NaN.
    float: {"type": ["number", "null"]},
    str: {"type": "string"},
    # NavCommand.outline: the chosen lumen region's outline, (x, y) points in normalized image coordinates.
    tuple[tuple[float, float], ...]: {"type": "array", "maxItems": 32,
                                      "items": {"type": "array", "items": {"type": "number"},
                                                "minItems": 2, "maxItems": 2}},
}


class McapCodecError(StreamError, ValueError):
    """A frame's data cannot be encoded to, or decoded from, its MCAP message."""


def nav_json_schema() -> dict[str, Any]:
    """JSON schema of ``/nav/command``, generated from :class:`NavCommand`'s fields.

    Generated rather than written out so a field the navigation stage adds appears in
    the schema without a second edit here.
    """
    hints = typing.get_type_hints(NavCommand)
    properties = {}
    for field in dataclasses.fields(NavCommand):
        annotation = hints[field.name]
        if annotation not in _JSON_TYPES:
            raise TypeError(f"NavCommand.{field.name} has type {annotation!r}, which has no JSON schema mapping; "
                            f"add it to stream.mcap_schema._JSON_TYPES")
        properties[field.name] = dict(_JSON_TYPES[annotation])
    properties["reason"]["enum"] = list(REASONS)
    return {
        "title": NAV_SCHEMA_NAME,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


def latency_json_schema() -> dict[str, Any]:
    """JSON schema of ``/pipeline/latency``."""
    return {
        "title": LATENCY_SCHEMA_NAME,
        "type": "object",
        "properties": {
            "frame": {"type": "integer"},
            "timestamp_ns": {"type": "integer"},
            "stages_ms": {"type": "object", "additionalProperties": {"type": "number"}},
            "latency_ms": {"type": ["number", "null"]},
        },
        "required": ["frame", "timestamp_ns", "stages_ms", "latency_ms"],
    }


def _timestamp(timestamp_ns: int) -> Timestamp:
    seconds, nanos = divmod(int(timestamp_ns), 1_000_000_000)
    return Timestamp(seconds=seconds, nanos=nanos)


def compress_image(image: np.ndarray, *, image_format: str = "jpeg", jpeg_quality: int = 90) -> bytes:
    """Compress an input frame to the bytes of a JPEG or PNG file.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) uint8 BGR, or (H, W) uint8 or uint16 gray
        The frame as the source delivered it.
    image_format : {"jpeg", "png"}
        ``"png"`` is lossless (uint16 kept as is); ``"jpeg"`` stores uint16 gray as its
        top 8 bits, since baseline JPEG has no 16-bit mode.
    jpeg_quality : int
        1..100, used for ``"jpeg"`` only.
    """
    if image_format not in IMAGE_FORMATS:
        raise McapCodecError(f"image format must be one of {', '.join(IMAGE_FORMATS)}; got {image_format!r}")
    gray = image.ndim == 2
    if not (image.size and (gray or (image.ndim == 3 and image.shape[2] == 3))
            and (image.dtype == np.uint8 or (gray and image.dtype == np.uint16))):
        raise McapCodecError(f"cannot store a {image.shape} {image.dtype} image; pass (H, W, 3) uint8 BGR or "
                             f"(H, W) uint8/uint16 gray")
    if image.dtype == np.uint16 and image_format == "jpeg":
        image = (image >> 8).astype(np.uint8)
    if image_format == "jpeg":
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise McapCodecError(f"OpenCV could not encode a {image.shape} {image.dtype} image as {image_format}")
    return encoded.tobytes()


def image_message(data: bytes, *, timestamp_ns: int, image_format: str = "jpeg") -> CompressedImage:
    """Wrap the bytes of a compressed frame (:func:`compress_image`) into a ``foxglove.CompressedImage``."""
    return CompressedImage(timestamp=_timestamp(timestamp_ns), frame_id=CAMERA_FRAME_ID, data=data,
                           format=image_format)


def encode_image(image: np.ndarray, *, timestamp_ns: int, image_format: str = "jpeg",
                 jpeg_quality: int = 90) -> CompressedImage:
    """Compress an input frame into a ``foxglove.CompressedImage`` (see :func:`compress_image`)."""
    return image_message(compress_image(image, image_format=image_format, jpeg_quality=jpeg_quality),
                         timestamp_ns=timestamp_ns, image_format=image_format)


def decode_image(message: CompressedImage) -> np.ndarray:
    """Decode a ``foxglove.CompressedImage`` back to the array :func:`encode_image` took.

    Returns
    -------
    ndarray, shape (H, W, 3) uint8 BGR, or (H, W) uint8/uint16 gray
    """
    if message.format not in IMAGE_FORMATS:
        raise McapCodecError(f"CompressedImage format {message.format!r} is not supported; "
                              f"supported: {', '.join(IMAGE_FORMATS)}")
    image = cv2.imdecode(np.frombuffer(message.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise McapCodecError(f"the {len(message.data)}-byte {message.format} payload does not decode; "
                              f"the message is damaged")
    return image


def depth_channel_metadata(levels: int = DEPTH_LEVELS) -> dict[str, str]:
    """The ``/sfs/depth`` channel's metadata: the levels its pixels count in."""
    return {DEPTH_LEVELS_KEY: str(levels)}


def depth_levels(metadata: Mapping[str, str]) -> int:
    """The levels of a ``/sfs/depth`` channel from its metadata; :data:`LEGACY_DEPTH_LEVELS` without the key.

    Raises
    ------
    McapCodecError
        The key holds anything but an integer in 1..:data:`MAX_DEPTH_LEVELS`.
    """
    text = metadata.get(DEPTH_LEVELS_KEY)
    if text is None:
        return LEGACY_DEPTH_LEVELS
    try:
        levels = int(text)
    except ValueError:
        levels = 0
    if not 1 <= levels <= MAX_DEPTH_LEVELS:
        raise McapCodecError(f"the {TOPIC_DEPTH} channel's {DEPTH_LEVELS_KEY!r} metadata must be an integer in "
                             f"1..{MAX_DEPTH_LEVELS}, got {text!r}; the recording is damaged")
    return levels


def encode_depth(depth: np.ndarray, *, timestamp_ns: int, levels: int = DEPTH_LEVELS) -> RawImage:
    """A normalized depth map as a ``foxglove.RawImage``, ``16UC1`` (see :data:`DEPTH_LEVELS`).

    Parameters
    ----------
    depth : ndarray, shape (H, W) float
        Relative depth in [0, 1], NaN where there is no estimate (stored as 0).
    timestamp_ns : int
        The frame's media time.
    levels : int
        Steps of the normalized range; the channel's metadata must state the same
        (:func:`depth_channel_metadata`).

    Returns
    -------
    RawImage
        ``step = 2 * W``; :func:`decode_depth` reads it back to within half a level.
    """
    if depth.ndim != 2:
        raise McapCodecError(f"depth must be a 2-D (H, W) array, got shape {depth.shape}")
    if not 1 <= levels <= MAX_DEPTH_LEVELS:
        raise McapCodecError(f"depth levels must be in 1..{MAX_DEPTH_LEVELS}, got {levels!r}")
    height, width = depth.shape
    scaled = np.ascontiguousarray(depth, dtype=np.float32) * np.float32(levels)
    # NaN becomes -1 before the shift, so no estimate lands on 0; the clip guards the range.
    cv2.patchNaNs(scaled, -1.0)
    np.clip(scaled, -1.0, levels, out=scaled)
    pixels = (np.rint(scaled) + 1.0).astype("<u2")
    return RawImage(timestamp=_timestamp(timestamp_ns), frame_id=CAMERA_FRAME_ID, width=width, height=height,
                    encoding=DEPTH_ENCODING, step=2 * width, data=pixels.tobytes())


def decode_depth(message: RawImage, *, levels: int) -> np.ndarray:
    """Unpack ``/sfs/depth``: a ``16UC1`` ``foxglove.RawImage``, or an older recording's ``32FC1``.

    Parameters
    ----------
    message : RawImage
    levels : int
        The channel's levels (:func:`depth_levels` of its metadata).

    Returns
    -------
    ndarray, shape (H, W) float32
        Normalized depth, NaN where there is no estimate, at the stored size.
    """
    if message.encoding == DEPTH_ENCODING:
        rows = np.frombuffer(message.data, dtype="<u2").reshape(message.height, message.step // 2)
        values = rows[:, : message.width].astype(np.float32)
        depth = (values - np.float32(1.0)) * np.float32(1.0 / levels)
        depth[values == 0] = np.nan
        return depth
    if message.encoding == DEPTH_ENCODING_FLOAT:
        rows = np.frombuffer(message.data, dtype="<f4").reshape(message.height, message.step // 4)
        return rows[:, : message.width].astype(np.float32)
    raise McapCodecError(f"depth RawImage encoding must be {DEPTH_ENCODING!r} (or {DEPTH_ENCODING_FLOAT!r} of "
                         f"older recordings), got {message.encoding!r}")


def calibration_message(pinhole: tuple[float, float, float, float], *, width: int, height: int,
                        timestamp_ns: int) -> CameraCalibration:
    """A ``foxglove.CameraCalibration`` of an undistorted pinhole ``(fx, fy, cx, cy)`` (pixels of width x height)."""
    fx, fy, cx, cy = (float(v) for v in pinhole)
    return CameraCalibration(timestamp=_timestamp(timestamp_ns), frame_id=CAMERA_FRAME_ID, width=width,
                             height=height, distortion_model="plumb_bob", D=[0.0] * 5,
                             K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                             R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                             P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])


def encode_json(payload: Mapping[str, Any]) -> bytes:
    """Serialize a JSON message; NaN is refused (it is not JSON), so encoders map it to null."""
    return json.dumps(payload, allow_nan=False, separators=(",", ":")).encode("utf-8")


def nav_payload(nav: NavCommand) -> dict[str, Any]:
    """The ``/nav/command`` message for one frame's command."""
    return nav.to_json_dict()


def latency_payload(*, frame: int, timestamp_ns: int, timings_ns: Mapping[str, int],
                    latency_ms: float | None) -> dict[str, Any]:
    """The ``/pipeline/latency`` message: stage wall times and capture-to-sink latency in ms."""
    return {
        "frame": int(frame),
        "timestamp_ns": int(timestamp_ns),
        "stages_ms": {name: ns / 1e6 for name, ns in timings_ns.items()},
        "latency_ms": latency_ms,
    }
