"""Golden figures, their file format and the comparison, on frames built here.

The end-to-end replays of recordings/ are in tests/test_recordings.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from nav.command import NavCommand
from sfs.render import ElbowScene, EndoscopeCamera, elbow_path, render_elbow
from stream.cli import main
from stream.config import load_config
from stream.errors import ConfigError
from stream.frame import Frame
from stream.record import RawRecordingSink
from stream.regress import (
    FIELDS,
    GRID_SHAPE,
    GoldenError,
    check,
    compare_figures,
    depth_grid,
    find_recordings,
    frame_figures,
    golden_path,
    read_golden,
    write_golden,
)

HEIGHT, WIDTH = 48, 64


def _depth(seed: int) -> np.ndarray:
    """A smooth depth ramp in [0, 1] with a NaN disc (an invalid lumen) and random NaN pixels."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH]
    depth = (0.3 * x / WIDTH + 0.6 * y / HEIGHT + 0.05 * rng.random((HEIGHT, WIDTH))).astype(np.float32)
    depth[(x - 40) ** 2 + (y - 20) ** 2 < 64] = np.nan
    depth[rng.random((HEIGHT, WIDTH)) < 0.02] = np.nan
    return depth


def _nav(index: int, *, valid: bool = True) -> NavCommand:
    return NavCommand(frame=index, timestamp_ns=index * 33_333_333, lumen_x=0.1 * index - 0.3,
                      lumen_y=0.25, slope=-0.4, steer_x=0.05 * index, steer_y=0.2, advance=index % 2 == 0,
                      confidence=0.8, valid=valid, innovation_nis=math.nan if index == 0 else 1.5,
                      gated=False, coasting=not valid)


def _frame(index: int, *, depth: np.ndarray | None = None, nav: NavCommand | None = None) -> Frame:
    # frame_figures only reads ``.depth`` of the SFS result.
    result = None if depth is None else SimpleNamespace(depth=depth)
    return Frame(index=index, timestamp_ns=index * 33_333_333, image=np.zeros((HEIGHT, WIDTH), np.uint8),
                 source="test", depth=result, nav=nav)


def _figures(n: int = 6) -> list[dict]:
    return [frame_figures(_frame(i, depth=_depth(i), nav=_nav(i, valid=i != 3))) for i in range(n)]


def test_depth_grid_equals_block_nanmean() -> None:
    depth = _depth(0)
    grid = depth_grid(depth)
    rows, cols = GRID_SHAPE
    row_edges = np.linspace(0, HEIGHT, rows + 1).astype(int)
    col_edges = np.linspace(0, WIDTH, cols + 1).astype(int)
    for r in range(rows):
        for c in range(cols):
            block = depth[row_edges[r]:row_edges[r + 1], col_edges[c]:col_edges[c + 1]]
            finite = block[np.isfinite(block)]
            expected = finite.astype(np.float64).mean() if finite.size else np.nan
            # float64 sums of at most 16 float32 values: equal to float64 round-off.
            np.testing.assert_allclose(grid[r, c], expected, rtol=1e-12, equal_nan=True)


def test_depth_grid_all_nan_block_is_nan() -> None:
    depth = np.full((HEIGHT, WIDTH), 0.5, np.float32)
    depth[:4, :4] = np.nan  # exactly the top-left block
    grid = depth_grid(depth)
    assert np.isnan(grid[0, 0])
    assert np.all(grid.ravel()[1:] == 0.5)


def test_depth_grid_rejects_frames_smaller_than_the_grid() -> None:
    with pytest.raises(GoldenError, match="smaller than the 12x16 grid"):
        depth_grid(np.zeros((8, 8), np.float32))


def test_frame_figures_match_direct_statistics() -> None:
    depth = _depth(1)
    figures = frame_figures(_frame(2, depth=depth, nav=_nav(2)))
    assert list(figures) == list(FIELDS)
    finite = depth[np.isfinite(depth)].astype(np.float64)
    # depth figures are written with 5 decimals: error <= 5e-6.
    assert figures["depth_nan_fraction"] == pytest.approx(np.isnan(depth).mean(), abs=5e-6)
    assert figures["depth_mean"] == pytest.approx(finite.mean(), abs=5e-6)
    assert figures["depth_std"] == pytest.approx(finite.std(), abs=5e-6)
    assert figures["depth_p50"] == pytest.approx(np.median(finite), abs=5e-6)
    assert figures["depth_p05"] <= figures["depth_p25"] <= figures["depth_p50"] <= figures["depth_p75"] \
        <= figures["depth_p95"]
    assert figures["steer_x"] == pytest.approx(0.1, abs=5e-6)
    assert figures["advance"] is True and figures["valid"] is True
    assert np.shape(figures["depth_grid"]) == GRID_SHAPE


