"""A gain step read off a swing from the black lumen onto a wall is over once the frames show no over-exposure
(NavConfig.gain_step_release_upper).

The frames are a rendered elbow (dark mucosa, a narrow strong beam, a blade's shadow over the lower rim) as the
rendered family fresh14's clip 10603 (benchmarks/bench_nav.py): the tip looks down the lumen, so most of the field
is black (without an estimate) and the frame passes every gate; then it swings 30 degrees onto the wall (the lumen
out of view), and the median rises some ten times over that black frame: read as a gain step.  The wall frames
clip nothing and their brightest tenth is far from saturation; as the tip drifts on, the lumen comes back into
view at the same, sound exposure.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow
from tests.nav.scenes import FRAME_NS, navigate, result_quality

HFOV_DEG = 85.0
WIDTH, HEIGHT = 160, 120
SCENE = ElbowScene(semi_axes_mm=(12.6, 14.0), bend_radius_mm=47.7, bend_angle_deg=49.3, bend_direction_deg=330.6,
                   albedo=0.26, albedo_variation=0.42, albedo_seed=3)
SHADOW = RimShadow(angle_deg=226.8, span_deg=159.2, depth=0.455, darkness=0.246)
#: Frames looking along the tube at the lumen, then the one looking down it (black), then the swing.
LIT, BLACK = 8, 8
SWING = 9
#: The rule before round 13: a step from a blank reference held for gain_step_blank_hold_s whatever the frames show.
OLD = NavConfig(gain_step_release_upper=0.0)


def _poses() -> list[TipPose]:
    lit = [TipPose(s_mm=58.2, offset_mm=(-2.5, 0.6), yaw_deg=30.0, pitch_deg=1.1)] * LIT
    # Looking down the lumen past the bend's inner wall (yawed 10 degrees into the bend): over half of the field
    # (the renderer's field stop, as the SFS now fits it on a dark view) returns no light.
    black = [TipPose(s_mm=58.7, offset_mm=(0.0, 0.8), yaw_deg=10.0, pitch_deg=-8.0)]
    # The swing: yawed onto the wall, then pitching and moving on until the lumen is back in view.
    swing = [TipPose(s_mm=59.2 + 0.5 * k, offset_mm=(-2.2 + 0.17 * k, 0.9 + 0.13 * k), yaw_deg=-30.0,
                     pitch_deg=-0.55 * k) for k in range(20)]
    return lit + black + swing


@functools.cache
def _clip(gain: float = 1.0) -> tuple[list, list[DepthResult]]:
    """The renderings and the SFS results of the clip; ``gain`` multiplies the light on the swing's frames."""
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))
    renderings, results = [], []
    for k, pose in enumerate(_poses()):
        camera = EndoscopeCamera(width=WIDTH, height=HEIGHT, hfov_deg=HFOV_DEG, light_offset_mm=(-0.3, 0.17),
                                 beam_sigma_deg=33.0, light_power=470.0 * (gain if k >= SWING else 1.0),
                                 noise_sigma=1.0)
        rendering = render_elbow(SCENE, camera, pose, highlights=37, seed=0)
        image, _ = occlude(rendering.image, rendering.field_mask, (SHADOW,))
        renderings.append(rendering)
        results.append(estimator(image))
    return renderings, results






def _steering_error_deg(command, rendering) -> float:
    fx, fy, _, _ = rendering.intrinsics
    ray = np.array([command.steer_x * WIDTH / (2 * fx), command.steer_y * HEIGHT / (2 * fy), 1.0])
    truth = np.array(rendering.lumen_dir)
    return math.degrees(math.acos(float(np.clip(ray @ truth / np.linalg.norm(ray), -1.0, 1.0))))


def test_the_scene_is_the_ambiguous_step_from_a_black_frame():
    cfg = NavConfig()
    renderings, results = _clip()
    black, wall = result_quality(results[BLACK]), result_quality(results[SWING])
    # The view down the lumen passes every gate with half its field or more without an estimate (a blank reference).
    assert black.ok and black.blank >= 0.5
    # The wall's median and p90 rise by a gain step over it, and nothing of the wall clips or saturates.
    assert (wall.level + 0.01) / (black.level + 0.01) >= cfg.gain_step
    assert (wall.upper + 0.01) / (black.upper + 0.01) >= cfg.gain_step
    assert wall.level - black.level >= cfg.gain_step_min_rise
    assert wall.ok and wall.clipped < 0.1 and wall.upper < cfg.gain_step_release_upper and wall.saturated == 0.0
    # The lumen is out of view on the swing's first frames and back in view on its last ones.
    assert renderings[SWING].lumen_xy is None
    assert all(r.lumen_xy is not None for r in renderings[-8:])


def test_frames_that_show_no_over_exposure_are_measured_again_after_two():
    renderings, results = _clip()
    commands = navigate(results, hfov_deg=HFOV_DEG)
    # The swing reads as a gain step: its first frame and the one that begins the release are held ...
    assert [c.reason for c in commands[SWING:SWING + 2]] == ["overexposed"] * 2
    assert not any(c.valid or c.advance for c in commands[SWING:SWING + 2])
    # ... and no later frame: the lumen back in view is measured and the steering follows it.
    assert all(c.reason != "overexposed" for c in commands[SWING + 2:])
    back = next(k for k in range(SWING, len(renderings)) if renderings[k].lumen_xy is not None)
    valid = [k for k in range(back, len(commands)) if commands[k].valid]
    assert valid and valid[0] - back <= 5
    errors = [_steering_error_deg(commands[k], renderings[k]) for k in valid]
    assert max(errors) < 20.0
    # The rule is what decides: before it, the step held for gain_step_blank_hold_s, and every frame with the
    # lumen back in view until the hold ran out was gated (no valid command: the filter coasted).
    old = navigate(results, OLD, hfov_deg=HFOV_DEG)
    hold = round(NavConfig().gain_step_blank_hold_s * 1e9 / FRAME_NS)
    assert all(c.reason == "overexposed" for c in old[SWING:SWING + hold + 1])
    assert SWING + hold + 1 - back >= 5
    assert not any(c.valid for c in old[back:SWING + hold + 1])


def test_a_gain_out_of_the_black_frame_that_clips_is_still_over_exposure():
    # The same swing at gain x6: the wall clips, and the frames stay over-exposed (by this or another gate).
    _, results = _clip(6.0)
    assert all(result_quality(r).clipped >= 0.1 for r in results[SWING:])
    commands = navigate(results, hfov_deg=HFOV_DEG)
    assert all(not c.valid and not c.advance and c.reason == "overexposed" for c in commands[SWING:])


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_gain_step_release_upper_is_validated(value):
    with pytest.raises(NavConfigError):
        NavConfig(gain_step_release_upper=value)
