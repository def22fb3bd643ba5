"""The endoscope's radial falloff ``F(theta)``, estimated once from a white plane, and divided out of a frame.

``F`` is what a white target at infinity gives at a pixel whose ray is ``theta`` off the optical
axis: the light's beam at that angle (at infinity the light's offset from the lens vanishes, so the
direction light -> point is the ray) times the lens's vignetting there.  It has no distance or
incidence term, so it is a per-scope constant: it does not depend on the scene or the pose.  Neither
the SFS models nor the navigator model it; a strong falloff (the torus renderer's ``cos^(m+4)``)
darkens the rim as a lumen would (docs/accuracy.md, Round 15, nav15c).

A calibration images a white Lambertian plane across the axis at a known distance ``d``.  With the
light at ``L = (ox, oy, 0)`` and the plane point ``P = d (x, y, 1)`` of the pixel ray ``(x, y, 1)``,
``r = |P - L|`` and the incidence cosine ``cos_i = d / r`` (the plane's normal is the axis), the
image irradiance of a near point light (Okatani & Deguchi 1997) is ``E = k F cos_i / r^2``, so

    F(theta) = E r^2 / cos_i / k = E r^3 / (d k),   (light at the lens: E d^2 / cos^3(theta) / k),

with ``k`` fixed by ``F(0) = 1``.  (With the light off the lens the beam is read at the ray angle,
not at the angle light -> point: the far-field ``F`` cannot be split from one near plane; at
50 mm the error is under 0.25 over a 105-degree field, nav15c's ``whiteplane.py``.)  ``F`` is
stored as the smooth profile ``log F = sum_k c_k theta^(2k)``, k = 1..K: a Gaussian beam is
``c_1`` alone, ``cos^n`` is ``-n (theta^2 / 2 + theta^4 / 12 + theta^6 / 45 + ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sfs.errors import ImageFormatError, SFSConfigError

#: Smallest falloff accepted over the calibrated field: dividing by less multiplies the rim's noise and
#: quantization by more than 25 (the torus renderer's strongest falloff reads 0.11 at its field's edge).
MIN_FALLOFF = 0.04
#: Largest falloff accepted over the calibrated field: a beam brighter off the axis than on it by more
#: than this is no endoscope's; a fit reaching it read something other than a white plane.
MAX_FALLOFF = 1.5
#: Most terms ``c_k`` of the profile.
MAX_TERMS = 6
#: Terms fitted by default: ``cos^n`` to 52 degrees within 0.004 n in log F (the ``theta^8`` term).
DEFAULT_TERMS = 3
#: A white-plane pixel is used when its linear brightness is in this range: darker is noise and
#: quantization (under 1 % of full scale), brighter may be clipped.
USABLE_BRIGHTNESS = (0.01, 0.98)
#: Fewest usable pixels a calibration needs.
MIN_USABLE_PIXELS = 200
#: Largest RMS of the fit's residual in log F: a uniform white plane leaves noise (~0.01); an image of a
#: scene, a tilted or textured target leaves more.
MAX_RESIDUAL = 0.12


#: Largest white-plane distance and light offset of a calibration, in mm: a scope's white target
#: is centimetres away, and 1e308 overflowed ``r ** 3`` into numpy RuntimeWarnings and a NaN fit.
MAX_DISTANCE_MM = 1e4
MAX_LIGHT_OFFSET_MM = 1e3


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise SFSConfigError(message)


@dataclass(frozen=True, slots=True)
class FlatField:
    """A camera's radial falloff ``F(theta)``, 1 on the optical axis (``CameraConfig.flat_field``).

    Attributes
    ----------
    coefficients : tuple of float
        ``c_1 .. c_K`` of ``log F = sum_k c_k theta^(2k)``, theta in radians (1 to
        :data:`MAX_TERMS` terms); ``F(0) = 1`` by construction.
    theta_max_deg : float
        The largest ray angle the calibration measured, in degrees.  Beyond it ``F`` is held at
        ``F(theta_max)``: a polynomial is not extrapolated.
    """

    coefficients: tuple[float, ...]
    theta_max_deg: float

    def __post_init__(self) -> None:
        _require(isinstance(self.coefficients, tuple) and 1 <= len(self.coefficients) <= MAX_TERMS
                 and all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                         for c in self.coefficients),
                 f"flat_field.coefficients must be 1 to {MAX_TERMS} finite numbers, got {self.coefficients!r}")
        _require(isinstance(self.theta_max_deg, int | float) and 0.0 < self.theta_max_deg < 90.0,
                 f"flat_field.theta_max_deg must be in (0, 90) degrees, got {self.theta_max_deg!r}")
        theta = np.linspace(0.0, math.radians(self.theta_max_deg), 181)
        with np.errstate(over="ignore", invalid="ignore"):  # huge coefficients: inf or NaN, rejected below
            profile = self.falloff(theta)
        lowest, highest = float(profile.min()), float(profile.max())
        _require(MIN_FALLOFF <= lowest and highest <= MAX_FALLOFF,
                 f"flat_field falls to {lowest:.3g} and rises to {highest:.3g} within {self.theta_max_deg:.1f} "
                 f"degrees; a camera's falloff stays in [{MIN_FALLOFF}, {MAX_FALLOFF}] (recalibrate from a white "
                 f"plane)")

    def falloff(self, theta: np.ndarray) -> np.ndarray:
        """``F`` at ray angles ``theta`` (radians, any shape), float64; held beyond ``theta_max_deg``."""
        t2 = np.minimum(np.asarray(theta, dtype=np.float64), math.radians(self.theta_max_deg)) ** 2
        log_f = np.zeros_like(t2)
        for c in reversed(self.coefficients):  # Horner in theta^2: (((c_K t2 + c_K-1) t2 + ...) + c_1) t2
            log_f = (log_f + c) * t2
        return np.exp(log_f)

    def image(self, ray_cosine: np.ndarray) -> np.ndarray:
        """``F`` per pixel, float32, from each pixel ray's cosine to the axis (:func:`sfs.camera.ray_cosine`)."""
        theta = np.arccos(np.clip(np.asarray(ray_cosine, dtype=np.float64), -1.0, 1.0))
        return self.falloff(theta).astype(np.float32)


