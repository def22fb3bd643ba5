"""Garbage is never read as a video, and a truncated video plays only its whole frames (round 16).

FFmpeg probes a file's content whatever its name: some random byte strings open as a raw H.263
stream or as CD+G graphics and "decode" to a black frame (status ok, exit 0).  A cut video's last
packet is decoded too, its missing part concealed.  Ground truth here: random bytes are not a video;
a cut file's frames are the complete file's first frames, bit for bit (the same decoder).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stream.cli import main
from stream.config import SourceConfig
from stream.errors import SourceError
from stream.sources import open_source
from tests.conftest import endoscope_frame

SIZES = (64, 1024, 4096, 65536)
SUFFIXES = (".avi", ".mp4", ".mkv", ".mpg", ".ts", ".mjpeg")
#: Draws (seed, size, suffix) that main's OpenCV/FFmpeg opened and decoded, found by 600 seeds of
#: :func:`_draws`: five raw H.263 streams (352 x 288, 176 x 144, 1408 x 1152 at 25 fps) and one CD+G
#: (300 x 216 at 300 fps); the file kept from round 15 (4 KiB named corrupt.avi) was an H.263 one too.
DECODED_BY_FFMPEG = [(6, 65536, ".mp4"), (34, 64, ".mp4"), (157, 65536, ".ts"), (276, 65536, ".mpg"),
                     (420, 65536, ".mp4"), (478, 65536, ".avi")]


def _draws(seed: int):
    """Random byte strings of each size, named with each suffix, in a fixed order."""
    rng = np.random.default_rng(seed)
    for size in SIZES:
        for suffix in SUFFIXES:
            yield size, suffix, rng.bytes(size)


def _draw(seed: int, size: int, suffix: str) -> bytes:
    return next(data for s, x, data in _draws(seed) if (s, x) == (size, suffix))


def _assert_refused(path: Path) -> None:
    with pytest.raises(SourceError) as refused:
        source = open_source(str(path), SourceConfig(), log=lambda line: None)
        source.close()
    message = str(refused.value)
    assert str(path) in message and "\n" not in message
    assert "name no video container" in message


@pytest.mark.parametrize("draw", DECODED_BY_FFMPEG, ids=lambda d: f"seed{d[0]}-{d[1]}B{d[2]}")
def test_random_bytes_ffmpeg_decodes_are_refused(draw: tuple[int, int, str], tmp_path: Path) -> None:
    seed, size, suffix = draw
    path = tmp_path / f"corrupt{suffix}"
    path.write_bytes(_draw(seed, size, suffix))
    _assert_refused(path)


def test_random_bytes_of_every_size_and_suffix_are_refused(tmp_path: Path) -> None:
    # 60 seeds x 4 sizes x 6 suffixes = 1440 files, among them two that main decoded.
    for seed in range(60):
        for size, suffix, data in _draws(seed):
            path = tmp_path / f"noise{seed}_{size}{suffix}"
            path.write_bytes(data)
            _assert_refused(path)
            path.unlink()


def test_random_bytes_are_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "corrupt.avi"
    path.write_bytes(_draw(478, 65536, ".avi"))  # main: "1 frames ... (end of stream)", exit 0
    stats = tmp_path / "stats.json"
    assert main(["--source", str(path), "--headless", "--pace", "asap", "--stats-json", str(stats)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("oralstream: error: video file ") and str(path) in err[0]
    assert not stats.exists()


#: (suffix, FOURCC) pairs OpenCV's FFmpeg writes: a video of each container the sniffer knows.
WRITERS = [(".avi", "MJPG"), (".mjpeg", "MJPG"), (".mp4", "mp4v"), (".mov", "mp4v"), (".mkv", "XVID"),
           (".webm", "VP80"), (".ts", "mp4v"), (".flv", "FLV1"), (".wmv", "WMV2"), (".mpg", "PIM1")]
FRAMES = 20


def _write_video(path: Path, fourcc: str) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 20.0, (160, 120))
    if not writer.isOpened():
        pytest.skip(f"this OpenCV cannot write {fourcc} into {path.suffix}")
    for index in range(FRAMES):
        writer.write(endoscope_frame(index, (160, 120)))
    writer.release()
    return path


def _read_all(path: Path) -> list:
    source = open_source(str(path), SourceConfig(), log=lambda line: None)
    frames = []
    while (frame := source.read()) is not None:
        frames.append(frame)
    assert source.read() is None
    source.close()
    return frames


@pytest.mark.parametrize(("suffix", "fourcc"), WRITERS, ids=[s for s, _ in WRITERS])
def test_a_whole_video_of_each_container_plays_every_frame(suffix: str, fourcc: str, tmp_path: Path) -> None:
    frames = _read_all(_write_video(tmp_path / f"clip{suffix}", fourcc))
    assert [frame.index for frame in frames] == list(range(FRAMES))


@pytest.mark.parametrize(("suffix", "fourcc"), WRITERS, ids=[s for s, _ in WRITERS])
@pytest.mark.parametrize("cut", [1024, 0.1, 0.5, 0.99], ids=["1KiB", "10%", "50%", "99%"])
def test_a_truncated_video_plays_only_whole_frames_or_is_refused(suffix: str, fourcc: str, cut: float,
                                                                  tmp_path: Path) -> None:
    whole = _write_video(tmp_path / f"whole{suffix}", fourcc)
    expected = _read_all(whole)
    data = whole.read_bytes()
    cut_path = tmp_path / f"cut{suffix}"
    cut_path.write_bytes(data[: cut if isinstance(cut, int) else int(len(data) * cut)])
    try:
        frames = _read_all(cut_path)
    except SourceError as refused:
        assert str(cut_path) in str(refused) and "\n" not in str(refused)
        return
    assert 1 <= len(frames) <= FRAMES  # a cut through the index alone loses no frame
    for got, want in zip(frames, expected, strict=False):
        assert got.index == want.index and got.timestamp_ns == want.timestamp_ns
        assert np.array_equal(got.image, want.image), f"frame {got.index} differs from the complete file's"


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_a_link_to_a_device_named_as_a_video_is_refused_as_a_device(tmp_path: Path) -> None:
    # main: "is empty (0 bytes); pass a complete recording", the size a device reports.
    link = tmp_path / "clip.avi"
    link.symlink_to("/dev/zero")
    with pytest.raises(SourceError, match=r"'.*clip\.avi' is a character device, not a regular file"):
        open_source(str(link), SourceConfig())


def test_mjpeg_frames_padded_after_their_end_all_play(tmp_path: Path) -> None:
    # A writer may pad each JPEG after its EOI (64 zero bytes here, inside each packet FFmpeg hands
    # over): that is no cut, so every frame plays, the last one too.
    frames = [cv2.imencode(".jpg", endoscope_frame(index, (160, 120)))[1].tobytes() for index in range(10)]
    path = tmp_path / "padded.mjpeg"
    path.write_bytes(b"".join(frame + bytes(64) for frame in frames))
    assert [frame.index for frame in _read_all(path)] == list(range(10))
