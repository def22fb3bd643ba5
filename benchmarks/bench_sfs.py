"""Accuracy and speed of the SFS models, side by side in one run (not a test).

For the paper model with each integrator, the inverse-sqrt cue and the near-light model
(sfs.nearlight, for reference), prints Pearson r
after the best scale-and-offset fit and the RMSE of that fit as a fraction of the ground
truth's depth range, on

(a) analytic scenes (orthographic sphere, random convex caps, a smooth random surface)
    and rendered oral-elbow frames (sfs.render), when present;
(b) /work/shared/data/simcol3d_sample (10 synthetic colonoscopy frames, z-depth in cm,
    f = 227.6 px, centre 237.5 px, gamma 2.2);
(c) Mozart (paper model on I.mat vs the height map) and the integrators alone on the
    vase's ground-truth gradients (whole image and the survey's non-wrapping crop);

then the median and interquartile range of the wall time per 480x640 frame (>= 20
repeats after a warm-up) for each model, at full size and at work_size 320x240.

Run:  cd /work/main && /work/venv/bin/python benchmarks/bench_sfs.py [--repeats 30] [--json out.json]
The data root is ``../shared/data`` next to the repository, or ``$ORALSTREAM_DATA``
(see benchmarks/common.py).  Wall time on a shared machine is noisy, so the CPU time of
the process (all threads) is printed next to it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import data_root, pearson_affine, rmse_fraction, timing_stats
from sfs.config import CameraConfig, PreprocessConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.integrate import frankot_chellappa, poisson_dct

VARIANTS = [("paper/dct", "paper", "dct"), ("paper/dft", "paper", "dft"), ("inverse-sqrt", "inverse-sqrt", "dct"),
            ("near-light", "near-light", "dct")]


def fit_scores(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Pearson r and RMSE / range of truth after the best scale-and-offset fit."""
    return pearson_affine(estimate, truth, mask), rmse_fraction(estimate, truth, mask)


def row(name: str, scores: list[tuple[float, float]]) -> str:
    r = np.array([s[0] for s in scores])
    e = np.array([s[1] for s in scores])
    return f"  {name:<30s} r = {r.mean():6.3f} (min {r.min():6.3f})   RMSE/range = {e.mean():6.3f}   n = {len(r)}"


def analytic_scenes() -> list[str]:
    from tests.sfs.scenes import smooth_surface, sphere, to_uint8
    from tests.sfs.test_paper import _convex_cap

    lines = ["(a) analytic orthographic scenes, light [0,0,1], 8-bit"]
    no_stop = PreprocessConfig(field_stop=False)
    scenes = {"sphere": [sphere()], "convex caps (4 seeds)": [_convex_cap(s) for s in range(4)],
              "smooth random surface (3)": [smooth_surface(seed=s) for s in range(3)]}
    for scene_name, scenes_of_kind in scenes.items():
        # near-light models a perspective camera with the light at the lens: not these scenes.
        for label, model, integrator in VARIANTS[:3]:
            estimator = DepthEstimator(SFSConfig(model=model, integrator=integrator, preprocess=no_stop,
                                                 camera=CameraConfig(hfov_deg=1.0)))
            scores = []
            for scene in scenes_of_kind:
                result = estimator(to_uint8(scene.brightness))
                scores.append(fit_scores(result.depth, scene.depth, result.valid_mask & scene.mask))
            lines.append(row(f"{scene_name}: {label}", scores))
    return lines


def rendered_scenes() -> list[str]:
    try:
        from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
    except ImportError:
        return ["(a') rendered elbow: sfs.render not available"]
    camera = EndoscopeCamera(width=320, height=240)
    frames = [render_elbow(ElbowScene(), camera, TipPose(s_mm=s), seed=1) for s in (5.0, 20.0, 40.0)]
    lines = ["(a') rendered oral elbow (sfs.render), 320x240, poses s = 5, 20, 40 mm, z-depth in mm"]
    for label, model, integrator in VARIANTS:
        estimator = DepthEstimator(SFSConfig(model=model, integrator=integrator,
                                             camera=CameraConfig(intrinsics=camera.intrinsics)))
        scores = []
        for frame in frames:
            result = estimator(frame.image)
            scores.append(fit_scores(result.depth, frame.depth, result.valid_mask & np.isfinite(frame.depth)))
        lines.append(row(label, scores))
    return lines


def simcol(root: Path | None) -> list[str]:
    folder = None if root is None else root / "simcol3d_sample"
    if folder is None or not folder.is_dir():
        return ["(b) SimCol3D sample absent"]
    pairs = sorted(zip(sorted(folder.glob("FrameBuffer_*.png")), sorted(folder.glob("Depth_*.png")), strict=True))
    frames = [(cv2.imread(str(f), cv2.IMREAD_UNCHANGED),
               cv2.imread(str(d), cv2.IMREAD_UNCHANGED).astype(np.float64) / 255.0 / 256.0 * 20.0)
              for f, d in pairs]
    lines = [f"(b) SimCol3D sample, {len(frames)} frames 475x475, z-depth cm, f 227.6, c 237.5"]
    for gamma in (1.0, 2.2):
        camera = CameraConfig(intrinsics=(227.6, 227.6, 237.5, 237.5), gamma=gamma)
        for label, model, integrator in VARIANTS:
            estimator = DepthEstimator(SFSConfig(model=model, integrator=integrator, camera=camera))
            scores = []
            for image, depth_cm in frames:
                result = estimator(image)
                scores.append(fit_scores(result.depth, depth_cm, result.valid_mask))
            lines.append(row(f"gamma {gamma}: {label}", scores))
    return lines


