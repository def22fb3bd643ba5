"""The working grey's area resize (sfs.resize, sfs.preprocess.working_gray) against cv2.resize, bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.errors import ImageFormatError
from sfs.preprocess import to_gray, working_gray
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from sfs.resize import area_plan, area_resize_gray8

#: (input (H, W), working (w, h)): the auto working sizes of 4:3 and 16:9 inputs, odd and integer ratios.
SIZES = [((480, 640), (240, 180)), ((240, 320), (240, 180)), ((720, 1280), (240, 135)), ((600, 800), (240, 180)),
         ((960, 1280), (240, 180)), ((481, 643), (240, 180)), ((480, 640), (320, 240)), ((480, 640), (240, 240)),
         ((480, 640), (160, 120)), ((1080, 1920), (240, 135)), ((135, 240), (90, 50))]


def _reference(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """What the estimator computed before: the float grey at the input size, then OpenCV's area resize."""
    return cv2.resize(to_gray(image), size, interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize(("shape", "size"), SIZES)
def test_random_frames_match_cv2(shape: tuple[int, int], size: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape) + sum(size))
    gray8 = rng.integers(0, 256, shape, dtype=np.uint8)
    bgr = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    bgra = rng.integers(0, 256, (*shape, 4), dtype=np.uint8)
    for image in (gray8, bgr, bgra, np.zeros(shape, np.uint8), np.full(shape, 255, np.uint8)):
        assert np.array_equal(working_gray(image, size), _reference(image, size))


def test_the_plan_covers_the_default_working_sizes() -> None:
    # The fast path is taken where the pipeline runs (else the test above only checks cv2 against itself).
    for shape in ((480, 640), (240, 320), (720, 1280), (600, 800)):
        size = SFSConfig().working_size(*shape)
        assert area_plan(shape, size) is not None, (shape, size)
    # OpenCV's integer-ratio path, upscaling and a ratio without a short period are left to OpenCV.
    assert area_plan((720, 960), (240, 180)) is None
    assert area_plan((180, 240), (320, 240)) is None
    assert area_plan((481, 643), (240, 180)) is None
    assert area_resize_gray8(np.zeros((481, 643), np.uint8), np.float32(1 / 255), (240, 180)) is None


@pytest.mark.parametrize("size", [(640, 480), (320, 240), (1280, 720)])
def test_rendered_frames_match_cv2(size: tuple[int, int]) -> None:
    width, height = size
    work = SFSConfig().working_size(height, width)
    for color in (True, False):
        camera = EndoscopeCamera(width=width, height=height, color=color)
        for k in range(3):
            rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=4.0 + 3.0 * k, yaw_deg=5.0 * k),
                                     highlights=6, seed=k)
            assert np.array_equal(working_gray(rendering.image, work), _reference(rendering.image, work))


def test_other_dtypes_and_a_non_contiguous_frame() -> None:
    rng = np.random.default_rng(7)
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for image in (frame.astype(np.uint16) * 257, frame.astype(np.float32) / 255.0, frame.astype(np.float64) / 255.0,
                  frame[:, :, 0], np.ascontiguousarray(frame[:, :, :1]), frame[::-1, ::-1]):
        assert np.array_equal(working_gray(image, (240, 180)), _reference(image, (240, 180)))
    assert np.array_equal(working_gray(frame, (640, 480)), to_gray(frame))


@pytest.mark.parametrize("bad", [np.zeros((480, 640, 2), np.uint8), np.zeros((4, 640), np.uint8),
                                 np.zeros((480, 640), np.int32), np.full((480, 640), np.nan, np.float32),
                                 np.full((480, 640, 3), np.inf, np.float32), [[0, 1], [2, 3]]])
def test_unusable_frames_still_raise(bad: object) -> None:
    with pytest.raises(ImageFormatError):
        DepthEstimator(SFSConfig())(bad)
    with pytest.raises(ImageFormatError):
        working_gray(bad, (240, 180))


def test_the_estimator_sees_the_same_grey() -> None:
    # The estimator's brightness where no highlight was replaced is the working grey itself, gamma applied.
    camera = EndoscopeCamera(width=640, height=480)
    image = render_elbow(ElbowScene(), camera, TipPose(s_mm=8.0), seed=4).image
    result = DepthEstimator(SFSConfig(camera=SFSConfig().camera))(image)
    gray = _reference(image, (240, 180))
    gamma = SFSConfig().camera.gamma
    expected = cv2.pow(gray, gamma) if gamma != 1.0 else gray
    keep = ~result.work_highlight_mask
    assert np.array_equal(result.work_brightness[keep], expected[keep])
