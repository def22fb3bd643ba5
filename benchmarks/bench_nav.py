"""Navigation accuracy on rendered bent-tube videos, beside the trivial darkest-region cue.

Renders a hard oral-elbow video with :mod:`sfs.render` (mucosal albedo texture with vessel-like
lines, wet highlights, a light guide offset from the lens, the tip swaying and swinging toward
the walls so the lumen drifts to the edge and out of view, a stretch lit from a light guide moved
far off the lens so the walls facing away from it fall into shadow, an over-exposed stretch and a
stretch with the lens covered), runs each frame in-process through ``sfs.depth.DepthEstimator`` and
``nav.navigator.Navigator`` (the same two objects the ``sfs`` and ``nav`` stages hold), and prints
for each depth source (the renderer's true depth, the ``near-light``, ``paper`` and ``inverse-sqrt`` SFS models)
and for the trivial cue (centroid of the darkest tenth of the field, unsmoothed) measured on the
same frames:

* the angle between the steering ray and the true lumen direction ``Rendering.lumen_dir``:
  a normalized image point ``(x, y)`` is the camera ray ``(x W / 2 fx, y H / 2 fy, 1)``; the
  angle between 3-D rays is well defined at the image centre, where 2-D directions from the
  centre are not.  Median and 90th percentile over frames with the lumen in view, over the
  shadowed frames, and over frames with it out of view;
* with the lumen out of view, the steering ray cannot reach it (the best ray at the rim is
  still the lumen's angle minus the half field of view off), so the table also gives the
  angle between the 2-D directions from the image centre to the steering point and to the
  lumen's projection ("edge dir."): does the command turn toward the right edge;
* jitter: the second difference of the steering ray over three consecutive frames,
  ``|r_(k+1) - 2 r_k + r_(k-1)|`` (unit 3-vectors, in degrees; median and p90), over triples that
  all have a ray.  A direction turning smoothly (the tip's swing) has a near-zero second
  difference, so this counts frame-to-frame noise and jumps, not the lumen's true motion; the
  true lumen direction's own value is printed for reference;
* behaviour per stretch (normal, shadowed, lumen out of view, over-exposed, lens covered):
  fraction of frames valid, coasting and advancing, and the mean confidence;
* chatter and reaction: how often ``valid`` and ``advance`` flip over the video (each real loss
  stretch accounts for two flips of ``valid``), and the most frames ``valid`` stays true into an
  over-exposed or lens-covered stretch and ``advance`` into an out-of-view one (0: it drops on
  the stretch's first frame);
* a second, easy clip: 40 frames with the tip along the tube, approaching the bend with the lumen
  in view throughout (the confidence should not fall below ``min_confidence`` on any of them):
  confidence median and minimum, frames below ``min_confidence``, flips of ``valid`` and ``advance``.

Before that clip, the rendered families of ``RANGES`` (tuning, reporting, tuning-occluded; fresh,
fresh2 ... fresh8 on request; ``TUNING`` names the families tuned on), each pooled over
its clips: median / p90 angle, excess jitter (the frame-to-frame change of the command beyond the true
direction's change, degrees per frame, over consecutive in-view frames; every method scored the same
way, the trivial cue and the peer raw per frame), lag (the cross-correlation delay of the command behind
the true direction, frames per clip), frames without a ray and, on families with occluders (a blade's
rim shadow and an instrument, ``sfs.render.occlude``), in-view frames whose point lies on an occluder;
the gates' figures on the covered and gain x6 stretches (not valid, advance, frames to valid again and
how many of those had the lumen in view, and whether the track was valid on the frame before: a
recovery only then).  Then the real laryngoscopy frames, split by sequence both ways (hit rate, median
angle, frames whose point lies on a labelled tool or the blade); with
``--vocalfolds-repo ROOT --patients 1 [2 ...]``, every frame of those patients in the vocalfolds
repository's own layout (``nav_eval.load_vocalfolds_repo``), per patient, per sequence and pooled.  All
of patient 1 (the shared subset included) is tuning data; patient 2 is the held-out claim, run once.
``--real-only`` runs the real frames alone (seconds).

Run: ``python benchmarks/bench_nav.py [--frames N] [--size WxH] [--cache DIR]``.  Rendering
dominates the run time (about a second per 320x240 frame); ``--cache`` keeps the renders in an
``.npz`` per frame outside the repository for reruns.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import data_root
from benchmarks.nav_eval import (
    GLOTTIS_PX,
    HIT_DILATION,
    OFF_CENTRE,
    load_vocalfolds,
    load_vocalfolds_repo,
    peer_detector,
    real_scores,
    trivial_cue,
)
from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.calibrate import flat_field_from_image
from sfs.camera import ray_cosine
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult, normalize_depth
from sfs.flatfield import FlatField
from sfs.preprocess import to_gray
from sfs.render import (
    ElbowScene,
    EndoscopeCamera,
    RimShadow,
    TipPose,
    ToolBar,
    elbow_path,
    occlude,
    render_elbow,
    render_white_plane,
)
from sfs.views import side_view, top_view

FPS = 30.0
STRETCHES = ("normal", "shadowed", "out of view", "over-exposed", "lens covered")
#: Light guide position (mm from the lens) of the ordinary and of the shadowed stretch.
LIGHT_OFFSET_MM = (2.0, 1.0)
SHADOW_LIGHT_OFFSET_MM = (6.0, -3.0)


@dataclass(frozen=True)
class VideoFrame:
    image: np.ndarray
    depth: np.ndarray
    radiance: np.ndarray
    field_mask: np.ndarray
    lumen_dir: np.ndarray
    in_view: bool
    stretch: str
    occluded: np.ndarray | None = None


def tip_path(scene: ElbowScene, n_frames: int) -> list[TipPose]:
    """Advance through the elbow while swaying off the centreline and swinging toward the walls."""
    t = np.linspace(0.0, 1.0, n_frames)
    s = 2.0 + t * (scene.length_mm - scene.exit_mm - 2.0)
    a, b = scene.semi_axes_mm
    offset_x = 0.35 * a * np.sin(2 * np.pi * 1.3 * t)
    offset_y = 0.35 * b * np.sin(2 * np.pi * 0.9 * t + 1.0)
    # Swings up to 35 deg: at the extremes the lumen leaves the 90 deg field of view.
    yaw = 35.0 * np.sin(2 * np.pi * 1.7 * t)
    pitch = 30.0 * np.sin(2 * np.pi * 1.1 * t + 2.0) + 5.0
    return [TipPose(s_mm=float(s[k]), offset_mm=(float(offset_x[k]), float(offset_y[k])),
                    yaw_deg=float(yaw[k]), pitch_deg=float(pitch[k])) for k in range(n_frames)]


def render_cached(scene: ElbowScene, camera: EndoscopeCamera, pose: TipPose, k: int, cache: Path | None, *,
                  highlights: int = 6) -> tuple:
    """Frame ``k`` (``highlights`` wet spots, seed ``k``): image, depth, radiance, field, lumen_dir, in_view; cached."""
    key = zlib.crc32(repr((scene, camera, pose, k, highlights)).encode())
    path = None if cache is None else cache / f"nav_{key:08x}.npz"
    if path is not None and path.exists():
        data = np.load(path)
        return (data["image"], data["depth"], data["radiance"], data["field"], data["lumen_dir"],
                bool(data["in_view"]))
    rendering = render_elbow(scene, camera, pose, highlights=highlights, seed=k)
    lumen_dir, in_view = np.array(rendering.lumen_dir), rendering.lumen_xy is not None
    if path is not None:
        np.savez_compressed(path, image=rendering.image, depth=rendering.depth, radiance=rendering.radiance,
                            field=rendering.field_mask, lumen_dir=lumen_dir, in_view=in_view)
    return rendering.image, rendering.depth, rendering.radiance, rendering.field_mask, lumen_dir, in_view


def aligned_video(width: int, height: int, cache: Path | None) -> list[VideoFrame]:
    """40 frames with the tip along the tube (sway 0.8 mm, swing 4 deg) from 2 to 30 mm, toward the bend."""
    scene = ElbowScene(albedo_variation=0.35, albedo_seed=3)
    camera = EndoscopeCamera(width=width, height=height, light_offset_mm=LIGHT_OFFSET_MM, noise_sigma=1.0)
    poses = elbow_path(scene, 40, start_mm=2.0, end_mm=30.0, sway_mm=0.8, swing_deg=4.0, seed=1)
    frames = []
    for k, pose in enumerate(poses):
        image, depth, radiance, field, lumen_dir, in_view = render_cached(scene, camera, pose, k, cache)
        frames.append(VideoFrame(image=image, depth=depth, radiance=radiance, field_mask=field,
                                 lumen_dir=lumen_dir, in_view=in_view, stretch="aligned"))
    return frames


def render_video(n_frames: int, width: int, height: int, cache: Path | None) -> tuple[list[VideoFrame], tuple]:
    scene = ElbowScene(albedo_variation=0.35, albedo_seed=3)
    camera = EndoscopeCamera(width=width, height=height, light_offset_mm=LIGHT_OFFSET_MM, noise_sigma=1.0)
    bright = EndoscopeCamera(width=width, height=height, light_offset_mm=LIGHT_OFFSET_MM, noise_sigma=1.0,
                             light_power=camera.light_power * 40.0)
    shadowing = EndoscopeCamera(width=width, height=height, light_offset_mm=SHADOW_LIGHT_OFFSET_MM, noise_sigma=1.0)
    shadowed = range(int(0.6 * n_frames), int(0.6 * n_frames) + max(3, n_frames // 10))
    over = range(int(0.45 * n_frames), int(0.45 * n_frames) + max(3, n_frames // 15))
    covered = range(int(0.75 * n_frames), int(0.75 * n_frames) + max(3, n_frames // 20))
    frames = []
    for k, pose in enumerate(tip_path(scene, n_frames)):
        used = bright if k in over else shadowing if k in shadowed else camera
        image, depth, radiance, field, lumen_dir, in_view = render_cached(scene, used, pose, k, cache)
        stretch = "normal" if in_view else "out of view"
        if k in shadowed and in_view:
            stretch = "shadowed"
        if k in over:
            stretch = "over-exposed"
        if k in covered:
            # Mucus over the lens: nothing comes back.
            image = np.zeros_like(image)
            stretch = "lens covered"
        frames.append(VideoFrame(image=image, depth=depth, radiance=radiance, field_mask=field,
                                 lumen_dir=lumen_dir, in_view=in_view, stretch=stretch))
    return frames, camera.intrinsics


def truth_depth(frame: VideoFrame) -> DepthResult:
    """The renderer's z-depth, normalized like the SFS output; escaped rays are blank."""
    field = frame.field_mask & (frame.image.reshape((*frame.image.shape[:2], -1)).max(axis=2) > 0)
    valid = field & np.isfinite(frame.depth)
    depth = normalize_depth(frame.depth, valid)
    return DepthResult(depth=depth, brightness=np.clip(frame.radiance, 0.0, 1.0).astype(np.float32),
                       field_mask=field, valid_mask=valid, highlight_mask=np.zeros(valid.shape, bool),
                       side_view=side_view(depth), top_view=top_view(depth, n_levels=10), model="truth")


