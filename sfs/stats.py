"""Order statistics shared by the numeric cores (:mod:`sfs.depth`, :mod:`nav.quality`)."""

from __future__ import annotations

import numpy as np

__all__ = ["percentiles"]


def percentiles(sample: np.ndarray, q: tuple[float, ...]) -> np.ndarray:
    """``np.percentile(sample, q)`` (its default "linear" method), bit for bit, at a fraction of its cost.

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
    virtual = (count - 1) * (np.asarray(q, np.float64) / 100.0)
    # np.maximum.reduce and np.minimum.reduce are ndarray.max and .min without their Python wrappers (~5 us each).
    if np.isnan(np.maximum.reduce(sample, axis=None)):
        return np.full(virtual.shape, np.nan, np.result_type(sample.dtype, np.float64))
    lower = np.floor(virtual)
    above = virtual >= count - 1
    lower[above] = count - 1
    lower_index = lower.astype(np.intp)
    upper_index = np.minimum(lower_index + 1, count - 1)
    ordered = sample.copy()
    values: dict[int, object] = {}
    end = count
    for k in sorted(set(lower_index.tolist()), reverse=True):
        # ordered[:end] holds the `end` smallest values; put the k-th in place, then its successor.
        part = ordered[:end]
        part.partition(k)
        values[k] = part[k]
        if k + 1 < count and k + 1 not in values:
            values[k + 1] = np.minimum.reduce(part[k + 1:]) if k + 1 < end else ordered[end]
        end = k
    low = np.array([values[k] for k in lower_index.tolist()], sample.dtype)
    high = np.array([values[k] for k in upper_index.tolist()], sample.dtype)
    weight = virtual - lower
    step = high - low
    result = np.add(low, step * weight)
    np.subtract(high, step * (1.0 - weight), out=result, where=weight >= 0.5, casting="unsafe")
    return result