def test_frame_figures_nan_becomes_null_and_missing_stages_are_null() -> None:
    figures = frame_figures(_frame(0, depth=np.full((HEIGHT, WIDTH), np.nan, np.float32), nav=_nav(0)))
    assert figures["innovation_nis"] is None
    assert figures["depth_nan_fraction"] == 1.0 and figures["depth_mean"] is None
    bare = frame_figures(_frame(1))
    assert all(bare[name] is None for name in FIELDS if name not in ("index", "timestamp_ns"))


def test_golden_round_trip_compares_equal(tmp_path: Path) -> None:
    figures = _figures()
    path = tmp_path / "clip.golden.jsonl"
    write_golden(path, figures, recording="clip.mcap", config=load_config())
    header, back = read_golden(path)
    assert header["frames"] == len(figures) and header["recording"] == "clip.mcap"
    assert compare_figures(back, figures, recording="clip").ok
    # One line per frame plus the header, so a change diffs as whole frames.
    assert len(path.read_text().splitlines()) == len(figures) + 1


def test_golden_is_byte_identical_when_rewritten(tmp_path: Path) -> None:
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    write_golden(a, _figures(), recording="clip.mcap", config=load_config())
    write_golden(b, _figures(), recording="clip.mcap", config=load_config())
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("field", ["depth_mean", "steer_x", "innovation_nis", "depth_nan_fraction"])
def test_change_beyond_tolerance_names_first_frame_and_field(field: str) -> None:
    expected = _figures()
    got = [dict(f) for f in expected]
    tolerance = FIELDS[field]
    for f in got[2:]:
        f[field] = f[field] + 3 * tolerance.allows(f[field])
    comparison = compare_figures(expected, got, recording="clip")
    assert not comparison.ok
    first = comparison.mismatches[0]
    assert (first.frame, first.field) == (2, field)
    assert first.difference == pytest.approx(3 * tolerance.allows(expected[2][field]), rel=1e-6)
    report = comparison.report()
    assert f"frame 2, {field}" in report and "4 of 6 frames differ" in report


@pytest.mark.parametrize("field", ["depth_mean", "steer_x", "innovation_nis"])
def test_change_within_tolerance_passes(field: str) -> None:
    expected = _figures()
    got = [dict(f) for f in expected]
    for f in got[1:]:
        f[field] = f[field] + 0.5 * FIELDS[field].allows(f[field])
    assert compare_figures(expected, got, recording="clip").ok


def test_nan_matches_nan_only() -> None:
    expected = _figures()
    assert expected[0]["innovation_nis"] is None
    assert compare_figures(expected, [dict(f) for f in expected], recording="clip").ok
    got = [dict(f) for f in expected]
    got[0]["innovation_nis"] = 0.0
    got[1]["innovation_nis"] = None
    mismatches = compare_figures(expected, got, recording="clip").mismatches
    assert [(m.frame, m.field) for m in mismatches] == [(0, "innovation_nis"), (1, "innovation_nis")]
    assert "one side only" in mismatches[0].describe()


@pytest.mark.parametrize("field", ["valid", "advance", "gated", "coasting"])
def test_flags_must_match_exactly(field: str) -> None:
    expected = _figures()
    got = [dict(f) for f in expected]
    got[4][field] = not got[4][field]
    mismatches = compare_figures(expected, got, recording="clip").mismatches
    assert [(m.frame, m.field) for m in mismatches] == [(4, field)]
    assert "exactly" in mismatches[0].describe()


def test_one_grid_block_change_is_named_by_row_and_column() -> None:
    expected = _figures()
    got = json.loads(json.dumps(expected))
    got[5]["depth_grid"][7][3] += 0.01
    mismatches = compare_figures(expected, got, recording="clip").mismatches
    assert [(m.frame, m.field) for m in mismatches] == [(5, "depth_grid[7,3]")]


def test_missing_frames_fail() -> None:
    expected = _figures()
    comparison = compare_figures(expected, expected[:4], recording="clip")
    assert not comparison.ok and not comparison.mismatches
    assert "frame count: expected 6, got 4" in comparison.report()


def test_read_golden_missing(tmp_path: Path) -> None:
    with pytest.raises(GoldenError, match="does not exist"):
        read_golden(tmp_path / "none.golden.jsonl")


def test_read_golden_not_json(tmp_path: Path) -> None:
    path = tmp_path / "bad.golden.jsonl"
    path.write_text("not json\n")
    with pytest.raises(GoldenError, match="not JSON lines"):
        read_golden(path)


