"""Region-based lumen finding (nav.regions via nav.features), rim handling and reason codes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav.command import REASONS
from nav.config import NavConfig
from nav.features import lumen_features
from nav.navigator import Navigator
from nav.regions import MAX_OUTLINE, _rim_point
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow
from tests.nav.scenes import NARROW_CAMERA, blob_depth, blob_result, depth_result, truth_result

CONFIG = NavConfig()
FRAME_NS = 33_333_333
H, W = 120, 160


def _features(result, config=None, **kwargs):
    return lumen_features(result.depth, result.valid_mask, config=CONFIG if config is None else config,
                          field_mask=result.field_mask, brightness=result.brightness, side=result.side_view, **kwargs)


def _inside(point, outline) -> bool:
    """Even-odd ray casting of ``point`` against the polygon ``outline``."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in zip(outline, outline[1:] + outline[:1], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


@pytest.mark.parametrize(("x0", "y0"), [(0.0, 0.0), (-0.4, 0.3), (0.45, -0.35)])
def test_a_single_lumen_is_one_region_with_its_outline(x0, y0):
    features = _features(blob_result(x0, y0))
    assert features.lumen_x == pytest.approx(x0, abs=0.03) and features.lumen_y == pytest.approx(y0, abs=0.03)
    assert features.margin == 1.0 and math.isnan(features.runner_up_x)
    assert 3 <= len(features.outline) <= MAX_OUTLINE
    assert _inside((features.lumen_x, features.lumen_y), list(features.outline))
    assert not features.at_rim


def test_two_dark_regions_the_darker_wins_and_the_other_is_the_runner_up():
    # Two deep blobs; the right one darker.  The percentile centroid would fall between them; the
    # region finder picks the dark one (within 0.05) and names the other as runner-up.
    depth = np.maximum(blob_depth(-0.5, 0.0, sigma=0.15), blob_depth(0.5, 0.0, sigma=0.15))
    _, x = np.mgrid[0:H, 0:W]
    brightness = np.where(x < W / 2, 0.5, 0.1) * (1.0 - 0.5 * depth)
    features = _features(depth_result(depth, np.ones((H, W), bool), brightness=brightness))
    assert features.lumen_x == pytest.approx(0.5, abs=0.05)
    assert features.runner_up_x == pytest.approx(-0.5, abs=0.05)
    assert 0.0 < features.margin < 1.0


def test_continuity_with_the_tracked_lumen_breaks_a_tie():
    # Two equal regions: the one near the prior is chosen.
    depth = np.maximum(blob_depth(-0.5, 0.0, sigma=0.15), blob_depth(0.5, 0.0, sigma=0.15))
    result = depth_result(depth, np.ones((H, W), bool))
    for side in (-1.0, 1.0):
        features = _features(result, prior=(0.5 * side, 0.0))
        assert features.lumen_x == pytest.approx(0.5 * side, abs=0.05)


def test_an_opening_running_out_of_the_frame_steers_at_the_rim():
    # A deep region centred outside the image's corner: a quarter disc with more than
    # AT_RIM_CONTACT (0.5) of its outline on the rim.  The lumen point is where the ray through
    # the region's centroid (at radius 0.94, measured) leaves the image: at its edge (> 0.9), beyond
    # radius 1.15, still toward the lower right.
    features = _features(blob_result(1.15, 1.15, sigma=0.3))
    assert features.at_rim
    assert max(features.lumen_x, features.lumen_y) > 0.9 and math.hypot(features.lumen_x, features.lumen_y) > 1.15
    assert min(features.lumen_x, features.lumen_y) > 0.5


def test_a_half_disc_at_the_rim_keeps_its_centroid():
    # A half disc has 2 / (2 + pi) = 0.39 of its outline on the rim, under AT_RIM_CONTACT: on the
    # tuning split (bench_nav) pointing at the rim from 0.25 on made the rendered p90 worse
    # (20 against 13 deg), so an opening cut through its middle keeps its centroid.
    features = _features(blob_result(1.0, 0.0, sigma=0.3))
    assert not features.at_rim and 0.6 < features.lumen_x < 0.95


def test_rendered_lumen_in_view_is_found():
    # Truth depth of a rendered elbow, the tip 10 mm before the bend: the chosen region's lumen
    # point is within 11 deg of the true lumen ray (measured 9.3), and the outline contains it.
    camera = EndoscopeCamera(width=W, height=H)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=25.0, yaw_deg=10.0))
    features = _features(truth_result(rendering))
    fx, fy, _, _ = camera.intrinsics
    ray = np.array([features.lumen_x * W / (2 * fx), features.lumen_y * H / (2 * fy), 1.0])
    angle = math.degrees(math.acos(float(ray @ np.array(rendering.lumen_dir) / np.linalg.norm(ray))))
    assert angle < 11.0
    assert _inside((features.lumen_x, features.lumen_y), list(features.outline))


