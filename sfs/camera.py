"""The camera: pinhole geometry and response, shared by the SFS core (``sfs/``) and navigation (``nav/``).

:class:`CameraConfig` (field of view or intrinsics, and gamma), the intrinsics of a resized
image (:meth:`CameraConfig.working_pinhole`, :func:`scale_pinhole`) and the cosine of each
pixel ray to the optical axis (:func:`ray_cosine`, cached once for both cores).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sfs.errors import SFSConfigError
from sfs.flatfield import FlatField


def _require_camera(condition: bool, message: str) -> None:
    if not condition:
        raise SFSConfigError(message)


#: Bounds of the field of view, in degrees: below 1 degree the focal length overflows
#: the depth computations into warnings.
MIN_HFOV_DEG = 1.0
MAX_HFOV_DEG = 179.0
#: Largest focal length or principal-point coordinate accepted in ``intrinsics``, in pixels
#: (``abs`` of a NaN compares False, so this also rejects NaN and inf).
MAX_INTRINSIC = 1e6


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Camera geometry and response.

    Attributes
    ----------
    hfov_deg : float
        Horizontal field of view in degrees, used when ``intrinsics`` is not given.
        Endoscopes are wide-angle; 90 degrees is a typical value.  Valid: [:data:`MIN_HFOV_DEG`,
        :data:`MAX_HFOV_DEG`) (below 1 degree the focal length overflows the depth computations;
        180 is no pinhole).
    intrinsics : tuple of 4 floats or None
        ``(fx, fy, cx, cy)`` in pixels of the full-resolution input image.  Valid: four finite
        numbers within +-:data:`MAX_INTRINSIC`, ``fx`` and ``fy`` >= 0.1 (a principal point may lie
        off the image, so ``cx`` and ``cy`` may be negative).
    gamma : float
        Camera response: linear radiance is ``(I / 255) ** gamma``.  1.0 means a linear
        sensor; sRGB-encoded video is close to 2.2.  Valid: [0.1, 5] (the curves of real
        sensors lie well inside; outside it the shading is a step function).
    flat_field : FlatField or None
        The scope's radial falloff ``F(theta)`` (beam x vignetting), calibrated from a white plane
        (:mod:`sfs.flatfield`, ``oralstream calibrate``).  Given, the SFS model and the navigator's
        lumen features read each frame's linear brightness divided by ``F``; the masks (field stop,
        blank, highlights) and the brightness the navigator's gates read
        (``DepthResult.work_recorded_brightness``) stay the recorded frame's.  None (the default) is
        the uncalibrated pipeline, bit for bit: a scope never calibrated has no known falloff, and on
        bench_nav's broad beams the division changes little (docs/accuracy.md, Round 16; on the torus
        renderer's strong falloff it took the steering p90 from 19.7-24.3 to 13.2-16.5 deg).
    """

    hfov_deg: float = 90.0
    intrinsics: tuple[float, float, float, float] | None = None
    gamma: float = 1.0
    flat_field: FlatField | None = None

    def __post_init__(self) -> None:
        for name in ("hfov_deg", "gamma"):
            value = getattr(self, name)
            _require_camera(isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value),
                            f"{name} must be a finite number, got {value!r}")
        _require_camera(self.intrinsics is None or (
            isinstance(self.intrinsics, tuple | list)
            and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in self.intrinsics)),
            f"intrinsics must be four numbers FX,FY,CX,CY or None, got {self.intrinsics!r}")
        _require_camera(MIN_HFOV_DEG <= self.hfov_deg < MAX_HFOV_DEG,
                        f"hfov_deg must be in [{MIN_HFOV_DEG:g}, {MAX_HFOV_DEG:g}), got {self.hfov_deg!r}")
        if self.intrinsics is not None:
            _require_camera(len(self.intrinsics) == 4 and all(abs(v) <= MAX_INTRINSIC for v in self.intrinsics),
                            f"intrinsics must be four finite numbers FX,FY,CX,CY within +-{MAX_INTRINSIC:g} pixels, "
                            f"got {self.intrinsics!r}")
            _require_camera(self.intrinsics[0] >= 0.1 and self.intrinsics[1] >= 0.1,
                            f"intrinsics fx and fy must be >= 0.1 pixels, got {self.intrinsics!r}")
        _require_camera(0.1 <= self.gamma <= 5.0, f"gamma must be in [0.1, 5], got {self.gamma!r}")
        _require_camera(self.flat_field is None or isinstance(self.flat_field, FlatField),
                        f"flat_field must be a FlatField or None, got {type(self.flat_field).__name__}")

    def pinhole(self, height: int, width: int, *, scale: float = 1.0) -> tuple[float, float, float, float]:
        """Return ``(fx, fy, cx, cy)`` for an image of ``height`` x ``width`` pixels.

        ``scale`` maps full-resolution intrinsics to an image resized by the same factor on
        both axes (``scale = working_width / input_width``); a field of view needs none.  For
        a resize that changes the aspect ratio use :meth:`working_pinhole`.
        """
        if self.intrinsics is not None:
            return scale_pinhole(self.intrinsics, scale, scale)
        f = (width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return (f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    def working_pinhole(self, input_shape: tuple[int, int],
                        work_shape: tuple[int, int]) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` of the input image resized to ``work_shape``, each axis by its own factor.

        Parameters
        ----------
        input_shape, work_shape : (H, W)
            Sizes of the input and of the resized (working) image.

        The field of view belongs to the input: a 640x480 input at 90 degrees has fx = fy
        = 320, so resized to 320x320 it has fx = 160 and fy = 213.3 (a square pixel of the
        working image is not square on the sensor).
        """
        (in_h, in_w), (work_h, work_w) = input_shape, work_shape
        return scale_pinhole(self.pinhole(in_h, in_w), work_w / in_w, work_h / in_h)


def scale_pinhole(pinhole: tuple[float, float, float, float], scale_x: float,
                  scale_y: float) -> tuple[float, float, float, float]:
    """Intrinsics ``(fx, fy, cx, cy)`` after resizing the image by ``scale_x`` across and ``scale_y`` down.

    Pixel centres: a resize by ``s`` maps coordinate ``c`` to ``(c + 0.5) * s - 0.5``.
    """
    fx, fy, cx, cy = pinhole
    return (fx * scale_x, fy * scale_y, (cx + 0.5) * scale_x - 0.5, (cy + 0.5) * scale_y - 0.5)


def ray_cosine(shape: tuple[int, int], *, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Cosine of the angle between each pixel's ray and the optical axis.

    Parameters
    ----------
    shape : (H, W)
        Image size.
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels of this image.

    Returns
    -------
    cos_alpha : ndarray, shape (H, W), float32
        Read-only: one array per size and pinhole is shared by every caller (the SFS
        models and navigation's ray distance), computed once.
    """
    return _ray_cosine(tuple(int(v) for v in shape), float(fx), float(fy), float(cx), float(cy))


@lru_cache(maxsize=16)
def _ray_cosine(shape: tuple[int, int], fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    height, width = shape
    x = (np.arange(width, dtype=np.float64) - cx) / fx
    y = (np.arange(height, dtype=np.float64) - cy) / fy
    cos_alpha = (1.0 / np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2)).astype(np.float32)
    cos_alpha.flags.writeable = False
    return cos_alpha
