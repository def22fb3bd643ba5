"""A converged solver of the near-light image irradiance equation (eq. 3 of :mod:`sfs.nearlight`).

Eq. (3) of :mod:`sfs.nearlight`, the log form of the image irradiance equation of a point
light at the optical centre (Okatani & Deguchi 1997; Prados & Faugeras 2005), must hold at
every pixel::

    R(v) = 2 (v - g) + ln W(grad v) - ln rho = 0,     v = ln z                             (3)

The albedo only shifts ``v``: ``R(v + s) = R(v) + 2 s``, so ``ln rho`` is dropped.  The
``2 v`` term is what makes the equation well posed (Prados & Faugeras): the linearization
``2 I + (dR/dp) d/da + (dR/dq) d/db`` has no Fourier mode near zero.  This module minimizes,
on a coarse grid::

    C(v) = sum_i w_i R_i(v)^2 + lambda * sum_(i,j neighbours) ((v - g)_i - (v - g)_j)^2       (4)

* ``p, q`` are central differences between valid neighbours (one-sided at the edge of the
  valid region), so the field stop and blank pixels never enter a gradient.
* Gauss-Newton: each step linearizes ``R`` (``dR = 2 dv + (p + a S) / W^2 dp + (q + b S) /
  W^2 dq``, ``S = 1 + a p + b q``), solves the normal equations by a sparse direct
  solve (SuperLU), and backtracks on ``C``.
* ``w_i = 1 / (1 + ((R_i - median R) / robust_scale)^2)`` (Cauchy, reweighted each step):
  eq. (1) fails across occluding contours (a fold, the inner wall of a bend) and at specular
  or saturated spots; unweighted, those few pixels bend the whole solution.
* Continuation in ``lambda``, from ``100 * smoothness`` down to ``smoothness`` one step per
  level, then steps at ``smoothness`` until ``C`` falls by less than 1e-4.  Why: the
  discrete eq. (3) has other solutions of lower cost than the truth (creases where the
  slope flips sign, the classic SFS ambiguity), and Gauss-Newton started from the falloff
  cue with ``lambda = 0`` reaches one (on a rendered elbow at 80x60: r 0.93 -> 0.86, cost
  below the truth's).  Started from the truth it stays there.  The term on the
  *correction* ``v - g`` walks the solution from the falloff cue, whose slopes have the
  right sign, to the nearby solution of eq. (3).
* The grid is ``solve_width`` pixels wide (:func:`sfs.nearlight.coarse_grid`); the
  correction ``v - g`` is extended past the valid region and bilinearly upsampled onto the
  full-resolution ``g`` (:func:`sfs.nearlight.apply_correction`).

Measured: with ``smoothness=0.01`` and 20 steps at full resolution, a tilted plane and a
sphere rendered with eq. (1) are recovered to 0.2 % relative error (the falloff cue: 19 %
and 13 %; the truncated iteration of :mod:`sfs.nearlight`: 10 % and 6 %); the default
``smoothness=3`` (chosen on noisy elbow renders) leaves ~8 % on the noise-free sphere.  In
``benchmarks/bench_accuracy.py`` (row ``near-light/converged``, 4 poses per scene): on the
rendered oral elbows r 0.930-0.982, -0.026 to +0.008 from the registry's truncated
iteration scene by scene (-0.008 on the mean; worst on the flat section and the
over-exposed frames); SimCol3D 0.892 (0.953 read as gamma 2.2) and sinus Spearman 0.685,
a little above the truncated iteration (0.884 / 0.950 / 0.673) and below the falloff cue
alone (0.909 / 0.955 / 0.716): those scenes are not the Lambertian, isotropic point light
at the lens of eq. (1).  It costs many times the truncated iteration (README, Accuracy,
column ms; the sparse direct solves on the 80-wide grid dominate; conjugate gradients were
faster but stalled, see :func:`_solve_log_depth`).  Hence it is not the default model; it is
the reference for what eq. (3) itself gives.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sfs.errors import SFSConfigError
from sfs.nearlight import MIN_BRIGHTNESS, apply_correction, check_inputs, coarse_grid, falloff_log_depth

#: Continuation of eq. (4): ``lambda`` is ``smoothness`` times these, one step each.
_CONTINUATION = (100.0, 30.0, 10.0, 3.0, 1.0)
#: Steps at the final ``lambda`` stop when ``C`` falls by less than this fraction.
_COST_TOLERANCE = 1e-4
#: Halvings of a Gauss-Newton step before the solve stops.
_LINE_SEARCH = 6


def _difference_operators(valid: np.ndarray, fx: float, fy: float) -> tuple[sp.csr_matrix, sp.csr_matrix,
                                                                               sp.csr_matrix]:
    """Sparse ``d/da``, ``d/db`` and the neighbour-difference Laplacian ``G^T G`` over the valid pixels.

    The derivatives are central differences where both neighbours are valid, one-sided
    where one is, zero where neither is; the rows and columns follow ``valid``'s
    row-major order of True pixels.
    """
    height, width = valid.shape
    index = np.full((height, width), -1, np.int64)
    n = int(valid.sum())
    index[valid] = np.arange(n)
    rows = np.arange(n)
    derivatives = []
    pair_rows, pair_cols = [], []
    for axis, focal in ((1, fx), (0, fy)):
        if axis == 1:
            both = valid[:, :-1] & valid[:, 1:]
            first, second = index[:, :-1][both], index[:, 1:][both]
        else:
            both = valid[:-1] & valid[1:]
            first, second = index[:-1][both], index[1:][both]
        has_forward = np.zeros(n, bool)
        has_backward = np.zeros(n, bool)
        has_forward[first] = True
        has_backward[second] = True
        count = np.maximum(has_forward.astype(np.float64) + has_backward, 1.0)
        forward = np.zeros(n, np.int64)
        backward = np.zeros(n, np.int64)
        forward[first] = second
        backward[second] = first
        weight_forward = focal * has_forward / count
        weight_backward = focal * has_backward / count
        data = np.concatenate([weight_forward[has_forward], weight_backward - weight_forward,
                               -weight_backward[has_backward]])
        cols = np.concatenate([forward[has_forward], rows, backward[has_backward]])
        row_ids = np.concatenate([rows[has_forward], rows, rows[has_backward]])
        derivatives.append(sp.csr_matrix((data, (row_ids, cols)), shape=(n, n)))
        pair_rows.append(first)
        pair_cols.append(second)
    first, second = np.concatenate(pair_rows), np.concatenate(pair_cols)
    k = first.size
    difference = sp.csr_matrix((np.r_[-np.ones(k), np.ones(k)], (np.r_[np.arange(k), np.arange(k)],
                                                                  np.r_[first, second])), shape=(k, n))
    return derivatives[0], derivatives[1], (difference.T @ difference).tocsr()


def _residual(v: np.ndarray, g: np.ndarray, a: np.ndarray, b: np.ndarray, d_da: sp.csr_matrix,
              d_db: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (3) at every valid pixel, and ``dR/dp``, ``dR/dq``."""
    p, q = d_da @ v, d_db @ v
    shading = 1.0 + a * p + b * q
    w_sq = p * p + q * q + shading * shading
    return 2.0 * (v - g) + 0.5 * np.log(w_sq), (p + a * shading) / w_sq, (q + b * shading) / w_sq


