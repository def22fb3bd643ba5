"""The falloff calibration (sfs.flatfield) against white planes rendered with both renderers' light models.

The plane render (``_white_plane``): a white Lambertian plane across the optical axis at ``d`` mm, the
pixel ray ``(x, y, 1)`` meets it at ``P = d (x, y, 1)``; a point light at ``L = (ox, oy, 0)`` gives
``E = cos_i * beam(angle of P - L off the axis) / r^2 * vignetting(ray angle)``, ``r = |P - L|``,
``cos_i = d / r`` (no inter-reflection).  The torus renderer (benchmarks/torus_render.py): beam
``cos^m``, vignetting ``cos^4`` (Oren-Nayar with roughness 0 is Lambert); sfs/render.py: a Gaussian
beam in angle, no vignetting.  The true far-field falloff is the beam times the vignetting at the ray
angle: ``cos^(m+4)(theta)`` and ``exp(-theta^2 / (2 sigma^2))``.  The image is exposed to 0.9 on the
axis, gamma-encoded to 8 bits with 2.2 and linearized back, as a calibration reads a real frame.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from sfs.calibrate import flat_field_from_image
from sfs.camera import CameraConfig, ray_cosine
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.flatfield import FlatField, estimate_flat_field, white_plane_falloff
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow, render_white_plane

WIDTH, HEIGHT = 320, 240
GAMMA = 2.2


def _grid(hfov_deg: float):
    fx, fy, cx, cy = CameraConfig(hfov_deg=hfov_deg).pinhole(HEIGHT, WIDTH)
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    x, y = (cols - cx) / fx, (rows - cy) / fy
    field = (cols - cx) ** 2 + (rows - cy) ** 2 <= (0.95 * HEIGHT / 2) ** 2
    return (fx, fy, cx, cy), x, y, field


def _white_plane(hfov_deg, distance_mm, offset_mm, beam, vignetting):
    """(linear brightness as read back from 8 bits, field mask, intrinsics, the true F per pixel)."""
    pinhole, x, y, field = _grid(hfov_deg)
    dx, dy = x * distance_mm - offset_mm[0], y * distance_mm - offset_mm[1]
    r = np.sqrt(dx * dx + dy * dy + distance_mm ** 2)
    cos_i = distance_mm / r  # the plane's normal is the axis; so is the beam's axis: the same cosine
    cos_ray = 1.0 / np.sqrt(x * x + y * y + 1.0)
    irradiance = cos_i * beam(cos_i) / r ** 2 * vignetting(cos_ray)
    linear = 0.9 * irradiance / irradiance[round(pinhole[3]), round(pinhole[2])]
    encoded = np.clip(np.rint(255.0 * np.clip(linear, 0, 1) ** (1 / GAMMA)), 0, 255) * field
    true = beam(cos_ray) * vignetting(cos_ray)
    return (encoded / 255.0) ** GAMMA, field, pinhole, true


def _cos_power(m):
    return lambda c: c ** m


def _gaussian(sigma_deg):
    return lambda c: np.exp(-0.5 * (np.arccos(np.clip(c, -1, 1)) / math.radians(sigma_deg)) ** 2)


def _unit(c):
    return np.ones_like(c)


def _worst_error(flat: FlatField, pinhole, field, true) -> float:
    fx, fy, cx, cy = pinhole
    estimate = flat.image(ray_cosine((HEIGHT, WIDTH), fx=fx, fy=fy, cx=cx, cy=cy))
    return float(np.abs(estimate / true - 1.0)[field].max())


# (renderer, hfov, beam, vignetting): the torus's cos^m beam with cos^4 vignetting, sfs/render.py's Gaussian.
CAMERAS = [
    ("torus cos^0.5", 75.0, _cos_power(0.5), _cos_power(4)),
    ("torus cos^2", 90.0, _cos_power(2.0), _cos_power(4)),
    ("torus cos^4", 105.0, _cos_power(4.0), _cos_power(4)),
    ("render.py gaussian 40", 100.0, _gaussian(40.0), _unit),
    ("render.py gaussian 92", 115.0, _gaussian(92.0), _unit),
]


@pytest.mark.parametrize(("name", "hfov", "beam", "vignetting"), CAMERAS, ids=[c[0] for c in CAMERAS])
def test_light_at_lens_recovers_true_falloff(name, hfov, beam, vignetting):
    # The light at the lens: the calibration's model is exact, only 8-bit quantization is left.
    brightness, field, pinhole, true = _white_plane(hfov, 50.0, (0.0, 0.0), beam, vignetting)
    flat = estimate_flat_field(brightness, field, fx=pinhole[0], fy=pinhole[1], cx=pinhole[2], cy=pinhole[3],
                               distance_mm=50.0)
    assert _worst_error(flat, pinhole, field, true) < 0.01


@pytest.mark.parametrize(("name", "hfov", "beam", "vignetting"), CAMERAS, ids=[c[0] for c in CAMERAS])
def test_wrong_model_fails_the_bound(name, hfov, beam, vignetting):
    # The same plane read without the r^2 / cos_i term (the image taken for F) misses the true F by far
    # more than the bound above: the bound tells the plane's physics from none.
    brightness, field, pinhole, true = _white_plane(hfov, 50.0, (0.0, 0.0), beam, vignetting)
    fx, fy, cx, cy = pinhole
    # The estimator multiplies by r^3 / d: hand it the image divided by that, so it fits the image itself.
    image_as_f = brightness / white_plane_falloff(np.ones_like(brightness), fx=fx, fy=fy, cx=cx, cy=cy,
                                                  distance_mm=50.0)
    image_as_f *= brightness.max() / image_as_f.max()
    try:
        flat = estimate_flat_field(image_as_f, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=50.0)
    except SFSConfigError:  # cos^4: the image taken for F falls under MIN_FALLOFF, and is refused
        return
    assert _worst_error(flat, pinhole, field, true) > 0.3


def test_light_offset_known_or_far_plane():
    # The torus's strongest case (cos^4 beam 3 mm off the lens, 105 degrees).  The light off the lens
    # brightens one side of the plane and darkens the other; the radial profile averages most of it out
    # (nav15c's per-pixel read missed by 0.245 at 50 mm).  The offset given, or the plane further, leave less.
    beam, vignetting = _cos_power(4.0), _cos_power(4)
    brightness, field, pinhole, true = _white_plane(105.0, 50.0, (3.0, 0.0), beam, vignetting)
    fx, fy, cx, cy = pinhole
    assumed = estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=50.0)
    known = estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=50.0,
                                light_offset_mm=(3.0, 0.0))
    assumed_error, known_error = _worst_error(assumed, pinhole, field, true), _worst_error(known, pinhole, field, true)
    assert 0.03 < assumed_error < 0.07
    assert known_error < 0.7 * assumed_error
    brightness, field, pinhole, true = _white_plane(105.0, 200.0, (3.0, 0.0), beam, vignetting)
    far = estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=200.0)
    assert _worst_error(far, pinhole, field, true) < 0.01


def test_near_plane_needs_the_offset():
    # 10 mm away, 1.5 mm off: read with the light at the lens, one side of the plane is far brighter than
    # the other, no radial profile fits it, and the estimate is refused; the offset given, it is within 0.2.
    brightness, field, pinhole, true = _white_plane(105.0, 10.0, (1.5, 0.0), _cos_power(4.0), _cos_power(4))
    fx, fy, cx, cy = pinhole
    with pytest.raises(ImageFormatError, match="no uniform white plane"):
        estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=10.0)
    known = estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=10.0,
                                light_offset_mm=(1.5, 0.0))
    assert _worst_error(known, pinhole, field, true) < 0.2


def test_textured_image_is_no_white_plane():
    brightness, field, pinhole, _ = _white_plane(90.0, 50.0, (0.0, 0.0), _cos_power(2.0), _cos_power(4))
    texture = 0.5 + 0.5 * np.random.default_rng(3).random(brightness.shape)
    with pytest.raises(ImageFormatError, match="no uniform white plane"):
        estimate_flat_field(brightness * texture, field, fx=pinhole[0], fy=pinhole[1], cx=pinhole[2],
                            cy=pinhole[3], distance_mm=50.0)


def test_bad_inputs():
    brightness, field, pinhole, _ = _white_plane(90.0, 50.0, (0.0, 0.0), _cos_power(2.0), _cos_power(4))
    intr = dict(fx=pinhole[0], fy=pinhole[1], cx=pinhole[2], cy=pinhole[3])
    for distance in (0.0, -5.0, math.nan, math.inf):
        with pytest.raises(SFSConfigError, match="distance_mm"):
            estimate_flat_field(brightness, field, distance_mm=distance, **intr)
    with pytest.raises(ImageFormatError, match="pixels of the white plane"):
        estimate_flat_field(np.zeros_like(brightness), field, distance_mm=50.0, **intr)
    with pytest.raises(ImageFormatError, match="shape"):
        estimate_flat_field(brightness[:10], field, distance_mm=50.0, **intr)
    with pytest.raises(SFSConfigError, match="terms"):
        estimate_flat_field(brightness, field, distance_mm=50.0, terms=0, **intr)
    with pytest.raises(SFSConfigError, match="coefficients"):
        FlatField(coefficients=(), theta_max_deg=40.0)
    with pytest.raises(SFSConfigError, match="theta_max_deg"):
        FlatField(coefficients=(-1.0,), theta_max_deg=95.0)
    with pytest.raises(SFSConfigError, match="falls to"):
        FlatField(coefficients=(-20.0,), theta_max_deg=60.0)


@pytest.mark.parametrize("coefficients", [(1e308,), (-1e308,), (1e300, 1e300), (1e308, -1e308), (True,)])
def test_a_huge_flat_field_is_rejected_without_a_numpy_warning(coefficients):
    # main: the range check computed F first, and exp(1e308 theta^2) printed "RuntimeWarning: overflow
    # encountered in exp" above the one error line (and True passed as the coefficient 1).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(SFSConfigError, match=r"falls to|coefficients"):
            FlatField(coefficients=coefficients, theta_max_deg=40.0)


def test_falloff_is_held_beyond_the_calibrated_angle():
    flat = FlatField(coefficients=(-2.0, 0.5), theta_max_deg=30.0)
    edge = flat.falloff(np.radians(30.0))
    assert flat.falloff(0.0) == 1.0
    assert flat.falloff(np.radians(60.0)) == edge


def _elbow(beam_sigma_deg):
    camera = EndoscopeCamera(width=WIDTH, height=HEIGHT, hfov_deg=90.0, beam_sigma_deg=beam_sigma_deg,
                             light_offset_mm=(0.0, 0.0), noise_sigma=0.0)
    return render_elbow(ElbowScene(), camera, TipPose(s_mm=4.0))


def test_dividing_the_beam_out_gives_the_beamless_depth():
    # sfs/render.py with the light at the lens: a Gaussian beam multiplies each pixel by exactly
    # F(ray angle), so the frame divided by F is the beamless frame (up to 8 bits): its depth must be
    # the beamless frame's depth, closer than the undivided frame's.
    sigma = 35.0
    beamed, beamless = _elbow(sigma), _elbow(None)
    flat = FlatField(coefficients=(-0.5 / math.radians(sigma) ** 2,), theta_max_deg=60.0)
    reference = DepthEstimator(SFSConfig())(beamless.image).work_depth
    without = DepthEstimator(SFSConfig())(beamed.image)
    with_flat = DepthEstimator(SFSConfig(camera=CameraConfig(flat_field=flat)))(beamed.image)
    both = np.isfinite(reference) & np.isfinite(without.work_depth) & np.isfinite(with_flat.work_depth)
    error_without = float(np.median(np.abs(without.work_depth - reference)[both]))
    error_with = float(np.median(np.abs(with_flat.work_depth - reference)[both]))
    assert error_with < 0.02 < error_without
    # The masks were made on the recorded brightness, kept for the navigator's gates: unchanged by the division.
    assert np.array_equal(with_flat.work_recorded_brightness, without.work_brightness)
    assert np.array_equal(with_flat.work_field_mask, without.work_field_mask)
    assert np.array_equal(with_flat.work_highlight_mask, without.work_highlight_mask)


def test_no_flat_field_is_bit_for_bit_the_default():
    frame = _elbow(60.0).image
    a, b = DepthEstimator(SFSConfig())(frame), DepthEstimator(SFSConfig(camera=CameraConfig(flat_field=None)))(frame)
    assert np.array_equal(a.work_depth, b.work_depth, equal_nan=True)


@pytest.mark.parametrize(("sigma", "offset", "hfov"), [(26.0, (0.2, 0.0), 120.0), (60.0, (2.0, 0.0), 90.0),
                                                        (92.0, (5.8, 0.0), 115.0)])
def test_calibration_from_the_renderers_white_plane(sigma, offset, hfov):
    # sfs/render.py's own white plane through its sensor (colour, gamma 1, noise 1 grey level), read as a
    # frame is (grey, field stop fitted, light assumed at the lens): within 0.06 of its Gaussian beam, the
    # worst case the 92-degree beam 5.8 mm off the lens (bench_nav's broadest).
    camera = EndoscopeCamera(width=WIDTH, height=HEIGHT, hfov_deg=hfov, beam_sigma_deg=sigma, light_offset_mm=offset,
                             noise_sigma=1.0)
    image = render_white_plane(camera, 50.0)
    config = CameraConfig(hfov_deg=hfov)
    flat = flat_field_from_image(image, config, distance_mm=50.0)
    pinhole, _, _, field = _grid(hfov)
    true = _gaussian(sigma)(ray_cosine((HEIGHT, WIDTH), fx=pinhole[0], fy=pinhole[1], cx=pinhole[2],
                                       cy=pinhole[3]).astype(np.float64))
    assert _worst_error(flat, pinhole, field & (image.max(axis=-1) > 0), true) < 0.06
