"""NavConfig.confidence_noise_floor: a lumen point the navigator doubts moves the steering filter less.

Scenes lit like :mod:`tests.nav.scenes`' (``depth_result``: the tube's inverse-square falloff, the deepest
place the darkest).  The lumen tracked is a round deep region ``A`` (upper left, a smaller rival at ``B``,
confidence 0.6); for two frames the view shows only a long thin slit at ``B`` (lower right: no compact
region, confidence 0.11), then ``A`` again.  The raw point leaps to the slit and back, the leap the
steering's excess jitter is made of on the rendered sets (docs/accuracy.md, round 13).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError, NavInputError
from nav.filter import SteeringFilter
from nav.navigator import Navigator
from tests.nav.scenes import NARROW_CAMERA, blob_depth, depth_result

FRAME_NS = 33_333_333
A, B = (-0.45, -0.3), (0.45, 0.3)


def _normalized(depth: np.ndarray):
    depth = (depth - depth.min()) / (depth.max() - depth.min())
    return depth_result(depth.astype(np.float32), np.ones(depth.shape, bool))


def _slit_at_b():
    """A slit 20 times as long as it is high, centred on B."""
    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = (x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2)
    return _normalized(np.exp(-0.5 * (((dx - B[0]) / 1.0) ** 2 + ((dy - B[1]) / 0.05) ** 2)))


def _run(config: NavConfig, scenes: list) -> list:
    navigator = Navigator(config, camera=NARROW_CAMERA)
    return [navigator.update(s, frame=k, timestamp_ns=k * FRAME_NS) for k, s in enumerate(scenes)]


def _off_a(command) -> float:
    return math.hypot(command.steer_x - A[0], command.steer_y - A[1])


def test_a_doubted_leap_moves_the_steering_less():
    tracked = _normalized(np.maximum(blob_depth(*A, sigma=0.15), blob_depth(*B, sigma=0.10)))
    scenes = [tracked] * 8 + [_slit_at_b()] * 2 + [tracked] * 4
    new, old = _run(NavConfig(), scenes), _run(NavConfig(confidence_noise_floor=0.0), scenes)
    for commands in (new, old):
        # (The first frame, without a prior, reads 0.4: the filter starts on it whatever its weight.)
        assert all(c.reason == "ok" for c in commands[:8]) and all(c.confidence > 0.5 for c in commands[1:8])
        # The raw point leaps to the slit, doubted (under confidence_noise_reference), and comes back.
        assert all(c.lumen_x > 0.1 and c.confidence < 0.15 for c in commands[8:10])
        assert all(c.lumen_x < -0.4 for c in commands[10:])
    leap = math.hypot(new[9].lumen_x - A[0], new[9].lumen_y - A[1])
    # Without the rule the steering follows the leap (the first frame gated, the second taken as a swing) ...
    assert _off_a(old[9]) > 0.9 * leap
    # ... with it, the doubted point is weighed by its confidence: the steering moves about half as far (0.40
    # against 0.82 of the half image).
    assert _off_a(new[9]) < 0.6 * _off_a(old[9])
    # Both are back on A within two frames of the lumen's return.
    assert _off_a(new[11]) < 0.05 and _off_a(old[11]) < 0.05


def test_a_confident_point_is_weighed_as_before():
    # Every measurement at or above confidence_noise_reference (but the first, on which the filter starts): the
    # commands are the rule-off ones, bit for bit, through a swing from A to B.
    at_a = _normalized(np.maximum(blob_depth(*A, sigma=0.15), blob_depth(*B, sigma=0.10)))
    at_b = _normalized(np.maximum(blob_depth(*A, sigma=0.06), blob_depth(*B, sigma=0.24)))
    scenes = [at_a] * 8 + [at_b] * 6
    new, old = _run(NavConfig(), scenes), _run(NavConfig(confidence_noise_floor=0.0), scenes)
    assert all(c.confidence >= NavConfig().confidence_noise_reference for c in new[1:])
    assert new[-1].steer_x > 0.4
    assert [(c.steer_x, c.steer_y) for c in new] == [(c.steer_x, c.steer_y) for c in old]


def test_bad_settings_and_noise_scales_are_refused():
    with pytest.raises(NavConfigError, match="confidence_noise_floor must be <= confidence_noise_reference"):
        NavConfig(confidence_noise_floor=0.6, confidence_noise_reference=0.5)
    with pytest.raises(NavConfigError, match="confidence_noise_reference must be in"):
        NavConfig(confidence_noise_reference=0.0)
    steering = SteeringFilter(NavConfig())
    for scale in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(NavInputError, match="noise_scale must be a finite number > 0"):
            steering.step(np.zeros(2), timestamp_ns=1, noise_scale=scale)
