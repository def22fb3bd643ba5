"""``oralstream record``: raw frames in, the same frames back out of the replay source."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import cv2
import numpy as np
import pytest

from stream.cli import main
from stream.config import SourceConfig, load_config
from stream.errors import ConfigError, SinkError, SourceNotFoundError
from stream.frame import Frame
from stream.mcap_tools import inspect_mcap
from stream.record import RawRecordingSink, record
from stream.sources import open_source
from stream.sources.mcap_source import McapSource

FPS = 25.0


def _clip(path: Path, frames: int = 12, size: tuple[int, int] = (160, 120)) -> Path:
    """An MJPG .avi of a moving smooth blob (JPEG loses detail, which must not matter: the
    recording stores the frames as decoded)."""
    width, height = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size)
    y, x = np.mgrid[0:height, 0:width]
    for k in range(frames):
        blob = 200 * np.exp(-((x - 40 - 5 * k) ** 2 + (y - 60) ** 2) / 800.0)
        image = np.clip(30 + blob, 0, 255).astype(np.uint8)
        writer.write(cv2.merge([image // 2, image // 2, image]))
    writer.release()
    return path


def _read_all(source) -> list[Frame]:
    frames = []
    try:
        while (frame := source.read()) is not None:
            frames.append(frame)
    finally:
        source.close()
    return frames


class _SyntheticSource:
    """A file-like source of ``count`` frames; optionally sends SIGINT to this process when
    frame ``interrupt_at`` is read (as a user pressing Ctrl-C mid-recording)."""

    live = False
    fps = FPS
    uri = "synthetic"

    def __init__(self, images: list[np.ndarray], *, interrupt_at: int | None = None) -> None:
        self._images = images
        self._interrupt_at = interrupt_at
        self._index = 0

    def read(self) -> Frame | None:
        if self._index == self._interrupt_at:
            os.kill(os.getpid(), signal.SIGINT)
        if self._index >= len(self._images):
            return None
        frame = Frame(index=self._index, timestamp_ns=1_000 + self._index * 40_000_000,
                      image=self._images[self._index], source=self.uri)
        self._index += 1
        return frame

    def close(self) -> None:
        """Nothing to release."""


def test_replay_gives_identical_pixels_and_timestamps(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.avi")
    out = tmp_path / "rec.mcap"
    result = record(str(clip), out, load_config())
    assert result.stop_reason == "end" and result.stats["frames"] == 12 and result.stats["dropped"] == 0

    direct = _read_all(open_source(str(clip), SourceConfig()))
    replayed = _read_all(McapSource(str(out), SourceConfig()))
    assert len(replayed) == len(direct) == 12
    for a, b in zip(direct, replayed, strict=True):
        assert a.timestamp_ns == b.timestamp_ns
        assert a.image.dtype == b.image.dtype and np.array_equal(a.image, b.image)

    info = inspect_mcap(out)
    assert info.complete
    assert [(t.topic, t.schema_name, t.message_count) for t in info.topics] == \
        [("/camera/image", "foxglove.CompressedImage", 12)]


def test_max_frames(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.avi")
    out = tmp_path / "rec.mcap"
    result = record(str(clip), out, load_config(overrides={"pipeline": {"max_frames": 5}}))
    assert result.stop_reason == "max_frames"
    assert len(_read_all(McapSource(str(out), SourceConfig()))) == 5


def test_uint16_gray_and_color_frames_are_stored_losslessly(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    # Noise is the hardest case for a codec: any loss would show.
    images = [rng.integers(0, 65536, (30, 40), dtype=np.uint16) for _ in range(3)]
    monkeypatch.setattr("stream.record.open_source", lambda *a, **k: _SyntheticSource(images))
    out = tmp_path / "gray16.mcap"
    record("synthetic", out, load_config())
    replayed = _read_all(McapSource(str(out), SourceConfig()))
    assert [f.timestamp_ns for f in replayed] == [1_000 + i * 40_000_000 for i in range(3)]
    for image, frame in zip(images, replayed, strict=True):
        assert frame.image.dtype == np.uint16 and np.array_equal(frame.image, image)


def test_sigint_stops_and_finalizes_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    images = [np.full((24, 32, 3), i, np.uint8) for i in range(200)]
    monkeypatch.setattr("stream.record.open_source", lambda *a, **k: _SyntheticSource(images, interrupt_at=20))
    out = tmp_path / "interrupted.mcap"
    result = record("synthetic", out, load_config())
    assert result.stop_reason == "SIGINT" and result.exit_code == 130
    info = inspect_mcap(out)
    assert info.complete  # footer and summary written on the way out
    written = _read_all(McapSource(str(out), SourceConfig()))
    assert 0 < len(written) == result.stats["frames"] < len(images)
    for frame in written:
        assert np.array_equal(frame.image, images[frame.index])


def test_sink_close_is_idempotent_and_refuses_later_frames(tmp_path: Path) -> None:
    sink = RawRecordingSink(tmp_path / "one.mcap")
    sink.write(Frame(index=0, timestamp_ns=0, image=np.zeros((8, 8), np.uint8), source="t"))
    sink.close()
    sink.close()
    assert inspect_mcap(tmp_path / "one.mcap").complete
    with pytest.raises(SinkError, match="already closed"):
        sink.write(Frame(index=1, timestamp_ns=1, image=np.zeros((8, 8), np.uint8), source="t"))


def test_missing_source_leaves_no_file(tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    with pytest.raises(SourceNotFoundError, match="does not exist"):
        record(str(tmp_path / "nope.avi"), out, load_config())
    assert not out.exists()


def test_out_is_a_directory(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.avi", frames=2)
    with pytest.raises(SinkError, match="is a directory"):
        record(str(clip), tmp_path, load_config())


def test_out_folder_missing(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.avi", frames=2)
    with pytest.raises(SinkError, match="existing, writable folder"):
        record(str(clip), tmp_path / "no" / "rec.mcap", load_config())


def test_out_is_the_source(tmp_path: Path) -> None:
    clip = _clip(tmp_path / "clip.avi", frames=2)
    out = tmp_path / "rec.mcap"
    record(str(clip), out, load_config())
    with pytest.raises(ConfigError, match="is the same file as --source"):
        record(str(out), out, load_config())


def test_cli_record(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clip = _clip(tmp_path / "clip.avi")
    out = tmp_path / "rec.mcap"
    assert main(["record", "--source", str(clip), "--out", str(out), "--max-frames", "4"]) == 0
    assert "recorded 4 frames (0 dropped)" in capsys.readouterr().out
    assert inspect_mcap(out).topics[0].message_count == 4


def test_cli_record_bad_source_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", "--source", str(tmp_path / "nope.avi"), "--out", str(tmp_path / "r.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: ") and err.count("\n") == 1
    assert not (tmp_path / "r.mcap").exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_cli_record_to_a_full_device_is_one_line_and_exit_2(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    # /dev/full takes the writes into the buffer and fails (ENOSPC) when the end is flushed; main: an
    # OSError traceback from the sink's close, exit 1.
    clip = _clip(tmp_path / "clip.avi", frames=4)
    assert main(["record", "--source", str(clip), "--out", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: ") and err.count("\n") == 1, err
    assert "'/dev/full'" in err and "No space left on device" in err
