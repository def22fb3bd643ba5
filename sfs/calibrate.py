"""A white-plane image, as a camera delivers it, to the scope's falloff (:class:`sfs.flatfield.FlatField`).

The image is read as every frame is (:func:`sfs.preprocess.to_gray`), linearized with the camera's
gamma, its field stop fitted (:func:`sfs.preprocess.fit_field_stop`), and the falloff fitted over the
field at the full image size with the camera's intrinsics (:func:`sfs.flatfield.estimate_flat_field`).
The profile is in ray angle, so it serves any working size of the same camera.
"""

from __future__ import annotations

import numpy as np

from sfs.camera import CameraConfig
from sfs.config import PreprocessConfig
from sfs.flatfield import DEFAULT_TERMS, FlatField, estimate_flat_field
from sfs.preprocess import fit_field_stop, to_gray


def flat_field_from_image(image: np.ndarray, camera: CameraConfig, *, distance_mm: float,
                          light_offset_mm: tuple[float, float] = (0.0, 0.0),
                          preprocess: PreprocessConfig | None = None, terms: int = DEFAULT_TERMS) -> FlatField:
    """Estimate the falloff from one image of a white Lambertian plane across the axis at ``distance_mm``.

    Parameters
    ----------
    image : ndarray
        (H, W) gray, (H, W, 3) BGR or (H, W, 4) BGRA, as :func:`sfs.preprocess.to_gray` takes.
    camera : CameraConfig
        The camera's geometry (field of view or intrinsics) and gamma; its ``flat_field`` is ignored.
    distance_mm, light_offset_mm, terms :
        See :func:`sfs.flatfield.estimate_flat_field`.
    preprocess : PreprocessConfig or None
        Its ``field_stop`` and ``field_stop_threshold`` find the field (default ``PreprocessConfig()``).

    Raises
    ------
    ImageFormatError
        For an unusable image, or one that is no lit white plane.
    SFSConfigError
        For a bad distance, offset or a falloff out of range.
    """
    config = PreprocessConfig() if preprocess is None else preprocess
    gray = to_gray(image)
    height, width = gray.shape
    field = fit_field_stop(gray, threshold=config.field_stop_threshold).mask if config.field_stop else \
        np.ones(gray.shape, dtype=bool)
    fx, fy, cx, cy = camera.pinhole(height, width)
    brightness = gray.astype(np.float64) ** camera.gamma
    return estimate_flat_field(brightness, field, fx=fx, fy=fy, cx=cx, cy=cy, distance_mm=distance_mm,
                               light_offset_mm=light_offset_mm, terms=terms)
