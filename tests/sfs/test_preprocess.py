"""Preprocessing (sfs.preprocess): grayscale, field stop, blanking, saliva highlights."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, PreprocessConfig
from sfs.errors import ImageFormatError
from sfs.preprocess import field_stop_mask, preprocess, to_gray
from tests.sfs.scenes import sphere, to_uint8

NO_STOP = PreprocessConfig(field_stop=False)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _vignetted(height: int = 240, width: int = 320, *, seed: int = 0) -> np.ndarray:
    """A smooth lit wall with mild noise: brightness 0.3..0.8, no highlights, float32."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:height, :width].astype(np.float32)
    r2 = ((x - width / 2) / width) ** 2 + ((y - height / 2) / height) ** 2
    wall = 0.8 - 1.5 * r2 + 0.05 * np.sin(x / 17.0) * np.cos(y / 23.0)
    return np.clip(wall + rng.normal(0.0, 1.0 / 255.0, wall.shape), 0.0, 1.0).astype(np.float32)


# --- grayscale and camera response -------------------------------------------------------

def test_bgr_matches_opencv_luma():
    rng = np.random.default_rng(1)
    bgr = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
    expected = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0
    gray = to_gray(bgr)
    assert gray.dtype == np.float32
    # cvtColor rounds to an 8-bit level; to_gray returns that level exactly.
    assert np.abs(gray - expected).max() < 1e-6


def test_bgra_ignores_alpha():
    rng = np.random.default_rng(2)
    bgr = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    bgra = np.dstack([bgr, rng.integers(0, 256, (16, 16), dtype=np.uint8)])
    assert np.array_equal(to_gray(bgra), to_gray(bgr))


def test_uint16_and_uint8_agree_on_the_same_levels():
    levels = np.arange(256, dtype=np.uint16).reshape(16, 16)
    gray8 = to_gray(levels.astype(np.uint8))
    gray16 = to_gray(levels * 257)  # 8-bit level v is 16-bit level 257 v: same fraction of full scale
    assert np.abs(gray8 - gray16).max() < 1e-6


def test_gamma_linearizes_brightness():
    image = np.full((16, 16), 128, np.uint8)
    pre = preprocess(image, NO_STOP, CameraConfig(gamma=2.2))
    assert abs(float(pre.brightness[8, 8]) - (128 / 255) ** 2.2) < 1e-5
    assert abs(float(pre.gray[8, 8]) - 128 / 255) < 1e-6


# --- field stop --------------------------------------------------------------------------

def _with_circular_stop(wall: np.ndarray, *, radius: float, centre_y: float) -> tuple[np.ndarray, np.ndarray]:
    height, width = wall.shape
    y, x = np.mgrid[:height, :width]
    field = (x - (width - 1) / 2) ** 2 + (y - centre_y) ** 2 <= radius**2
    return np.where(field, wall, 0.0).astype(np.float32), field


