"""``oralstream calibrate`` and ``--flat-field``: a rendered white plane in, the run's CameraConfig.flat_field out."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from sfs.camera import ray_cosine
from sfs.render import EndoscopeCamera, render_white_plane
from stream.cli import build_overrides, build_parser, main
from stream.config import load_config

WIDTH, HEIGHT, HFOV, SIGMA = 320, 240, 100.0, 40.0


@pytest.fixture
def white_file(tmp_path):
    # sfs/render.py's white plane at 50 mm: a Gaussian beam (sigma 40 deg) 1 mm off the lens, gamma 1.
    camera = EndoscopeCamera(width=WIDTH, height=HEIGHT, hfov_deg=HFOV, beam_sigma_deg=SIGMA,
                             light_offset_mm=(1.0, 0.0), noise_sigma=1.0)
    path = tmp_path / "white.png"
    cv2.imwrite(str(path), render_white_plane(camera, 50.0))
    return path


def _config(tmp_path, *flags):
    args = build_parser(["run"]).parse_args(["run", "--source", "x", *flags])
    return load_config(None, overrides=build_overrides(args))


def test_calibrate_then_run_with_the_flat_field(white_file, tmp_path, capsys):
    scope = tmp_path / "scope.json"
    assert main(["calibrate", "--white", str(white_file), "--distance-mm", "50", "--out", str(scope),
                 "--hfov", str(HFOV)]) == 0
    assert "--flat-field" in capsys.readouterr().out
    document = json.loads(scope.read_text())
    assert document["calibration"]["distance_mm"] == 50.0
    flat = _config(tmp_path, "--flat-field", str(scope), "--hfov", str(HFOV)).sfs.camera.flat_field
    # The run's falloff is the renderer's beam within 0.02 over the calibrated field.
    fx = (WIDTH / 2) / math.tan(math.radians(HFOV) / 2)
    cosine = ray_cosine((HEIGHT, WIDTH), fx=fx, fy=fx, cx=(WIDTH - 1) / 2, cy=(HEIGHT - 1) / 2).astype(np.float64)
    theta = np.arccos(cosine)
    inside = theta <= math.radians(flat.theta_max_deg)
    true = np.exp(-0.5 * (theta / math.radians(SIGMA)) ** 2)
    assert float(np.abs(flat.image(cosine) / true - 1.0)[inside].max()) < 0.02


def test_no_flat_field_by_default(tmp_path):
    assert _config(tmp_path).sfs.camera.flat_field is None


@pytest.mark.parametrize(("flags", "message"), [
    (["--distance-mm", "0"], "--distance-mm must be a distance in (0, 10000] mm, got 0.0"),
    (["--distance-mm", "nan"], "--distance-mm must be a distance in (0, 10000] mm, got nan"),
    # main: 1e308 overflowed r ** 3 into RuntimeWarnings, then "flat_field.coefficients must be 1 to 6
    # finite numbers, got (nan, nan, nan)" blamed the --white image.
    (["--distance-mm", "1e308"], "--distance-mm must be a distance in (0, 10000] mm, got 1e+308"),
    (["--distance-mm", "50", "--light-offset-mm", "1e308,0"],
     "--light-offset-mm must be two numbers X,Y within +-1000 mm, got 1e+308,0.0"),
])
def test_bad_distance(white_file, tmp_path, capsys, flags, message):
    assert main(["calibrate", "--white", str(white_file), "--out", str(tmp_path / "s.json"), *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "s.json").exists()


def test_missing_and_unfit_white_images(tmp_path, capsys):
    assert main(["calibrate", "--white", str(tmp_path / "none.png"), "--distance-mm", "50",
                 "--out", str(tmp_path / "s.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    noise = tmp_path / "noise.png"
    cv2.imwrite(str(noise), (np.random.default_rng(0).random((HEIGHT, WIDTH)) * 255).astype(np.uint8))
    assert main(["calibrate", "--white", str(noise), "--distance-mm", "50", "--out", str(tmp_path / "s.json")]) == 2
    err = capsys.readouterr().err
    assert "no uniform white plane" in err and err.count("\n") == 1
    black = tmp_path / "black.png"
    cv2.imwrite(str(black), np.zeros((HEIGHT, WIDTH), np.uint8))
    assert main(["calibrate", "--white", str(black), "--distance-mm", "50", "--out", str(tmp_path / "s.json")]) == 2
    assert "lit but not clipped" in capsys.readouterr().err


@pytest.mark.parametrize(("content", "message"), [
    (None, "does not exist"),
    ("not json", "is not JSON"),
    ('{"flat_field": {}}', "is not a scope file"),
    ('{"format": "oralstream flat field 1", "flat_field": {"coefficients": [-40.0], "theta_max_deg": 40}}',
     "falls to"),
    ('{"format": "oralstream flat field 1", "flat_field": {"coefficients": [-1.0]}}', "theta_max_deg"),
    ('{"format": "oralstream flat field 1", "flat_field": {"coefficients": [1e308], "theta_max_deg": 40}}',
     "--flat-field: sfs.camera.flat_field falls to 1 and rises to inf"),
    ('{"format": "oralstream flat field 1", "flat_field": {"coefficients": [-1.0], "theta_max_deg": 90}}',
     "--flat-field: sfs.camera.flat_field.theta_max_deg must be in (0, 90)"),
])
def test_bad_scope_file(tmp_path, capsys, content, message):
    scope = tmp_path / "scope.json"
    if content is not None:
        scope.write_text(content)
    assert main(["--source", str(tmp_path / "x.png"), "--flat-field", str(scope), "--headless"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
