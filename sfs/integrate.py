"""Integration of a gradient field into a surface: the Poisson equation of eq. 9.

Minimizing eq. 6-7, ``sum (z_x - p)^2 + (z_y - q)^2`` over the pixel grid, gives the
discrete Poisson equation ``laplacian(z) = div(p, q)`` (eq. 8-9).  Both solvers here
use the *discrete* operators that match the paper's forward differences (eq. 2):
``z_x(y, x) = z(y, x + 1) - z(y, x)``, the backward-difference divergence, and the
5-point Laplacian they compose to.  So each solver returns the exact least-squares
surface for its boundary condition, not an approximation of a continuous one.

* :func:`frankot_chellappa` solves it with the DFT, as the paper does (Frankot and
  Chellappa 1988): the image is assumed periodic, so where a surface's left and right
  (or top and bottom) edges differ, they are pulled toward each other.
* :func:`poisson_dct` solves it with the DCT-II (Simchony, Chellappa and Shao 1990):
  Neumann boundary (the gradient out of the last row and column is unknown and left
  free), exact for any surface from its own forward differences.

Both compute in the input's floating dtype (float32 is about 1.5x faster than float64
on 480x640 and accurate to ~1e-6 relative, far below what shading gives), cache their
frequency-domain denominators per (shape, dtype), and return a zero-mean surface (the
constant of integration is unknown).

Default (``SFSConfig.integrator = "dct"``), by the numbers of benchmarks/bench_sfs.py:

* from ground-truth gradients, the DCT is the right solver: on the vase's non-wrapping
  crop its RMSE is 0.091 of the depth range against 0.193 for the DFT (equal, 0.060, on
  the whole vase, whose flat background wraps);
* from the paper model's gradients (biased, not integrable) neither wins everywhere:
  on 12 rendered elbow frames (field stop, varied poses) mean r is 0.845 (DCT) vs 0.799
  (DFT); on the 10 SimCol frames (no field stop, walls near at every border, which the
  DFT's periodicity happens to encode) 0.808 vs 0.855; on Mozart 0.24 vs 0.76 (the
  silhouette's clamped slopes leak through the DCT's free border);
* the DCT is also the cheaper of the two (``benchmarks/bench_sfs.py``; ``benchmarks/results/costs.md``).

Endoscope frames with a field stop are the project's case, hence the DCT.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.fft

from sfs.errors import ImageFormatError

#: FFT worker threads: all cores (scipy.fft's -1).
_WORKERS = -1


def _check_gradients(p: np.ndarray, q: np.ndarray) -> np.dtype:
    for name, array in (("p", p), ("q", q)):
        if not isinstance(array, np.ndarray) or array.ndim != 2:
            raise ImageFormatError(f"{name} must be a 2-D array, got {getattr(array, 'shape', type(array).__name__)}")
        if array.dtype not in (np.float32, np.float64):
            raise ImageFormatError(f"{name} must be float32 or float64, got {array.dtype}; cast it with .astype")
        if min(array.shape) < 2:
            raise ImageFormatError(f"{name} must be at least 2x2, got {array.shape}")
    if p.shape != q.shape:
        raise ImageFormatError(f"p and q must have the same shape, got {p.shape} and {q.shape}")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ImageFormatError("p and q must be finite; set unknown gradients to 0")
    return np.result_type(p, q)


@lru_cache(maxsize=8)
def _dft_operators(shape: tuple[int, int], dtype: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conjugate forward-difference symbols and the periodic Laplacian for ``rfft2``."""
    height, width = shape
    real = np.dtype(dtype)
    omega_x = 2.0 * np.pi * np.arange(width // 2 + 1) / width
    omega_y = 2.0 * np.pi * np.fft.fftfreq(height)
    # z(x + 1) - z(x) multiplies the spectrum by exp(i w) - 1; its adjoint is the conjugate.
    conj_dx = (np.exp(-1j * omega_x) - 1.0)[None, :]
    conj_dy = (np.exp(-1j * omega_y) - 1.0)[:, None]
    denominator = np.abs(conj_dx) ** 2 + np.abs(conj_dy) ** 2
    denominator[0, 0] = 1.0
    complex_dtype = np.result_type(real, np.complex64)
    operators = (conj_dx.astype(complex_dtype), conj_dy.astype(complex_dtype), denominator.astype(real))
    for array in operators:
        array.flags.writeable = False
    return operators


@lru_cache(maxsize=8)
def _dct_denominator(shape: tuple[int, int], dtype: str) -> np.ndarray:
    """Eigenvalues of the Neumann 5-point Laplacian in the DCT-II basis."""
    height, width = shape
    eig_x = 2.0 * np.cos(np.pi * np.arange(width) / width) - 2.0
    eig_y = 2.0 * np.cos(np.pi * np.arange(height) / height) - 2.0
    denominator = eig_y[:, None] + eig_x[None, :]
    denominator[0, 0] = 1.0
    denominator = denominator.astype(np.dtype(dtype))
    denominator.flags.writeable = False
    return denominator


def frankot_chellappa(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Integrate a gradient field with the DFT (periodic boundary), the paper's solver.

    Parameters
    ----------
    p, q : ndarray, shape (H, W), float32 or float64
        Forward-difference gradients ``z(y, x + 1) - z(y, x)`` and
        ``z(y + 1, x) - z(y, x)`` (eq. 2 applied to the surface), wrapping around.

    Returns
    -------
    z : ndarray, shape (H, W), dtype of the inputs
        The zero-mean periodic least-squares surface (eq. 9).
    """
    dtype = _check_gradients(p, q)
    conj_dx, conj_dy, denominator = _dft_operators(p.shape, dtype.str)
    p_hat = scipy.fft.rfft2(p.astype(dtype, copy=False), workers=_WORKERS)
    q_hat = scipy.fft.rfft2(q.astype(dtype, copy=False), workers=_WORKERS)
    z_hat = (conj_dx * p_hat + conj_dy * q_hat) / denominator
    z_hat[0, 0] = 0.0
    return scipy.fft.irfft2(z_hat, s=p.shape, workers=_WORKERS).astype(dtype, copy=False)


def poisson_dct(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Integrate a gradient field with the DCT (Neumann boundary).

    Parameters
    ----------
    p, q : ndarray, shape (H, W), float32 or float64
        Forward-difference gradients as in :func:`frankot_chellappa`; the last column of
        ``p`` and the last row of ``q`` (which would reach outside the image) are ignored.

    Returns
    -------
    z : ndarray, shape (H, W), dtype of the inputs
        The zero-mean least-squares surface (eq. 9) with free boundary.
    """
    dtype = _check_gradients(p, q)
    p = p.astype(dtype, copy=False)
    q = q.astype(dtype, copy=False)
    # Backward-difference divergence, the adjoint of the forward difference (eq. 8-9),
    # with the last column of p and the last row of q taken as 0 (they are ignored):
    # built in one new array rather than on zeroed copies of p and q, and transformed in
    # place (0.6 of the CPU time, and two 480x640 temporaries fewer).
    divergence = p + q
    divergence[:, -1] = q[:, -1]
    divergence[-1, :] = p[-1, :]
    divergence[-1, -1] = 0.0
    divergence[:, 1:] -= p[:, :-1]
    divergence[1:, :] -= q[:-1, :]
    spectrum = scipy.fft.dctn(divergence, type=2, norm="ortho", workers=_WORKERS, overwrite_x=True)
    spectrum /= _dct_denominator(p.shape, dtype.str)
    spectrum[0, 0] = 0.0
    return scipy.fft.idctn(spectrum, type=2, norm="ortho", workers=_WORKERS, overwrite_x=True).astype(
        dtype, copy=False)


#: Integrator by ``SFSConfig.integrator`` name.
INTEGRATORS = {"dct": poisson_dct, "dft": frankot_chellappa}