def test_reason_codes():
    navigator = Navigator(CONFIG, camera=NARROW_CAMERA)
    good = blob_result(0.0, 0.0)
    assert navigator.update(good, frame=0, timestamp_ns=0).reason == "ok"
    # No usable field: 60 % blank (under dark_fraction), 38 % saturated (under overexposed_fraction);
    # the blur gate is off (the step from blank to saturated is all the frame's detail).
    navigator = Navigator(NavConfig(blur_sharpness=0.0), camera=NARROW_CAMERA)
    navigator.update(good, frame=0, timestamp_ns=0)
    depth = good.depth.copy()
    valid = np.ones((H, W), bool)
    valid[:, : int(0.6 * W)] = False
    brightness = np.where(np.arange(W)[None, :] < int(0.98 * W), 1.0, 0.3) * np.ones((H, 1))
    brightness[~valid] = 0.0
    command = navigator.update(depth_result(depth, valid, brightness=brightness), frame=1, timestamp_ns=FRAME_NS)
    assert command.reason == "no_region" and not command.valid and command.outline == ()
    # A jump far beyond the gate after a steady track.
    navigator = Navigator(CONFIG, camera=NARROW_CAMERA)
    for k in range(10):
        navigator.update(blob_result(-0.5, -0.5), frame=k, timestamp_ns=k * FRAME_NS)
    command = navigator.update(blob_result(0.6, 0.6), frame=10, timestamp_ns=10 * FRAME_NS)
    assert command.reason == "gated" and command.gated and not command.advance
    # A wall ahead (a ramp): a band, no confident lumen.
    _, x = np.mgrid[0:H, 0:W].astype(np.float32)
    wall = Navigator(CONFIG, camera=NARROW_CAMERA).update(depth_result(x / (W - 1), np.ones((H, W), bool)),
                                                           frame=0, timestamp_ns=0)
    assert wall.reason == "low_confidence" and not wall.valid
    assert {command.reason, wall.reason} <= set(REASONS)


def test_command_json_carries_the_new_fields():
    command = Navigator(CONFIG, camera=NARROW_CAMERA).update(blob_result(0.3, 0.2), frame=0, timestamp_ns=0)
    payload = command.to_json_dict()
    assert payload["reason"] == "ok" and payload["margin"] == 1.0 and payload["runner_up_x"] is None
    assert payload["at_rim"] is False
    assert isinstance(payload["outline"], list) and all(len(p) == 2 for p in payload["outline"])



def _shadowed_frame(pose: TipPose, seed: int) -> tuple:
    """The bench's tuning clip 102 with a blade's rim shadow laid on (bench_nav 'tuning-occluded')."""
    scene = ElbowScene(semi_axes_mm=(11.736, 7.797), bend_radius_mm=30.74, bend_angle_deg=89.278,
                       bend_direction_deg=105.654, albedo=0.756, albedo_variation=0.399, albedo_seed=102)
    camera = EndoscopeCamera(width=320, height=240, hfov_deg=88.764, light_offset_mm=(-1.424, -0.853),
                             beam_sigma_deg=57.425, light_power=276.558, noise_sigma=1.0)
    rendering = render_elbow(scene, camera, pose, highlights=8, seed=seed)
    image, shadow = occlude(rendering.image, rendering.field_mask,
                            (RimShadow(angle_deg=194.275, span_deg=119.662, depth=0.24, darkness=0.074),))
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg)))
    return estimator(image), shadow, rendering, camera


def test_a_blade_shadow_along_the_rim_is_not_the_lumen(monkeypatch):
    # A dark band along the left rim, darker than the lumen and merged with the dark wall next to
    # it at the wider levels: without the band rule (BAND_HUG) the lumen point lies on the shadow,
    # 17.0 deg off the true lumen ray (measured); with it, off the shadow and 15.9 off (the clean
    # frame: 11.3).  The band rule alone, with the near-black gate off: this rendered shadow is as
    # black as the lumen, the gate's known weak case (NavConfig.lit_penalty); with the gate on (the
    # default) the point stays off the shadow, 18.8 deg off (measured).
    import nav.regions

    pose = TipPose(s_mm=12.859, offset_mm=(3.292, -2.192), yaw_deg=25.0, pitch_deg=16.133)
    result, shadow, rendering, camera = _shadowed_frame(pose, 20)
    fx, fy, _, _ = camera.intrinsics
    # The band rule places the point within the region score; the z-deepest point (depth_point),
    # which can move it off the shadow by itself, is off here so the rule is seen alone.
    # The silhouette's pull (silhouette_pull, round 9) off as well: it moves the point 17.9 deg off (measured).
    gate_off = dataclasses.replace(CONFIG, lit_penalty=0.0, depth_point=0.0, silhouette_pull=0.0)

    def on_shadow_and_angle(features):
        h, w = shadow.shape
        row, col = round(features.lumen_y * h / 2 + (h - 1) / 2), round(features.lumen_x * w / 2 + (w - 1) / 2)
        ray = np.array([features.lumen_x * w / (2 * fx), features.lumen_y * h / (2 * fy), 1.0])
        angle = math.degrees(math.acos(float(ray @ np.array(rendering.lumen_dir) / np.linalg.norm(ray))))
        return bool(shadow[row, col]), angle

    on_shadow, angle_gated = on_shadow_and_angle(_features(result))
    assert not on_shadow and angle_gated < 20.0
    on_shadow, angle = on_shadow_and_angle(_features(result, gate_off))
    assert not on_shadow and angle < 16.5
    monkeypatch.setattr(nav.regions, "BAND_HUG", 0.0)
    # The blank-shadow rule (NavConfig.rim_shadow_blank) off too: it takes this shadow out by itself (measured).
    on_shadow, angle_without = on_shadow_and_angle(_features(result, dataclasses.replace(gate_off,
                                                                                         rim_shadow_blank=False)))
    assert on_shadow and angle_without > angle
    on_shadow, _ = on_shadow_and_angle(_features(result, gate_off))
    assert not on_shadow


