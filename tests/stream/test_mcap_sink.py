"""The MCAP sink: written files read back with the mcap reader and the protobuf decoder."""

from __future__ import annotations

import io
import json
import math
import os
import struct
import threading
import time
import zlib
from pathlib import Path

import cv2
import lz4.frame
import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from nav.command import NavCommand
from sfs.depth import DepthResult
from sfs.views import side_view, top_view
from stream.config import AppConfig, SinkConfig
from stream.errors import SinkError
from stream.frame import Frame
from stream.mcap_schema import (
    DEPTH_LEVELS,
    TOPIC_CAMERA_CALIBRATION,
    TOPIC_DEPTH,
    TOPIC_DEPTH_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
    McapCodecError,
    decode_depth,
    decode_image,
    encode_depth,
    encode_json,
)
from stream.sfs_stage import SFSStage
from stream.sinks import check_output_path, open_sinks
from stream.sinks.jpeg import JpegCache
from stream.sinks.mcap_sink import CHUNK_SPAN_NS, FrameWriter, McapSink, _topic_schema, frame_messages
from stream.sinks.writer import BackgroundWriter

FPS = 30
HEIGHT, WIDTH = 48, 64


def tube_scene(index: int, *, height: int = HEIGHT, width: int = WIDTH) -> tuple[np.ndarray, np.ndarray]:
    """A lit tube seen down its axis: depth and the image a light at the camera makes of it.

    The wall's distance grows toward a lumen that drifts with ``index``; brightness
    falls off as the inverse square of distance (point light at the camera).  Outside
    a circular field stop there is no depth (NaN).

    Returns
    -------
    depth : ndarray, shape (H, W) float32, normalized to [0, 1], NaN outside the field
    image : ndarray, shape (H, W, 3) uint8 BGR
    """
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    u = (x - width / 2) / (width / 2)
    v = (y - height / 2) / (height / 2)
    lumen = (0.3 * math.cos(index / 7), 0.3 * math.sin(index / 7))
    distance = 1.0 + 3.0 / (1.0 + 4.0 * ((u - lumen[0]) ** 2 + (v - lumen[1]) ** 2))
    field = u**2 + v**2 <= 0.95**2
    radiance = np.clip(0.9 / distance**2, 0.0, 1.0)
    gray = np.where(field, radiance * 255.0, 0.0).astype(np.uint8)
    depth = (distance - distance.min()) / (distance.max() - distance.min())
    return np.where(field, depth, np.nan).astype(np.float32), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def make_frames(count: int, *, nav_every: int = 2, height: int = HEIGHT, width: int = WIDTH) -> list[Frame]:
    """Frames at 30 fps with depth results, and a NavCommand on every ``nav_every``-th frame."""
    frames = []
    for index in range(count):
        depth, image = tube_scene(index, height=height, width=width)
        valid = np.isfinite(depth)
        highlight = np.zeros(depth.shape, dtype=bool)
        highlight[height // 3, width // 3: width // 3 + 3] = True
        result = DepthResult(depth=depth, brightness=image[..., 0].astype(np.float32) / 255.0, field_mask=valid,
                             valid_mask=valid, highlight_mask=highlight, side_view=side_view(depth),
                             top_view=top_view(depth, n_levels=10), model="paper")
        nav = None
        if index % nav_every == 0:
            nav = NavCommand(frame=index, timestamp_ns=index * 10**9 // FPS, lumen_x=0.3 * math.cos(index / 7),
                             lumen_y=float("nan") if index == 0 else 0.3 * math.sin(index / 7), slope=-0.5,
                             steer_x=0.25, steer_y=-0.1, advance=index % 4 == 0, confidence=0.8, valid=True,
                             innovation_nis=1.5, gated=False, coasting=False)
        frame = Frame(index=index, timestamp_ns=index * 10**9 // FPS, image=image, source="synthetic",
                      capture_ns=time.monotonic_ns(), depth=result, nav=nav)
        frames.append(frame.with_timing("sfs", 4_000_000 + index).with_timing("nav", 250_000))
    return frames


def write_all(sink, frames: list[Frame], *, wait: bool = True) -> None:
    """Hand every frame to ``sink``; with ``wait``, block (bounded) until the writer thread is idle.

    Waiting keeps the tests independent of machine speed: a slow shared CI box must not
    turn into dropped frames.
    """
    for frame in frames:
        sink.write(frame)
        if wait:
            deadline = time.monotonic() + 30.0
            while handled(sink.stats()) < frame.index + 1 and time.monotonic() < deadline:
                time.sleep(0.001)


def handled(stats) -> int:
    """Frames the writer has dealt with, one way or another."""
    return stats.written + stats.dropped_overflow + stats.errors


def read_by_topic(data: bytes) -> dict[str, list]:
    """Decode every message of a finished MCAP, ``{topic: [(schema, message, decoded)]}``."""
    factory = DecoderFactory()
    out: dict[str, list] = {}
    for schema, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        decoder = factory.decoder_for(channel.message_encoding, schema)
        decoded = decoder(message.data) if decoder is not None else json.loads(message.data)
        out.setdefault(channel.topic, []).append((schema, message, decoded))
    return out


def read_until_cut(data: bytes) -> list:
    """Messages a front-to-back reader gets from ``data`` before the file ends or breaks off."""
    messages = []
    try:
        for schema, channel, message in NonSeekingReader(io.BytesIO(data)).iter_messages(log_time_order=False):
            messages.append((schema, channel, message))
    except EndOfFile:
        pass
    return messages


@pytest.fixture
def recorded(tmp_path: Path) -> tuple[list[Frame], dict[str, list], list[str]]:
    frames = make_frames(12)
    logs: list[str] = []
    sink = McapSink(tmp_path / "run.mcap", log=logs.append, jpeg_quality=90)
    write_all(sink, frames)
    sink.close()
    return frames, read_by_topic((tmp_path / "run.mcap").read_bytes()), logs


def test_topics_have_foxglove_and_oralstream_schemas(recorded) -> None:
    _, by_topic, logs = recorded
    names = {topic: entries[0][0].name for topic, entries in by_topic.items()}
    assert names == {TOPIC_IMAGE: "foxglove.CompressedImage", TOPIC_DEPTH: "foxglove.RawImage",
                     TOPIC_NAV: "oralstream.NavCommand", TOPIC_LATENCY: "oralstream.PipelineLatency"}
    nav_schema = json.loads(by_topic[TOPIC_NAV][0][0].data)
    assert set(nav_schema["properties"]) == set(NavCommand.__dataclass_fields__)
    assert logs == []


def test_one_message_per_frame_per_topic_at_the_frame_time(recorded) -> None:
    frames, by_topic, _ = recorded
    all_times = [f.timestamp_ns for f in frames]
    nav_times = [f.timestamp_ns for f in frames if f.nav is not None]
    for topic, expected in ((TOPIC_IMAGE, all_times), (TOPIC_DEPTH, all_times), (TOPIC_LATENCY, all_times),
                            (TOPIC_NAV, nav_times)):
        messages = [entry[1] for entry in by_topic[topic]]
        assert [m.log_time for m in messages] == expected, topic
        assert [m.publish_time for m in messages] == expected, topic


def test_depth_reads_back_within_half_a_level_with_nan_where_invalid(recorded) -> None:
    frames, by_topic, _ = recorded
    for frame, (_, _, raw) in zip(frames, by_topic[TOPIC_DEPTH], strict=True):
        assert raw.encoding == "16UC1" and raw.step == 2 * WIDTH and raw.frame_id == "camera"
        depth = decode_depth(raw, levels=DEPTH_LEVELS)
        assert depth.shape == frame.depth.work_depth.shape
        assert np.array_equal(np.isnan(depth), np.isnan(frame.depth.work_depth))
        valid = ~np.isnan(depth)
        assert np.abs(depth[valid] - frame.depth.work_depth[valid]).max() <= 0.5 / DEPTH_LEVELS + 1e-7


def test_depth_is_stored_at_the_working_size_with_both_calibrations(tmp_path: Path) -> None:
    # A 640x480 frame through the real SFS stage: depth at its 240x180 working size, and the two
    # pinholes Foxglove needs to project the image and the depth.
    config = AppConfig()
    _, image = tube_scene(0, height=480, width=640)
    frame = SFSStage(config.sfs).process(Frame(index=0, timestamp_ns=0, image=image, source="synthetic"))
    sink = McapSink(tmp_path / "run.mcap", log=lambda line: None)
    write_all(sink, [frame])
    sink.close()
    by_topic = read_by_topic((tmp_path / "run.mcap").read_bytes())
    depth = decode_depth(by_topic[TOPIC_DEPTH][0][2], levels=DEPTH_LEVELS)
    assert depth.shape == frame.depth.work_shape == (180, 240)
    camera = by_topic[TOPIC_CAMERA_CALIBRATION][0]
    at_depth = by_topic[TOPIC_DEPTH_CALIBRATION][0]
    assert camera[0].name == at_depth[0].name == "foxglove.CameraCalibration"
    assert (camera[2].width, camera[2].height, at_depth[2].width, at_depth[2].height) == (640, 480, 240, 180)
    for (_, _, calibration), (fx, fy, cx, cy) in ((camera, config.sfs.camera.pinhole(480, 640)),
                                                 (at_depth, config.sfs.camera.pinhole(180, 240))):
        assert list(calibration.K) == pytest.approx([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
        assert calibration.frame_id == "camera"
    # Lossless to the stored precision: no pixel moves by more than half a level.
    valid = ~np.isnan(frame.depth.work_depth)
    assert np.array_equal(~np.isnan(depth), valid)
    assert np.abs(depth[valid] - frame.depth.work_depth[valid]).max() <= 0.5 / DEPTH_LEVELS + 1e-7


def test_jpeg_decodes_to_the_input_size_and_close_to_it(recorded) -> None:
    frames, by_topic, _ = recorded
    for frame, (_, _, compressed) in zip(frames, by_topic[TOPIC_IMAGE], strict=True):
        assert compressed.format == "jpeg" and compressed.frame_id == "camera"
        image = decode_image(compressed)
        assert image.shape == frame.image.shape
        # Quality 90 on a smooth shaded scene: mean error well under 3 grey levels.
        assert np.abs(image.astype(np.int16) - frame.image).mean() < 3.0


def test_nav_and_latency_payloads_carry_the_frame_values(recorded) -> None:
    frames, by_topic, _ = recorded
    with_nav = [f for f in frames if f.nav is not None]
    for frame, (_, _, payload) in zip(with_nav, by_topic[TOPIC_NAV], strict=True):
        assert payload == frame.nav.to_json_dict()
    assert by_topic[TOPIC_NAV][0][2]["lumen_y"] is None  # NaN is stored as JSON null
    for frame, (_, _, payload) in zip(frames, by_topic[TOPIC_LATENCY], strict=True):
        assert payload["frame"] == frame.index and payload["timestamp_ns"] == frame.timestamp_ns
        assert payload["stages_ms"] == {name: ns / 1e6 for name, ns in frame.timings_ns.items()}
        assert payload["latency_ms"] >= 0.0


def test_chunks_are_zstd_and_pass_their_crc(tmp_path: Path) -> None:
    # zstd: a fifth fewer bytes than lz4 with 16-bit depth (module docstring); every chunk must decompress to its CRC.
    path = tmp_path / "run.mcap"
    sink = McapSink(path, log=lambda line: None)
    write_all(sink, make_frames(45))
    sink.close()
    with open(path, "rb") as file:
        chunks = [record for record in StreamReader(file, emit_chunks=True).records if isinstance(record, Chunk)]
    assert len(chunks) == 2 and {chunk.compression for chunk in chunks} == {"zstd"}
    assert all(len(chunk.data) < chunk.uncompressed_size for chunk in chunks)
    # breakup_chunk raises on a CRC mismatch; image, depth and latency on every frame, nav on every other one.
    messages = [r for chunk in chunks for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
    assert len(messages) == 3 * 45 + 23


def _serialized(message) -> bytes:
    """The bytes of one :func:`frame_messages` value as they go into the file."""
    if isinstance(message, dict):
        return encode_json(message)
    if isinstance(message, tuple):
        return b"".join(bytes(piece) for piece in message)
    return message.SerializeToString()


def _write_both(frames: list[Frame], compression: CompressionType) -> tuple[bytes, bytes]:
    """The same frames through FrameWriter and through the mcap library's Writer, chunked at the same frames."""
    jpeg = JpegCache(quality=90)
    encoded = [frame_messages(frame, arrival_ns=frame.capture_ns, jpeg=jpeg) for frame in frames]
    ours = io.BytesIO()
    writer = FrameWriter(ours, compression=compression)
    for frame, messages in zip(frames, encoded, strict=True):
        writer.write_messages(frame.timestamp_ns, messages, sequence=frame.index)
    writer.finish()

    library = io.BytesIO()
    reference = Writer(library, chunk_size=2**40, compression=compression)
    reference.start(profile="", library="oralstream")
    channels: dict[str, int] = {}
    chunk_start = frames[0].timestamp_ns
    for frame, messages in zip(frames, encoded, strict=True):
        if frame.timestamp_ns - chunk_start >= CHUNK_SPAN_NS:
            reference.flush()
            chunk_start = frame.timestamp_ns
        for topic, message in messages.items():
            if topic not in channels:
                schema, encoding = _topic_schema(topic)
                # The depth channel states its levels (the file's one departure from a bare library writer).
                channels[topic] = reference.register_channel(
                    topic, encoding, reference.register_schema(schema.name, schema.encoding, schema.data),
                    {"depth_levels": str(DEPTH_LEVELS)} if topic == TOPIC_DEPTH else {})
            reference.add_message(channels[topic], log_time=frame.timestamp_ns, publish_time=frame.timestamp_ns,
                                  data=_serialized(message), sequence=frame.index)
    reference.finish()
    return ours.getvalue(), library.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.ZSTD, CompressionType.NONE])
def test_the_file_holds_what_the_mcap_library_writer_would_write(compression: CompressionType) -> None:
    ours, library = _write_both(make_frames(70), compression)
    summaries = [make_reader(io.BytesIO(data)).get_summary() for data in (ours, library)]
    ours_summary, library_summary = summaries
    assert ours_summary.statistics == library_summary.statistics
    assert ours_summary.schemas == library_summary.schemas and ours_summary.channels == library_summary.channels
    assert len(ours_summary.chunk_indexes) == len(library_summary.chunk_indexes) == 3
    for mine, theirs in zip(ours_summary.chunk_indexes, library_summary.chunk_indexes, strict=True):
        assert (mine.message_start_time, mine.message_end_time, mine.uncompressed_size, mine.compression) == \
            (theirs.message_start_time, theirs.message_end_time, theirs.uncompressed_size, theirs.compression)
        assert mine.message_index_offsets.keys() == theirs.message_index_offsets.keys()

    def messages(data: bytes) -> list[tuple]:
        return [(channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, channel, m in make_reader(io.BytesIO(data)).iter_messages()]

    # The seeking reader finds the messages through the summary's chunk indexes; the streaming one
    # reads front to back and checks every chunk's CRC.
    assert messages(ours) == messages(library)
    with_crcs = [m for m in StreamReader(io.BytesIO(ours), validate_crcs=True).records if isinstance(m, Message)]
    assert len(with_crcs) == len(messages(library))


def _first_record(data: bytes, offset: int, **options):
    """The record that starts at byte ``offset`` of an MCAP file."""
    return next(iter(StreamReader(io.BytesIO(data[offset:]), skip_magic=True, **options).records))


def test_message_indexes_point_at_their_messages() -> None:
    data, _ = _write_both(make_frames(40), CompressionType.LZ4)
    summary = make_reader(io.BytesIO(data)).get_summary()
    for chunk_index in summary.chunk_indexes:
        chunk = _first_record(data, chunk_index.chunk_start_offset, emit_chunks=True)
        assert isinstance(chunk, Chunk)
        records = lz4.frame.decompress(chunk.data)
        # Walk the records (opcode, u64 length, body); a message body starts with its channel id,
        # sequence and log time.
        messages_at, at = {}, 0
        while at < len(records):
            opcode, length = records[at], int.from_bytes(records[at + 1:at + 9], "little")
            if opcode == 0x05:
                channel_id, _, log_time = struct.unpack_from("<HIQ", records, at + 9)
                messages_at[at] = (channel_id, log_time)
            at += 9 + length
        indexed = {}
        for channel_id, index_offset in chunk_index.message_index_offsets.items():
            index = _first_record(data, index_offset)
            assert isinstance(index, MessageIndex) and index.channel_id == channel_id
            indexed.update({offset: (channel_id, log_time) for log_time, offset in index.records})
        assert indexed == messages_at


def test_the_footer_crc_covers_the_summary_and_the_footer_fields() -> None:
    data, _ = _write_both(make_frames(10), CompressionType.LZ4)
    footer_at = len(data) - 8 - (1 + 8 + 8 + 8 + 4)  # before the magic: opcode, length, two offsets, CRC
    summary_start, _, crc = struct.unpack_from("<QQI", data, footer_at + 9)
    assert summary_start > 0
    assert crc == zlib.crc32(data[summary_start:footer_at + 1 + 8 + 8 + 8])


def test_depth_is_16_bit_at_the_stated_scale() -> None:
    # Any float input (here float64, transposed: neither float32 nor C-contiguous); 0 is no estimate,
    # depth d is 1 + round(d * DEPTH_LEVELS).
    depth = np.random.default_rng(3).random((WIDTH, HEIGHT)).T
    depth[5, 7], depth[0, 0], depth[0, 1] = np.nan, 0.0, 1.0
    message = encode_depth(depth, timestamp_ns=1_234_567_891_000)
    assert (message.width, message.height, message.step, message.encoding) == (WIDTH, HEIGHT, 2 * WIDTH, "16UC1")
    assert (message.timestamp.seconds, message.timestamp.nanos) == (1234, 567_891_000)
    pixels = np.frombuffer(message.data, "<u2").reshape(HEIGHT, WIDTH)
    assert (pixels[5, 7], pixels[0, 0], pixels[0, 1]) == (0, 1, DEPTH_LEVELS + 1)
    expected = np.rint(np.nan_to_num(depth, nan=-1.0 / DEPTH_LEVELS) * DEPTH_LEVELS) + 1
    assert np.array_equal(pixels, expected.astype(np.uint16))
    assert RawImage.FromString(message.SerializeToString()) == message


def test_float_depth_of_older_recordings_still_reads() -> None:
    depth = np.random.default_rng(4).random((HEIGHT, WIDTH)).astype(np.float32)
    depth[1, 2] = np.nan
    old = RawImage(width=WIDTH, height=HEIGHT, encoding="32FC1", step=4 * WIDTH, data=depth.astype("<f4").tobytes())
    assert np.array_equal(decode_depth(old, levels=DEPTH_LEVELS), depth, equal_nan=True)


def test_a_depth_encoding_that_is_not_stored_is_refused() -> None:
    with pytest.raises(McapCodecError, match="'8UC1'"):
        decode_depth(RawImage(width=2, height=2, encoding="8UC1", step=2, data=bytes(4)), levels=DEPTH_LEVELS)


def test_a_topic_that_is_not_oralstreams_is_refused() -> None:
    writer = FrameWriter(io.BytesIO())
    with pytest.raises(ValueError, match="'/camera/raw'"):
        writer.write_messages(0, {"/camera/raw": {"frame": 0}})


def test_a_chunk_span_that_is_not_positive_is_refused() -> None:
    with pytest.raises(ValueError, match="chunk_span_ns"):
        FrameWriter(io.BytesIO(), chunk_span_ns=0)


def test_a_crash_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    frames = make_frames(105)  # 3.5 s at 30 fps
    path = tmp_path / "crash.mcap"
    sink = McapSink(path, log=lambda line: None)
    write_all(sink, frames)
    on_disk_at_crash = path.read_bytes()  # what a killed process leaves: no summary, no footer
    sink.close()

    images = [m for _, channel, m in read_until_cut(on_disk_at_crash) if channel.topic == TOPIC_IMAGE]
    frames_per_chunk = CHUNK_SPAN_NS * FPS // 10**9
    assert len(frames) - frames_per_chunk <= len(images) < len(frames)
    assert [m.log_time for m in images] == [f.timestamp_ns for f in frames[: len(images)]]


class FullDisk(io.RawIOBase):
    """A file whose disk fills after ``capacity`` bytes: a write that does not fit raises ENOSPC."""

    def __init__(self, capacity: int) -> None:
        self.data = bytearray()
        self.capacity = capacity

    def writable(self) -> bool:
        return True

    def write(self, chunk) -> int:
        if len(self.data) + len(chunk) > self.capacity:
            raise OSError(28, "No space left on device")
        self.data += bytes(chunk)
        return len(chunk)

    def tell(self) -> int:
        return len(self.data)


def test_a_full_disk_is_reported_once_and_earlier_chunks_stay_readable(tmp_path: Path) -> None:
    frames = make_frames(105)
    reference = tmp_path / "reference.mcap"
    full = McapSink(reference, log=lambda line: None)
    write_all(full, frames)
    full.close()

    disk = FullDisk(capacity=reference.stat().st_size // 2)
    logs: list[str] = []
    sink = McapSink(disk, log=logs.append)
    write_all(sink, frames)
    sink.close()
    sink.close()

    failures = [line for line in logs if "write failed" in line]
    assert len(failures) == 1 and "No space left" in failures[0]
    assert sink.stats().errors >= 1
    images = [m for _, channel, m in read_until_cut(bytes(disk.data)) if channel.topic == TOPIC_IMAGE]
    assert len(images) >= CHUNK_SPAN_NS * FPS // 10**9
    assert [m.log_time for m in images] == [f.timestamp_ns for f in frames[: len(images)]]


def test_a_frame_that_cannot_be_encoded_is_counted_and_the_rest_written(tmp_path: Path) -> None:
    frames = make_frames(5)
    frames[2] = frames[2].with_(image=np.zeros((HEIGHT, WIDTH, 2), dtype=np.uint8))
    logs: list[str] = []
    sink = McapSink(tmp_path / "bad.mcap", log=logs.append)
    write_all(sink, frames)
    sink.close()
    assert (sink.stats().written, sink.stats().errors) == (4, 1)
    assert sum("could not be logged" in line for line in logs) == 1
    images = read_by_topic((tmp_path / "bad.mcap").read_bytes())[TOPIC_IMAGE]
    assert [m.log_time for _, m, _ in images] == [f.timestamp_ns for i, f in enumerate(frames) if i != 2]


def test_overflow_drops_new_frames_counts_them_and_says_so() -> None:
    started, release = threading.Event(), threading.Event()
    handled: list[int] = []

    def slow_handle(frame: Frame, arrival_ns: int) -> None:
        started.set()
        release.wait(timeout=30.0)
        handled.append(frame.index)

    logs: list[str] = []
    writer = BackgroundWriter("test", slow_handle, finish=lambda: None, log=logs.append, queue_size=2,
                              drop_when_full=True)
    frames = make_frames(5)
    writer.submit(frames[0])
    assert started.wait(timeout=30.0)
    for frame in frames[1:]:
        writer.submit(frame)
    release.set()
    stats = writer.close()
    assert (stats.written, stats.dropped_overflow, stats.errors) == (3, 2, 0)
    assert handled == [0, 1, 2]
    assert sum("writer queue full" in line for line in logs) == 1
    assert "2 dropped" in logs[-1]


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_crashing_writer_thread_stops_the_sink_and_says_so() -> None:
    def buggy_handle(frame: Frame, arrival_ns: int) -> None:
        raise KeyError("a bug")

    logs: list[str] = []
    writer = BackgroundWriter("test", buggy_handle, finish=lambda: None, log=logs.append, queue_size=2)
    frames = make_frames(4)
    writer.submit(frames[0])
    deadline = time.monotonic() + 30.0
    while writer.accepting and time.monotonic() < deadline:
        time.sleep(0.001)
    for frame in frames[1:]:
        writer.submit(frame)
    stats = writer.close()
    assert not writer.accepting
    assert (stats.written, stats.dropped_overflow, stats.errors) == (0, 0, 3)
    assert any("writer thread crashed" in line for line in logs)


def test_open_sinks_builds_only_the_mcap_sink_when_headless(tmp_path: Path) -> None:
    config = AppConfig(sinks=SinkConfig(mcap=str(tmp_path / "run.mcap"), headless=True))
    sinks = open_sinks(config, log=lambda line: None)
    assert [type(s).__name__ for s in sinks] == ["McapSink"]
    sinks[0].close()
    assert make_reader(open(tmp_path / "run.mcap", "rb")).get_summary() is not None


def test_mcap_path_that_is_a_directory_is_refused_before_the_first_frame(tmp_path: Path) -> None:
    config = AppConfig(sinks=SinkConfig(mcap=str(tmp_path), headless=True))
    with pytest.raises(SinkError, match="is a directory"):
        open_sinks(config, log=lambda line: None)


def test_mcap_path_in_a_missing_folder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SinkError, match="does not exist"):
        check_output_path(tmp_path / "missing" / "run.mcap", flag="--mcap", suffix=".mcap")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_mcap_path_in_a_read_only_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o500)
    with pytest.raises(SinkError, match="not writable"):
        check_output_path(folder / "run.mcap", flag="--mcap", suffix=".mcap")


def test_bad_jpeg_quality_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SinkError, match="jpeg_quality"):
        McapSink(tmp_path / "q.mcap", log=lambda line: None, jpeg_quality=0)


@pytest.mark.parametrize("levels", [0, -1, 65535, 10**9])
def test_depth_levels_out_of_16_bits_are_refused(levels: int) -> None:
    with pytest.raises(McapCodecError, match=r"depth levels must be in 1\.\.65534"):
        encode_depth(np.zeros((2, 2)), timestamp_ns=0, levels=levels)
