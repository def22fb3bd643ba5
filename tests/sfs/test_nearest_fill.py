"""The highlights' nearest fill on a box (sfs.preprocess._nearest_fill) against the whole-image fill, bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.preprocess import _FILL_GUARD, _nearest_fill
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

PAD = _FILL_GUARD + 1


def _whole_image_fill(values: np.ndarray, sites: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The definition: every target takes the value of the site the whole image's transform labels nearest."""
    if not targets.any() or not sites.any():
        return values
    _, labels = cv2.distanceTransformWithLabels((~sites).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    filled = values.copy()
    filled[targets] = values[sites][labels[targets] - 1]
    return filled


def _case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random frame: a lit disc of any size with holes, a few spots (some on the edge), their guard."""
    height, width = (int(v) for v in rng.integers(12, 120, 2))
    values = rng.random((height, width)).astype(np.float32)
    y, x = np.mgrid[:height, :width]
    valid = ((y - height / 2) / (height / 2)) ** 2 + ((x - width / 2) / (width / 2)) ** 2 < rng.uniform(0.3, 1.6)
    valid &= rng.random((height, width)) >= rng.choice([0.0, 0.05, 0.3, 0.7])
    targets = np.zeros((height, width), bool)
    for _ in range(int(rng.integers(1, 8))):
        row, col, radius = int(rng.integers(0, height)), int(rng.integers(0, width)), int(rng.integers(0, 4))
        targets[max(row - radius, 0):row + radius + 1, max(col - radius, 0):col + radius + 1] = True
    if rng.random() < 0.7:
        targets &= valid
    guard = cv2.dilate(targets.view(np.uint8), np.ones((2 * _FILL_GUARD + 1,) * 2, np.uint8)).view(bool)
    return values, valid & ~guard, targets


@pytest.mark.parametrize("seed", range(4))
def test_random_frames_match_the_whole_image_fill(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(400):
        values, sites, targets = _case(rng)
        assert np.array_equal(_nearest_fill(values, sites, targets, pad=PAD), _whole_image_fill(values, sites, targets))


def test_no_target_or_no_site_returns_the_values() -> None:
    values = np.random.default_rng(1).random((30, 40)).astype(np.float32)
    none = np.zeros(values.shape, bool)
    assert _nearest_fill(values, ~none, none, pad=PAD) is values
    targets = none.copy()
    targets[10, 10] = True
    assert _nearest_fill(values, none, targets, pad=PAD) is values


def test_rendered_frames_match_the_whole_image_fill(monkeypatch: pytest.MonkeyPatch) -> None:
    # The estimator's own calls on frames with many wet highlights (they spread over the field).
    import sfs.preprocess as preprocess_module

    calls = []

    def checked(values: np.ndarray, sites: np.ndarray, targets: np.ndarray, *, pad: int) -> np.ndarray:
        filled = _nearest_fill(values, sites, targets, pad=pad)
        calls.append(np.array_equal(filled, _whole_image_fill(values, sites, targets)))
        return filled

    monkeypatch.setattr(preprocess_module, "_nearest_fill", checked)
    estimator = DepthEstimator(SFSConfig())
    for size in ((640, 480), (320, 240)):
        camera = EndoscopeCamera(width=size[0], height=size[1])
        for k in range(4):
            estimator(render_elbow(ElbowScene(), camera, TipPose(s_mm=4.0 + 3.0 * k, yaw_deg=4.0 * k),
                                   highlights=20, seed=k).image)
    assert len(calls) == 8 and all(calls)