def test_read_golden_other_format(tmp_path: Path) -> None:
    path = tmp_path / "old.golden.jsonl"
    path.write_text(json.dumps({"format": "oralstream-golden/0", "frames": 0}) + "\n")
    with pytest.raises(GoldenError, match="oralstream-golden/0"):
        read_golden(path)


def test_read_golden_cut_file(tmp_path: Path) -> None:
    path = tmp_path / "cut.golden.jsonl"
    write_golden(path, _figures(), recording="clip.mcap", config=load_config())
    path.write_text("\n".join(path.read_text().splitlines()[:-2]) + "\n")
    with pytest.raises(GoldenError, match="says 6 frames but holds 4"):
        read_golden(path)


def test_golden_path_sits_next_to_the_recording() -> None:
    assert golden_path(Path("recordings/oral_elbow_pass.mcap")) == Path("recordings/oral_elbow_pass.golden.jsonl")


def test_find_recordings_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is not a directory"):
        find_recordings(tmp_path / "nope")


def test_find_recordings_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"holds no \.mcap recording"):
        find_recordings(tmp_path)


def test_check_reports_settings_changed_since_the_golden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    figures = _figures()
    recording = tmp_path / "clip.mcap"
    config = load_config()
    write_golden(golden_path(recording), figures, recording=recording.name, config=config)
    changed = load_config(overrides={"nav": {"gate_chi2": 9.2}})
    # Stand in for the replay: the run itself is tested on real recordings in tests/test_recordings.py.
    monkeypatch.setattr("stream.regress.run_recording", lambda *a, **k: figures)
    comparison = check(recording, changed)
    assert comparison.ok
    assert comparison.config_changes == ("nav.gate_chi2: 13.8 -> 9.2",)
    failed = dataclasses.replace(comparison, frames_got=1)
    assert failed.report().endswith("settings changed since the golden: nav.gate_chi2: 13.8 -> 9.2")


