"""Tests of the albedo low-pass before the near-light model (sfs.albedo) on rendered scenes and invariants."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from sfs.albedo import ALBEDO_SIGMA, model_near_light_smooth, smooth_albedo
from sfs.config import CameraConfig, SFSConfig
from sfs.cues import ray_cosine
from sfs.depth import ModelContext
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.nearlight import model_near_light
from sfs.preprocess import preprocess, to_gray
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

_POSE = TipPose(s_mm=30.0, offset_mm=(1.5, -1.0), yaw_deg=6.0, pitch_deg=4.0)


def _pearson(depth: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    scored = mask & np.isfinite(truth) & np.isfinite(depth)
    return float(np.corrcoef(depth[scored], truth[scored])[0, 1])


def _pearson_at(model, rendering, work_size: tuple[int, int]) -> float:
    """Pearson r against the render's truth of ``model`` run at ``work_size`` (width, height), the depth resized
    back to the render's size the way sfs.depth.DepthEstimator does."""
    height, width = rendering.depth.shape
    config = SFSConfig(camera=CameraConfig(intrinsics=rendering.intrinsics))
    image = rendering.image
    if work_size != (width, height):
        image = cv2.resize(to_gray(image), work_size, interpolation=cv2.INTER_AREA)
    pre = preprocess(image, config.preprocess, config.camera)
    fx, fy, cx, cy = config.camera.pinhole(work_size[1], work_size[0], scale=work_size[0] / width)
    context = ModelContext(fx, fy, cx, cy, ray_cosine=ray_cosine(pre.brightness.shape, fx=fx, fy=fy, cx=cx, cy=cy))
    depth = np.where(pre.valid_mask, model(pre, config, context), np.nan).astype(np.float32)
    depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_LINEAR)
    return _pearson(depth, rendering.depth, np.isfinite(depth))


def _both_models(albedo_variation: float) -> tuple[float, float]:
    """Pearson r of the near-light model without and with the albedo low-pass on one 320x240 render."""
    scene = replace(ElbowScene(), albedo_variation=albedo_variation)
    rendering = render_elbow(scene, EndoscopeCamera(width=320, height=240), _POSE, seed=1)
    return _pearson_at(model_near_light, rendering, (320, 240)), _pearson_at(model_near_light_smooth, rendering,
                                                                               (320, 240))


def test_low_pass_recovers_depth_on_textured_mucosa():
    plain, smoothed = _both_models(0.4)
    # Measured 0.921 -> 0.945: vessel lines and albedo waves read as depth without the low-pass.
    assert smoothed >= 0.935
    assert smoothed >= plain + 0.015


def test_low_pass_costs_nothing_on_constant_albedo():
    plain, smoothed = _both_models(0.0)
    # Measured 0.973 -> 0.979 (the low-pass also damps sensor noise); the curvature bias is small.
    assert smoothed >= 0.97
    assert smoothed >= plain - 0.005


def test_same_accuracy_at_full_size_and_at_half_the_working_size():
    rendering = render_elbow(replace(ElbowScene(), albedo_variation=0.4), EndoscopeCamera(width=640, height=480),
                             _POSE, seed=1)
    full = _pearson_at(model_near_light_smooth, rendering, (640, 480))
    reduced = _pearson_at(model_near_light_smooth, rendering, (320, 240))
    # Measured 0.9467 and 0.9468: the width follows the focal length.  A fixed 2 px (the same
    # setting in pixels) measured 0.936 at full size, 0.947 at 320x240.
    assert abs(full - reduced) <= 0.004
    assert full >= 0.94


def _texture(height: int, width: int) -> np.ndarray:
    """Mid-grey plus 12 plane waves of 8-24 px wavelength (fixed seed), float32."""
    rng = np.random.default_rng(3)
    y, x = np.mgrid[:height, :width].astype(np.float32)
    brightness = np.full((height, width), 0.4, np.float32)
    for _ in range(12):
        wavelength, angle, phase = rng.uniform(8.0, 24.0), rng.uniform(0.0, np.pi), rng.uniform(0.0, 2 * np.pi)
        wave = np.cos(2 * np.pi * (x * np.cos(angle) + y * np.sin(angle)) / wavelength + phase)
        brightness += np.float32(0.02) * wave.astype(np.float32)
    return brightness


def test_smoothing_commutes_with_reducing_the_image():
    brightness = _texture(240, 320)
    half = cv2.resize(brightness, (160, 120), interpolation=cv2.INTER_AREA)
    reduced_after = cv2.resize(smooth_albedo(brightness, np.ones((240, 320), bool), fx=160.0, fy=160.0),
                               (160, 120), interpolation=cv2.INTER_AREA)
    reduced_before = smooth_albedo(half, np.ones((120, 160), bool), fx=80.0, fy=80.0)
    inner = (slice(10, -10), slice(10, -10))
    # Measured 4e-6 (texture amplitude after smoothing 0.11); the same sigma in pixels at both
    # sizes measured 0.06.
    np.testing.assert_allclose(reduced_before[inner], reduced_after[inner], atol=1e-3)


