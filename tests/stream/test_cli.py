"""The oralstream command: flags into the configuration, one-line errors, exit codes, SIGINT on a real run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from stream.cli import build_overrides, build_parser, main
from stream.config import load_config
from stream.mcap_schema import TOPIC_DEPTH, TOPIC_IMAGE, TOPIC_NAV
from tests.conftest import endoscope_frame

REPO = Path(__file__).resolve().parents[2]


def parsed_config(*flags: str, config_file: Path | None = None):
    args = build_parser(["run"]).parse_args(["run", "--source", "x", *flags])
    return load_config(config_file, overrides=build_overrides(args))


def one_error_line(capsys) -> str:
    """The one line on stderr; in-process, only Python's stderr (native decoder noise: see the subprocess tests)."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("oralstream: error: ") and "Traceback" not in err
    return lines[0]


def test_flags_reach_every_section() -> None:
    config = parsed_config("--pace", "asap", "--max-frames", "9", "--width", "640", "--height", "480", "--fps", "25",
                           "--model", "inverse-sqrt", "--integrator", "dft", "--gamma", "2.2", "--work-size", "320x240",
                           "--intrinsics", "300,310,160,120", "--mcap", "a.mcap", "--headless")
    assert (config.pipeline.pace, config.pipeline.max_frames) == ("asap", 9)
    assert (config.source.width, config.source.height, config.source.fps) == (640, 480, 25.0)
    assert (config.sfs.model, config.sfs.integrator, config.sfs.work_size) == ("inverse-sqrt", "dft", (320, 240))
    assert config.sfs.camera.intrinsics == (300.0, 310.0, 160.0, 120.0) and config.sfs.camera.gamma == 2.2
    assert config.sinks.mcap == "a.mcap" and config.sinks.headless is True


def test_flags_override_the_file_and_absent_flags_keep_it(tmp_path) -> None:
    toml = tmp_path / "run.toml"
    toml.write_text('[sinks]\nserve = true\n[sfs.camera]\nintrinsics = [300, 300, 160, 120]\ngamma = 1.8\n')
    config = parsed_config("--hfov", "100", config_file=toml)
    assert config.sinks.serve is True and config.sfs.camera.gamma == 1.8  # not given on the command line
    # --hfov on the command line replaces the file's intrinsics (they would otherwise win silently).
    assert config.sfs.camera.hfov_deg == 100.0 and config.sfs.camera.intrinsics is None


BAD_FLAGS = {
    "work size without x": ["--work-size", "320"],
    "three intrinsics": ["--intrinsics", "300,300,160"],
    "unknown pace": ["--pace", "slow"],
    "zero max frames": ["--max-frames", "0"],
    "unknown model": ["--model", "magic"],
    "gamma out of range": ["--gamma", "9"],
    "hfov and intrinsics": ["--hfov", "90", "--intrinsics", "1,1,1,1"],
    "unknown flag": ["--colour"],
}


@pytest.mark.parametrize("case", sorted(BAD_FLAGS))
def test_bad_flag_is_one_line_and_exit_2(case: str, make_clip, capsys) -> None:
    clip = make_clip(frames=2)
    assert main(["--source", str(clip), "--pace", "asap", "--headless", *BAD_FLAGS[case]]) == 2
    one_error_line(capsys)


def test_unknown_key_in_the_config_file_is_one_line(make_clip, tmp_path, capsys) -> None:
    toml = tmp_path / "run.toml"
    toml.write_text("[pipeline]\npase = 'asap'\n")
    assert main(["--source", str(make_clip(frames=2)), "--config", str(toml)]) == 2
    assert "'pase'" in one_error_line(capsys)


def _bad_source(tmp_path: Path, case: str) -> str:
    if case == "missing":
        return str(tmp_path / "missing.mp4")
    if case == "empty":
        (tmp_path / "empty.mp4").write_bytes(b"")
        return str(tmp_path / "empty.mp4")
    if case == "random bytes":
        (tmp_path / "noise.mp4").write_bytes(np.random.default_rng(0).bytes(4096))
        return str(tmp_path / "noise.mp4")
    if case == "no images":
        (tmp_path / "frames").mkdir()
        return str(tmp_path / "frames")
    if case == "text file":
        (tmp_path / "notes.txt").write_text("hello")
        return str(tmp_path / "notes.txt")
    if case == "empty mcap":
        (tmp_path / "empty.mcap").write_bytes(b"")
        return str(tmp_path / "empty.mcap")
    return {"missing device": "/dev/video9", "missing index": "v4l2:7", "not a camera": "/dev/null"}[case]