def ray(x: float, y: float, intrinsics: tuple, size: tuple[int, int]) -> np.ndarray:
    fx, fy, _, _ = intrinsics
    w, h = size
    v = np.array([x * w / (2 * fx), y * h / (2 * fy), 1.0])
    return v / np.linalg.norm(v)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a @ b, -1.0, 1.0))))


def edge_direction_error_deg(point: np.ndarray, lumen_dir: np.ndarray) -> float:
    """Angle between the image-plane directions from the centre to ``point`` and toward the lumen."""
    if not np.all(np.isfinite(point)) or math.hypot(*point) == 0.0:
        return math.nan
    return angle_deg(np.append(point / np.linalg.norm(point), 0.0),
                     np.append(lumen_dir[:2] / np.linalg.norm(lumen_dir[:2]), 0.0))


def second_difference_deg(rays: list[np.ndarray | None]) -> np.ndarray:
    """``|r_(k+1) - 2 r_k + r_(k-1)|`` in degrees for each triple of consecutive rays that all exist."""
    triples = zip(rays, rays[1:], rays[2:], strict=False)
    return np.array([math.degrees(float(np.linalg.norm(c - 2 * b + a))) for a, b, c in triples
                     if a is not None and b is not None and c is not None])


def summarize(name: str, points: np.ndarray, frames: list[VideoFrame], intrinsics: tuple, size: tuple[int, int],
              commands: list | None) -> None:
    rays = [None if not np.all(np.isfinite(p)) else ray(p[0], p[1], intrinsics, size) for p in points]
    errors = np.array([math.nan if r is None else angle_deg(r, f.lumen_dir) for r, f in zip(rays, frames, strict=True)])
    in_view = np.array([f.stretch == "normal" for f in frames])
    shadow = np.array([f.stretch == "shadowed" for f in frames])
    out_view = np.array([f.stretch == "out of view" for f in frames])
    # Square pixels and a centred principal point (EndoscopeCamera): normalized x, y scale to the ray's by W/H.
    edge = np.array([edge_direction_error_deg(np.array([p[0] * size[0] / size[1], p[1]]), f.lumen_dir)
                     for p, f in zip(points, frames, strict=True)])
    jitter = second_difference_deg(rays)

    def stats(values: np.ndarray) -> str:
        values = values[np.isfinite(values)]
        if values.size == 0:
            return "    n/a      n/a"
        return f"{np.median(values):7.1f}  {np.percentile(values, 90):7.1f}"

    no_ray = sum(r is None for r in rays)
    print(f"{name:22s} {stats(errors[in_view])}   {stats(errors[shadow])}   {stats(errors[out_view])}   "
          f"{stats(edge[out_view])}   {stats(jitter)}   {no_ray:5d}")
    if commands is None:
        return
    for stretch in STRETCHES:
        chosen = [c for c, f in zip(commands, frames, strict=True) if f.stretch == stretch]
        if not chosen:
            continue
        rates = {key: np.mean([getattr(c, key) for c in chosen]) for key in ("valid", "coasting", "advance", "gated",
                                                                              "confidence")}
        shares = "  ".join(f"{key} {value:4.2f}" for key, value in rates.items())
        print(f"    {stretch:14s} n={len(chosen):4d} {shares}")
    flips = {key: sum(getattr(a, key) != getattr(b, key) for a, b in itertools.pairwise(commands)) for key in
             ("valid", "advance")}
    lost = {key: max(reaction_frames(commands, frames, stretches, key), default=0) for key, stretches in
            (("valid", ("over-exposed", "lens covered")), ("advance", ("out of view",)))}
    print(f"    flips: valid {flips['valid']}, advance {flips['advance']}; frames still valid into a loss "
          f"{lost['valid']}, still advancing out of view {lost['advance']}")


def reaction_frames(commands: list, frames: list[VideoFrame], stretches: tuple[str, ...], key: str) -> list[int]:
    """For each run of frames in ``stretches``, how many of its first frames still have ``key`` true."""
    counts = []
    for k, frame in enumerate(frames):
        if frame.stretch in stretches and (k == 0 or frames[k - 1].stretch != frame.stretch):
            n = 0
            while k + n < len(frames) and frames[k + n].stretch == frame.stretch and getattr(commands[k + n], key):
                n += 1
            counts.append(n)
    return counts


def with_field(result: DepthResult, field_mask: np.ndarray) -> DepthResult:
    """The SFS result with the renderer's field of view: field pixels the SFS left out are blank."""
    valid = result.valid_mask & field_mask
    depth = np.where(valid, result.depth, np.nan).astype(np.float32)
    return DepthResult(depth=depth, brightness=result.brightness, field_mask=field_mask, valid_mask=valid,
                       highlight_mask=result.highlight_mask, side_view=side_view(depth),
                       top_view=result.top_view, model=result.model)


def legacy_clip(args: argparse.Namespace) -> None:
    """The benchmark's original clip and rows (kept, to compare with earlier runs)."""
    width, height = (int(v) for v in args.size.lower().split("x"))

    start = time.perf_counter()
    frames, intrinsics = render_video(args.frames, width, height, args.cache)
    print(f"rendered {len(frames)} frames {width}x{height} in {time.perf_counter() - start:.0f} s; stretches: "
          + ", ".join(f"{s} {sum(f.stretch == s for f in frames)}" for s in STRETCHES))
    print("pipeline: in-process DepthEstimator + Navigator (default NavConfig, the SFS camera); "
          "angles between 3-D rays, edge dir. between 2-D directions")
    columns = ("in view", "shadowed", "out of view", "edge dir.", "jitter (2nd d.)")
    print(f"{'steering source':22s} " + "   ".join(f"{c:>16s}" for c in columns) + "   no ray")
    print(f"{'':22s} " + "   ".join(f"{'median      p90':>16s}" for _ in columns))

    size = (width, height)
    nav_ms = []
    trivial_field = None
    camera = CameraConfig(hfov_deg=90.0)  # the renderer's EndoscopeCamera default
    sources = {"truth depth": (None, False), "sfs near-light": ("near-light", False), "sfs paper": ("paper", False),
               "sfs inverse-sqrt": ("inverse-sqrt", False), "paper, true field": ("paper", True)}
    for name, (model, true_field) in sources.items():
        estimator = None if model is None else DepthEstimator(SFSConfig(model=model, camera=camera))
        navigator = Navigator(NavConfig(), camera=camera)
        commands, fields = [], []
        for k, frame in enumerate(frames):
            result = truth_depth(frame) if estimator is None else estimator(frame.image)
            if true_field:
                result = with_field(result, frame.field_mask & (to_gray(frame.image) > 0))
            t0 = time.perf_counter()
            commands.append(navigator.update(result, frame=k, timestamp_ns=round(k * 1e9 / FPS)))
            nav_ms.append((time.perf_counter() - t0) * 1e3)
            fields.append(result.field_mask)
        if model == "paper" and not true_field:
            trivial_field = fields
        summarize(name, np.array([[c.steer_x, c.steer_y] for c in commands]), frames, intrinsics, size, commands)
        raw = np.array([[c.lumen_x, c.lumen_y] for c in commands])
        summarize("  (raw, unsmoothed)", raw, frames, intrinsics, size, None)
    trivial = np.array([trivial_cue(f.image, m) for f, m in zip(frames, trivial_field, strict=True)])
    summarize("trivial darkest 10%", trivial, frames, intrinsics, size, None)
    trivial_true = np.array([trivial_cue(f.image, f.field_mask) for f in frames])
    summarize("  (renderer's field)", trivial_true, frames, intrinsics, size, None)
    print("aligned tip looking down the elbow toward the bend (40 frames, lumen in view on all): confidence "
          "median / min, frames below min_confidence, flips of valid and advance")
    aligned = aligned_video(width, height, args.cache)
    for name, (model, true_field) in sources.items():
        if true_field:
            continue
        estimator = None if model is None else DepthEstimator(SFSConfig(model=model, camera=camera))
        navigator = Navigator(NavConfig(), camera=camera)
        commands = [navigator.update(truth_depth(f) if estimator is None else estimator(f.image), frame=k,
                                     timestamp_ns=round(k * 1e9 / FPS)) for k, f in enumerate(aligned)]
        confidence = np.array([c.confidence for c in commands])
        flips = [sum(getattr(a, key) != getattr(b, key) for a, b in itertools.pairwise(commands))
                 for key in ("valid", "advance")]
        print(f"    {name:18s} confidence {np.median(confidence):.2f} / {confidence.min():.2f}, below "
              f"{int(np.sum(confidence < NavConfig().min_confidence)):2d}, flips valid {flips[0]}, advance {flips[1]}")
    ms = np.array(nav_ms)
    truth_jitter = second_difference_deg([f.lumen_dir for f in frames])
    print(f"true lumen direction jitter: median {np.median(truth_jitter):.2f}, "
          f"p90 {np.percentile(truth_jitter, 90):.2f} deg")
    quartiles = np.percentile(ms, [25, 75])
    print(f"Navigator.update: median {np.median(ms):.2f} ms, IQR {quartiles[0]:.2f}..{quartiles[1]:.2f} ms per "
          f"{width}x{height} frame ({ms.size} calls)")



