"""``oralstream depth`` (stream.depth_cli): one image in, a depth .npy (and figure) out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from stream.depth_cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def image_file(tmp_path_factory) -> Path:
    """An 8-bit BGR PNG of a lit dome over a dark border (a circular endoscope view)."""
    y, x = np.mgrid[:96, :128].astype(np.float64)
    r2 = ((x - 63.5) ** 2 + (y - 47.5) ** 2) / 45.0**2
    gray = np.where(r2 < 1.0, 40 + 180 * np.sqrt(np.clip(1.0 - r2, 0.0, None)), 0).astype(np.uint8)
    path = tmp_path_factory.mktemp("images") / "dome.png"
    cv2.imwrite(str(path), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    return path


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("oralstream depth: error: "), err
    return lines[0]


def test_writes_the_estimator_depth(image_file, tmp_path):
    out = tmp_path / "depth.npy"
    assert main([str(image_file), "--out", str(out)]) == 0
    depth = np.load(out)
    expected = DepthEstimator(SFSConfig())(cv2.imread(str(image_file), cv2.IMREAD_UNCHANGED)).depth
    assert depth.dtype == np.float32 and depth.shape == (96, 128)
    np.testing.assert_allclose(depth, expected, atol=1e-6, equal_nan=True)


def test_out_name_is_kept_as_given(image_file, tmp_path):
    out = tmp_path / "depth.data"  # np.save alone would append .npy
    assert main([str(image_file), "--out", str(out)]) == 0
    assert out.exists() and not (tmp_path / "depth.data.npy").exists()


def test_options_reach_the_config(image_file, tmp_path):
    out = tmp_path / "depth.npy"
    args = [str(image_file), "--out", str(out), "--model", "inverse-sqrt", "--intrinsics", "100,100,63.5,47.5",
            "--gamma", "2.2"]
    assert main(args) == 0
    config = SFSConfig(model="inverse-sqrt", camera=CameraConfig(intrinsics=(100, 100, 63.5, 47.5), gamma=2.2))
    expected = DepthEstimator(config)(cv2.imread(str(image_file))).depth
    np.testing.assert_allclose(np.load(out), expected, atol=1e-6, equal_nan=True)


def test_sixteen_bit_image(tmp_path):
    y, x = np.mgrid[:64, :64]
    image = (20000 + 300 * np.hypot(x - 32, y - 32)).astype(np.uint16)
    path = tmp_path / "wall16.png"
    cv2.imwrite(str(path), image)
    out = tmp_path / "d.npy"
    assert main([str(path), "--out", str(out), "--integrator", "dft"]) == 0
    assert np.load(out).shape == (64, 64)


def test_figure_is_written(image_file, tmp_path):
    figure = tmp_path / "figure.png"
    assert main([str(image_file), "--out", str(tmp_path / "d.npy"), "--figure", str(figure)]) == 0
    picture = cv2.imread(str(figure))
    assert picture is not None and picture.shape[0] > 500 and picture.shape[1] > 500


def test_missing_image(tmp_path, capsys):
    missing = tmp_path / "nope.png"
    assert main([str(missing), "--out", str(tmp_path / "d.npy")]) == 2
    line = _error_line(capsys)
    assert str(missing) in line and "no such file" in line


def test_not_an_image(tmp_path, capsys):
    text = tmp_path / "notes.png"
    text.write_text("not pixels")
    assert main([str(text), "--out", str(tmp_path / "d.npy")]) == 2
    assert "not a readable image" in _error_line(capsys)


def test_image_is_a_directory(tmp_path, capsys):
    assert main([str(tmp_path), "--out", str(tmp_path / "d.npy")]) == 2
    assert "is a directory" in _error_line(capsys)


def test_out_is_a_directory(image_file, tmp_path, capsys):
    assert main([str(image_file), "--out", str(tmp_path)]) == 2
    line = _error_line(capsys)
    assert "is a directory" in line and "depth.npy" in line


def test_out_folder_missing(image_file, tmp_path, capsys):
    assert main([str(image_file), "--out", str(tmp_path / "no" / "d.npy")]) == 2
    assert "does not exist" in _error_line(capsys)


def test_bad_gamma(image_file, tmp_path, capsys):
    assert main([str(image_file), "--out", str(tmp_path / "d.npy"), "--gamma", "9"]) == 2
    assert "gamma" in _error_line(capsys)


def test_bad_intrinsics_is_a_usage_error(image_file, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(image_file), "--out", str(tmp_path / "d.npy"), "--intrinsics", "1,2,3"])
    assert exit_info.value.code == 2
    assert "FX,FY,CX,CY" in capsys.readouterr().err


def test_subprocess_error_is_one_line_without_traceback(tmp_path):
    missing = tmp_path / "missing.png"
    completed = subprocess.run([sys.executable, "-m", "stream.depth_cli", str(missing), "--out",
                                str(tmp_path / "d.npy")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert completed.returncode == 2
    assert completed.stderr.strip().splitlines() == [
        f"oralstream depth: error: {missing}: no such file; check the path"]
    assert completed.stdout == ""
