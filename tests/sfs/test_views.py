"""Side and top views of the 3-D contour map (sfs.views)."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.errors import ImageFormatError
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from sfs.views import resize_side_view, side_view, top_view


def _depth_with_holes(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    depth = rng.random((30, 40)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = np.nan
    depth[7] = np.nan  # a row without estimate
    depth[:, 11] = np.nan  # a column without estimate
    return depth


def _reference(function, depth, axis):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices, expected here
        return function(depth, axis=axis)


def test_side_view_matches_nan_aware_reductions():
    depth = _depth_with_holes()
    view = side_view(depth)
    for ours, function, axis in [
        (view.profile_y, np.nanmedian, 1), (view.lower_y, np.nanmin, 1), (view.upper_y, np.nanmax, 1),
        (view.profile_x, np.nanmedian, 0), (view.lower_x, np.nanmin, 0), (view.upper_x, np.nanmax, 0),
    ]:
        assert ours.dtype == np.float32
        np.testing.assert_allclose(ours, _reference(function, depth, axis), rtol=1e-6, equal_nan=True)


def _random_nan_pattern(rng: np.random.Generator, dtype: type) -> np.ndarray:
    """A depth with a random shape and NaN fraction, some all-NaN rows and columns and ties."""
    height, width = rng.integers(1, 40, size=2)
    depth = rng.random((height, width)).astype(dtype)
    depth[rng.random(depth.shape) < rng.random()] = np.nan
    depth[rng.random(height) < 0.2] = np.nan
    depth[:, rng.random(width) < 0.2] = np.nan
    if rng.random() < 0.3:
        depth = np.round(depth * 4) / 4  # repeated values
    return depth


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_side_view_equals_nan_reductions_on_random_nan_patterns(dtype):
    # The median is the mean of the two middle values, as in np.nanmedian: results must be exactly equal.
    rng = np.random.default_rng(7)
    for _ in range(200):
        depth = _random_nan_pattern(rng, dtype)
        view = side_view(depth)
        for ours, function, axis in [
            (view.profile_y, np.nanmedian, 1), (view.lower_y, np.nanmin, 1), (view.upper_y, np.nanmax, 1),
            (view.profile_x, np.nanmedian, 0), (view.lower_x, np.nanmin, 0), (view.upper_x, np.nanmax, 0),
        ]:
            reference = _reference(function, depth, axis).astype(np.float32)
            np.testing.assert_array_equal(ours, reference, strict=True, err_msg=f"shape {depth.shape}")


def test_side_view_of_a_round_field_is_nan_outside_it():
    # The scope's field stop: a disc in a 4:3 frame, NaN around it (rows and columns of the border included).
    y, x = np.mgrid[:48, :64]
    depth = np.hypot(x - 31.5, y - 23.5).astype(np.float32) / 30.0
    depth[np.hypot(x - 31.5, y - 23.5) > 20.0] = np.nan
    view = side_view(depth)
    inside_y, inside_x = np.any(~np.isnan(depth), axis=1), np.any(~np.isnan(depth), axis=0)
    assert not inside_y.all() and not inside_x.all()
    for ours, inside in [(view.profile_y, inside_y), (view.lower_x, inside_x), (view.upper_y, inside_y)]:
        np.testing.assert_array_equal(np.isnan(ours), ~inside)
    np.testing.assert_array_equal(view.profile_x, _reference(np.nanmedian, depth, 0).astype(np.float32))


def test_side_view_without_any_estimate_is_all_nan():
    view = side_view(np.full((5, 7), np.nan, np.float32))
    assert np.isnan(view.profile_y).all() and np.isnan(view.upper_x).all() and view.lower_x.shape == (7,)


def test_side_view_shapes_and_empty_lines():
    view = side_view(_depth_with_holes())
    assert view.profile_y.shape == (30,) and view.profile_x.shape == (40,)
    assert np.isnan(view.profile_y[7]) and np.isnan(view.upper_x[11])


def test_side_view_of_a_slope_shows_the_slope():
    # A wall receding downward (deeper at the bottom), like the paper's larynx case (Fig. 2).
    depth = np.tile(np.linspace(0.0, 1.0, 50, dtype=np.float32)[:, None], (1, 20))
    view = side_view(depth)
    assert np.all(np.diff(view.profile_y) > 0)
    assert np.ptp(view.profile_x) == 0.0


def test_top_view_levels():
    depth = np.array([[0.0, 0.05, 0.1, 0.49], [0.5, 0.95, 1.0, np.nan]], np.float32)
    view = top_view(depth, n_levels=10)
    assert view.levels.dtype == np.int16
    assert view.levels.tolist() == [[0, 0, 1, 4], [5, 9, 9, -1]]
    assert view.n_levels == 10


def test_top_view_is_monotone_in_depth():
    depth = np.linspace(0.0, 1.0, 1000, dtype=np.float32).reshape(20, 50)
    levels = top_view(depth, n_levels=7).levels.ravel()
    assert np.all(np.diff(levels) >= 0) and levels.min() == 0 and levels.max() == 6


def test_rejects_wrong_ndim():
    with pytest.raises(ImageFormatError, match="2-D"):
        side_view(np.zeros(5, np.float32))


def test_rejects_integer_depth():
    with pytest.raises(ImageFormatError, match="float32 or float64"):
        top_view(np.zeros((4, 4), np.int32), n_levels=4)


def test_rejects_too_few_levels():
    with pytest.raises(ImageFormatError, match="n_levels"):
        top_view(np.zeros((4, 4), np.float32), n_levels=1)


def test_resized_side_view_of_a_depth_constant_along_rows_is_exact():
    # Each row of the resized depth blends two constant rows, so its median, min and max are
    # that blend: exactly the resized profile (to float32 rounding).
    depth = np.repeat(np.linspace(0.0, 1.0, 30, dtype=np.float32)[:, None] ** 2, 40, axis=1)
    depth[:4] = np.nan
    resized = cv2.resize(depth, (100, 75), interpolation=cv2.INTER_LINEAR)
    expected, view = side_view(resized), resize_side_view(side_view(depth), height=75, width=100)
    for name in ("profile_y", "lower_y", "upper_y"):
        np.testing.assert_allclose(getattr(view, name), getattr(expected, name), atol=1e-6, equal_nan=True)
    assert view.profile_x.shape == (100,) and view.profile_y.dtype == np.float32


@pytest.mark.parametrize("s_mm", [5.0, 12.0, 20.0])
def test_resized_side_view_follows_the_side_view_of_the_resized_depth(s_mm):
    # DepthEstimator at half the input size returns the working depth's side view resized.
    # Measured on these frames, |difference| to the side view of the returned depth: median
    # over rows <= 0.007, max 0.125 (the envelopes at the field's edge, where the resized
    # depth loses the working depth's outermost pixels to NaN).  Bounds 0.01 and 0.15.
    camera = EndoscopeCamera(width=320, height=240)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=s_mm), highlights=6, seed=1)
    config = SFSConfig(camera=CameraConfig(intrinsics=camera.intrinsics), work_size=(160, 120))
    result = DepthEstimator(config)(rendering.image)
    exact = side_view(result.depth)
    for name in ("profile_y", "lower_y", "upper_y", "profile_x", "lower_x", "upper_x"):
        resized, expected = getattr(result.side_view, name), getattr(exact, name)
        assert np.array_equal(np.isnan(resized), np.isnan(expected))
        difference = np.abs(resized - expected)[~np.isnan(expected)]
        assert np.median(difference) <= 0.01 and difference.max() <= 0.15
