"""Shared pieces of ``bench_nav.py``: the trivial cue, the peer detector, the real-frame metrics.

* trivial cue: the centroid of the darkest tenth of the valid (field) pixels;
* the peer: a re-implementation, from the papers' description, of the classical lumen detector
  of Zabulis et al. (2008) as used by Martin et al. (2020, Nature Machine Intelligence) to steer a
  magnetic colonoscope: the image smoothed, thresholded at its gradient-weighted mean
  intensity (the intensity that edges straddle), the dark side's contours scored by
  darkness^2 x compactness x area, the best contour's centroid;
* the hit rate on a labelled real frame: the lumen point inside the airway label dilated by
  3 % of the image width; the angle error against the label's centroid, between camera rays of
  a pinhole with the project's default 90-degree horizontal field of view (the laryngoscope's
  is not published).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sfs.preprocess import to_gray

#: The airway label is dilated by this share of the image width before the hit test.
HIT_DILATION = 0.03
#: Frames whose label centroid is at least this far off centre (normalized) count for the angle.
OFF_CENTRE = 0.25


def normalized_centroid(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> tuple[float, float]:
    h, w = shape
    if rows.size == 0:
        return math.nan, math.nan
    return float(((cols - (w - 1) / 2) / (w / 2)).mean()), float(((rows - (h - 1) / 2) / (h / 2)).mean())


def trivial_cue(image: np.ndarray, field_mask: np.ndarray) -> tuple[float, float]:
    """Centroid of the darkest tenth of the field (normalized coordinates), unsmoothed."""
    gray = to_gray(image)
    if not field_mask.any():
        return math.nan, math.nan
    threshold = np.quantile(gray[field_mask], 0.1)
    rows, cols = np.nonzero(field_mask & (gray <= threshold))
    return normalized_centroid(rows, cols, gray.shape)


def peer_detector(image: np.ndarray, field_mask: np.ndarray) -> tuple[float, float]:
    """Zabulis et al.'s darkness^2 x compactness x area contour detector (see the module docstring)."""
    gray = to_gray(image).astype(np.float32)
    h, w = gray.shape
    smooth = cv2.GaussianBlur(gray, (0, 0), 0.01 * w)
    gx, gy = cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1)
    magnitude = np.hypot(gx, gy) * field_mask
    if magnitude.sum() <= 0.0:
        return math.nan, math.nan
    threshold = float((magnitude * smooth).sum() / magnitude.sum())
    dark = ((smooth < threshold) & field_mask).astype(np.uint8)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    best, best_score = None, 0.0
    top = float(np.percentile(smooth[field_mask], 99)) or 1.0
    for contour in contours:
        area = cv2.contourArea(contour)
        perimeter = cv2.arcLength(contour, closed=True)
        if area < 1e-4 * h * w or perimeter <= 0.0:
            continue
        mask = np.zeros((h, w), np.uint8)
        cv2.drawContours(mask, [contour], -1, 1, thickness=-1)
        darkness = 1.0 - float(smooth[mask.astype(bool)].mean()) / top
        score = darkness**2 * (4.0 * math.pi * area / perimeter**2) * area
        if score > best_score:
            best, best_score = mask, score
    if best is None:
        return math.nan, math.nan
    rows, cols = np.nonzero(best)
    return normalized_centroid(rows, cols, (h, w))


@dataclass(frozen=True)
class LabelledFrame:
    sequence: int
    name: str
    image: np.ndarray
    airway: np.ndarray
    hit_zone: np.ndarray
    centre: tuple[float, float]
    #: The label's surgical tools, the laryngoscope blade included (class 5).
    tool: np.ndarray | None = None
    patient: int = 1


#: The shared subset's rule (../shared/data/vocalfolds_p1/SOURCE.txt): a frame counts when its glottal
#: space (class 3) covers this many pixels, so that the opening is in view and does not fill the image.
GLOTTIS_PX = (2_000, 65_536)


def labelled_frame(image: np.ndarray, label: np.ndarray, *, sequence: int, name: str,
                   centre: tuple[float, float] | None = None, patient: int = 1) -> LabelledFrame:
    """One frame's truth from its label map: airway = glottis (3) | tube (6), its 3 % dilation, tool = class 5.

    ``centre`` (normalized) defaults to the airway's centroid.
    """
    airway = (label == 3) | (label == 6)
    radius = round(HIT_DILATION * label.shape[1])
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    zone = cv2.dilate(airway.astype(np.uint8), disc).astype(bool)
    if centre is None:
        centre = normalized_centroid(*np.nonzero(airway), label.shape)
    return LabelledFrame(sequence=sequence, name=name, image=image, airway=airway, hit_zone=zone, centre=centre,
                         tool=label == 5, patient=patient)


