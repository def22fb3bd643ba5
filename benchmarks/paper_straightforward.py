"""A straightforward float64 numpy reading of the paper's equations: a speed yardstick, not project code.

What it contains, and nothing more (issue 14):

* grayscale, ``0.299 R + 0.587 G + 0.114 B`` in float64, scaled to [0, 1];
* **eq. 2**, forward differences ``E_x = E[y, x+1] - E[y, x]``, ``E_y = E[y+1, x] - E[y, x]``
  (zero in the last column / row);
* **eq. 3**, slant ``phi = arccos(E / Emax)`` (``Emax`` the frame's maximum) and tilt
  ``theta = arctan(E_y / E_x)`` as printed;
* **eq. 5 as printed**, ``p = tan(phi) / cos(theta)``, ``q = tan(phi) / sin(theta)``, every
  non-finite value set to 0;
* **eq. 9**, the Poisson equation solved with ``numpy.fft`` (Frankot-Chellappa: ``Z =
  -j (w_x P + w_y Q) / (w_x^2 + w_y^2)``), the frequency grids built for every frame.

No highlight removal, no field stop, no blanking, no normalization.  Its depth is not meant
to be accurate (eq. 5 as printed is singular where a gradient component vanishes); only its
cost is used, as the denominator of ``bench_perf``'s SFS ratio.  The older, slower yardstick
:func:`benchmarks.bench_perf.paper_literal` adds the paper's median/MAD highlight removal with
``scipy.ndimage`` (~1.4 s a 640x480 frame), which is why its ratio is far larger.
"""

from __future__ import annotations

import numpy as np


def paper_straightforward(image: np.ndarray) -> np.ndarray:
    """Depth of one BGR frame by the paper's eq. 2, 3, 5 and 9, read straightforwardly.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        BGR frame.

    Returns
    -------
    depth : ndarray, shape (H, W), float64
        Unnormalized depth (see the module docstring: only its cost matters).
    """
    b, g, r = (image[:, :, k].astype(np.float64) for k in range(3))
    brightness = (0.299 * r + 0.587 * g + 0.114 * b) / 255.0
    # Eq. 2: forward differences.
    e_x = np.zeros_like(brightness)
    e_y = np.zeros_like(brightness)
    e_x[:, :-1] = brightness[:, 1:] - brightness[:, :-1]
    e_y[:-1, :] = brightness[1:, :] - brightness[:-1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Eq. 3: slant from E / Emax, tilt from the gradient's ratio.
        slant = np.arccos(np.clip(brightness / brightness.max(), 0.0, 1.0))
        tilt = np.arctan(e_y / e_x)
        # Eq. 5 as printed; its singularities become 0.
        p = np.tan(slant) / np.cos(tilt)
        q = np.tan(slant) / np.sin(tilt)
    p[~np.isfinite(p)] = 0.0
    q[~np.isfinite(q)] = 0.0
    # Eq. 9: the Poisson equation in the Fourier domain.
    height, width = p.shape
    w_x, w_y = np.meshgrid(np.fft.fftfreq(width) * 2.0 * np.pi, np.fft.fftfreq(height) * 2.0 * np.pi)
    denominator = w_x ** 2 + w_y ** 2
    denominator[0, 0] = 1.0
    z_hat = -1j * (w_x * np.fft.fft2(p) + w_y * np.fft.fft2(q)) / denominator
    z_hat[0, 0] = 0.0
    return np.real(np.fft.ifft2(z_hat))