def test_field_stop_found_on_a_circular_view():
    image, field = _with_circular_stop(_vignetted(), radius=110.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    assert _iou(found, field) > 0.99


def test_field_stop_found_on_a_circle_cut_by_the_sensor():
    # The circle is wider than the image is tall: cut at top and bottom ("cropped" view).
    image, field = _with_circular_stop(_vignetted(), radius=150.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    assert _iou(found, field) > 0.99


def test_field_stop_circle_survives_a_dark_lumen_touching_the_border():
    wall = _vignetted()
    y, x = np.mgrid[:240, :320]
    wall[(x - 160) ** 2 + (y - 225) ** 2 < 30**2] = 0.0  # lumen reaching the stop at the bottom
    image, field = _with_circular_stop(wall, radius=110.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    # The robust disc fit keeps the lumen inside the field instead of calling it stop.
    assert _iou(found, field) > 0.99


def test_field_stop_found_on_a_rectangular_crop():
    wall = _vignetted()
    field = np.zeros(wall.shape, bool)
    field[:, 40:280] = True
    found = field_stop_mask(np.where(field, wall, 0.0).astype(np.float32), threshold=0.04)
    assert _iou(found, field) > 0.99


def test_no_field_stop_gives_an_all_true_mask():
    assert field_stop_mask(_vignetted(), threshold=0.04).all()


def test_field_stop_disabled_by_config():
    image, _ = _with_circular_stop(_vignetted(), radius=110.0, centre_y=119.5)
    pre = preprocess(image, NO_STOP, CameraConfig())
    assert pre.field_mask.all()


# --- blanking ----------------------------------------------------------------------------

def test_dark_pixels_inside_the_field_are_blank():
    wall = _vignetted()
    wall[100:140, 140:180] = 0.01  # below dark_threshold 0.02, not connected to the border
    pre = preprocess(wall, PreprocessConfig(), CameraConfig())
    assert pre.field_mask[100:140, 140:180].all()
    assert not pre.valid_mask[100:140, 140:180].any()
    assert pre.valid_mask.sum() == wall.size - 40 * 40


# --- saliva highlights -------------------------------------------------------------------

def _add_spots(image: np.ndarray, *, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Add small Gaussian specular spots (sigma 1.5 px, +0.6 peak); return image and spot mask."""
    rng = np.random.default_rng(seed)
    height, width = image.shape
    y, x = np.mgrid[:height, :width]
    spots = np.zeros(image.shape, np.float32)
    for _ in range(count):
        cy, cx = rng.uniform(20, height - 20), rng.uniform(20, width - 20)
        spots += np.exp(-((y - cy) ** 2 + (x - cx) ** 2) / (2 * 1.5**2)).astype(np.float32)
    return np.clip(image + 0.6 * spots, 0.0, 1.0).astype(np.float32), spots > 0.1


def test_highlights_are_replaced_by_their_surroundings():
    clean = _vignetted()
    spotted, spot_mask = _add_spots(clean, count=15, seed=4)
    pre = preprocess(spotted, NO_STOP, CameraConfig())
    before = np.abs(spotted - clean)[spot_mask].mean()
    after = np.abs(pre.brightness - clean)[spot_mask].mean()
    # Measured: 0.21 -> 0.054 (the nearest non-outlier is often a spot's faint tail).
    # Bound: at least 65 % of the spots' error removed, at most 1.5x the spot area flagged.
    assert after < 0.35 * before
    assert pre.highlight_mask.sum() < 1.5 * spot_mask.sum()
    assert (pre.highlight_mask & ~spot_mask).sum() < 0.1 * spot_mask.sum()


def test_clean_image_is_left_untouched():
    clean = _vignetted()
    pre = preprocess(clean, NO_STOP, CameraConfig())
    # Noise of 1 grey level must not look like saliva: at most 0.1 % flagged, each
    # replaced value within 3 grey levels of the original.
    assert pre.highlight_mask.mean() < 1e-3
    assert np.abs(pre.brightness - clean).max() <= 3.0 / 255.0


def test_clean_sphere_rim_is_not_a_highlight():
    # A lit object's silhouette against black must not look like a bright outlier.
    image = to_uint8(sphere().brightness)
    pre = preprocess(image, NO_STOP, CameraConfig())
    assert not pre.highlight_mask.any()


def test_flat_image_flags_nothing():
    # MAD = 0 everywhere: the one-grey-level floor keeps a flat frame clean.
    pre = preprocess(np.full((64, 64), 100, np.uint8), NO_STOP, CameraConfig())
    assert not pre.highlight_mask.any()


def test_dark_outliers_are_kept():
    clean = _vignetted()
    dark = clean.copy()
    dark[118:122, 158:162] -= 0.3  # a small shadow: shading signal, not saliva
    pre = preprocess(dark, NO_STOP, CameraConfig())
    assert not pre.highlight_mask[118:122, 158:162].any()
    assert np.array_equal(pre.brightness[118:122, 158:162], dark[118:122, 158:162])


# --- bad inputs --------------------------------------------------------------------------

def test_rejects_wrong_ndim():
    with pytest.raises(ImageFormatError, match="shape"):
        to_gray(np.zeros((4, 16, 16, 3), np.uint8))


def test_rejects_wrong_channel_count():
    with pytest.raises(ImageFormatError, match="shape"):
        to_gray(np.zeros((16, 16, 2), np.uint8))


def test_rejects_empty_image():
    with pytest.raises(ImageFormatError, match=">= 8"):
        to_gray(np.zeros((0, 16), np.uint8))


def test_rejects_tiny_image():
    with pytest.raises(ImageFormatError, match=">= 8"):
        to_gray(np.zeros((4, 16), np.uint8))


def test_rejects_integer_dtype_other_than_uint8_uint16():
    with pytest.raises(ImageFormatError, match="dtype"):
        to_gray(np.zeros((16, 16), np.int32))


def test_rejects_nan():
    image = np.full((16, 16), 0.5, np.float32)
    image[3, 3] = np.nan
    with pytest.raises(ImageFormatError, match="NaN"):
        to_gray(image)


def test_rejects_float_out_of_range():
    with pytest.raises(ImageFormatError, match=r"\[0, 1\]"):
        to_gray(np.full((16, 16), 255.0, np.float32))


def test_rejects_non_array():
    with pytest.raises(ImageFormatError, match="numpy array"):
        to_gray([[0, 1], [2, 3]])  # type: ignore[arg-type]
