"""The inverse-square-root cue, ``model="inverse-sqrt"``: depth from brightness alone.

With the light at the camera (an endoscope's tip) and a surface seen roughly head on,
the irradiance falls off as ``E ~ 1 / r^2`` with the distance ``r`` along the pixel's
ray, so ``r ~ 1 / sqrt(E)`` and the z-depth is ``z = r * cos(alpha)``, ``alpha`` the
angle between the ray and the optical axis.  It ignores the surface orientation (the
``cos`` of eq. 1), which makes it the strongest shading-free baseline: any SFS model
must beat it to be worth its cost.
"""

from __future__ import annotations

import numpy as np

from sfs.camera import ray_cosine

__all__ = ["depth_inverse_sqrt", "ray_cosine"]

#: Brightness floor, so a black pixel gives a large finite distance, not infinity.
_MIN_BRIGHTNESS = np.float32(1e-6)


def depth_inverse_sqrt(brightness: np.ndarray, cos_alpha: np.ndarray) -> np.ndarray:
    """Z-depth up to scale, ``cos(alpha) / sqrt(E)``.

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float32
        Linear brightness ``E`` in [0, 1].
    cos_alpha : ndarray, shape (H, W), float32
        From :func:`ray_cosine`.

    Returns
    -------
    depth : ndarray, shape (H, W), float32
        Larger = farther.
    """
    return cos_alpha / np.sqrt(np.maximum(brightness, _MIN_BRIGHTNESS))
