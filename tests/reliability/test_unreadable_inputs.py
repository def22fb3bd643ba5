"""Inputs that are not files: a FIFO, a device, a file far over any sane size, read in one line.

Every input the command reads in full itself (``--config``, a regress golden, its truth and
floors, an ``inspect`` / ``recover`` recording, a ``depth`` image, an image of a folder source)
used to be opened with a plain ``open()``. A FIFO there blocked the process for good, and the
stop signals did not end it (the CLI's handlers only ask the run to stop; Python retries the
interrupted ``open``): ``oralstream --config fifo.toml`` sat until SIGKILL. ``--config
/dev/zero`` read zeros until the kernel killed it (3.7 GB after 5 s). Each must now be refused
in one line, exit 2, within seconds, with the other files in place.

The cases run as real processes with a timeout, so that a hang is a failure, not a hung suite.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from stream.errors import ConfigError
from stream.paths import open_input, read_input
from tests.reliability.helpers import assert_one_error_line, run_cli

REPO = Path(__file__).resolve().parents[2]
RECORDINGS = REPO / "recordings"
#: Seconds a refused input may take: start-up and the check, with room for a loaded machine.
REFUSE_S = 45.0
PASS_MCAP = "oral_elbow_pass.mcap"


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _recordings(folder: Path) -> Path:
    """A regress folder holding the pass recording, its golden and truth, and the floors (copies)."""
    out = folder / "recordings"
    out.mkdir()
    for name in (PASS_MCAP, "oral_elbow_pass.golden.jsonl", "oral_elbow_pass.truth.jsonl", "accuracy.toml"):
        (out / name).write_bytes((RECORDINGS / name).read_bytes())
    return out


def _replace_with_fifo(path: Path) -> Path:
    path.unlink()
    return _fifo(path)


def _config_fifo(folder: Path) -> tuple[list[str], list[str]]:
    config = _fifo(folder / "settings.toml")
    return (["--source", str(RECORDINGS / "oral_elbow_pass.avi"), "--headless", "--mcap", str(folder / "run.mcap"),
             "--config", str(config)], ["config file", str(config), "pipe (FIFO)", "pass a .toml file"])


def _config_device(folder: Path) -> tuple[list[str], list[str]]:
    return (["--source", str(RECORDINGS / "oral_elbow_pass.avi"), "--headless", "--mcap", str(folder / "run.mcap"),
             "--config", "/dev/zero"], ["config file", "/dev/zero", "character device"])


def _config_huge(folder: Path) -> tuple[list[str], list[str]]:
    config = folder / "settings.toml"
    with config.open("wb") as file:  # sparse: 2 GiB of size, no blocks
        file.truncate(2 << 30)
    return (["--source", str(RECORDINGS / "oral_elbow_pass.avi"), "--headless", "--mcap", str(folder / "run.mcap"),
             "--config", str(config)], ["config file", "2147483648 bytes", "over the limit"])


def _regress_golden_fifo(folder: Path) -> tuple[list[str], list[str]]:
    out = _recordings(folder)
    golden = _replace_with_fifo(out / "oral_elbow_pass.golden.jsonl")
    return ["regress", "--recordings", str(out)], ["golden", str(golden), "pipe (FIFO)"]


def _regress_floors_fifo(folder: Path) -> tuple[list[str], list[str]]:
    out = _recordings(folder)
    floors = _replace_with_fifo(out / "accuracy.toml")
    return ["regress", "--recordings", str(out)], ["floors file", str(floors), "pipe (FIFO)"]


def _regress_truth_fifo(folder: Path) -> tuple[list[str], list[str]]:
    # Was read as "no truth": the clip's accuracy check skipped without a word.
    out = _recordings(folder)
    truth = _replace_with_fifo(out / "oral_elbow_pass.truth.jsonl")
    return ["regress", "--recordings", str(out)], ["truth", str(truth), "pipe (FIFO)"]


def _regress_truth_broken_link(folder: Path) -> tuple[list[str], list[str]]:
    out = _recordings(folder)
    truth = out / "oral_elbow_pass.truth.jsonl"
    truth.unlink()
    truth.symlink_to(folder / "moved.truth.jsonl")
    return ["regress", "--recordings", str(out)], ["truth", str(truth), "does not exist"]


def _inspect_fifo(folder: Path) -> tuple[list[str], list[str]]:
    recording = _fifo(folder / "cut.mcap")
    return ["inspect", str(recording)], ["recording", str(recording), "pipe (FIFO)", "pass an .mcap file"]


def _recover_fifo(folder: Path) -> tuple[list[str], list[str]]:
    recording = _fifo(folder / "cut.mcap")
    return (["recover", str(recording), "--out", str(folder / "fixed.mcap")],
            ["recording", str(recording), "pipe (FIFO)"])


def _depth_fifo(folder: Path) -> tuple[list[str], list[str]]:
    image = _fifo(folder / "frame.png")
    return ["depth", str(image), "--out", str(folder / "depth.png")], [str(image), "pipe (FIFO)", "an image file"]


CASES: dict[str, Callable[[Path], tuple[list[str], list[str]]]] = {
    "--config a FIFO": _config_fifo,
    "--config /dev/zero": _config_device,
    "--config of 2 GiB": _config_huge,
    "regress: a golden that is a FIFO": _regress_golden_fifo,
    "regress: floors that are a FIFO": _regress_floors_fifo,
    "regress: a truth that is a FIFO": _regress_truth_fifo,
    "regress: a truth that is a broken link": _regress_truth_broken_link,
    "inspect a FIFO": _inspect_fifo,
    "recover a FIFO": _recover_fifo,
    "depth of a FIFO": _depth_fifo,
}


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.stat().st_size < (1 << 30)}


@pytest.mark.parametrize("case", list(CASES))
def test_an_input_that_is_not_a_file_is_refused_in_one_line(case: str, tmp_path: Path) -> None:
    args, quoted = CASES[case](tmp_path)
    before = _digests(tmp_path)
    try:
        done = run_cli(*args, timeout=REFUSE_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case}: still running after {REFUSE_S:g} s (blocked on the input)")
    if args[0] == "depth":  # its own prefix: "oralstream depth: error: "
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("oralstream depth: error: "), done.stderr
        line = lines[0]
        assert all(text in line for text in quoted), (quoted, line)
    else:
        line = assert_one_error_line(done.stderr, *quoted)
    assert done.returncode == 2, (done.returncode, line)
    assert _digests(tmp_path) == before  # nothing written, nothing replaced


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    return _fifo(tmp_path / "pipe")


def test_open_input_does_not_block_on_a_fifo_without_writer(fifo: Path) -> None:
    # A plain open() of this FIFO would block this test for good.
    with pytest.raises(ConfigError, match=r"'.*pipe' is a pipe \(FIFO\), not a regular file; do this"):
        open_input(fifo, what="thing", fix="do this")


def test_open_input_follows_a_symlink_to_what_it_points_at(tmp_path: Path, fifo: Path) -> None:
    link = tmp_path / "settings.toml"
    link.symlink_to(fifo)
    with pytest.raises(ConfigError, match="pipe"):
        read_input(link, what="config file", fix="pass a file", limit=100)
    regular = tmp_path / "real.toml"
    regular.write_bytes(b"x = 1\n")
    link.unlink()
    link.symlink_to(regular)
    assert read_input(link, what="config file", fix="pass a file", limit=100) == b"x = 1\n"


def test_read_input_keeps_the_limit_and_the_callers_errors(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    path.write_bytes(b"a" * 101)
    assert read_input(path, what="truth", fix="f", limit=101) == b"a" * 101
    with pytest.raises(ConfigError, match="is 101 bytes, over the limit of 100 bytes for truth; f"):
        read_input(path, what="truth", fix="f", limit=100)

    class Mine(ValueError):
        pass

    with pytest.raises(Mine):
        read_input("/dev/zero", what="truth", fix="f", limit=100, error=Mine)
    with pytest.raises(FileNotFoundError):
        read_input(tmp_path / "missing", what="truth", fix="f", limit=100)
    with pytest.raises(IsADirectoryError):
        read_input(tmp_path, what="truth", fix="f", limit=100)
    # No descriptor is left open by a refusal.
    before = len(os.listdir("/proc/self/fd"))
    for _ in range(20):
        with pytest.raises(ConfigError):
            read_input("/dev/zero", what="truth", fix="f", limit=100)
    assert len(os.listdir("/proc/self/fd")) == before