@pytest.fixture(scope="module")
def small_recordings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with one short rendered recording (no golden yet)."""
    folder = tmp_path_factory.mktemp("recordings")
    scene, camera = ElbowScene(), EndoscopeCamera(width=96, height=72, color=False)
    sink = RawRecordingSink(folder / "tiny.mcap")
    for index, pose in enumerate(elbow_path(scene, 6, start_mm=20.0, end_mm=30.0)):
        image = render_elbow(scene, camera, pose, seed=index).image
        sink.write(Frame(index=index, timestamp_ns=index * 33_333_333, image=image, source="tiny"))
    sink.close()
    return folder


def test_cli_bless_then_regress_then_a_tampered_golden_fails(small_recordings: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    folder = str(small_recordings)
    assert main(["regress", "--recordings", folder]) == 2  # no golden yet
    assert "oralstream regress --bless" in capsys.readouterr().err
    assert main(["regress", "--bless", "--recordings", folder]) == 0
    assert main(["regress", "--recordings", folder]) == 0
    assert "tiny.mcap: OK (6 frames)" in capsys.readouterr().out

    golden = small_recordings / "tiny.golden.jsonl"
    lines = golden.read_text().splitlines()
    frame = json.loads(lines[4])  # frame 3
    frame["depth_mean"] += 0.01
    lines[4] = json.dumps(frame)
    golden.write_text("\n".join(lines) + "\n")
    assert main(["regress", "--recordings", folder]) == 1
    out = capsys.readouterr().out
    assert "tiny.mcap: MISMATCH" in out and "first divergence: frame 3, depth_mean" in out


def test_cli_regress_empty_folder_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["regress", "--recordings", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: ") and err.count("\n") == 1


def _fresh_copy(small_recordings: Path, tmp_path: Path) -> Path:
    """A folder with a copy of the tiny recording and no golden, for tests that damage files."""
    folder = tmp_path / "recordings"
    folder.mkdir()
    (folder / "tiny.mcap").write_bytes((small_recordings / "tiny.mcap").read_bytes())
    return folder


def _digest(path: Path) -> bytes:
    import hashlib
    return hashlib.sha256(path.read_bytes()).digest()


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_bless_refuses_a_golden_that_is_the_recording(small_recordings: Path, tmp_path: Path, link: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # Before this guard a golden linked to its recording was written through the link: the
    # recording became a golden and was lost.
    folder = _fresh_copy(small_recordings, tmp_path)
    recording, golden = folder / "tiny.mcap", folder / "tiny.golden.jsonl"
    before = _digest(recording)
    golden.symlink_to(recording.name) if link == "symlink" else golden.hardlink_to(recording)
    assert main(["regress", "--bless", "--recordings", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oralstream: error: golden of 'tiny.mcap'") and err.count("\n") == 1
    assert "is the same file as recording 'tiny.mcap'" in err and "remove that link or rename the file" in err
    assert _digest(recording) == before
    assert sorted(p.name for p in folder.iterdir()) == ["tiny.golden.jsonl", "tiny.mcap"]  # no .part left


def test_bless_refuses_a_golden_that_is_the_truth_file(small_recordings: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    folder = _fresh_copy(small_recordings, tmp_path)
    truth = folder / "tiny.truth.jsonl"
    truth.write_text('{"format": "not read: the guard runs first"}\n')
    (folder / "tiny.golden.jsonl").hardlink_to(truth)
    before = _digest(truth)
    assert main(["regress", "--bless", "--recordings", str(folder)]) == 2
    assert "is the same file as truth of 'tiny.mcap'" in capsys.readouterr().err
    assert _digest(truth) == before


def test_bless_refuses_a_foreign_file_at_a_golden_path_unless_forced(small_recordings: Path, tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    folder = _fresh_copy(small_recordings, tmp_path)
    notes = folder / "tiny.golden.jsonl"
    notes.write_text("my notes on this clip\n")
    assert main(["regress", "--bless", "--recordings", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "exists and is not an oralstream regress golden" in err and "pass --force" in err
    assert notes.read_text() == "my notes on this clip\n"
    assert main(["regress", "--force", "--recordings", str(folder)]) == 2  # --force only with --bless
    assert "pass it with --bless" in capsys.readouterr().err
    assert main(["regress", "--bless", "--force", "--recordings", str(folder)]) == 0
    assert main(["regress", "--recordings", str(folder)]) == 0  # a real golden now, and it matches
    # A golden is a golden: re-blessing over it needs no --force.
    assert main(["regress", "--bless", "--recordings", str(folder)]) == 0


def test_bless_writes_nothing_when_a_later_write_fails(small_recordings: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # Two recordings, the second with a truth file: its floors are written last.  When that
    # write fails, neither golden nor the floors are replaced (one reserved set, committed whole).
    import stream.regress as regress
    folder = _fresh_copy(small_recordings, tmp_path)
    (folder / "tiny2.mcap").write_bytes((folder / "tiny.mcap").read_bytes())
    assert main(["regress", "--bless", "--recordings", str(folder)]) == 0
    for path in folder.glob("*.golden.jsonl"):  # what a rewrite would replace: a golden of another run
        path.write_text('{"format": "kept"}\n')
    goldens = {p: _digest(p) for p in folder.glob("*.golden.jsonl")}
    assert len(goldens) == 2

    def broken(_figures: object, **_kw: object) -> str:
        raise OSError(28, "No space left on device")
    calls = iter([regress.golden_text, broken])
    monkeypatch.setattr(regress, "golden_text", lambda figures, **kw: next(calls)(figures, **kw))
    with pytest.raises(OSError):
        regress.run(SimpleNamespace(bless=True, force=False, accept_lower_accuracy=False, config=None,
                                    recordings=str(folder)))
    assert {p: _digest(p) for p in folder.glob("*.golden.jsonl")} == goldens
    assert sorted(p.name for p in folder.iterdir()) == ["tiny.golden.jsonl", "tiny.mcap", "tiny2.golden.jsonl",
                                                        "tiny2.mcap"]


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_a_stop_signal_during_bless_writes_no_golden_and_exits_128_plus_it(
        small_recordings: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signame: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    # Before, the replay stopped at the signal and --bless wrote a golden of the frames so far, exit 0.
    import os
    import signal

    import stream.regress as regress
    folder = _fresh_copy(small_recordings, tmp_path)
    golden = folder / "tiny.golden.jsonl"
    golden.write_text('{"format": "kept"}\n')
    write = regress.FiguresSink.write

    def write_then_signal(self: regress.FiguresSink, frame: Frame) -> None:
        write(self, frame)
        if len(self.figures) == 2:  # a real signal, to this process, handled by the pipeline's handler
            os.kill(os.getpid(), getattr(signal, signame))
    monkeypatch.setattr(regress.FiguresSink, "write", write_then_signal)
    status = main(["regress", "--bless", "--recordings", str(folder)])
    assert status == 128 + getattr(signal, signame)
    err = capsys.readouterr().err
    assert f"stopped by {signame} while replaying" in err and "no golden or floor was written" in err
    assert golden.read_text() == '{"format": "kept"}\n'
    assert sorted(p.name for p in folder.iterdir()) == ["tiny.golden.jsonl", "tiny.mcap"]