def test_each_axis_is_smoothed_by_its_own_focal_length():
    wavelength = 10.0
    x = np.arange(200, dtype=np.float32)
    brightness = np.tile(0.5 + 0.1 * np.cos(2 * np.pi * x / wavelength), (120, 1)).astype(np.float32)
    valid = np.ones(brightness.shape, bool)
    inner = (slice(30, -30), slice(30, -30))
    for fx, fy in ((160.0, 160.0), (160.0, 640.0), (320.0, 40.0)):
        smoothed = smooth_albedo(brightness, valid, fx=fx, fy=fy)
        amplitude = (smoothed[inner].max() - smoothed[inner].min()) / 2
        # A Gaussian of sigma_x = ALBEDO_SIGMA fx scales a wave along x by exp(-2 pi^2 sigma_x^2 / wavelength^2)
        # whatever fy is (the kernel is sampled, hence the tolerance).
        sigma_x = ALBEDO_SIGMA * fx
        np.testing.assert_allclose(amplitude, 0.1 * np.exp(-2 * np.pi**2 * sigma_x**2 / wavelength**2), rtol=0.02)


def test_orthographic_stand_in_camera_averages_the_whole_image():
    brightness = np.random.default_rng(0).random((64, 96), dtype=np.float32)
    smoothed = smooth_albedo(brightness, np.ones(brightness.shape, bool), fx=1e6, fy=1e6)
    # A focal length of 1e6 px asks for a Gaussian far wider than the image (capped at the image
    # size): the result is flat, its spread under 2 % of the input's (measured 0.02 %).
    assert np.ptp(smoothed) <= 0.02 * np.ptp(brightness)


def test_constant_brightness_stays_constant_up_to_the_field_edge():
    valid = np.zeros((60, 80), bool)
    valid[10:50, 15:70] = True
    brightness = np.where(valid, np.float32(0.4), np.float32(0.0))
    smoothed = smooth_albedo(brightness, valid, fx=200.0, fy=200.0, sigma=0.015)
    # Normalized convolution: the black outside the field must not darken its edge (float32 rounding only).
    np.testing.assert_allclose(smoothed[valid], 0.4, rtol=1e-5)


def test_linear_ramp_is_kept_away_from_the_border():
    y, x = np.mgrid[:64, :96].astype(np.float32)
    brightness = 0.2 + 0.004 * x + 0.002 * y
    smoothed = smooth_albedo(brightness, np.ones(brightness.shape, bool), fx=160.0, fy=160.0)
    # A symmetric kernel reproduces an affine function exactly (float32 rounding only).
    np.testing.assert_allclose(smoothed[10:-10, 10:-10], brightness[10:-10, 10:-10], atol=1e-5)


def test_zero_sigma_returns_a_float32_copy():
    brightness = np.linspace(0.0, 1.0, 48, dtype=np.float64).reshape(6, 8)
    smoothed = smooth_albedo(brightness, np.ones((6, 8), bool), fx=4.0, fy=4.0, sigma=0.0)
    assert smoothed.dtype == np.float32
    np.testing.assert_array_equal(smoothed, brightness.astype(np.float32))
    smoothed[0, 0] = 5.0
    assert brightness[0, 0] == 0.0


def test_negative_sigma_is_rejected():
    with pytest.raises(SFSConfigError, match=r"-0\.01"):
        smooth_albedo(np.zeros((8, 8), np.float32), np.ones((8, 8), bool), fx=8.0, fy=8.0, sigma=-0.01)


def test_nan_sigma_is_rejected():
    with pytest.raises(SFSConfigError, match="nan"):
        smooth_albedo(np.zeros((8, 8), np.float32), np.ones((8, 8), bool), fx=8.0, fy=8.0, sigma=float("nan"))


def test_zero_focal_length_is_rejected():
    with pytest.raises(SFSConfigError, match=r"fx .* got 0\.0"):
        smooth_albedo(np.zeros((8, 8), np.float32), np.ones((8, 8), bool), fx=0.0, fy=8.0)


def test_infinite_focal_length_is_rejected():
    with pytest.raises(SFSConfigError, match=r"fy .* got inf"):
        smooth_albedo(np.zeros((8, 8), np.float32), np.ones((8, 8), bool), fx=8.0, fy=float("inf"))


def test_mask_of_another_shape_is_rejected():
    with pytest.raises(ImageFormatError, match=r"\(8, 9\)"):
        smooth_albedo(np.zeros((8, 8), np.float32), np.ones((8, 9), bool), fx=8.0, fy=8.0)


def test_colour_brightness_is_rejected():
    with pytest.raises(ImageFormatError, match=r"\(8, 8, 3\)"):
        smooth_albedo(np.zeros((8, 8, 3), np.float32), np.ones((8, 8), bool), fx=8.0, fy=8.0)
