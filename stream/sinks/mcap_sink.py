"""``--mcap PATH``: record every frame's image, depth, command and latency to an MCAP file.

The file opens as is in Foxglove: the images use Foxglove's well-known protobuf
schemas, the command and latency are JSON with a JSON schema (topics and encodings:
:mod:`stream.mcap_schema`).

Crash safety comes from chunking by media time: a chunk is closed, compressed (lz4)
and flushed to the OS after every :data:`CHUNK_SPAN_NS` of frames, so a process that
dies loses at most the open chunk, about one second; everything before it reads back
with a front-to-back (non-seeking) reader.  A fixed byte ``chunk_size`` would not
bound that loss: a chunk of 640x480 frames at 30 fps holds ~1.3 MB of raw depth per
frame, and a byte bound tuned for one size is minutes of data at another.

Chunks are lz4, not the library's default zstd: on 640x480 frames (JPEG image, float32
depth, latency) lz4 costs 3.0 ms less writer CPU per frame (4.0 ms against 7.0 ms) for
files 15 % larger (739 kB against 645 kB per frame).  Readers accept both.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from stream.errors import SinkError
from stream.frame import Frame
from stream.mcap_schema import (
    LATENCY_SCHEMA_NAME,
    NAV_SCHEMA_NAME,
    TOPIC_DEPTH,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
    McapCodecError,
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
#: Byte bound of a chunk, only a guard against memory growth for very large frames.
CHUNK_SIZE_LIMIT = 256 * 1024 * 1024


class FrameWriter:
    """Synchronous writer of oralstream topics into one MCAP stream.

    Channels are registered on first use, so a file holds only the topics written to
    it (a raw recording has ``/camera/image`` alone).

    Parameters
    ----------
    output : binary file object
        Open for writing; needs ``write``, ``tell`` and ``flush``.  Not closed here.
    chunk_span_ns : int
        Close the open chunk once a message is this much later than the chunk's first.
    compression : CompressionType
        Of the chunks; zstd makes files of earlier oralstream versions.
    """

    def __init__(self, output: BinaryIO, *, chunk_span_ns: int = CHUNK_SPAN_NS,
                 compression: CompressionType = CompressionType.LZ4) -> None:
        if chunk_span_ns <= 0:
            raise ValueError(f"chunk_span_ns must be > 0, got {chunk_span_ns!r}")
        # The mcap Writer wraps a raw stream in a buffer it never flushes; owning that
        # buffer lets finish() push the footer out.
        self._stream = io.BufferedWriter(output) if isinstance(output, io.RawIOBase) else output
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE_LIMIT, compression=compression)
        self._writer.start(profile="", library="oralstream")
        self._chunk_span_ns = chunk_span_ns
        self._chunk_start_ns: int | None = None
        self._channels: dict[str, int] = {}

    def _channel(self, topic: str, message: Any = None) -> int:
        if topic not in self._channels:
            if message is not None:
                schema_id = self._writer.register_schema(
                    name=type(message).DESCRIPTOR.full_name, encoding=SchemaEncoding.Protobuf,
                    data=build_file_descriptor_set(type(message)).SerializeToString())
                encoding = MessageEncoding.Protobuf
            else:
                name, schema = (NAV_SCHEMA_NAME, nav_json_schema()) if topic == TOPIC_NAV \
                    else (LATENCY_SCHEMA_NAME, latency_json_schema())
                schema_id = self._writer.register_schema(name=name, encoding=SchemaEncoding.JSONSchema,
                                                         data=json.dumps(schema).encode("utf-8"))
                encoding = MessageEncoding.JSON
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding=encoding,
                                                                  schema_id=schema_id)
        return self._channels[topic]

    def write_messages(self, timestamp_ns: int, messages: Mapping[str, Any], *, sequence: int = 0) -> None:
        """Write one frame's messages, ``{topic: protobuf message or JSON dict}``, at ``timestamp_ns``.

        A frame's messages always land in the same chunk.
        """
        if self._chunk_start_ns is None:
            self._chunk_start_ns = timestamp_ns
        elif timestamp_ns - self._chunk_start_ns >= self._chunk_span_ns:
            self._writer.flush()
            self._chunk_start_ns = timestamp_ns
        for topic, message in messages.items():
            if isinstance(message, Mapping):
                channel_id, data = self._channel(topic), encode_json(message)
            else:
                channel_id, data = self._channel(topic, message), message.SerializeToString()
            self._writer.add_message(channel_id=channel_id, log_time=timestamp_ns, publish_time=timestamp_ns,
                                     data=data, sequence=sequence)

    def finish(self) -> None:
        """Close the open chunk and write the summary (indexes, statistics) and footer."""
        self._writer.finish()
        self._stream.flush()


def frame_messages(frame: Frame, *, arrival_ns: int, jpeg: JpegCache) -> dict[str, Any]:
    """Encode everything ``frame`` carries into ``{topic: message}`` (``/nav/command`` only with a command)."""
    messages: dict[str, Any] = {
        TOPIC_IMAGE: image_message(jpeg.jpeg(frame), timestamp_ns=frame.timestamp_ns),
    }
    if frame.depth is not None:
        messages[TOPIC_DEPTH] = encode_depth(frame.depth.depth, timestamp_ns=frame.timestamp_ns)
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
