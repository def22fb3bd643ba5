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

Chunks are zstd (the library's default).  With ``/sfs/depth`` stored at the working size as
12-bit ``16UC1`` (:mod:`stream.mcap_schema`), zstd finds what lz4 cannot in those bits: on 30
distinct rendered 640x480 frames 58.1 KiB a frame (2.65x the camera JPEG) against lz4's 71.5
(3.26x), for 1.5 ms of writer CPU per frame against 0.5 (the JPEG, shared with the Rerun sink,
not counted).  When depth was float32 at the input size lz4 had won (1.9 against 7.2 ms).
Readers accept both.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO, Protocol

import lz4.frame
import zstandard
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message as ProtobufMessage
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, CompressionType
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
#: A message record's opcode, length, channel id, sequence, log time and publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
#: Bytes of a message record's fields before its data (the record length counts those and the data).
_MESSAGE_HEAD_FIELDS = _MESSAGE_HEAD.size - 9
#: A chunk record's opcode, length, start and end time, uncompressed size and CRC.
_CHUNK_HEAD = struct.Struct("<BQQQQI")
_FOOTER_HEAD = struct.Struct("<BQQQ")
_COMPRESSION_NAMES = {CompressionType.LZ4: "lz4", CompressionType.ZSTD: "zstd", CompressionType.NONE: ""}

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


class _Compressor(Protocol):
    def compress(self, data: bytes | memoryview) -> bytes: ...

    def flush(self) -> bytes: ...


class _Uncompressed:
    """Stands in for a compressor when chunks are stored as they are."""

    def compress(self, data: bytes | memoryview) -> bytes:
        return bytes(data)

    def flush(self) -> bytes:
        return b""


def _compressor(compression: CompressionType) -> tuple[_Compressor, bytes]:
    """A streaming compressor for one chunk, and the bytes it starts with."""
    if compression == CompressionType.LZ4:
        lz4_stream = lz4.frame.LZ4FrameCompressor()
        return lz4_stream, lz4_stream.begin()
    if compression == CompressionType.ZSTD:
        return zstandard.ZstdCompressor().compressobj(), b""
    return _Uncompressed(), b""


class _OpenChunk:
    """The chunk being filled: records are compressed and checksummed as they arrive.

    Streaming the records through the compressor, rather than gathering a second of
    frames (~37 MB at 640x480) and compressing it at the end as ``mcap.writer.Writer``
    does, saves two copies of every byte and spreads the compression over the frames.
    """

    def __init__(self, compression: CompressionType, start_ns: int) -> None:
        self.compression = compression
        self._compressor, first = _compressor(compression)
        self.compressed: list[bytes] = [first] if first else []
        self.start_ns = start_ns
        self.end_ns = start_ns
        self.size = 0
        self.crc = 0
        #: ``{channel_id: [(log_time, offset of the message record in the uncompressed data)]}``.
        self.message_index: dict[int, list[tuple[int, int]]] = {}

    def add(self, data: bytes | memoryview) -> None:
        self.crc = zlib.crc32(data, self.crc)
        self.size += len(data)
        compressed = self._compressor.compress(data)
        if compressed:
            self.compressed.append(compressed)

    def add_message(self, channel_id: int, log_time: int, sequence: int, pieces: Sequence[bytes | memoryview]) -> None:
        self.message_index.setdefault(channel_id, []).append((log_time, self.size))
        self.start_ns, self.end_ns = min(self.start_ns, log_time), max(self.end_ns, log_time)
        self.add(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_HEAD_FIELDS + sum(len(piece) for piece in pieces),
                                    channel_id, sequence, log_time, log_time))
        for piece in pieces:
            self.add(piece)

    def close(self) -> None:
        tail = self._compressor.flush()
        if tail:
            self.compressed.append(tail)


