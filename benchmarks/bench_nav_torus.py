"""Navigation on a second, independent renderer: torus clips (:mod:`benchmarks.torus_render`), held out by model.

Every rendered family of ``bench_nav.py`` comes from :mod:`sfs.render`, the renderer the navigation
was tuned on: a held-out family there is held out by parameters only.  These clips come from a
renderer that shares neither code nor modelling choices with it (an exact torus, Oren-Nayar
and Blinn-Phong reflectance with inter-reflection, a ``cos^m`` beam, auto-exposure, vignetting,
shot noise, sRGB and JPEG; see its docstring).  It was written after the navigation rules of
8922cef were fixed and first run on them (the tuning seeds); two rules were then chosen looking at
those seeds (:data:`SEEDS`), so the held-out figures are the reporting seeds'.

Each clip (a seed of :data:`SEEDS`, the tuning seeds, or :data:`REPORT_SEEDS`, the reporting
ones) draws its scene from :data:`RANGES` and follows a path along the bend: the tip swaying
off the centreline, yawed toward the bend by a share of the lumen's angle, swaying, rolling
(the bend turns in the image) and making two fast swings (20 degrees in 3 frames, held, and
back); then a 10-frame ``lens covered`` stretch and an 8-frame ``over-exposed`` one (gain x6).
The pipeline reads the frames the way a user would set it up for this camera:
``--gamma 2.2`` (the frames are sRGB) and the clip's field of view.

Rows and columns are ``bench_nav.py``'s (:class:`benchmarks.bench_nav.Pooled`): the ray angle to
the true lumen with the lumen in view (median, p90), the excess jitter (change of the command
beyond the true change, deg/frame), the lag (cross-correlation delay, frames, per clip);
oralstream's steered and raw points, the trivial cue (centroid of the darkest tenth) and the
peer (Zabulis / Martin), in the same run; then the gates on the covered and over-exposed stretches.

    .venv/bin/python benchmarks/bench_nav_torus.py --cache /tmp/toruscache
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_nav import (
    WHITE_PLANE_MM,
    divided_frames,
    falloff_error,
    parse_variant,
    pooled_methods,
    print_pooled,
    score_clip,
)
from benchmarks.torus_render import TorusPose, TorusRenderer, TorusScene, intrinsics, lumen_truth
from nav.config import NavConfig
from sfs.calibrate import flat_field_from_image
from sfs.camera import ray_cosine
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator

FPS = 30.0
#: The tuning seeds: run first on the navigation of 8922cef, before any rule was chosen on them; since
#: then the exposure-jump gate (NavConfig.exposure_jump) and the hysteresis's resume were chosen
#: looking at them.
SEEDS = (9001, 9002, 9003, 9004, 9005, 9006)
#: The reporting seeds (same ranges): the held-out claim, run once at the end (``--report``).
REPORT_SEEDS = (9101, 9102, 9103, 9104, 9105, 9106, 9107, 9108)
#: Round 6's reporting seeds (same ranges), drawn by the lead before that round's changes were
#: measured, after 9101-9108 had been seen: run once at the end (``--report2``).
REPORT2_SEEDS = (9201, 9202, 9203, 9204, 9205, 9206, 9207, 9208, 9209, 9210)
#: Drawn after 9201-9210 had been run, before round 6's filter work: its claim (``--report3``).
REPORT3_SEEDS = (9301, 9302, 9303, 9304, 9305, 9306, 9307, 9308, 9309, 9310)
#: Drawn by the lead at the start of round 7 (2026-12-17 03:25 UTC), after 9301-9310 had been run,
#: before any of that round's changes were measured: its claim (``--report4``), run once at the end.
REPORT4_SEEDS = (9401, 9402, 9403, 9404, 9405, 9406, 9407, 9408, 9409, 9410)
#: Drawn by the lead at the start of round 8 (2026-12-17 05:35 UTC), after 9401-9410 had been run,
#: before any of that round's changes were measured: its claim (``--report5``), run once at the end.
REPORT5_SEEDS = (9501, 9502, 9503, 9504, 9505, 9506, 9507, 9508, 9509, 9510)
#: Drawn by the lead at the start of round 9 (2026-12-17 07:55 UTC), after 9501-9510 had been run,
#: before any of that round's changes were measured: its claim (``--report6``), run once at the end.
REPORT6_SEEDS = (9601, 9602, 9603, 9604, 9605, 9606, 9607, 9608, 9609, 9610)
#: Defined by the lead in the tenth round (2026-12-17 10:10 UTC), after round 9's claim on ``--report6``
#: had been run and before any later change was measured: round 10's claim (``--report7``), run once.
REPORT7_SEEDS = (9701, 9702, 9703, 9704, 9705, 9706, 9707, 9708, 9709, 9710)
#: Defined after round 10's claim on ``--report7`` had been run (2026-12-17 10:35 UTC), before any later
#: change was measured: the next claim (``--report8``), run once.
REPORT8_SEEDS = (9801, 9802, 9803, 9804, 9805, 9806, 9807, 9808, 9809, 9810)
#: Defined after round 11's claim on ``--report8`` had been run (2026-12-17 12:55 UTC), before any later
#: change was measured: the next claim (``--report9``), run once.
REPORT9_SEEDS = (9901, 9902, 9903, 9904, 9905, 9906, 9907, 9908, 9909, 9910)
#: Defined after round 12's claim on ``--report9`` had been run (2026-12-17 13:10 UTC), before any later
#: change was measured: the next claim (``--report10``), run once.
REPORT10_SEEDS = (10901, 10902, 10903, 10904, 10905, 10906, 10907, 10908, 10909, 10910)
#: Defined after round 13's claim on ``--report10`` had been run (2026-12-17 16:02 UTC), before any later
#: change was measured: the next claim (``--report11``), run once.
REPORT11_SEEDS = (11001, 11002, 11003, 11004, 11005, 11006, 11007, 11008, 11009, 11010)
#: Defined after round 14's claim on ``--report11`` had been run (2026-12-17 18:07 UTC), before any later
#: change was measured: the next claim (``--report12``), run once.
REPORT12_SEEDS = (11101, 11102, 11103, 11104, 11105, 11106, 11107, 11108, 11109, 11110)
#: Defined after round 15's claim on ``--report12`` had been run (2026-12-17 21:00 UTC), before any later
#: change was measured: the next claim (``--report13``), run once.
REPORT13_SEEDS = (11201, 11202, 11203, 11204, 11205, 11206, 11207, 11208, 11209, 11210)
#: Defined after round 16's claim on ``--report13`` had been run (2026-12-17 23:25 UTC), before any later
#: change was measured: the next claim (``--report14``), run once.
REPORT14_SEEDS = (11301, 11302, 11303, 11304, 11305, 11306, 11307, 11308, 11309, 11310)
#: Covered and over-exposed stretches: (first frame as a share of the clip, frames).
COVERED, OVEREXPOSED = (0.45, 10), (0.8, 8)
OVEREXPOSED_GAIN = 6.0


@dataclass(frozen=True)
class Ranges:
    """Uniform ranges of the scene parameters."""

    bend_radius_mm: tuple[float, float] = (14.0, 60.0)
    tube_radius_mm: tuple[float, float] = (6.0, 11.0)
    hfov_deg: tuple[float, float] = (75.0, 105.0)
    field_stop: tuple[float, float] = (0.9, 1.0)
    light_offset_mm: tuple[float, float] = (0.5, 3.0)
    beam_power: tuple[float, float] = (0.5, 4.0)
    roughness: tuple[float, float] = (0.0, 0.5)
    interreflection: tuple[float, float] = (0.03, 0.15)
    specular: tuple[float, float] = (0.2, 1.0)
    shininess: tuple[float, float] = (15.0, 80.0)
    wet_fraction: tuple[float, float] = (0.1, 0.5)
    albedo_contrast: tuple[float, float] = (0.1, 0.35)
    vessel_density: tuple[float, float] = (0.5, 1.5)
    jpeg_quality: tuple[float, float] = (70.0, 95.0)
    full_well: tuple[float, float] = (1500.0, 6000.0)
    read_noise: tuple[float, float] = (1.0, 5.0)


RANGES = Ranges()


def sample_scene(seed: int) -> TorusScene:
    rng = np.random.default_rng(seed)

    def draw(name: str) -> float:
        low, high = getattr(RANGES, name)
        return float(rng.uniform(low, high))

    tube = draw("tube_radius_mm")
    bend = max(draw("bend_radius_mm"), 1.6 * tube)
    offset, angle = draw("light_offset_mm"), rng.uniform(0.0, 2.0 * math.pi)
    return TorusScene(bend_radius_mm=bend, tube_radius_mm=tube, hfov_deg=draw("hfov_deg"),
                      field_stop=draw("field_stop"),
                      light_offset_mm=(offset * math.cos(angle), offset * math.sin(angle)),
                      beam_power=draw("beam_power"), roughness=draw("roughness"),
                      interreflection=draw("interreflection"), specular=draw("specular"),
                      shininess=draw("shininess"), wet_fraction=draw("wet_fraction"),
                      albedo_contrast=draw("albedo_contrast"), vessel_density=draw("vessel_density"),
                      tint=(float(rng.uniform(0.3, 0.5)), float(rng.uniform(0.4, 0.6)), 1.0),
                      jpeg_quality=round(draw("jpeg_quality")), full_well=draw("full_well"),
                      read_noise=draw("read_noise"), seed=seed)


def _swing(t: np.ndarray, start: float, frames: int, n: int, size_deg: float) -> np.ndarray:
    """A fast swing: ``size_deg`` in 3 frames from frame ``start * n``, held ``frames``, back in 3."""
    k = t * (n - 1)
    k0 = start * (n - 1)
    rise = np.clip((k - k0) / 3.0, 0.0, 1.0)
    fall = np.clip((k - (k0 + 3.0 + frames)) / 3.0, 0.0, 1.0)
    return size_deg * (rise - fall)


def clip_poses(scene: TorusScene, n: int, seed: int) -> list[TorusPose]:
    rng = np.random.default_rng(seed + 1)
    ahead = lumen_truth(scene, TorusPose())
    lumen_angle = math.degrees(math.atan2(ahead[0], ahead[2]))
    bias = float(rng.uniform(0.4, 0.8)) * lumen_angle
    t = np.linspace(0.0, 1.0, n)
    r = scene.tube_radius_mm
    phases = rng.uniform(0.0, 2.0 * math.pi, 4)
    offset_x = 0.35 * r * np.sin(2 * np.pi * 0.8 * t + phases[0])
    offset_y = 0.35 * r * np.sin(2 * np.pi * 0.6 * t + phases[1])
    sign = rng.choice([-1.0, 1.0], 2)
    yaw = bias + 12.0 * np.sin(2 * np.pi * 1.1 * t + phases[2]) + _swing(t, 0.2, 12, n, 20.0 * sign[0])
    pitch = 10.0 * np.sin(2 * np.pi * 0.9 * t + phases[3]) + _swing(t, 0.62, 12, n, 20.0 * sign[1])
    roll0, turn = rng.uniform(0.0, 360.0), rng.uniform(60.0, 180.0) * rng.choice([-1.0, 1.0])
    roll = roll0 + turn * t
    return [TorusPose(offset_mm=(float(offset_x[k]), float(offset_y[k])), yaw_deg=float(yaw[k]),
                      pitch_deg=float(pitch[k]), roll_deg=float(roll[k])) for k in range(n)]


def stretch_of(k: int, n: int) -> str:
    for name, (start, frames) in (("lens covered", COVERED), ("over-exposed", OVEREXPOSED)):
        first = round(start * n)
        if first <= k < first + frames:
            return name
    return "normal"


def render_clip(seed: int, n: int, width: int, height: int, cache: Path | None) -> tuple[TorusScene, list]:
    scene = sample_scene(seed)
    path = None if cache is None else cache / f"torus_{seed}_{n}_{width}x{height}.pkl"
    if path is not None and path.exists():
        with open(path, "rb") as handle:
            return scene, pickle.load(handle)
    renderer = TorusRenderer(scene, width, height)
    frames = []
    for k, pose in enumerate(clip_poses(scene, n, seed)):
        stretch = stretch_of(k, n)
        frames.append(renderer.frame(pose, stretch, OVEREXPOSED_GAIN if stretch == "over-exposed" else 1.0))
    if path is not None:
        partial = path.with_suffix(".partial")
        with open(partial, "wb") as handle:
            pickle.dump(frames, handle)
        partial.rename(path)
    return scene, frames


def run_family(family: str, seeds: tuple[int, ...], n_frames: int, size: tuple[int, int], cache: Path | None,
               configs: dict | None = None, *, flat_field: bool = False) -> None:
    """Every clip of ``seeds`` through the SFS and the navigator; figures pooled over the clips.

    With ``flat_field`` the clips also run calibrated in the same run (``bench_nav.run_family``'s
    ``flat_field``): a 50 mm white plane through each clip's own camera
    (:meth:`benchmarks.torus_render.TorusRenderer.white_plane`, a renderer of its own so the clip's noise is
    untouched), the falloff estimated from it with the light assumed at the lens and the pipeline's gamma
    2.2; the true ``cos^(m+4)`` is only printed against.
    """
    configs = {"default": NavConfig()} if configs is None else configs
    width, height = size
    pooled, gates = pooled_methods(configs)
    calibrated, calibrated_gates = pooled_methods(configs)
    stretches: dict[str, int] = {}
    for seed in seeds:
        scene, frames = render_clip(seed, n_frames, width, height, cache)
        frames = [replace(f, lumen_dir=np.asarray(f.lumen_dir)) for f in frames]
        for f in frames:
            stretches[f.stretch] = stretches.get(f.stretch, 0) + 1
        camera = CameraConfig(hfov_deg=scene.hfov_deg, gamma=2.2)
        estimator = DepthEstimator(SFSConfig(camera=camera))
        score_clip(frames, [estimator(f.image) for f in frames], camera, intrinsics(width, height, scene.hfov_deg),
                   size, configs, pooled, gates)
        if flat_field:
            white = TorusRenderer(scene, width, height).white_plane(WHITE_PLANE_MM)
            flat = flat_field_from_image(white, camera, distance_mm=WHITE_PLANE_MM)
            cal_camera = replace(camera, flat_field=flat)
            cal_estimator = DepthEstimator(SFSConfig(camera=cal_camera))
            score_clip(divided_frames(frames, flat, camera), [cal_estimator(f.image) for f in frames], cal_camera,
                       intrinsics(width, height, scene.hfov_deg), size, configs, calibrated, calibrated_gates)
            fx, fy, cx, cy = intrinsics(width, height, scene.hfov_deg)
            true = ray_cosine((height, width), fx=fx, fy=fy, cx=cx, cy=cy).astype(np.float64) ** (scene.beam_power + 4)
            median, worst = falloff_error(flat, true, camera, frames[0].field_mask)
            print(f"  clip {seed}: calibrated: offset {math.hypot(*scene.light_offset_mm):.1f} mm, true F at the "
                  f"field's edge {float(true[frames[0].field_mask].min()):.2f}; |F_est / F - 1| median {median:.3f}, "
                  f"worst {worst:.3f}", flush=True)
        print(f"  clip {seed}: bend R {scene.bend_radius_mm:.1f} mm, tube r {scene.tube_radius_mm:.1f} mm, hfov "
              f"{scene.hfov_deg:.0f} deg, beam cos^{scene.beam_power:.1f}, roughness {scene.roughness:.2f}, "
              f"inter-reflection {scene.interreflection:.2f}, JPEG q{scene.jpeg_quality}", flush=True)
    title = (f"torus renderer (held out by model), {family} seeds: clips {', '.join(map(str, seeds))}, "
             f"{n_frames} frames each {width}x{height}; stretches "
             + ", ".join(f"{s} {n}" for s, n in stretches.items()))
    print_pooled(title, pooled, gates)
    if flat_field:
        print_pooled(f"{title}; CALIBRATED (--flat-field: F from a {WHITE_PLANE_MM:g} mm white plane; trivial cue "
                     f"and peer on the divided frames)", calibrated, calibrated_gates)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="frames of each clip")
    parser.add_argument("--size", default="320x240", help="WIDTHxHEIGHT")
    parser.add_argument("--cache", type=Path, default=None, help="folder for rendered clips (outside the repo)")
    parser.add_argument("--report", action="store_true",
                        help="also the reporting seeds 9101-9108 (round 5's held-out claim; seen since)")
    parser.add_argument("--report2", action="store_true",
                        help="also round 6's first reporting seeds 9201-9210 (its first held-out claim; seen since)")
    parser.add_argument("--report3", action="store_true",
                        help="also the seeds 9301-9310: the claim of round 6's filter work (seen since)")
    parser.add_argument("--report4", action="store_true",
                        help="also the seeds 9401-9410: round 7's held-out claim (seen since)")
    parser.add_argument("--report5", action="store_true",
                        help="also the seeds 9501-9510: round 8's held-out claim (seen since)")
    parser.add_argument("--report6", action="store_true",
                        help="also the seeds 9601-9610: round 9's held-out claim (run once; seen since)")
    parser.add_argument("--report7", action="store_true",
                        help="also the seeds 9701-9710: round 10's held-out claim (run once; seen since)")
    parser.add_argument("--report8", action="store_true",
                        help="also the seeds 9801-9810: round 11's held-out claim (run once; seen since)")
    parser.add_argument("--report9", action="store_true",
                        help="also the seeds 9901-9910: round 12's held-out claim (run once; seen since)")
    parser.add_argument("--report10", action="store_true",
                        help="also the seeds 10901-10910: round 13's held-out claim (run once; seen since)")
    parser.add_argument("--report11", action="store_true",
                        help="also the seeds 11001-11010: round 14's held-out claim (run once; seen since)")
    parser.add_argument("--report12", action="store_true",
                        help="also the seeds 11101-11110: round 15's held-out claim (run once; seen since)")
    parser.add_argument("--report13", action="store_true",
                        help="also the seeds 11201-11210: round 16's held-out claim (run once; seen since)")
    parser.add_argument("--report14", action="store_true",
                        help="also the seeds 11301-11310: the next held-out claim, run once at the end")
    parser.add_argument("--no-tuning", action="store_true", help="skip the tuning seeds")
    parser.add_argument("--flat-field", action="store_true",
                        help="also run each clip calibrated (CameraConfig.flat_field, estimated from a 50 mm white "
                             "plane through the clip's camera), beside the uncalibrated run")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=VALUE[,NAME=VALUE...]",
                        help="also a NavConfig with these settings beside the default (repeatable)")
    args = parser.parse_args(argv)
    configs = {"default": NavConfig()}
    for variant in args.variant:
        configs[variant] = NavConfig(**parse_variant(variant, parser))
    width, height = (int(v) for v in args.size.lower().split("x"))
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    families = [] if args.no_tuning else [("tuning", SEEDS)]
    families += [("reporting", REPORT_SEEDS)] if args.report else []
    families += [("reporting 2", REPORT2_SEEDS)] if args.report2 else []
    families += [("reporting 3", REPORT3_SEEDS)] if args.report3 else []
    families += [("reporting 4", REPORT4_SEEDS)] if args.report4 else []
    families += [("reporting 5", REPORT5_SEEDS)] if args.report5 else []
    families += [("reporting 6", REPORT6_SEEDS)] if args.report6 else []
    families += [("reporting 7", REPORT7_SEEDS)] if args.report7 else []
    families += [("reporting 8", REPORT8_SEEDS)] if args.report8 else []
    families += [("reporting 9", REPORT9_SEEDS)] if args.report9 else []
    families += [("reporting 10", REPORT10_SEEDS)] if args.report10 else []
    families += [("reporting 11", REPORT11_SEEDS)] if args.report11 else []
    families += [("reporting 12", REPORT12_SEEDS)] if args.report12 else []
    families += [("reporting 13", REPORT13_SEEDS)] if args.report13 else []
    families += [("reporting 14", REPORT14_SEEDS)] if args.report14 else []
    for name, seeds in families:
        run_family(name, seeds, args.frames, (width, height), args.cache, configs, flat_field=args.flat_field)
    print(f"whole run {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