# --- Two disjoint families of rendered scenes: one to tune on, one to report on -------------------


@dataclass(frozen=True)
class Family:
    """One family of rendered scenes: every parameter the issue names differs between families."""

    name: str
    scene: ElbowScene
    light_offset_mm: tuple[float, float]
    beam_sigma_deg: float
    light_power: float
    hfov_deg: float
    highlights: int
    seed: int
    occluders: tuple = ()
    #: The fast swings: (yaw amplitude deg, frames each flip is spread over).
    swing: tuple[float, int] = (25.0, 3)


@dataclass(frozen=True)
class FamilyRanges:
    """Parameter ranges of one family of rendered scenes; each clip is one draw from them.

    The ranges of different families are disjoint in every parameter the issue names (light
    offset from the lens, beam width, gain, albedo texture, wet highlights, field of view, tube
    shape), so a family tells how the navigation does on scenes it was not tuned on.
    """

    name: str
    light_offset_mm: tuple[float, float]
    beam_sigma_deg: tuple[float, float]
    light_power: tuple[float, float]
    albedo: tuple[float, float]
    albedo_variation: tuple[float, float]
    highlights: tuple[int, int]
    hfov_deg: tuple[float, float]
    semi_axis_x_mm: tuple[float, float]
    semi_axis_y_mm: tuple[float, float]
    bend_radius_mm: tuple[float, float]
    bend_angle_deg: tuple[float, float]
    bend_direction_deg: tuple[float, float]
    seeds: tuple[int, ...]
    #: Blade rim shadow and instrument ranges (sfs.render.occlude), or None for a clean view:
    #: (span deg, depth, darkness) of the shadow and (length, width, darkness, highlight) of one tool.
    occluders: tuple | None = None
    #: The fast swings of every clip (not drawn): yaw amplitude (deg) and the frames each flip takes.
    swing: tuple[float, int] = (25.0, 3)


#: The families every change is tuned on.  The others default ones ("reporting") were looked at
#: in earlier rounds and are no longer held out either; the HELD_OUT ones run only on request,
#: each once for a claim.
TUNING = ("tuning", "tuning-occluded")
HELD_OUT = ("fresh", "fresh2", "fresh3", "fresh4", "fresh5", "fresh6", "fresh7", "fresh8", "fresh9",
            "fresh10", "fresh11", "fresh12", "fresh13", "fresh14", "fresh15", "fresh16",
            "fresh17", "fresh18")


#: The span of every family up to fresh8 (fresh8's narrow beam and wide view included), with fresh9's
#: occluders: the held-out-by-seed families from fresh9 on draw each parameter over it.
_WHOLE_SPAN = dict(light_offset_mm=(0.05, 5.8), beam_sigma_deg=(24.0, 95.0), light_power=(110.0, 500.0),
                   albedo=(0.24, 0.95), albedo_variation=(0.03, 0.90), highlights=(1, 42), hfov_deg=(52.0, 125.0),
                   semi_axis_x_mm=(6.5, 17.0), semi_axis_y_mm=(5.6, 14.0), bend_radius_mm=(14.5, 62.0),
                   bend_angle_deg=(30.0, 162.0), bend_direction_deg=(0.0, 360.0),
                   occluders=(((10.0, 240.0), (0.05, 0.55), (0.0, 0.50)),
                              ((0.15, 1.5), (0.04, 0.40), (0.02, 0.66), (20.0, 255.0))))

