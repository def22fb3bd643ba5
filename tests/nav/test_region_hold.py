"""NavConfig.region_hold: the region chosen last frame is kept over a rival that does not beat it clearly.

Two round deep regions lit like :mod:`tests.nav.scenes`' (``depth_result``: the tube's inverse-square falloff,
the deepest place the darkest), ``A`` upper left and ``B`` lower right.  ``A`` is the lumen tracked (5 frames
with ``B`` smaller); then ``B`` grows past ``A`` and shrinks again frame by frame (an ambiguous choice, the
rivals' scores within ``region_hold_margin`` of each other after the continuity prior), wins clearly, or wins
narrowly but on every frame.
"""

from __future__ import annotations

import itertools

import numpy as np

from nav.config import NavConfig
from nav.navigator import Navigator
from tests.nav.scenes import NARROW_CAMERA, blob_depth, depth_result

FRAME_NS = 33_333_333
A, B = (-0.45, -0.3), (0.45, 0.3)
SIGMA_A = 0.15


def _scene(sigma_b: float):
    depth = np.maximum(blob_depth(*A, sigma=SIGMA_A), blob_depth(*B, sigma=sigma_b))
    return depth_result(depth, np.ones(depth.shape, bool))


def _sides(config: NavConfig, sigmas_b: list[float]) -> str:
    """The side ('A' or 'B') of each frame's raw lumen point, after 5 frames on A."""
    navigator = Navigator(config, camera=NARROW_CAMERA)
    scenes = [_scene(0.10)] * 5 + [_scene(s) for s in sigmas_b]
    commands = [navigator.update(s, frame=k, timestamp_ns=k * FRAME_NS) for k, s in enumerate(scenes)]
    assert all(c.reason == "ok" for c in commands[:5])
    return "".join("A" if c.lumen_x < 0 else "B" for c in commands)


def test_an_ambiguous_rival_does_not_make_the_raw_point_leap():
    # B alternates between smaller (0.10) and larger (0.24) than A: without the rule the raw point leaps
    # between the two regions frame by frame (0.6-1.0 of the half image, as on fresh12 clip 10405).
    alternating = [0.24 if k % 2 == 0 else 0.10 for k in range(10)]
    assert _sides(NavConfig(), alternating) == "A" * 15
    old = _sides(NavConfig(region_hold=False), alternating)
    assert old[:5] == "AAAAA" and sum(a != b for a, b in itertools.pairwise(old)) >= 6


def test_a_clear_winner_takes_over_on_its_first_frame():
    assert _sides(NavConfig(), [0.30] * 10) == "A" * 5 + "B" * 10


def test_a_narrow_winner_takes_over_after_region_hold_frames():
    config = NavConfig()
    # B at 0.24 outscores A on every frame, within the margin: A is kept region_hold_frames frames, then B.
    sides = _sides(config, [0.24] * 10)
    assert sides == "A" * (5 + config.region_hold_frames) + "B" * (10 - config.region_hold_frames)
    assert _sides(NavConfig(region_hold_frames=1), [0.24] * 10) == "A" * 6 + "B" * 9


def _slits():
    """A and B both seen as slits, three times as wide as high, equally deep: confidence 0.07, not valid."""
    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = (x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2)
    depth = np.maximum(*(np.exp(-0.5 * (((dx - c[0]) / 0.6) ** 2 + ((dy - c[1]) / 0.08) ** 2)) for c in (A, B)))
    depth = (depth - depth.min()) / (depth.max() - depth.min())
    return depth_result(depth.astype(np.float32), np.ones(depth.shape, bool))


def test_no_region_is_held_once_the_track_is_lost():
    # Valid on A, then 35 frames (over reset_gap_s, 1 s) not valid on two equal slits, then B narrowly ahead: with the
    # track gone nothing is held, B is taken on its first frame; held on every frame, A is kept region_hold_frames more.
    scenes = [_scene(0.10)] * 5 + [_slits()] * 35 + [_scene(0.24)] * 6

    def run(config: NavConfig) -> list:
        navigator = Navigator(config, camera=NARROW_CAMERA)
        return [navigator.update(s, frame=k, timestamp_ns=k * FRAME_NS) for k, s in enumerate(scenes)]

    commands = run(NavConfig())
    assert all(c.reason == "low_confidence" for c in commands[5:40])
    assert all(c.lumen_x > 0 for c in commands[40:])
    config = NavConfig(region_hold_track=False)
    every_frame = run(config)
    assert all(c.lumen_x < 0 for c in every_frame[40 : 40 + config.region_hold_frames])