@pytest.mark.parametrize("case", ["missing", "empty", "random bytes", "no images", "text file", "empty mcap",
                                  "missing device", "missing index", "not a camera"])
def test_bad_source_is_one_line_and_exit_2(case: str, tmp_path, capsys) -> None:
    uri = _bad_source(tmp_path, case)
    if uri in ("/dev/video9", "v4l2:7") and Path(uri.replace("v4l2:", "/dev/video")).exists():
        pytest.skip(f"{uri} exists on this machine")
    stats = tmp_path / "stats.json"
    assert main(["--source", uri, "--headless", "--stats-json", str(stats)]) == 2
    assert uri in one_error_line(capsys)
    assert not stats.exists()  # failed before the first frame


@pytest.mark.parametrize("where", ["directory", "missing folder"])
def test_unwritable_stats_path_fails_before_the_first_frame(where: str, make_clip, tmp_path, capsys) -> None:
    target = tmp_path if where == "directory" else tmp_path / "nope" / "stats.json"
    assert main(["--source", str(make_clip(frames=2)), "--headless", "--stats-json", str(target)]) == 2
    assert "--stats-json" in one_error_line(capsys)


def test_run_writes_stats_and_a_readable_mcap(make_clip, tmp_path, capsys) -> None:
    stats_path, mcap_path = tmp_path / "stats.json", tmp_path / "run.mcap"
    code = main(["--source", str(make_clip(frames=12)), "--pace", "asap", "--max-frames", "5", "--headless",
                 "--mcap", str(mcap_path), "--stats-json", str(stats_path), "--quiet"])
    assert code == 0
    assert capsys.readouterr().err == ""  # --quiet and nothing to warn about
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == 5 and stats["dropped"] == 0 and set(stats["stages_ms"]) == {"sfs", "nav"}
    with open(mcap_path, "rb") as stream:
        counts = make_reader(stream).get_summary().statistics.channel_message_counts
    with open(mcap_path, "rb") as stream:
        topics = {c.id: c.topic for c in make_reader(stream).get_summary().channels.values()}
    per_topic = {topics[cid]: n for cid, n in counts.items()}
    assert per_topic[TOPIC_IMAGE] == per_topic[TOPIC_DEPTH] == per_topic[TOPIC_NAV] == 5


def test_explicit_run_and_a_subcommand_dispatch(tmp_path, make_clip, capsys) -> None:
    assert main(["run", "--source", str(make_clip(frames=2)), "--pace", "asap", "--headless", "--quiet"]) == 0
    image = tmp_path / "still.png"
    cv2.imwrite(str(image), endoscope_frame(0))
    assert main(["depth", str(image), "--out", str(tmp_path / "depth.npy")]) == 0
    assert np.load(tmp_path / "depth.npy").shape == (120, 160)


