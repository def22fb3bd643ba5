"""``--mcap PATH``: record every frame's image, depth, command and latency to an MCAP file.

The file opens as is in Foxglove: the images use Foxglove's well-known protobuf
schemas, the command and latency are JSON with a JSON schema (topics and encodings:
:mod:`stream.mcap_schema`).

Crash safety comes from chunking by media time: a chunk's records are compressed as they
arrive, and the chunk is written and flushed to the OS once a frame is
:data:`CHUNK_SPAN_NS` later than its first, so a process that dies loses at most the
open chunk, about one second; everything before it reads back with a front-to-back
(non-seeking) reader.  A fixed byte ``chunk_size`` would not bound that loss: a byte
bound tuned for one image size is minutes of data at another.

Chunks are zstd (the library's default): with ``/sfs/depth`` stored at the working size as
10-bit ``16UC1`` (:mod:`stream.mcap_schema`), zstd finds what lz4 cannot in those bits, a
fifth fewer bytes for about a millisecond more writer CPU per 640x480 frame (measured at 12
bits; README, MCAP topics).  Readers accept both.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message as ProtobufMessage
from mcap.records import Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from stream.errors import SinkError
from stream.frame import Frame
from stream.mcap_schema import (
    LATENCY_SCHEMA_NAME,
    NAV_SCHEMA_NAME,
    TOPIC_CAMERA_CALIBRATION,
    TOPIC_DEPTH,
    TOPIC_DEPTH_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
    McapCodecError,
    calibration_message,
    depth_channel_metadata,
    encode_depth,
    encode_json,
    image_message,
    latency_json_schema,
    latency_payload,
    nav_json_schema,
    nav_payload,
)
from stream.sinks.jpeg import JpegCache
from stream.sinks.writer import BackgroundWriter, WriterStats, latency_ms

#: Media time covered by one chunk: the most a crash can lose.
CHUNK_SPAN_NS = 1_000_000_000
#: Uncompressed bytes of a chunk, only a guard against memory growth for very large frames.
CHUNK_SIZE_LIMIT = 256 * 1024 * 1024

#: A message ready to write: a protobuf message, a JSON object, or its serialized bytes in pieces.
Payload = ProtobufMessage | Mapping[str, Any] | Sequence[bytes | memoryview]


def _topic_schema(topic: str) -> tuple[Schema, str]:
    """The schema record (id 0, set on registration) and message encoding of one of oralstream's topics."""
    protobuf = {TOPIC_IMAGE: CompressedImage, TOPIC_DEPTH: RawImage, TOPIC_CAMERA_CALIBRATION: CameraCalibration,
                TOPIC_DEPTH_CALIBRATION: CameraCalibration}.get(topic)
    if protobuf is not None:
        return Schema(id=0, name=protobuf.DESCRIPTOR.full_name, encoding=SchemaEncoding.Protobuf,
                      data=build_file_descriptor_set(protobuf).SerializeToString()), MessageEncoding.Protobuf
    json_schemas = {TOPIC_NAV: (NAV_SCHEMA_NAME, nav_json_schema), TOPIC_LATENCY: (LATENCY_SCHEMA_NAME,
                                                                                   latency_json_schema)}
    if topic not in json_schemas:
        raise ValueError(f"topic {topic!r} is not one of oralstream's ({TOPIC_IMAGE}, {TOPIC_DEPTH}, {TOPIC_NAV}, "
                         f"{TOPIC_LATENCY}, {TOPIC_CAMERA_CALIBRATION}, {TOPIC_DEPTH_CALIBRATION}); "
                         "see stream.mcap_schema")
    name, schema = json_schemas[topic]
    return Schema(id=0, name=name, encoding=SchemaEncoding.JSONSchema,
                  data=json.dumps(schema()).encode("utf-8")), MessageEncoding.JSON


