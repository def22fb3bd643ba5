"""OpenCV's ``INTER_AREA`` downscale of an 8-bit grey as float32, bit for bit, in fewer passes.

``cv2.resize(gray8.astype(np.float32) * scale, size, interpolation=cv2.INTER_AREA)`` at a
non-integer ratio (640x480 -> 240x180 is 8/3) runs OpenCV's generic area path: a table of
(destination, source, weight) entries per axis (``computeResizeAreaTab``), each source row's
weighted sums along x in float32 in the table's order, then each destination row's weighted
sum of those rows in order.  It is scalar code, ~0.5 ms per 640x480 frame on this project's
machine (the SFS stage's largest OpenCV call, docs/performance.md, round 7).

When both tables repeat with a period (``q`` destination pixels from ``p`` source pixels,
8/3 -> q = 3, p = 8), the same products and sums, in the same order, can be taken over whole
planes: the source columns of one phase of the period are one plane (OpenCV's vectorized
``split`` of 4 interleaved channels, then of ``p / 4``), and each weighted term is one
contiguous multiply or add over a plane.  The arithmetic is OpenCV's: each product is the
float32 product of the same two floats, each sum adds the same floats in the same order (no
FMA in OpenCV's generic loop, none in numpy's elementwise ones), so the result is equal bit for
bit (``tests/sfs/test_resize.py`` against ``cv2.resize`` on rendered frames and odd sizes).
Every other case (integer ratios, which OpenCV computes on another path, upscaling, tables that
do not repeat, ``p`` not a multiple of 4) returns None and the caller uses ``cv2.resize``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["area_plan", "area_resize_gray8"]

#: The longest period (destination pixels) planned: beyond it the planes are too many and too short to pay.
_MAX_PERIOD = 16
#: A term: (source phase within the period, weight as float32).
_Terms = tuple[tuple[int, np.float32], ...]


def _area_tab(ssize: int, dsize: int, scale: float) -> list[tuple[int, int, float]]:
    """OpenCV's ``computeResizeAreaTab`` (imgproc/src/resize.cpp) for one channel, in doubles as there."""
    tab = []
    for dx in range(dsize):
        fsx1 = dx * scale
        fsx2 = fsx1 + scale
        cell = min(scale, ssize - fsx1)
        sx1, sx2 = math.ceil(fsx1), math.floor(fsx2)
        sx2 = min(sx2, ssize - 1)
        sx1 = min(sx1, sx2)
        if sx1 - fsx1 > 1e-3:
            tab.append((dx, sx1 - 1, float(np.float32((sx1 - fsx1) / cell))))
        for sx in range(sx1, sx2):
            tab.append((dx, sx, float(np.float32(1.0 / cell))))
        if fsx2 - sx2 > 1e-3:
            tab.append((dx, sx2, float(np.float32(min(min(fsx2 - sx2, 1.0), cell) / cell))))
    return tab


def _periodic(ssize: int, dsize: int) -> tuple[int, int, tuple[_Terms, ...]] | None:
    """(q, p, the terms of each of the q destination phases) when the axis's table repeats, else None."""
    scale = 1.0 / (dsize / ssize)  # as cv::resize: 1 / inv_scale
    if scale < 1.0 or abs(scale - round(scale)) < np.finfo(np.float64).eps:
        return None  # upscaling, or the integer-ratio path OpenCV takes instead
    tab = _area_tab(ssize, dsize, scale)
    for q in range(1, min(dsize, _MAX_PERIOD) + 1):
        if dsize % q or ssize % (dsize // q):
            continue
        n = dsize // q
        p = ssize // n
        period = [entry for entry in tab if entry[0] < q]
        if len(period) * n != len(tab):
            continue
        size = len(period)
        if all(tab[i] == (period[i % size][0] + q * (i // size), period[i % size][1] + p * (i // size),
                          period[i % size][2]) for i in range(len(tab))):
            if not all(0 <= source < p for _, source, _ in period):
                return None
            terms = tuple(tuple((source, np.float32(alpha)) for d, source, alpha in period if d == r)
                          for r in range(q))
            return q, p, terms
    return None


@lru_cache(maxsize=16)
def area_plan(input_shape: tuple[int, int], size: tuple[int, int]) -> tuple | None:
    """The periodic tables of both axes for ``input_shape`` (H, W) -> ``size`` (w, h), or None (use cv2)."""
    height, width = input_shape
    x_axis = _periodic(width, size[0])
    y_axis = _periodic(height, size[1])
    if x_axis is None or y_axis is None:
        return None
    return x_axis, y_axis


def _weighted_sums(terms: tuple[_Terms, ...], source: np.ndarray, out: np.ndarray) -> None:
    """``out[r] = ((source[j0] a0 + source[j1] a1) + ...)`` over phase r's terms, in the table's order.

    ``source`` and ``out`` have the phase first; each product is the float32 product of the
    same two floats as OpenCV's, summed in the same order.  (One broadcast multiply for every
    phase's weight at once measured slower: 155 against 109 us at 640x480.)
    """
    product = np.empty(out.shape[1:], np.float32)
    for r, phase in enumerate(terms):
        target = out[r]
        np.multiply(source[phase[0][0]], phase[0][1], out=target)
        for j, alpha in phase[1:]:
            np.multiply(source[j], alpha, out=product)
            np.add(target, product, out=target)


def area_resize_gray8(gray8: np.ndarray, scale: np.float32, size: tuple[int, int]) -> np.ndarray | None:
    """``cv2.resize(gray8.astype(np.float32) * scale, size, interpolation=cv2.INTER_AREA)``, or None.

    Parameters
    ----------
    gray8 : ndarray, shape (H, W), uint8
    scale : float32
        The factor to [0, 1] (1 / 255), applied as :func:`sfs.preprocess.to_gray` applies it.
    size : (w, h)

    Returns
    -------
    ndarray, shape (h, w), float32, or None when :func:`area_plan` has no plan for these sizes.
    """
    plan = area_plan(gray8.shape, tuple(size))
    if plan is None:
        return None
    (qx, px, terms_x), (qy, py, terms_y) = plan
    height = gray8.shape[0]
    out_width, out_height = size
    n_x = out_width // qx
    # Source phases as planes: row j of the transpose holds columns j, j + px, ... of every row.
    planes = cv2.transpose(np.ascontiguousarray(gray8).reshape(height * n_x, px)).astype(np.float32)
    planes *= scale  # as to_gray: the same float32 per pixel
    # Along x, phase r of the destination columns from its terms: (qx, H * n_x), each row a plane.
    across = np.empty((qx, height * n_x), np.float32)
    _weighted_sums(terms_x, planes, across)
    # Along y the same on whole rows of the planes (period py rows -> qy rows); the first term
    # is a product, not 0 + a product: the same float for the non-negative values here.
    rows = across.reshape(qx, height // py, py, n_x).transpose(2, 0, 1, 3)
    down = np.empty((qy, qx, out_height // qy, n_x), np.float32)
    _weighted_sums(terms_y, rows, down)
    # Back to raster order: row k * qy + r is down[r, :, k]; column m * qx + s is plane s's column m.
    planar = down.transpose(1, 2, 0, 3).reshape(qx, out_height, n_x)
    return cv2.merge(list(planar)).reshape(out_height, out_width)
