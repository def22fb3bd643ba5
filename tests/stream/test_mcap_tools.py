"""inspect / recover on MCAP files written with the mcap Writer and cut at known offsets.

The oracle for "what survives a cut" is independent of the code under test: the
original file's chunk index (from its summary) tells where each chunk ends, and each
chunk is decoded on its own with the library's ``breakup_chunk``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from stream.cli import main
from stream.errors import ConfigError, SinkError, SourceNotFoundError
from stream.mcap_schema import DEPTH_LEVELS, TOPIC_DEPTH, TOPIC_IMAGE, encode_depth, encode_image
from stream.mcap_tools import (
    NotMcapError,
    RecordingIsDirectoryError,
    format_inspection,
    inspect_mcap,
    recover_mcap,
    run_inspect,
    run_recover,
)
from stream.sinks.mcap_sink import FrameWriter

CAMERA_FRAMES = 60
CAMERA_PERIOD_NS = 33_333_333  # 30 Hz
NAV_PERIOD_NS = 100_000_000  # 10 Hz


def _write_recording(path: Path, *, seed: int = 0, compression: CompressionType = CompressionType.ZSTD) -> None:
    """Two topics at 30 Hz and 10 Hz with incompressible payloads, in small chunks."""
    rng = np.random.default_rng(seed)
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=2048, compression=compression)
        writer.start(profile="test", library="test-writer")
        schema = writer.register_schema("test.Blob", "jsonschema", json.dumps({"type": "object"}).encode())
        camera = writer.register_channel("/camera/image", "json", schema)
        nav = writer.register_channel("/nav/command", "json", schema)
        writer.add_metadata("run", {"seed": str(seed)})
        for i in range(CAMERA_FRAMES):
            t = 1_000_000_000 + i * CAMERA_PERIOD_NS
            payload = json.dumps({"i": i, "blob": rng.bytes(150).hex()}).encode()
            writer.add_message(camera, log_time=t, data=payload, publish_time=t, sequence=i)
            if i % 3 == 0:
                t_nav = 1_000_000_000 + (i // 3) * NAV_PERIOD_NS
                writer.add_message(nav, log_time=t_nav, data=json.dumps({"i": i}).encode(), publish_time=t_nav)
        writer.finish()


def _key(topic: str, message: Message) -> tuple[str, int, int, int, bytes]:
    return (topic, message.log_time, message.publish_time, message.sequence, message.data)


def _all_messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    with path.open("rb") as f:
        messages = make_reader(f).iter_messages(log_time_order=False)
        return [_key(channel.topic, message) for _, channel, message in messages]


def _messages_of_chunks_ending_before(path: Path, cut: int) -> list[tuple[str, int, int, int, bytes]]:
    """Messages of every chunk of ``path`` that ends at or before byte ``cut``, in file order."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        topics = {cid: ch.topic for cid, ch in summary.channels.items()}
        kept = []
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if index.chunk_start_offset + index.chunk_length > cut:
                break
            f.seek(index.chunk_start_offset)
            chunk = next(iter(StreamReader(f, skip_magic=True, emit_chunks=True).records))
            assert isinstance(chunk, Chunk)
            kept += [_key(topics[r.channel_id], r) for r in breakup_chunk(chunk) if isinstance(r, Message)]
    return kept


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in summary.chunk_indexes)


def chunk_data_offsets(path: Path) -> list[int]:
    """File offset of each chunk's compressed data, in file order.

    A chunk record is opcode (1 byte), record length (8), start and end time (8 + 8),
    uncompressed size (8), CRC (4), compression name (4-byte length + text), data length (8), data.
    """
    raw = path.read_bytes()
    offsets = []
    for start, _ in _chunk_spans(path):
        assert raw[start] == 0x06  # chunk opcode
        name_length = int.from_bytes(raw[start + 37:start + 41], "little")
        offsets.append(start + 41 + name_length + 8)
    return offsets


def _summary_start(path: Path) -> int:
    """Offset of the summary section, read from the footer (29 bytes, then the 8-byte closing magic)."""
    raw = path.read_bytes()
    footer = raw[-37:-8]
    assert footer[0] == 0x02  # footer opcode
    return int.from_bytes(footer[9:17], "little")


def _cut(src: Path, dst: Path, offset: int) -> Path:
    dst.write_bytes(src.read_bytes()[:offset])
    return dst


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "rec.mcap"
    _write_recording(path)
    return path


