"""Accuracy on the public benchmark data in ../shared/data (skipped when it is absent).

Bounds are set below the figures measured by benchmarks/bench_sfs.py on the same data.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, PreprocessConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.integrate import frankot_chellappa, poisson_dct
from tests.sfs.scenes import fitted_pearson

DATA = Path(os.environ.get("ORALSTREAM_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data"))

pytestmark = pytest.mark.shared_data


def _need(folder: str) -> Path:
    path = DATA / folder
    if not path.is_dir():
        pytest.skip(f"{path} absent")
    return path


def _rmse_after_offset(estimate: np.ndarray, truth: np.ndarray) -> float:
    residual = (estimate - estimate.mean()) - (truth - truth.mean())
    return float(np.sqrt(np.mean(residual**2)))


def test_vase_crop_dct_beats_dft():
    import scipy.io

    data = scipy.io.loadmat(_need("queau_vase") / "vase.mat")
    # The survey's non-wrapping crop; p is d/drow, q is d/dcol in this file.
    rows, cols = slice(82, 310), slice(89, 180)
    u = data["u"][rows, cols]
    gx = np.ascontiguousarray(data["q"][rows, cols])
    gy = np.ascontiguousarray(data["p"][rows, cols])
    dct = _rmse_after_offset(poisson_dct(gx, gy), u)
    dft = _rmse_after_offset(frankot_chellappa(gx, gy), u)
    # Measured: RMSE DCT 0.095, DFT 0.198 of the crop's depth range (offset fit only).
    assert dct < 0.7 * dft
    assert dct < 0.2 * np.ptp(u)


@pytest.fixture(scope="module")
def simcol_frames():
    folder = _need("simcol3d_sample")
    frames = []
    for index in (0, 5, 9):
        image = cv2.imread(str(folder / f"FrameBuffer_{index:04d}.png"), cv2.IMREAD_UNCHANGED)
        depth_cm = cv2.imread(str(folder / f"Depth_{index:04d}.png"), cv2.IMREAD_UNCHANGED) / 255.0 / 256.0 * 20.0
        frames.append((image, depth_cm))
    return frames


@pytest.mark.parametrize(("model", "bound"), [("inverse-sqrt", 0.92), ("paper", 0.75)])
def test_simcol_depth_correlates_with_truth(simcol_frames, model, bound):
    camera = CameraConfig(intrinsics=(227.6, 227.6, 237.5, 237.5), gamma=2.2)
    estimator = DepthEstimator(SFSConfig(model=model, camera=camera))
    for image, depth_cm in simcol_frames:
        result = estimator(image)
        # Measured on all 10 frames: inverse-sqrt r >= 0.948, paper (dct) r >= 0.789.
        assert fitted_pearson(result.depth, depth_cm, result.valid_mask) > bound


def test_mozart_paper_model_follows_the_height_map():
    import scipy.io

    folder = _need("mozart")
    height = scipy.io.loadmat(folder / "mozart.mat")["mozart"]
    image = scipy.io.loadmat(folder / "I.mat")["I"].astype(np.float32)
    config = SFSConfig(model="paper", integrator="dft", preprocess=PreprocessConfig(field_stop=False))
    result = DepthEstimator(config)(image)
    face = result.valid_mask & (height > 0)
    # Measured r = 0.76 with the DFT (0.24 with the DCT: the silhouette's clamped slopes
    # leak into the free boundary).  The face's concave parts (eyes, mouth) are
    # mis-signed by the tilt rule under frontal light, hence the modest bound.
    assert fitted_pearson(result.depth, -height, face) > 0.65