def _solve_log_depth(g: np.ndarray, a: np.ndarray, b: np.ndarray, d_da: sp.csr_matrix, d_db: sp.csr_matrix,
                     laplacian: sp.csr_matrix, *, iterations: int, smoothness: float,
                     robust_scale: float) -> np.ndarray:
    """Minimize eq. (4) from ``v = g`` (1-D arrays over the valid pixels); returns ``v``."""
    n = g.size
    identity = sp.identity(n, format="csr")
    v = g.astype(np.float64)
    schedule = [smoothness * level for level in _CONTINUATION]
    previous_cost = np.inf
    for step in range(iterations):
        weight = schedule[min(step, len(schedule) - 1)]
        residual, d_dp, d_dq = _residual(v, g, a, b, d_da, d_db)
        centred = (residual - np.median(residual)) / robust_scale
        robust = 1.0 / (1.0 + centred * centred)

        def cost(candidate: np.ndarray, robust: np.ndarray = robust, weight: float = weight) -> float:
            r = _residual(candidate, g, a, b, d_da, d_db)[0]
            correction = candidate - g
            return float(r @ (robust * r) + weight * correction @ (laplacian @ correction))

        jacobian = 2.0 * identity + sp.diags(d_dp) @ d_da + sp.diags(d_dq) @ d_db
        weighted_t = jacobian.T @ sp.diags(robust)
        # Normal equations of the linearized eq. (4); a direct sparse solve, because conjugate
        # gradients stall on them where the wall is oblique (40 iterations left a tilted plane at 2 %).
        normal = (weighted_t @ jacobian + weight * laplacian).tocsc()
        direction = spla.spsolve(normal, -(weighted_t @ residual + weight * (laplacian @ (v - g))),
                                 permc_spec="MMD_AT_PLUS_A")
        start_cost = cost(v)
        length = 1.0
        for _ in range(_LINE_SEARCH):
            new_cost = cost(v + length * direction)
            if new_cost < start_cost:
                break
            length *= 0.5
        else:
            return v
        v = v + length * direction
        past_schedule = step >= len(schedule) - 1
        if past_schedule and previous_cost - new_cost < _COST_TOLERANCE * previous_cost:
            return v
        previous_cost = new_cost
    return v


