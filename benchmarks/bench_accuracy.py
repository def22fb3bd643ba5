"""Depth accuracy of every registered SFS model, one table: rows = models, columns = data sets.

Each model gets the same preprocessed frame (:func:`sfs.preprocess.preprocess`) and is scored on
its raw (unnormalized) output, so the [0, 1] normalization's clipping does not enter the score.

Data sets (columns):

* ``elbow/*`` -- oral-elbow renders (:mod:`sfs.render`, 320x240, 4 tip poses each along a swaying
  path, sensor noise 0.5 grey levels): the default scene, a round and a flat section, a tighter
  bend, under- and over-exposure, an isotropic light and a narrow 35-degree beam, a gamma-2.2
  encoded frame (linearized by the preprocessing), and a textured scene with saliva highlights.
  Truth: the renderer's z-depth.
* ``simcol`` / ``simcol-g2.2`` -- the 10 SimCol3D frames (dense z-depth), read as linear and as
  gamma-2.2 encoded.
* ``mozart`` -- the SFS survey's Mozart (orthographic, light [0, 0, 1]: the paper model's own
  setting); truth is the height turned into distance.
* ``sinus`` -- the 6 real sinus frames, Spearman rank correlation at the SfM points visible in
  each frame (structure.ply projected with motion.yaml and the intrinsics), mean over frames.

Rows: every registered model, then variants of the near-light model (``near-light/...``), each
called on the same preprocessed frames:

* ``near-light/falloff`` -- ``iterations=0``: the falloff cue ``g`` of eq. (3) alone;
* ``near-light/falloff-beam40`` -- the same with a 40-degree Gaussian beam divided out (a value
  chosen earlier on the sinus frames, so its sinus column is not held out);

The registered ``near-light-exact`` row is :func:`sfs.nearlight_solver.depth_near_light_converged`,
the robust continued Gauss-Newton of eq. (4) (its ``smoothness`` and ``robust_scale`` were chosen
on 3-pose renders of these same elbow scenes).

Metrics: Pearson r after the best scale + offset fit (mean over frames), RMSE of that fit as a
fraction of the truth's range (in brackets), Spearman for ``sinus``; SimCol also as frames 0-4 /
5-9 (``simcol[0-4|5-9]``, linear read); and the median ms per frame of preprocessing + model on a
480x640 render.

Run: ``python benchmarks/bench_accuracy.py [--poses N] [--skip-data]``.  Takes about a minute.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import scipy.io

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import data_root, format_table, pearson_affine, rmse_fraction, spearman, time_call
from sfs.config import CameraConfig, PreprocessConfig, SFSConfig
from sfs.cues import ray_cosine
from sfs.depth import MODELS, ModelContext, ModelFunction
from sfs.nearlight import depth_near_light
from sfs.preprocess import Preprocessed, preprocess
from sfs.render import ElbowScene, EndoscopeCamera, elbow_path, render_elbow


@dataclass(frozen=True)
class Sample:
    """One frame to score: the image as a camera gives it, its camera, and the truth."""

    image: np.ndarray
    camera: CameraConfig
    truth: np.ndarray | None = None  # dense depth, larger = farther, NaN where unknown
    points_xy: np.ndarray | None = None  # (N, 2) pixel positions of sparse truth
    points_depth: np.ndarray | None = None  # (N,) their z-depth
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)


def _near_light_variant(solver: Callable[..., np.ndarray], **options: object) -> ModelFunction:
    """A model function calling ``solver`` with ``options`` the way the registry calls the near-light model."""
    def model(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
        return solver(pre.brightness, pre.valid_mask, fx=context.fx, fy=context.fy, cx=context.cx, cy=context.cy,
                      min_brightness=max(config.preprocess.dark_threshold, 1e-3), **options)
    return model


#: Near-light variants compared with the registered models (see the module docstring).
VARIANTS: dict[str, ModelFunction] = {
    "near-light/falloff": _near_light_variant(depth_near_light, iterations=0),
    "near-light/falloff-beam40": _near_light_variant(depth_near_light, iterations=0, beam_sigma_deg=40.0),
}


def run_model(model: ModelFunction, sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """Raw depth of ``sample`` by ``model`` and the mask of pixels it estimated."""
    config = SFSConfig(camera=sample.camera, preprocess=sample.preprocess)
    pre = preprocess(sample.image, config.preprocess, config.camera)
    height, width = pre.brightness.shape
    fx, fy, cx, cy = config.camera.pinhole(height, width)
    context = ModelContext(fx, fy, cx, cy, ray_cosine=ray_cosine((height, width), fx=fx, fy=fy, cx=cx, cy=cy))
    return model(pre, config, context), pre.valid_mask


def score(model: ModelFunction, samples: list[Sample]) -> str:
    """Mean Pearson r (and RMSE fraction) over dense samples, or mean Spearman over sparse ones."""
    pearsons, rmses, ranks = [], [], []
    for sample in samples:
        depth, valid = run_model(model, sample)
        if sample.truth is not None:
            pearsons.append(pearson_affine(depth, sample.truth, valid))
            rmses.append(rmse_fraction(depth, sample.truth, valid))
        else:
            cols, rows = np.round(sample.points_xy).astype(int).T
            inside = valid[rows, cols]
            ranks.append(spearman(depth[rows[inside], cols[inside]], sample.points_depth[inside]))
    if pearsons:
        return f"{np.mean(pearsons):.3f} ({np.mean(rmses):.3f})"
    return f"{np.mean(ranks):.3f}"


def elbow_sets(n_poses: int) -> Iterator[tuple[str, list[Sample]]]:
    """Rendered oral-elbow data sets: (column name, samples)."""
    base_scene = ElbowScene()
    base_camera = EndoscopeCamera(width=320, height=240)
    variants: list[tuple[str, ElbowScene, EndoscopeCamera, dict]] = [
        ("default", base_scene, base_camera, {}),
        ("round", replace(base_scene, semi_axes_mm=(9.0, 9.0)), base_camera, {}),
        ("flat", replace(base_scene, semi_axes_mm=(13.0, 6.5)), base_camera, {}),
        ("tight-bend", replace(base_scene, bend_radius_mm=18.0, bend_angle_deg=120.0), base_camera, {}),
        ("dim", base_scene, replace(base_camera, light_power=120.0), {}),
        ("bright", base_scene, replace(base_camera, light_power=700.0), {}),
        ("isotropic", base_scene, replace(base_camera, beam_sigma_deg=None), {}),
        ("beam35", base_scene, replace(base_camera, beam_sigma_deg=35.0), {}),
        ("gamma2.2", base_scene, replace(base_camera, gamma=2.2), {}),
        ("texture+spots", replace(base_scene, albedo_variation=0.2), base_camera, {"highlights": 6}),
    ]
    for label, scene, camera, extras in variants:
        poses = elbow_path(scene, n_poses, start_mm=5.0, end_mm=min(70.0, scene.length_mm - 5.0), sway_mm=2.0,
                           swing_deg=8.0, seed=11)
        samples = []
        for k, pose in enumerate(poses):
            rendering = render_elbow(scene, camera, pose, seed=k, **extras)
            camera_config = CameraConfig(intrinsics=rendering.intrinsics, gamma=camera.gamma)
            samples.append(Sample(rendering.image, camera_config, truth=rendering.depth))
        yield f"elbow/{label}", samples


def simcol_sets(root: Path) -> Iterator[tuple[str, list[Sample]]]:
    """SimCol3D: 10 frames, depth_cm = png / 255 / 256 * 20, f = 227.6 px, centre 237.5 px (SOURCE.txt)."""
    folder = root / "simcol3d_sample"
    frames = sorted(folder.glob("FrameBuffer_*.png"))
    for gamma, label in ((1.0, "simcol"), (2.2, "simcol-g2.2")):
        camera = CameraConfig(intrinsics=(227.6, 227.6, 237.5, 237.5), gamma=gamma)
        samples = []
        for frame in frames:
            image = cv2.imread(str(frame), cv2.IMREAD_COLOR)
            depth_png = cv2.imread(str(folder / frame.name.replace("FrameBuffer", "Depth")), cv2.IMREAD_UNCHANGED)
            depth = depth_png.astype(np.float64) / 255.0 / 256.0 * 20.0
            samples.append(Sample(image, camera, truth=np.where(depth > 0, depth, np.nan)))
        yield label, samples
        if gamma == 1.0:
            yield f"{label}[0-4]", samples[:5]
            yield f"{label}[5-9]", samples[5:]


def mozart_set(root: Path) -> Iterator[tuple[str, list[Sample]]]:
    """Mozart: I.mat under light [0, 0, 1]; distance = max height - height on the object (SOURCE.txt)."""
    height = scipy.io.loadmat(root / "mozart" / "mozart.mat")["mozart"]
    brightness = scipy.io.loadmat(root / "mozart" / "I.mat")["I"]
    image = np.round(255.0 * np.clip(brightness, 0.0, 1.0)).astype(np.uint8)
    truth = np.where(height > 0, height.max() - height, np.nan)
    # Orthographic: a very long focal length makes every ray parallel to the axis.
    camera = CameraConfig(intrinsics=(1e6, 1e6, 127.5, 127.5))
    yield "mozart", [Sample(image, camera, truth=truth, preprocess=PreprocessConfig(field_stop=False))]


def _sinus_poses(path: Path) -> list[np.ndarray]:
    """World-to-camera 4x4 transforms, in the order of visible_view_indexes (motion.yaml, no yaml needed).

    motion.yaml holds each camera's pose in the world (camera-to-world); its inverse is the one
    that puts every SfM point seen by a view inside that view's undistorted mask (all of them,
    against 95-99 % for the pose as stored) and gives the inverse-sqrt baseline the Spearman
    0.72 quoted in the issue.
    """
    text = path.read_text()
    poses = []
    for block in re.split(r"poses\[\d+\]:", text)[1:]:
        # "position: x y z" then "orientation: x y z w", in that order.
        numbers = [float(v) for v in re.findall(r":\s*(-?[\d.eE+-]+)", block)]
        position, (qx, qy, qz, qw) = numbers[:3], numbers[3:7]
        rotation = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ])
        camera_to_world = np.eye(4)
        camera_to_world[:3, :3], camera_to_world[:3, 3] = rotation, position
        poses.append(np.linalg.inv(camera_to_world))
    return poses


def sinus_set(root: Path, *, work_width: int = 480) -> Iterator[tuple[str, list[Sample]]]:
    """Real sinus frames, downsampled to ``work_width``, with the SfM points each frame sees."""
    folder = root / "sinus_sfm_liu"
    lines = (folder / "structure.ply").read_text().splitlines()
    n_points = int(next(line for line in lines if line.startswith("element vertex")).split()[-1])
    start = lines.index("end_header") + 1
    points = np.array([[float(v) for v in line.split()[:3]] for line in lines[start:start + n_points]])
    views_per_point: list[set[int]] = [set()]
    for line in (folder / "view_indexes_per_point").read_text().split():
        if int(line) == -1:
            views_per_point.append(set())
        else:
            views_per_point[-1].add(int(line))
    views_per_point = [views for views in views_per_point if views][:n_points]
    visible = [int(v) for v in (folder / "visible_view_indexes").read_text().split()]
    poses = _sinus_poses(folder / "motion.yaml")
    f, _, cx, cy = (float(v) for v in (folder / "camera_intrinsics_per_view").read_text().split()[:4])
    mask = cv2.imread(str(folder / "undistorted_mask.bmp"), cv2.IMREAD_GRAYSCALE) > 0
    samples = []
    for frame in sorted(folder.glob("*.jpg")):
        view = int(frame.stem)
        image = cv2.imread(str(frame), cv2.IMREAD_COLOR)
        image[~mask] = 0
        scale = work_width / image.shape[1]
        size = (work_width, round(image.shape[0] * scale))
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        seen = np.array([view in views for views in views_per_point])
        transform = poses[visible.index(view)]
        cam = points[seen] @ transform[:3, :3].T + transform[:3, 3]
        xy = np.stack([f * cam[:, 0] / cam[:, 2] + cx, f * cam[:, 1] / cam[:, 2] + cy], axis=1)
        inside = (cam[:, 2] > 0) & (xy[:, 0] >= 0) & (xy[:, 0] < image.shape[1] - 1) & (xy[:, 1] >= 0) & (
            xy[:, 1] < image.shape[0] - 1)
        # Pixel centres: a resize by s maps coordinate c to (c + 0.5) * s - 0.5.
        camera = CameraConfig(intrinsics=(f * scale, f * scale, (cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5),
                              gamma=2.2)
        samples.append(Sample(small, camera, points_xy=(xy[inside] + 0.5) * scale - 0.5,
                              points_depth=cam[inside, 2]))
    yield "sinus", samples


def timing_ms(model: ModelFunction) -> str:
    """Median ms of preprocessing + ``model`` on one 480x640 render."""
    rendering = render_elbow(ElbowScene(), EndoscopeCamera(), elbow_path(ElbowScene(), 1, start_mm=20.0,
                                                                         end_mm=20.0)[0])
    sample = Sample(rendering.image, CameraConfig(intrinsics=rendering.intrinsics))
    call: Callable[[], object] = lambda: run_model(model, sample)  # noqa: E731
    return f"{time_call(call, repeats=7, warmup=1).median_ms:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=4, help="tip poses per rendered scene")
    parser.add_argument("--skip-data", action="store_true", help="only the rendered scenes")
    args = parser.parse_args()
    sets = list(elbow_sets(args.poses))
    root = data_root()
    if root is None or args.skip_data:
        print("public data not used (absent or --skip-data): rendered scenes only", file=sys.stderr)
    else:
        for loader in (simcol_sets, mozart_set, sinus_set):
            sets.extend(loader(root))
    models = {**{name: MODELS[name] for name in sorted(MODELS)}, **VARIANTS}
    header = ["model", *(label for label, _ in sets), "ms@480x640"]
    rows = [[name, *(score(model, samples) for _, samples in sets), timing_ms(model)]
            for name, model in models.items()]
    print(format_table(header, rows))


if __name__ == "__main__":
    main()
