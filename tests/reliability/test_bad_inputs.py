"""Bad inputs: each one gives one clear error line, exit status 2 and no traceback, before any long work.

Every case runs ``stream.cli.main`` in-process with the file descriptors captured (so OpenCV's
and FFmpeg's own stderr output would show up too); a sample of them also runs as a real
``python -m stream`` process, to show the process prints the same one line and exits 2.
Inputs that are odd but usable (16-bit, RGBA, gray, 8x8, 4K images, a truncated video,
blank frames inside a stream) must run to the end instead.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import Writer

from stream.cli import EXIT_ERROR, main
from stream.mcap_schema import (
    TOPIC_CAMERA_CALIBRATION,
    TOPIC_DEPTH,
    TOPIC_DEPTH_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_LATENCY,
    TOPIC_NAV,
)
from tests.conftest import endoscope_frame
from tests.reliability.helpers import (
    FFMPEG_LOG,
    LIBPNG_LOG,
    assert_one_error_line,
    nav_commands,
    run_cli,
    topic_counts,
)

TOPICS = (TOPIC_IMAGE, TOPIC_DEPTH, TOPIC_NAV, TOPIC_LATENCY, TOPIC_CAMERA_CALIBRATION, TOPIC_DEPTH_CALIBRATION)
RUN = ("--headless", "--pace", "asap", "--quiet")

# Each case builds its input in the folder given and returns (arguments, texts the error line must quote).
Case = Callable[[Path, Path], tuple[list[str], list[str]]]


def _file(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


def _recording(folder: Path, clip: Path) -> Path:
    """A complete MCAP recording of ``clip`` written by ``oralstream record``."""
    path = folder / "recording.mcap"
    assert main(["record", "--source", str(clip), "--out", str(path)]) == 0
    return path


def _config(folder: Path, text: str) -> Path:
    return _file(folder, "settings.toml", text.encode())


def _missing_path(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = folder / "nowhere.mp4"
    return ["--source", str(path)], [str(path), "does not exist"]


def _empty_file(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _file(folder, "empty.mp4", b"")
    return ["--source", str(path)], [str(path), "empty"]


def _random_bytes_mp4(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _file(folder, "noise.mp4", np.random.default_rng(8).integers(0, 256, 200_000, np.uint8).tobytes())
    return ["--source", str(path)], [str(path), "cannot be opened as a video"]


def _text_file(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _file(folder, "notes.txt", b"patient 12, intubation at 10:42\n")
    return ["--source", str(path)], [str(path), "not a known kind"]


def _text_named_mp4(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _file(folder, "notes.mp4", b"patient 12, intubation at 10:42\n" * 100)
    return ["--source", str(path)], [str(path), "cannot be opened as a video"]


def _directory(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = folder / "no_images"
    path.mkdir()
    (path / "readme.txt").write_text("no frames here")
    return ["--source", str(path)], [str(path), "contains no images"]


def _mcap_without_frames(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = folder / "empty.mcap"
    with path.open("wb") as file:
        writer = Writer(file)
        writer.start(profile="", library="test")
        writer.finish()
    return ["--source", str(path)], [str(path), TOPIC_IMAGE]


def _mcap_cut(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    whole = _recording(folder, clip).read_bytes()
    path = _file(folder, "cut.mcap", whole[: len(whole) * 2 // 3])  # as a killed writer leaves it
    return ["--source", str(path)], [str(path), "oralstream recover"]


def _mcap_damaged(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    data = bytearray(_recording(folder, clip).read_bytes())
    start = len(data) // 4
    data[start: start + 4096] = np.random.default_rng(3).integers(0, 256, 4096, np.uint8).tobytes()
    path = _file(folder, "damaged.mcap", bytes(data))
    return ["--source", str(path)], [str(path)]


def _mcap_garbage(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _file(folder, "garbage.mcap", np.random.default_rng(4).integers(0, 256, 5000, np.uint8).tobytes())
    return ["--source", str(path)], [str(path), "not an MCAP file"]


def _missing_device(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    if Path("/dev/video9").exists():
        pytest.skip("this machine has a /dev/video9")
    return ["--source", "/dev/video9"], ["/dev/video9", "does not exist"]


def _missing_camera_index(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    if Path("/dev/video7").exists():
        pytest.skip("this machine has a /dev/video7")
    return ["--source", "v4l2:7"], ["v4l2:7", "/dev/video7"]


def _malformed_camera(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", "v4l2:front"], ["v4l2:front", "v4l2:N"]


def _unknown_pace(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--pace", "warp"], ["--pace", "'warp'"]


def _malformed_toml(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _config(folder, "[pipeline\npace = asap\n")
    return ["--source", str(clip), "--config", str(path)], [str(path), "not valid TOML", "line 1"]


def _unknown_key(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _config(folder, "[sinks]\nmcap_path = 'run.mcap'\n")
    return ["--source", str(clip), "--config", str(path)], ["'mcap_path'", "[sinks]", "known keys"]


def _out_of_range(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _config(folder, "[source]\nstall_timeout_s = -1.0\n")
    return ["--source", str(clip), "--config", str(path)], ["source.stall_timeout_s", "-1.0"]


def _wrong_type(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = _config(folder, "[pipeline]\nmax_frames = 'ten'\n")
    return ["--source", str(clip), "--config", str(path)], ["pipeline.max_frames", "'ten'"]


def _missing_config(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = folder / "absent.toml"
    return ["--source", str(clip), "--config", str(path)], [str(path), "does not exist"]


def _mcap_is_directory(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--mcap", str(folder)], ["--mcap", str(folder), "is a directory"]


def _rrd_is_directory(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--rrd", str(folder)], ["--rrd", str(folder), "is a directory"]


def _stats_is_directory(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--stats-json", str(folder)], ["--stats-json", str(folder), "is a directory"]


def _mcap_folder_missing(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = folder / "no" / "such" / "run.mcap"
    return ["--source", str(clip), "--mcap", str(path)], ["--mcap", str(path), "does not exist"]


def _mcap_under_a_file(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    path = clip / "run.mcap"
    return ["--source", str(clip), "--mcap", str(path)], ["--mcap", str(path)]


def _rrd_unwritable(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    # /proc/self takes no new files, not even from root.
    return ["--source", str(clip), "--rrd", "/proc/self/run.rrd"], ["--rrd", "/proc/self/run.rrd", "not writable"]


def _mcap_unwritable(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--mcap", "/proc/self/run.mcap"], ["--mcap", "/proc/self/run.mcap"]


def _mcap_read_only_folder(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders; the /proc cases cover unwritable paths")
    locked = folder / "locked"
    locked.mkdir(mode=0o555)
    path = locked / "run.mcap"
    return ["--source", str(clip), "--mcap", str(path)], ["--mcap", str(path), "not writable"]


def _bad_work_size(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--work-size", "320by240"], ["--work-size", "'320by240'"]


def _huge_highlight_k(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    # main: numpy overflow RuntimeWarnings on every frame, and exit 0.
    path = _config(folder, "[sfs.preprocess]\nhighlight_k = 1e308\n")
    return ["--source", str(clip), "--config", str(path)], ["sfs.preprocess.highlight_k", "1e+308", "(0, 1000]"]


def _nan_gamma_flag(folder: Path, clip: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(clip), "--gamma", "nan"], ["--gamma", "sfs.camera.gamma", "finite", "nan"]


BAD_INPUTS: dict[str, Case] = {
    "missing path": _missing_path,
    "empty file": _empty_file,
    "random bytes named .mp4": _random_bytes_mp4,
    "text file": _text_file,
    "text file named .mp4": _text_named_mp4,
    "directory without images": _directory,
    "MCAP without frames": _mcap_without_frames,
    "MCAP cut by a crash": _mcap_cut,
    "MCAP with a damaged chunk": _mcap_damaged,
    "random bytes named .mcap": _mcap_garbage,
    "device /dev/video9": _missing_device,
    "camera v4l2:7": _missing_camera_index,
    "camera v4l2:front": _malformed_camera,
    "unknown --pace": _unknown_pace,
    "malformed TOML": _malformed_toml,
    "unknown config key": _unknown_key,
    "out-of-range config value": _out_of_range,
    "wrong config type": _wrong_type,
    "missing config file": _missing_config,
    "--mcap is a directory": _mcap_is_directory,
    "--rrd is a directory": _rrd_is_directory,
    "--stats-json is a directory": _stats_is_directory,
    "--mcap in a missing folder": _mcap_folder_missing,
    "--mcap under a regular file": _mcap_under_a_file,
    "--rrd unwritable": _rrd_unwritable,
    "--mcap unwritable": _mcap_unwritable,
    "--mcap in a read-only folder": _mcap_read_only_folder,
    "malformed --work-size": _bad_work_size,
    "huge sfs.preprocess.highlight_k": _huge_highlight_k,
    "NaN --gamma": _nan_gamma_flag,
}
#: The cases also run as a real process: one of each kind of error path.
IN_A_PROCESS = ("random bytes named .mp4", "MCAP cut by a crash", "MCAP with a damaged chunk", "device /dev/video9",
                "malformed TOML", "--rrd unwritable", "huge sfs.preprocess.highlight_k")


@pytest.fixture
def clip(make_clip) -> Path:
    return make_clip(frames=8, size=(160, 120), fps=20.0)


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_error_line(case: str, clip: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # a default .rrd, if one were chosen, lands here
    folder = tmp_path / "case"
    folder.mkdir()
    args, quoted = BAD_INPUTS[case](folder, clip)
    capfd.readouterr()  # drop what building the input printed
    try:
        status = main([*args, *RUN])
    except SystemExit as exit_:  # argparse exits rather than returning
        status = exit_.code
    out, err = capfd.readouterr()
    assert status == EXIT_ERROR
    assert out == ""
    # FFmpeg reads its log level once, when this test process first touched a video; in a
    # fresh process the command silences it (test_bad_input_in_a_real_process checks that).
    assert_one_error_line(err, *quoted, ignore=re.compile(f"{FFMPEG_LOG.pattern}|{LIBPNG_LOG.pattern}"))


@pytest.mark.parametrize("case", IN_A_PROCESS)
def test_bad_input_in_a_real_process(case: str, clip: Path, tmp_path: Path) -> None:
    folder = tmp_path / "case"
    folder.mkdir()
    args, quoted = BAD_INPUTS[case](folder, clip)
    result = run_cli(*args, *RUN)
    assert result.returncode == EXIT_ERROR
    assert result.stdout == ""
    assert_one_error_line(result.stderr, *quoted)


def test_truncated_video_processes_the_frames_before_the_cut_then_ends(make_clip, tmp_path: Path) -> None:
    frames = 40
    whole = make_clip(frames=frames, size=(160, 120), fps=20.0).read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(whole[: len(whole) // 2])
    out = tmp_path / "run.mcap"
    result = run_cli("--source", str(cut), "--mcap", str(out), "--headless", "--pace", "asap")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "(end of stream)" in result.stderr
    counts = topic_counts(out)
    # MJPG frames are all about the same size, so half the bytes hold about half the frames;
    # the bound leaves 5 frames for the AVI header and the frame the cut goes through.
    processed = counts[TOPIC_IMAGE]
    assert frames // 2 - 5 <= processed < frames
    assert all(counts[topic] == processed for topic in TOPICS)


def _image(kind: str) -> np.ndarray:
    frame = endoscope_frame(0)
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    return {
        "16-bit gray": gray.astype(np.uint16) * 257,
        "16-bit colour": frame.astype(np.uint16) * 257,
        "RGBA": cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA),
        "8-bit gray": gray,
        "8x8": cv2.resize(frame, (8, 8), interpolation=cv2.INTER_AREA),
        "4K": cv2.resize(frame, (3840, 2160), interpolation=cv2.INTER_LINEAR),
    }[kind]


@pytest.mark.parametrize("kind", ["16-bit gray", "16-bit colour", "RGBA", "8-bit gray", "8x8", "4K"])
def test_odd_but_usable_image_runs_to_the_end(kind: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    image = tmp_path / "frame.png"
    assert cv2.imwrite(str(image), _image(kind))
    out = tmp_path / "run.mcap"
    assert main(["--source", str(image), "--mcap", str(out), *RUN]) == 0
    assert "error" not in capfd.readouterr().err
    assert topic_counts(out) == dict.fromkeys(TOPICS, 1)


@pytest.mark.parametrize("shape", [(1, 160, 3), (120, 1, 3), (4, 4, 3)])
def test_image_too_small_for_shading_is_one_error_line(shape: tuple[int, int, int], tmp_path: Path,
                                                       capfd: pytest.CaptureFixture[str]) -> None:
    image = tmp_path / "sliver.png"
    assert cv2.imwrite(str(image), np.full(shape, 128, np.uint8))
    assert main(["--source", str(image), *RUN]) == EXIT_ERROR
    assert_one_error_line(capfd.readouterr().err, str(shape[:2]), "sliver.png", "at least 8x8 pixels")


def test_blank_saturated_and_nan_frames_inside_a_stream_do_not_stop_it(tmp_path: Path,
                                                                      capfd: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    blank, saturated, nan_laden = 3, 4, 5
    for index in range(9):
        image = endoscope_frame(index)
        if index == blank:
            image = np.zeros_like(image)
        elif index == saturated:
            image = np.full_like(image, 255)
        if index == nan_laden:
            # A float TIFF (what a raw sensor dump may be) with a NaN in every third pixel.
            radiance = image.astype(np.float32) / 255.0
            radiance[::3, ::3] = np.nan
            assert cv2.imwrite(str(folder / f"frame{index}.tiff"), radiance)
        else:
            assert cv2.imwrite(str(folder / f"frame{index}.png"), image)
    out = tmp_path / "run.mcap"
    assert main(["--source", str(folder), "--mcap", str(out), *RUN]) == 0
    err = capfd.readouterr().err
    # The NaN-laden file is not an 8- or 16-bit image: skipped with a warning naming it.
    assert "frame5.tiff" in err and "skipping" in err
    commands = nav_commands(out)
    assert len(commands) == 8
    by_file = dict(zip([k for k in range(9) if k != nan_laden], commands, strict=True))
    assert by_file[blank]["valid"] is False and by_file[blank]["advance"] is False
    assert by_file[saturated]["valid"] is False and by_file[saturated]["advance"] is False
    assert all(by_file[k]["frame"] == position for position, k in enumerate(by_file))
