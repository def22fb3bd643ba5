"""The side view claims a direction only as far as its depth is a ramp (NavConfig.agreement_linearity).

The scene is fresh16 clip 10802's (benchmarks/bench_nav.py, seen since round 15's claim): a tight elbow seen with the
tip yawed 30 deg, a blade's shadow along the lower right of the rim and an instrument from the top, rendered by
:mod:`sfs.render` and read by the SFS stage.  After its covered stretch the lumen lies at the rim by the instrument,
and the shape-from-shading reads the shadow on the other side as deep: the side view's line through that bump points
away from the lumen, and at full strength its disagreement held the confidence at 0.00-0.09 for 29 frames whose raw
points were 1-15 deg off (docs/accuracy.md, round 16).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import _profile_linearity, lumen_features
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, ToolBar, occlude, render_elbow

from .scenes import FRAME_NS

SCENE = ElbowScene(semi_axes_mm=(7.383, 6.571), straight_mm=35.0, bend_radius_mm=24.031, bend_angle_deg=122.99,
                   bend_direction_deg=353.028, exit_mm=40.0, albedo=0.697, albedo_variation=0.543, albedo_seed=10802)
CAMERA = EndoscopeCamera(width=320, height=240, hfov_deg=88.383, light_offset_mm=(2.681, -1.58),
                         beam_sigma_deg=74.75, light_power=193.03, noise_sigma=1.0)
OCCLUDERS = (RimShadow(angle_deg=63.022, span_deg=125.159, depth=0.371, darkness=0.074),
             ToolBar(angle_deg=286.024, length=0.736, width=0.335, darkness=0.189, highlight=110.493))
#: The clip's tip poses (``family_poses``): frames 18-20, the lumen in view up the left and tracked (confidence
#: 0.38-0.50), and 55-62, the frames after the covered stretch (the tip 20 mm further on, pitched 25 deg).
BEFORE = [TipPose(s_mm=12.218, offset_mm=(-1.909, 0.147), yaw_deg=30.0, pitch_deg=15.134),
          TipPose(s_mm=12.786, offset_mm=(-1.959, 0.213), yaw_deg=30.0, pitch_deg=15.638),
          TipPose(s_mm=13.354, offset_mm=(-2.005, 0.279), yaw_deg=30.0, pitch_deg=16.133)]
AFTER = [TipPose(s_mm=33.222 + 0.5677 * k, offset_mm=(-0.834 + 0.0997 * k, 1.911 + 0.0086 * k), yaw_deg=30.0,
                 pitch_deg=24.972 - 0.0915 * k) for k in range(8)]
NEW, OLD = NavConfig(), NavConfig(agreement_linearity=False)


def _rendered(pose: TipPose, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rendering = render_elbow(SCENE, CAMERA, pose, highlights=38, seed=k)
    image, _ = occlude(rendering.image, rendering.field_mask, OCCLUDERS)
    return image, rendering.field_mask, np.asarray(rendering.lumen_dir)


def _covered(field: np.ndarray, like: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A lens pressed on lit tissue (the bench's ``covered_image``): a near-uniform mid-grey field, tinted like the
    walls, with the beam's gentle falloff and noise."""
    h, w = field.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (w / 2) ** 2
    level = rng.uniform(90.0, 150.0) * (1.0 - 0.08 * r2)
    lit = like[field].reshape(-1, 3).mean(axis=0)
    image = level[..., None] * (lit / max(lit.mean(), 1.0))[None, None, :] + rng.normal(0.0, 1.0, (h, w, 3))
    image[~field] = 0
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _error_deg(x: float, y: float, lumen_dir: np.ndarray) -> float:
    """The angle between the ray through normalized image point (x, y) and the true lumen direction (the bench's)."""
    fx, fy, _, _ = CAMERA.intrinsics
    ray = np.array([x * CAMERA.width / (2 * fx), y * CAMERA.height / (2 * fy), 1.0])
    cosine = ray @ lumen_dir / (np.linalg.norm(ray) * np.linalg.norm(lumen_dir))
    return math.degrees(math.acos(float(np.clip(cosine, -1.0, 1.0))))