def load_vocalfolds(root: Path) -> list[LabelledFrame]:
    """The frames of ``lumen_truth.csv`` with their airway label (glottis | tube) and its dilation."""
    frames = []
    with open(root / "lumen_truth.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            image = cv2.imread(str(root / "img" / row["file"]), cv2.IMREAD_COLOR)
            label = cv2.imread(str(root / "annot" / row["file"]), cv2.IMREAD_UNCHANGED)
            sequence = int(row["file"].split("/")[1].removeprefix("seq"))
            frames.append(labelled_frame(image, label, sequence=sequence, name=row["file"],
                                         centre=(float(row["airway_nx"]), float(row["airway_ny"]))))
    return frames


def load_vocalfolds_repo(root: Path, patients: tuple[int, ...]) -> list[LabelledFrame]:
    """Every labelled frame of the given patients in the vocalfolds repository's own layout.

    ``root/img/patientP/seqS/*.png`` with its label map at ``root/annot/patientP/seqS/`` (same name),
    whatever sequences exist, kept when its glottal space covers :data:`GLOTTIS_PX` pixels (the
    shared subset's rule, without its cap per sequence); the truth is :func:`labelled_frame`'s.
    The frame's ``sequence`` is S and its ``name`` ``patientP/seqS/<file>``.

    Raises
    ------
    FileNotFoundError
        A patient's image folder is missing, or an image has no label map.
    ValueError
        A label map is not single-channel, or an image is unreadable or not of its label's size.
    """
    frames = []
    for patient in patients:
        folder = root / "img" / f"patient{patient}"
        if not folder.is_dir():
            raise FileNotFoundError(f"no folder {folder}: --vocalfolds-repo must be the repository's root "
                                    f"(img/patientP/seqS/*.png, annot/...) and patient {patient} in it")
        sequences = sorted((p for p in folder.glob("seq*") if p.is_dir() and p.name[3:].isdigit()),
                           key=lambda p: int(p.name[3:]))
        for seq_dir in sequences:
            for image_path in sorted(seq_dir.glob("*.png")):
                name = f"patient{patient}/{seq_dir.name}/{image_path.name}"
                label_path = root / "annot" / name
                if not label_path.is_file():
                    raise FileNotFoundError(f"no label map {label_path} for {image_path}")
                label = cv2.imread(str(label_path), cv2.IMREAD_UNCHANGED)
                if label is None or label.ndim != 2:
                    raise ValueError(f"{label_path} is no single-channel label map: use the repository's annot/")
                glottis = int(np.count_nonzero(label == 3))
                if not GLOTTIS_PX[0] <= glottis <= GLOTTIS_PX[1]:
                    continue
                image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
                if image is None or image.shape[:2] != label.shape:
                    raise ValueError(f"{image_path} is no image of its label map's size {label.shape}")
                frames.append(labelled_frame(image, label, sequence=int(seq_dir.name[3:]), name=name,
                                             patient=patient))
    return frames


def hit(point: tuple[float, float], zone: np.ndarray) -> bool:
    x, y = point
    if not (math.isfinite(x) and math.isfinite(y)):
        return False
    h, w = zone.shape
    col, row = round(x * w / 2 + (w - 1) / 2), round(y * h / 2 + (h - 1) / 2)
    return 0 <= row < h and 0 <= col < w and bool(zone[row, col])


def ray_angle_deg(a: tuple[float, float], b: tuple[float, float], shape: tuple[int, int],
                  hfov_deg: float = 90.0) -> float:
    """Angle between the camera rays of two normalized points (square pixels, the given field of view)."""
    if not all(math.isfinite(v) for v in (*a, *b)):
        return math.nan
    h, w = shape
    f = (w / 2) / math.tan(math.radians(hfov_deg) / 2)
    rays = [np.array([x * w / (2 * f), y * h / (2 * f), 1.0]) for x, y in (a, b)]
    rays = [r / np.linalg.norm(r) for r in rays]
    return math.degrees(math.acos(float(np.clip(rays[0] @ rays[1], -1.0, 1.0))))


def real_scores(points: list[tuple[float, float]], frames: list[LabelledFrame]) -> tuple[float, float, int]:
    """Hit rate, median angle error over off-centre frames (NaN point = miss, angle 90), and their count."""
    hits = [hit(p, f.hit_zone) for p, f in zip(points, frames, strict=True)]
    angles = [ray_angle_deg(p, f.centre, f.airway.shape) for p, f in zip(points, frames, strict=True)
              if math.hypot(*f.centre) >= OFF_CENTRE]
    angles = [90.0 if not math.isfinite(a) else a for a in angles]
    return float(np.mean(hits)), float(np.median(angles)) if angles else math.nan, len(angles)
