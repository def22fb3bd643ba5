"""File sources: video clips, image folders, single images, and every bad source failing before the first frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import Writer

from stream.config import AppConfig, SourceConfig
from stream.errors import NoFramesError, SourceError, SourceNotFoundError
from stream.frame import Frame
from stream.record import record
from stream.sinks.mcap_sink import McapSink
from stream.sources import open_source
from stream.sources import video as video_module
from tests.conftest import endoscope_frame

# MJPG is lossy: a decoded frame differs from what was written by at most this much on average.
MJPG_MEAN_ABS_ERROR = 6.0


def read_all(source) -> list:
    frames = []
    while (frame := source.read()) is not None:
        frames.append(frame)
    return frames


def test_video_clip_frames_timestamps_and_end(make_clip) -> None:
    path = make_clip(frames=12, size=(160, 120), fps=20.0)
    source = open_source(str(path), SourceConfig())
    try:
        assert source.live is False
        assert source.fps == 20.0
        frames = read_all(source)
        assert source.read() is None  # the end stays the end
    finally:
        source.close()
    assert [f.index for f in frames] == list(range(12))
    # The container's presentation times: frame k at k / fps, to the microsecond.
    assert all(abs(f.timestamp_ns - k * 50_000_000) <= 1_000 for k, f in enumerate(frames))
    for k, frame in enumerate(frames):
        assert frame.image.shape == (120, 160, 3) and frame.image.dtype == np.uint8
        error = np.abs(frame.image.astype(float) - endoscope_frame(k).astype(float)).mean()
        assert error < MJPG_MEAN_ABS_ERROR
        assert frame.source == str(path)


_OPENCV_CAPTURE = cv2.VideoCapture


class _ZeroTimeCapture:
    """A real capture whose container reports no time (POS_MSEC 0, like some muxers)."""

    def __init__(self, *args) -> None:
        self._capture = _OPENCV_CAPTURE(*args)

    def get(self, prop: int) -> float:
        return 0.0 if prop == cv2.CAP_PROP_POS_MSEC else self._capture.get(prop)

    def __getattr__(self, name: str):
        return getattr(self._capture, name)


def test_video_without_container_times_falls_back_to_index_over_fps(make_clip, monkeypatch) -> None:
    path = make_clip(frames=6, fps=25.0)
    monkeypatch.setattr(video_module.cv2, "VideoCapture", _ZeroTimeCapture)
    source = open_source(str(path), SourceConfig())
    frames = read_all(source)
    source.close()
    assert [f.timestamp_ns for f in frames] == [round(k * 1e9 / 25.0) for k in range(6)]


def test_truncated_video_delivers_frames_before_the_cut_then_ends(make_clip, tmp_path) -> None:
    path = make_clip(frames=12)
    full = read_all(open_source(str(path), SourceConfig()))
    cut = tmp_path / "cut.avi"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    source = open_source(str(cut), SourceConfig())
    frames = read_all(source)
    source.close()
    assert 1 <= len(frames) < 12
    # Every frame decodes exactly as in the complete file: the one the cut goes through is not delivered.
    for got, expected in zip(frames, full, strict=False):
        assert got.index == expected.index and got.timestamp_ns == expected.timestamp_ns
        assert np.array_equal(got.image, expected.image)


def test_image_folder_natural_order_and_rate(tmp_path) -> None:
    for k in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), endoscope_frame(k))
    (tmp_path / "notes.txt").write_text("not an image")
    source = open_source(str(tmp_path), SourceConfig(fps=10.0))
    frames = read_all(source)
    source.close()
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.timestamp_ns for f in frames] == [0, 100_000_000, 200_000_000]
    for frame, k in zip(frames, (1, 2, 10), strict=True):  # PNG is lossless
        assert np.array_equal(frame.image, endoscope_frame(k))


def test_image_folder_skips_an_undecodable_file_and_leaves_a_time_gap(tmp_path) -> None:
    cv2.imwrite(str(tmp_path / "a0.png"), endoscope_frame(0))
    (tmp_path / "a1.png").write_bytes(b"\x89PNG broken")
    cv2.imwrite(str(tmp_path / "a2.png"), endoscope_frame(2))
    warnings: list[str] = []
    source = open_source(str(tmp_path), SourceConfig(), log=warnings.append)
    frames = read_all(source)
    assert [f.index for f in frames] == [0, 1]
    assert [f.timestamp_ns for f in frames] == [0, round(2 * 1e9 / 30.0)]  # default 30 fps
    assert len(warnings) == 1 and "a1.png" in warnings[0]


def test_an_image_removed_while_the_folder_is_read_is_skipped_as_gone(tmp_path) -> None:
    for index in range(3):
        cv2.imwrite(str(tmp_path / f"a{index}.png"), endoscope_frame(index))
    warnings: list[str] = []
    source = open_source(str(tmp_path), SourceConfig(), log=warnings.append)
    (tmp_path / "a1.png").unlink()  # after the listing and the first frame
    frames = read_all(source)
    assert [f.index for f in frames] == [0, 1]
    # main: "cannot be read (No such file or directory); check its permissions", the wrong fix.
    assert len(warnings) == 1 and "a1.png" in warnings[0] and "is gone (removed or renamed" in warnings[0]


def test_single_image_is_one_frame(tmp_path) -> None:
    path = tmp_path / "still.jpg"
    cv2.imwrite(str(path), endoscope_frame(3))
    source = open_source(str(path), SourceConfig())
    frames = read_all(source)
    assert len(frames) == 1 and frames[0].index == 0 and frames[0].timestamp_ns == 0
    assert frames[0].image.shape == (120, 160, 3)


def test_image_layouts_become_frame_layouts(tmp_path) -> None:
    gray16 = (np.arange(120 * 160, dtype=np.uint16).reshape(120, 160) * 3)
    cv2.imwrite(str(tmp_path / "g16.png"), gray16)
    bgra = np.dstack([endoscope_frame(0), np.full((120, 160), 200, np.uint8)])
    cv2.imwrite(str(tmp_path / "bgra.png"), bgra)
    frame16 = open_source(str(tmp_path / "g16.png"), SourceConfig()).read()
    assert frame16.image.dtype == np.uint16 and np.array_equal(frame16.image, gray16)
    frame_bgra = open_source(str(tmp_path / "bgra.png"), SourceConfig()).read()
    assert np.array_equal(frame_bgra.image, endoscope_frame(0))  # alpha dropped, colour kept


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


BAD_SOURCES = {
    "missing path": (lambda d: str(d / "nope.mp4"), SourceNotFoundError),
    "empty file": (lambda d: str(_write(d / "empty.mp4", b"")), SourceError),
    "random bytes named .mp4": (
        lambda d: str(_write(d / "noise.mp4", np.random.default_rng(0).bytes(4096))), SourceError),
    "folder without images": (lambda d: str(_write(d / "readme.txt", b"x").parent), NoFramesError),
    "text file": (lambda d: str(_write(d / "notes.txt", b"hello")), SourceError),
    "undecodable image": (lambda d: str(_write(d / "broken.png", b"\x89PNG nope")), NoFramesError),
    "missing device": (lambda d: "/dev/video9", SourceNotFoundError),
    "missing v4l2 index": (lambda d: "v4l2:7", SourceNotFoundError),
    "malformed v4l2": (lambda d: "v4l2:front", SourceError),
    "device that is not a camera": (lambda d: "/dev/null", SourceError),  # through the real OpenCV V4L2 backend
}


@pytest.mark.parametrize("case", sorted(BAD_SOURCES))
def test_bad_source_fails_before_the_first_frame(case: str, tmp_path) -> None:
    make_uri, error = BAD_SOURCES[case]
    uri = make_uri(tmp_path)
    if uri in ("/dev/video9", "v4l2:7") and Path(uri.replace("v4l2:", "/dev/video")).exists():
        pytest.skip(f"{uri} exists on this machine")
    with pytest.raises(error) as caught:
        open_source(uri, SourceConfig())
    message = str(caught.value)
    assert uri in message and "\n" not in message  # one line naming what was given


def test_video_cut_before_its_first_frame_fails_at_open(make_clip, tmp_path) -> None:
    path = make_clip(frames=3)
    cut = _write(tmp_path / "header_only.avi", path.read_bytes()[:400])
    with pytest.raises(SourceError) as caught:  # may open (NoFramesError) or not (SourceError): never a frame
        open_source(str(cut), SourceConfig())
    assert str(cut) in str(caught.value)


def test_mcap_recording_replays_its_frames(make_clip, tmp_path) -> None:
    clip = make_clip(frames=8, fps=20.0)
    recording = tmp_path / "run.mcap"
    record(str(clip), recording, AppConfig())
    original = read_all(open_source(str(clip), SourceConfig()))
    source = open_source(str(recording), SourceConfig())
    replayed = read_all(source)
    source.close()
    assert source.live is False
    assert [f.timestamp_ns for f in replayed] == [f.timestamp_ns for f in original]
    assert all(np.array_equal(r.image, o.image) for r, o in zip(replayed, original, strict=True))  # lossless


def test_mcap_without_frames_is_no_frames(tmp_path) -> None:
    path = tmp_path / "empty.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.finish()
    with pytest.raises(NoFramesError) as caught:
        open_source(str(path), SourceConfig())
    assert str(path) in str(caught.value)


def _decoded(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def test_an_mjpg_video_hands_each_frame_its_own_jpeg_and_decodes_as_before(make_clip) -> None:
    path = make_clip(frames=10, size=(160, 120))
    source = open_source(str(path), SourceConfig())
    frames = read_all(source)
    source.close()
    plain = cv2.VideoCapture(str(path))
    for frame in frames:
        ok, image = plain.read()
        # The image is the decoding capture's, bit for bit; its JPEG file is the packet it came from.
        assert ok and np.array_equal(frame.image, image)
        assert frame.camera_jpeg is not None and frame.camera_jpeg[:2] == b"\xff\xd8"
        # Another JPEG decoder (libjpeg-turbo against FFmpeg's) differs by a fraction of a level on average.
        assert cv2.absdiff(_decoded(frame.camera_jpeg), frame.image).mean() < 1.5
    plain.release()


def test_camera_jpegs_stop_when_the_two_captures_fall_out_of_step(make_clip) -> None:
    source = open_source(str(make_clip(frames=6)), SourceConfig())
    first = source.read()  # decoded at open, with its packet (and the frames read ahead with theirs)
    source._packets.read()  # the packet capture one frame ahead, as after a packet the decoder skipped
    rest = read_all(source)
    source.close()
    has_jpeg = [frame.camera_jpeg is not None for frame in [first, *rest]]
    # The frames decoded before the skip have theirs; from the first out of step on, none has.
    assert len(rest) == 5 and has_jpeg[0] and not has_jpeg[-1]
    assert has_jpeg == sorted(has_jpeg, reverse=True)


def test_a_video_of_another_codec_has_no_camera_jpeg(tmp_path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (160, 120))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write FFV1")
    for index in range(3):
        writer.write(endoscope_frame(index, (160, 120)))
    writer.release()
    source = open_source(str(path), SourceConfig())
    frames = read_all(source)
    source.close()
    assert len(frames) == 3 and all(frame.camera_jpeg is None for frame in frames)


def test_a_replayed_recording_hands_on_its_recorded_jpeg(tmp_path) -> None:
    # A recording made from a camera's JPEGs stores them as they came; its replay hands them on again.
    image = endoscope_frame(0, (160, 120))
    data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()
    path = tmp_path / "run.mcap"
    sink = McapSink(path, log=lambda line: None)
    sink.write(Frame(index=0, timestamp_ns=0, image=image, source="test", camera_jpeg=data))
    sink.close()
    source = open_source(str(path), SourceConfig())
    (replayed,) = read_all(source)
    source.close()
    assert replayed.camera_jpeg == data
    assert np.array_equal(replayed.image, _decoded(data))
