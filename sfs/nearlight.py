"""The near-light perspective model, ``model="near-light"``.

An endoscope's light sits at the lens: a point light at the projection centre with
inverse-square falloff, seen by a pinhole camera (Okatani & Deguchi 1997).  For a
Lambertian wall of unknown constant albedo ``rho`` at z-depth ``z(x, y)`` along the ray
``m = (a, b, 1)``, ``a = (x - cx) / fx``, ``b = (y - cy) / fy``, the image irradiance
equation is::

    E = rho * beam(alpha) * cos(theta) / r^2,     r = z |m|,     cos(alpha) = 1 / |m|      (1)

and with ``u = ln z`` and its derivatives ``(p, q) = (du/da, du/db)`` the perspective
normal gives (Prados & Faugeras 2005, Sec. 2, light at the optical centre)::

    cos(theta) = 1 / (|m| W),     W = sqrt(p^2 + q^2 + (1 + a p + b q)^2)                 (2)

so that, taking logs::

    u = g - (1/2) ln W(grad u) + (1/2) ln rho,     g = -(1/2) ln(E / beam) - (3/2) ln |m|  (3)

The albedo only shifts ``u`` (scales ``z``), so relative depth needs no albedo at all:
``(1/2) ln rho`` is dropped.  Prados & Faugeras show that with the ``1/r^2`` term this
equation is well posed (its viscosity solution is unique with no boundary data).

Solver.  ``g`` alone (the falloff cue ``z = cos(alpha)^(3/2) / sqrt(E / beam)``, exact for
a wall facing the camera) is the initialization.  The correction ``-(1/2) ln W`` of (3) is
then applied by a relaxed fixed-point iteration, ``c <- (1 - w) c + w (-(1/2) ln W(grad(g + c)))``,
with the gradient of a lightly smoothed ``g + c`` taken only between valid pixels, on a grid
at most ``correction_width`` pixels wide (valid-only area average of ``E``; ``g`` keeps the
full resolution and the correction is extended past the valid region by its nearest value).

Why truncated.  The fixed-point map's Jacobian, ``-(1/2) (dlnW/dp d/da + dlnW/dq d/db)``,
has a spectral radius above 1 wherever the wall is oblique, so the iteration drifts when
run long (on a tilted plane the error falls for ~6 iterations, then grows).  It is stopped
at ``iterations=3``, ``relaxation=0.15``: an early-stopping regularization that applies
part of the correction.  :func:`sfs.nearlight_solver.depth_near_light_converged` solves eq.
(3) to convergence (a robust, continued Gauss-Newton; with its smoothness term near zero
it recovers a tilted plane and a sphere rendered with eq. (1) to 0.2 %, where this
iteration leaves 10 % and 6 %), and measures no better on the benchmark: on the
rendered elbows -0.026 to +0.008 from this iteration scene by scene (-0.008 on the mean);
on SimCol3D and the sinus frames a little better than it (0.892 / 0.953 / 0.685 against
0.884 / 0.950 / 0.673) but below the falloff cue alone; at many times the CPU time (README,
Accuracy, column ms; its solve is on an 80 px wide grid at any input size, so the ratio is
largest at the default working size).

Measured (``benchmarks/bench_accuracy.py``, Pearson r after an affine fit): rendered oral
elbows r 0.95-0.97 against 0.91-0.96 for the falloff cue; but on data the
model does not describe exactly the correction does not help: SimCol3D r 0.884 against
0.909 with ``iterations=0`` (0.950 / 0.955 read as gamma 2.2), the real sinus frames
Spearman 0.673 against 0.716.

Temporal reuse was measured and dropped: seeding the correction from the previous
frame's depth (affinely fitted to this frame's falloff cue) lowered r on a rendered clip
of a swaying, advancing tip (0.96-0.97 fresh against 0.74-0.97 seeded), because the seed
carries the previous view's geometry and three relaxed steps cannot undo it.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np

from sfs.errors import ImageFormatError, SFSConfigError

if TYPE_CHECKING:
    from sfs.config import SFSConfig
    from sfs.model import ModelContext
    from sfs.preprocess import Preprocessed

#: Brightness floor of the falloff cue: the preprocessing's default blanking threshold.
MIN_BRIGHTNESS = 0.02


def falloff_log_depth(brightness: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                      beam_sigma_deg: float | None = None,
                      min_brightness: float = MIN_BRIGHTNESS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The falloff term ``g`` of eq. (3) and the normalized ray coordinates.

    Returns
    -------
    g : ndarray, shape (H, W), float32
        ``-(1/2) ln(E / beam) - (3/2) ln |m|``: log z-depth of a wall facing the camera.
    a, b : ndarray, shape (1, W) and (H, 1), float32
        Normalized ray coordinates ``(x - cx) / fx`` and ``(y - cy) / fy`` (read-only,
        shared by every call with the same grid).
    """
    height, width = brightness.shape
    a, b, ray_term, beam_term = _ray_grid(height, width, float(fx), float(fy), float(cx), float(cy),
                                          None if beam_sigma_deg is None else float(beam_sigma_deg))
    g = np.maximum(brightness.astype(np.float32, copy=False), np.float32(min_brightness))
    # cv2.log is ~3.5x faster than np.log on float32 here; they differ by ~1 ulp (2e-7).
    cv2.log(g, g)
    g *= np.float32(-0.5)
    g -= ray_term
    if beam_term is not None:
        g += beam_term
    return g, a, b