def _spawn(*arguments: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stream", *arguments], cwd=REPO, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_sigint_stops_a_real_run_cleanly_with_complete_files(make_clip, tmp_path) -> None:
    clip = make_clip(frames=40, fps=10.0)  # 4 s of real time
    stats_path, mcap_path = tmp_path / "stats.json", tmp_path / "run.mcap"
    process = _spawn("--source", str(clip), "--pace", "realtime", "--headless", "--mcap", str(mcap_path),
                     "--stats-json", str(stats_path))
    try:
        first = process.stderr.readline()  # in a pipe, progress prints the first frame at once
        assert "frames" in first, first
        process.send_signal(signal.SIGINT)
        _, rest = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 130, rest
    assert "Traceback" not in rest and "SIGINT" in rest
    stats = json.loads(stats_path.read_text())
    assert 1 <= stats["frames"] < 40
    with open(mcap_path, "rb") as stream:  # finalized: it has a summary, and every message decodes
        reader = make_reader(stream)
        images = sum(1 for _ in reader.iter_messages(topics=[TOPIC_IMAGE]))
        assert reader.get_summary() is not None
    assert images == stats["frames"]


def test_the_entry_point_reports_a_bad_source_in_one_line(tmp_path) -> None:
    # A fresh process: FFmpeg's own complaints about the bytes must not reach stderr either.
    process = _spawn("--source", _bad_source(tmp_path, "random bytes"))
    _, err = process.communicate(timeout=60)
    assert process.returncode == 2
    assert len(err.splitlines()) == 1 and err.startswith("oralstream: error: ") and "Traceback" not in err


def test_closed_stdout_pipe_is_not_a_traceback(tmp_path):
    """`oralstream inspect rec.mcap | head -1` must end quietly, not with BrokenPipeError."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    recording = repo / "recordings" / "oral_elbow_pass.mcap"
    child = subprocess.Popen([sys.executable, "-m", "stream", "inspect", str(recording)], cwd=tmp_path,
                             env={"PYTHONPATH": str(repo), "PATH": "/usr/bin:/bin"},
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # Close our end before the child (which takes ~1 s to import) writes: every write fails.
    child.stdout.close()
    stderr = child.stderr.read()
    child.wait(timeout=60)
    assert "Traceback" not in stderr
    assert "BrokenPipeError" not in stderr
    assert child.returncode == 141


@pytest.mark.parametrize("bind", ["[::1]", "192.0.2.1"])  # brackets; an address of no machine (TEST-NET-1)
def test_serve_on_an_address_not_of_this_machine_says_so(bind: str, make_clip, tmp_path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    # main's line told to "stop the program using that port (another viewer?)": the port was not the problem.
    stats = tmp_path / "stats.json"
    assert main(["--source", str(make_clip(frames=2)), "--serve", "--bind", bind, "--pace", "asap",
                 "--stats-json", str(stats)]) == 2
    line = one_error_line(capsys)
    assert f"--bind {bind!r}" in line and "pass an address of this machine" in line
    assert "port" not in line and not stats.exists()


@pytest.mark.parametrize("fps", ["1e-300", "1e-9", "4.9e-324"])
def test_a_rate_whose_frame_times_overflow_is_one_line(fps: str, tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    # main: 1e-300 passed "(0, 1000]" and frame 1 of the folder got an infinite timestamp (an OverflowError
    # traceback, exit 1, and the --mcap's X.part left to block the next run).
    folder = tmp_path / "frames"
    folder.mkdir()
    for index in range(2):
        cv2.imwrite(str(folder / f"f{index}.png"), endoscope_frame(index))
    out = tmp_path / "run.mcap"
    assert main(["--source", str(folder), "--fps", fps, "--headless", "--pace", "asap", "--mcap", str(out)]) == 2
    assert "source.fps must be in [0.001, 1000]" in one_error_line(capsys)
    assert not out.exists() and not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize(("flag", "value", "key"), [
    ("--gamma", "nan", "sfs.camera.gamma"), ("--gamma", "inf", "sfs.camera.gamma"),
    ("--gamma", "-2.2", "sfs.camera.gamma"), ("--gamma", "1e308", "sfs.camera.gamma"),
    ("--hfov", "nan", "sfs.camera.hfov_deg"), ("--hfov", "-inf", "sfs.camera.hfov_deg"),
    ("--hfov", "0", "sfs.camera.hfov_deg"), ("--hfov", "1e308", "sfs.camera.hfov_deg"),
    ("--intrinsics", "nan,300,160,120", "sfs.camera.intrinsics"),
    ("--intrinsics", "0,300,160,120", "sfs.camera.intrinsics"),
    ("--intrinsics", "300,300,1e308,120", "sfs.camera.intrinsics"),
    ("--work-size", "8x8", "sfs.work_size"), ("--work-size", "100000x100000", "sfs.work_size"),
])
def test_bad_sfs_flag_value_names_the_flag_and_its_key(flag: str, value: str, key: str, tmp_path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "f0.png"), endoscope_frame(0))
    toml = tmp_path / "run.toml"  # the flag wins over the file's valid value, and is the one named
    toml.write_text("[sfs.camera]\ngamma = 2.2\nhfov_deg = 90\n")
    out = tmp_path / "run.mcap"
    assert main(["--source", str(folder), "--config", str(toml), f"{flag}={value}", "--headless", "--pace", "asap",
                 "--mcap", str(out)]) == 2
    assert one_error_line(capsys).startswith(f"oralstream: error: {flag}: {key} ")
    assert not out.exists() and not list(tmp_path.glob("*.part"))  # before any file was written


def test_bad_sfs_value_in_the_file_names_the_key_not_an_untouched_flag(tmp_path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "f0.png"), endoscope_frame(0))
    toml = tmp_path / "run.toml"
    toml.write_text("[sfs.preprocess]\nhighlight_k = 1e308\n")
    out = tmp_path / "run.mcap"
    # main: accepted, numpy overflow RuntimeWarnings on stderr and exit 0.
    assert main(["--source", str(folder), "--config", str(toml), "--gamma", "2.2", "--headless", "--pace", "asap",
                 "--mcap", str(out)]) == 2
    line = one_error_line(capsys)
    assert line.startswith("oralstream: error: sfs.preprocess.highlight_k must be in (0, 1000]"), line
    assert "1e+308" in line and not out.exists()
