"""Order statistics shared by the numeric cores (:mod:`sfs.depth`, :mod:`nav.quality`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["percentiles"]


def percentiles(sample: np.ndarray, q: tuple[float, ...]) -> np.ndarray:
    """``np.percentile(sample, q)`` (its default "linear" method), bit for bit (but for the sign of a zero: which
    of equal order statistics is found), at a fraction of its cost.

    The order statistics the percentiles fall between, then numpy's own interpolation
    (``numpy.lib._function_base_impl._lerp``: from the lower neighbour below the midpoint, from
    the upper one at and above it), without the generic code around it.  The order statistics
    come from one single-``kth`` ``partition`` per percentile, from the highest down, each on the
    part below the previous one, and the upper neighbour of each is the minimum above it: numpy's
    ``partition`` with several ``kth`` at once took 3-10x as long as with one (numpy 2.4, 11 000
    floats), longer than a full sort.  An order statistic is one value whichever way it is found.

    Parameters
    ----------
    sample : ndarray, shape (N,), float
        Non-empty.  With a NaN in it every percentile is NaN, as numpy's.
    q : tuple of float
        Percentiles in [0, 100].

    Returns
    -------
    ndarray, shape (len(q),)
        Of the dtype ``np.percentile`` returns.
    """
    count = sample.size
    # np.maximum.reduce and np.minimum.reduce are ndarray.max and .min without their Python wrappers (~5 us each).
    if np.isnan(np.maximum.reduce(sample, axis=None)):
        return np.full(len(q), np.nan, np.result_type(sample.dtype, np.float64))
    if np.result_type(sample.dtype, np.float64) != np.float64:
        return np.percentile(sample, q)  # (long double: numpy's own)
    # Per percentile, numpy's float64 steps on Python floats (the same IEEE doubles as its arrays of them, without
    # a dozen small array operations): the virtual index, its floor (the last index at and beyond it) and weight.
    lower_index, upper_index, weight = [], [], []
    for percent in q:
        virtual = (count - 1) * (float(percent) / 100.0)
        lower = float(count - 1) if virtual >= count - 1 else float(math.floor(virtual))
        lower_index.append(int(lower))
        upper_index.append(min(int(lower) + 1, count - 1))
        weight.append(virtual - lower)
    ordered = sample.copy()
    values: dict[int, object] = {}
    end = count
    for k in sorted(set(lower_index), reverse=True):
        # ordered[:end] holds the `end` smallest values; put the k-th in place, then its successor.
        part = ordered[:end]
        part.partition(k)
        values[k] = part[k]
        if k + 1 < count and k + 1 not in values:
            values[k + 1] = np.minimum.reduce(part[k + 1:]) if k + 1 < end else ordered[end]
        end = k
    result = []
    for k_low, k_high, t in zip(lower_index, upper_index, weight, strict=True):
        low, high = values[k_low], values[k_high]
        # numpy's _lerp: the difference in the sample's dtype, then float64 (a float32 times a float64 array).
        step = float(high - low)
        result.append(float(high) - step * (1.0 - t) if t >= 0.5 else float(low) + step * t)
    return np.array(result, np.float64)
