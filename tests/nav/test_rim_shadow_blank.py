"""A short, thick, near-black blade shadow on a round field stop's rim is no lumen (NavConfig.rim_shadow_blank)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from nav.features import lumen_features
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow

CONFIG = NavConfig()
#: fresh15 clip 10701's shadow (docs/accuracy.md, round 14): 56 deg of the rim, 0.32 of the radius deep, the
#: image times 0.005 under it.  Read as a whole mask, compactness 0.75 and hug 0.53: no band for BAND_COMPACT
#: and BAND_HUG.
SPAN_DEG, DEPTH, DARKNESS = 56.0, 0.318, 0.005


def _frame(angle_deg: float):
    """The bench's tuning clip 102 (scene and camera, tests/nav/test_regions.py) looking straight down the tube,
    with 10701's near-black shadow laid along the field stop at ``angle_deg``, through the SFS stage."""
    scene = ElbowScene(semi_axes_mm=(11.736, 7.797), bend_radius_mm=30.74, bend_angle_deg=89.278,
                       bend_direction_deg=105.654, albedo=0.756, albedo_variation=0.399, albedo_seed=102)
    camera = EndoscopeCamera(width=320, height=240, hfov_deg=88.764, light_offset_mm=(-1.424, -0.853),
                             beam_sigma_deg=57.425, light_power=276.558, noise_sigma=1.0)
    pose = TipPose(s_mm=12.859, offset_mm=(3.292, -2.192), yaw_deg=0.0, pitch_deg=0.0)
    rendering = render_elbow(scene, camera, pose, highlights=8, seed=20)
    image, shadow = occlude(rendering.image, rendering.field_mask,
                            (RimShadow(angle_deg=angle_deg, span_deg=SPAN_DEG, depth=DEPTH, darkness=DARKNESS),))
    result = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg)))(image)
    return result, shadow, rendering, camera


def _on_shadow_and_angle(result, shadow, rendering, camera, config) -> tuple[bool, float]:
    features = lumen_features(result.depth, result.valid_mask, config=config, field_mask=result.field_mask,
                              brightness=result.brightness, side=result.side_view)
    h, w = shadow.shape
    fx, fy, _, _ = camera.intrinsics
    row, col = round(features.lumen_y * h / 2 + (h - 1) / 2), round(features.lumen_x * w / 2 + (w - 1) / 2)
    ray = np.array([features.lumen_x * w / (2 * fx), features.lumen_y * h / (2 * fy), 1.0])
    angle = math.degrees(math.acos(float(ray @ np.array(rendering.lumen_dir) / np.linalg.norm(ray))))
    return bool(shadow[row, col]), angle


def test_a_near_black_short_thick_rim_shadow_beside_the_lumen_is_no_lumen():
    # The lumen is in view at about (-0.16, 0.51); the shadow lies on the right rim (0 deg).  Round 13's navigator
    # (rule off) puts the point on the shadow, 43.1 deg off (measured): it is too short and thick for the band rule
    # and is the darkest, so deepest-read, thing in the field.  It is mostly blank and black round it too: with the
    # rule the point is on the lumen, 9.0 deg off.  (On the top rim, 270 deg, the ring round the shadow's top-level
    # component catches lit wall above the rule's rim_shadow_border and the point stays on the shadow: measured.)
    frame = _frame(0.0)
    on_shadow, angle = _on_shadow_and_angle(*frame, CONFIG)
    assert not on_shadow and angle < 12.0
    on_shadow_old, angle_old = _on_shadow_and_angle(*frame, dataclasses.replace(CONFIG, rim_shadow_blank=False))
    assert on_shadow_old and angle_old > 35.0


@pytest.mark.parametrize("change", [{"rim_shadow_hug": 0.0}, {"rim_shadow_border": 0.0}])
def test_a_blank_rim_component_that_does_not_hug_the_rim_or_has_light_round_it_is_kept(change):
    # rim_shadow_hug 0 (no component hugs the rim that closely) or rim_shadow_border 0 (no ring is that black): the
    # shadow is not taken out, as without the rule.
    frame = _frame(0.0)
    assert _on_shadow_and_angle(*frame, dataclasses.replace(CONFIG, **change)) == _on_shadow_and_angle(
        *frame, dataclasses.replace(CONFIG, rim_shadow_blank=False))


def test_bad_settings_are_refused():
    with pytest.raises(NavConfigError, match="rim_shadow_hug"):
        NavConfig(rim_shadow_hug=-0.1)
    with pytest.raises(NavConfigError, match="rim_shadow_border"):
        NavConfig(rim_shadow_border=-0.1)
