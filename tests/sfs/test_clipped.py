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


def _clipped_at_input_size_then_sampled(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The straightforward reading: every input pixel tested, the mask then sampled to ``size`` (nearest)."""
    if image.dtype == np.float64:
        image = image.astype(np.float32)
    full = {np.uint8: 255, np.uint16: 65535}.get(image.dtype.type, 1.0)
    colour = image[..., :3] if image.ndim == 3 else image
    clipped = (colour >= CLIP_LEVEL * full) if colour.ndim == 2 else (colour >= CLIP_LEVEL * full).any(axis=2)
    return cv2.resize(clipped.view(np.uint8), size, interpolation=cv2.INTER_NEAREST).view(bool)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
@pytest.mark.parametrize("channels", [0, 1, 3, 4])
@pytest.mark.parametrize("size", [(240, 180), (64, 48), (100, 200), (320, 240)])
def test_sampling_first_gives_the_mask_of_every_pixel_tested(dtype, channels, size):
    # Random frames where about a third of the pixels have a channel at or above the level, at a
    # size that is resized in both directions, unevenly (non-proportional working sizes included).
    rng = np.random.default_rng(channels * 10 + len(size))
    full = {np.uint8: 255, np.uint16: 65535}.get(dtype, 1.0)
    shape = (240, 320) if channels == 0 else (240, 320, channels)
    levels = rng.uniform(0.9, 1.0, shape) * full
    image = (np.round(levels) if full != 1.0 else levels).astype(dtype)
    mask = clipped_mask(image, size)
    assert mask.shape == (size[1], size[0])
    expected = _clipped_at_input_size_then_sampled(image if channels != 1 else image[..., 0], size)
    if channels == 4:  # alpha is ignored: test only the colour channels
        expected = _clipped_at_input_size_then_sampled(image[..., :3], size)
    assert 0.1 < mask.mean() < 0.9
    np.testing.assert_array_equal(mask, expected)