def white_plane_falloff(brightness: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                        distance_mm: float, light_offset_mm: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The falloff each pixel of a white-plane image reads, ``E r^2 / cos_i`` (unnormalized).

    Parameters
    ----------
    brightness : ndarray, shape (H, W)
        Linear image irradiance of a white Lambertian plane across the optical axis.
    fx, fy, cx, cy : float
        Pinhole intrinsics of this image, in pixels.
    distance_mm : float
        The plane's distance from the lens along the axis (``d``).
    light_offset_mm : (float, float)
        The light's offset from the lens in the image plane's x and y (``L = (ox, oy, 0)``).

    Returns
    -------
    ndarray, shape (H, W), float64
        ``E r^2 / cos_i = E r^3 / d``, proportional to ``F`` (see the module docstring).
    """
    height, width = brightness.shape
    x = (np.arange(width, dtype=np.float64) - cx) / fx
    y = (np.arange(height, dtype=np.float64) - cy) / fy
    dx = x[None, :] * distance_mm - light_offset_mm[0]
    dy = y[:, None] * distance_mm - light_offset_mm[1]
    r = np.sqrt(dx * dx + dy * dy + distance_mm * distance_mm)
    return brightness.astype(np.float64) * r ** 3 / distance_mm


def estimate_flat_field(brightness: np.ndarray, field_mask: np.ndarray, *, fx: float, fy: float, cx: float,
                        cy: float, distance_mm: float, light_offset_mm: tuple[float, float] = (0.0, 0.0),
                        terms: int = DEFAULT_TERMS) -> FlatField:
    """Estimate the falloff ``F(theta)`` from one image of a white Lambertian plane.

    Parameters
    ----------
    brightness : ndarray, shape (H, W)
        Linear brightness in [0, 1] (the encoded image linearized with the camera's gamma).
    field_mask : ndarray, shape (H, W), bool
        The field of view (inside the field stop).
    fx, fy, cx, cy : float
        Pinhole intrinsics of this image, in pixels.
    distance_mm : float
        The plane's distance along the axis; 50 mm or more keeps the error of an unknown light offset
        small (nav15c: under 0.25 at 50 mm, 3 mm off, 105 degrees).
    light_offset_mm : (float, float)
        The light's offset from the lens, if known; (0, 0) assumes the light at the lens.
    terms : int
        Number of coefficients ``c_k`` fitted (1 to :data:`MAX_TERMS`).

    Returns
    -------
    FlatField
        Fitted by least squares in ``log F`` over the usable pixels (:data:`USABLE_BRIGHTNESS`),
        weighted by their brightness (a constant sensor noise is a relative error ``1 / E``).

    Raises
    ------
    ImageFormatError
        For a bad shape, too few usable pixels, or a residual over :data:`MAX_RESIDUAL` (no uniform
        white plane).
    SFSConfigError
        For a bad distance, offset or term count, or a fitted profile out of
        [:data:`MIN_FALLOFF`, :data:`MAX_FALLOFF`].
    """
    if not (isinstance(distance_mm, int | float) and 0.0 < distance_mm <= MAX_DISTANCE_MM):
        raise SFSConfigError(f"distance_mm must be in (0, {MAX_DISTANCE_MM:g}] mm, got {distance_mm!r}")
    if not (len(light_offset_mm) == 2 and all(abs(v) <= MAX_LIGHT_OFFSET_MM for v in light_offset_mm)):
        raise SFSConfigError(f"light_offset_mm must be two numbers within +-{MAX_LIGHT_OFFSET_MM:g} mm, got "
                             f"{light_offset_mm!r}")
    if not (isinstance(terms, int) and 1 <= terms <= MAX_TERMS):
        raise SFSConfigError(f"terms must be an integer in [1, {MAX_TERMS}], got {terms!r}")
    brightness = np.asarray(brightness)
    if brightness.ndim != 2 or np.shape(field_mask) != brightness.shape:
        raise ImageFormatError(f"brightness must be (H, W) with a field_mask of its shape, got {brightness.shape} and "
                            f"{np.shape(field_mask)}")
    low, high = USABLE_BRIGHTNESS
    usable = np.asarray(field_mask, dtype=bool) & np.isfinite(brightness) & (brightness > low) & (brightness < high)
    count = int(usable.sum())
    if count < MIN_USABLE_PIXELS:
        raise ImageFormatError(f"only {count} pixels of the white plane are between {low:g} and {high:g} of full scale "
                            f"(need {MIN_USABLE_PIXELS}); image the plane lit but not clipped")
    _height, _width = brightness.shape
    rows, cols = np.nonzero(usable)
    x, y = (cols - cx) / fx, (rows - cy) / fy
    theta = np.arctan(np.sqrt(x * x + y * y))
    read = white_plane_falloff(brightness, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=float(distance_mm),
                               light_offset_mm=(float(light_offset_mm[0]), float(light_offset_mm[1])))[usable]
    # log F = log k + sum_k c_k theta^(2k): linear least squares, each row weighted by its brightness.
    t2 = theta * theta
    design = np.stack([np.ones_like(t2)] + [t2 ** k for k in range(1, terms + 1)], axis=1)
    weight = brightness[usable].astype(np.float64)
    target = np.log(read)
    solution, *_ = np.linalg.lstsq(design * weight[:, None], target * weight, rcond=None)
    residual = target - design @ solution
    rms = float(np.sqrt(np.sum(weight * weight * residual * residual) / np.sum(weight * weight)))
    if rms > MAX_RESIDUAL:
        raise ImageFormatError(f"the image is no uniform white plane across the axis: the radial fit leaves a residual "
                            f"of {rms:.3f} in log brightness (at most {MAX_RESIDUAL}); image a flat, even white "
                            f"target square to the scope")
    return FlatField(coefficients=tuple(float(c) for c in solution[1:]),
                     theta_max_deg=float(np.degrees(theta.max())))


def divide_falloff(brightness: np.ndarray, falloff: np.ndarray, valid_mask: np.ndarray,
                   saturated: np.ndarray) -> np.ndarray:
    """``brightness / F`` in linear light, rescaled so its brightest valid unsaturated value is unchanged.

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float32
        Linear brightness in [0, 1].
    falloff : ndarray, shape (H, W), float32
        ``F`` per pixel (:meth:`FlatField.image`).
    valid_mask, saturated : ndarray, shape (H, W), bool
        The pixels that get a depth, and those the sensor clipped (kept at 1: their radiance is unknown,
        dividing them would only lower them below the unclipped ones after the rescale).

    Returns
    -------
    ndarray, shape (H, W), float32
        In [0, 1].
    """
    divided = brightness / falloff
    reference = valid_mask & ~saturated
    if reference.any():
        peak = float(divided[reference].max())
        if peak > 0.0:
            divided *= np.float32(float(brightness[reference].max()) / peak)
    np.minimum(divided, np.float32(1.0), out=divided)
    divided[saturated] = brightness[saturated]
    return divided.astype(np.float32, copy=False)
