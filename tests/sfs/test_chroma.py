"""sfs.preprocess.chroma_map and DepthResult.work_chroma: (max - min) / max of the colour channels."""

from __future__ import annotations

import numpy as np
import pytest

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.preprocess import chroma_map


@pytest.mark.parametrize(("bgr", "expected"), [
    ((128, 128, 128), 0.0),   # grey
    ((0, 0, 200), 1.0),       # pure red
    ((100, 150, 200), 0.5),   # (200 - 100) / 200
    ((110, 124, 200), 0.45),  # the renderer's mucosa tint
    ((0, 0, 0), 0.0),         # black reads 0, not NaN
    ((255, 255, 255), 0.0),   # white
])
def test_known_colours(bgr, expected):
    image = np.empty((8, 12, 3), np.uint8)
    image[...] = bgr
    chroma = chroma_map(image, (12, 8))
    assert chroma.shape == (8, 12) and chroma.dtype == np.float32
    np.testing.assert_allclose(chroma, expected, atol=1e-6)


def test_the_scale_cancels_and_alpha_is_ignored():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (10, 10, 3)).astype(np.uint8)
    expected = chroma_map(image, (10, 10))
    np.testing.assert_allclose(chroma_map(image.astype(np.uint16) * 257, (10, 10)), expected, atol=1e-6)
    np.testing.assert_allclose(chroma_map(image.astype(np.float32) / 255.0, (10, 10)), expected, atol=1e-6)
    bgra = np.dstack([image, np.full((10, 10), 7, np.uint8)])
    np.testing.assert_allclose(chroma_map(bgra, (10, 10)), expected, atol=1e-6)


def test_resized_by_area_to_the_working_size():
    # Left half grey, right half pure red: at half the size each cell is its half's colour.
    image = np.zeros((4, 8, 3), np.uint8)
    image[:, :4] = 90
    image[:, 4:, 2] = 200
    chroma = chroma_map(image, (4, 2))
    np.testing.assert_allclose(chroma, [[0, 0, 1, 1], [0, 0, 1, 1]], atol=1e-6)


def test_a_grey_image_has_none():
    assert chroma_map(np.full((8, 8), 100, np.uint8), (8, 8)) is None
    assert chroma_map(np.full((8, 8, 1), 100, np.uint8), (8, 8)) is None


def test_the_estimator_carries_it_at_the_working_size():
    image = np.zeros((120, 480, 3), np.uint8)
    image[..., 2] = 200
    image[..., :2] = 100  # chroma 0.5
    result = DepthEstimator(SFSConfig())(image)
    assert result.work_chroma.shape == result.work_shape
    np.testing.assert_allclose(result.work_chroma, 0.5, atol=1e-6)
    assert DepthEstimator(SFSConfig())(image[..., 0]).work_chroma is None
