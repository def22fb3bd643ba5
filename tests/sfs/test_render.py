"""Tests of the oral-elbow renderer against closed-form geometry and photometry."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from sfs.errors import SFSConfigError
from sfs.render import (
    ElbowScene,
    EndoscopeCamera,
    RimShadow,
    TipPose,
    ToolBar,
    elbow_path,
    occlude,
    render_elbow,
    render_orthographic,
)

# A tube so long that every ray from the first 50 mm hits its first straight run.
LONG_STRAIGHT = ElbowScene(straight_mm=400.0)
QUIET = dict(noise_sigma=0.0, field_stop="none")


def _rays(camera: EndoscopeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ray directions with z = 1, shape (H, W) each for x and y."""
    fx, fy, cx, cy = camera.intrinsics
    y, x = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
    return (x - cx) / fx, (y - cy) / fy


def _straight_tube_depth(scene: ElbowScene, offset: tuple[float, float], rx: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """z-depth to an elliptic cylinder along the optical axis: root of ((ox + t rx)/a)^2 + ((oy + t ry)/b)^2 = 1."""
    a, b = scene.semi_axes_mm
    ox, oy = offset
    quad = (rx / a) ** 2 + (ry / b) ** 2
    half_lin = ox * rx / a**2 + oy * ry / b**2
    const = (ox / a) ** 2 + (oy / b) ** 2 - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.sqrt(half_lin**2 - quad * const) - half_lin) / quad


def test_depth_matches_analytic_straight_tube_intersection():
    camera = EndoscopeCamera(width=96, height=72, **QUIET)
    offset = (2.5, -1.5)
    rendering = render_elbow(LONG_STRAIGHT, camera, TipPose(s_mm=10.0, offset_mm=offset))
    expected = _straight_tube_depth(LONG_STRAIGHT, offset, *_rays(camera))
    scored = expected < 300.0  # rays ending well inside the straight run
    assert scored.mean() > 0.99
    # Bound: float32 storage of depths up to 300 mm.
    np.testing.assert_allclose(rendering.depth[scored], expected[scored], rtol=2e-6, atol=1e-4)


def test_distance_is_depth_times_ray_length():
    camera = EndoscopeCamera(width=64, height=48, **QUIET)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=30.0))
    rx, ry = _rays(camera)
    np.testing.assert_allclose(rendering.distance, rendering.depth * np.sqrt(1 + rx**2 + ry**2), rtol=1e-5)