@pytest.fixture(scope="module")
def clip():
    """3 tracked frames, 10 covered ones, then the 8 frames after the cover: the SFS stage's results, the truth."""
    rng = np.random.default_rng(10802)
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=CAMERA.hfov_deg)))
    results, truth, stretch = [], [], []
    for k, pose in enumerate(BEFORE):
        image, field, lumen_dir = _rendered(pose, 18 + k)
        results.append(estimator(image))
        truth.append(lumen_dir)
        stretch.append("normal")
    for _ in range(10):
        results.append(estimator(_covered(field, image, rng)))
        truth.append(None)
        stretch.append("lens covered")
    for k, pose in enumerate(AFTER):
        image, field, lumen_dir = _rendered(pose, 55 + k)
        results.append(estimator(image))
        truth.append(lumen_dir)
        stretch.append("normal")
    return results, truth, stretch


def _commands(clip, config: NavConfig) -> list:
    results, _, _ = clip
    navigator = Navigator(config, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
    return [navigator.update(r, frame=k, timestamp_ns=k * FRAME_NS) for k, r in enumerate(results)]


def test_a_side_view_bumped_by_a_shadow_off_the_lumen_does_not_disagree_with_it(clip):
    # The frames after the cover: the raw point is near the lumen (8-17 deg off), the side view's line points away
    # from it (the shadow's bump).  Measured: agreement 0.05-0.29 at full strength, 0.92-0.98 weighed by the profiles'
    # R^2; the confidence 0.01-0.05 and 0.05-0.20.
    results, truth, _ = clip
    for result, lumen_dir in zip(results[13:], truth[13:], strict=True):
        new, old = (lumen_features(result.work_depth, result.work_valid_mask, config=c,
                                   field_mask=result.work_field_mask, brightness=result.work_brightness,
                                   side=result.work_side_view) for c in (NEW, OLD))
        assert new.lumen_x == old.lumen_x and new.lumen_y == old.lumen_y  # the point is not the rule's
        assert _error_deg(new.lumen_x, new.lumen_y, lumen_dir) < 18.0
        assert old.agreement < 0.35 < 0.9 < new.agreement


def test_valid_again_within_frames_of_a_covered_stretch_on_right_points(clip):
    _, truth, stretch = clip
    new, old = _commands(clip, NEW), _commands(clip, OLD)
    for commands in (new, old):
        assert commands[2].valid  # tracked before the cover
        assert not any(c.valid or c.advance for c, s in zip(commands, stretch, strict=True) if s == "lens covered")
    # The old confidence (0.01-0.05 here) never reaches valid's resume at min_confidence - confidence_margin (0.1, on
    # the first resume_frames + 1 = 6 frames after the cover); the new one does on the fourth (measured: 0.04, 0.04,
    # 0.08, 0.19), and stays valid on points 10-12 deg off.
    assert not any(c.valid for c in old[13:])
    back = next(n for n, c in enumerate(new[13:]) if c.valid)
    assert back <= 5
    for command, lumen_dir in zip(new[13:], truth[13:], strict=True):
        if command.valid:
            assert _error_deg(command.lumen_x, command.lumen_y, lumen_dir) < 16.0


def test_a_ramp_is_fully_linear_and_a_centred_bump_not_at_all():
    coordinate = (np.arange(64) - 31.5) / 32.0
    ramp = (0.2 + 0.3 * coordinate).astype(np.float32)
    assert _profile_linearity(ramp, 0.3) == pytest.approx(1.0, abs=1e-6)
    bump = np.exp(-(coordinate**2) / 0.1).astype(np.float32)
    assert _profile_linearity(bump, 0.0) == 0.0
    assert _profile_linearity(ramp, math.nan) == 0.0

