"""Navigation on another renderer's colon: the 10 SimCol3D frames, lumen truth from their dense depth.

Held out: nothing in ``nav/`` or ``sfs/`` was chosen on these frames for navigation (the SFS
accuracy table reads them in ``bench_accuracy.py``; this benchmark was written after the
navigation rules were fixed, and its figures are reported as they came out the first time).
They are 10 consecutive frames of one Unity trajectory (SOURCE.txt): one scene, so they say
"another renderer", not "many scenes".

Truth, per frame, from the dense z-depth (``depth_cm = png / 255 / 256 * 20``):

* the lumen centre: the centroid of the deepest 5 % of the pixels;
* the hit zone: the deepest 10 % of the pixels, dilated by 3 % of the width, as the airway
  label is for the real laryngoscopy frames (``nav_eval.HIT_DILATION``);
* the angle: between the camera rays (SimCol's f = 227.6 px, centre 237.5 px) of a method's
  point and the truth centre.

Methods, in the same run: oralstream's raw lumen point from its SFS depth (default
configuration, a fresh navigator per frame, and the steered point of one navigator over the
10 frames at 30 fps), the same navigator fed the TRUE depth (the lumen finder alone, without
the SFS error), the trivial cue (centroid of the darkest tenth) and the peer detector
(Zabulis / Martin, ``nav_eval.peer_detector``).

Run: ``python benchmarks/bench_nav_simcol.py`` (skips when ``../shared/data`` is absent).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import data_root
from benchmarks.nav_eval import HIT_DILATION, hit, normalized_centroid, peer_detector, ray_angle_deg, trivial_cue
from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult, normalize_depth
from sfs.views import side_view, top_view

#: SimCol3D's focal length (SOURCE.txt), in pixels of the 475 x 475 frame; its principal point (237.5) is the centre.
FOCAL_PX = 227.6
#: Its horizontal field of view.
HFOV_DEG = math.degrees(2 * math.atan(475 / 2 / FOCAL_PX))
#: Share of the pixels that is "deepest" for the truth centre and for the hit zone.
CENTRE_SHARE, ZONE_SHARE = 0.05, 0.10
FRAME_NS = 33_333_333


def load(folder: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(BGR image, depth in cm)`` of the 10 frames."""
    frames = []
    for k in range(10):
        rgba = cv2.imread(str(folder / f"FrameBuffer_{k:04d}.png"), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(folder / f"Depth_{k:04d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) / 255 / 256 * 20
        frames.append((cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR), depth))
    return frames


def deepest(depth: np.ndarray, share: float) -> np.ndarray:
    valid = depth > 0
    return valid & (depth >= np.quantile(depth[valid], 1.0 - share))


def truth(depth: np.ndarray) -> tuple[tuple[float, float], np.ndarray]:
    """The truth centre (normalized) and the hit zone of one frame."""
    rows, cols = np.nonzero(deepest(depth, CENTRE_SHARE))
    centre = normalized_centroid(rows, cols, depth.shape)
    radius = round(HIT_DILATION * depth.shape[1])
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    zone = cv2.dilate(deepest(depth, ZONE_SHARE).astype(np.uint8), disc).astype(bool)
    return centre, zone


def angle_deg(a: tuple[float, float], b: tuple[float, float], shape: tuple[int, int]) -> float:
    """Ray angle between two normalized points under SimCol's pinhole (its principal point is the
    image centre to half a pixel); 90 for a missing point, a miss."""
    angle = ray_angle_deg(a, b, shape, hfov_deg=HFOV_DEG)
    return 90.0 if not math.isfinite(angle) else angle


def truth_result(depth: np.ndarray, image: np.ndarray) -> DepthResult:
    """The true depth as an SFS result (normalized to [0, 1], the brightness from the image)."""
    valid = depth > 0
    normalized = normalize_depth(depth.astype(np.float32), valid)
    # The frames are 16-bit PNGs (SOURCE.txt says 8; OpenCV reads uint16): scale by the type's range.
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32) / np.iinfo(image.dtype).max
    return DepthResult(depth=normalized, brightness=gray, field_mask=valid, valid_mask=valid,
                       highlight_mask=np.zeros(valid.shape, bool), side_view=side_view(normalized),
                       top_view=top_view(normalized, n_levels=10), model="truth")


def main() -> int:
    root = data_root()
    if root is None or not (root / "simcol3d_sample").is_dir():
        print("bench_nav_simcol: ../shared/data/simcol3d_sample is absent; skipped")
        return 0
    frames = load(root / "simcol3d_sample")
    truths = [truth(depth) for _, depth in frames]
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))
    results = [estimator(image) for image, _ in frames]
    config = NavConfig()
    steering = Navigator(config)
    points: dict[str, list[tuple[float, float]]] = {name: [] for name in (
        "oralstream raw lumen (SFS depth)", "oralstream steered (SFS depth, 10 frames)",
        "oralstream raw lumen (TRUE depth)", "trivial darkest 10%", "peer Zabulis detector")}
    reasons = []
    for k, ((image, depth), result) in enumerate(zip(frames, results, strict=True)):
        command = Navigator(config).update(result, frame=0, timestamp_ns=0)
        reasons.append(command.reason)
        points["oralstream raw lumen (SFS depth)"].append((command.lumen_x, command.lumen_y))
        steered = steering.update(result, frame=k, timestamp_ns=k * FRAME_NS)
        points["oralstream steered (SFS depth, 10 frames)"].append(
            (steered.steer_x, steered.steer_y) if steered.valid else (math.nan, math.nan))
        on_truth = Navigator(config).update(truth_result(depth, image), frame=0, timestamp_ns=0)
        points["oralstream raw lumen (TRUE depth)"].append((on_truth.lumen_x, on_truth.lumen_y))
        points["trivial darkest 10%"].append(trivial_cue(image, result.field_mask))
        points["peer Zabulis detector"].append(peer_detector(image, result.field_mask))
    print(f"SimCol3D (Unity colon, 10 consecutive frames of one trajectory, held out): truth = centroid of the "
          f"deepest {CENTRE_SHARE:.0%} of the dense depth; hit = point inside the deepest {ZONE_SHARE:.0%} dilated "
          f"by {HIT_DILATION:.0%} of the width; angle = ray angle (f {FOCAL_PX} px); no point = a miss at 90 deg")
    centres = [c for c, _ in truths]
    print("  truth centres (normalized): " + ", ".join(f"({x:+.2f},{y:+.2f})" for x, y in centres))
    print(f"  {'method':44s} {'hit':>5s} {'median deg':>10s} {'max deg':>8s}")
    for name, pts in points.items():
        hits = [hit(p, zone) for p, (_, zone) in zip(pts, truths, strict=True)]
        angles = [angle_deg(p, c, frames[0][1].shape) for p, c in zip(pts, centres, strict=True)]
        print(f"  {name:44s} {np.mean(hits):5.2f} {np.median(angles):10.1f} {max(angles):8.1f}")
    print("  oralstream raw (SFS) reasons: " + ", ".join(f"{r} {reasons.count(r)}" for r in sorted(set(reasons))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