def mozart_and_vase(root: Path | None) -> list[str]:
    import scipy.io

    if root is None:
        return ["(c) Mozart / vase absent"]
    lines = []
    mozart = root / "mozart"
    if mozart.is_dir():
        height = scipy.io.loadmat(mozart / "mozart.mat")["mozart"]
        image = scipy.io.loadmat(mozart / "I.mat")["I"].astype(np.float32)
        mask = height > 0
        lines.append("(c) Mozart 256x256, paper model on I.mat (float, light [0,0,1]) vs the height map, on the face")
        for label, model, integrator in VARIANTS[:2]:
            estimator = DepthEstimator(SFSConfig(model=model, integrator=integrator,
                                                 preprocess=PreprocessConfig(field_stop=False)))
            result = estimator(image)
            lines.append(row(label, [fit_scores(result.depth, -height, result.valid_mask & mask)]))
    vase = root / "queau_vase"
    if vase.is_dir():
        data = scipy.io.loadmat(vase / "vase.mat")
        lines.append("(c') integrators alone on the vase's ground-truth gradients (p = d/drow, q = d/dcol), RMSE/range")
        for crop_name, rows, cols in (("whole 320x320", slice(None), slice(None)),
                                      ("survey crop (83:310, 90:180), non-wrapping", slice(82, 310), slice(89, 180))):
            u = data["u"][rows, cols]
            gx = np.ascontiguousarray(data["q"][rows, cols])
            gy = np.ascontiguousarray(data["p"][rows, cols])
            for name, integrate in (("dct", poisson_dct), ("dft", frankot_chellappa)):
                z = integrate(gx, gy)
                r, e = fit_scores(z, u, np.ones(u.shape, bool))
                lines.append(f"  {crop_name:<44s} {name}: r = {r:6.4f}  RMSE/range = {e:6.4f}")
    return lines or ["(c) Mozart / vase absent"]


def timing(root: Path | None, repeats: int) -> tuple[list[str], dict[str, dict[str, float]]]:
    frame_path = None if root is None else root / "simcol3d_sample" / "FrameBuffer_0000.png"
    if frame_path is not None and frame_path.exists():
        image = cv2.resize(cv2.imread(str(frame_path), cv2.IMREAD_COLOR), (640, 480), interpolation=cv2.INTER_AREA)
        source = "SimCol frame 0 resized to 640x480 BGR uint8"
    else:
        y, x = np.mgrid[:480, :640]
        image = np.dstack([np.clip(255 - np.hypot(x - 320, y - 240), 0, 255).astype(np.uint8)] * 3)
        source = "synthetic 640x480 BGR uint8"
    lines = [f"(d) time per 480x640 frame ({source}), {repeats} repeats after 3 warm-ups:",
             "    wall median [IQR] ms | process CPU median ms (all threads)"]
    figures: dict[str, dict[str, float]] = {}
    for work_size in ("full", (320, 240)):
        for label, model, integrator in VARIANTS:
            estimator = DepthEstimator(SFSConfig(model=model, integrator=integrator, work_size=work_size,
                                                 camera=CameraConfig(gamma=2.2)))
            for _ in range(3):
                estimator(image)
            wall, cpu = [], []
            for _ in range(repeats):
                start_wall, start_cpu = time.perf_counter_ns(), time.process_time_ns()
                estimator(image)
                wall.append(time.perf_counter_ns() - start_wall)
                cpu.append(time.process_time_ns() - start_cpu)
            stats = timing_stats(wall)
            q1, q3 = np.percentile(np.asarray(wall) / 1e6, [25, 75])
            cpu_ms = float(np.median(cpu) / 1e6)
            key = f"{label} @ {'640x480' if work_size == 'full' else '320x240'}"
            figures[key] = {"median_ms": stats.median_ms, "iqr_ms": stats.iqr_ms, "cpu_median_ms": cpu_ms}
            lines.append(f"  {key:<26s} {stats.median_ms:6.1f} [{q1:5.1f} .. {q3:5.1f}] | {cpu_ms:6.1f}")
    return lines, figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed repeats per variant (>= 20)")
    parser.add_argument("--json", default=None, help="also write the timing figures and metadata as JSON")
    args = parser.parse_args(argv)
    root = data_root()
    print(f"oralstream bench_sfs  python {platform.python_version()}  numpy {np.__version__}  "
          f"opencv {cv2.__version__}  cpus {os.cpu_count()}  load {os.getloadavg()[0]:.1f}  data {root}")
    for line in analytic_scenes() + rendered_scenes() + simcol(root) + mozart_and_vase(root):
        print(line)
    timing_lines, figures = timing(root, max(args.repeats, 20))
    for line in timing_lines:
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps({"timing": figures, "python": platform.python_version(),
                                               "numpy": np.__version__, "opencv": cv2.__version__,
                                               "cpus": os.cpu_count()}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