RANGES = (
    FamilyRanges("tuning", light_offset_mm=(1.5, 2.5), beam_sigma_deg=(55.0, 65.0), light_power=(270.0, 330.0),
                 albedo=(0.70, 0.80), albedo_variation=(0.30, 0.40), highlights=(4, 8), hfov_deg=(86.0, 94.0),
                 semi_axis_x_mm=(10.5, 12.0), semi_axis_y_mm=(7.5, 8.5), bend_radius_mm=(28.0, 32.0),
                 bend_angle_deg=(80.0, 100.0), bend_direction_deg=(70.0, 110.0), seeds=(101, 102, 103)),
    FamilyRanges("reporting", light_offset_mm=(3.0, 4.5), beam_sigma_deg=(38.0, 46.0), light_power=(170.0, 210.0),
                 albedo=(0.55, 0.65), albedo_variation=(0.50, 0.60), highlights=(12, 16), hfov_deg=(98.0, 104.0),
                 semi_axis_x_mm=(8.5, 9.5), semi_axis_y_mm=(10.0, 11.0), bend_radius_mm=(22.0, 26.0),
                 bend_angle_deg=(105.0, 125.0), bend_direction_deg=(20.0, 60.0), seeds=(201, 202, 203)),
    # Run once, for the claim, after everything else was fixed (README, "Navigation").
    FamilyRanges("fresh", light_offset_mm=(0.5, 1.2), beam_sigma_deg=(48.0, 53.0), light_power=(225.0, 260.0),
                 albedo=(0.82, 0.90), albedo_variation=(0.42, 0.48), highlights=(9, 11), hfov_deg=(78.0, 84.0),
                 semi_axis_x_mm=(9.6, 10.3), semi_axis_y_mm=(9.0, 9.8), bend_radius_mm=(34.0, 38.0),
                 bend_angle_deg=(60.0, 75.0), bend_direction_deg=(130.0, 170.0), seeds=(9301, 9302, 9303)),
    # 'fresh' was looked at once and its gain x6 stretch then shaped the advance rule; 'fresh2' is
    # the held-out family run once, at the very end (README, "Navigation").
    FamilyRanges("fresh2", light_offset_mm=(2.6, 2.9), beam_sigma_deg=(66.0, 72.0), light_power=(140.0, 165.0),
                 albedo=(0.46, 0.53), albedo_variation=(0.20, 0.28), highlights=(17, 20), hfov_deg=(70.0, 76.0),
                 semi_axis_x_mm=(12.5, 13.5), semi_axis_y_mm=(6.5, 7.2), bend_radius_mm=(39.0, 43.0),
                 bend_angle_deg=(50.0, 58.0), bend_direction_deg=(200.0, 250.0), seeds=(9401, 9402, 9403)),
    # The tuning clips with a blade's rim shadow and a dark instrument laid on (sfs.render.occlude):
    # the failure modes of real frames, to tune against.
    FamilyRanges("tuning-occluded", light_offset_mm=(1.5, 2.5), beam_sigma_deg=(55.0, 65.0),
                 light_power=(270.0, 330.0), albedo=(0.70, 0.80), albedo_variation=(0.30, 0.40), highlights=(4, 8),
                 hfov_deg=(86.0, 94.0), semi_axis_x_mm=(10.5, 12.0), semi_axis_y_mm=(7.5, 8.5),
                 bend_radius_mm=(28.0, 32.0), bend_angle_deg=(80.0, 100.0), bend_direction_deg=(70.0, 110.0),
                 seeds=(101, 102, 103),
                 occluders=(((60.0, 120.0), (0.12, 0.25), (0.05, 0.2)),
                            ((0.4, 0.8), (0.08, 0.16), (0.1, 0.25), (60.0, 150.0)))),
    # Defined by the adaptive-noise work before its final run and run once, at the very end: the
    # held-out claim after fresh2 was reported.  Disjoint from every family above in each range,
    # occluders included.
    FamilyRanges("fresh3", light_offset_mm=(1.25, 1.45), beam_sigma_deg=(73.0, 80.0), light_power=(340.0, 380.0),
                 albedo=(0.38, 0.45), albedo_variation=(0.62, 0.70), highlights=(1, 3), hfov_deg=(105.0, 110.0),
                 semi_axis_x_mm=(13.6, 14.5), semi_axis_y_mm=(11.2, 12.0), bend_radius_mm=(44.0, 48.0),
                 bend_angle_deg=(40.0, 48.0), bend_direction_deg=(260.0, 340.0), seeds=(9501, 9502, 9503),
                 occluders=(((125.0, 160.0), (0.26, 0.32), (0.21, 0.3)),
                            ((0.82, 1.0), (0.17, 0.22), (0.26, 0.35), (151.0, 200.0)))),
    # Defined after fresh3 had been run and its gain x6 advances diagnosed, with the exposure rules
    # (overexposed_min_saturated, advance_max_brightening) chosen on the tuning families, and run
    # once, at the very end: the held-out claim for those rules.  Disjoint from every family above
    # in each range: narrow beam, strong light, dark low-contrast albedo, many highlights, narrow
    # field of view, a small tall tube with a sharp bend, its own occluders.
    FamilyRanges("fresh4", light_offset_mm=(4.6, 5.2), beam_sigma_deg=(30.0, 36.0), light_power=(390.0, 430.0),
                 albedo=(0.30, 0.36), albedo_variation=(0.10, 0.18), highlights=(21, 25), hfov_deg=(60.0, 68.0),
                 semi_axis_x_mm=(7.5, 8.3), semi_axis_y_mm=(12.2, 13.0), bend_radius_mm=(18.0, 21.0),
                 bend_angle_deg=(126.0, 140.0), bend_direction_deg=(175.0, 195.0), seeds=(9601, 9602, 9603),
                 occluders=(((30.0, 55.0), (0.33, 0.38), (0.31, 0.36)),
                            ((0.25, 0.38), (0.23, 0.27), (0.36, 0.42), (201.0, 230.0)))),
    # Defined by the fifth navigation round (all of real patient 1 and the tuning families used for
    # tuning), never run by it: the lead runs it once, at the very end, for the rendered claim.
    # Disjoint from every family above in each range: light guide next to the lens, a very wide
    # beam, weak light, a pale mucosa with strong texture, many highlights, a narrow field of view,
    # a wide flat tube with a gentle long bend toward the lower right, a black blade shadow over
    # a large arc, a long, wide, near-black instrument, and faster swings (32 deg in 2 frames).
    FamilyRanges("fresh5", light_offset_mm=(0.25, 0.45), beam_sigma_deg=(82.0, 88.0), light_power=(110.0, 135.0),
                 albedo=(0.66, 0.69), albedo_variation=(0.72, 0.80), highlights=(26, 30), hfov_deg=(52.0, 58.0),
                 semi_axis_x_mm=(14.7, 15.5), semi_axis_y_mm=(8.55, 8.95), bend_radius_mm=(49.0, 54.0),
                 bend_angle_deg=(30.0, 38.0), bend_direction_deg=(112.0, 128.0), seeds=(9701, 9702, 9703),
                 occluders=(((161.0, 200.0), (0.39, 0.45), (0.0, 0.04)),
                            ((1.02, 1.3), (0.28, 0.32), (0.02, 0.09), (231.0, 250.0))),
                 swing=(32.0, 2)),
    # Defined by the lead at the start of the sixth round (2026-12-17 01:25 UTC), before any of that
    # round's navigation changes were measured; fresh5 and all of patient 2 were seen by then, so
    # this is the round's rendered held-out claim, run once at the very end.  Outside the range of
    # every family above in each scene parameter: the light guide far from the lens, the widest
    # beam, a weak-to-middling light, a pale, nearly untextured mucosa with many highlights, the
    # widest field of view, a small, tall tube with the sharpest, longest bend, up and to the
    # right; a faint shallow shadow over a wide arc and a short, thin, mid-grey instrument with a
    # bright streak; wider swings.
    FamilyRanges("fresh6", light_offset_mm=(5.3, 5.8), beam_sigma_deg=(89.0, 95.0), light_power=(213.0, 222.0),
                 albedo=(0.91, 0.95), albedo_variation=(0.03, 0.08), highlights=(31, 35), hfov_deg=(111.0, 118.0),
                 semi_axis_x_mm=(6.5, 7.3), semi_axis_y_mm=(13.2, 14.0), bend_radius_mm=(14.5, 17.0),
                 bend_angle_deg=(141.0, 150.0), bend_direction_deg=(342.0, 358.0), seeds=(9801, 9802, 9803),
                 occluders=(((205.0, 240.0), (0.05, 0.10), (0.43, 0.50)),
                            ((0.15, 0.24), (0.04, 0.07), (0.45, 0.55), (251.0, 255.0))),
                 swing=(36.0, 3)),
    # Defined by the lead in round 6 (2026-12-17 02:20 UTC) after fresh6 had been run, before the
    # round's filter work (which tunes on fresh5 and fresh6): run once at the end for that work's
    # claim.  Disjoint from tuning, tuning-occluded, fresh5 and fresh6 in every range; it overlaps
    # the long-seen reporting, fresh2 and fresh3 families in some (the ranges left are few).
    FamilyRanges("fresh7", light_offset_mm=(3.2, 4.2), beam_sigma_deg=(44.0, 50.0), light_power=(150.0, 200.0),
                 albedo=(0.50, 0.60), albedo_variation=(0.45, 0.60), highlights=(12, 18), hfov_deg=(96.0, 106.0),
                 semi_axis_x_mm=(8.8, 9.8), semi_axis_y_mm=(10.0, 11.5), bend_radius_mm=(36.0, 44.0),
                 bend_angle_deg=(55.0, 75.0), bend_direction_deg=(200.0, 260.0), seeds=(9901, 9902, 9903),
                 occluders=(((90.0, 140.0), (0.15, 0.25), (0.20, 0.35)),
                            ((0.5, 0.8), (0.10, 0.16), (0.25, 0.40), (150.0, 200.0))),
                 swing=(30.0, 3)),
    # Defined by the lead at the start of the seventh round (2026-12-17 03:25 UTC), before any of
    # that round's changes were measured; every family above, and both real patients, had been seen
    # by then.  This is the round's rendered held-out claim, run once at the very end.  Outside the
    # range of every family above in each scene parameter: a light guide at the lens, the narrowest
    # beam, the strongest light, a dark, strongly textured mucosa with the most highlights, the
    # widest field of view, a wide, flat (slit-like) tube with a long, gentle-radius bend toward
    # the upper right; a narrow deep shadow, and a long, wide, lit-grey instrument without a streak
    # (darker than the wall by about half, as the real instruments are); the widest, slowest swings.
    # Only the clips' in-view frame counts were looked at before committing (216 of 360 at 160x120;
    # a narrow field of view, 45-50 deg, left 102 and was replaced).
    FamilyRanges("fresh8", light_offset_mm=(0.05, 0.22), beam_sigma_deg=(24.0, 29.0), light_power=(440.0, 500.0),
                 albedo=(0.24, 0.29), albedo_variation=(0.82, 0.90), highlights=(36, 42), hfov_deg=(119.0, 125.0),
                 semi_axis_x_mm=(16.0, 17.0), semi_axis_y_mm=(5.6, 6.3), bend_radius_mm=(56.0, 62.0),
                 bend_angle_deg=(152.0, 162.0), bend_direction_deg=(0.0, 18.0), seeds=(10001, 10002, 10003),
                 occluders=(((10.0, 28.0), (0.46, 0.55), (0.37, 0.42)),
                            ((1.32, 1.5), (0.33, 0.40), (0.56, 0.66), (20.0, 50.0))),
                 swing=(40.0, 4)),
    # Defined by the lead at the start of the eighth round (2026-12-17 05:35 UTC), before any of
    # that round's changes were measured; every family above and both real patients had been seen.
    # No range is left outside all the others, so this family is held out by seed, not by range:
    # each parameter is drawn over the span of every family above (fresh8's narrow beam and wide
    # view included), with its own occluders and swings, and four clips instead of three.  Run once
    # by the lead at the very end, for the round's rendered claim.
    FamilyRanges("fresh9", **_WHOLE_SPAN,
                 seeds=(10101, 10102, 10103, 10104),
                 swing=(34.0, 3)),
    # Defined by the lead at the start of the ninth round (2026-12-17 07:55 UTC), before any of
    # that round's changes were measured; every family above (fresh9 included) and both real patients
    # had been seen.  Held out by seed, like fresh9: each parameter over the span of every family
    # above, its own occluders, and faster swings (2 frames a flip) for the lag.  Run once by the
    # lead at the very end, for the round's rendered claim.
    FamilyRanges("fresh10", **_WHOLE_SPAN,
                 seeds=(10201, 10202, 10203, 10204),
                 swing=(30.0, 2)),
    # Defined by the lead in the tenth round (2026-12-17 10:10 UTC), after round 9's held-out claim
    # (fresh10, torus 9601-9610) had been run and before any change made after it was measured.
    # Held out by seed over the span of every family above, like fresh10, with fresh10's faster
    # swings.  Run once by the lead at the end, for the claim of changes made after round 9's.
    FamilyRanges("fresh11", **_WHOLE_SPAN,
                 seeds=(10301, 10302, 10303, 10304, 10305, 10306),
                 swing=(30.0, 2)),
    # Defined by the lead in the tenth round (2026-12-17 10:35 UTC), after round 10's claim on
    # fresh11 and torus 9701-9710 had been run and before any later change was measured; the
    # same span and swings.  Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh12", **_WHOLE_SPAN,
                 seeds=(10401, 10402, 10403, 10404, 10405, 10406),
                 swing=(30.0, 2)),
    # Defined by the lead in the eleventh round (2026-12-17 12:55 UTC), after round 11's claim on
    # fresh12 and torus 9801-9810 had been run and before any later change was measured; the same
    # span and swings.  Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh13", **_WHOLE_SPAN,
                 seeds=(10501, 10502, 10503, 10504, 10505, 10506),
                 swing=(30.0, 2)),
    # Defined by the lead in the eleventh round (2026-12-17 13:10 UTC), after round 12's claim on
    # fresh13 and torus 9901-9910 had been run and before any later change was measured; the same
    # span and swings.  Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh14", **_WHOLE_SPAN,
                 seeds=(10601, 10602, 10603, 10604, 10605, 10606),
                 swing=(30.0, 2)),
    # Defined by the lead in the twelfth round (2026-12-17 16:02 UTC), after round 13's claim on
    # fresh14 and torus 10901-10910 had been run and before any later change was measured; the same
    # span and swings.  Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh15", **_WHOLE_SPAN,
                 seeds=(10701, 10702, 10703, 10704, 10705, 10706),
                 swing=(30.0, 2)),
    # Defined by the lead in the thirteenth round (2026-12-17 18:07 UTC), after round 14's claim on
    # fresh15 and torus 11001-11010 had been run and before any later change was measured; the same
    # span and swings.  Run once by the lead, for the claim of changes made after it.  Seed 10804 draws
    # a tube that folds onto itself (bend radius 16.3 mm under its 17.0 mm semi-axis: ElbowScene refuses
    # it), so the next seed, 10807, takes its place: chosen by whether the scene exists, nothing scored.
    FamilyRanges("fresh16", **_WHOLE_SPAN,
                 seeds=(10801, 10802, 10803, 10805, 10806, 10807),
                 swing=(30.0, 2)),
    # Defined by the lead in the fifteenth round (2026-12-17 21:00 UTC), after round 15's claim on
    # fresh16 and torus 11101-11110 had been run and before any later change was measured; the same
    # span and swings (seeds 10901-10906 each draw a scene ElbowScene accepts: checked, nothing scored).
    # Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh17", **_WHOLE_SPAN,
                 seeds=(10901, 10902, 10903, 10904, 10905, 10906),
                 swing=(30.0, 2)),
    # Defined by the lead in the sixteenth round (2026-12-17 23:35 UTC), after round 16's claim on
    # fresh17 and torus 11201-11210 had been run and before any later change was measured; the same
    # span and swings.  Run once by the lead, for the claim of changes made after it.
    FamilyRanges("fresh18", **_WHOLE_SPAN,
                 seeds=(11001, 11002, 11003, 11004, 11005, 11006),
                 swing=(30.0, 2)),
)