def test_complete_file_topics_counts_and_rates(recording: Path) -> None:
    info = inspect_mcap(recording)
    assert info.complete and info.has_summary and info.problem is None
    assert info.intact_bytes == recording.stat().st_size
    assert (info.profile, info.library) == ("test", "test-writer")
    by_topic = {t.topic: t for t in info.topics}
    camera, nav = by_topic["/camera/image"], by_topic["/nav/command"]
    assert camera.message_count == CAMERA_FRAMES
    assert nav.message_count == CAMERA_FRAMES // 3
    assert (camera.schema_name, camera.schema_encoding, camera.message_encoding) == ("test.Blob", "jsonschema", "json")
    # Rates from integer-ns timestamps: exact up to the ns rounding of the 30 Hz period.
    assert camera.fps == pytest.approx(30.0, rel=1e-6)
    assert nav.fps == pytest.approx(10.0, rel=1e-9)
    assert camera.last_log_ns - camera.first_log_ns == (CAMERA_FRAMES - 1) * CAMERA_PERIOD_NS
    text = format_inspection(info)
    assert "complete (footer and summary)" in text and "/camera/image" in text and "30.00" in text


def test_recover_of_complete_file_keeps_everything(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.mcap"
    result = recover_mcap(recording, out)
    assert result.messages == CAMERA_FRAMES + CAMERA_FRAMES // 3
    assert result.metadata == 1
    assert _all_messages(out) == _all_messages(recording)
    assert inspect_mcap(out).complete


def test_fixture_has_several_chunks(recording: Path) -> None:
    # The cut tests below are only meaningful with many chunks.
    assert len(_chunk_spans(recording)) >= 5


@pytest.mark.parametrize("where", ["mid_first_chunk", "mid_chunk", "after_chunk", "after_chunk_plus_one",
                                   "before_data_end", "in_summary", "footer_magic"])
def test_cut_file_is_reported_and_recovered(recording: Path, tmp_path: Path, where: str) -> None:
    spans = _chunk_spans(recording)
    size = recording.stat().st_size
    offset = {
        "mid_first_chunk": (spans[0][0] + spans[0][1]) // 2,
        "mid_chunk": (spans[3][0] + spans[3][1]) // 2,
        "after_chunk": spans[2][1],
        "after_chunk_plus_one": spans[2][1] + 1,
        "before_data_end": _summary_start(recording) - 1,  # inside the DataEnd record
        "in_summary": (_summary_start(recording) + size) // 2,
        "footer_magic": size - 3,
    }[where]
    cut = _cut(recording, tmp_path / "cut.mcap", offset)
    info = inspect_mcap(cut)
    assert not info.complete
    assert "truncated" in info.problem
    assert "INCOMPLETE" in format_inspection(info)
    expected = _messages_of_chunks_ending_before(recording, offset)
    assert info.message_count == len(expected)

    fixed = tmp_path / "fixed.mcap"
    result = recover_mcap(cut, fixed)
    assert result.messages == len(expected)
    assert _all_messages(fixed) == expected
    assert inspect_mcap(fixed).complete


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_recover_keeps_every_complete_chunk_at_any_cut(recording: Path, tmp_path: Path, fraction: float) -> None:
    size = recording.stat().st_size
    offset = 9 + int(fraction * (size - 9))  # past the magic so the file is still recognisably MCAP
    cut = _cut(recording, tmp_path / "any.mcap", offset)
    fixed = tmp_path / "any_fixed.mcap"
    result = recover_mcap(cut, fixed)
    assert _all_messages(fixed) == _messages_of_chunks_ending_before(recording, offset)
    assert result.messages == len(_messages_of_chunks_ending_before(recording, offset))


def test_damaged_chunk_stops_reading_and_keeps_earlier_chunks(recording: Path, tmp_path: Path) -> None:
    spans = _chunk_spans(recording)
    raw = bytearray(recording.read_bytes())
    start, end = spans[2]
    raw[end - 5] ^= 0xFF  # inside the compressed data of the third chunk: its CRC no longer matches
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(raw))
    info = inspect_mcap(damaged)
    assert not info.complete and info.problem.startswith("damaged")
    fixed = tmp_path / "fixed.mcap"
    recover_mcap(damaged, fixed)
    assert _all_messages(fixed) == _messages_of_chunks_ending_before(recording, start)


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4])
def test_chunk_that_does_not_decompress_is_reported_damaged(tmp_path: Path, compression: CompressionType,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    # The codec's frame header of the third chunk is overwritten: zstd raises ZstdError, lz4 a RuntimeError.
    path = tmp_path / "rec.mcap"
    _write_recording(path, compression=compression)
    spans, data_at = _chunk_spans(path), chunk_data_offsets(path)
    raw = bytearray(path.read_bytes())
    raw[data_at[2]:data_at[2] + 8] = bytes(8)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(raw))
    info = inspect_mcap(damaged)
    assert not info.complete and info.problem.startswith(f"damaged after byte {spans[2][0]}")
    assert run_inspect(argparse.Namespace(recording=str(damaged))) == 1
    assert "damaged" in capsys.readouterr().out
    fixed = tmp_path / "fixed.mcap"
    recover_mcap(damaged, fixed)
    assert _all_messages(fixed) == _messages_of_chunks_ending_before(path, spans[2][0])


