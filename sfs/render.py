"""Physical forward renderer of the paper's "oral elbow", seen from an endoscope inside it.

No public oral-cavity recording has depth ground truth, so the project makes its own: a
bent tube of elliptical cross-section (the paper's hypothesis, Sec. III) lit by a point
light at the scope tip and imaged by a perspective pinhole camera.

Geometry (all lengths in mm).  The tube's centreline is a straight run of
``straight_mm`` along +Z from the origin, a circular bend of radius ``bend_radius_mm``
through ``bend_angle_deg`` toward ``bend_direction_deg``, and a straight exit run of
``exit_mm``.  The cross-section frame (local x, local y, tangent) is carried along the
centreline by parallel transport, so a tip at the start with no yaw or pitch sees local
x as image right and local y as image down.  The first run extends backward without
end (the camera may look back); the far end is left **open**: rays that leave through it
hit nothing, get NaN depth and render black, like the dark lumen of a real airway.

Photometry.  Radiance at a pixel is the Lambertian image irradiance equation of a point
light with inverse-square falloff (Okatani & Deguchi 1997; Prados & Faugeras 2005)::

    L = light_power * albedo * cos(incidence) * beam(angle off the light axis) / r_light**2

with the true wall normal, ``r_light`` the distance light -> surface point and ``beam`` a
Gaussian in angle (``beam_sigma_deg``) or 1.  Wet specular spots, bright teeth-like
patches, sensor noise, gamma encoding ``I = 255 * L ** (1 / gamma)``, 8-bit quantization
and the scope's field stop are optional layers on top.

Lumen truth.  The lumen ahead is the farthest centreline point (sampled every 0.5 mm
ahead of the tip, up to the open end) that the tip's optical centre sees along a
straight line inside the tube.  ``lumen_dir`` is the unit vector to it in the camera
frame (always defined); ``lumen_xy`` is its normalized image position, or None when it is
behind the camera or projects outside the image rectangle.

Intersection.  The tube's inside-function is the elliptical section radius around the
nearest centreline point.  In the straight runs a ray's hit is the exact root of the
elliptic-cylinder quadratic; in the bend the ray is sphere-traced with a conservative
bound of the distance to the wall (steps of at least 0.2 mm) and the crossing bisected to
~1e-5 mm.  A 640x480 frame takes ~0.3 s of CPU, 320x240 ~0.1 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sfs.errors import SFSConfigError

#: Names accepted by ``EndoscopeCamera.field_stop``.
FIELD_STOPS = ("circle", "crop", "none")
#: Names accepted by :func:`render_orthographic`.
ORTHO_KINDS = ("sphere", "random")

# Mucosa is reddish; BGR reflectance tint, normalized below so its luma is 1 and the gray
# radiance stays what a monochrome sensor would see.
_MUCOSA_TINT_BGR = np.array([0.55, 0.62, 1.0], dtype=np.float32)
_TEETH_TINT_BGR = np.array([0.92, 0.97, 1.0], dtype=np.float32)
_LUMA_BGR = np.array([0.114, 0.587, 0.299], dtype=np.float32)
_TEETH_ALBEDO = 1.0
# Saliva droplets are ~1 mm across; a droplet is a tiny convex mirror, so some point on it
# always reflects the light back into the lens, with inverse-square falloff.
_DROPLET_RADIUS_MM = (0.25, 0.8)
_SPECULAR_GAIN = 0.5
_SATURATED_GAIN = 50.0

_TRACE_SAFETY = 0.9
_TRACE_MIN_STEP_MM = 0.2
_BISECTIONS = 14


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise SFSConfigError(message)


@dataclass(frozen=True, slots=True)
class ElbowScene:
    """Geometry and surface of the oral elbow, in mm.

    Attributes
    ----------
    semi_axes_mm : tuple of 2 floats
        Cross-section ellipse semi-axes along local x and local y.
    straight_mm : float
        Straight run before the bend.
    bend_radius_mm : float
        Centreline radius of the bend; must exceed both semi-axes.
    bend_angle_deg : float
        Angle the bend turns through, in [0, 180].
    bend_direction_deg : float
        Image-plane direction the tube bends toward at the camera's start pose
        (0 = +x, right; 90 = +y, down, like the airway).
    exit_mm : float
        Straight run after the bend, ending open.
    albedo : float
        Mean mucosal albedo in (0, 1].
    albedo_variation : float
        Relative amplitude of the smooth mucosal texture and vessel-like dark lines, in [0, 1).
    albedo_seed : int
        Seed of that texture.
    """

    semi_axes_mm: tuple[float, float] = (11.0, 8.0)
    straight_mm: float = 35.0
    bend_radius_mm: float = 30.0
    bend_angle_deg: float = 90.0
    bend_direction_deg: float = 90.0
    exit_mm: float = 40.0
    albedo: float = 0.75
    albedo_variation: float = 0.0
    albedo_seed: int = 0

    def __post_init__(self) -> None:
        _require(len(self.semi_axes_mm) == 2 and all(v > 0.0 for v in self.semi_axes_mm),
                 f"semi_axes_mm must be two positive numbers, got {self.semi_axes_mm!r}")
        _require(self.straight_mm >= 0.0, f"straight_mm must be >= 0, got {self.straight_mm!r}")
        _require(self.bend_radius_mm > max(self.semi_axes_mm),
                 f"bend_radius_mm must exceed the larger semi-axis {max(self.semi_axes_mm)!r} so the tube does "
                 f"not fold onto itself, got {self.bend_radius_mm!r}")
        _require(0.0 <= self.bend_angle_deg <= 180.0,
                 f"bend_angle_deg must be in [0, 180], got {self.bend_angle_deg!r}")
        _require(self.exit_mm > 0.0, f"exit_mm must be > 0, got {self.exit_mm!r}")
        _require(0.0 < self.albedo <= 1.0, f"albedo must be in (0, 1], got {self.albedo!r}")
        _require(0.0 <= self.albedo_variation < 1.0,
                 f"albedo_variation must be in [0, 1), got {self.albedo_variation!r}")

    @property
    def length_mm(self) -> float:
        """Arc length of the whole centreline, start to open end."""
        return self.straight_mm + self.bend_radius_mm * math.radians(self.bend_angle_deg) + self.exit_mm


@dataclass(frozen=True, slots=True)
class EndoscopeCamera:
    """The scope tip: pinhole camera, light guide and sensor.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    hfov_deg : float
        Horizontal field of view; square pixels, principal point at the image centre.
    light_offset_mm : tuple of 2 floats
        Light guide position relative to the lens, camera frame x and y.
    beam_sigma_deg : float or None
        Standard deviation of the Gaussian beam profile in angle off the optical axis,
        or None for an isotropic light.
    light_power : float
        Exposure scale (mm^2): the default maps a typical wall to mid-grey.
    gamma : float
        Output encoding ``I = 255 * L ** (1 / gamma)``.
    noise_sigma : float
        Gaussian sensor noise in grey levels, added before 8-bit quantization.
    field_stop : str
        ``"circle"`` (black outside the inscribed circle), ``"crop"`` (a circle wider
        than the image height, cut at top and bottom) or ``"none"``.
    color : bool
        Render a reddish BGR uint8 image rather than a gray one.
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 90.0
    light_offset_mm: tuple[float, float] = (0.0, 0.0)
    beam_sigma_deg: float | None = 60.0
    light_power: float = 300.0
    gamma: float = 1.0
    noise_sigma: float = 0.5
    field_stop: str = "circle"
    color: bool = True

    def __post_init__(self) -> None:
        _require(isinstance(self.width, int) and isinstance(self.height, int) and self.width >= 8
                 and self.height >= 8, f"width and height must be integers >= 8, got {self.width!r}x{self.height!r}")
        _require(0.0 < self.hfov_deg < 170.0, f"hfov_deg must be in (0, 170), got {self.hfov_deg!r}")
        _require(len(self.light_offset_mm) == 2 and all(math.isfinite(v) for v in self.light_offset_mm),
                 f"light_offset_mm must be two finite numbers, got {self.light_offset_mm!r}")
        _require(self.beam_sigma_deg is None or self.beam_sigma_deg > 0.0,
                 f"beam_sigma_deg must be > 0 or None, got {self.beam_sigma_deg!r}")
        _require(self.light_power > 0.0, f"light_power must be > 0, got {self.light_power!r}")
        _require(0.1 <= self.gamma <= 5.0, f"gamma must be in [0.1, 5], got {self.gamma!r}")
        _require(self.noise_sigma >= 0.0, f"noise_sigma must be >= 0, got {self.noise_sigma!r}")
        _require(self.field_stop in FIELD_STOPS,
                 f"field_stop must be one of {', '.join(FIELD_STOPS)}; got {self.field_stop!r}")

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` in pixels, the same convention as ``CameraConfig.pinhole``."""
        f = (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return (f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0)


@dataclass(frozen=True, slots=True)
class TipPose:
    """Where the scope tip is in the tube.

    Attributes
    ----------
    s_mm : float
        Arc length along the centreline from the tube start.
    offset_mm : tuple of 2 floats
        Lateral offset of the optical centre from the centreline, local section x and y.
    yaw_deg, pitch_deg : float
        Tip rotation relative to the centreline tangent: positive yaw turns the optical
        axis toward local +x (image right), positive pitch toward local +y (image down).
    """

    s_mm: float
    offset_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class Rendering:
    """One rendered endoscope frame and its ground truth.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
        BGR or gray frame as a camera would deliver it.
    radiance : ndarray, shape (H, W), float32
        Linear gray Lambertian radiance (no specular spots, noise, clipping or encoding);
        0 where no light returns or outside the field stop.
    depth : ndarray, shape (H, W), float32
        z-depth in mm in the camera frame; NaN outside the field stop or where the ray escapes.
    distance : ndarray, shape (H, W), float32
        Euclidean distance optical centre -> surface in mm; NaN where ``depth`` is.
    field_mask : ndarray, shape (H, W), bool
        Pixels inside the field stop.
    highlight_mask : ndarray, shape (H, W), bool
        Pixels where specular spots add at least 10 % of their peak.
    teeth_mask : ndarray, shape (H, W), bool
        Pixels showing a teeth-like patch.
    lumen_xy : tuple of 2 floats or None
        Normalized image position of the lumen ahead (x right, y down, -1..1 over half
        width / half height), None when it is behind the camera or outside the image.
    lumen_dir : tuple of 3 floats
        Unit vector in the camera frame toward the lumen point.
    intrinsics : tuple of 4 floats
        ``(fx, fy, cx, cy)`` in pixels.
    """

    image: np.ndarray
    radiance: np.ndarray
    depth: np.ndarray
    distance: np.ndarray
    field_mask: np.ndarray
    highlight_mask: np.ndarray
    teeth_mask: np.ndarray
    lumen_xy: tuple[float, float] | None
    lumen_dir: tuple[float, float, float]
    intrinsics: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class OrthoScene:
    """A surface under orthographic projection and a distant light: the paper's own assumption.

    Attributes
    ----------
    image : ndarray, shape (H, W), float32
        Lambertian brightness ``albedo * max(0, n . l)`` (Eq. 1), 0 outside ``mask``.
    height : ndarray, shape (H, W), float32
        Surface height z toward the viewer, in pixel units.
    p, q : ndarray, shape (H, W), float32
        Exact surface gradients dz/dx (along columns) and dz/dy (along rows).
    mask : ndarray, shape (H, W), bool
        Where the surface is defined.
    """

    image: np.ndarray
    height: np.ndarray
    p: np.ndarray
    q: np.ndarray
    mask: np.ndarray


def _rotate(axis: np.ndarray, angle: float, vectors: np.ndarray) -> np.ndarray:
    """Rodrigues' rotation of 3-vectors ``vectors`` (rows) about the unit ``axis`` by ``angle``."""
    along_axis = (vectors @ axis)[..., None]
    return (vectors * math.cos(angle) + np.cross(axis, vectors) * math.sin(angle)
            + axis * along_axis * (1.0 - math.cos(angle)))


class _Tube:
    """Centreline, section frames and the point and ray queries of one :class:`ElbowScene`.

    Space is split by two planes through the bend centre: the first run (z <= straight_mm),
    the exit run (in front of the plane where it starts) and the bend between them.  For
    a tube thinner than its bend radius each wall point lies in the part whose centreline
    is nearest, so section coordinates are exact and cheap there.
    """

    SEG_FIRST, SEG_BEND, SEG_EXIT = 0, 1, 2

    def __init__(self, scene: ElbowScene) -> None:
        self.scene = scene
        self.a, self.b = scene.semi_axes_mm
        self.bend_angle = math.radians(scene.bend_angle_deg)
        beta = math.radians(scene.bend_direction_deg)
        self.bend_dir = np.array([math.cos(beta), math.sin(beta), 0.0])
        # Z x d rotates the tangent Z toward d (Rodrigues: (Z x d) x Z = d).
        self.bend_axis = np.cross([0.0, 0.0, 1.0], self.bend_dir)
        self.bend_centre = np.array([0.0, 0.0, scene.straight_mm]) + scene.bend_radius_mm * self.bend_dir
        # Rows: local x, local y and tangent of the exit run (parallel transport through the bend).
        self.exit_frame = _rotate(self.bend_axis, self.bend_angle, np.eye(3))
        self.exit_start = self.bend_centre + scene.bend_radius_mm * self._radial(self.bend_angle)
        # Local x = (X.n) n - (X.d) e_r in every bend section, e_r the unit radial; same for y.
        self.x_mix = (float(self.bend_axis[0]), float(self.bend_dir[0]))
        self.y_mix = (float(self.bend_axis[1]), float(self.bend_dir[1]))
        self.exit_begins_mm = scene.straight_mm + scene.bend_radius_mm * self.bend_angle

    def _radial(self, phi: float) -> np.ndarray:
        """Unit vector from the bend centre to the centreline point at bend angle ``phi``."""
        return -self.bend_dir * math.cos(phi) + np.array([0.0, 0.0, 1.0]) * math.sin(phi)

    def frame(self, s_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Centreline point, shape (3,), and section frame, shape (3, 3), rows local x, local y, tangent."""
        sc = self.scene
        if s_mm <= sc.straight_mm:
            return np.array([0.0, 0.0, s_mm]), np.eye(3)
        if s_mm <= self.exit_begins_mm:
            phi = (s_mm - sc.straight_mm) / sc.bend_radius_mm
            return self.bend_centre + sc.bend_radius_mm * self._radial(phi), _rotate(self.bend_axis, phi, np.eye(3))
        return self.exit_start + (s_mm - self.exit_begins_mm) * self.exit_frame[2], self.exit_frame

    def sections(self, points: np.ndarray, *, with_axes: bool = True) -> dict[str, np.ndarray]:
        """Section coordinates of world points ``points``, shape (N, 3).

        Returns a dict of arrays, shape (N,) unless noted: ``s`` (arc length of the nearest
        centreline point; above ``length_mm`` past the open end), ``u``, ``v`` (local x and y
        offsets in that section) and, if ``with_axes``, ``x_axis``, ``y_axis`` (shape (N, 3),
        the section's local axes in the world frame).
        """
        sc = self.scene
        n_pts = len(points)
        w = points - self.bend_centre
        rel_exit = points - self.exit_start
        along_exit = rel_exit @ self.exit_frame[2]
        segment = np.where(points[:, 2] <= sc.straight_mm, self.SEG_FIRST,
                           np.where(along_exit >= 0.0, self.SEG_EXIT, self.SEG_BEND))
        s = points[:, 2].copy()
        u = points[:, 0].copy()
        v = points[:, 1].copy()

        exit_ = segment == self.SEG_EXIT
        s[exit_] = self.exit_begins_mm + along_exit[exit_]
        u[exit_] = rel_exit[exit_] @ self.exit_frame[0]
        v[exit_] = rel_exit[exit_] @ self.exit_frame[1]

        bend = segment == self.SEG_BEND
        wb = w[bend]
        axial = wb @ self.bend_axis
        radius = np.sqrt(np.maximum(np.einsum("ij,ij->i", wb, wb) - axial * axial, 0.0))
        radial = radius - sc.bend_radius_mm
        s[bend] = sc.straight_mm + sc.bend_radius_mm * np.arctan2(wb[:, 2], -(wb @ self.bend_dir))
        u[bend] = self.x_mix[0] * axial - self.x_mix[1] * radial
        v[bend] = self.y_mix[0] * axial - self.y_mix[1] * radial
        out = {"s": s, "u": u, "v": v}
        if with_axes:
            x_axis = np.tile([1.0, 0.0, 0.0], (n_pts, 1))
            y_axis = np.tile([0.0, 1.0, 0.0], (n_pts, 1))
            x_axis[exit_] = self.exit_frame[0]
            y_axis[exit_] = self.exit_frame[1]
            e_r = wb - axial[:, None] * self.bend_axis
            e_r /= np.maximum(radius, 1e-12)[:, None]
            x_axis[bend] = self.x_mix[0] * self.bend_axis - self.x_mix[1] * e_r
            y_axis[bend] = self.y_mix[0] * self.bend_axis - self.y_mix[1] * e_r
            out["x_axis"], out["y_axis"] = x_axis, y_axis
        return out

    def section_radius(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Normalized elliptical radius sqrt((u/a)^2 + (v/b)^2): below 1 inside the wall."""
        return np.sqrt((u / self.a) ** 2 + (v / self.b) ** 2)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """True where points, shape (N, 3), are inside the wall and before the open end."""
        sec = self.sections(points, with_axes=False)
        return (self.section_radius(sec["u"], sec["v"]) < 1.0) & (sec["s"] <= self.scene.length_mm)

    def _cylinder_exit(self, pu: np.ndarray, pv: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """Forward distance at which rays from inside leave a straight elliptic cylinder (inf if parallel)."""
        ia2, ib2 = 1.0 / self.a**2, 1.0 / self.b**2
        quad = du * du * ia2 + dv * dv * ib2
        half_lin = pu * du * ia2 + pv * dv * ib2
        const = pu * pu * ia2 + pv * pv * ib2 - 1.0
        disc = np.sqrt(np.maximum(half_lin * half_lin - quad * const, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(quad > 1e-15, (disc - half_lin) / quad, np.inf)

    def _bend_rho(self, origin: np.ndarray, directions: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """Section radius in the bend along rays, as ``rho(t, rays)`` for parameters t of the rays indexed by ``rays``.

        With w = origin + t d - bend centre, the axial offset w.n is linear in t and the
        squared distance |w|^2 quadratic, so each evaluation is a few 1-D operations.
        """
        w0 = origin - self.bend_centre
        axial0, axial1 = float(w0 @ self.bend_axis), directions @ self.bend_axis
        sq0, sq1 = float(w0 @ w0), directions @ w0
        bend_radius = self.scene.bend_radius_mm

        def rho(t: np.ndarray, rays: np.ndarray) -> np.ndarray:
            axial = axial0 + t * axial1[rays]
            radial = np.sqrt(np.maximum(sq0 + t * (2.0 * sq1[rays] + t) - axial * axial, 0.0)) - bend_radius
            u = self.x_mix[0] * axial - self.x_mix[1] * radial
            v = self.y_mix[0] * axial - self.y_mix[1] * radial
            return self.section_radius(u, v)

        return rho

    def _bend_leg(self, origin: np.ndarray, directions: np.ndarray, t_start: np.ndarray,
                  t_leave: np.ndarray) -> np.ndarray:
        """First wall hit of rays inside the bend for t in [t_start, t_leave]; NaN where they leave it first.

        Sphere tracing: a ball of radius ``(1 - rho) * min(a, b)`` around an inside point
        stays inside a convex section.  Steps are at least ``_TRACE_MIN_STEP_MM``, so a
        grazing ray may step over a sliver of wall thinner than that; the bracketed
        crossing is then bisected.
        """
        rho = self._bend_rho(origin, directions)
        step_scale = _TRACE_SAFETY * min(self.a, self.b)
        hit = np.full(len(directions), np.nan)
        t_in = t_start.copy()
        t = t_start.copy()
        t_out = np.full(len(directions), np.nan)
        active = np.arange(len(directions))
        while active.size:
            rho_here = rho(t[active], active)
            crossed = rho_here >= 1.0
            t_out[active[crossed]] = t[active[crossed]]
            left = ~crossed & (t[active] >= t_leave[active])
            going = ~(crossed | left)
            active, rho_here = active[going], rho_here[going]
            t_in[active] = t[active]
            t[active] = np.minimum(t[active] + np.maximum(step_scale * (1.0 - rho_here), _TRACE_MIN_STEP_MM),
                                   t_leave[active])
        idx = np.flatnonzero(np.isfinite(t_out))
        if idx.size:
            lo, hi = t_in[idx], t_out[idx]
            for _ in range(_BISECTIONS):
                mid = 0.5 * (lo + hi)
                outside = rho(mid, idx) >= 1.0
                hi = np.where(outside, mid, hi)
                lo = np.where(outside, lo, mid)
            hit[idx] = 0.5 * (lo + hi)
        return hit

    def trace(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance along unit ``directions`` (N, 3) from ``origin`` to the first wall hit; NaN if the ray escapes.

        A ray runs through the three parts in legs.  In the straight runs the hit is the
        exact root of the elliptic-cylinder quadratic; in the bend it is sphere-traced
        (:meth:`_bend_leg`).  A straight ray crosses each dividing plane at most once, so
        there are at most three legs.
        """
        sc = self.scene
        t_max = 4.0 * (sc.length_mm + sc.bend_radius_mm)
        exit_axis = self.exit_frame[2]
        hit = np.full(len(directions), np.nan)
        t = np.zeros(len(directions))
        active = np.arange(len(directions))
        while active.size:
            dirs = directions[active]
            points = origin + t[active, None] * dirs
            along_exit = (points - self.exit_start) @ exit_axis
            first = points[:, 2] <= sc.straight_mm
            exit_ = ~first & (along_exit >= 0.0)
            bend = ~first & ~exit_
            t_next = np.full(active.size, np.nan)
            with np.errstate(divide="ignore", invalid="ignore"):
                if first.any():
                    d = dirs[first]
                    to_wall = self._cylinder_exit(points[first, 0], points[first, 1], d[:, 0], d[:, 1])
                    to_bend = np.where(d[:, 2] > 0.0, (sc.straight_mm - points[first, 2]) / d[:, 2], np.inf)
                    walled = to_wall <= to_bend
                    hit[active[first][walled]] = t[active[first][walled]] + to_wall[walled]
                    t_next[np.flatnonzero(first)[~walled]] = t[active[first][~walled]] + to_bend[~walled] + 1e-6
                if exit_.any():
                    rel = points[exit_] - self.exit_start
                    d = dirs[exit_] @ self.exit_frame.T
                    to_wall = self._cylinder_exit(rel @ self.exit_frame[0], rel @ self.exit_frame[1], d[:, 0], d[:, 1])
                    to_end = np.where(d[:, 2] > 0.0, (sc.exit_mm - along_exit[exit_]) / d[:, 2], np.inf)
                    to_bend = np.where(d[:, 2] < 0.0, -along_exit[exit_] / d[:, 2], np.inf)
                    walled = (to_wall <= to_end) & (to_wall <= to_bend)
                    back = ~walled & (to_bend < to_end)
                    hit[active[exit_][walled]] = t[active[exit_][walled]] + to_wall[walled]
                    # Rays reaching the open end escape: NaN depth, black.
                    t_next[np.flatnonzero(exit_)[back]] = t[active[exit_][back]] + to_bend[back] + 1e-6
                if bend.any():
                    d = dirs[bend]
                    to_first = np.where(d[:, 2] < 0.0, (sc.straight_mm - points[bend, 2]) / d[:, 2], np.inf)
                    d_exit = d @ exit_axis
                    to_exit = np.where(d_exit > 0.0, -along_exit[bend] / d_exit, np.inf)
                    t_here = t[active[bend]]
                    t_leave = t_here + np.minimum(np.minimum(to_first, to_exit), t_max)
                    bend_hit = self._bend_leg(origin, d, t_here, t_leave)
                    walled = np.isfinite(bend_hit)
                    hit[active[bend][walled]] = bend_hit[walled]
                    leaves = ~walled & (t_leave < t_here + t_max)
                    t_next[np.flatnonzero(bend)[leaves]] = t_leave[leaves] + 1e-6
            going = np.isfinite(t_next) & (t_next < t_max)
            t[active[going]] = t_next[going]
            active = active[going]
        return hit


def _camera_pose(tube: _Tube, pose: TipPose) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre, shape (3,), and camera-to-world rotation, shape (3, 3), columns x, y, z."""
    centre, frame = tube.frame(pose.s_mm)
    yaw, pitch = math.radians(pose.yaw_deg), math.radians(pose.pitch_deg)
    # Yaw about local y turns +z toward +x; pitch about local x (negated) turns +z toward +y.
    rot_yaw = np.array([[math.cos(yaw), 0.0, math.sin(yaw)], [0.0, 1.0, 0.0], [-math.sin(yaw), 0.0, math.cos(yaw)]])
    rot_pitch = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(pitch), math.sin(pitch)],
                          [0.0, -math.sin(pitch), math.cos(pitch)]])
    origin = centre + pose.offset_mm[0] * frame[0] + pose.offset_mm[1] * frame[1]
    return origin, frame.T @ rot_yaw @ rot_pitch



def _field_mask(camera: EndoscopeCamera) -> np.ndarray:
    h, w = camera.height, camera.width
    if camera.field_stop == "none":
        return np.ones((h, w), dtype=bool)
    radius = 0.5 * min(h, w) if camera.field_stop == "circle" else 0.5 * math.hypot(h, w) * 0.8
    yy, xx = np.mgrid[0:h, 0:w]
    return (xx - (w - 1) / 2.0) ** 2 + (yy - (h - 1) / 2.0) ** 2 <= radius**2


def _wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.float32(np.pi)) % np.float32(2.0 * np.pi) - np.float32(np.pi)


def _albedo_texture(scene: ElbowScene, s: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Relative mucosal albedo (mean ~1, float32) at surface coordinates (arc length, section angle)."""
    if scene.albedo_variation == 0.0:
        return np.ones_like(s, dtype=np.float32)
    s, theta = s.astype(np.float32), theta.astype(np.float32)
    rng = np.random.default_rng(scene.albedo_seed)
    mean_radius = 0.5 * sum(scene.semi_axes_mm)
    smooth = np.zeros_like(s)
    n_waves = 6
    for _ in range(n_waves):
        wavelength = rng.uniform(6.0, 25.0)
        # Integer angular frequency keeps the texture continuous around the section.
        k_theta = int(rng.integers(1, 5))
        smooth += np.cos(np.float32(2.0 * np.pi / wavelength) * s + np.float32(k_theta) * theta
                         + np.float32(rng.uniform(0, 2 * np.pi)))
    texture = 1.0 + np.float32(scene.albedo_variation / math.sqrt(2.0 * n_waves)) * smooth
    # Vessel-like dark lines winding along the tube, ~0.4 mm wide.
    for _ in range(4):
        theta0, wavelength, phase = rng.uniform(-np.pi, np.pi), rng.uniform(15.0, 40.0), rng.uniform(0, 2 * np.pi)
        cycles = 2.0 * np.pi / wavelength
        path = np.float32(theta0) + np.float32(0.5) * np.sin(np.float32(cycles) * s + np.float32(phase))
        gap = np.float32(mean_radius / 0.4) * _wrap_angle(theta - path)
        texture *= 1.0 - np.float32(scene.albedo_variation) * np.exp(-gap * gap)
    return np.clip(texture, np.float32(0.05), np.float32(1.0 / scene.albedo))


def _lumen(tube: _Tube, origin: np.ndarray, cam_to_world: np.ndarray, pose: TipPose) -> np.ndarray:
    """Camera-frame vector to the farthest centreline point visible from the optical centre."""
    sc = tube.scene
    s_ahead = np.arange(pose.s_mm + 0.5, sc.length_mm, 0.5)
    if s_ahead.size == 0:
        s_ahead = np.array([sc.length_mm])
    targets = np.array([tube.frame(float(s))[0] for s in s_ahead])
    fractions = np.linspace(0.0, 1.0, 48)[1:]
    samples = origin + fractions[None, :, None] * (targets - origin)[:, None, :]
    clear = tube.inside(samples.reshape(-1, 3)).reshape(samples.shape[:2]).all(axis=1)
    visible = np.flatnonzero(clear)
    target = targets[visible[-1]] if visible.size else targets[0]
    return cam_to_world.T @ (target - origin)


def _specular_spots(hit_xy: np.ndarray, distance: np.ndarray, depth: np.ndarray, camera: EndoscopeCamera, *,
                    count: int, saturate: bool, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Radiance of ``count`` saliva droplets at random wall pixels ``hit_xy`` (M, 2), and where they show."""
    h, w = camera.height, camera.width
    specular = np.zeros((h, w), dtype=np.float32)
    mask = np.zeros((h, w), dtype=bool)
    if count == 0 or len(hit_xy) == 0:
        return specular, mask
    gain = _SATURATED_GAIN if saturate else _SPECULAR_GAIN
    fx = camera.intrinsics[0]
    for i in rng.choice(len(hit_xy), size=min(count, len(hit_xy)), replace=False):
        radius_px = max(fx * rng.uniform(*_DROPLET_RADIUS_MM) / float(depth[i]), 0.7)
        x0, y0 = int(hit_xy[i, 0]), int(hit_xy[i, 1])
        half = math.ceil(2.0 * radius_px)
        ys, xs = slice(max(y0 - half, 0), min(y0 + half + 1, h)), slice(max(x0 - half, 0), min(x0 + half + 1, w))
        d2 = (np.arange(xs.start, xs.stop)[None, :] - x0) ** 2 + (np.arange(ys.start, ys.stop)[:, None] - y0) ** 2
        lobe = np.exp(-2.0 * d2 / radius_px**2).astype(np.float32)
        # The droplet's mirror point returns the light with inverse-square falloff.
        peak = gain * camera.light_power / float(distance[i]) ** 2
        specular[ys, xs] = np.maximum(specular[ys, xs], peak * lobe)
        mask[ys, xs] |= lobe >= 0.1
    return specular, mask


def _encode(radiance: np.ndarray, specular: np.ndarray, teeth_mask: np.ndarray, camera: EndoscopeCamera,
            rng: np.random.Generator) -> np.ndarray:
    """Tint, gamma-encode, add sensor noise and quantize to uint8, shape (H, W, 3) or (H, W)."""
    if camera.color:
        mucosa = _MUCOSA_TINT_BGR / float(_LUMA_BGR @ _MUCOSA_TINT_BGR)
        teeth = _TEETH_TINT_BGR / float(_LUMA_BGR @ _TEETH_TINT_BGR)
        tint = np.where(teeth_mask[..., None], teeth, mucosa)
        # Specular light is the light's own white, not the mucosa's tint.
        linear = radiance[..., None] * tint + specular[..., None]
    else:
        linear = radiance + specular
    encoded = np.float32(255.0) * np.clip(linear, 0.0, 1.0) ** np.float32(1.0 / camera.gamma)
    if camera.noise_sigma > 0.0:
        encoded += np.float32(camera.noise_sigma) * rng.standard_normal(encoded.shape, dtype=np.float32)
    return np.clip(np.rint(encoded), 0, 255).astype(np.uint8)


def render_elbow(scene: ElbowScene, camera: EndoscopeCamera, pose: TipPose, *, highlights: int = 0, teeth: int = 0,
                 saturate: bool = False, seed: int = 0) -> Rendering:
    """Render one endoscope frame inside the oral elbow, with its ground truth.

    Parameters
    ----------
    scene : ElbowScene
    camera : EndoscopeCamera
    pose : TipPose
        Must put the optical centre inside the tube, before its open end.
    highlights : int
        Number of wet specular spots (saliva droplets) placed at random visible wall points.
    teeth : int
        Number of bright teeth-like patches (albedo 1, whitish) on the upper wall,
        8-18 mm along the tube, so they show from tips near the tube start.
    saturate : bool
        Make the specular spots saturate the sensor (flat 255 cores) rather than add lobes.
    seed : int
        Seed of noise and spot placement; equal inputs give equal outputs.

    Returns
    -------
    Rendering
    """
    _require(isinstance(highlights, int) and highlights >= 0, f"highlights must be an integer >= 0, got {highlights!r}")
    _require(isinstance(teeth, int) and 0 <= teeth <= 12, f"teeth must be an integer in [0, 12], got {teeth!r}")
    _require(0.0 <= pose.s_mm < scene.length_mm,
             f"pose.s_mm must be in [0, {scene.length_mm:g}) to be inside the tube, got {pose.s_mm!r}")
    tube = _Tube(scene)
    rho_tip = float(tube.section_radius(np.array(pose.offset_mm[0]), np.array(pose.offset_mm[1])))
    _require(rho_tip < 0.9, f"pose.offset_mm {pose.offset_mm!r} puts the tip at {rho_tip:.2f} of the section "
             "radius; keep it below 0.9 so the lens is inside the wall")

    h, w = camera.height, camera.width
    fx, fy, cx, cy = camera.intrinsics
    origin, cam_to_world = _camera_pose(tube, pose)
    field_mask = _field_mask(camera)
    yy, xx = np.nonzero(field_mask)
    rays_cam = np.stack([(xx - cx) / fx, (yy - cy) / fy, np.ones(xx.size)], axis=1)
    rays_cam /= np.linalg.norm(rays_cam, axis=1, keepdims=True)
    t_hit = tube.trace(origin, rays_cam @ cam_to_world.T)

    found = np.isfinite(t_hit)
    depth = np.full((h, w), np.nan, dtype=np.float32)
    distance = np.full((h, w), np.nan, dtype=np.float32)
    depth[yy[found], xx[found]] = t_hit[found] * rays_cam[found, 2]
    distance[yy[found], xx[found]] = t_hit[found]

    hit_world = origin + t_hit[found, None] * (rays_cam[found] @ cam_to_world.T)
    sec = tube.sections(hit_world)
    s_hit, u, v = sec["s"], sec["u"], sec["v"]
    a, b = scene.semi_axes_mm
    # Gradient of the inside-function (u/a)^2 + (v/b)^2 lies in the section plane; the wall faces inward.
    normal = -(u[:, None] / a**2 * sec["x_axis"] + v[:, None] / b**2 * sec["y_axis"])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    light = origin + cam_to_world @ np.array([camera.light_offset_mm[0], camera.light_offset_mm[1], 0.0])
    to_light = light - hit_world
    r_light = np.linalg.norm(to_light, axis=1)
    to_light /= r_light[:, None]
    cos_incidence = np.maximum(np.einsum("ij,ij->i", normal, to_light), 0.0)
    if camera.beam_sigma_deg is None:
        beam = np.ones_like(r_light)
    else:
        cos_off_axis = np.clip(-(to_light @ cam_to_world[:, 2]), -1.0, 1.0)
        beam = np.exp(-0.5 * (np.arccos(cos_off_axis) / math.radians(camera.beam_sigma_deg)) ** 2)

    theta = np.arctan2(v / b, u / a)
    albedo = scene.albedo * _albedo_texture(scene, s_hit, theta)
    tooth = np.zeros(found.sum(), dtype=bool)
    if teeth:
        # Teeth stand side by side around the upper wall (local -y is up at the tube start).
        centres = -np.pi / 2 + (np.arange(teeth) - (teeth - 1) / 2.0) * 0.32
        gap = np.abs(_wrap_angle(theta[:, None] - centres[None, :]))
        tooth = (gap < 0.13).any(axis=1) & (s_hit >= 8.0) & (s_hit <= 18.0)
        albedo = np.where(tooth, _TEETH_ALBEDO, albedo)
    # Image irradiance equation of a near point light (Okatani & Deguchi 1997, Prados & Faugeras 2005).
    radiance_hit = camera.light_power * albedo * cos_incidence * beam / r_light**2

    radiance = np.zeros((h, w), dtype=np.float32)
    radiance[yy[found], xx[found]] = radiance_hit
    teeth_mask = np.zeros((h, w), dtype=bool)
    teeth_mask[yy[found], xx[found]] = tooth

    # Separate streams, so adding spots leaves the sensor noise unchanged.
    spot_rng, noise_rng = (np.random.default_rng(child) for child in np.random.SeedSequence(seed).spawn(2))
    hit_xy = np.stack([xx[found], yy[found]], axis=1)
    specular, highlight_mask = _specular_spots(hit_xy, t_hit[found], depth[yy[found], xx[found]], camera,
                                               count=highlights, saturate=saturate, rng=spot_rng)
    specular[~field_mask] = 0.0
    highlight_mask &= field_mask
    image = _encode(radiance, specular, teeth_mask, camera, noise_rng)
    image[~field_mask] = 0

    lumen_cam = _lumen(tube, origin, cam_to_world, pose)
    lumen_dir = lumen_cam / np.linalg.norm(lumen_cam)
    lumen_xy = None
    if lumen_dir[2] > 1e-6:
        x_n = (fx * lumen_dir[0] / lumen_dir[2]) / (w / 2.0)
        y_n = (fy * lumen_dir[1] / lumen_dir[2]) / (h / 2.0)
        if abs(x_n) <= 1.0 and abs(y_n) <= 1.0:
            lumen_xy = (float(x_n), float(y_n))
    return Rendering(image=image, radiance=radiance, depth=depth, distance=distance, field_mask=field_mask,
                     highlight_mask=highlight_mask, teeth_mask=teeth_mask, lumen_xy=lumen_xy,
                     lumen_dir=(float(lumen_dir[0]), float(lumen_dir[1]), float(lumen_dir[2])),
                     intrinsics=(fx, fy, cx, cy))


def render_white_plane(camera: EndoscopeCamera, distance_mm: float, *, seed: int = 0) -> np.ndarray:
    """A white Lambertian plane across the optical axis at ``distance_mm``, as this camera images it.

    A calibration target (``oralstream calibrate``, :mod:`sfs.flatfield`): the pixel ray ``(x, y, 1)``
    meets the plane at ``P = d (x, y, 1)``; the light, the beam and the sensor are the camera's own
    (``render_elbow``'s photometry: ``cos(incidence) * beam(angle off the light axis) / r_light**2``,
    no vignetting, albedo 1, untinted white), with the gain set so the brightest pixel reads 0.85 of
    full scale (as one sets a camera for a calibration), then its gamma, noise and 8-bit quantization.

    Returns
    -------
    ndarray, shape (H, W, 3) (colour camera) or (H, W), uint8
        Black outside the field stop.
    """
    _require(math.isfinite(distance_mm) and distance_mm > 0.0, f"distance_mm must be > 0, got {distance_mm!r}")
    h, w = camera.height, camera.width
    fx, fy, cx, cy = camera.intrinsics
    field_mask = _field_mask(camera)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    hit = np.stack([(xx - cx) / fx * distance_mm, (yy - cy) / fy * distance_mm, np.full((h, w), distance_mm)], -1)
    to_light = np.array([camera.light_offset_mm[0], camera.light_offset_mm[1], 0.0]) - hit
    r_light = np.linalg.norm(to_light, axis=-1)
    to_light /= r_light[..., None]
    cos_incidence = np.maximum(-to_light[..., 2], 0.0)  # the plane's normal (0, 0, -1) faces the scope
    if camera.beam_sigma_deg is None:
        beam = np.ones_like(r_light)
    else:
        beam = np.exp(-0.5 * (np.arccos(np.clip(-to_light[..., 2], -1.0, 1.0)) / math.radians(camera.beam_sigma_deg))
                      ** 2)
    radiance = np.where(field_mask, cos_incidence * beam / r_light**2, 0.0)
    radiance *= 0.85 / radiance.max()
    linear = radiance[..., None] * np.ones(3) if camera.color else radiance
    encoded = 255.0 * np.clip(linear, 0.0, 1.0) ** (1.0 / camera.gamma)
    if camera.noise_sigma > 0.0:
        encoded += camera.noise_sigma * np.random.default_rng(seed).standard_normal(encoded.shape)
    image = np.clip(np.rint(encoded), 0, 255).astype(np.uint8)
    image[~field_mask] = 0
    return image


def elbow_path(scene: ElbowScene, n_frames: int, *, start_mm: float, end_mm: float, sway_mm: float = 0.0,
               swing_deg: float = 0.0, seed: int = 0) -> list[TipPose]:
    """Tip poses advancing along the centreline, optionally swaying toward the walls and swinging.

    Parameters
    ----------
    scene : ElbowScene
    n_frames : int
        Number of poses (>= 1).
    start_mm, end_mm : float
        Arc length of the first and last pose, both inside the tube.
    sway_mm : float
        Largest lateral offset from the centreline, at most 0.6 of the smaller semi-axis.
    swing_deg : float
        Largest yaw and pitch of the tip off the tangent, in [0, 60].
    seed : int
        Seed of the smooth random sway and swing (a few slow sinusoids over the path).

    Returns
    -------
    list of TipPose, length n_frames
    """
    _require(isinstance(n_frames, int) and n_frames >= 1, f"n_frames must be an integer >= 1, got {n_frames!r}")
    for name, value in (("start_mm", start_mm), ("end_mm", end_mm)):
        _require(0.0 <= value < scene.length_mm,
                 f"{name} must be in [0, {scene.length_mm:g}) to be inside the tube, got {value!r}")
    sway_limit = 0.6 * min(scene.semi_axes_mm)
    _require(0.0 <= sway_mm <= sway_limit, f"sway_mm must be in [0, {sway_limit:g}], got {sway_mm!r}")
    _require(0.0 <= swing_deg <= 60.0, f"swing_deg must be in [0, 60], got {swing_deg!r}")
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, n_frames)

    def wander() -> np.ndarray:
        # Weights sum to 1, so the signal stays within [-1, 1].
        weights = rng.dirichlet(np.ones(3))
        cycles = rng.uniform(0.5, 3.0, 3)
        offsets = rng.uniform(0.0, 2.0 * np.pi, 3)
        return (weights[:, None] * np.sin(2.0 * np.pi * cycles[:, None] * phase + offsets[:, None])).sum(axis=0)

    s_path = np.linspace(start_mm, end_mm, n_frames)
    sway_x, sway_y, yaw, pitch = (wander() for _ in range(4))
    return [TipPose(s_mm=float(s_path[k]), offset_mm=(float(sway_mm * sway_x[k]), float(sway_mm * sway_y[k])),
                    yaw_deg=float(swing_deg * yaw[k]), pitch_deg=float(swing_deg * pitch[k]))
            for k in range(n_frames)]


def render_orthographic(kind: str = "sphere", size: tuple[int, int] = (256, 256), *,
                        light: tuple[float, float, float] = (0.0, 0.0, 1.0), albedo: float = 1.0,
                        seed: int = 0) -> OrthoScene:
    """A Lambertian surface under orthographic view and a distant light (the paper's Eq. 1 setting).

    Parameters
    ----------
    kind : str
        ``"sphere"``: a hemisphere of radius 0.45 * min(size) facing the viewer;
        ``"random"``: a smooth random surface, a sum of 12 Gaussian bumps and dips.
    size : tuple of 2 ints
        Array shape ``(rows, cols)``.
    light : tuple of 3 floats
        Direction toward the light, normalized here; its z (toward the viewer) must be > 0.
    albedo : float
        Reflectance times light intensity, ``I * rho`` in Eq. (1).
    seed : int
        Seed of the random surface.

    Returns
    -------
    OrthoScene
        Image ``albedo * max(0, n . l)`` with ``n = (-p, -q, 1) / sqrt(1 + p^2 + q^2)``
        and exact analytic gradients.
    """
    _require(kind in ORTHO_KINDS, f"kind must be one of {', '.join(ORTHO_KINDS)}; got {kind!r}")
    _require(len(size) == 2 and all(isinstance(v, int) and v >= 8 for v in size),
             f"size must be two integers ROWS,COLS >= 8, got {size!r}")
    _require(len(light) == 3 and all(math.isfinite(v) for v in light) and light[2] > 0.0,
             f"light must be three finite numbers with z > 0 (toward the viewer), got {light!r}")
    _require(albedo > 0.0, f"albedo must be > 0, got {albedo!r}")
    rows, cols = size
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    y -= (rows - 1) / 2.0
    x -= (cols - 1) / 2.0
    if kind == "sphere":
        radius = 0.45 * min(rows, cols)
        # Stop short of the rim, where the gradient is infinite.
        mask = x * x + y * y < (0.98 * radius) ** 2
        height = np.sqrt(np.maximum(radius**2 - x * x - y * y, 0.0))
        safe = np.where(mask, height, 1.0)
        p, q = np.where(mask, -x / safe, 0.0), np.where(mask, -y / safe, 0.0)
        height = np.where(mask, height, 0.0)
    else:
        rng = np.random.default_rng(seed)
        mask = np.ones((rows, cols), dtype=bool)
        height, p, q = np.zeros_like(x), np.zeros_like(x), np.zeros_like(x)
        for _ in range(12):
            sigma = rng.uniform(0.06, 0.15) * min(rows, cols)
            amplitude = rng.uniform(-0.8, 0.8) * sigma
            x0, y0 = rng.uniform(-0.4 * cols, 0.4 * cols), rng.uniform(-0.4 * rows, 0.4 * rows)
            bump = amplitude * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2.0 * sigma**2))
            height += bump
            p -= bump * (x - x0) / sigma**2
            q -= bump * (y - y0) / sigma**2
    direction = np.asarray(light, dtype=np.float64) / np.linalg.norm(light)
    cos_incidence = (-p * direction[0] - q * direction[1] + direction[2]) / np.sqrt(1.0 + p * p + q * q)
    image = np.where(mask, albedo * np.maximum(cos_incidence, 0.0), 0.0)
    return OrthoScene(image=image.astype(np.float32), height=height.astype(np.float32), p=p.astype(np.float32),
                      q=q.astype(np.float32), mask=mask)


@dataclass(frozen=True, slots=True)
class RimShadow:
    """A dark band along the field's rim: the shadow of a laryngoscope blade at the frame's edge.

    Attributes
    ----------
    angle_deg : float
        Image angle of the band's middle (0 right, 90 down: image x and y).
    span_deg : float
        Its length along the rim, in degrees of the field's circle (0, 360].
    depth : float
        Its radial extent inward from the rim, as a share of the field radius (0, 1).
    darkness : float
        The image is multiplied by this inside the band (0 black, 1 no shadow).
    """

    angle_deg: float
    span_deg: float = 90.0
    depth: float = 0.2
    darkness: float = 0.1

    def __post_init__(self) -> None:
        _require(0.0 < self.span_deg <= 360.0, f"RimShadow.span_deg must be in (0, 360], got {self.span_deg!r}")
        _require(0.0 < self.depth < 1.0, f"RimShadow.depth must be in (0, 1), got {self.depth!r}")
        _require(0.0 <= self.darkness <= 1.0, f"RimShadow.darkness must be in [0, 1], got {self.darkness!r}")


@dataclass(frozen=True, slots=True)
class ToolBar:
    """A dark straight instrument entering the view from the rim, a specular line along its axis.

    Attributes
    ----------
    angle_deg : float
        Image angle of the rim point it enters from (0 right, 90 down).
    length : float
        How far it reaches toward the field's centre, as a share of the field radius (0, 2].
    width : float
        Its width, as a share of the field radius (0, 1).
    darkness : float
        The image is multiplied by this on the bar (0 black, 1 invisible).
    highlight : float
        8-bit level added along its axis (a metal or plastic shaft's specular line), 0 for none.
    """

    angle_deg: float
    length: float = 0.6
    width: float = 0.12
    darkness: float = 0.15
    highlight: float = 120.0

    def __post_init__(self) -> None:
        _require(0.0 < self.length <= 2.0, f"ToolBar.length must be in (0, 2], got {self.length!r}")
        _require(0.0 < self.width < 1.0, f"ToolBar.width must be in (0, 1), got {self.width!r}")
        _require(0.0 <= self.darkness <= 1.0, f"ToolBar.darkness must be in [0, 1], got {self.darkness!r}")
        _require(0.0 <= self.highlight <= 255.0, f"ToolBar.highlight must be in [0, 255], got {self.highlight!r}")


def occlude(image: np.ndarray, field_mask: np.ndarray,
            occluders: tuple[RimShadow | ToolBar, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Lay dark occluders over a rendered 8-bit image: a blade's rim shadow, instruments.

    The failure modes of real laryngoscopy frames that a tube rendering lacks (issue #13): a dark
    band at the frame's edge and dark instruments, both darker than the walls around them and,
    for a shading-based depth, as deep as the lumen.  The occluders are drawn in image space over
    the field (they are in front of the tube: no depth truth changes; the lumen truth stays the
    tube's), with edges softened over a pixel.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
        The rendering's image.
    field_mask : ndarray, shape (H, W), bool
        Its field stop; the field's centre and radius are the mask's centroid and ``sqrt(area / pi)``.
    occluders : tuple of RimShadow and ToolBar

    Returns
    -------
    image : ndarray, uint8, the shape of ``image``
        The occluded image (black outside the field, as before).
    mask : ndarray, shape (H, W), bool
        Pixels covered by an occluder (at least half).
    """
    _require(isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim in (2, 3),
             f"image must be an 8-bit (H, W) or (H, W, 3) array, got {getattr(image, 'dtype', type(image))}")
    _require(isinstance(field_mask, np.ndarray) and field_mask.shape == image.shape[:2],
             f"field_mask must have the image's shape {image.shape[:2]}")
    h, w = field_mask.shape
    rows, cols = np.nonzero(field_mask)
    if rows.size == 0 or not occluders:
        return image.copy(), np.zeros((h, w), bool)
    cy, cx = float(rows.mean()), float(cols.mean())
    radius = math.sqrt(rows.size / math.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    dx, dy = xx - cx, yy - cy
    r = np.hypot(dx, dy) / radius
    angle = np.degrees(np.arctan2(dy, dx))
    gain = np.ones((h, w), np.float32)
    shine = np.zeros((h, w), np.float32)
    covered = np.zeros((h, w), np.float32)
    for occluder in occluders:
        if isinstance(occluder, RimShadow):
            off = np.abs((angle - occluder.angle_deg + 180.0) % 360.0 - 180.0)
            # Soft edges over about a pixel, inward and at the band's two ends.
            inward = np.clip((r - (1.0 - occluder.depth)) * radius + 0.5, 0.0, 1.0)
            along = np.clip((occluder.span_deg / 2.0 - off) * math.radians(1.0) * radius + 0.5, 0.0, 1.0)
            share = inward * along
        elif isinstance(occluder, ToolBar):
            ux, uy = math.cos(math.radians(occluder.angle_deg)), math.sin(math.radians(occluder.angle_deg))
            # Distance along the bar from its rim end inward, and across it, in field radii.
            along_bar = 1.0 - (dx * ux + dy * uy) / radius
            across = np.abs(-dx * uy + dy * ux) / radius
            half = occluder.width / 2.0
            share = (np.clip((half - across) * radius + 0.5, 0.0, 1.0)
                     * np.clip((occluder.length - along_bar) * radius + 0.5, 0.0, 1.0))
            # The specular line: a narrow Gaussian ridge along the axis, on the bar only.
            shine = np.maximum(shine, occluder.highlight * share * np.exp(-0.5 * (across / (0.15 * half)) ** 2))
        else:
            raise SFSConfigError(f"occluders must be RimShadow or ToolBar, got {type(occluder).__name__}")
        darkness = occluder.darkness
        gain *= 1.0 - share * (1.0 - darkness)
        covered = np.maximum(covered, share)
    out = image.astype(np.float32)
    if out.ndim == 3:
        out = out * gain[..., None] + shine[..., None]
    else:
        out = out * gain + shine
    out[~field_mask] = 0.0
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), (covered >= 0.5) & field_mask
