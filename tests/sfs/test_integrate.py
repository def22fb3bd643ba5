"""Gradient integrators (sfs.integrate): the Poisson solve of eq. 9 by DFT and by DCT."""

from __future__ import annotations

import numpy as np
import pytest

from sfs.errors import ImageFormatError
from sfs.integrate import frankot_chellappa, poisson_dct

SHAPE = (48, 64)


def _forward_gradients(z: np.ndarray, *, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2 applied to the surface: z(x + 1) - z(x), wrapping or with a zero last row/column."""
    if periodic:
        return np.roll(z, -1, axis=1) - z, np.roll(z, -1, axis=0) - z
    p = np.zeros_like(z)
    q = np.zeros_like(z)
    p[:, :-1] = np.diff(z, axis=1)
    q[:-1, :] = np.diff(z, axis=0)
    return p, q


def _periodic_surface() -> np.ndarray:
    y, x = np.mgrid[: SHAPE[0], : SHAPE[1]]
    return (3.0 * np.sin(2 * np.pi * 2 * x / SHAPE[1]) * np.cos(2 * np.pi * y / SHAPE[0])
            + np.cos(2 * np.pi * 3 * y / SHAPE[0]))


def _open_surface() -> np.ndarray:
    """A surface whose opposite edges differ (a tilted bowl): not periodic."""
    y, x = np.mgrid[: SHAPE[0], : SHAPE[1]].astype(np.float64)
    return 0.02 * (x - 20.0) ** 2 + 0.01 * (y - 10.0) ** 2 + 0.3 * x + np.sin(x / 7.0) * np.cos(y / 5.0)


# Each solver gets the gradients its boundary condition defines: the DFT the wrapping
# differences, the DCT the open ones (it ignores the last column of p and row of q).
@pytest.mark.parametrize(("integrate", "periodic"), [(frankot_chellappa, True), (poisson_dct, False)])
def test_recovers_a_periodic_surface(integrate, periodic):
    z = _periodic_surface()
    recovered = integrate(*_forward_gradients(z, periodic=periodic))
    # Both are exact least-squares solvers of the discrete equation: machine precision.
    assert np.abs(recovered - (z - z.mean())).max() < 1e-9


def test_dct_recovers_a_non_wrapping_surface_to_machine_precision():
    z = _open_surface()
    p, q = _forward_gradients(z, periodic=False)
    assert np.abs(poisson_dct(p, q) - (z - z.mean())).max() < 1e-9


def test_dft_shows_its_boundary_error_on_a_non_wrapping_surface():
    z = _open_surface()
    p, q = _forward_gradients(z, periodic=False)
    error = np.abs(frankot_chellappa(p, q) - (z - z.mean()))
    # The periodic solver pulls opposite edges together: an error of the order of the
    # surface's edge-to-edge difference (here > 10 % of its range), largest at the border.
    assert error.max() > 0.1 * np.ptp(z)
    interior = error[12:-12, 16:-16].max()
    assert error[[0, -1], :].max() > interior or error[:, [0, -1]].max() > interior


@pytest.mark.parametrize("integrate", [frankot_chellappa, poisson_dct])
def test_float32_in_float32_out(integrate):
    z = _open_surface().astype(np.float32)
    p, q = _forward_gradients(z, periodic=False)
    result = integrate(p, q)
    assert result.dtype == np.float32
    if integrate is poisson_dct:
        # float32 round-off only: 1e-5 of the surface's range.
        assert np.abs(result - (z - z.mean())).max() < 1e-5 * np.ptp(z)


@pytest.mark.parametrize("integrate", [frankot_chellappa, poisson_dct])
def test_zero_gradient_gives_a_flat_surface(integrate):
    zeros = np.zeros(SHAPE)
    assert np.abs(integrate(zeros, zeros)).max() == 0.0


@pytest.mark.parametrize(("integrate", "periodic"), [(frankot_chellappa, True), (poisson_dct, False)])
def test_odd_sizes(integrate, periodic):
    y, x = np.mgrid[:37, :51].astype(np.float64)
    z = np.sin(2 * np.pi * x / 51) + np.cos(2 * np.pi * 2 * y / 37)
    assert np.abs(integrate(*_forward_gradients(z, periodic=periodic)) - (z - z.mean())).max() < 1e-9


def test_rejects_mismatched_shapes():
    with pytest.raises(ImageFormatError, match="same shape"):
        poisson_dct(np.zeros((8, 8)), np.zeros((8, 9)))


def test_rejects_wrong_ndim():
    with pytest.raises(ImageFormatError, match="2-D"):
        frankot_chellappa(np.zeros(8), np.zeros(8))


def test_rejects_integer_dtype():
    with pytest.raises(ImageFormatError, match="float32 or float64"):
        poisson_dct(np.zeros((8, 8), np.int32), np.zeros((8, 8), np.int32))


def test_rejects_nan_gradients():
    p = np.zeros((8, 8))
    p[2, 2] = np.nan
    with pytest.raises(ImageFormatError, match="finite"):
        poisson_dct(p, np.zeros((8, 8)))


def test_rejects_too_small():
    with pytest.raises(ImageFormatError, match="2x2"):
        frankot_chellappa(np.zeros((1, 8)), np.zeros((1, 8)))
