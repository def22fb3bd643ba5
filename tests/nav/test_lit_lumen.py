"""A light guide far from the lens: ordinary frames whose darkest tenth is lit are not over-exposure.

The rendered scene is the bench's fresh6 clip 9801 (``benchmarks/bench_nav.py``: a light guide 5.6 mm off
the lens, a pale, nearly untextured mucosa, the widest field of view): its far lumen is not black (floor
0.2-0.3) and its wet walls clip, but the field's median is far from saturation.  Before
``NavConfig.overexposed_min_level`` such frames were gated ``overexposed``; after a covered lens the
steering then coasted on the point from before the cover while the lumen had moved.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

FRAME_NS = 33_333_333
SCENE = ElbowScene(semi_axes_mm=(7.245, 13.633), straight_mm=35.0, bend_radius_mm=15.919, bend_angle_deg=143.894,
                   bend_direction_deg=348.485, exit_mm=40.0, albedo=0.93, albedo_variation=0.036, albedo_seed=9801)
CAMERA = EndoscopeCamera(width=320, height=240, hfov_deg=112.684, light_offset_mm=(-1.204, -5.496),
                         beam_sigma_deg=91.537, light_power=220.663, noise_sigma=1.0)
#: Before the cover (clip frame 30) and after it, the lumen moved (clip frame 70).
BEFORE = TipPose(s_mm=16.694, offset_mm=(-1.551, -2.860), yaw_deg=36.0, pitch_deg=20.485)
AFTER = TipPose(s_mm=36.286, offset_mm=(1.897, 2.224), yaw_deg=36.0, pitch_deg=22.595)


@functools.cache
def _clip():
    """4 frames before, 4 with the lens covered (a near-uniform grey field), 6 after; their depth and truth."""
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=CAMERA.hfov_deg)))
    before = render_elbow(SCENE, CAMERA, BEFORE, highlights=32, seed=30)
    after = render_elbow(SCENE, CAMERA, AFTER, highlights=32, seed=70)
    rng = np.random.default_rng(0)
    covered = np.zeros_like(before.image)
    covered[before.field_mask] = 120
    frames = [(before.image, before.lumen_dir)] * 4
    frames += [(np.clip(covered + rng.normal(0.0, 1.0, covered.shape), 0, 255).astype(np.uint8), None)
               for _ in range(4)]
    frames += [(after.image, after.lumen_dir)] * 6
    return [(estimator(image), direction) for image, direction in frames]


def _angle_deg(x: float, y: float, direction) -> float:
    if not (math.isfinite(x) and math.isfinite(y)):
        return math.nan
    fx, fy, _, _ = CAMERA.intrinsics
    ray = np.array([x * CAMERA.width / (2 * fx), y * CAMERA.height / (2 * fy), 1.0])
    cos = float(ray @ np.asarray(direction)) / float(np.linalg.norm(ray) * np.linalg.norm(direction))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def _run(config: NavConfig):
    navigator = Navigator(config, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
    return [navigator.update(result, frame=k, timestamp_ns=k * FRAME_NS) for k, (result, _) in enumerate(_clip())]


def test_after_a_covered_lens_the_command_catches_the_moved_lumen():
    commands = _run(NavConfig())
    assert all(c.reason == "covered" and not c.valid and not c.advance for c in commands[4:8])
    after = [(c, direction) for c, (_, direction) in zip(commands[8:], _clip()[8:], strict=True)]
    raw = [_angle_deg(c.lumen_x, c.lumen_y, d) for c, d in after]
    steer = [_angle_deg(c.steer_x, c.steer_y, d) for c, d in after]
    assert all(c.reason != "overexposed" for c, _ in after)
    # From the second frame after the cover the command is as close to the lumen as the raw point, within 5 deg.
    assert all(s <= r + 5.0 for s, r in zip(steer[1:], raw[1:], strict=True))


def test_with_the_floor_rule_alone_the_command_stays_on_the_point_from_before_the_cover():
    # overexposed_min_level 0 (the gate before it): the frames after the cover are gated 'overexposed',
    # and the steering coasts on the point from before the cover, far from the moved lumen.
    commands = _run(NavConfig(overexposed_min_level=0.0))
    after = [(c, direction) for c, (_, direction) in zip(commands[8:], _clip()[8:], strict=True)]
    assert all(c.reason == "overexposed" for c, _ in after)
    raw = [_angle_deg(c.lumen_x, c.lumen_y, d) for c, d in after]
    steer = [_angle_deg(c.steer_x, c.steer_y, d) for c, d in after]
    assert all(s > r + 10.0 for s, r in zip(steer, raw, strict=True))
