"""The paper's SFS model (sfs.paper) on orthographic, frontally lit Lambertian scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.ndimage

from sfs.config import PreprocessConfig, SFSConfig
from sfs.depth import estimate_depth
from sfs.paper import depth_paper, max_brightness, surface_gradients
from tests.sfs.scenes import Scene, fitted_pearson, sphere, to_uint8

NO_STOP = PreprocessConfig(field_stop=False)


def _convex_cap(seed: int, height: int = 128, width: int = 160) -> Scene:
    """A random ellipsoidal cap (axes, rotation, centre, height from ``seed``) with a smooth
    3 % perturbation, frontally lit.  Convex: the paper's tilt rule holds (see below)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:height, :width].astype(np.float64)
    a, b = rng.uniform(40, 70, 2)
    angle = rng.uniform(0, np.pi)
    cx, cy = width / 2 + rng.uniform(-10, 10), height / 2 + rng.uniform(-10, 10)
    u = (x - cx) * np.cos(angle) + (y - cy) * np.sin(angle)
    v = -(x - cx) * np.sin(angle) + (y - cy) * np.cos(angle)
    radial = (u / a) ** 2 + (v / b) ** 2
    mask = radial < 1.0
    peak = 40.0 * rng.uniform(0.6, 1.2)
    bump = scipy.ndimage.gaussian_filter(rng.standard_normal((height, width)), 12)
    h = peak * np.sqrt(np.clip(1.0 - radial, 0.0, None)) + mask * 0.03 * peak * bump / bump.std()
    h_y, h_x = np.gradient(h)
    brightness = np.where(mask, 1.0 / np.sqrt(1.0 + h_x**2 + h_y**2), 0.0)
    return Scene(brightness.astype(np.float32), (-h).astype(np.float32), mask)


@pytest.mark.parametrize("integrator", ["dct", "dft"])
def test_sphere_shape_is_recovered(integrator):
    scene = sphere()
    config = SFSConfig(model="paper", integrator=integrator, preprocess=NO_STOP)
    result = estimate_depth(to_uint8(scene.brightness), config)
    # Measured r = 0.999 (dct) and 0.999 (dft) on the 8-bit image.
    assert fitted_pearson(result.depth, scene.depth, result.valid_mask) > 0.99


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_convex_surfaces_are_recovered(seed):
    # The tilt rule (grad z along -grad E) needs the slope to grow away from the nearest
    # point, true for convex caps; frontal light cannot tell a bump from a dip (E depends
    # on |grad z| only), so on a general random surface no tilt rule can work.
    scene = _convex_cap(seed)
    result = estimate_depth(to_uint8(scene.brightness), SFSConfig(model="paper", preprocess=NO_STOP))
    mask = result.valid_mask & scene.mask
    # Measured r = 0.990..0.995 over these seeds.
    assert fitted_pearson(result.depth, scene.depth, mask) > 0.98


def test_sphere_centre_is_nearest():
    # The sign convention: brighter is nearer, "the further the object, the darker".
    scene = sphere()
    result = estimate_depth(to_uint8(scene.brightness), SFSConfig(model="paper", preprocess=NO_STOP))
    centre = result.depth[55:65, 75:85]
    rim = result.depth[scene.mask & (scene.brightness < 0.3)]
    assert np.nanmax(centre) < np.nanmin(rim)


def test_gradient_points_down_the_brightness():
    # Eq. 4-5 with departure 3: (p, q) is antiparallel to grad E and |(p, q)| = tan(phi).
    x = np.linspace(0.2, 0.9, 64, dtype=np.float32)
    brightness = np.tile(x, (16, 1))  # brighter to the right
    p, q = surface_gradients(brightness, np.ones(brightness.shape, bool), max_slant_deg=80.0)
    e_max = max_brightness(brightness, np.ones(brightness.shape, bool))
    cos_slant = np.clip(brightness[:, :-1] / e_max, math.cos(math.radians(80.0)), 1.0)
    expected = -np.sqrt(1.0 - cos_slant**2) / cos_slant
    assert np.allclose(p[:, :-1], expected, atol=1e-5)
    assert np.abs(q).max() == 0.0


def test_uniform_image_gives_a_flat_depth():
    brightness = np.full((32, 32), 0.6, np.float32)
    depth = depth_paper(brightness, np.ones((32, 32), bool), max_slant_deg=80.0, integrator="dct")
    assert np.abs(depth).max() == 0.0


def test_slant_clamp_keeps_gradients_finite():
    brightness = np.linspace(0.0, 1.0, 32 * 32, dtype=np.float32).reshape(32, 32)
    p, q = surface_gradients(brightness, np.ones((32, 32), bool), max_slant_deg=60.0)
    assert np.isfinite(p).all() and np.isfinite(q).all()
    # |grad z| never exceeds tan(max_slant).
    assert np.hypot(p, q).max() <= math.tan(math.radians(60.0)) + 1e-5


def test_invalid_pixels_contribute_no_gradient():
    scene = sphere()
    valid = scene.mask
    p, q = surface_gradients(scene.brightness, valid, max_slant_deg=80.0)
    outside = ~scipy.ndimage.binary_dilation(valid)
    assert np.abs(p[outside]).max() == 0.0 and np.abs(q[outside]).max() == 0.0


def test_no_valid_pixel_gives_zero_gradients():
    brightness = np.zeros((16, 16), np.float32)
    p, q = surface_gradients(brightness, np.zeros((16, 16), bool), max_slant_deg=80.0)
    assert not p.any() and not q.any()


def test_emax_ignores_a_few_leftover_highlights():
    # Departure 4: a 0.3 % patch of saturated pixels must not set Emax.
    brightness = np.full((64, 64), 0.5, np.float32)
    brightness[:3, :3] = 1.0
    assert max_brightness(brightness, np.ones((64, 64), bool)) == pytest.approx(0.5)
