"""The two views of the 3-D contour map ``z(x, y)`` (Sec. IV, Figs. 1-5 (c) and (d)).

* The **left (side) view** looks along the x axis: for each image row the depth profile
  (its median over the row) and the envelope (min and max) of the surface.  The paper
  reads the bend of the "oral elbow" from it: "the curve's descending slope is
  calculated from the side view".  The same seen along the y axis, one value per
  column, lets navigation read a bend in either image axis.
* The **top view** is the contour map itself: each pixel's depth level.  The paper
  reads the oral cross-section and the endoscope's position on it from it.

Both are NaN-safe (pixels without estimate are NaN in the depth) and vectorized.  A
depth computed at a working size and upsampled to the input size gets the side view of
the working-size depth, its profiles upsampled the same way (:func:`resize_side_view`):
sorting every row and column of the upsampled depth costs ~4x more for the same profiles
to within interpolation (measured: see tests/sfs/test_views.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sfs.errors import ImageFormatError


@dataclass(frozen=True, slots=True)
class SideView:
    """Depth profiles of the contour map seen from the side.

    Attributes
    ----------
    profile_y, lower_y, upper_y : ndarray, shape (H,), float32
        Median, minimum and maximum depth of each image row (the paper's left view);
        NaN for a row without estimate.
    profile_x, lower_x, upper_x : ndarray, shape (W,), float32
        The same for each image column (the view along y).
    """

    profile_y: np.ndarray
    lower_y: np.ndarray
    upper_y: np.ndarray
    profile_x: np.ndarray
    lower_x: np.ndarray
    upper_x: np.ndarray


@dataclass(frozen=True, slots=True)
class TopView:
    """The contour map seen from above.

    Attributes
    ----------
    levels : ndarray, shape (H, W), int16
        Contour level of each pixel, ``0`` (nearest) to ``n_levels - 1`` (deepest);
        -1 where there is no estimate.
    n_levels : int
    """

    levels: np.ndarray
    n_levels: int


def _check_depth(depth: np.ndarray) -> None:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.size == 0:
        raise ImageFormatError(f"depth must be a non-empty 2-D array, got {getattr(depth, 'shape', type(depth))}")
    if depth.dtype not in (np.float32, np.float64):
        raise ImageFormatError(f"depth must be float32 or float64 (NaN = no estimate), got {depth.dtype}")


def _line_profiles(lines: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median, min and max of each row of ``lines`` ignoring NaN (NaN where all are NaN).

    ``lines`` (shape (L, N), a fresh C-contiguous copy) is sorted in place; ``count``
    (shape (L,)) is each row's number of non-NaN values.
    """
    # NaN sorts last in numpy, so each row's valid values come first, in order, and
    # one sort gives the median, the min and the max.
    lines.sort(axis=1)
    index = np.arange(lines.shape[0])
    # Index 0 for an all-NaN row, which holds NaN there: its three results are NaN.
    last = np.maximum(count - 1, 0)
    median = 0.5 * (lines[index, last // 2] + lines[index, count // 2])
    return median, lines[:, 0], lines[index, last]


def side_view(depth: np.ndarray) -> SideView:
    """Left view (per row) and bottom view (per column) of the contour map.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float
        Depth, NaN where there is no estimate.

    Returns
    -------
    SideView
    """
    _check_depth(depth)
    valid = ~np.isnan(depth)
    # A sum of booleans in int32 is about twice as fast as count_nonzero along an axis.
    count_y = valid.sum(axis=1, dtype=np.int32)
    count_x = valid.sum(axis=0, dtype=np.int32)
    profiles_y = [np.full(depth.shape[0], np.nan, np.float32) for _ in range(3)]
    profiles_x = [np.full(depth.shape[1], np.nan, np.float32) for _ in range(3)]
    rows, columns = np.flatnonzero(count_y), np.flatnonzero(count_x)
    if rows.size:
        # Only the bounding box of the estimate is sorted: rows and columns without
        # estimate are NaN in every profile, and the scope's round field stop leaves
        # about a quarter of a 4:3 frame outside it.
        box_y, box_x = slice(rows[0], rows[-1] + 1), slice(columns[0], columns[-1] + 1)
        box = depth[box_y, box_x]
        along_x = _line_profiles(np.array(box, order="C"), count_y[box_y])
        along_y = _line_profiles(np.array(box.T, order="C"), count_x[box_x])
        for profile, values in zip(profiles_y, along_x, strict=True):
            profile[box_y] = values
        for profile, values in zip(profiles_x, along_y, strict=True):
            profile[box_x] = values
    (profile_y, lower_y, upper_y), (profile_x, lower_x, upper_x) = profiles_y, profiles_x
    return SideView(profile_y=profile_y, lower_y=lower_y, upper_y=upper_y,
                    profile_x=profile_x, lower_x=lower_x, upper_x=upper_x)


def resize_side_view(view: SideView, *, height: int, width: int) -> SideView:
    """The side view of a depth map linearly resized to ``height`` x ``width``, from the view of the original.

    Each profile is resized as :func:`cv2.resize` with ``INTER_LINEAR`` resizes the depth
    along that axis (pixel centres aligned, NaN spreading to the interpolated values that
    touch it), so row ``Y`` of the result blends the rows of the original that row ``Y``
    of the resized depth blends.  The median of a blend of two rows is not exactly the
    blend of their medians: the profiles agree with those of the resized depth to within
    the depth's variation between neighbouring rows.

    Parameters
    ----------
    view : SideView
        Of the original depth, shape (h, w).
    height, width : int
        Size of the resized depth.

    Returns
    -------
    SideView
        Profiles of shape (height,) and (width,), float32.
    """
    return SideView(profile_y=resize_profile(view.profile_y, height), lower_y=resize_profile(view.lower_y, height),
                    upper_y=resize_profile(view.upper_y, height), profile_x=resize_profile(view.profile_x, width),
                    lower_x=resize_profile(view.lower_x, width), upper_x=resize_profile(view.upper_x, width))


def resize_profile(profile: np.ndarray, length: int) -> np.ndarray:
    """One profile of a :class:`SideView` resized to ``length`` as :func:`resize_side_view` resizes it.

    For a consumer that needs some of the resized profiles only (the Rerun sink shows the
    per-row ones): each costs an OpenCV call, which lets go of the interpreter lock and
    must take it back.

    Returns
    -------
    ndarray, shape (length,), float32
    """
    column = np.ascontiguousarray(profile, dtype=np.float32).reshape(-1, 1)
    return cv2.resize(column, (1, length), interpolation=cv2.INTER_LINEAR).ravel()


def top_view(depth: np.ndarray, *, n_levels: int) -> TopView:
    """Top view: quantize a depth normalized to [0, 1] into ``n_levels`` contour levels.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float
        Normalized depth in [0, 1], NaN where there is no estimate.
    n_levels : int
        Number of levels (>= 2); level ``k`` holds depths in ``[k, k + 1) / n_levels``,
        the last level also holds 1.0.

    Returns
    -------
    TopView
    """
    _check_depth(depth)
    if not isinstance(n_levels, int) or n_levels < 2:
        raise ImageFormatError(f"n_levels must be an integer >= 2, got {n_levels!r}")
    scaled = depth * depth.dtype.type(n_levels)
    np.clip(scaled, 0, n_levels - 1, out=scaled)
    # No estimate (NaN) becomes level -1 before the cast, in place: two passes fewer than a
    # boolean mask (cv2.patchNaNs takes float32 only).
    if scaled.dtype == np.float32:
        cv2.patchNaNs(scaled, -1.0)
    else:
        np.copyto(scaled, -1.0, where=np.isnan(scaled))
    levels = scaled.astype(np.int16)
    return TopView(levels=levels, n_levels=n_levels)
