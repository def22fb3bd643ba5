"""The inverse-square-root cue (sfs.cues): exact where its physics holds."""

from __future__ import annotations

import numpy as np

from sfs.cues import depth_inverse_sqrt, ray_cosine
from tests.sfs.scenes import fitted_pearson

FX, FY, CX, CY = 100.0, 110.0, 39.5, 29.5


def test_ray_cosine_is_one_on_the_axis_and_matches_the_pinhole():
    cos_alpha = ray_cosine((60, 80), fx=FX, fy=FY, cx=CX, cy=CY)
    assert cos_alpha.dtype == np.float32
    assert cos_alpha.max() <= 1.0
    # Pixel (0, 0): ray (-CX / FX, -CY / FY, 1).
    expected = 1.0 / np.sqrt(1.0 + (CX / FX) ** 2 + (CY / FY) ** 2)
    assert abs(float(cos_alpha[0, 0]) - expected) < 1e-6


def test_exact_z_depth_when_every_point_faces_the_light():
    # A surface facing the light at the camera everywhere (incidence 0): E = albedo / r^2
    # exactly, so cos(alpha) / sqrt(E) is z-depth up to the scale sqrt(albedo).
    rng = np.random.default_rng(5)
    distance = 20.0 + 10.0 * rng.random((60, 80))
    cos_alpha = ray_cosine((60, 80), fx=FX, fy=FY, cx=CX, cy=CY)
    brightness = (0.7 * 100.0 / distance**2).astype(np.float32)
    z = distance * cos_alpha
    depth = depth_inverse_sqrt(brightness, cos_alpha)
    ratio = depth / z
    assert np.ptp(ratio) < 1e-5 * ratio.mean()
    assert fitted_pearson(depth, z, np.ones(z.shape, bool)) > 0.999999


def test_black_pixel_gives_a_finite_far_depth():
    cos_alpha = np.ones((8, 8), np.float32)
    brightness = np.full((8, 8), 0.5, np.float32)
    brightness[0, 0] = 0.0
    depth = depth_inverse_sqrt(brightness, cos_alpha)
    assert np.isfinite(depth).all()
    assert depth[0, 0] == depth.max()
