"""Depth accuracy of every registered SFS model, one table: rows = models, columns = data sets.

Each model gets the same preprocessed frame (:func:`sfs.preprocess.preprocess`) and is scored on
its raw (unnormalized) output, so the [0, 1] normalization's clipping does not enter the score.
SFS runs at the working size ``--work-size`` picks for each frame, the way
:class:`sfs.depth.DepthEstimator` does (default: ``SFSConfig``'s default, ``"auto"``): the grey
image is reduced with ``INTER_AREA``, the intrinsics scaled, and the raw depth resized back with
``INTER_LINEAR`` and scored at the input size against the truth.

Data sets (columns):

* ``elbow/*`` -- oral-elbow renders (:mod:`sfs.render`, ``--elbow-size``, by default 320x240, a
  90-degree field of view, 4 tip poses each along a swaying
  path, sensor noise 0.5 grey levels): the default scene, a round and a flat section, a tighter
  bend, under- and over-exposure, an isotropic light and a narrow 35-degree beam, a gamma-2.2
  encoded frame (linearized by the preprocessing), and a textured scene with saliva highlights.
  Truth: the renderer's z-depth.
* ``simcol`` / ``simcol-g2.2`` / ``simcol-g2.6`` -- the 10 SimCol3D frames (dense z-depth), read as
  linear, as gamma-2.2 encoded and with gamma 2.6 (the response that scores the near-light model
  best when chosen on frames 0-4 and scored on 5-9, and the other way round; a fitted value, so
  this column is not held out).
* ``mozart`` -- the SFS survey's Mozart (orthographic, light [0, 0, 1]: the paper model's own
  setting); truth is the height turned into distance.
* ``sinus`` / ``sinus-lin`` -- the 6 real sinus frames, Spearman rank correlation at the SfM points
  visible in each frame (structure.ply projected with motion.yaml and the intrinsics), mean over
  frames; read as gamma-2.2 encoded and as linear.

Rows: every registered model, then variants of the near-light model (``near-light/...``), each
called on the same preprocessed frames:

* ``near-light/falloff`` -- ``iterations=0``: the falloff cue ``g`` of eq. (3) alone;
* ``near-light/falloff-beam40`` -- the same with a 40-degree Gaussian beam divided out (a value
  chosen earlier on the sinus frames, so its sinus column is not held out);
* ``near-light/falloff-smooth.047`` -- the falloff cue on the brightness low-passed with sigma
  0.047 of the focal length (8 px of the sinus frames at 480 px wide; chosen on sinus frames 0-2
  scored on 3-5 and the other way round, both halves chose 8 of 0 / 2 / 4 / 8 px; its sinus
  column is in-sample, the held-out mean was 0.815 at full 480 px);
* ``near-light/smooth-beam60`` -- the registered ``near-light-smooth`` (:mod:`sfs.albedo`; its
  sigma was chosen on the elbows alone, the real data are held out) with a 60-degree Gaussian
  beam divided out (the renderer's own default beam, so its elbow columns but ``isotropic`` and
  ``beam35`` know it);

The registered ``near-light-exact`` row is :func:`sfs.nearlight_solver.depth_near_light_converged`,
the robust continued Gauss-Newton of eq. (4) (its ``smoothness`` and ``robust_scale`` were chosen
on 3-pose renders of these same elbow scenes).

Metrics: Pearson r after the best scale + offset fit (mean over frames), RMSE of that fit as a
fraction of the truth's range (in brackets), Spearman for ``sinus``; SimCol also as frames 0-4 /
5-9 (``simcol[0-4|5-9]``, linear read); and the median wall ms per frame of preprocessing + model
on a 480x640 render at the same ``--work-size`` (resize and upsample included).

Run: ``python benchmarks/bench_accuracy.py [--poses N] [--skip-data] [--work-size auto|full|WxH]
[--elbow-size WxH]``.  Takes about 4 minutes on 2 loaded cores.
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
from sfs.albedo import ALBEDO_SIGMA, smooth_albedo
from sfs.config import WORK_SIZES, WORK_WIDTH, CameraConfig, PreprocessConfig, SFSConfig
from sfs.cues import ray_cosine
from sfs.depth import MODELS, ModelContext, ModelFunction
from sfs.errors import SFSConfigError
from sfs.nearlight import depth_near_light
from sfs.preprocess import Preprocessed, preprocess, to_gray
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


def _smoothed_variant(sigma: float, **options: object) -> ModelFunction:
    """``depth_near_light`` with ``options`` on the brightness low-passed by :func:`sfs.albedo.smooth_albedo`."""
    def model(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
        smoothed = smooth_albedo(pre.brightness, pre.valid_mask, fx=context.fx, fy=context.fy, sigma=sigma)
        return depth_near_light(smoothed, pre.valid_mask, fx=context.fx, fy=context.fy, cx=context.cx, cy=context.cy,
                                min_brightness=max(config.preprocess.dark_threshold, 1e-3), **options)
    return model


#: Near-light variants compared with the registered models (see the module docstring).
VARIANTS: dict[str, ModelFunction] = {
    "near-light/falloff": _near_light_variant(depth_near_light, iterations=0),
    "near-light/falloff-beam40": _near_light_variant(depth_near_light, iterations=0, beam_sigma_deg=40.0),
    "near-light/falloff-smooth.047": _smoothed_variant(0.047, iterations=0),
    "near-light/smooth-beam60": _smoothed_variant(ALBEDO_SIGMA, beam_sigma_deg=60.0),
}


WorkSize = tuple[int, int] | str


def run_model(model: ModelFunction, sample: Sample, work_size: WorkSize) -> tuple[np.ndarray, np.ndarray]:
    """Raw depth of ``sample`` by ``model`` at ``work_size``, at the input size, and the mask of pixels it estimated."""
    config = SFSConfig(camera=sample.camera, preprocess=sample.preprocess, work_size=work_size)
    height, width = sample.image.shape[:2]
    work_width, work_height = config.working_size(height, width)
    reduced = (work_width, work_height) != (width, height)
    image = cv2.resize(to_gray(sample.image), (work_width, work_height), interpolation=cv2.INTER_AREA) if reduced \
        else sample.image
    # As DepthEstimator: the intrinsics of the input, scaled to the working grid per axis; the
    # working fx sizes the highlight window.
    fx, fy, cx, cy = config.camera.working_pinhole((height, width), (work_height, work_width))
    pre = preprocess(image, config.preprocess, config.camera, fx=fx)
    context = ModelContext(fx, fy, cx, cy, ray_cosine=ray_cosine((work_height, work_width), fx=fx, fy=fy, cx=cx, cy=cy))
    depth = model(pre, config, context)
    if not reduced:
        return depth, pre.valid_mask
    depth = np.where(pre.valid_mask, depth, np.nan).astype(np.float32)
    depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_LINEAR)
    return depth, ~np.isnan(depth)


def score(model: ModelFunction, samples: list[Sample], work_size: WorkSize) -> str:
    """Mean Pearson r (and RMSE fraction) over dense samples, or mean Spearman over sparse ones."""
    pearsons, rmses, ranks = [], [], []
    for sample in samples:
        depth, valid = run_model(model, sample, work_size)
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


def elbow_sets(n_poses: int, *, size: tuple[int, int] = (320, 240)) -> Iterator[tuple[str, list[Sample]]]:
    """Rendered oral-elbow data sets of ``size`` = (width, height) pixels: (column name, samples)."""
    base_scene = ElbowScene()
    base_camera = EndoscopeCamera(width=size[0], height=size[1])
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
    for gamma, label in ((1.0, "simcol"), (2.2, "simcol-g2.2"), (2.6, "simcol-g2.6")):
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
    """Real sinus frames, downsampled to ``work_width``, with the SfM points each sees; read as gamma 2.2 and 1."""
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
    yield "sinus-lin", [replace(sample, camera=replace(sample.camera, gamma=1.0)) for sample in samples]


def timing_ms(model: ModelFunction, work_size: WorkSize) -> str:
    """Median ms of preprocessing + ``model`` at ``work_size`` on one 480x640 render."""
    rendering = render_elbow(ElbowScene(), EndoscopeCamera(), elbow_path(ElbowScene(), 1, start_mm=20.0,
                                                                         end_mm=20.0)[0])
    sample = Sample(rendering.image, CameraConfig(intrinsics=rendering.intrinsics))
    call: Callable[[], object] = lambda: run_model(model, sample, work_size)  # noqa: E731
    return f"{time_call(call, repeats=7, warmup=1).median_ms:.1f}"


def _size(text: str) -> tuple[int, int]:
    """``WxH`` as ``(width, height)``."""
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 320x240, got {text!r}") from None
    return width, height


def _work_size(text: str) -> WorkSize:
    """``auto``, ``full`` or ``WxH``, as ``SFSConfig.work_size``."""
    if text in WORK_SIZES:
        return text
    try:
        return _size(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected auto, full or WIDTHxHEIGHT such as 320x240, got {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=4, help="tip poses per rendered scene")
    parser.add_argument("--skip-data", action="store_true", help="only the rendered scenes")
    default_work_size = SFSConfig().work_size
    parser.add_argument("--work-size", type=_work_size, default=default_work_size, metavar="auto|full|WxH",
                        help=f"size SFS runs at, as SFSConfig.work_size (default {default_work_size!r})")
    parser.add_argument("--elbow-size", type=_size, default=(320, 240), metavar="WxH",
                        help="size of the rendered elbow frames (default 320x240)")
    args = parser.parse_args()
    try:
        SFSConfig(work_size=args.work_size)
    except SFSConfigError as error:
        parser.error(str(error))
    sets = list(elbow_sets(args.poses, size=args.elbow_size))
    root = data_root()
    if root is None or args.skip_data:
        print("public data not used (absent or --skip-data): rendered scenes only", file=sys.stderr)
    else:
        for loader in (simcol_sets, mozart_set, sinus_set):
            sets.extend(loader(root))
    models = {**{name: MODELS[name] for name in sorted(MODELS)}, **VARIANTS}
    header = ["model", *(label for label, _ in sets), "ms@480x640"]
    rows = [[name, *(score(model, samples, args.work_size) for _, samples in sets), timing_ms(model, args.work_size)]
            for name, model in models.items()]
    width, height = args.elbow_size
    auto = f" (inputs wider than {WORK_WIDTH} px run at {WORK_WIDTH} px wide)" if args.work_size == "auto" else ""
    print(f"work size {args.work_size!r}{auto}; elbows rendered at {width}x{height}")
    print(format_table(header, rows))


if __name__ == "__main__":
    main()
