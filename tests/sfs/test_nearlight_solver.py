"""Tests of the converged near-light solver (eq. 4 of sfs.nearlight_solver) on surfaces rendered with eq. (1)."""

from __future__ import annotations

import numpy as np
import pytest

from sfs.config import CameraConfig, PreprocessConfig
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.nearlight import depth_near_light
from sfs.nearlight_solver import depth_near_light_converged
from sfs.paper import depth_paper
from sfs.preprocess import preprocess
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

_SHAPE = (60, 80)
_F = 40.0
#: Eq. (3) itself: a vanishing smoothness term, run to convergence, at full resolution.  (The
#: default lambda = 3 leaves ~8 % error on a noise-free sphere; it was chosen on the noisy elbow renders.)
_EXACT = dict(smoothness=0.01, iterations=20, solve_width=_SHAPE[1])


def _rays(shape=_SHAPE, f=_F):
    height, width = shape
    cx, cy = (width - 1) / 2, (height - 1) / 2
    a = (np.arange(width) - cx)[None, :] / f
    b = (np.arange(height) - cy)[:, None] / f
    return a, b, (f, f, cx, cy)


def _plane(normal, distance=20.0):
    """A plane n.P = d lit from the camera: E = 300 d / r^3 (eq. 1, cos(theta) = d / r), and its z-depth."""
    a, b, intrinsics = _rays()
    n = np.asarray(normal) / np.linalg.norm(normal)
    depth = distance / (n[0] * a + n[1] * b + n[2])
    r = depth * np.sqrt(1 + a * a + b * b)
    return (300.0 * distance / r**3).astype(np.float32), depth, intrinsics