def test_cut_inside_the_header_recovers_an_empty_valid_file(recording: Path, tmp_path: Path) -> None:
    cut = _cut(recording, tmp_path / "header.mcap", 12)
    fixed = tmp_path / "fixed.mcap"
    assert recover_mcap(cut, fixed).messages == 0
    assert inspect_mcap(fixed).complete


def test_run_inspect_exit_codes(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_inspect(argparse.Namespace(recording=str(recording))) == 0
    cut = _cut(recording, tmp_path / "cut.mcap", recording.stat().st_size // 2)
    assert run_inspect(argparse.Namespace(recording=str(cut))) == 1
    assert "truncated" in capsys.readouterr().out


def test_run_recover_prints_how_many_were_kept(recording: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    offset = _chunk_spans(recording)[2][1]
    cut = _cut(recording, tmp_path / "cut.mcap", offset)
    out = tmp_path / "fixed.mcap"
    assert run_recover(argparse.Namespace(recording=str(cut), out=str(out), force=False)) == 0
    assert f"kept {len(_messages_of_chunks_ending_before(recording, offset))} messages" in capsys.readouterr().out


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SourceNotFoundError, match="does not exist"):
        inspect_mcap(tmp_path / "nope.mcap")


def test_directory(tmp_path: Path) -> None:
    with pytest.raises(RecordingIsDirectoryError, match="is a directory"):
        inspect_mcap(tmp_path)


def test_text_file_is_not_mcap(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a recording\n")
    with pytest.raises(NotMcapError, match="not an MCAP file"):
        inspect_mcap(text)


def test_file_shorter_than_magic_is_not_mcap(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(NotMcapError, match="too short"):
        inspect_mcap(_cut(recording, tmp_path / "tiny.mcap", 4))


def test_recover_refuses_to_overwrite_its_input(recording: Path, tmp_path: Path) -> None:
    cut = _cut(recording, tmp_path / "cut.mcap", 500)
    with pytest.raises(ConfigError, match="is the same file as RECORDING"):
        recover_mcap(cut, cut)


def test_recover_out_directory(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(SinkError, match="is a directory"):
        recover_mcap(recording, tmp_path)


def test_cli_inspect_and_recover(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = _cut(recording, tmp_path / "cut.mcap", _chunk_spans(recording)[3][1])
    assert main(["inspect", str(recording)]) == 0
    assert main(["inspect", str(cut)]) == 1
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(cut), "--out", str(fixed)]) == 0
    assert main(["inspect", str(fixed)]) == 0
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and f"kept {len(_messages_of_chunks_ending_before(recording, cut.stat().st_size))}" \
        in out


@pytest.mark.parametrize("kind", ["missing", "directory", "not_mcap"])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              kind: str) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    path = {"missing": tmp_path / "nope.mcap", "directory": tmp_path, "not_mcap": text}[kind]
    assert main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: ") and err.count("\n") == 1 and "Traceback" not in err


def test_inspect_shows_and_recover_keeps_the_depth_channel_levels(tmp_path: Path) -> None:
    # The sink's depth channel states its levels; inspect prints them, recover copies them.
    path = tmp_path / "run.mcap"
    with open(path, "wb") as file:
        writer = FrameWriter(file)
        writer.write_messages(0, {TOPIC_IMAGE: encode_image(np.zeros((16, 16, 3), np.uint8), timestamp_ns=0),
                                  TOPIC_DEPTH: encode_depth(np.zeros((8, 8), np.float32), timestamp_ns=0)})
        writer.finish()
    line = f"  {TOPIC_DEPTH} metadata: depth_levels='{DEPTH_LEVELS}'"
    assert line in format_inspection(inspect_mcap(path)).splitlines()
    recover_mcap(path, tmp_path / "copy.mcap")
    assert line in format_inspection(inspect_mcap(tmp_path / "copy.mcap")).splitlines()
    # Channels without metadata print no such line.
    assert sum("metadata:" in row for row in format_inspection(inspect_mcap(path)).splitlines()) == 1


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_recover_to_a_full_device_is_one_line_and_exit_2(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # /dev/full takes the writes into the buffer and fails (ENOSPC) when they are flushed; main: an OSError
    # traceback, exit 1.
    before = recording.read_bytes()
    assert main(["recover", str(recording), "--out", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: ") and err.count("\n") == 1, err
    assert "'/dev/full'" in err and "No space left on device" in err
    assert recording.read_bytes() == before