@lru_cache(maxsize=8)
def _ray_grid(height: int, width: int, fx: float, fy: float, cx: float,
              cy: float, beam_sigma_deg: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Per-grid terms of eq. (3), cached (read-only): ``a``, ``b``, ``(3/2) ln |m|`` and ``(1/2) ln beam``.

    A stream keeps one image size and intrinsics, so the logarithms and the arccos are
    taken once, not per frame.
    """
    a = ((np.arange(width, dtype=np.float32) - np.float32(cx)) / np.float32(fx))[None, :]
    b = ((np.arange(height, dtype=np.float32) - np.float32(cy)) / np.float32(fy))[:, None]
    ray_norm_sq = 1.0 + a * a + b * b
    ray_term = np.float32(0.75) * np.log(ray_norm_sq)
    beam_term = None
    if beam_sigma_deg is not None:
        # Dividing E by the beam profile: + (1/2) ln beam = -(1/4) (alpha / sigma)^2.
        alpha = np.arccos(1.0 / np.sqrt(ray_norm_sq))
        beam_term = np.float32(-0.25) * (alpha / np.float32(np.radians(beam_sigma_deg))) ** 2
    for term in (a, b, ray_term, beam_term):
        if term is not None:
            term.flags.writeable = False
    return a, b, ray_term, beam_term


def _difference_weights(valid: np.ndarray, offset: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Which differences between flat pixels ``k`` and ``k + offset`` join two valid ones, and the weights.

    ``offset`` 1 differences along a row, ``offset`` W (the image width) along a column.
    Central differences where both neighbours are valid, one-sided where one is, zero where
    neither is: the field stop and blank pixels never enter a gradient.

    Parameters
    ----------
    valid : ndarray, shape (H, W), bool

    Returns
    -------
    pair : ndarray, shape (H * W - offset,), float32
        1 where the difference between flat pixels ``k`` and ``k + offset`` joins two valid
        pixels of the same row (``offset`` 1) or column, else 0.
    weight : ndarray, shape (H * W,), float32
        ``scale`` over the number of valid differences at the pixel (1 or 2; ``scale``
        where there is none, whose sum of differences is 0 anyway).  ``scale / count`` is
        exact, so ``weight * (forward + backward)`` rounds as ``scale * (sum / count)``.
    """
    flat = valid.ravel()
    size = flat.size
    # joins[offset + k]: the difference from k to k + offset is valid; zero-padded both ends,
    # so joins[offset:] is each pixel's forward difference and joins[:size] its backward one.
    joins = np.zeros(size + offset, bool)
    np.logical_and(flat[offset:], flat[:-offset], out=joins[offset:size])
    if offset == 1:
        # The last pixel of a row and the first of the next are not neighbours.
        joins[valid.shape[1]::valid.shape[1]] = False
    # scale - scale / 2 where both differences are valid (exact), else scale.
    weight = np.logical_and(joins[offset:], joins[:size]).astype(np.float32)
    weight *= np.float32(-0.5 * scale)
    weight += np.float32(scale)
    return joins[offset:size].astype(np.float32), weight


def _gradient(u: np.ndarray, pair: np.ndarray, weight: np.ndarray, offset: int, out: np.ndarray,
              step: np.ndarray) -> np.ndarray:
    """Weighted difference of flat ``u`` between pixels ``offset`` apart, into flat ``out``.

    ``out = weight * (forward + backward)``, the differences counted only between valid
    pixels (``pair``, see :func:`_difference_weights`).  ``step`` is a scratch buffer of
    ``u.size + offset`` values whose first and last ``offset`` are zero.  Flat 1-D
    slices keep every pass contiguous.
    """
    size = u.size
    inner = step[offset:size]
    np.subtract(u[offset:], u[:-offset], out=inner)
    inner *= pair
    np.add(step[offset:], step[:size], out=out)
    out *= weight
    return out


def check_inputs(brightness: np.ndarray, valid_mask: np.ndarray, *, fx: float, fy: float,
                 beam_sigma_deg: float | None, min_brightness: float) -> np.ndarray:
    """The checks shared by the near-light solvers; returns ``brightness`` as a 2-D float32 array.

    Raises
    ------
    ImageFormatError
        When the arrays' shapes disagree or the brightness is not 2-D.
    SFSConfigError
        For an out-of-range ``fx``, ``fy``, ``beam_sigma_deg`` or ``min_brightness``.
    """
    brightness = np.asarray(brightness)
    if brightness.ndim != 2:
        raise ImageFormatError(f"brightness must be a 2-D (H, W) array, got shape {brightness.shape}")
    if valid_mask.shape != brightness.shape:
        raise ImageFormatError(f"valid_mask shape {valid_mask.shape} differs from brightness shape {brightness.shape}")
    if beam_sigma_deg is not None and not beam_sigma_deg > 0.0:
        raise SFSConfigError(f"beam_sigma_deg must be > 0 or None, got {beam_sigma_deg!r}")
    if not 0.0 < min_brightness < 1.0:
        raise SFSConfigError(f"min_brightness must be in (0, 1), got {min_brightness!r}")
    if not (fx > 0.0 and fy > 0.0):
        raise SFSConfigError(f"fx and fy must be > 0, got {fx!r}, {fy!r}")
    return brightness.astype(np.float32, copy=False)


def coarse_grid(brightness: np.ndarray, valid: np.ndarray, max_width: int, *, fx: float, fy: float, cx: float,
                cy: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """The valid-only area average of ``brightness`` on a grid at most ``max_width`` wide.

    A plain area average would mix the black of the field stop and of blank pixels into
    the edge of the valid region, which the falloff cue reads as a far wall.  An image no
    wider than ``max_width`` is returned as it is.

    Returns
    -------
    brightness : ndarray, shape (h, w), float32
    valid : ndarray, shape (h, w), bool
        Coarse pixels at least half covered by valid ones.
    intrinsics : tuple of 4 floats
        ``(fx, fy, cx, cy)`` of the coarse grid.
    """
    height, width = brightness.shape
    if width <= max_width:
        return brightness, valid, (fx, fy, cx, cy)
    size = (max_width, max(round(height * max_width / width), 8))
    sx, sy = size[0] / width, size[1] / height
    coverage = cv2.resize(valid.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    total = cv2.resize(np.where(valid, brightness, np.float32(0.0)), size, interpolation=cv2.INTER_AREA)
    # Pixel centres: a resize by s maps coordinate c to (c + 0.5) * s - 0.5.
    intrinsics = (fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5)
    return total / np.maximum(coverage, np.float32(1e-6)), coverage >= 0.5, intrinsics


def apply_correction(g: np.ndarray, correction: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``exp(g + correction)``, the coarse log-depth ``correction`` extended and upsampled to ``g``'s grid.

    Pixels outside ``known`` take the correction of the nearest known pixel first, so the
    bilinear upsampling does not blend a zero correction into the edge of the valid region.
    """
    if not known.any():
        return cv2.exp(g)
    if not known.all():
        _, labels = cv2.distanceTransformWithLabels((~known).view(np.uint8), cv2.DIST_L2, 3,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
        by_label = np.zeros(int(labels.max()) + 1, np.float32)
        by_label[labels[known]] = correction[known]
        correction = by_label[labels]
    if correction.shape != g.shape:
        correction = cv2.resize(correction, (g.shape[1], g.shape[0]), interpolation=cv2.INTER_LINEAR)
    log_depth = g + correction
    # cv2.exp is ~4.5x faster than np.exp on float32 here; they differ by <= 2e-7 relative.
    return cv2.exp(log_depth, log_depth)


def depth_near_light(brightness: np.ndarray, valid_mask: np.ndarray, *, fx: float, fy: float, cx: float, cy: float,
                     iterations: int = 3, relaxation: float = 0.15, smoothing_px: float = 1.0,
                     correction_width: int = 320, beam_sigma_deg: float | None = None,
                     min_brightness: float = MIN_BRIGHTNESS) -> np.ndarray:
    """Relative z-depth from the near-light image irradiance equation (see the module docstring).

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float
        Linear radiance ``E`` in [0, 1] (gamma removed, highlights replaced).
    valid_mask : ndarray, shape (H, W), bool
        Pixels with a measurement; the others take no part in any gradient.
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels of this image.
    iterations : int
        Relaxed fixed-point iterations of eq. (3); 0 returns the falloff cue.
    relaxation : float
        Weight ``w`` in (0, 1] of each new correction.
    smoothing_px : float
        Standard deviation, in pixels of the correction grid, of the Gaussian applied
        before differentiating (0 = none).
    correction_width : int
        The correction is computed on a grid at most this wide (see :func:`coarse_grid`)
        and upsampled; ``g`` keeps the full resolution.  Wider grids were measured less
        accurate with the same iterations, and 4x slower.
    beam_sigma_deg : float or None
        Known Gaussian beam profile of the light, or None for isotropic.
    min_brightness : float
        Floor of ``E`` (a black pixel would be infinitely far).

    Returns
    -------
    depth : ndarray, shape (H, W), float32
        z-depth up to one unknown scale, larger = farther; values outside
        ``valid_mask`` are finite but meaningless.

    Raises
    ------
    ImageFormatError
        When the arrays' shapes disagree or the brightness is not 2-D.
    SFSConfigError
        For an out-of-range parameter.
    """
    brightness = check_inputs(brightness, valid_mask, fx=fx, fy=fy, beam_sigma_deg=beam_sigma_deg,
                              min_brightness=min_brightness)
    if not (isinstance(iterations, int) and 0 <= iterations <= 100):
        raise SFSConfigError(f"iterations must be an integer in [0, 100], got {iterations!r}")
    if not 0.0 < relaxation <= 1.0:
        raise SFSConfigError(f"relaxation must be in (0, 1], got {relaxation!r}")
    if not smoothing_px >= 0.0:
        raise SFSConfigError(f"smoothing_px must be >= 0, got {smoothing_px!r}")
    if not (isinstance(correction_width, int) and correction_width >= 16):
        raise SFSConfigError(f"correction_width must be an integer >= 16, got {correction_width!r}")

    g, a, b = falloff_log_depth(brightness, fx=fx, fy=fy, cx=cx, cy=cy, beam_sigma_deg=beam_sigma_deg,
                                min_brightness=min_brightness)
    if iterations == 0:
        # np.exp, not cv2.exp: the falloff cue stays bit-identical to that of
        # sfs.nearlight_solver.depth_near_light_converged(iterations=0).
        return np.exp(g)
    small, valid_small, (sfx, sfy, scx, scy) = coarse_grid(brightness, np.asarray(valid_mask, dtype=bool),
                                                           correction_width, fx=fx, fy=fy, cx=cx, cy=cy)
    if small is brightness:
        # An image no wider than correction_width is its own coarse grid: g serves both, and
        # with no upsampling the correction needs no extension past the valid pixels (their
        # own correction is finite, and what the model returns there is meaningless anyway).
        log_depth = g + _correction(g, valid_small, a, b, sfx, sfy, iterations, relaxation, smoothing_px)
        return cv2.exp(log_depth, log_depth)
    g_small, a, b = falloff_log_depth(small, fx=sfx, fy=sfy, cx=scx, cy=scy, beam_sigma_deg=beam_sigma_deg,
                                      min_brightness=min_brightness)
    correction = _correction(g_small, valid_small, a, b, sfx, sfy, iterations, relaxation, smoothing_px)
    return apply_correction(g, correction, valid_small)


def _correction(g: np.ndarray, valid: np.ndarray, a: np.ndarray, b: np.ndarray, fx: float, fy: float,
                iterations: int, relaxation: float, smoothing_px: float) -> np.ndarray:
    """The relaxed fixed-point iteration of eq. (3) for ``c = u - g`` from ``c = 0``, float32 (H, W).

    Every per-pixel array is a buffer allocated once per frame and written in place: at a
    320x240 working size an iteration is ~20 passes over 77k pixels, and fresh temporaries
    (with their page faults) cost more than the arithmetic.

    Only the bounding box of the valid pixels, widened by the blur's reach, is iterated
    (the scope's round field stop leaves about a quarter of a 4:3 frame outside it): the
    valid pixels' values are the same as on the whole grid, since their blur windows stay
    inside the box and their differences involve valid pixels only.  Outside the box the
    correction is 0.
    """
    full_correction = np.zeros_like(g)
    rows, cols = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    if rows.size == 0:
        return full_correction
    # OpenCV's own kernel size for a float32 Gaussian of this sigma, made explicit so the box
    # is widened by exactly its reach.
    ksize = (round(8.0 * smoothing_px + 1.0) | 1) if smoothing_px > 0.0 else 1
    reach = ksize // 2
    box = (slice(max(rows[0] - reach, 0), rows[-1] + 1 + reach), slice(max(cols[0] - reach, 0), cols[-1] + 1 + reach))
    g, valid, a, b = np.ascontiguousarray(g[box]), np.ascontiguousarray(valid[box]), a[:, box[1]], b[box[0]]
    weight = np.float32(relaxation)
    keep = np.float32(1.0) - weight
    height, width = g.shape
    pair_x, weight_x = _difference_weights(valid, 1, fx)
    pair_y, weight_y = _difference_weights(valid, width, fy)
    step_x = np.zeros(height * width + 1, np.float32)
    step_y = np.zeros(height * width + width, np.float32)
    valid_weight = valid.astype(np.float32)
    if smoothing_px > 0.0:
        blurred_weight = np.maximum(cv2.GaussianBlur(valid_weight, (ksize, ksize), smoothing_px), np.float32(1e-6))
    correction = np.zeros_like(g)
    log_depth, p, q, shading, scratch = (np.empty_like(g) for _ in range(5))
    # -(1/4) w in one factor: -1/4 is a power of two, so p * (-1/4 w) rounds as (p * -1/4) * w.
    step_weight = np.float32(-0.25) * weight
    for iteration in range(iterations):
        # The first iteration starts from c = 0: g + 0 is g, and (1 - w) 0 + x is x.
        first = iteration == 0
        if smoothing_px > 0.0:
            # Normalized convolution: blank and field-stop pixels do not leak into the blur.
            if first:
                np.multiply(g, valid_weight, out=log_depth)
            else:
                np.add(g, correction, out=log_depth)
                log_depth *= valid_weight
            cv2.GaussianBlur(log_depth, (ksize, ksize), smoothing_px, dst=log_depth)
            log_depth /= blurred_weight
        else:
            np.add(g, correction, out=log_depth)
        _gradient(log_depth.ravel(), pair_x, weight_x, 1, p.ravel(), step_x)
        _gradient(log_depth.ravel(), pair_y, weight_y, width, q.ravel(), step_y)
        # shading = 1 + a p + b q and W^2 = p^2 + q^2 + shading^2, in that order of rounding.
        np.multiply(a, p, out=shading)
        shading += np.float32(1.0)
        np.multiply(b, q, out=scratch)
        shading += scratch
        shading *= shading
        p *= p
        q *= q
        p += q
        p += shading
        # Eq. (3): -(1/2) ln W = -(1/4) ln W^2 (cv2.log: see falloff_log_depth), relaxed by w.
        cv2.log(p, p)
        if first:
            np.multiply(p, step_weight, out=correction)
        else:
            p *= step_weight
            correction *= keep
            correction += p
    full_correction[box] = correction
    return full_correction


def model_near_light(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    """Registry entry for :data:`sfs.depth.MODELS` (``"near-light"``).

    Each frame starts from its own falloff cue: seeding from the previous frame of a moving
    tip was measured to lower the accuracy (see the module docstring).  The truncated iteration,
    not the converged solver: it measures more accurate on the rendered elbows at ~1/30 the cost
    at 640x480 (~1/130 at the default 240x180 working size).
    """
    return depth_near_light(pre.brightness, pre.valid_mask, fx=context.fx, fy=context.fy, cx=context.cx,
                            cy=context.cy, min_brightness=max(config.preprocess.dark_threshold, 1e-3))
