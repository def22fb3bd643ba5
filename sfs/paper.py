"""The paper's shape-from-shading model (Sec. III, eq. 1-9), ``model="paper"``.

Lambertian mucosa of constant albedo lit along the view axis (eq. 1), so the image
brightness gives the surface slant ``cos(phi) = E / Emax`` (eq. 3) and the brightness
gradient gives its tilt; the slant and tilt give the surface gradient (eq. 4-5), and the
gradient field is integrated by the Poisson equation (eq. 6-9, :mod:`sfs.integrate`).

Departures from the print, and why:

1. **Eq. 5.**  As printed, ``p = tan(phi) / cos(theta)`` and ``q = tan(phi) / sin(theta)``
   (``sqrt(Lx^2 + Ly^2) / Lx``): it divides by each gradient component, so it is
   singular wherever one vanishes, and ``(p, q)`` is not the gradient of any ``z``.  Eq. 4
   says ``dz = dl * sin(phi)`` along the steepest direction ``theta``, so
   ``|grad z| = tan(phi)`` and ``p = tan(phi) cos(theta)``, ``q = tan(phi) sin(theta)``.
   That is what is implemented.
2. **Tilt.**  ``theta = atan2(E_y, E_x)`` (eq. 3 prints ``tan(theta) = E_y / E_x``, which
   loses the quadrant).  ``cos(theta)`` and ``sin(theta)`` are computed directly as
   ``E_x / |grad E|`` and ``E_y / |grad E|``; where ``grad E = 0`` the tilt is undefined
   and ``p = q = 0``.
3. **Sign.**  The output is distance from the camera, "the further the object, the
   darker" (Sec. I), so depth increases where brightness falls: ``grad z`` points along
   ``-grad E``.  On a sphere lit frontally this makes the centre (brightest) nearest.
4. **Emax.**  The 99.5th percentile of the valid brightness, not the maximum: a highlight
   the outlier filter missed would otherwise set ``Emax`` and flatten the whole frame.
   Pixels above it have ``cos(phi) = 1``, i.e. face the camera.
5. **Clamp.**  ``E / Emax`` is clamped to ``[cos(max_slant), 1]`` so ``tan(phi)`` stays
   finite (``SFSConfig.max_slant_deg``, 80 degrees by default: ``tan = 5.7``).
6. **Invalid pixels.**  A forward difference (eq. 2) that touches a pixel without
   estimate (field stop, blank) gives ``p`` (or ``q``) = 0 there; the integrator then
   fills those pixels smoothly and :mod:`sfs.depth` blanks them.
7. **Brightness** is the linearized, highlight-free brightness of :mod:`sfs.preprocess`
   (eq. 1 holds for radiance, not for gamma-encoded pixel values).
8. **Integrator.**  The paper solves eq. 9 by DFT; the default here is the DCT
   (``SFSConfig.integrator``), see :mod:`sfs.integrate` and benchmarks/bench_sfs.py.

Limits (measured in benchmarks/bench_sfs.py).  Under frontal light ``E`` depends on
``|grad z|`` only, so a bump and a dip look alike, and the tilt rule (grad z along
-grad E) holds only where the slope grows away from the nearest point: a sphere or a
convex cap is recovered with r >= 0.99, a smooth random surface not at all (r ~ 0).
Inside an endoscope the rule works for another reason: the walls darken with distance
from the light at the tip, so "darker = farther" holds (r 0.8-0.9 on rendered elbows
and SimCol frames, below the shading-free inverse-sqrt cue at ~0.95).  Depth is in pixel
units of an orthographic camera; only its normalized shape is meaningful.
"""

from __future__ import annotations

import math

import numpy as np

from sfs.integrate import INTEGRATORS

#: Percentile of the valid brightness taken as Emax (see departure 4).
EMAX_PERCENTILE = 99.5
#: Emax is estimated on every 4th pixel of every 4th row, at 1/16 of the cost: on 10
#: SimCol and 3 rendered frames it is within 2 grey levels (median 0.2) of the full one.
_EMAX_STRIDE = 4