class FrameWriter:
    """Synchronous writer of oralstream topics into one MCAP stream: ``mcap.writer.Writer``, chunked by media time.

    The library's writer with its byte-size chunking turned off: the chunk in progress is
    finished (``Writer.flush()``, which also flushes the stream to the OS) before a frame
    :data:`CHUNK_SPAN_NS` later than the chunk's first, so a crash loses at most that second.
    Schemas and channels are registered on first use, inside the chunk that first needs
    them, so a file holds only the topics written to it (a raw recording has
    ``/camera/image`` alone) and a front-to-back reader meets each before its messages.
    (It replaced the project's own streaming chunk writer once depth was stored at the
    working size, when the library measured cheaper: ``benchmarks/bench_perf.py --only writer``.)

    Parameters
    ----------
    output : binary file object
        Open for writing; needs ``write`` and ``flush``.  Not closed here.
    chunk_span_ns : int
        Finish the open chunk before a frame this much later than the chunk's first.
    compression : CompressionType
        Of the chunks (see the module docstring).
    """

    def __init__(self, output: BinaryIO, *, chunk_span_ns: int = CHUNK_SPAN_NS,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        if chunk_span_ns <= 0:
            raise ValueError(f"chunk_span_ns must be > 0, got {chunk_span_ns!r}")
        self._chunk_span_ns = chunk_span_ns
        # Chunks close on media time only; the size bound is a guard against memory growth.
        self._writer = Writer(output, chunk_size=CHUNK_SIZE_LIMIT, compression=compression)
        self._writer.start(profile="", library="oralstream")
        self._channels: dict[str, int] = {}
        self._chunk_start_ns: int | None = None

    def _channel_id(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema, message_encoding = _topic_schema(topic)
            schema_id = self._writer.register_schema(schema.name, schema.encoding, schema.data)
            # The depth channel states its levels, so a reader decodes any version's depth.
            metadata = depth_channel_metadata() if topic == TOPIC_DEPTH else {}
            channel_id = self._channels[topic] = self._writer.register_channel(topic, message_encoding, schema_id,
                                                                               metadata)
        return channel_id

    def write_messages(self, timestamp_ns: int, messages: Mapping[str, Payload], *, sequence: int = 0) -> None:
        """Write one frame's messages, ``{topic: message}``, at ``timestamp_ns``; they land in one chunk.

        A message is a protobuf message, a JSON object (dict), or the serialized message
        in pieces.
        """
        if not messages:
            return
        # Serialize (and refuse an unknown topic) before writing anything of the frame.
        encoded = [(self._channel_id(topic), _serialized(message)) for topic, message in messages.items()]
        if self._chunk_start_ns is not None and timestamp_ns - self._chunk_start_ns >= self._chunk_span_ns:
            self._writer.flush()
            self._chunk_start_ns = None
        if self._chunk_start_ns is None:
            self._chunk_start_ns = timestamp_ns
        for channel_id, data in encoded:
            self._writer.add_message(channel_id, log_time=timestamp_ns, publish_time=timestamp_ns, data=data,
                                     sequence=sequence)

    def finish(self) -> None:
        """Finish the open chunk and write the summary (schemas, channels, statistics, indexes) and footer."""
        self._writer.finish()


def _serialized(message: Payload) -> bytes:
    """The bytes of one message as they go into the file."""
    if isinstance(message, Mapping):
        return encode_json(message)
    if isinstance(message, ProtobufMessage):
        return message.SerializeToString()
    return b"".join(bytes(piece) for piece in message)


def frame_messages(frame: Frame, *, arrival_ns: int, jpeg: JpegCache) -> dict[str, Payload]:
    """Encode everything ``frame`` carries into ``{topic: message}`` (``/nav/command`` only with a command)."""
    messages: dict[str, Payload] = {
        TOPIC_IMAGE: image_message(jpeg.jpeg(frame), timestamp_ns=frame.timestamp_ns),
    }
    depth = frame.depth
    if depth is not None:
        # Stored at SFS's working size: no upsampled copy (34x the JPEG's bytes at 640x480 as float32).
        messages[TOPIC_DEPTH] = encode_depth(depth.work_depth, timestamp_ns=frame.timestamp_ns)
        # The two pinholes with every frame, so a reader that seeks anywhere has them (~0.2 KiB each).
        for topic, pinhole, (height, width) in ((TOPIC_CAMERA_CALIBRATION, depth.intrinsics, depth.input_shape),
                                                (TOPIC_DEPTH_CALIBRATION, depth.work_intrinsics, depth.work_shape)):
            if pinhole is not None:
                messages[topic] = calibration_message(pinhole, width=width, height=height,
                                                      timestamp_ns=frame.timestamp_ns)
    if frame.nav is not None:
        messages[TOPIC_NAV] = nav_payload(frame.nav)
    messages[TOPIC_LATENCY] = latency_payload(frame=frame.index, timestamp_ns=frame.timestamp_ns,
                                              timings_ns=frame.timings_ns,
                                              latency_ms=latency_ms(frame, arrival_ns))
    return messages


class McapSink:
    """Write frames to an MCAP file from a background thread.

    Parameters
    ----------
    output : str, Path or binary file object
        A path is opened (truncated) here and closed at :meth:`close`; a file object
        is written to and left open.
    log : callable (str) -> None
        Receives one line per problem and the final counts when frames were lost.
    jpeg_quality : int
        Quality of ``/camera/image``.
    queue_size : int
        Frames that may wait for the writer thread.
    drop_when_full : bool
        Drop and count frames that find the queue full (a live source) instead of making
        ``write`` wait (a file or replay, which must never lose a frame).
    jpeg : JpegCache or None
        Shared with the other sinks so each frame is encoded once (its quality then
        overrides ``jpeg_quality``); None makes the sink its own.
    """

    name = "mcap"

    def __init__(self, output: str | Path | BinaryIO, *, log: Callable[[str], None], jpeg_quality: int = 90,
                 queue_size: int = 32, drop_when_full: bool = False, jpeg: JpegCache | None = None) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise SinkError(f"jpeg_quality must be in [1, 100], got {jpeg_quality!r}")
        self._jpeg = jpeg if jpeg is not None else JpegCache(quality=jpeg_quality)
        if isinstance(output, str | Path):
            label = str(output)
            try:
                self._file: BinaryIO | None = open(output, "wb")  # closed by _finish on the writer thread
            except OSError as exc:
                raise SinkError(f"cannot create MCAP file {label!r}: {exc.strerror}; pass --mcap a path in a "
                                f"writable folder") from exc
            stream: BinaryIO = self._file
        else:
            label, self._file, stream = getattr(output, "name", "<stream>"), None, output
        self.path = label
        try:
            self._frame_writer = FrameWriter(stream)
        except OSError as exc:
            self._close_file()
            raise SinkError(f"cannot write MCAP file {label!r}: {exc}; check the disk and the path") from exc
        self._writer = BackgroundWriter(f"mcap {label}", self._handle, finish=self._finish, log=log,
                                        fatal=(OSError,), transient=(McapCodecError,), queue_size=queue_size,
                                        drop_when_full=drop_when_full)

    def write(self, frame: Frame) -> None:
        """Queue ``frame`` (encoding and I/O run on the writer thread); waits only for a full queue."""
        self._writer.submit(frame)

    def close(self) -> None:
        """Write what is queued, finalize the file and close it; idempotent."""
        self._writer.close()

    def stats(self) -> WriterStats:
        """Frames written, dropped for a full queue, and lost to errors so far."""
        return self._writer.stats()

    def _handle(self, frame: Frame, arrival_ns: int) -> None:
        # Encode every message before writing any, so a frame that fails to encode
        # leaves no partial frame in the file.
        messages = frame_messages(frame, arrival_ns=arrival_ns, jpeg=self._jpeg)
        self._frame_writer.write_messages(frame.timestamp_ns, messages, sequence=frame.index)

    def _finish(self) -> None:
        try:
            self._frame_writer.finish()
        finally:
            self._close_file()

    def _close_file(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            file.close()