def _sphere(centre=(3.0, -2.0, 30.0), radius=14.0):
    """A ball seen from outside, lit from the camera with eq. (1); brightness, z-depth, mask, intrinsics."""
    a, b, intrinsics = _rays()
    rays = np.stack(np.broadcast_arrays(a, b, np.ones_like(a)), axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    c = np.asarray(centre)
    along = rays @ c
    discriminant = along**2 - (c @ c - radius**2)
    # Keep off the silhouette, where cos(theta) -> 0 and eq. (3)'s slopes are unbounded.
    mask = discriminant > (0.35 * radius) ** 2
    distance = along - np.sqrt(np.where(mask, discriminant, 0.0))
    points = distance[..., None] * rays
    normals = (points - c) / radius
    cos_incidence = np.einsum("...i,...i->...", normals, -rays)
    brightness = np.where(mask, 150.0 * cos_incidence / distance**2, 0.0).astype(np.float32)
    return brightness, np.where(mask, points[..., 2], np.nan), mask, intrinsics


def _relative_error(estimate, depth, mask=None):
    ratio = (estimate / depth)[mask] if mask is not None else estimate / depth
    return float(ratio.std() / ratio.mean())


def test_a_fronto_parallel_wall_is_a_fixed_point():
    brightness, depth, (fx, fy, cx, cy) = _plane((0.0, 0.0, 1.0))
    # At full resolution (no coarse grid, whose averaging of E bends g by ~3e-4):
    estimate = depth_near_light_converged(brightness, np.ones(_SHAPE, bool), fx=fx, fy=fy, cx=cx, cy=cy,
                                          solve_width=_SHAPE[1])
    # grad v = 0 gives W = 1 and R = 0 in eq. (3): the falloff cue is already the solution.
    assert _relative_error(estimate, depth) < 1e-5


def test_a_tilted_plane_is_recovered_where_the_truncated_iteration_is_not():
    brightness, depth, (fx, fy, cx, cy) = _plane((0.5, -0.3, 1.0))
    valid = np.ones(_SHAPE, bool)
    # The far side of this plane is darker than the default floor: lower it so eq. (1) holds everywhere.
    solved = depth_near_light_converged(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4,
                                        **_EXACT)
    truncated = depth_near_light(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4)
    falloff = depth_near_light(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4, iterations=0)
    # Measured: falloff 18.6 %, truncated 10.0 %, solved 0.19 % (one-sided differences at the border).
    assert _relative_error(solved, depth) < 0.005
    assert _relative_error(solved, depth) < 0.1 * _relative_error(truncated, depth)
    assert _relative_error(falloff, depth) > 0.15


def test_a_sphere_is_recovered_to_a_tight_bound():
    brightness, depth, mask, (fx, fy, cx, cy) = _sphere()
    solved = depth_near_light_converged(brightness, mask, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4, **_EXACT)
    truncated = depth_near_light(brightness, mask, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4)
    # Measured: falloff 13.0 %, truncated 5.7 %, solved 0.23 %.
    assert _relative_error(solved, depth, mask) < 0.005
    assert _relative_error(solved, depth, mask) < 0.1 * _relative_error(truncated, depth, mask)


def _pearson(depth, truth, mask):
    scored = mask & np.isfinite(truth) & np.isfinite(depth)
    return float(np.corrcoef(depth[scored], truth[scored])[0, 1])


def _rendered(pose, *, highlights=3):
    camera = EndoscopeCamera(width=160, height=120, beam_sigma_deg=60.0)
    rendering = render_elbow(ElbowScene(), camera, pose, highlights=highlights, seed=1)
    return rendering, preprocess(rendering.image, PreprocessConfig(), CameraConfig())


@pytest.mark.parametrize("pose", [TipPose(s_mm=10.0), TipPose(s_mm=30.0, offset_mm=(1.5, -1.0), yaw_deg=6.0,
                                                                  pitch_deg=4.0)])
def test_beats_the_paper_model_on_a_perspective_scene(pose):
    rendering, pre = _rendered(pose)
    fx, fy, cx, cy = rendering.intrinsics
    solved = _pearson(depth_near_light_converged(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy),
                      rendering.depth, pre.valid_mask)
    paper = _pearson(depth_paper(pre.brightness, pre.valid_mask, max_slant_deg=80.0, integrator="dct"),
                     rendering.depth, pre.valid_mask)
    # The paper model is orthographic with a distant light; this scene is neither.
    # Measured: solved 0.969 / 0.954, paper 0.875 / 0.813 (the truncated iteration 0.978 / 0.975).
    assert solved >= 0.95
    assert solved >= paper + 0.08


def test_albedo_only_scales_the_depth():
    rendering, pre = _rendered(TipPose(s_mm=30.0), highlights=0)
    fx, fy, cx, cy = rendering.intrinsics
    bright = depth_near_light_converged(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy,
                                        min_brightness=1e-4)
    dim = depth_near_light_converged(0.5 * pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy,
                                     min_brightness=1e-4)
    # E -> E / 2 shifts g by ln(2) / 2 and leaves R(v) - R(g) and eq. (4) unchanged: z scales by sqrt(2).
    np.testing.assert_allclose(dim[pre.valid_mask] / bright[pre.valid_mask], np.sqrt(2.0), rtol=1e-4)


def test_no_iteration_is_the_falloff_cue():
    rendering, pre = _rendered(TipPose(s_mm=10.0))
    fx, fy, cx, cy = rendering.intrinsics
    solved = depth_near_light_converged(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, iterations=0)
    falloff = depth_near_light(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, iterations=0)
    np.testing.assert_array_equal(solved, falloff)


_GOOD = dict(fx=50.0, fy=50.0, cx=15.5, cy=11.5)


@pytest.mark.parametrize(("brightness", "valid"), [
    (np.zeros((24, 32, 3), np.float32), np.ones((24, 32), bool)),
    (np.zeros((24, 32), np.float32), np.ones((24, 30), bool)),
])
def test_bad_shapes_are_rejected(brightness, valid):
    with pytest.raises(ImageFormatError):
        depth_near_light_converged(brightness, valid, **_GOOD)


@pytest.mark.parametrize("kwargs", [
    {"iterations": -1},
    {"iterations": 2.5},
    {"smoothness": 0.0},
    {"robust_scale": 0.0},
    {"solve_width": 8},
    {"beam_sigma_deg": 0.0},
    {"min_brightness": 0.0},
    {"fx": 0.0},
])
def test_bad_parameters_are_rejected(kwargs):
    with pytest.raises(SFSConfigError):
        depth_near_light_converged(np.full((24, 32), 0.5, np.float32), np.ones((24, 32), bool),
                                   **{**_GOOD, **kwargs})
