"""A second, independent endoscope renderer: a bent tube as a torus, for held-out navigation figures.

The project's renderer (:mod:`sfs.render`) made every rendered family the navigation was tuned
and reported on; a family drawn from it shares its geometry, its reflectance and its camera,
so a figure held out by parameters is not held out by model.  This module shares none of its
code and none of its modelling choices:

* **Geometry**: the tube is a torus, bend radius ``R`` and tube radius ``r``, intersected exactly
  (the ray-torus quartic, solved per pixel by the eigenvalues of its companion matrix, then
  polished by Newton steps); :mod:`sfs.render` marches a swept elliptic tube.
* **Reflectance**: Oren-Nayar (roughness ``sigma``), not Lambert, so grazing walls are
  brighter than a Lambertian SFS expects; Blinn-Phong wet highlights on a wet mask; an
  inter-reflection term (a low-pass of the direct light, ``kappa``) that lifts the far lumen.
* **Light and camera**: a point light off the lens by ``light_offset_mm`` with a ``cos^m`` beam
  (not a Gaussian), inverse-square falloff, ``cos^4`` lens vignetting, a slow auto-exposure,
  shot and read noise, sRGB encoding and a JPEG round trip at ``jpeg_quality``.  Colour: one
  signal, clipped at full scale and encoded, then scaled per channel by ``tint`` (red 1), so only
  the red channel reaches 255, as tissue's red does first (a simplification: a real sensor
  clips each channel at its own level).
* **Texture**: a solid albedo (random sinusoids of the 3-D point, mm) with dark vessel lines, and a wet mask.

Truth is defined as for the project's renderer, so the figures compare: the lumen ahead is the
farthest centreline point (sampled every 0.5 mm) that the camera sees along a straight line
inside the tube; ``lumen_dir`` is the unit vector to it in the camera frame (x right, y down,
z forward).  Stretches: ``normal``; ``out of view`` (the lumen point outside the field stop);
``lens covered`` (the lens against lit tissue: a near-uniform tinted field); ``over-exposed``
(gain x6).

World frame: the centreline starts at the origin heading +z and bends toward +x around the
torus centre ``(R, 0, 0)``, whose axis is y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import cv2
import numpy as np

#: Centreline samples for the lumen truth, mm of arc.
TRUTH_STEP_MM = 0.5
#: A line of sight must keep this share of the tube radius from the wall.
SIGHT_MARGIN = 0.97


@dataclass(frozen=True)
class TorusScene:
    """One clip's world and camera (all lengths in mm, angles in degrees)."""

    bend_radius_mm: float = 25.0
    tube_radius_mm: float = 8.0
    hfov_deg: float = 90.0
    #: Field stop radius as a share of half the image's smaller side.
    field_stop: float = 0.98
    light_offset_mm: tuple[float, float] = (1.5, 0.0)
    beam_power: float = 2.0
    roughness: float = 0.3
    interreflection: float = 0.08
    specular: float = 0.6
    shininess: float = 40.0
    wet_fraction: float = 0.3
    albedo_contrast: float = 0.25
    vessel_density: float = 1.0
    #: BGR reflectance of the tissue.
    tint: tuple[float, float, float] = (0.42, 0.55, 1.0)
    jpeg_quality: int = 85
    full_well: float = 3000.0
    read_noise: float = 3.0
    seed: int = 0


@dataclass(frozen=True)
class TorusPose:
    """The tip: lateral offset from the centreline (mm, along world x and y), then yaw, pitch, roll."""

    offset_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True)
class TorusFrame:
    image: np.ndarray
    field_mask: np.ndarray
    lumen_dir: np.ndarray
    lumen_xy: tuple[float, float] | None
    stretch: str
    occluded: np.ndarray | None = None


def _rotation(pose: TorusPose) -> np.ndarray:
    """Camera-to-world rotation: yaw about the camera's y (down) axis, pitch about x, roll about the view axis."""
    y, p, r = (math.radians(v) for v in (pose.yaw_deg, pose.pitch_deg, pose.roll_deg))
    yaw = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    pitch = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    roll = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return yaw @ pitch @ roll


def intrinsics(width: int, height: int, hfov_deg: float) -> tuple[float, float, float, float]:
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return f, f, (width - 1) / 2.0, (height - 1) / 2.0


