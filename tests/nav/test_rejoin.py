"""NavConfig.rejoin: a track lost to a low confidence comes back once its lumen is found again where it was.

The scenes are analytic deep regions lit like :mod:`tests.nav.scenes`' (``depth_result``: the tube's
inverse-square falloff, so the deepest place is the darkest).  The lumen is a Gaussian z-depth region centred
at ``LUMEN``: round (confidence 0.94, valid), or seen as a slit, three times as wide as high
(compactness low: confidence 0.18, inside the hysteresis band 0.1..0.3); with a second slit as deep elsewhere
(a rival: margin low, confidence 0.05) the track is lost.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from nav.navigator import Navigator
from tests.nav.scenes import NARROW_CAMERA, depth_result

FRAME_NS = 33_333_333
SHAPE = (120, 160)
LUMEN = (0.3, 0.2)
ROUND, SLIT = (0.3, 0.2), (0.6, 0.08)


def _region(centre: tuple[float, float], sigma: tuple[float, float]) -> np.ndarray:
    """A Gaussian deep region at ``centre`` (normalized image coordinates), of standard deviations ``sigma``
    (in half widths, half heights)."""
    h, w = SHAPE
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    dx = (x - (w - 1) / 2) / (w / 2) - centre[0]
    dy = (y - (h - 1) / 2) / (h / 2) - centre[1]
    return np.exp(-0.5 * ((dx / sigma[0]) ** 2 + (dy / sigma[1]) ** 2))


def _scene(sigma: tuple[float, float], *, centre: tuple[float, float] = LUMEN,
           rival: tuple[float, float] | None = None):
    depth = _region(centre, sigma)
    if rival is not None:
        depth = np.maximum(depth, _region(rival, sigma))
    depth = (depth - depth.min()) / (depth.max() - depth.min())
    return depth_result(depth.astype(np.float32), np.ones(SHAPE, bool))


def _run(config: NavConfig, scenes: list) -> list:
    navigator = Navigator(config, camera=NARROW_CAMERA)
    return [navigator.update(scene, frame=k, timestamp_ns=k * FRAME_NS) for k, scene in enumerate(scenes)]


def _lost_then(found) -> list:
    # Valid on a round lumen (10 frames), lost to a rival as deep (5 frames), then 15 frames of ``found``.
    return [_scene(ROUND)] * 10 + [_scene(SLIT, rival=(-0.3, -0.5))] * 5 + [found] * 15


def _off(command, point: tuple[float, float]) -> float:
    return math.hypot(command.lumen_x - point[0], command.lumen_y - point[1])


def test_a_lost_track_found_again_where_it_was_is_valid_within_rejoin_frames():
    commands = _run(NavConfig(), _lost_then(_scene(SLIT)))
    assert all(c.valid for c in commands[:10])
    assert not any(c.valid for c in commands[10:15])
    assert all(c.reason == "low_confidence" and c.confidence < 0.1 for c in commands[10:15])
    after = commands[15:]
    # The raw point is right (within 0.05 of the lumen's centre) and the confidence inside the band.
    assert all(_off(c, LUMEN) < 0.05 and 0.1 <= c.confidence < 0.3 for c in after)
    # Valid from the second frame on (rejoin_frames 2), to the end.
    assert all(c.valid and c.reason == "ok" for c in after[1:])
    assert not after[0].valid
    # Without the rule the hysteresis waits for 0.3, which these frames never reach.
    assert not any(c.valid for c in _run(NavConfig(rejoin=False), _lost_then(_scene(SLIT)))[15:])


def test_a_point_found_elsewhere_does_not_rejoin():
    # After the loss the lumen is seen far from the last valid point: the same confidence band, but nothing says
    # it is the lumen tracked; it stays not valid.
    elsewhere = (-0.4, -0.35)
    after = _run(NavConfig(), _lost_then(_scene(SLIT, centre=elsewhere)))[15:]
    assert all(_off(c, elsewhere) < 0.05 and 0.1 <= c.confidence < 0.3 for c in after)
    assert not any(c.valid for c in after)


def test_an_old_track_does_not_rejoin():
    # The last valid frame more than reset_gap_s before (0.1 s: 3 frames): the track the filter held is gone.
    after = _run(NavConfig(reset_gap_s=0.1), _lost_then(_scene(SLIT)))[15:]
    assert all(_off(c, LUMEN) < 0.05 for c in after)
    assert not any(c.valid for c in after)


@pytest.mark.parametrize("settings", [{"rejoin_frames": 0}, {"rejoin_frames": 1.5}, {"rejoin_radius": -0.1},
                                      {"rejoin": 1}])
def test_rejects_bad_rejoin_settings(settings):
    with pytest.raises(NavConfigError):
        NavConfig(**settings)
