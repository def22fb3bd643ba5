"""Tests of the near-light perspective model on rendered scenes and closed-form surfaces."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, PreprocessConfig, SFSConfig
from sfs.depth import DepthEstimator, normalize_depth
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.nearlight import apply_correction, coarse_grid, depth_near_light, falloff_log_depth
from sfs.paper import depth_paper
from sfs.preprocess import preprocess
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


def _pearson(depth: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    scored = mask & np.isfinite(truth) & np.isfinite(depth)
    return float(np.corrcoef(depth[scored], truth[scored])[0, 1])


def _rendered(pose: TipPose, *, gamma: float = 1.0, beam_sigma_deg: float | None = 60.0, highlights: int = 3):
    camera = EndoscopeCamera(width=160, height=120, gamma=gamma, beam_sigma_deg=beam_sigma_deg)
    rendering = render_elbow(ElbowScene(), camera, pose, highlights=highlights, seed=1)
    pre = preprocess(rendering.image, PreprocessConfig(), CameraConfig(gamma=gamma))
    return rendering, pre


def _near_light(rendering, pre, **kwargs) -> np.ndarray:
    fx, fy, cx, cy = rendering.intrinsics
    return depth_near_light(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, **kwargs)


def _plane(shape=(96, 128), *, normal=(0.0, 0.0, 1.0), distance=20.0, f=64.0):
    """Brightness of a plane n.P = d under a light at the camera: E = d / r^3, and its z-depth."""
    height, width = shape
    cx, cy = (width - 1) / 2, (height - 1) / 2
    a = (np.arange(width) - cx)[None, :] / f
    b = (np.arange(height) - cy)[:, None] / f
    n = np.asarray(normal) / np.linalg.norm(normal)
    depth = distance / (n[0] * a + n[1] * b + n[2])
    r = depth * np.sqrt(1 + a * a + b * b)
    # cos(incidence) = d / r for a light at the origin; albedo 300 keeps E in [0, 1].
    brightness = (300.0 * distance / r**3).astype(np.float32)
    return brightness, depth, (f, f, cx, cy)


@pytest.mark.parametrize("pose", [TipPose(s_mm=10.0), TipPose(s_mm=30.0, offset_mm=(1.5, -1.0), yaw_deg=6.0,
                                                                  pitch_deg=4.0)])
def test_near_light_beats_the_paper_model_on_a_perspective_scene(pose):
    rendering, pre = _rendered(pose)
    near = _pearson(_near_light(rendering, pre), rendering.depth, pre.valid_mask)
    paper = _pearson(depth_paper(pre.brightness, pre.valid_mask, max_slant_deg=80.0, integrator="dct"),
                     rendering.depth, pre.valid_mask)
    # Bounds from renders of the default elbow (measured near-light 0.977-0.978, paper 0.81-0.87).
    assert near >= 0.96
    assert near >= paper + 0.08


def test_refinement_improves_on_the_falloff_cue():
    rendering, pre = _rendered(TipPose(s_mm=30.0, offset_mm=(1.5, -1.0), yaw_deg=6.0, pitch_deg=4.0))
    falloff = _pearson(_near_light(rendering, pre, iterations=0), rendering.depth, pre.valid_mask)
    refined = _pearson(_near_light(rendering, pre), rendering.depth, pre.valid_mask)
    # Measured 0.925 -> 0.977: the cos(theta) term of eq. (1) is what the falloff cue lacks.
    assert refined >= falloff + 0.03


def test_gamma_encoded_frame_after_linearization():
    rendering, pre = _rendered(TipPose(s_mm=10.0), gamma=2.2)
    # Bound: measured 0.97 on this gamma-2.2 render once preprocess removes the gamma.
    assert _pearson(_near_light(rendering, pre), rendering.depth, pre.valid_mask) >= 0.95


def test_known_beam_profile_is_divided_out():
    rendering, pre = _rendered(TipPose(s_mm=10.0), beam_sigma_deg=30.0, highlights=0)
    ignored = _pearson(_near_light(rendering, pre), rendering.depth, pre.valid_mask)
    known = _pearson(_near_light(rendering, pre, beam_sigma_deg=30.0), rendering.depth, pre.valid_mask)
    # Measured 0.975 -> 0.979 on a 30-degree beam.
    assert known > ignored + 0.002


def test_falloff_cue_is_exact_for_a_wall_facing_the_camera():
    brightness, depth, (fx, fy, cx, cy) = _plane()
    valid = np.ones(brightness.shape, bool)
    estimate = depth_near_light(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy)
    # A fronto-parallel plane has grad u = 0, so the correction of eq. (3) vanishes: constant depth.
    ratio = estimate / depth
    assert ratio.std() / ratio.mean() < 1e-5


def test_tilted_plane_is_recovered_better_than_by_the_falloff_cue():
    brightness, depth, (fx, fy, cx, cy) = _plane(normal=(0.5, -0.3, 1.0))
    valid = np.ones(brightness.shape, bool)
    # The far side of this plane is darker than the default floor: lower it so eq. (1) holds everywhere.
    refined = depth_near_light(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4)
    falloff = depth_near_light(brightness, valid, fx=fx, fy=fy, cx=cx, cy=cy, iterations=0, min_brightness=1e-4)
    def relative_error(estimate: np.ndarray) -> float:
        ratio = estimate / depth
        return float(ratio.std() / ratio.mean())

    # Measured 18.6 % -> 9.8 %: the truncated iteration (3 steps of 0.15) applies part of the correction.
    assert relative_error(refined) < 0.7 * relative_error(falloff)
    assert relative_error(refined) < 0.11


def test_albedo_only_scales_the_depth():
    rendering, pre = _rendered(TipPose(s_mm=30.0), highlights=0)
    fx, fy, cx, cy = rendering.intrinsics
    bright = depth_near_light(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4)
    dim = depth_near_light(0.5 * pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=1e-4)
    # E -> E / 2 is rho -> rho / 2: z scales by sqrt(2) exactly (eq. 3), everywhere.
    valid = pre.valid_mask & (pre.brightness > 2e-4)
    np.testing.assert_allclose(dim[valid] / bright[valid], np.sqrt(2.0), rtol=1e-4)


def test_pixels_outside_the_valid_mask_do_not_matter():
    rendering, pre = _rendered(TipPose(s_mm=10.0))
    fx, fy, cx, cy = rendering.intrinsics
    first = depth_near_light(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy)
    scrambled = pre.brightness.copy()
    invalid = ~pre.valid_mask
    scrambled[invalid] = np.random.default_rng(0).uniform(0.0, 1.0, int(invalid.sum()))
    second = depth_near_light(scrambled, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy)
    np.testing.assert_allclose(second[pre.valid_mask], first[pre.valid_mask], rtol=1e-5)


def test_wide_frames_use_the_coarse_correction_grid_consistently():
    camera = EndoscopeCamera(width=640, height=480)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=30.0), seed=1)
    pre = preprocess(rendering.image, PreprocessConfig(), CameraConfig())
    near = _pearson(_near_light(rendering, pre), rendering.depth, pre.valid_mask)
    falloff = _pearson(_near_light(rendering, pre, iterations=0), rendering.depth, pre.valid_mask)
    assert near >= 0.96 and near > falloff


def test_coarse_grid_averages_only_valid_pixels():
    brightness = np.full((48, 64), 0.4, np.float32)
    valid = np.ones((48, 64), bool)
    valid[:, :20] = False
    brightness[~valid] = 0.0
    small, valid_small, (fx, fy, cx, cy) = coarse_grid(brightness, valid, 16, fx=32.0, fy=32.0, cx=31.5, cy=23.5)
    # Blank pixels must not darken the edge of the valid region: every coarse pixel with data is 0.4.
    np.testing.assert_allclose(small[valid_small], 0.4, rtol=1e-6)
    assert small.shape == (12, 16) and not valid_small[:, :4].any() and valid_small[:, 6:].all()
    # Pixel centres map as (c + 0.5) * s - 0.5: the image centre stays the centre.
    assert (fx, fy, cx, cy) == (8.0, 8.0, 7.5, 5.5)


def test_correction_is_extended_past_the_valid_region():
    g = np.zeros((6, 8), np.float32)
    correction = np.zeros((6, 8), np.float32)
    known = np.zeros((6, 8), bool)
    known[:, :4] = True
    correction[known] = 0.3
    # Unknown pixels take the nearest known correction, not 0.
    np.testing.assert_allclose(apply_correction(g, correction, known), np.exp(0.3), rtol=1e-6)


def test_registered_as_the_near_light_model():
    rendering, _ = _rendered(TipPose(s_mm=30.0))
    fx, fy, cx, cy = rendering.intrinsics
    config = SFSConfig(model="near-light", camera=CameraConfig(intrinsics=(fx, fy, cx, cy)))
    result = DepthEstimator(config)(rendering.image)
    assert _pearson(result.depth, rendering.depth, result.valid_mask) >= 0.96


def test_falloff_log_depth_matches_its_formula():
    brightness = np.full((8, 10), 0.25, np.float32)
    g, a, b = falloff_log_depth(brightness, fx=5.0, fy=4.0, cx=4.5, cy=3.5)
    expected = -0.5 * np.log(0.25) - 0.75 * np.log(1 + a**2 + b**2)
    np.testing.assert_allclose(g, expected, rtol=1e-6)
    assert a.shape == (1, 10) and b.shape == (8, 1)


_GOOD = dict(fx=50.0, fy=50.0, cx=15.5, cy=11.5)


@pytest.mark.parametrize(("brightness", "valid"), [
    (np.zeros((24, 32, 3), np.float32), np.ones((24, 32), bool)),
    (np.zeros((24, 32), np.float32), np.ones((24, 30), bool)),
])
def test_bad_shapes_are_rejected(brightness, valid):
    with pytest.raises(ImageFormatError):
        depth_near_light(brightness, valid, **_GOOD)


@pytest.mark.parametrize("kwargs", [
    {"iterations": -1},
    {"iterations": 2.5},
    {"relaxation": 0.0},
    {"smoothing_px": -1.0},
    {"correction_width": 8},
    {"beam_sigma_deg": 0.0},
    {"min_brightness": 0.0},
    {"fx": 0.0},
])
def test_bad_parameters_are_rejected(kwargs):
    arguments = {**_GOOD, **kwargs}
    with pytest.raises(SFSConfigError):
        depth_near_light(np.full((24, 32), 0.5, np.float32), np.ones((24, 32), bool), **arguments)


def _literal_iteration(brightness: np.ndarray, valid: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                       min_brightness: float, iterations: int = 3, relaxation: float = 0.15,
                       smoothing_px: float = 1.0) -> np.ndarray:
    """Eq. (3) and the relaxed iteration written out plainly (float64, np.log, one-sided differences at edges)."""
    height, width = brightness.shape
    a = (np.arange(width) - cx)[None, :] / fx
    b = (np.arange(height) - cy)[:, None] / fy
    g = -0.5 * np.log(np.maximum(brightness, min_brightness)) - 0.75 * np.log(1.0 + a * a + b * b)
    weight = valid.astype(np.float64)
    blurred_weight = np.maximum(cv2.GaussianBlur(weight, (0, 0), smoothing_px), 1e-6)

    def derivative(u: np.ndarray, axis: int) -> np.ndarray:
        # Mean of the differences to valid neighbours along the axis (0 without any).
        u, ok = np.moveaxis(u, axis, -1), np.moveaxis(valid, axis, -1)
        step = np.diff(u, axis=-1) * (ok[..., 1:] & ok[..., :-1])
        pair = (ok[..., 1:] & ok[..., :-1]).astype(np.float64)
        total, count = np.zeros_like(u), np.zeros_like(u)
        total[..., :-1] += step
        total[..., 1:] += step
        count[..., :-1] += pair
        count[..., 1:] += pair
        return np.moveaxis(total / np.maximum(count, 1.0), -1, axis)

    correction = np.zeros_like(g)
    for _ in range(iterations):
        u = cv2.GaussianBlur((g + correction) * weight, (0, 0), smoothing_px) / blurred_weight
        p, q = fx * derivative(u, 1), fy * derivative(u, 0)
        new = -0.25 * np.log(p * p + q * q + (1 + a * p + b * q) ** 2)
        correction = (1 - relaxation) * correction + relaxation * new
    return np.exp(g + correction)


@pytest.mark.parametrize("size", [(320, 240), (640, 480)])
def test_fast_iteration_matches_the_literal_formula(size):
    # The in-place float32 iteration (cv2.log / cv2.exp, flat differences) against eq. (3)
    # written out in float64: measured max |difference| of the normalized depth 6e-6 at
    # 320x240 and 2.2e-5 at 640x480; bound 1e-4, a thousandth of a contour level at 10 levels.
    camera = EndoscopeCamera(width=size[0], height=size[1])
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=12.0), highlights=6, seed=2)
    pre = preprocess(rendering.image, PreprocessConfig(), CameraConfig())
    fx, fy, cx, cy = rendering.intrinsics
    fast = depth_near_light(pre.brightness, pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy, min_brightness=0.02,
                            correction_width=size[0])
    literal = _literal_iteration(pre.brightness.astype(np.float64), pre.valid_mask, fx=fx, fy=fy, cx=cx, cy=cy,
                                 min_brightness=0.02)
    difference = normalize_depth(fast, pre.valid_mask) - normalize_depth(literal, pre.valid_mask)
    assert np.nanmax(np.abs(difference)) <= 1e-4