def _rho_nearest(scene: ElbowScene, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Section radius of world points (N, 3) around the nearest centreline point, and "past the open end".

    For the default 90-degree bend toward +y, written from the definition (nearest of the three
    centreline parts, elliptical section around it), not from the renderer's plane split.
    """
    a, b = scene.semi_axes_mm
    radius, l1 = scene.bend_radius_mm, scene.straight_mm
    x, y, z = points.T
    # First run along +z: section (x, y).
    t1 = np.minimum(z, l1)
    d1 = x**2 + y**2 + (z - t1) ** 2
    rho1 = np.hypot(x / a, y / b)
    # Bend around the centre (0, R, l1), axis along x; the outer wall is at local -y.
    phi = np.clip(np.arctan2(z - l1, radius - y), 0.0, np.pi / 2)
    d2 = x**2 + (y - radius + radius * np.cos(phi)) ** 2 + (z - l1 - radius * np.sin(phi)) ** 2
    rho2 = np.hypot(x / a, (np.hypot(radius - y, z - l1) - radius) / b)
    # Exit run along +y from (0, R, l1 + R); local y is then -z.
    t3 = np.maximum(y - radius, 0.0)
    d3 = x**2 + (y - radius - t3) ** 2 + (z - l1 - radius) ** 2
    rho3 = np.hypot(x / a, (z - l1 - radius) / b)
    nearest = np.argmin(np.stack([d1, d2, d3]), axis=0)
    return np.choose(nearest, [rho1, rho2, rho3]), (nearest == 2) & (t3 > scene.exit_mm)


@pytest.mark.parametrize("s_mm", [35.0, 20.0])
def test_every_hit_lies_on_the_bent_wall(s_mm):
    scene = ElbowScene()
    camera = EndoscopeCamera(width=80, height=60, **QUIET)
    rendering = render_elbow(scene, camera, TipPose(s_mm=s_mm))
    rx, ry = _rays(camera)
    found = np.isfinite(rendering.depth)
    assert found.mean() > 0.95
    depth = rendering.depth[found].astype(np.float64)
    # At s <= straight_mm without yaw or pitch the camera frame is the world frame shifted along z.
    points = np.stack([rx[found] * depth, ry[found] * depth, depth + s_mm], axis=1)
    rho, _ = _rho_nearest(scene, points)
    # Bound: bisection to 1e-4 mm plus float32 depth, relative to semi-axes of ~10 mm.
    assert np.abs(rho - 1.0).max() < 2e-4


def test_hits_are_first_hits_against_fine_marching():
    scene = ElbowScene()
    camera = EndoscopeCamera(width=40, height=30, **QUIET)
    pose = TipPose(s_mm=35.0)
    rendering = render_elbow(scene, camera, pose)
    rx, ry = _rays(camera)
    rays = np.stack([rx, ry, np.ones_like(rx)], axis=-1).reshape(-1, 3)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    step = 0.05
    t = np.arange(0.0, 150.0, step)
    expected = np.full(len(rays), np.nan)
    for start in range(0, len(rays), 60):
        chunk = rays[start:start + 60]
        points = t[None, :, None] * chunk[:, None, :] + np.array([0.0, 0.0, pose.s_mm])
        rho, beyond = (v.reshape(len(chunk), len(t)) for v in _rho_nearest(scene, points.reshape(-1, 3)))
        for k in range(len(chunk)):
            stop = np.flatnonzero((rho[k] >= 1.0) | beyond[k])
            if stop.size and not beyond[k, stop[0]]:
                expected[start + k] = t[stop[0]]
    expected = expected.reshape(camera.height, camera.width)
    found = np.isfinite(expected)
    assert np.array_equal(found, np.isfinite(rendering.distance))
    # Bound: the marching step.
    assert np.abs(rendering.distance[found] - expected[found]).max() <= step + 1e-4


def test_inverse_square_law_at_normal_incidence():
    # Looking sideways (yaw 90) at the +x wall: the centre ray meets it along its normal.
    camera = EndoscopeCamera(width=31, height=31, hfov_deg=20.0, **QUIET)
    centre = []
    for offset_x, distance in ((3.0, 8.0), (-5.0, 16.0)):
        rendering = render_elbow(LONG_STRAIGHT, camera, TipPose(s_mm=50.0, offset_mm=(offset_x, 0.0), yaw_deg=90.0))
        assert rendering.distance[15, 15] == pytest.approx(distance, abs=1e-4)
        centre.append(float(rendering.radiance[15, 15]))
    # Doubling the distance quarters the radiance (beam and cosine are 1 on the axis); float32 bound.
    assert centre[1] / centre[0] == pytest.approx(0.25, rel=1e-5)
    assert centre[0] == pytest.approx(camera.light_power * LONG_STRAIGHT.albedo / 8.0**2, rel=1e-5)


def test_radiance_is_the_near_light_lambertian_equation():
    camera = EndoscopeCamera(width=64, height=48, light_offset_mm=(1.5, -1.0), beam_sigma_deg=40.0, **QUIET)
    offset = (1.0, 2.0)
    rendering = render_elbow(LONG_STRAIGHT, camera, TipPose(s_mm=10.0, offset_mm=offset))
    rx, ry = _rays(camera)
    depth = _straight_tube_depth(LONG_STRAIGHT, offset, rx, ry)
    a, b = LONG_STRAIGHT.semi_axes_mm
    point = np.stack([rx * depth, ry * depth, depth], axis=-1)  # camera frame = world frame shifted
    wall = point + np.array([offset[0], offset[1], 0.0])
    normal = -np.stack([wall[..., 0] / a**2, wall[..., 1] / b**2, np.zeros_like(depth)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    to_light = np.array([1.5, -1.0, 0.0]) - point
    r_light = np.linalg.norm(to_light, axis=-1)
    to_light /= r_light[..., None]
    off_axis = np.arccos(-to_light[..., 2])
    beam = np.exp(-0.5 * (off_axis / np.radians(40.0)) ** 2)
    cos_incidence = np.maximum((normal * to_light).sum(-1), 0.0)
    expected = camera.light_power * LONG_STRAIGHT.albedo * cos_incidence * beam / r_light**2
    scored = depth < 300.0
    np.testing.assert_allclose(rendering.radiance[scored], expected[scored], rtol=1e-4, atol=1e-7)


def test_gamma_encoding_round_trips_the_radiance():
    camera = EndoscopeCamera(width=64, height=48, gamma=2.2, color=False, **QUIET)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=5.0))
    lit = (rendering.radiance > 0.05) & (rendering.radiance < 0.95)
    assert lit.mean() > 0.3
    decoded = (rendering.image[lit] / 255.0) ** 2.2
    # Bound: half a grey level of quantization, through the derivative of the gamma curve.
    slope = 2.2 * (rendering.radiance[lit] ** (1 - 1 / 2.2))
    assert np.all(np.abs(decoded - rendering.radiance[lit]) <= slope * 0.5 / 255 + 1e-6)


def test_lumen_of_a_straight_tube_is_the_image_centre():
    scene = ElbowScene(bend_angle_deg=0.0, exit_mm=60.0)
    rendering = render_elbow(scene, EndoscopeCamera(width=64, height=48, **QUIET), TipPose(s_mm=10.0))
    assert rendering.lumen_xy == pytest.approx((0.0, 0.0), abs=1e-9)
    assert rendering.lumen_dir == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)


def test_lumen_follows_yaw_by_the_pinhole_projection():
    scene = ElbowScene(bend_angle_deg=0.0, exit_mm=60.0)
    camera = EndoscopeCamera(width=64, height=48, **QUIET)
    rendering = render_elbow(scene, camera, TipPose(s_mm=10.0, yaw_deg=20.0))
    # Turning the tip right (+x) moves the straight-ahead lumen left by f tan(yaw).
    expected_x = -math.tan(math.radians(20.0)) / math.tan(math.radians(camera.hfov_deg / 2))
    assert rendering.lumen_xy == pytest.approx((expected_x, 0.0), abs=1e-9)


@pytest.mark.parametrize(("bend_direction_deg", "axis"), [(90.0, 1), (0.0, 0), (180.0, 0), (270.0, 1)])
def test_lumen_lies_toward_the_bend(bend_direction_deg, axis):
    scene = ElbowScene(bend_direction_deg=bend_direction_deg)
    rendering = render_elbow(scene, EndoscopeCamera(width=64, height=48, **QUIET), TipPose(s_mm=20.0))
    toward = (math.cos(math.radians(bend_direction_deg)), math.sin(math.radians(bend_direction_deg)))
    assert rendering.lumen_xy is not None
    assert rendering.lumen_xy[axis] * toward[axis] > 0.2
    assert abs(rendering.lumen_xy[1 - axis]) < 1e-9


def test_lumen_is_none_when_looking_at_the_wall():
    rendering = render_elbow(LONG_STRAIGHT, EndoscopeCamera(width=32, height=24, **QUIET),
                             TipPose(s_mm=50.0, yaw_deg=90.0))
    assert rendering.lumen_xy is None
    assert rendering.lumen_dir[2] == pytest.approx(0.0, abs=1e-9)


def test_escaped_rays_of_the_open_end_are_nan_and_black():
    scene = ElbowScene(bend_angle_deg=0.0, exit_mm=30.0)
    rendering = render_elbow(scene, EndoscopeCamera(width=64, height=48, noise_sigma=0.0), TipPose(s_mm=10.0))
    escaped = rendering.field_mask & np.isnan(rendering.depth)
    assert escaped[24, 32]
    assert np.all(rendering.image[escaped] == 0)
    assert np.all(rendering.radiance[escaped] == 0)


@pytest.mark.parametrize("field_stop", ["circle", "crop"])
def test_field_stop_is_black_and_has_no_depth(field_stop):
    camera = EndoscopeCamera(width=64, height=48, noise_sigma=2.0, field_stop=field_stop)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0), highlights=20)
    outside = ~rendering.field_mask
    assert 0.1 < outside.mean() < 0.6
    assert np.all(rendering.image[outside] == 0)
    assert np.all(np.isnan(rendering.depth[outside]))
    assert not rendering.highlight_mask[outside].any()
    # Corners are outside, the centre inside.
    assert outside[0, 0] and outside[-1, -1] and rendering.field_mask[24, 32]


def test_no_field_stop_covers_the_frame():
    rendering = render_elbow(ElbowScene(), EndoscopeCamera(width=32, height=24, **QUIET), TipPose(s_mm=10.0))
    assert rendering.field_mask.all()


def test_highlights_are_marked_and_only_add_light():
    camera = EndoscopeCamera(width=80, height=60, color=False, **QUIET)
    plain = render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0))
    spotted = render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0), highlights=6)
    mask = spotted.highlight_mask
    assert mask.any() and not plain.highlight_mask.any()
    assert np.all(spotted.image.astype(int) >= plain.image.astype(int))
    assert spotted.image[mask].mean() > 1.3 * plain.image[mask].mean()
    np.testing.assert_array_equal(spotted.radiance, plain.radiance)


def test_saturated_highlights_clip_the_sensor():
    camera = EndoscopeCamera(width=80, height=60, **QUIET)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0), highlights=4, saturate=True)
    assert rendering.highlight_mask.any()
    assert np.all(rendering.image[rendering.highlight_mask] == 255)


def test_teeth_are_brighter_than_the_mucosa_around_them():
    camera = EndoscopeCamera(width=80, height=60, color=False, **QUIET)
    plain = render_elbow(ElbowScene(), camera, TipPose(s_mm=0.0))
    toothed = render_elbow(ElbowScene(), camera, TipPose(s_mm=0.0), teeth=4)
    teeth = toothed.teeth_mask
    assert teeth.any() and not plain.teeth_mask.any()
    # Teeth albedo 1 against mucosa 0.75, same geometry: the radiance ratio is exactly 1 / 0.75.
    np.testing.assert_allclose(toothed.radiance[teeth], plain.radiance[teeth] / 0.75, rtol=1e-5)


def test_albedo_texture_varies_the_radiance_by_its_amplitude():
    camera = EndoscopeCamera(width=80, height=60, **QUIET)
    plain = render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0))
    textured = render_elbow(ElbowScene(albedo_variation=0.3), camera, TipPose(s_mm=10.0))
    lit = plain.radiance > 0.01
    ratio = textured.radiance[lit] / plain.radiance[lit]
    assert 0.05 < ratio.std() < 0.3
    assert ratio.max() <= 1.0 / 0.75 + 1e-6


def test_same_seed_same_frame_other_seed_other_noise():
    camera = EndoscopeCamera(width=48, height=36, noise_sigma=3.0)
    pose = TipPose(s_mm=10.0)
    first = render_elbow(ElbowScene(), camera, pose, highlights=3, seed=7)
    again = render_elbow(ElbowScene(), camera, pose, highlights=3, seed=7)
    other = render_elbow(ElbowScene(), camera, pose, highlights=3, seed=8)
    np.testing.assert_array_equal(first.image, again.image)
    np.testing.assert_array_equal(first.highlight_mask, again.highlight_mask)
    assert not np.array_equal(first.image, other.image)


def test_noise_has_the_stated_sigma():
    quiet = render_elbow(ElbowScene(), EndoscopeCamera(width=96, height=72, color=False, **QUIET), TipPose(10.0))
    noisy = render_elbow(ElbowScene(), EndoscopeCamera(width=96, height=72, color=False, noise_sigma=4.0,
                                                       field_stop="none"), TipPose(10.0))
    mid = (quiet.image > 20) & (quiet.image < 235)
    residual = noisy.image[mid].astype(float) - quiet.image[mid]
    # Bound: 4 grey levels plus quantization, within sampling error of ~5000 pixels.
    assert residual.std() == pytest.approx(4.0, rel=0.08)


def test_color_image_is_reddish_with_the_radiance_as_luma():
    rendering = render_elbow(ElbowScene(), EndoscopeCamera(width=64, height=48, **QUIET), TipPose(s_mm=10.0))
    blue, green, red = (rendering.image[..., c].astype(float) for c in range(3))
    lit = (rendering.radiance > 0.05) & (red < 250)
    assert np.all(red[lit] > green[lit]) and np.all(green[lit] >= blue[lit])
    luma = (0.114 * blue + 0.587 * green + 0.299 * red) / 255.0
    assert np.abs(luma[lit] - rendering.radiance[lit]).max() < 1.5 / 255


def test_elbow_path_advances_and_stays_within_its_sway():
    scene = ElbowScene()
    poses = elbow_path(scene, 40, start_mm=5.0, end_mm=60.0, sway_mm=3.0, swing_deg=12.0, seed=3)
    s = np.array([p.s_mm for p in poses])
    assert len(poses) == 40 and s[0] == 5.0 and s[-1] == 60.0 and np.all(np.diff(s) > 0)
    offsets = np.array([p.offset_mm for p in poses])
    swings = np.array([(p.yaw_deg, p.pitch_deg) for p in poses])
    assert np.abs(offsets).max() <= 3.0 and np.abs(offsets).max() > 0.5
    assert np.abs(swings).max() <= 12.0 and np.abs(swings).max() > 2.0
    assert elbow_path(scene, 40, start_mm=5.0, end_mm=60.0, sway_mm=3.0, swing_deg=12.0, seed=3) == poses


def test_elbow_path_without_sway_follows_the_centreline():
    poses = elbow_path(ElbowScene(), 5, start_mm=0.0, end_mm=40.0)
    assert all(p.offset_mm == (0.0, 0.0) and p.yaw_deg == 0.0 and p.pitch_deg == 0.0 for p in poses)


def test_orthographic_sphere_matches_lamberts_law():
    light = (0.3, -0.2, 0.9)
    scene = render_orthographic("sphere", (64, 80), light=light, albedo=0.8)
    rows, cols = np.nonzero(scene.mask)
    radius = 0.45 * 64
    x, y = cols - 39.5, rows - 31.5
    normal = np.stack([x, y, scene.height[scene.mask]], axis=1) / radius  # exact sphere normals
    direction = np.array(light) / np.linalg.norm(light)
    expected = 0.8 * np.maximum(normal @ direction, 0.0)
    np.testing.assert_allclose(scene.image[scene.mask], expected, atol=1e-5)
    assert np.all(scene.image[~scene.mask] == 0)


@pytest.mark.parametrize("kind", ["sphere", "random"])
def test_orthographic_gradients_match_the_height(kind):
    scene = render_orthographic(kind, (96, 96), seed=4)
    gy, gx = np.gradient(scene.height.astype(np.float64))
    inner = scene.mask.copy()
    if kind == "sphere":
        inner = np.hypot(*np.mgrid[0:96, 0:96] - 47.5) < 0.8 * 0.45 * 96
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    # Bound: second-order central differences on slopes with curvature radius >= ~5 px.
    np.testing.assert_allclose(gx[inner], scene.p[inner], atol=0.03)
    np.testing.assert_allclose(gy[inner], scene.q[inner], atol=0.03)
    assert np.abs(scene.p[inner]).max() > 0.2


@pytest.mark.parametrize("kwargs", [
    {"semi_axes_mm": (0.0, 8.0)},
    {"straight_mm": -1.0},
    {"bend_radius_mm": 10.0},
    {"bend_angle_deg": 200.0},
    {"exit_mm": 0.0},
    {"albedo": 1.5},
    {"albedo_variation": 1.0},
])
def test_bad_scene_is_rejected(kwargs):
    with pytest.raises(SFSConfigError, match=re.escape(repr(next(iter(kwargs.values()))))):
        ElbowScene(**kwargs)


@pytest.mark.parametrize("kwargs", [
    {"width": 4},
    {"hfov_deg": 175.0},
    {"light_offset_mm": (float("nan"), 0.0)},
    {"beam_sigma_deg": 0.0},
    {"light_power": 0.0},
    {"gamma": 0.0},
    {"noise_sigma": -1.0},
    {"field_stop": "square"},
])
def test_bad_camera_is_rejected(kwargs):
    with pytest.raises(SFSConfigError):
        EndoscopeCamera(**kwargs)


@pytest.mark.parametrize(("pose", "kwargs"), [
    (TipPose(s_mm=-1.0), {}),
    (TipPose(s_mm=500.0), {}),
    (TipPose(s_mm=10.0, offset_mm=(10.5, 0.0)), {}),
    (TipPose(s_mm=10.0), {"highlights": -1}),
    (TipPose(s_mm=10.0), {"teeth": 13}),
])
def test_bad_render_request_is_rejected(pose, kwargs):
    with pytest.raises(SFSConfigError):
        render_elbow(ElbowScene(), EndoscopeCamera(width=16, height=12), pose, **kwargs)


@pytest.mark.parametrize("kwargs", [
    {"n_frames": 0, "start_mm": 0.0, "end_mm": 10.0},
    {"n_frames": 5, "start_mm": -1.0, "end_mm": 10.0},
    {"n_frames": 5, "start_mm": 0.0, "end_mm": 1e3},
    {"n_frames": 5, "start_mm": 0.0, "end_mm": 10.0, "sway_mm": 6.0},
    {"n_frames": 5, "start_mm": 0.0, "end_mm": 10.0, "swing_deg": 90.0},
])
def test_bad_path_is_rejected(kwargs):
    n_frames = kwargs.pop("n_frames")
    with pytest.raises(SFSConfigError):
        elbow_path(ElbowScene(), n_frames, **kwargs)


@pytest.mark.parametrize(("args", "kwargs"), [
    (("cube",), {}),
    (("sphere", (4, 64)), {}),
    (("sphere",), {"light": (0.0, 0.0, -1.0)}),
    (("sphere",), {"albedo": 0.0}),
])
def test_bad_orthographic_request_is_rejected(args, kwargs):
    with pytest.raises(SFSConfigError):
        render_orthographic(*args, **kwargs)


def test_occluders_darken_their_pixels_only():
    # A blade's rim shadow and an instrument laid over a rendering (issue #13's real-frame failure
    # modes): inside each, the image is multiplied by its darkness (the tool's axis gets its
    # specular line on top); elsewhere in the field it is unchanged; outside the field stays black.
    camera = EndoscopeCamera(width=160, height=120)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=5.0))
    image, field = rendering.image, rendering.field_mask
    shadow = RimShadow(angle_deg=90.0, span_deg=90.0, depth=0.2, darkness=0.1)
    tool = ToolBar(angle_deg=0.0, length=0.5, width=0.1, darkness=0.2, highlight=0.0)
    out, covered = occlude(image, field, (shadow, tool))
    rows, cols = np.nonzero(field)
    cy, cx, radius = rows.mean(), cols.mean(), np.sqrt(rows.size / np.pi)
    # Well inside the shadow (straight below the centre, 0.1 radius in from the rim) and the tool
    # (right of the centre, 0.25 radius in), and a pixel far from both (above the centre).
    below = (round(cy + 0.9 * radius), round(cx))
    right = (round(cy), round(cx + 0.75 * radius))
    above = (round(cy - 0.5 * radius), round(cx))
    assert covered[below] and covered[right] and not covered[above]
    assert np.allclose(out[below], np.rint(image[below] * 0.1), atol=1)
    assert np.allclose(out[right], np.rint(image[right] * 0.2), atol=1)
    assert np.array_equal(out[above], image[above])
    assert not out[~field].any()
    assert 0.02 < covered.sum() / field.sum() < 0.2


@pytest.mark.parametrize(("kind", "setting", "match"), [
    (RimShadow, {"depth": 1.5}, "depth"),
    (RimShadow, {"span_deg": 0.0}, "span_deg"),
    (RimShadow, {"darkness": -0.1}, "darkness"),
    (ToolBar, {"width": 0.0}, "width"),
    (ToolBar, {"length": 3.0}, "length"),
    (ToolBar, {"highlight": 300.0}, "highlight"),
])
def test_bad_occluder_is_rejected(kind, setting, match):
    with pytest.raises(SFSConfigError, match=match):
        kind(angle_deg=0.0, **setting)


def test_occlude_rejects_a_float_image():
    with pytest.raises(SFSConfigError, match="8-bit"):
        occlude(np.zeros((10, 10), np.float32), np.ones((10, 10), bool), (RimShadow(angle_deg=0.0),))
