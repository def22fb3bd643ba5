"""The lumen point pulled toward the near wall's silhouette (``NavConfig.silhouette_pull``).

In a bend the farthest centreline point the camera sees lies just past the inner wall's occluding contour:
in the image, where the dark far region meets the bright, near inner wall, the chosen region's boundary with
the steepest brightness step.  The region's deepest or darkest part lies beyond it, on the far outer wall,
darkened further by a beam and vignetting the SFS does not model.  The torus renderer
(``benchmarks/torus_render.py``, true lumen direction known) shows it; a synthetic frame whose dark region
is bounded by a brightness step on one side and a soft ramp on the other shows the direction of the pull.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from tests.nav.test_ray_distance import _raw_errors


def test_the_pull_brings_the_point_nearer_the_true_lumen_on_torus_clips():
    # Torus tuning seeds 9005 and 9006 (every other pose of the benchmark's clip, 60 frames each), measured:
    # the raw point's median error 10.75 -> 9.91 and 14.13 -> 13.32 deg with the pull off (round 8's
    # placement) -> on, p90 over both 18.6 -> 18.0.  (Seed 9003: 9.10 -> 8.84, p90 30.7 -> 24.4.)
    pooled, pooled_off = [], []
    for seed in (9005, 9006):
        errors, _ = _raw_errors(seed, NavConfig())
        off, _ = _raw_errors(seed, NavConfig(silhouette_pull=0.0))
        assert len(errors) >= 40 and len(off) >= 40
        assert np.median(errors) <= np.median(off) - 0.5, seed
        pooled += errors
        pooled_off += off
    assert np.percentile(pooled, 90) <= np.percentile(pooled_off, 90)


def _step_frame():
    """A dark disc at (0.2, 0) whose right half ends in a sharp step to a bright wall, the left half in a slow
    ramp, with z deepest at its centre (a smooth z map)."""
    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w]
    nx, ny = (x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2)
    r = np.hypot(nx - 0.2, ny)
    depth = np.clip(1.0 - r / 0.9, 0.0, 1.0).astype(np.float32)
    brightness = np.where(nx > 0.2, np.where(r < 0.35, 0.01, 0.8), 0.01 + 0.6 * np.clip((r - 0.1) / 0.8, 0.0, 1.0))
    return depth, brightness.astype(np.float32)


def test_the_point_moves_toward_the_steep_edge():
    depth, brightness = _step_frame()
    valid = np.ones(depth.shape, dtype=bool)
    on = lumen_features(depth, valid, config=NavConfig(), brightness=brightness)
    off = lumen_features(depth, valid, config=NavConfig(silhouette_pull=0.0), brightness=brightness)
    assert on.valid and off.valid
    # The steep edge lies at x = 0.2 + 0.35 on the right: the pull moves the point right, not up or down.
    assert on.lumen_x > off.lumen_x + 0.02
    assert abs(on.lumen_y - off.lumen_y) < 0.05


def test_a_gain_does_not_move_the_pull():
    depth, brightness = _step_frame()
    valid = np.ones(depth.shape, dtype=bool)
    one = lumen_features(depth, valid, config=NavConfig(), brightness=brightness)
    dimmer = lumen_features(depth, valid, config=NavConfig(), brightness=brightness * np.float32(0.5))
    assert math.isclose(one.lumen_x, dimmer.lumen_x, abs_tol=0.02)
    assert math.isclose(one.lumen_y, dimmer.lumen_y, abs_tol=0.02)


def test_silhouette_ranges():
    for name, value in (("silhouette_pull", -0.1), ("silhouette_pull", 1.5), ("silhouette_share", 0.0),
                        ("silhouette_share", 1.5), ("silhouette_pull", math.nan)):
        with pytest.raises(ValueError):
            NavConfig(**{name: value})
