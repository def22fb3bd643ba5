"""Order statistics (sfs.stats): numpy's percentile, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from sfs.stats import percentiles


@pytest.mark.parametrize("size", [1, 2, 3, 7, 100, 101, 6999])
def test_percentiles_are_numpys_bit_for_bit(size):
    rng = np.random.default_rng(size)
    with_nan, with_inf = rng.random(size).astype(np.float32), rng.random(size)
    with_nan[size // 2] = np.nan
    with_inf[size // 3] = np.inf
    for sample in (rng.random(size).astype(np.float32), rng.integers(0, 4, size).astype(np.float32),
                   (rng.normal(size=size) * 50).astype(np.float64), with_nan, with_inf):
        for q in ((1.0, 99.0), (0.0, 100.0), (37.5, 50.0), (10.0, 90.0), (10.0, 50.0)):
            with np.errstate(invalid="ignore"):
                expected = np.percentile(sample, q)
            with np.errstate(invalid="ignore"):
                found = percentiles(sample, q)
            assert found.dtype == expected.dtype
            np.testing.assert_array_equal(found, expected)


def test_percentiles_with_signed_zeros_and_infinities_are_numpys_values():
    rng = np.random.default_rng(14)
    for trial in range(600):
        n = int(rng.integers(1, 800))
        scale = rng.choice([1e-30, 1.0, 1e30])
        sample = (rng.standard_normal(n) * scale).astype(np.float32 if trial % 2 else np.float64)
        if trial % 3 == 0:
            sample = np.round(sample * 4) / 4
        sample[rng.random(n) < 0.2] = rng.choice([np.inf, -np.inf, -0.0, 0.0])
        q = tuple(float(v) for v in rng.choice([0, 1, 10, 12.5, 33.3, 50, 90, 99.99, 100], size=int(rng.integers(1, 4)),
                                               replace=False))
        with np.errstate(invalid="ignore"):
            expected, found = np.percentile(sample, q), percentiles(sample, q)
        assert found.dtype == expected.dtype
        assert np.array_equal(found, expected, equal_nan=True), (trial, q)
