"""Lumen finding on real laryngoscopy frames (../shared/data/vocalfolds_p1; skipped when absent).

The region finder's weights were first chosen on sequences 1-2 (and the rendered tuning family,
benchmarks/bench_nav.py) with 3-4 held out; since then all of patient 1 is tuning data, and the
held-out claim is patient 2 (``bench_nav.py --vocalfolds-repo ... --patients 2``, run once).  The hit
test is the issue's: the raw lumen point inside the airway label (glottis 3 | tube 6) dilated by 3 %
of the width.  Measured: 0.79 on sequences 3-4 (0.42 for the darkest-tenth centroid), 1.00 on 1-2.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator

DATA = Path(os.environ.get("ORALSTREAM_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data"))

pytestmark = pytest.mark.shared_data


def _hit_rate(sequences: tuple[int, ...]) -> float:
    root = DATA / "vocalfolds_p1"
    if not root.is_dir():
        pytest.skip(f"{root} absent")
    # sRGB laryngoscope video: the camera response of sRGB.
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(gamma=2.2)))
    hits = []
    with open(root / "lumen_truth.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            if int(row["file"].split("/")[1].removeprefix("seq")) not in sequences:
                continue
            image = cv2.imread(str(root / "img" / row["file"]), cv2.IMREAD_COLOR)
            label = cv2.imread(str(root / "annot" / row["file"]), cv2.IMREAD_UNCHANGED)
            airway = ((label == 3) | (label == 6)).astype(np.uint8)
            radius = round(0.03 * label.shape[1])
            zone = cv2.dilate(airway, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2))
            command = Navigator(NavConfig()).update(estimator(image), frame=0, timestamp_ns=0)
            h, w = label.shape
            col = round(command.lumen_x * w / 2 + (w - 1) / 2)
            row_ = round(command.lumen_y * h / 2 + (h - 1) / 2)
            hits.append(bool(0 <= row_ < h and 0 <= col < w and zone[row_, col]))
    return float(np.mean(hits))


def test_held_out_sequences_hit_the_airway():
    assert _hit_rate((3, 4)) >= 0.7


def test_tuning_sequences_hit_the_airway():
    assert _hit_rate((1, 2)) >= 0.9