@pytest.mark.parametrize(("x", "y"), [(0.3, 0.0), (0.0, -0.5), (0.2, 0.2)])
def test_rim_point_lies_on_the_field_edge(x, y):
    # A circular field stop of normalized radius 0.8 (square image, grid stride 2): the ray from
    # the centre through (x, y) leaves it at radius 0.8, within a grid sample, in the same direction.
    size, stride = 320, 2
    grid = np.arange(0, size, stride)
    gx, gy = np.meshgrid((grid - (size - 1) / 2) / (size / 2), (grid - (size - 1) / 2) / (size / 2))
    field = np.hypot(gx, gy) <= 0.8
    rx, ry = _rim_point(field, x, y, stride=stride, shape=(size, size))
    assert math.hypot(rx, ry) == pytest.approx(0.8, abs=2 * stride / size)
    assert math.atan2(ry, rx) == pytest.approx(math.atan2(y, x), abs=1e-9)


def test_lit_samples_are_relative_to_the_median():
    from nav.features import lit_samples

    config = NavConfig(lit_penalty=0.5, lit_level=0.04)
    # Median 0.2: lit from 0.008, at any gain.
    brightness = np.array([0.2, 0.2, 0.2, 0.0081, 0.0079, 0.005, 0.3])
    expected = [True, True, True, True, False, False, True]
    assert lit_samples(brightness, config=config).tolist() == expected
    assert lit_samples(4.0 * brightness, config=config).tolist() == expected
    assert lit_samples(brightness[:0], config=config).size == 0


def _grey_blade_frame():
    """A rendered elbow (lumen lower left) with a flat grey blade laid over the field's left side."""
    camera = EndoscopeCamera(width=320, height=240)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=20.0, yaw_deg=15.0), highlights=0, seed=1)
    h, w = rendering.field_mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    ux, uy = math.cos(math.radians(200.0)), math.sin(math.radians(200.0))
    along = (xx - w / 2) * ux + (yy - h / 2) * uy
    across = np.abs(-(xx - w / 2) * uy + (yy - h / 2) * ux)
    blade = (across < 0.4 * h / 2) & (along > 0.0) & rendering.field_mask
    image = rendering.image.copy()
    image[blade] = 30  # grey: equal channels, darker than the walls, lit against the near-black lumen
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg)))
    return estimator(image), blade, rendering, camera


def test_a_grey_blade_next_to_the_lumen_is_not_the_lumen_with_the_gate():
    # Without the near-black gate (lit_penalty 0; the default is 0.5) the lumen point lies on the blade,
    # 34 deg off the true lumen ray (measured); with bench_nav's split-A setting it is off the blade,
    # 12 deg off (the frame without the blade: 13).
    result, blade, rendering, camera = _grey_blade_frame()
    fx, fy, _, _ = camera.intrinsics
    h, w = blade.shape

    def on_blade_and_angle(config):
        command = Navigator(config).update(result, frame=0, timestamp_ns=0)
        row = round(command.lumen_y * h / 2 + (h - 1) / 2)
        col = round(command.lumen_x * w / 2 + (w - 1) / 2)
        ray = np.array([command.lumen_x * w / (2 * fx), command.lumen_y * h / (2 * fy), 1.0])
        angle = math.degrees(math.acos(float(ray @ np.array(rendering.lumen_dir) / np.linalg.norm(ray))))
        return bool(blade[row, col]), angle

    on_blade, angle = on_blade_and_angle(NavConfig(lit_penalty=0.0))
    assert on_blade and angle > 25.0
    on_blade, angle = on_blade_and_angle(NavConfig(lit_penalty=0.5, lit_level=0.04))
    assert not on_blade and angle < 16.0
    assert NavConfig() == NavConfig(lit_penalty=0.5, lit_level=0.04)  # the default is the gate on
