"""Albedo texture smoothing before the near-light model, ``model="near-light-smooth"``.

The near-light model (:mod:`sfs.nearlight`) reads every pixel's brightness as distance: a
constant albedo ``rho`` is assumed, so a dark vessel or a pale patch of mucosa becomes a
pit or a bump.  Albedo texture is fine-grained; the falloff ``1 / r^2`` and the shading
of a wall vary slowly.  A Gaussian low-pass of the linear radiance ``E`` (normalized
convolution: only valid pixels are averaged, so the black field stop and blank pixels do
not darken the edge of the field) keeps the second and damps the first::

    E_s = (G_sigma * (v E)) / (G_sigma * v),     v = valid_mask

and the depth is :func:`sfs.nearlight.depth_near_light` of ``E_s``.  On a wall with
constant albedo the low-pass changes ``ln E`` only by its curvature times ``sigma^2 / 2``,
which is small against the falloff at a width of ~1 % of the focal length.

The width is a property of the scene, not of the pixel grid: it is given as a fraction of
the focal length, ``sigma_x = ALBEDO_SIGMA * fx`` and ``sigma_y = ALBEDO_SIGMA * fy`` pixels
(near the axis, an angle of view in radians).  The same setting then smooths the same
patch of wall whatever size SFS runs at (full 640x480 or the reduced working size of
``SFSConfig.work_size``), and on a working size with another aspect ratio than the input.

Measured (``benchmarks/bench_accuracy.py``; Pearson r after an affine fit, sinus: Spearman
at the SfM points).  ``ALBEDO_SIGMA`` = 0.0125 is 2 px of the 320x240 elbows (fx 160 px),
chosen on the rendered elbows alone at full size (mean r 0.9647 at 0, 0.9664 at 2, 0.9642
at 3 px), the real data held out.  The same setting on 640x480 renders run at full size and
at a 320x240 working size: every scene within 0.003 (r 0.958-0.981 and 0.959-0.983); on a
textured 640x480 render 0.9467 and 0.9468, where a fixed 2 px gives 0.936 at full size.

What it gains depends on the working size, because reducing the image is itself a low-pass
of the albedo.  At ``work_size="full"``: elbows r 0.958-0.980 (mean 0.968) against
0.954-0.974 (0.965) for the near-light model; the real sinus frames 0.696 against 0.673;
SimCol3D 0.886 / 0.950 (linear / gamma-2.2 read) against 0.884 / 0.950.  At the default
``"auto"`` size (240 px wide) the difference is within the scatter: elbows 0.951-0.982
(mean 0.966) against 0.952-0.981 (0.965), scene by scene -0.002 to +0.007; sinus 0.706
against 0.703; SimCol3D 0.892 / 0.950 against 0.889 / 0.950.  Its cost over the near-light
model: README, Accuracy, and ``benchmarks/results/costs.md``.

The sinus frames gain more from wider smoothing of the falloff cue alone (row
``near-light/falloff-smooth.047``, 0.047 of the focal length, 8 px at 480 px wide: 0.812 at
full size; 0.815 with the 8 px chosen on three frames and scored on the other three): their
SfM points sit on texture (median local contrast ``|E / E_s - 1|`` 0.07-0.08 against
0.05-0.07 at random valid pixels), which the unsmoothed cue reads as depth.  That width
costs the rendered elbows (r 0.933-0.966), so it is not this model's setting.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from sfs.errors import ImageFormatError, SFSConfigError
from sfs.nearlight import depth_near_light

if TYPE_CHECKING:
    from sfs.config import SFSConfig
    from sfs.model import ModelContext
    from sfs.preprocess import Preprocessed

#: Standard deviation of the albedo low-pass as a fraction of the focal length (see the module
#: docstring): 2 px of the 320-px-wide, 90-degree rendered elbows (fx = 160 px).
ALBEDO_SIGMA = 0.0125
#: Below this share of valid pixels under the Gaussian, a pixel keeps its own brightness.
_MIN_COVERAGE = 1e-3


def smooth_albedo(brightness: np.ndarray, valid_mask: np.ndarray, *, fx: float, fy: float,
                  sigma: float = ALBEDO_SIGMA) -> np.ndarray:
    """Gaussian low-pass of ``brightness`` over valid pixels only (normalized convolution).

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float
        Linear radiance ``E`` in [0, 1].
    valid_mask : ndarray, shape (H, W), bool
        Pixels with a measurement; only these are averaged.
    fx, fy : float
        Focal lengths in pixels of this image (of the working size, when SFS runs reduced).
    sigma : float
        Standard deviation of the Gaussian as a fraction of the focal length: ``sigma * fx``
        pixels along x, ``sigma * fy`` along y.  0 returns ``brightness`` as float32.

    Returns
    -------
    smoothed : ndarray, shape (H, W), float32
        ``E_s`` of the module docstring on valid pixels; the input's own value where no
        valid pixel is near (``valid_mask`` False far from the field).

    Raises
    ------
    ImageFormatError
        When the arrays' shapes disagree or the brightness is not 2-D.
    SFSConfigError
        For a negative or non-finite ``sigma``, or a focal length that is not finite and > 0.
    """
    brightness = np.asarray(brightness)
    if brightness.ndim != 2:
        raise ImageFormatError(f"brightness must be a 2-D (H, W) array, got shape {brightness.shape}")
    valid_mask = np.asarray(valid_mask)
    if valid_mask.shape != brightness.shape:
        raise ImageFormatError(f"valid_mask shape {valid_mask.shape} differs from brightness shape {brightness.shape}")
    if not (np.isfinite(sigma) and sigma >= 0.0):
        raise SFSConfigError(f"sigma must be a finite number >= 0 (a fraction of the focal length), got {sigma!r}; "
                             "0 turns smoothing off")
    for name, focal in (("fx", fx), ("fy", fy)):
        if not (np.isfinite(focal) and focal > 0.0):
            raise SFSConfigError(f"{name} must be a finite focal length > 0 in pixels, got {focal!r}")
    radiance = brightness.astype(np.float32, copy=True)
    if sigma == 0.0:
        return radiance
    coverage = valid_mask.astype(np.float32)
    # A Gaussian wider than the image averages all of it whatever its width, so the width is capped
    # there: an orthographic stand-in camera (fx ~ 1e6 px) must not cost a 10^7-tap kernel.
    height, width = radiance.shape
    sigma_x, sigma_y = min(sigma * fx, width), min(sigma * fy, height)
    total = cv2.GaussianBlur(radiance * coverage, (0, 0), sigma_x, sigmaY=sigma_y)
    coverage = cv2.GaussianBlur(coverage, (0, 0), sigma_x, sigmaY=sigma_y)
    covered = coverage > _MIN_COVERAGE
    np.divide(total, coverage, out=radiance, where=covered)
    return radiance


def model_near_light_smooth(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    """Registry entry for :data:`sfs.depth.MODELS` (``"near-light-smooth"``): the near-light
    model on the albedo-smoothed brightness, with the near-light model's own defaults."""
    smoothed = smooth_albedo(pre.brightness, pre.valid_mask, fx=context.fx, fy=context.fy)
    return depth_near_light(smoothed, pre.valid_mask, fx=context.fx, fy=context.fy, cx=context.cx, cy=context.cy,
                            min_brightness=max(config.preprocess.dark_threshold, 1e-3))
