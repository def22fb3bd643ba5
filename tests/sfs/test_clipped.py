"""sfs.preprocess.clipped_mask and DepthResult.work_clipped_mask: colour channels at full scale."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.preprocess import CLIP_LEVEL, clipped_mask, to_gray


def _red_half(shape: tuple[int, int] = (48, 64)) -> np.ndarray:
    """Left half: red at full scale over green and blue at half (a grey of about 0.6); right half dim."""
    image = np.full((*shape, 3), 40, np.uint8)
    image[:, : shape[1] // 2] = (110, 128, 255)
    return image


def test_a_clipped_red_channel_is_clipped_though_its_grey_is_not():
    image = _red_half()
    assert to_gray(image).max() < CLIP_LEVEL
    mask = clipped_mask(image, (64, 48))
    assert mask[:, :32].all() and not mask[:, 32:].any()


@pytest.mark.parametrize("value, clipped", [(249, False), (250, True), (255, True)])
def test_the_level_is_250_of_255(value, clipped):
    image = np.zeros((20, 20, 3), np.uint8)
    image[..., 1] = value
    assert clipped_mask(image, (20, 20)).all() == clipped


@pytest.mark.parametrize("convert", [
    lambda im: im.astype(np.uint16) * 257,
    lambda im: im.astype(np.float32) / 255,
    lambda im: im.astype(np.float64) / 255,
    lambda im: cv2.cvtColor(im, cv2.COLOR_BGR2BGRA),  # alpha 255 everywhere: ignored
])
def test_every_accepted_dtype_and_layout(convert):
    mask = clipped_mask(convert(_red_half()), (64, 48))
    assert mask[:, :32].all() and not mask[:, 32:].any()


def test_a_grey_frame_is_clipped_where_the_grey_is():
    gray = np.full((48, 64), 100, np.uint8)
    gray[:10] = 252
    mask = clipped_mask(gray, (64, 48))
    assert mask[:10].all() and not mask[10:].any()


def test_the_estimator_carries_the_mask_at_the_working_size():
    image = cv2.resize(_red_half(), (640, 480), interpolation=cv2.INTER_NEAREST)
    result = DepthEstimator(SFSConfig())(image)
    mask = result.work_clipped_mask
    assert mask.shape == result.work_shape == (180, 240)
    assert mask.mean() == pytest.approx(0.5, abs=0.01)
