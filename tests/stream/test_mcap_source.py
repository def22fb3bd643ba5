"""Replaying ``/camera/image`` of an MCAP file written by the sink."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from stream.config import AppConfig, SourceConfig
from stream.errors import NoFramesError, SourceError, SourceNotFoundError
from stream.frame import Frame
from stream.mcap_schema import (
    DEPTH_LEVELS,
    LEGACY_DEPTH_LEVELS,
    TOPIC_DEPTH,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    encode_depth,
    encode_image,
)
from stream.sfs_stage import SFSStage
from stream.sinks import mcap_sink
from stream.sinks.jpeg import JpegCache
from stream.sinks.mcap_sink import FrameWriter, McapSink, frame_messages
from stream.sources.mcap_source import McapSource, recorded_depths
from stream.stage import Source
from tests.stream.test_mcap_sink import FPS, make_frames, tube_scene, write_all
from tests.stream.test_mcap_tools import chunk_data_offsets


def replay(path: Path) -> tuple[McapSource, list[Frame]]:
    source = McapSource(str(path), SourceConfig())
    frames = []
    while (frame := source.read()) is not None:
        frames.append(frame)
    source.close()
    return source, frames


def test_replay_gives_the_recorded_frames_at_their_times(tmp_path: Path) -> None:
    recorded = make_frames(20)
    path = tmp_path / "run.mcap"
    sink = McapSink(path, log=lambda line: None)
    write_all(sink, recorded)
    sink.close()

    source, replayed = replay(path)
    assert isinstance(source, Source) and source.live is False
    assert source.fps == pytest.approx(FPS, rel=1e-6)
    assert [f.timestamp_ns for f in replayed] == [f.timestamp_ns for f in recorded]
    assert [f.index for f in replayed] == list(range(len(recorded)))
    for original, frame in zip(recorded, replayed, strict=True):
        assert frame.image.shape == original.image.shape and frame.source == str(path)
        # JPEG at quality 90 of a smooth scene: under 3 grey levels on average.
        assert np.abs(frame.image.astype(np.int16) - original.image).mean() < 3.0
    assert source.read() is None


def test_lossless_png_frames_replay_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    images = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8),
              rng.integers(0, 65536, (24, 32), dtype=np.uint16)]
    path = tmp_path / "lossless.mcap"
    with open(path, "wb") as file:
        writer = FrameWriter(file)
        for index, image in enumerate(images):
            timestamp_ns = 5_000_000_000 + index * 40_000_000
            writer.write_messages(timestamp_ns, {TOPIC_IMAGE: encode_image(image, timestamp_ns=timestamp_ns,
                                                                           image_format="png")})
        writer.finish()

    source, replayed = replay(path)
    assert source.fps == pytest.approx(25.0)
    for image, frame in zip(images, replayed, strict=True):
        assert frame.image.dtype == image.dtype and np.array_equal(frame.image, image)
    assert [f.timestamp_ns for f in replayed] == [5_000_000_000, 5_040_000_000]


def test_missing_file_is_source_not_found(tmp_path: Path) -> None:
    with pytest.raises(SourceNotFoundError, match="does not exist"):
        McapSource(str(tmp_path / "absent.mcap"), SourceConfig())


def test_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="is a directory"):
        McapSource(str(tmp_path), SourceConfig())


def test_a_file_that_is_not_mcap_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("just some text, long enough to look like a header and a footer " * 4)
    with pytest.raises(SourceError, match="not an MCAP file"):
        McapSource(str(path), SourceConfig())


def test_an_empty_file_is_not_mcap(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    path.touch()
    with pytest.raises(SourceError, match="not an MCAP file"):
        McapSource(str(path), SourceConfig())


def test_an_unfinished_recording_points_to_recover(tmp_path: Path) -> None:
    path = tmp_path / "crashed.mcap"
    sink = McapSink(path, log=lambda line: None)
    write_all(sink, make_frames(75))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes())  # the file as a killed process leaves it
    sink.close()
    with pytest.raises(SourceError, match=r"not a complete MCAP recording.*oralstream recover"):
        McapSource(str(cut), SourceConfig())


def test_a_recording_without_an_image_topic_has_no_frames(tmp_path: Path) -> None:
    path = tmp_path / "latency_only.mcap"
    with open(path, "wb") as file:
        writer = FrameWriter(file)
        writer.write_messages(0, {TOPIC_LATENCY: {"frame": 0, "timestamp_ns": 0, "stages_ms": {}, "latency_ms": 1.0}})
        writer.finish()
    with pytest.raises(NoFramesError, match="no /camera/image topic"):
        McapSource(str(path), SourceConfig())


def test_an_image_topic_without_messages_has_no_frames(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start()
        schema = writer.register_schema(name="foxglove.CompressedImage", encoding=SchemaEncoding.JSONSchema,
                                        data=json.dumps({"type": "object"}).encode())
        writer.register_channel(topic=TOPIC_IMAGE, message_encoding=MessageEncoding.JSON, schema_id=schema)
        writer.finish()
    with pytest.raises(NoFramesError, match="no message"):
        McapSource(str(path), SourceConfig())


@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.ZSTD])
@pytest.mark.parametrize("damage", ["codec header", "inside the data"])
def test_a_damaged_chunk_is_a_one_line_error_after_the_intact_frames(tmp_path: Path, compression: CompressionType,
                                                                     damage: str) -> None:
    # Overwriting the codec's frame header makes zstd raise ZstdError and lz4 a RuntimeError; bytes
    # flipped inside the data may decompress without error (lz4 copies literals) and only fail the CRC.
    recorded = make_frames(75)  # 2.5 s at 30 fps: three chunks of at most 1 s
    path = tmp_path / "run.mcap"
    with open(path, "wb") as file:
        writer = FrameWriter(file, compression=compression)
        jpeg = JpegCache(quality=90)
        for frame in recorded:
            writer.write_messages(frame.timestamp_ns, frame_messages(frame, arrival_ns=0, jpeg=jpeg),
                                  sequence=frame.index)
        writer.finish()
    with open(path, "rb") as file:
        second_chunk = sorted(make_reader(file).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    raw = bytearray(path.read_bytes())
    data_at = chunk_data_offsets(path)[1]
    if damage == "codec header":
        raw[data_at:data_at + 8] = bytes(8)
    else:
        middle = data_at + (second_chunk.chunk_start_offset + second_chunk.chunk_length - data_at) // 2
        raw[middle:middle + 16] = bytes(b ^ 0xFF for b in raw[middle:middle + 16])
    path.write_bytes(bytes(raw))

    source = McapSource(str(path), SourceConfig())
    intact = sum(frame.timestamp_ns < second_chunk.message_start_time for frame in recorded)
    assert 0 < intact < len(recorded)
    for index in range(intact):
        assert source.read().index == index
    with pytest.raises(SourceError, match=r"^[^\n]*image \d+ of /camera/image cannot be read.*damaged.*recover"):
        source.read()
    source.close()


# --- the recorded depth, at the size it was stored ------------------------------------------

def test_recorded_depths_are_the_stored_working_size_depths(tmp_path: Path) -> None:
    # 640x480 frames through the real SFS stage: /sfs/depth holds the 240x180 working depth.
    config = AppConfig()
    stage = SFSStage(config.sfs)
    images = [tube_scene(k, height=480, width=640)[1] for k in range(3)]
    frames = [stage.process(Frame(index=k, timestamp_ns=round(k * 1e9 / FPS), image=image, source="synthetic"))
              for k, image in enumerate(images)]
    path = tmp_path / "run.mcap"
    sink = McapSink(path, log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    stored = list(recorded_depths(str(path)))
    assert [time_ns for time_ns, _ in stored] == [frame.timestamp_ns for frame in frames]
    for frame, (_, depth) in zip(frames, stored, strict=True):
        assert depth.shape == frame.depth.work_shape == (180, 240)
        valid = ~np.isnan(frame.depth.work_depth)
        assert np.array_equal(~np.isnan(depth), valid)
        assert np.abs(depth[valid] - frame.depth.work_depth[valid]).max() <= 0.5 / DEPTH_LEVELS + 1e-7


def test_a_recorded_depth_in_an_unknown_encoding_is_one_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "odd.mcap"
    image = make_frames(1)[0].image
    with open(path, "wb") as file:
        writer = FrameWriter(file)
        writer.write_messages(0, {TOPIC_IMAGE: encode_image(image, timestamp_ns=0),
                                  TOPIC_DEPTH: RawImage(width=2, height=2, encoding="8UC1", step=2, data=bytes(4))})
        writer.finish()
    with pytest.raises(SourceError, match=r"/sfs/depth message cannot be read .*'8UC1'"):
        list(recorded_depths(str(path)))


def _one_depth_recording(path: Path, depth: np.ndarray, *, levels: int) -> None:
    with open(path, "wb") as file:
        writer = FrameWriter(file)
        writer.write_messages(0, {TOPIC_IMAGE: encode_image(make_frames(1)[0].image, timestamp_ns=0),
                                  TOPIC_DEPTH: encode_depth(depth, timestamp_ns=0, levels=levels)})
        writer.finish()


def test_a_recording_from_before_the_channel_stated_its_levels_reads_at_12_bits(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Earlier versions wrote 12-bit depth on a channel without metadata.
    monkeypatch.setattr(mcap_sink, "depth_channel_metadata", lambda: {})
    depth = np.random.default_rng(5).random((6, 8)).astype(np.float32)
    depth[2, 3] = np.nan
    _one_depth_recording(tmp_path / "old.mcap", depth, levels=LEGACY_DEPTH_LEVELS)
    [(_, stored)] = recorded_depths(str(tmp_path / "old.mcap"))
    valid = ~np.isnan(depth)
    assert np.array_equal(~np.isnan(stored), valid)
    assert np.abs(stored[valid] - depth[valid]).max() <= 0.5 / LEGACY_DEPTH_LEVELS + 1e-7


def test_the_depth_channel_states_the_levels_it_was_written_at(tmp_path: Path) -> None:
    depth = np.linspace(0.0, 1.0, 48, dtype=np.float32).reshape(6, 8)
    _one_depth_recording(tmp_path / "run.mcap", depth, levels=DEPTH_LEVELS)
    with open(tmp_path / "run.mcap", "rb") as file:
        channels = make_reader(file).get_summary().channels.values()
    [metadata] = [channel.metadata for channel in channels if channel.topic == TOPIC_DEPTH]
    assert metadata == {"depth_levels": str(DEPTH_LEVELS)}
    [(_, stored)] = recorded_depths(str(tmp_path / "run.mcap"))
    assert np.abs(stored - depth).max() <= 0.5 / DEPTH_LEVELS + 1e-7
    # Read at the wrong scale, the top of the range would land elsewhere: the key is what decides.
    assert abs(float(stored.max()) - 1.0) <= 0.5 / DEPTH_LEVELS


@pytest.mark.parametrize("levels", ["0", "-3", "65535", "ten", "1e3", ""])
def test_damaged_depth_levels_metadata_is_one_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          levels: str) -> None:
    monkeypatch.setattr(mcap_sink, "depth_channel_metadata", lambda: {"depth_levels": levels})
    _one_depth_recording(tmp_path / "bad.mcap", np.zeros((6, 8), np.float32), levels=DEPTH_LEVELS)
    with pytest.raises(SourceError, match=r"^[^\n]*/sfs/depth message cannot be read .*'depth_levels' metadata "
                                          r"must be an integer in 1\.\.65534"):
        list(recorded_depths(str(tmp_path / "bad.mcap")))