def intersect_torus(origin: np.ndarray, directions: np.ndarray, big: float, small: float) -> np.ndarray:
    """Smallest positive distance along each unit direction from ``origin`` (relative to the torus centre) to the torus.

    The torus ``(|p|^2 + R^2 - r^2)^2 = 4 R^2 (x^2 + z^2)`` (axis y); from inside the tube every
    ray hits it.  NaN where no positive real root is found.
    """
    o = origin.astype(np.float64)
    d = directions.reshape(-1, 3).astype(np.float64)
    b = d @ o
    k = float(o @ o) + big * big - small * small
    a2 = d[:, 0] ** 2 + d[:, 2] ** 2
    a1 = d[:, 0] * o[0] + d[:, 2] * o[2]
    a0 = o[0] ** 2 + o[2] ** 2
    c3 = 4.0 * b
    c2 = 4.0 * b * b + 2.0 * k - 4.0 * big * big * a2
    c1 = 4.0 * b * k - 8.0 * big * big * a1
    c0 = np.full_like(b, k * k - 4.0 * big * big * a0)
    companion = np.zeros((d.shape[0], 4, 4))
    companion[:, 0, :] = -np.stack([c3, c2, c1, c0], axis=1)
    companion[:, 1, 0] = companion[:, 2, 1] = companion[:, 3, 2] = 1.0
    roots = np.linalg.eigvals(companion)
    real = np.abs(roots.imag) <= 1e-6 * np.maximum(1.0, np.abs(roots.real))
    t = np.where(real & (roots.real > 1e-9), roots.real, np.inf).min(axis=1)
    # Newton polish on the quartic itself.
    for _ in range(3):
        f = (((t + c3) * t + c2) * t + c1) * t + c0
        df = ((4.0 * t + 3.0 * c3) * t + 2.0 * c2) * t + c1
        step = np.where(np.isfinite(t) & (df != 0.0), f / np.where(df == 0.0, 1.0, df), 0.0)
        t = t - step
    t[~np.isfinite(t) | (t <= 0.0)] = np.nan
    return t.reshape(directions.shape[:-1])


def _smooth_field(points: np.ndarray, rng: np.random.Generator, wavelength_mm: float, terms: int = 6) -> np.ndarray:
    """A smooth random solid field of 3-D points (mm, shape (..., 3)), about zero mean and unit spread.

    A solid texture has no seam, unlike one of surface angles.
    """
    out = np.zeros(points.shape[:-1])
    for _ in range(terms):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        freq = rng.uniform(0.6, 1.6) * 2.0 * math.pi / wavelength_mm
        out += np.sin(freq * (points @ direction) + rng.uniform(0.0, 2.0 * math.pi))
    return out / math.sqrt(terms / 2.0)


def _field_mask(width: int, height: int, field_stop: float) -> np.ndarray:
    rows, cols = np.mgrid[0:height, 0:width]
    radius = field_stop * min(width, height) / 2.0
    return (cols - (width - 1) / 2.0) ** 2 + (rows - (height - 1) / 2.0) ** 2 <= radius * radius


def lumen_truth(scene: TorusScene, pose: TorusPose) -> np.ndarray:
    """Unit vector, camera frame, to the farthest centreline point seen along a line inside the tube."""
    big, small = scene.bend_radius_mm, scene.tube_radius_mm
    origin = np.array([pose.offset_mm[0], pose.offset_mm[1], 0.0])
    centre = np.array([big, 0.0, 0.0])
    phis = np.arange(1, int(math.pi * big / TRUTH_STEP_MM)) * TRUTH_STEP_MM / big
    points = centre + big * np.stack([-np.cos(phis), np.zeros_like(phis), np.sin(phis)], axis=1)
    s = np.linspace(0.0, 1.0, 64)[None, :, None]
    segment = origin + s * (points[:, None, :] - origin)
    q = segment - centre
    ring = np.hypot(q[..., 0], q[..., 2])
    wall = np.hypot(ring - big, q[..., 1])
    seen = np.all(wall <= SIGHT_MARGIN * small, axis=1)
    index = int(np.nonzero(seen)[0].max()) if seen.any() else 0
    world = points[index] - origin
    camera = _rotation(pose).T @ world
    return camera / np.linalg.norm(camera)


def project(direction: np.ndarray, width: int, height: int, hfov_deg: float) -> tuple[float, float] | None:
    """Normalized image position (x right, y down, -1..1 over the half size) of a camera-frame direction."""
    if direction[2] <= 1e-6:
        return None
    fx, fy, cx, cy = intrinsics(width, height, hfov_deg)
    col, row = cx + fx * direction[0] / direction[2], cy + fy * direction[1] / direction[2]
    return (col - (width - 1) / 2.0) / (width / 2.0), (row - (height - 1) / 2.0) / (height / 2.0)


