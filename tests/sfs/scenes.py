"""Analytic test scenes with known depth: orthographic Lambertian surfaces, light [0, 0, 1].

The paper's own assumptions (Sec. III): Lambertian, constant albedo, light along the view
axis, so the brightness is ``E = n . l = 1 / sqrt(1 + h_x^2 + h_y^2)`` for a height map
``h`` (toward the camera).  Depth (distance from the camera) is ``-h`` up to an offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from sfs.preprocess import to_gray
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow


@dataclass(frozen=True)
class Scene:
    """Brightness in [0, 1] (float32), the true depth (larger = farther) and where it is defined."""

    brightness: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def sphere(height: int = 120, width: int = 160, *, radius: float = 50.0) -> Scene:
    """A hemisphere bulging toward the camera over a black background."""
    y, x = np.mgrid[:height, :width].astype(np.float64)
    r2 = (x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2
    mask = r2 < radius**2
    h = np.sqrt(np.clip(radius**2 - r2, 0.0, None))
    brightness = np.where(mask, h / radius, 0.0)
    return Scene(brightness.astype(np.float32), (-h).astype(np.float32), mask)


def smooth_surface(height: int = 128, width: int = 160, *, seed: int = 0, amplitude: float = 12.0,
                   sigma: float = 10.0) -> Scene:
    """A smooth random height field (Gaussian-filtered noise) lit frontally; defined everywhere."""
    rng = np.random.default_rng(seed)
    h = scipy.ndimage.gaussian_filter(rng.standard_normal((height, width)), sigma, mode="reflect")
    h *= amplitude / h.std()
    h_y, h_x = np.gradient(h)
    brightness = 1.0 / np.sqrt(1.0 + h_x**2 + h_y**2)
    return Scene(brightness.astype(np.float32), (-h).astype(np.float32), np.ones_like(h, bool))


def to_uint8(brightness: np.ndarray) -> np.ndarray:
    """Encode brightness in [0, 1] as an 8-bit gray image."""
    return np.round(np.clip(brightness, 0.0, 1.0) * 255.0).astype(np.uint8)


def fitted_pearson(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    """Pearson r of estimate vs truth on ``mask`` (invariant to the best scale and offset fit)."""
    return float(np.corrcoef(estimate[mask].astype(np.float64), truth[mask].astype(np.float64))[0, 1])


#: A dark, broad-beam view (bench_nav's fresh5 clip 9701, frame 10): a weak light close to the lens,
#: a dark textured wall, half the rim under a blade's shadow and a black lumen inside the field.
DIM_SCENE = ElbowScene(semi_axes_mm=(15.183, 8.577), bend_radius_mm=52.214, bend_angle_deg=34.871,
                       bend_direction_deg=122.886, albedo=0.674, albedo_variation=0.759, albedo_seed=9701)
DIM_CAMERA = EndoscopeCamera(width=240, height=180, hfov_deg=55.783, light_offset_mm=(0.386, -0.174),
                             beam_sigma_deg=83.584, light_power=120.911, noise_sigma=1.0)
DIM_SHADOW = RimShadow(angle_deg=169.335, span_deg=180.026, depth=0.423, darkness=0.033)


def dim_rendering(pose: TipPose, seed: int, camera: EndoscopeCamera = DIM_CAMERA) -> tuple[np.ndarray, np.ndarray]:
    """The dim view's gray image and the renderer's field mask."""
    rendering = render_elbow(DIM_SCENE, camera, pose, highlights=28, seed=seed)
    image, _ = occlude(rendering.image, rendering.field_mask, (DIM_SHADOW,))
    return to_gray(image), rendering.field_mask


DIM_POSE = TipPose(s_mm=6.35, offset_mm=(-1.68, -0.22), yaw_deg=-32.0, pitch_deg=10.8)