def depth_near_light_converged(brightness: np.ndarray, valid_mask: np.ndarray, *, fx: float, fy: float, cx: float,
                               cy: float, iterations: int = 8, smoothness: float = 3.0, robust_scale: float = 0.1,
                               solve_width: int = 80, beam_sigma_deg: float | None = None,
                               min_brightness: float = MIN_BRIGHTNESS) -> np.ndarray:
    """Relative z-depth that minimizes eq. (4) (see the module docstring).

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float
        Linear radiance ``E`` in [0, 1] (gamma removed, highlights replaced).
    valid_mask : ndarray, shape (H, W), bool
        Pixels with a measurement; the others take no part in any residual or gradient.
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels of this image.
    iterations : int
        Most Gauss-Newton steps; 0 returns the falloff cue.  The first five walk
        ``lambda`` down (the continuation), the rest stop at convergence.
    smoothness : float
        Final ``lambda`` of eq. (4), for the ``solve_width`` grid: the weight of neighbour
        differences of the correction ``v - g`` against the residuals.
    robust_scale : float
        Residual of eq. (3) (in ``ln E``) at which a pixel's weight halves.
    solve_width : int
        Eq. (4) is solved on a grid at most this wide (the same aspect); ``g`` keeps the
        full resolution.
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
    if not (isinstance(iterations, int) and 0 <= iterations <= 50):
        raise SFSConfigError(f"iterations must be an integer in [0, 50], got {iterations!r}")
    if not smoothness > 0.0:
        raise SFSConfigError(f"smoothness must be > 0, got {smoothness!r}")
    if not robust_scale > 0.0:
        raise SFSConfigError(f"robust_scale must be > 0, got {robust_scale!r}")
    if not (isinstance(solve_width, int) and solve_width >= 16):
        raise SFSConfigError(f"solve_width must be an integer >= 16, got {solve_width!r}")

    g, _, _ = falloff_log_depth(brightness, fx=fx, fy=fy, cx=cx, cy=cy, beam_sigma_deg=beam_sigma_deg,
                                min_brightness=min_brightness)
    small, valid, (sfx, sfy, scx, scy) = coarse_grid(brightness, np.asarray(valid_mask, dtype=bool), solve_width,
                                                     fx=fx, fy=fy, cx=cx, cy=cy)
    if iterations == 0 or valid.sum() < 3:
        return np.exp(g)
    g_small, a, b = falloff_log_depth(small, fx=sfx, fy=sfy, cx=scx, cy=scy, beam_sigma_deg=beam_sigma_deg,
                                      min_brightness=min_brightness)
    d_da, d_db, laplacian = _difference_operators(valid, sfx, sfy)
    g_valid = g_small[valid].astype(np.float64)
    shape = g_small.shape
    v = _solve_log_depth(g_valid, np.broadcast_to(a, shape)[valid].astype(np.float64),
                         np.broadcast_to(b, shape)[valid].astype(np.float64), d_da, d_db, laplacian,
                         iterations=iterations, smoothness=smoothness, robust_scale=robust_scale)
    correction = np.zeros(shape, np.float32)
    correction[valid] = (v - g_valid).astype(np.float32)
    return apply_correction(g, correction, valid)
