"""numpy's reductions of small 1-D arrays, bit for bit, without the generic Python code around them.

On the navigation's grids (about 10 000 samples) a reduction's arithmetic takes a few microseconds and
numpy's Python wrappers around it (``ndarray.mean`` -> ``numpy._core._methods._mean``, ``np.std``,
``np.percentile``, ``np.partition``) as long again or several times as long, a dozen Python calls each.
Each function here takes numpy's own steps for the one case the navigation uses and returns the same
float of the same type; ``tests/nav/test_features_equivalence.py`` holds them to numpy on random arrays
with ties, signed zeros, NaN and infinities.  Pure: no I/O, no clock.
"""

from __future__ import annotations

import numpy as np


def mean(values: np.ndarray) -> np.floating:
    """``values.mean()`` of a non-empty array of floats (not float16), integers or bools, bit for bit: numpy's own
    steps (``numpy._core._methods._mean``: the sum in the values' dtype, float64 for integers and bools, divided
    by the count as ``intp`` and cast back to the sum's type)."""
    total = np.add.reduce(values, axis=None, dtype=np.float64 if values.dtype.kind in "biu" else None)
    return total.dtype.type(total / np.intp(values.size))


def mean_of_few(values: list[float]) -> float:
    """``float(np.mean(values))`` of one or two Python floats, bit for bit: numpy's sum starts at 0.0 (a -0.0
    alone sums to 0.0) and adds them in order, then divides by the count (more than two: numpy's own)."""
    if len(values) > 2:
        return float(np.mean(values))
    total = 0.0
    for value in values:
        total += value
    return total / len(values)


def std(values: np.ndarray) -> np.floating:
    """``np.std(values)`` of a non-empty 1-D float array, bit for bit: numpy's own steps (``numpy._core._methods._var``
    and ``_std`` at ``axis=None``: the sum kept as a one-element array divided by the count as ``intp``, the
    squared deviations' sum divided by it as a scalar, its square root) without the generic code around them."""
    count = np.intp(values.size)
    mean = np.add.reduce(values, axis=None, keepdims=True)
    np.true_divide(mean, count, out=mean, casting="unsafe")
    deviation = np.subtract(values, mean)
    np.square(deviation, out=deviation)
    total = np.add.reduce(deviation, axis=None)
    variance = total.dtype.type(total / count)
    return variance.dtype.type(np.sqrt(variance))


def percentile(values: np.ndarray, q: float) -> np.floating:
    """``np.percentile(values, q)`` of a non-empty 1-D float array and a Python float ``q``, bit for bit but for
    the sign of a zero (which of equal order statistics is found: a -0.0 for a 0.0, which compare equal).

    numpy's "linear" method as it runs for a scalar ``q``: the virtual index ``(n - 1) * (q / 100)``, the order
    statistics at and above its floor (both the largest at or beyond ``n - 1``), interpolated in the values'
    own dtype by the weight as a Python float (from the lower one below 0.5, from the upper one at and above);
    NaN when a value is NaN.  The order statistics from one single-``kth`` partition and the minimum above it
    (numpy partitions at several ``kth`` at once, several times as long: :func:`sfs.stats.percentiles`).
    """
    n = values.size
    virtual = (n - 1) * np.true_divide(q, 100)
    largest = values.max()
    if np.isnan(largest):
        return values.dtype.type(np.nan)
    if virtual >= n - 1:
        lower_index, lower, upper = -1, largest, largest
    else:
        lower_index = int(np.floor(virtual))
        placed = partitioned(values, lower_index)
        lower, upper = placed[lower_index], placed[lower_index + 1:].min()
    gamma = float(virtual - np.intp(lower_index))
    step = upper - lower
    return upper - step * (1 - gamma) if gamma >= 0.5 else lower + step * gamma


def partitioned(values: np.ndarray, kth: int) -> np.ndarray:
    """``np.partition(values, kth)`` of a 1-D array: numpy's own copy (``order="K"``) partitioned in place."""
    placed = values.copy(order="K")
    placed.partition(kth)
    return placed
