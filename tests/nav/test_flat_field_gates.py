"""A calibrated falloff (sfs CameraConfig.flat_field) is divided out for the lumen, not for the gates.

A lens pressed on lit tissue is a near-uniform field: no beam or vignetting falloff reaches it (both
renderers draw it flat, as nav15c found).  Divided by a scope's strong falloff it would read as a bright
rim round a dark middle, a lumen, and the covered gate (contrast) would let it through; the navigator's
gates read ``DepthResult.work_recorded_brightness`` instead, so it stays gated.
"""

from __future__ import annotations

import math

import numpy as np

from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.camera import CameraConfig
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.flatfield import FlatField

WIDTH, HEIGHT = 320, 240
#: The torus renderer's cos^(m+4) falloff with m = 3.8 (its seed 10902: 0.15 at the field's edge).
STRONG = FlatField(coefficients=(-7.8 / 2, -7.8 / 12, -7.8 / 45), theta_max_deg=45.0)


def _covered(seed: int) -> np.ndarray:
    """bench_nav's covered lens: mid-grey, 8 % darker at the rim, 1 grey level of noise, tinted, in a round stop."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    r2 = ((xx - (WIDTH - 1) / 2) ** 2 + (yy - (HEIGHT - 1) / 2) ** 2) / (WIDTH / 2) ** 2
    level = 120.0 * (1.0 - 0.08 * r2)
    image = level[..., None] * np.array([0.6, 0.8, 1.4]) + rng.normal(0.0, 1.0, (HEIGHT, WIDTH, 3))
    image[(xx - (WIDTH - 1) / 2) ** 2 + (yy - (HEIGHT - 1) / 2) ** 2 > (0.48 * HEIGHT) ** 2] = 0
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


class _DividedOnly:
    """A result whose gates would read the divided brightness (no recorded one): the design not taken."""

    def __init__(self, result) -> None:
        self._result = result
        self.work_recorded_brightness = None

    def __getattr__(self, name: str):
        return getattr(self._result, name)


def _reasons(flat_field: FlatField | None, *, divided_only: bool = False) -> list[str]:
    camera = CameraConfig(hfov_deg=90.0, flat_field=flat_field)
    estimator = DepthEstimator(SFSConfig(camera=camera))
    navigator = Navigator(NavConfig(), camera=camera)
    reasons = []
    for k in range(6):
        result = estimator(_covered(k))
        result = _DividedOnly(result) if divided_only else result
        reasons.append(navigator.update(result, frame=k, timestamp_ns=k * 33_333_333).reason)
    return reasons


def test_covered_lens_stays_gated_when_calibrated():
    assert math.isclose(STRONG.falloff(math.radians(43.0)), math.cos(math.radians(43.0)) ** 7.8, rel_tol=0.02)
    assert _reasons(None) == ["covered"] * 6
    assert _reasons(STRONG) == ["covered"] * 6


def test_covered_lens_divided_would_pass_the_gate():
    # Why the gates read the recorded brightness: divided, the covered field is no longer uniform.
    assert "covered" not in _reasons(STRONG, divided_only=True)


def test_recorded_brightness_is_the_uncalibrated_brightness():
    image = _covered(0)
    plain = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=90.0)))(image)
    calibrated = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=90.0, flat_field=STRONG)))(image)
    assert plain.work_recorded_brightness is None
    assert np.array_equal(calibrated.work_recorded_brightness, plain.work_brightness)
    assert not np.array_equal(calibrated.work_brightness, plain.work_brightness)