class TorusRenderer:
    """Renders a clip's frames; holds the auto-exposure state and the noise generator."""

    def __init__(self, scene: TorusScene, width: int, height: int) -> None:
        self.scene, self.width, self.height = scene, width, height
        self.field_mask = _field_mask(width, height, scene.field_stop)
        fx, fy, cx, cy = intrinsics(width, height, scene.hfov_deg)
        rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
        rays = np.stack([(cols - cx) / fx, (rows - cy) / fy, np.ones_like(cols)], axis=-1)
        self._cos_axis = 1.0 / np.linalg.norm(rays, axis=-1)
        self._rays = rays * self._cos_axis[..., None]
        self._rng = np.random.default_rng(scene.seed)
        texture_rng = np.random.default_rng(scene.seed + 7919)
        self._texture_seeds = [int(v) for v in texture_rng.integers(0, 2**31, 4)]
        self._exposure: float | None = None

    def _texture(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Albedo (around 1) and wet mask of surface points (world mm, shape (..., 3))."""
        scene = self.scene
        rngs = [np.random.default_rng(s) for s in self._texture_seeds]
        albedo = 1.0 + scene.albedo_contrast * _smooth_field(points, rngs[0], 9.0) * 0.6
        albedo += scene.albedo_contrast * _smooth_field(points, rngs[1], 2.5) * 0.4
        # Vessels: thin dark sheets of a warped solid field where they cut the wall.
        warp = 1.5 * _smooth_field(points, rngs[2], 6.0)
        axis = rngs[2].normal(size=3)
        phase = points @ (axis / np.linalg.norm(axis)) * 0.35 + warp
        vessels = np.abs(np.sin(2.0 * math.pi * phase / (6.0 / scene.vessel_density)))
        albedo *= 1.0 - 0.45 * np.exp(-((vessels / 0.06) ** 2))
        wet = _smooth_field(points, rngs[3], 4.0) > _wet_threshold(scene.wet_fraction)
        return np.clip(albedo, 0.2, 2.0), wet

    def radiance(self, pose: TorusPose) -> np.ndarray:
        """Linear radiance per pixel (arbitrary units, before exposure), NaN outside the field stop."""
        scene = self.scene
        big, small = scene.bend_radius_mm, scene.tube_radius_mm
        rotation = _rotation(pose)
        origin = np.array([pose.offset_mm[0], pose.offset_mm[1], 0.0])
        centre = np.array([big, 0.0, 0.0])
        directions = self._rays @ rotation.T
        inside = self.field_mask
        t = np.full(self.field_mask.shape, np.nan)
        t[inside] = intersect_torus(origin - centre, directions[inside], big, small)
        hit = origin + t[..., None] * directions
        q = hit - centre
        ring = np.hypot(q[..., 0], q[..., 2])
        core = np.stack([q[..., 0] / ring * big, np.zeros_like(ring), q[..., 2] / ring * big], axis=-1)
        normal = -(q - core)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        light = origin + rotation @ np.array([scene.light_offset_mm[0], scene.light_offset_mm[1], 0.0])
        to_light = light - hit
        distance = np.linalg.norm(to_light, axis=-1)
        l_dir = to_light / distance[..., None]
        v_dir = -directions
        cos_i = np.clip(np.sum(normal * l_dir, axis=-1), 0.0, 1.0)
        cos_r = np.clip(np.sum(normal * v_dir, axis=-1), 1e-6, 1.0)
        # Oren-Nayar: A + B max(0, cos(phi_i - phi_r)) sin(alpha) tan(beta).
        s2 = scene.roughness ** 2
        a_term, b_term = 1.0 - 0.5 * s2 / (s2 + 0.33), 0.45 * s2 / (s2 + 0.09)
        li = l_dir - cos_i[..., None] * normal
        vr = v_dir - cos_r[..., None] * normal
        norms = np.linalg.norm(li, axis=-1) * np.linalg.norm(vr, axis=-1)
        cos_phi = np.where(norms > 1e-9, np.sum(li * vr, axis=-1) / np.maximum(norms, 1e-9), 1.0)
        theta_i, theta_r = np.arccos(cos_i), np.arccos(cos_r)
        alpha, beta = np.maximum(theta_i, theta_r), np.minimum(theta_i, theta_r)
        oren = cos_i * (a_term + b_term * np.maximum(0.0, cos_phi) * np.sin(alpha) * np.tan(beta))
        beam_cos = np.clip(-np.sum(l_dir * (rotation @ np.array([0.0, 0.0, 1.0])), axis=-1), 0.0, 1.0)
        falloff = beam_cos ** scene.beam_power / np.maximum(distance, 1e-3) ** 2
        albedo, wet = self._texture(np.nan_to_num(hit))
        direct = albedo * oren * falloff
        half = l_dir + v_dir
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        spec = scene.specular * wet * np.clip(np.sum(normal * half, axis=-1), 0.0, 1.0) ** scene.shininess * falloff
        direct = np.nan_to_num(direct) * inside
        glow = cv2.GaussianBlur(direct.astype(np.float32), (0, 0), 0.15 * self.width).astype(np.float64)
        out = direct + scene.interreflection * albedo * np.nan_to_num(glow) + np.nan_to_num(spec)
        out *= self._cos_axis ** 4
        return np.where(inside, out, np.nan)

    def white_plane(self, distance_mm: float) -> np.ndarray:
        """A white Lambertian plane across the optical axis at ``distance_mm``, through this camera: BGR uint8.

        The calibration target of ``oralstream calibrate``: this renderer's light (the ``cos^m`` beam from
        the light at its offset, inverse square), ``cos^4`` vignetting and sensor (auto-exposure settled on
        the plane, noise, sRGB, JPEG), the clip's tint; a matte target (Lambert: roughness 0), albedo 1,
        no inter-reflection (a plane sends none to itself) and no wet spots.  Uses the renderer's noise
        generator: call it on a renderer of its own, not on one rendering a clip.
        """
        scene = self.scene
        hit = self._rays * (distance_mm / self._rays[..., 2])[..., None]
        to_light = np.array([scene.light_offset_mm[0], scene.light_offset_mm[1], 0.0]) - hit
        distance = np.linalg.norm(to_light, axis=-1)
        l_dir = to_light / distance[..., None]
        cos_i = np.clip(-l_dir[..., 2], 0.0, 1.0)  # the plane's normal (0, 0, -1); the beam's axis is +z
        radiance = cos_i * cos_i ** scene.beam_power / np.maximum(distance, 1e-3) ** 2 * self._cos_axis ** 4
        self._exposure = None  # settled on the plane at once, as a calibration waits for the exposure to settle
        return self._sensor(np.where(self.field_mask, radiance, np.nan), 1.0)

    def _sensor(self, radiance: np.ndarray, gain: float) -> np.ndarray:
        """Auto-exposure (slow), gain, shot and read noise, clipping, sRGB and JPEG: BGR uint8."""
        scene = self.scene
        inside = self.field_mask
        level = float(np.quantile(radiance[inside], 0.995)) if inside.any() else 1.0
        target = 0.85 / max(level, 1e-12)
        self._exposure = target if self._exposure is None else math.exp(
            0.7 * math.log(self._exposure) + 0.3 * math.log(target))
        linear = np.nan_to_num(radiance) * self._exposure * gain
        electrons = np.clip(linear, 0.0, 4.0) * scene.full_well
        noisy = self._rng.poisson(electrons).astype(np.float64) + self._rng.normal(0.0, scene.read_noise,
                                                                                    electrons.shape)
        value = np.clip(noisy / scene.full_well, 0.0, 1.0)
        encoded = np.where(value <= 0.0031308, 12.92 * value, 1.055 * value ** (1.0 / 2.4) - 0.055)
        bgr = np.stack([encoded * c for c in scene.tint], axis=-1) * inside[..., None]
        image = np.clip(np.rint(bgr * 255.0), 0, 255).astype(np.uint8)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, scene.jpeg_quality])
        if not ok:
            raise RuntimeError("OpenCV could not JPEG-encode a rendered frame")
        return cv2.imdecode(jpeg, cv2.IMREAD_COLOR)

    def covered(self) -> np.ndarray:
        """The lens against lit tissue: a near-uniform, slightly graded field, through the same sensor."""
        rows, cols = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        plane = np.stack([cols * 0.05, rows * 0.05, np.zeros_like(cols)], axis=-1)
        grade = 1.0 + 0.08 * (cols / self.width - 0.5) + 0.05 * _smooth_field(plane, self._rng, 3.0)
        radiance = np.where(self.field_mask, grade, np.nan)
        exposure = self._exposure
        self._exposure = 0.55  # the lit tissue fills the view: mid-grey, not the lumen's exposure
        image = self._sensor(radiance, 1.0)
        self._exposure = exposure
        return image

    def frame(self, pose: TorusPose, stretch: str = "normal", gain: float = 1.0) -> TorusFrame:
        direction = lumen_truth(self.scene, pose)
        xy = project(direction, self.width, self.height, self.scene.hfov_deg)
        if stretch == "lens covered":
            image = self.covered()
        else:
            image = self._sensor(self.radiance(pose), gain)
        if stretch == "normal" and not _in_field(xy, self.width, self.height, self.field_mask):
            stretch = "out of view"
        return TorusFrame(image=image, field_mask=self.field_mask, lumen_dir=direction, lumen_xy=xy, stretch=stretch)


def _wet_threshold(fraction: float) -> float:
    """Threshold of a unit-spread smooth field above which about ``fraction`` of the surface lies."""
    return NormalDist().inv_cdf(1.0 - min(max(fraction, 1e-3), 1.0 - 1e-3))


def _in_field(xy: tuple[float, float] | None, width: int, height: int, mask: np.ndarray) -> bool:
    if xy is None:
        return False
    col, row = round(xy[0] * width / 2 + (width - 1) / 2), round(xy[1] * height / 2 + (height - 1) / 2)
    return 0 <= row < height and 0 <= col < width and bool(mask[row, col])