class FrameWriter:
    """Synchronous writer of oralstream topics into one MCAP stream.

    The file is what ``mcap.writer.Writer`` makes (chunks with message indexes, a summary
    of schemas, channels, statistics and chunk indexes, summary offsets, CRCs of each
    chunk and of the summary), written here because that writer gathers each chunk's
    records in memory and copies them twice more around the compression: streaming them
    instead, a 640x480 frame costs the sink 3.0 ms of CPU rather than 4.7 (JPEG
    included), a 1280x720 one 7.9 rather than 14.4.  Schemas and
    channels are registered on first use, inside the chunk that first needs them, so a
    file holds only the topics written to it (a raw recording has ``/camera/image``
    alone) and a front-to-back reader meets each before its messages.

    Parameters
    ----------
    output : binary file object
        Open for writing; needs ``write``, ``tell`` and ``flush``.  Not closed here.
    chunk_span_ns : int
        Close the open chunk before a frame this much later than the chunk's first.
    compression : CompressionType
        Of the chunks (see the module docstring).
    """

    def __init__(self, output: BinaryIO, *, chunk_span_ns: int = CHUNK_SPAN_NS,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        if chunk_span_ns <= 0:
            raise ValueError(f"chunk_span_ns must be > 0, got {chunk_span_ns!r}")
        # A raw stream gets a buffer so small records do not each become a system call.
        self._stream = io.BufferedWriter(output) if isinstance(output, io.RawIOBase) else output
        self._chunk_span_ns = chunk_span_ns
        self._compression = compression
        self._chunk: _OpenChunk | None = None
        self._schemas: list[Schema] = []
        self._channels: dict[str, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._statistics = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                      metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                      channel_message_counts={})
        self._stream.write(MCAP0_MAGIC)
        self._write_records([Header(profile="", library="oralstream")])

    def _write_records(self, records: Sequence[Any]) -> int:
        """Write ``records`` (of :mod:`mcap.records`) outside any chunk; returns their length in bytes."""
        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        data = builder.end()
        self._stream.write(data)
        return len(data)

    def _channel_id(self, topic: str, chunk: _OpenChunk) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema, message_encoding = _topic_schema(topic)
            schema.id = len(self._schemas) + 1
            channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                              schema_id=schema.id, metadata={})
            builder = RecordBuilder()
            schema.write(builder)
            channel.write(builder)
            chunk.add(builder.end())
            self._schemas.append(schema)
            self._channels[topic] = channel
        return channel.id

    def write_messages(self, timestamp_ns: int, messages: Mapping[str, Payload], *, sequence: int = 0) -> None:
        """Write one frame's messages, ``{topic: message}``, at ``timestamp_ns``; they land in one chunk.

        A message is a protobuf message, a JSON object (dict), or the serialized message
        in pieces (e.g. :func:`stream.mcap_schema.encode_depth`'s).
        """
        if not messages:
            return
        chunk = self._chunk
        if chunk is not None and (timestamp_ns - chunk.start_ns >= self._chunk_span_ns
                                  or chunk.size >= CHUNK_SIZE_LIMIT):
            self._close_chunk()
            chunk = None
        if chunk is None:
            chunk = self._chunk = _OpenChunk(self._compression, timestamp_ns)
        for topic, message in messages.items():
            if isinstance(message, Mapping):
                pieces: Sequence[bytes | memoryview] = (encode_json(message),)
            elif isinstance(message, ProtobufMessage):
                pieces = (message.SerializeToString(),)
            else:
                pieces = message
            channel_id = self._channel_id(topic, chunk)
            chunk.add_message(channel_id, timestamp_ns, sequence, pieces)
            self._count_message(channel_id, timestamp_ns)

    def _count_message(self, channel_id: int, log_time: int) -> None:
        statistics = self._statistics
        if statistics.message_count == 0:
            statistics.message_start_time = statistics.message_end_time = log_time
        statistics.message_start_time = min(statistics.message_start_time, log_time)
        statistics.message_end_time = max(statistics.message_end_time, log_time)
        statistics.message_count += 1
        counts = statistics.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1

    def _close_chunk(self) -> None:
        """Write the open chunk and its message indexes, and flush them to the OS."""
        chunk, self._chunk = self._chunk, None
        if chunk is None:
            return
        chunk.close()
        name = _COMPRESSION_NAMES[chunk.compression].encode()
        compressed_size = sum(len(part) for part in chunk.compressed)
        head = (_CHUNK_HEAD.pack(Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + len(name) + 8 + compressed_size, chunk.start_ns,
                                 chunk.end_ns, chunk.size, chunk.crc)
                + struct.pack("<I", len(name)) + name + struct.pack("<Q", compressed_size))
        chunk_start = self._stream.tell()
        self._stream.write(head)
        for part in chunk.compressed:
            self._stream.write(part)
        index_start = chunk_start + len(head) + compressed_size
        offsets, builder = {}, RecordBuilder()
        for channel_id, records in chunk.message_index.items():
            offsets[channel_id] = index_start + builder.count
            MessageIndex(channel_id=channel_id, records=records).write(builder)
        index = builder.end()
        self._stream.write(index)
        self._stream.flush()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.start_ns, message_end_time=chunk.end_ns, chunk_start_offset=chunk_start,
            chunk_length=len(head) + compressed_size, message_index_offsets=offsets,
            message_index_length=len(index), compression=name.decode(), compressed_size=compressed_size,
            uncompressed_size=chunk.size))
        self._statistics.chunk_count += 1

    def finish(self) -> None:
        """Close the open chunk and write the summary (schemas, channels, statistics, indexes) and footer."""
        self._close_chunk()
        self._write_records([DataEnd(data_section_crc=0)])
        summary_start = self._stream.tell()
        self._statistics.schema_count = len(self._schemas)
        self._statistics.channel_count = len(self._channels)
        builder, groups = RecordBuilder(), []
        for opcode, records in ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, list(self._channels.values())),
                                (Opcode.STATISTICS, [self._statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes)):
            group_start = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                        group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for group in groups:
            group.write(builder)
        summary = builder.end()
        # The footer's CRC covers the summary and the footer's own fields before it (MCAP spec).
        summary_crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start),
                                 zlib.crc32(summary))
        self._stream.write(summary)
        self._write_records([Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                    summary_crc=summary_crc)])
        self._stream.write(MCAP0_MAGIC)
        self._stream.flush()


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