def max_brightness(brightness: np.ndarray, valid_mask: np.ndarray) -> float:
    """Return the robust ``Emax`` of eq. 3 (departure 4), or 0.0 without valid pixels."""
    sample = brightness[::_EMAX_STRIDE, ::_EMAX_STRIDE][valid_mask[::_EMAX_STRIDE, ::_EMAX_STRIDE]]
    if sample.size == 0:
        sample = brightness[valid_mask]
    if sample.size == 0:
        return 0.0
    return float(np.percentile(sample, EMAX_PERCENTILE))


def surface_gradients(brightness: np.ndarray, valid_mask: np.ndarray, *,
                      max_slant_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface gradients ``(p, q)`` of the depth from one image (eq. 2-5).

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float32
        Linear brightness ``E`` in [0, 1].
    valid_mask : ndarray, shape (H, W), bool
        Pixels with an estimate.
    max_slant_deg : float
        Largest slant ``phi`` (departure 5).

    Returns
    -------
    p, q : ndarray, shape (H, W), float32
        Forward-difference gradients of the depth (distance from the camera) along x
        (columns) and y (rows); 0 where undefined.
    """
    brightness = brightness.astype(np.float32, copy=False)
    e_max = max_brightness(brightness, valid_mask)
    if e_max <= 0.0:
        return np.zeros_like(brightness), np.zeros_like(brightness)
    # Eq. 3: cos(phi) = E / Emax, clamped (departure 5); tan(phi) = sqrt(1 - cos^2) / cos,
    # in place: every full-image pass and temporary costs ~0.1-0.3 ms at 480x640.
    cos_slant = brightness * np.float32(1.0 / e_max)
    np.clip(cos_slant, np.float32(math.cos(math.radians(max_slant_deg))), np.float32(1.0), out=cos_slant)
    tan_slant = cos_slant * cos_slant
    np.subtract(np.float32(1.0), tan_slant, out=tan_slant)
    np.sqrt(tan_slant, out=tan_slant)
    tan_slant /= cos_slant
    # Eq. 2, negated (pixel minus its forward neighbour, -E_x and -E_y): grad z runs along
    # -grad E (departure 3), so these become p and q by one multiplication.  None for the
    # last column / row or across an invalid pixel.
    fall_x = np.zeros_like(brightness)
    fall_y = np.zeros_like(brightness)
    np.subtract(brightness[:, :-1], brightness[:, 1:], out=fall_x[:, :-1])
    np.subtract(brightness[:-1, :], brightness[1:, :], out=fall_y[:-1, :])
    fall_x[:, :-1] *= valid_mask[:, 1:] & valid_mask[:, :-1]
    fall_y[:-1, :] *= valid_mask[1:, :] & valid_mask[:-1, :]
    # Eq. 4-5 (departures 1-3): |grad z| = tan(phi) along -grad E.  The floor on |grad E|
    # only matters where both differences are 0, and there p = q = 0 * finite = 0.
    # |grad E| by plain numpy, not cv2.magnitude: OpenCV's SIMD path rounds differently
    # with the arrays' memory alignment (1 ulp), which made repeated runs on the same image
    # differ and golden replays flaky; numpy is bit-reproducible and within 0.1 ms.
    scale = fall_x * fall_x
    scale += fall_y * fall_y
    np.sqrt(scale, out=scale)
    np.maximum(scale, np.float32(1e-30), out=scale)
    np.divide(tan_slant, scale, out=scale)
    fall_x *= scale
    fall_y *= scale
    return fall_x, fall_y


def depth_paper(brightness: np.ndarray, valid_mask: np.ndarray, *, max_slant_deg: float,
                integrator: str) -> np.ndarray:
    """Relative depth by the paper's model: eq. 2-5, then the Poisson solve of eq. 9.

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float32
        Linear brightness in [0, 1].
    valid_mask : ndarray, shape (H, W), bool
        Pixels with an estimate.
    max_slant_deg : float
        See :func:`surface_gradients`.
    integrator : {"dct", "dft"}
        See :mod:`sfs.integrate`.

    Returns
    -------
    depth : ndarray, shape (H, W), float32
        Unnormalized distance from the camera (larger = farther), zero-mean, in pixel
        units (orthographic), defined everywhere (the caller masks invalid pixels).
    """
    p, q = surface_gradients(brightness, valid_mask, max_slant_deg=max_slant_deg)
    return INTEGRATORS[integrator](p, q)