def sample_family(ranges: FamilyRanges, seed: int) -> Family:
    """One clip's scene, camera and light drawn uniformly from ``ranges`` with ``seed``."""
    rng = np.random.default_rng(seed)

    def draw(bounds: tuple[float, float]) -> float:
        return float(round(rng.uniform(*bounds), 3))

    offset, offset_dir = draw(ranges.light_offset_mm), rng.uniform(0.0, 2.0 * np.pi)
    scene = ElbowScene(semi_axes_mm=(draw(ranges.semi_axis_x_mm), draw(ranges.semi_axis_y_mm)),
                       bend_radius_mm=draw(ranges.bend_radius_mm), bend_angle_deg=draw(ranges.bend_angle_deg),
                       bend_direction_deg=draw(ranges.bend_direction_deg), albedo=draw(ranges.albedo),
                       albedo_variation=draw(ranges.albedo_variation), albedo_seed=seed)
    family = Family(f"{ranges.name}/{seed}", scene,
                    light_offset_mm=(round(offset * math.cos(offset_dir), 3), round(offset * math.sin(offset_dir), 3)),
                    beam_sigma_deg=draw(ranges.beam_sigma_deg), light_power=draw(ranges.light_power),
                    hfov_deg=draw(ranges.hfov_deg), highlights=int(rng.integers(ranges.highlights[0],
                                                                                 ranges.highlights[1] + 1)),
                    seed=seed, swing=ranges.swing)
    if ranges.occluders is None:
        return family
    # Drawn after everything else, so a family's clips are its clean clips with occluders laid on.
    (span, depth, shadow_dark), (length, width, tool_dark, highlight) = ranges.occluders
    shadow_angle = draw((0.0, 360.0))
    # The instrument enters at least 90 degrees away from the shadow's middle.
    tool_angle = shadow_angle + draw((90.0, 270.0))
    occluders = (RimShadow(angle_deg=shadow_angle, span_deg=draw(span), depth=draw(depth), darkness=draw(shadow_dark)),
                 ToolBar(angle_deg=tool_angle % 360.0, length=draw(length), width=draw(width), darkness=draw(tool_dark),
                         highlight=draw(highlight)))
    return dataclasses.replace(family, occluders=occluders)


#: Stretches of a family clip, as fractions of its length: lens covered by lit tissue, over-exposed (gain x6).
COVERED_SPAN = (0.30, 0.37)
OVER_SPAN = (0.62, 0.68)


def family_poses(family: Family, n_frames: int) -> list[TipPose]:
    """Advance through the tube with slow sway and fast swings (the yaw flips 50 deg in 3 frames)."""
    scene = family.scene
    rng = np.random.default_rng(family.seed)
    t = np.linspace(0.0, 1.0, n_frames)
    s = 2.0 + t * (scene.length_mm - scene.exit_mm - 2.0)
    a, b = scene.semi_axes_mm
    phase = rng.uniform(0, 2 * np.pi, 3)
    offset_x = 0.3 * a * np.sin(2 * np.pi * 1.1 * t + phase[0])
    offset_y = 0.3 * b * np.sin(2 * np.pi * 0.8 * t + phase[1])
    # Fast swings: a square wave of +-amplitude in yaw (25 deg), its edges spread over a few frames
    # (3), plus a slow pitch.
    amplitude, edge = family.swing
    square = np.sign(np.sin(2 * np.pi * 2.5 * t + phase[2]))
    padded = np.pad(square, ((edge - 1) // 2, edge - 1 - (edge - 1) // 2), mode="edge")
    yaw = amplitude * np.convolve(padded, np.ones(edge) / edge, mode="valid")
    pitch = 20.0 * np.sin(2 * np.pi * 0.7 * t) + 5.0
    return [TipPose(s_mm=float(s[k]), offset_mm=(float(offset_x[k]), float(offset_y[k])), yaw_deg=float(yaw[k]),
                    pitch_deg=float(pitch[k])) for k in range(n_frames)]


def covered_image(field: np.ndarray, tint_like: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A lens pressed on lit tissue: a near-uniform mid-grey field (the beam's gentle falloff, noise)."""
    h, w = field.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (w / 2) ** 2
    level = rng.uniform(90.0, 150.0) * (1.0 - 0.08 * r2)
    lit = tint_like[field].reshape(-1, 3).mean(axis=0)
    tint = lit / max(lit.mean(), 1.0)
    image = level[..., None] * tint[None, None, :] + rng.normal(0.0, 1.0, (h, w, 3))
    image[~field] = 0
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def family_clip(family: Family, n_frames: int, width: int, height: int, cache: Path | None) -> list[VideoFrame]:
    camera = EndoscopeCamera(width=width, height=height, hfov_deg=family.hfov_deg,
                             light_offset_mm=family.light_offset_mm, beam_sigma_deg=family.beam_sigma_deg,
                             light_power=family.light_power, noise_sigma=1.0)
    bright = EndoscopeCamera(width=width, height=height, hfov_deg=family.hfov_deg,
                             light_offset_mm=family.light_offset_mm, beam_sigma_deg=family.beam_sigma_deg,
                             light_power=family.light_power * 6.0, noise_sigma=1.0)
    covered = range(int(COVERED_SPAN[0] * n_frames), int(COVERED_SPAN[1] * n_frames))
    over = range(int(OVER_SPAN[0] * n_frames), int(OVER_SPAN[1] * n_frames))
    rng = np.random.default_rng(family.seed)
    frames = []
    for k, pose in enumerate(family_poses(family, n_frames)):
        used = bright if k in over else camera
        image, depth, radiance, field, lumen_dir, in_view = render_cached(family.scene, used, pose, k, cache,
                                                                          highlights=family.highlights)
        stretch = "normal" if in_view else "out of view"
        if k in over:
            stretch = "over-exposed"
        occluded = None
        if family.occluders:
            image, occluded = occlude(image, field, family.occluders)
        if k in covered:
            image = covered_image(field, image, rng)
            stretch = "lens covered"
        frames.append(VideoFrame(image=image, depth=depth, radiance=radiance, field_mask=field,
                                 lumen_dir=lumen_dir, in_view=in_view, stretch=stretch, occluded=occluded))
    return frames


def direction_components(rays: list[np.ndarray | None]) -> np.ndarray:
    """Per frame the ray's angles (deg) about the camera's y and x axes: atan(x/z), atan(y/z); NaN without a ray."""
    return np.array([[math.nan, math.nan] if r is None else
                     [math.degrees(math.atan2(r[0], r[2])), math.degrees(math.atan2(r[1], r[2]))] for r in rays])


def lag_frames(truth: np.ndarray, command: np.ndarray, max_lag: int = 10) -> int:
    """Delay (frames) of the command behind the truth maximizing their cross-correlation, both axes summed.

    Frames where either is missing are left out; each series is mean-removed over the frames used.
    """
    best, best_value = 0, -math.inf
    n = truth.shape[0]
    for lag in range(-max_lag, max_lag + 1):
        t = truth[max(0, -lag):n - max(0, lag)]
        c = command[max(0, lag):n - max(0, -lag)]
        both = np.all(np.isfinite(t), axis=1) & np.all(np.isfinite(c), axis=1)
        if both.sum() < 10:
            continue
        t, c = t[both] - t[both].mean(axis=0), c[both] - c[both].mean(axis=0)
        value = float((t * c).sum() / math.sqrt((t * t).sum() * (c * c).sum()))
        if value > best_value:
            best, best_value = lag, value
    return best


def on_mask(point: np.ndarray, mask: np.ndarray) -> bool:
    """The normalized image point lies on a pixel of ``mask`` (False without a point)."""
    if not np.all(np.isfinite(point)):
        return False
    h, w = mask.shape
    col, row = round(point[0] * w / 2 + (w - 1) / 2), round(point[1] * h / 2 + (h - 1) / 2)
    return 0 <= row < h and 0 <= col < w and bool(mask[row, col])


@dataclass
class Pooled:
    """One method's raw figures pooled over the clips of a family."""

    errors: list[float]
    excess: list[float]
    lags: list[int]
    no_ray: int = 0
    on_occluder: int = 0
    occluded_clips: int = 0

    def add(self, points: np.ndarray, frames: list[VideoFrame], intrinsics: tuple, size: tuple[int, int]) -> None:
        """Add one clip: angles with the lumen in view, excess jitter, the clip's lag."""
        rays = [None if not np.all(np.isfinite(p)) else ray(p[0], p[1], intrinsics, size) for p in points]
        in_view = [f.stretch == "normal" for f in frames]
        self.errors += [angle_deg(r, f.lumen_dir) for r, f, v in zip(rays, frames, in_view, strict=True)
                        if v and r is not None]
        self.excess += [max(0.0, angle_deg(r1, r0) - angle_deg(f1.lumen_dir, f0.lumen_dir))
                        for r0, r1, f0, f1, v0, v1 in zip(rays, rays[1:], frames, frames[1:], in_view, in_view[1:],
                                                          strict=False)
                        if v0 and v1 and r0 is not None and r1 is not None]
        truth = direction_components([np.asarray(f.lumen_dir) if v else None for f, v in zip(frames, in_view,
                                                                                             strict=True)])
        self.lags.append(lag_frames(truth, direction_components(rays)))
        self.no_ray += sum(r is None for r, v in zip(rays, in_view, strict=True) if v)
        if frames and frames[0].occluded is not None:
            self.occluded_clips += 1
            self.on_occluder += sum(on_mask(p, f.occluded) for p, f, v in zip(points, frames, in_view, strict=True)
                                    if v)

    def row(self, name: str) -> str:
        errors = np.array(self.errors)
        median = float(np.median(errors)) if errors.size else math.nan
        p90 = float(np.percentile(errors, 90)) if errors.size else math.nan
        jitter = float(np.mean(self.excess)) if self.excess else math.nan
        lags = "/".join(str(v) for v in self.lags)
        occluder = f"{self.on_occluder:8d}" if self.occluded_clips else f"{'-':>8s}"
        return f"  {name:30s} {median:7.1f} {p90:7.1f} {jitter:7.2f} {lags:>8s} {self.no_ray:6d} {occluder}"


def gate_metrics(commands: list, frames: list[VideoFrame], counts: dict) -> None:
    """Add one clip's covered / over-exposed figures to ``counts``: frames, not valid, advance, frames to valid."""
    for stretch in ("lens covered", "over-exposed"):
        index = [k for k, f in enumerate(frames) if f.stretch == stretch]
        if not index:
            continue
        c = counts.setdefault(stretch, {"n": 0, "invalid": 0, "advance": 0, "back": [], "back_in_view": [],
                                        "reasons": set(), "before": []})
        # Was the track valid on the frame before the stretch: "valid again after" is a recovery only
        # then; else it is how long the ordinary frames after it take to reach the confidence at all.
        c["before"].append(index[0] > 0 and bool(commands[index[0] - 1].valid))
        c["n"] += len(index)
        c["invalid"] += sum(not commands[k].valid for k in index)
        c["advance"] += sum(commands[k].advance for k in index)
        after = index[-1] + 1
        back = next((n for n in range(0, len(frames) - after) if commands[after + n].valid), -1)
        c["back"].append(back)
        # Of those frames, the ones with the lumen in view: a command is not expected to be valid
        # while the lumen is out of the field.
        c["back_in_view"].append(-1 if back < 0 else sum(frames[after + n].stretch == "normal" for n in range(back)))
        c["reasons"] |= {commands[k].reason for k in index}


#: The key of ``gate_metrics``' counts under which ``validity_metrics`` keeps the ordinary frames' figures.
VALIDITY = "ordinary in view"
#: Raw point errors (deg) under which a frame's raw lumen point counts as right, for ``validity_line``.
RIGHT_DEG = (10.0, 20.0)


def validity_metrics(commands: list, frames: list, intrinsics: tuple, size: tuple[int, int], counts: dict) -> None:
    """Add one clip's ordinary in-view frames with a measurement (every gate passed, a region found) to ``counts``:
    each one's confidence, ``valid`` and raw lumen point error (deg)."""
    c = counts.setdefault(VALIDITY, {"confidence": [], "valid": [], "error": []})
    for command, frame in zip(commands, frames, strict=True):
        if frame.stretch != "normal" or command.reason not in ("ok", "low_confidence", "gated"):
            continue
        c["confidence"].append(command.confidence)
        c["valid"].append(bool(command.valid))
        c["error"].append(angle_deg(ray(command.lumen_x, command.lumen_y, intrinsics, size), frame.lumen_dir))


def rank_auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """The probability that a positive's score exceeds a negative's, ties counting half (Mann-Whitney); NaN
    without both."""
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    # Mid-ranks of the tied groups: the rank of a group's first member plus half its size.
    ranks = (np.cumsum(counts) - (counts - 1) / 2.0)[inverse]
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def validity_line(counts: dict) -> str:
    """How ``valid`` and the confidence separate right raw points from wrong ones (``validity_metrics``)."""
    c = counts.get(VALIDITY)
    if not c or not c["error"]:
        return "no ordinary frame with a measurement"
    confidence, valid, error = (np.asarray(c[k]) for k in ("confidence", "valid", "error"))
    # Of the frames the navigator trusts, the share whose raw point is wrong (over the last of RIGHT_DEG).
    trusted_wrong = f"{np.mean(error[valid] >= RIGHT_DEG[-1]):.3f}" if valid.any() else "-"
    parts = [f"n={error.size} valid {valid.mean():.2f} (of them raw >= {RIGHT_DEG[-1]:g} deg {trusted_wrong})"]
    for right_deg in RIGHT_DEG:
        right = error < right_deg
        not_valid = f"{np.mean(~valid[right]):.2f}" if right.any() else "-"
        wrong_valid = f"{np.mean(valid[~right]):.2f}" if (~right).any() else "-"
        parts.append(f"raw < {right_deg:g} deg {right.mean():.2f}: confidence AUC {rank_auc(confidence, right):.3f}, "
                     f"right not valid {not_valid}, wrong valid {wrong_valid}")
    return "; ".join(parts)


def gate_line(counts: dict) -> str:
    return "; ".join(
        f"{stretch}: n={c['n']} not valid {c['invalid'] / c['n']:.2f}, advance {c['advance']}, valid again after "
        f"{'/'.join(str(v) if v >= 0 else 'never' for v in c['back'])} frames "
        f"(with the lumen in view {'/'.join(str(v) if v >= 0 else 'never' for v in c['back_in_view'])}; "
        f"valid on the frame before {'/'.join('yes' if v else 'no' for v in c['before'])}), "
        f"reasons {'/'.join(sorted(c['reasons']))}"
        for stretch, c in counts.items() if stretch != VALIDITY)


def pooled_methods(configs: dict) -> tuple[dict[str, Pooled], dict[str, dict]]:
    """Empty pooled figures for each configuration's steering and raw point, the trivial cue and the peer; gates."""
    names = [*(f"oralstream steer [{n}]" for n in configs), *(f"  raw lumen point [{n}]" for n in configs),
             "trivial darkest 10% (raw)", "peer Zabulis detector (raw)"]
    return {name: Pooled([], [], []) for name in names}, {name: {} for name in configs}


def score_clip(frames: list, results: list[DepthResult], camera: CameraConfig, intrinsics: tuple,
               size: tuple[int, int], configs: dict, pooled: dict[str, Pooled], gates: dict[str, dict]) -> None:
    """One clip through a fresh navigator per configuration, and the trivial cue and the peer, into ``pooled``.

    ``frames`` carry ``image``, ``stretch``, ``lumen_dir`` and ``occluded`` (:class:`VideoFrame` or alike).
    """
    for name, config in configs.items():
        navigator = Navigator(config, camera=camera)
        commands = [navigator.update(r, frame=k, timestamp_ns=round(k * 1e9 / FPS)) for k, r in enumerate(results)]
        pooled[f"oralstream steer [{name}]"].add(np.array([[c.steer_x, c.steer_y] for c in commands]), frames,
                                                 intrinsics, size)
        pooled[f"  raw lumen point [{name}]"].add(np.array([[c.lumen_x, c.lumen_y] for c in commands]), frames,
                                                  intrinsics, size)
        gate_metrics(commands, frames, gates[name])
        validity_metrics(commands, frames, intrinsics, size, gates[name])
    pooled["trivial darkest 10% (raw)"].add(
        np.array([trivial_cue(f.image, r.field_mask) for f, r in zip(frames, results, strict=True)]), frames,
        intrinsics, size)
    pooled["peer Zabulis detector (raw)"].add(
        np.array([peer_detector(f.image, r.field_mask) for f, r in zip(frames, results, strict=True)]), frames,
        intrinsics, size)


def print_pooled(title: str, pooled: dict[str, Pooled], gates: dict[str, dict]) -> None:
    print(title)
    print(f"  {'method':30s} {'median':>7s} {'p90':>7s} {'jitter':>7s} {'lag/clip':>8s} {'no ray':>6s} "
          f"{'on occl.':>8s}   (deg, deg, deg/frame excess, frames, frames; lumen in view, pooled over clips)")
    for name, figures in pooled.items():
        print(figures.row(name))
    for name, counts in gates.items():
        print(f"    gates [{name}]: {gate_line(counts)}")
    for name, counts in gates.items():
        print(f"    validity [{name}]: ordinary in-view frames with a measurement: {validity_line(counts)}")


#: Distance of the calibration's white plane (``--flat-field``): nav15c's white-plane check found 50 mm or
#: more keeps the error of a light assumed at the lens small (docs/accuracy.md, Round 15).
WHITE_PLANE_MM = 50.0


def divided_frames(frames: list, flat: FlatField, camera: CameraConfig) -> list:
    """The frames as a calibrated camera would show them, for the cues that read the image (trivial, peer).

    Each frame's encoded image divided by ``F ** (1 / gamma)`` (linear light divided by F), rescaled so
    its brightest unclipped field value is unchanged, clipped channels kept at 255 (nav15c's oracle.py).
    The pipeline itself divides inside the SFS (``CameraConfig.flat_field``); this is the cues' view.
    """
    out = []
    falloff = None
    for f in frames:
        if falloff is None:
            h, w = f.image.shape[:2]
            fx, fy, cx, cy = camera.pinhole(h, w)
            falloff = flat.image(ray_cosine((h, w), fx=fx, fy=fy, cx=cx, cy=cy)).astype(np.float64)
            scale = falloff ** (1.0 / camera.gamma)
        image = f.image.astype(np.float64)
        clipped = f.image >= 255
        field = f.image.max(axis=-1) > 0 if f.image.ndim == 3 else f.image > 0
        divided = image / (scale[..., None] if image.ndim == 3 else scale)
        ok = (field[..., None] if image.ndim == 3 else field) & ~clipped
        if ok.any():
            divided *= image[ok].max() / max(float(divided[ok].max()), 1e-9)
        divided[clipped] = 255.0
        out.append(dataclasses.replace(f, image=np.clip(np.rint(divided), 0, 255).astype(np.uint8)))
    return out


def falloff_error(flat: FlatField, true: np.ndarray, camera: CameraConfig, field: np.ndarray) -> tuple[float, float]:
    """Median and worst ``|F_est / F - 1|`` over the field (the renderer's true F: reported, never used)."""
    h, w = field.shape
    fx, fy, cx, cy = camera.pinhole(h, w)
    error = np.abs(flat.image(ray_cosine((h, w), fx=fx, fy=fy, cx=cx, cy=cy)) / true - 1.0)[field]
    return float(np.median(error)), float(error.max())


def run_family(ranges: FamilyRanges, n_frames: int, width: int, height: int, cache: Path | None,
               configs: dict, *, flat_field: bool = False) -> None:
    """Every clip of the family through the SFS and the navigator; figures pooled over the clips.

    With ``flat_field`` the same clips also run calibrated, in the same run: a 50 mm white plane rendered
    with each clip's own camera (:func:`sfs.render.render_white_plane`), the falloff estimated from that
    image with the light assumed at the lens (:func:`sfs.calibrate.flat_field_from_image`; the true F is
    only printed against), the estimator given it (``CameraConfig.flat_field``), the trivial cue and the
    peer on the divided frames (:func:`divided_frames`).
    """
    size = (width, height)
    pooled, gates = pooled_methods(configs)
    calibrated, calibrated_gates = pooled_methods(configs)
    stretches: dict[str, int] = {}
    for seed in ranges.seeds:
        family = sample_family(ranges, seed)
        frames = family_clip(family, n_frames, width, height, cache)
        for f in frames:
            stretches[f.stretch] = stretches.get(f.stretch, 0) + 1
        camera = CameraConfig(hfov_deg=family.hfov_deg)
        intrinsics = EndoscopeCamera(width=width, height=height, hfov_deg=family.hfov_deg).intrinsics
        estimator = DepthEstimator(SFSConfig(camera=camera))
        score_clip(frames, [estimator(f.image) for f in frames], camera, intrinsics, size, configs, pooled, gates)
        if flat_field:
            scope = EndoscopeCamera(width=width, height=height, hfov_deg=family.hfov_deg,
                                    light_offset_mm=family.light_offset_mm, beam_sigma_deg=family.beam_sigma_deg,
                                    light_power=family.light_power, noise_sigma=1.0)
            flat = flat_field_from_image(render_white_plane(scope, WHITE_PLANE_MM, seed=seed), camera,
                                         distance_mm=WHITE_PLANE_MM)
            cal_camera = dataclasses.replace(camera, flat_field=flat)
            cal_estimator = DepthEstimator(SFSConfig(camera=cal_camera))
            score_clip(divided_frames(frames, flat, camera), [cal_estimator(f.image) for f in frames], cal_camera,
                       intrinsics, size, configs, calibrated, calibrated_gates)
            theta = np.arccos(np.clip(ray_cosine((height, width), fx=intrinsics[0], fy=intrinsics[1],
                                                 cx=intrinsics[2], cy=intrinsics[3]).astype(np.float64), -1, 1))
            true = np.exp(-0.5 * (theta / math.radians(family.beam_sigma_deg)) ** 2)
            median, worst = falloff_error(flat, true, camera, frames[0].field_mask)
            edge = float(true[frames[0].field_mask].min())
            print(f"  clip {seed}: beam sigma {family.beam_sigma_deg:.0f} deg, offset "
                  f"{math.hypot(*family.light_offset_mm):.1f} mm, true F at the field's edge {edge:.2f}; "
                  f"|F_est / F - 1| median {median:.3f}, worst {worst:.3f}", flush=True)
    title = (f"family {ranges.name!r}: clips (seeds) {', '.join(str(s) for s in ranges.seeds)}, {n_frames} frames "
             f"each {width}x{height}; stretches " + ", ".join(f"{s} {n}" for s, n in stretches.items()))
    print_pooled(title, pooled, gates)
    if flat_field:
        print_pooled(f"{title}; CALIBRATED (--flat-field: F from a {WHITE_PLANE_MM:g} mm white plane; trivial cue "
                     f"and peer on the divided frames)", calibrated, calibrated_gates)


# --- The real laryngoscopy frames ------------------------------------------------------------------


def real_points(frames: list, configs: dict) -> tuple[dict, dict]:
    """Each method's raw lumen point per frame, and the navigator's reason per frame for each config."""
    # sRGB laryngoscope video: read with the camera response of sRGB (README, --gamma 2.2).
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(gamma=2.2)))
    results = [estimator(f.image) for f in frames]
    methods: dict[str, list[tuple[float, float]]] = {}
    reasons: dict[str, list[str]] = {}
    for name, config in configs.items():
        points, why = [], []
        for r in results:
            # Each frame alone (the frames are not consecutive): a fresh navigator, no prior.
            command = Navigator(config).update(r, frame=0, timestamp_ns=0)
            points.append((command.lumen_x, command.lumen_y))
            why.append(command.reason)
        methods[f"oralstream raw lumen [{name}]"] = points
        reasons[f"oralstream raw lumen [{name}]"] = why
    methods["trivial darkest 10%"] = [trivial_cue(f.image, r.field_mask) for f, r in zip(frames, results, strict=True)]
    methods["peer Zabulis detector"] = [peer_detector(f.image, r.field_mask) for f, r in zip(frames, results,
                                                                                             strict=True)]
    return methods, reasons


def real_cell(points: list, frames: list, index: list[int]) -> tuple[float, float, int, int, int, int]:
    """Hit rate, median angle, points on a tool; frames, off-centre frames, frames with a tool."""
    hit_rate, angle, n_off = real_scores([points[k] for k in index], [frames[k] for k in index])
    # The point on a labelled tool or the laryngoscope blade (class 5).
    on_tool = sum(on_mask(np.array(points[k]), frames[k].tool) for k in index)
    n_tool = sum(bool(frames[k].tool.any()) for k in index)
    return hit_rate, angle, on_tool, len(index), n_off, n_tool


def real_header(what: str) -> str:
    return (f"hit = raw lumen point inside the airway label (glottis | tube) dilated by {HIT_DILATION:.0%} of the "
            f"width; angle = median ray angle to the label centroid over frames with |p| >= {OFF_CENTRE} (90-deg "
            f"hfov pinhole); {what}")


def real_frames_section(root: Path, configs: dict) -> None:
    """The shared 52-frame subset, split by sequence both ways (tune on 1-2, report on 3-4, and the reverse)."""
    frames = load_vocalfolds(root)
    methods, reasons = real_points(frames, configs)
    print(f"real laryngoscopy, {root.name}: {len(frames)} frames; " + real_header("all of patient 1 is tuning data"))
    for split, (tune, report) in (("A", ((1, 2), (3, 4))), ("B", ((3, 4), (1, 2)))):
        print(f"  split {split}: tuning sequences {tune}, reporting sequences {report}")
        print(f"    {'method':34s} {'tuning hit':>10s} {'angle':>6s} {'on tool':>7s}   {'REPORTING hit':>13s} "
              f"{'angle':>6s} {'on tool':>7s} {'(n, n off-centre, n with a tool)':>32s}")
        for name, points in methods.items():
            cells = [real_cell(points, frames, [k for k, f in enumerate(frames) if f.sequence in seqs])
                     for seqs in (tune, report)]
            (th, ta, tt, _, _, _), (rh, ra, rt, rn, ro, rtn) = cells
            print(f"    {name:34s} {th:10.2f} {ta:6.1f} {tt:7d}   {rh:13.2f} {ra:6.1f} {rt:7d} "
                  f"{f'({rn}, {ro}, {rtn})':>32s}")
    for name, why in reasons.items():
        print(f"  {name}: reasons " + ", ".join(f"{r} {why.count(r)}" for r in sorted(set(why))))


def repo_frames_section(root: Path, patients: tuple[int, ...], configs: dict,
                        sequences: tuple[int, ...] | None = None) -> None:
    """Every kept frame of the given patients (``load_vocalfolds_repo``): per patient, per sequence and pooled.

    ``sequences``: only those sequences' frames (one half of a split by sequence), else all.
    """
    frames = load_vocalfolds_repo(root, patients)
    if sequences is not None:
        frames = [f for f in frames if f.sequence in sequences]
    if not frames:
        print(f"real laryngoscopy, {root}: no frame of patients {patients} kept")
        return
    methods, reasons = real_points(frames, configs)
    print(f"real laryngoscopy, {root} patients {', '.join(map(str, patients))}: {len(frames)} frames with "
          f"{GLOTTIS_PX[0]}..{GLOTTIS_PX[1]} px of glottal space; "
          + real_header("patient 1 is tuning data, any other patient held out"))
    groups = []
    for patient in patients:
        in_patient = [k for k, f in enumerate(frames) if f.patient == patient]
        for sequence in sorted({frames[k].sequence for k in in_patient}):
            groups.append((f"patient {patient} seq {sequence}", [k for k in in_patient
                                                                 if frames[k].sequence == sequence]))
        groups.append((f"patient {patient} pooled", in_patient))
    if len(patients) > 1:
        groups.append(("all pooled", list(range(len(frames)))))
    # The navigator's own verdict: the share of frames it calls valid, and the hit rate among them.
    print(f"    {'frames':22s} {'method':34s} {'hit':>5s} {'angle':>6s} {'on tool':>7s} {'valid':>5s} "
          f"{'hit|valid':>9s} {'(n, n off-centre, n with a tool)':>32s}")
    for group, index in groups:
        if not index:
            continue
        for name, points in methods.items():
            hit_rate, angle, on_tool, n, n_off, n_tool = real_cell(points, frames, index)
            verdict = f"{'-':>5s} {'-':>9s}"
            if name in reasons:
                valid = [k for k in index if reasons[name][k] == "ok"]
                valid_hit = real_cell(points, frames, valid)[0] if valid else math.nan
                verdict = f"{len(valid) / n:5.2f} {valid_hit:9.2f}"
            print(f"    {group:22s} {name:34s} {hit_rate:5.2f} {angle:6.1f} {on_tool:7d} {verdict} "
                  f"{f'({n}, {n_off}, {n_tool})':>32s}")
    for name, why in reasons.items():
        print(f"  {name}: reasons " + ", ".join(f"{r} {why.count(r)}" for r in sorted(set(why))))


def parse_variant(text: str, parser: argparse.ArgumentParser) -> dict:
    """``NAME=VALUE[,NAME=VALUE...]`` as NavConfig keyword arguments (each value typed like its default)."""
    defaults = NavConfig()
    settings = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        name = name.strip()
        if not hasattr(defaults, name) or not value:
            parser.error(f"--variant {text!r}: {item!r} is not NAME=VALUE of a NavConfig setting")
        kind = type(getattr(defaults, name))
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                parser.error(f"--variant {text!r}: {name} takes true or false, got {value!r}")
            settings[name] = value.lower() in ("true", "1")
        else:
            settings[name] = kind(value)
    return settings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames of each rendered clip")
    parser.add_argument("--size", default="320x240", help="WIDTHxHEIGHT of the rendered video")
    parser.add_argument("--cache", type=Path, default=None, help="folder for rendered frames (outside the repo)")
    parser.add_argument("--quick", action="store_true", help="60-frame clips, no legacy clip")
    parser.add_argument("--fresh", action="store_true",
                        help="also run the 'fresh' family: once, for the final claim (README, Navigation)")
    parser.add_argument("--fresh2", action="store_true",
                        help="also run the 'fresh2' family: the held-out claim, run once at the very end")
    parser.add_argument("--fresh3", action="store_true",
                        help="also run the 'fresh3' family (occluders too): the held-out claim after fresh2, run once")
    parser.add_argument("--fresh4", action="store_true",
                        help="also run the 'fresh4' family: the held-out claim for the exposure rules, run once")
    parser.add_argument("--fresh5", action="store_true",
                        help="also run the 'fresh5' family: round 5's held-out rendered claim, run once by the lead")
    parser.add_argument("--fresh6", action="store_true",
                        help="also run the 'fresh6' family: round 6's first held-out rendered claim (seen since)")
    parser.add_argument("--fresh7", action="store_true",
                        help="also run the 'fresh7' family: the held-out claim of round 6's filter work (seen since)")
    parser.add_argument("--fresh8", action="store_true",
                        help="also run the 'fresh8' family: round 7's held-out rendered claim (seen since)")
    parser.add_argument("--fresh9", action="store_true",
                        help="also run the 'fresh9' family: round 8's held-out rendered claim (seen since)")
    parser.add_argument("--fresh10", action="store_true",
                        help="also run the 'fresh10' family: round 9's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh11", action="store_true",
                        help="also run the 'fresh11' family: round 10's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh12", action="store_true",
                        help="also run the 'fresh12' family: round 11's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh13", action="store_true",
                        help="also run the 'fresh13' family: round 12's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh14", action="store_true",
                        help="also run the 'fresh14' family: round 13's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh15", action="store_true",
                        help="also run the 'fresh15' family: round 14's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh16", action="store_true",
                        help="also run the 'fresh16' family: round 15's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh17", action="store_true",
                        help="also run the 'fresh17' family: round 16's held-out rendered claim (run; seen since)")
    parser.add_argument("--fresh18", action="store_true",
                        help="also run the 'fresh18' family: the next held-out rendered claim, run once by the lead")
    parser.add_argument("--no-real", action="store_true", help="skip the real laryngoscopy frames")
    parser.add_argument("--families", nargs="+", choices=[r.name for r in RANGES if r.name not in HELD_OUT],
                        default=None, help="run only these of the default families (and any --freshN asked for)")
    parser.add_argument("--no-legacy", action="store_true", help="skip the legacy clip")
    parser.add_argument("--real-only", action="store_true",
                        help="only the real laryngoscopy frames (the shared subset and --vocalfolds-repo): seconds")
    parser.add_argument("--vocalfolds-repo", type=Path, default=None,
                        help="root of the vocalfolds repository's layout (img/patientP/seqS/*.png, annot/...): "
                             "every frame of --patients, per patient and sequence")
    parser.add_argument("--patients", type=int, nargs="+", default=[1],
                        help="patients of --vocalfolds-repo (default 1; patient 1 is tuning data)")
    parser.add_argument("--sequences", type=int, nargs="+", default=None,
                        help="only these sequences of --vocalfolds-repo (a split's tuning or reporting half)")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=VALUE[,NAME=VALUE...]",
                        help="also run NavConfig with these settings (repeatable), beside the default")
    parser.add_argument("--flat-field", action="store_true",
                        help="also run each rendered clip calibrated (CameraConfig.flat_field, estimated from a 50 mm "
                             "white plane rendered with the clip's camera), beside the uncalibrated run")
    parser.add_argument("--process-noise", type=float, nargs="*", default=[],
                        help="also run these NavConfig.process_noise values (the lag / jitter sweep)")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames = min(args.frames, 60)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    width, height = (int(v) for v in args.size.lower().split("x"))
    configs = {"default": NavConfig()}
    configs.update({f"process_noise {q:g}": NavConfig(process_noise=q) for q in args.process_noise})
    for variant in args.variant:
        configs[variant] = NavConfig(**parse_variant(variant, parser))
    start = time.perf_counter()
    families = [r for r in RANGES if r.name not in HELD_OUT or getattr(args, r.name.replace("-", "_"))]
    if args.families:
        families = [r for r in families if r.name in HELD_OUT or r.name in args.families]
    if args.real_only and args.no_real:
        parser.error("--real-only and --no-real exclude each other: drop one")
    for ranges in [] if args.real_only else families:
        run_family(ranges, args.frames, width, height, args.cache, configs, flat_field=args.flat_field)
    root = data_root()
    if args.no_real:
        pass
    elif root is not None and (root / "vocalfolds_p1").is_dir():
        real_frames_section(root / "vocalfolds_p1", configs)
    else:
        print("real laryngoscopy frames: ../shared/data/vocalfolds_p1 not found, skipped")
    if args.vocalfolds_repo is not None and not args.no_real:
        repo_frames_section(args.vocalfolds_repo, tuple(args.patients), configs,
                            None if args.sequences is None else tuple(args.sequences))
    if not (args.quick or args.real_only or args.no_legacy):
        print("legacy clip (the benchmark's original video and rows):")
        legacy_clip(args)
    print(f"whole run {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
