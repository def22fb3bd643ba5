"""Preprocessing of an endoscope frame, in the paper's order (Sec. IV).

1. Grayscale: a colour frame becomes one brightness channel in [0, 1].
2. Field stop: the endoscope's black border (a circular view, a circle cut by the
   sensor's edges, a rectangular crop, or none) is found and excluded.
3. Blanking: "there is almost no light illumination in the deep part of the mouth ...
   The dark area is processed as blank" (Sec. IV-B).  Pixels inside the field darker
   than ``dark_threshold`` get no estimate.
4. Saliva highlights: "If an element differs from the area median by more than three
   times the absolute deviation of the median, we consider it an outlier and replace it
   with its nearest non-outlier" (Sec. IV-B).
5. Camera response: linear radiance ``E = gray ** gamma``, the brightness every shading
   model uses.

Decisions, where the paper is silent:

* The MAD is the *scaled* MAD, ``1.4826 * median(|I - median|)``, the consistent estimate
  of a Gaussian noise's standard deviation.  The paper's wording ("differs from the area
  median by more than three times the absolute deviation of the median ... replace it
  with its nearest non-outlier") is that of MATLAB's ``isoutlier`` / ``filloutliers(...,
  "nearest")``, whose default is three *scaled* MADs.  Unscaled, 3 MAD is only 2 sigma:
  on the 10 SimCol frames (no saliva) it flags 0.66 % of the pixels, scaled 0.10 %.
* Only *bright* outliers are replaced.  Specular saliva spots are brighter than the
  mucosa around them; a pixel much darker than its neighbourhood is the lumen or a
  fold's shadow, which is exactly the shading signal we want to keep.
* The (scaled) MAD has a floor of one grey level (1/255).  On a flat, noise-free patch
  the MAD is exactly 0, and ``I - median > 3 * 0`` would flag every pixel that is one
  quantization step above its median; one grey level is the smallest deviation an
  8-bit frame can express.
* The window statistics are evaluated on a 2x subsampled grid (window ``w`` becomes
  ``w // 2`` there, odd, at least 3) and interpolated back; the MAD, which varies even
  more slowly, only on windows that tile that grid.  The decision is still taken per
  full-resolution pixel.  A full-resolution 8-bit ``cv2.medianBlur`` of side 15 alone
  costs ~13 ms per 480x640 frame on this project's 2-core machine; the whole detection
  here costs ~7 ms of CPU.  (Subsampling by 3 halves that again but flags mucosal
  texture: 53 instead of 0 pixels on a textured rendered frame.)
* The rule only catches spots smaller than about half the window: inside a larger
  specular patch the window's median is itself bright.  The window is
  ``PreprocessConfig.highlight_window`` (15 px by default).
* Only valid pixels (not field stop, not blank) should count in a window's statistics:
  otherwise a window straddling the black border, the rim of a dark lumen or a lit
  object's silhouette has a black median, and every bright pixel along the inside of
  that edge looks like a highlight.  Invalid pixels are set to a 0/255 checkerboard,
  which leaves the median of the valid ones in place (see :func:`highlight_mask`).
* ``gray`` in :class:`Preprocessed` is the input's grayscale before linearization and
  before highlight replacement, for display; ``brightness`` is what SFS uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sfs.config import CameraConfig, PreprocessConfig
from sfs.errors import ImageFormatError

#: Scale that makes the MAD a consistent estimate of a Gaussian's standard deviation.
MAD_SCALE = 1.4826
#: Smallest image side the SFS core accepts (window statistics and gradients need room).
MIN_SIDE = 8
#: A boundary point lies on the fitted circle when within this fraction of the radius
#: (or 1.5 px, whichever is larger) ...
_CIRCLE_RESIDUAL = 0.01
#: ... and the field is circular when this fraction of its boundary points does.
_CIRCLE_SUPPORT = 0.6
#: Successive refits keep the boundary points within these fractions of the radius of
#: the previous fit (a dark lumen touching the border dents the boundary).
_CIRCLE_BANDS = (0.05, 0.02, 0.01)


@dataclass(frozen=True, slots=True)
class Preprocessed:
    """A frame ready for shape from shading.

    Attributes
    ----------
    brightness : ndarray, shape (H, W), float32
        Linear radiance ``gray ** gamma`` in [0, 1], highlights replaced.
    gray : ndarray, shape (H, W), float32
        Grayscale in [0, 1] as encoded by the camera, before linearization and
        before highlight replacement (for display).
    field_mask : ndarray, shape (H, W), bool
        True inside the endoscope's field of view.
    valid_mask : ndarray, shape (H, W), bool
        ``field_mask`` and not blank: the pixels that get a depth estimate.
    highlight_mask : ndarray, shape (H, W), bool
        Pixels detected as saliva highlights (bright outliers) and replaced.
    """

    brightness: np.ndarray
    gray: np.ndarray
    field_mask: np.ndarray
    valid_mask: np.ndarray
    highlight_mask: np.ndarray


def to_gray(image: np.ndarray) -> np.ndarray:
    """Convert a frame to grayscale brightness in [0, 1].

    Parameters
    ----------
    image : ndarray
        Shape (H, W) uint8 or uint16 gray, (H, W, 3) BGR or (H, W, 4) BGRA of uint8 or
        uint16, or a float image of the same shapes with values in [0, 1].

    Returns
    -------
    gray : ndarray, shape (H, W), float32
        Brightness as encoded by the camera (not yet linearized).

    Raises
    ------
    ImageFormatError
        For a wrong number of dimensions or channels, a side below :data:`MIN_SIDE`,
        an unsupported dtype, or a float image with non-finite values or values
        outside [0, 1].
    """
    if not isinstance(image, np.ndarray):
        raise ImageFormatError(f"image must be a numpy array, got {type(image).__name__}; "
                               "read it with cv2.imread or pass a frame from a source")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise ImageFormatError(f"image must have shape (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")
    if min(image.shape[:2]) < MIN_SIDE:
        raise ImageFormatError(f"image sides must be >= {MIN_SIDE} pixels, got {image.shape[:2]}")
    if image.dtype == np.uint8:
        scale = 1.0 / 255.0
    elif image.dtype == np.uint16:
        scale = 1.0 / 65535.0
    elif image.dtype in (np.float32, np.float64):
        if not np.isfinite(image).all():
            raise ImageFormatError("image contains NaN or infinite values; pass a finite image in [0, 1]")
        if image.min() < 0.0 or image.max() > 1.0:
            raise ImageFormatError(f"float image values must be in [0, 1], got [{image.min():.4g}, {image.max():.4g}];"
                                   " divide by the sensor's full scale")
        scale = 1.0
    else:
        raise ImageFormatError(f"image dtype must be uint8, uint16, float32 or float64, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        # cvtColor keeps the dtype; float64 is not supported by it, float32 is.
        source = image.astype(np.float32) if image.dtype == np.float64 else image
        image = cv2.cvtColor(source, code)
    return (image.astype(np.float32) * np.float32(scale)).astype(np.float32, copy=False)


def field_stop_mask(gray: np.ndarray, *, threshold: float) -> np.ndarray:
    """Find the endoscope's field of view.

    The field stop is the dark border of the image: pixels below ``threshold`` that are
    connected to the image border.  It is opened morphologically (thin dark lines along
    the border are noise, not a stop), and when the boundary of the remaining field is a
    circle (an endoscope's round view, possibly cut by the sensor's edges) the field is
    replaced by the fitted disc, so that a dark lumen touching the border is not mistaken
    for the stop.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32
        Brightness in [0, 1].
    threshold : float
        Brightness under which a border-connected pixel belongs to the field stop.

    Returns
    -------
    field_mask : ndarray, shape (H, W), bool
        True inside the field.  All True when the image has no dark border.
    """
    height, width = gray.shape
    dark = (gray < threshold).astype(np.uint8)
    # A stop is a region, not a line of dark pixels: open away anything thinner than 5 px.
    dark = cv2.morphologyEx(dark, cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    count, labels = cv2.connectedComponents(dark, connectivity=4)
    if count == 1:
        return np.ones((height, width), bool)
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    stop_labels = np.unique(border[border > 0])
    if stop_labels.size == 0:
        return np.ones((height, width), bool)
    stop = np.isin(labels, stop_labels)
    field = ~stop
    disc = _fit_disc(field)
    return disc if disc is not None else field


def _fit_disc(field: np.ndarray) -> np.ndarray | None:
    """Return the disc fitted to the field's boundary, or None when it is not circular.

    Only boundary pixels inside the image count (the sensor's edge is a straight cut, not
    part of the circle).  Algebraic (Kasa) least-squares fit, refitted on the points near
    the previous fit; the boundary is circular when most of it lies on the final circle.
    """
    height, width = field.shape
    eroded = cv2.erode(field.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    edge = field & ~eroded
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = False
    rows, cols = np.nonzero(edge)
    if rows.size < 20:
        return None
    x, y = cols.astype(np.float64), rows.astype(np.float64)
    circle = _kasa_circle(x, y)
    # Refit on the points near the previous fit with a shrinking band: a dark lumen that
    # merges with the stop dents the boundary and biases the first, all-points fit.
    for band in _CIRCLE_BANDS:
        if circle is None:
            return None
        near = np.abs(np.hypot(x - circle[0], y - circle[1]) - circle[2]) < max(1.5, band * circle[2])
        if near.sum() < 20:
            return None
        circle = _kasa_circle(x[near], y[near])
    if circle is None:
        return None
    cx, cy, radius = circle
    on_circle = np.abs(np.hypot(x - cx, y - cy) - radius) < max(1.5, _CIRCLE_RESIDUAL * radius)
    if on_circle.mean() < _CIRCLE_SUPPORT:
        return None
    yy, xx = np.ogrid[:height, :width]
    # The boundary pixels are the outermost field pixels, so the circle passes through
    # their centres; half a pixel more keeps them inside.
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= (radius + 0.5) ** 2


def _kasa_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Least-squares circle ``(cx, cy, radius)`` through points, or None if degenerate."""
    design = np.column_stack([x, y, np.ones_like(x)])
    solution, *_ = np.linalg.lstsq(design, x * x + y * y, rcond=None)
    cx, cy = solution[0] / 2.0, solution[1] / 2.0
    radius_sq = solution[2] + cx * cx + cy * cy
    if not np.isfinite(radius_sq) or radius_sq <= 0.0:
        return None
    return float(cx), float(cy), float(np.sqrt(radius_sq))


def _nearest_fill(values: np.ndarray, sites: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Replace each ``targets`` pixel by the value of its nearest ``sites`` pixel.

    Works on the bounding box of the targets padded by one pixel when that padding ring
    holds only sites (or the image edge): then every target's nearest site is inside the
    box (the box is convex), so the result equals a whole-image fill at a fraction of the
    cost.  Otherwise the whole image is used.  Returns ``values`` itself when there is
    nothing to replace or no site.
    """
    left, top, box_width, box_height = cv2.boundingRect(targets.view(np.uint8))
    if box_width == 0:
        return values
    height, width = values.shape
    top, bottom = max(top - 1, 0), min(top + box_height + 1, height)
    left, right = max(left - 1, 0), min(left + box_width + 1, width)
    box_sites = sites[top:bottom, left:right]
    ring = np.ones(box_sites.shape, bool)
    ring[1:-1, 1:-1] = False
    if not box_sites[ring].all():
        top, bottom, left, right = 0, height, 0, width
        box_sites = sites
    if not box_sites.any():
        return values
    box_values = values[top:bottom, left:right]
    # Zero pixels of the source are the sites; DIST_LABEL_PIXEL numbers each site in
    # raster order, so label k - 1 indexes the k-th site of the box.  The 5x5 mask
    # approximates the Euclidean distance to ~1 %, so on a near tie "nearest" may be a
    # neighbour of the exact nearest site.
    _, labels = cv2.distanceTransformWithLabels((~box_sites).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    box_targets = targets[top:bottom, left:right]
    filled = values.copy()
    filled[top:bottom, left:right][box_targets] = box_values[box_sites][labels[box_targets] - 1]
    return filled


def _window_mad(image: np.ndarray, median: np.ndarray, window: int) -> np.ndarray:
    """The window's median absolute deviation about *its* median, on a coarse grid.

    ``median_j |I_j - m|`` over the window centred on a grid pixel, ``m`` that window's
    median.  (The cheaper ``medianBlur(|I - medianBlur(I)|)`` takes each ``I_j`` about its
    own window's median: on a smooth brightness ramp that is ~0 and flags the top of
    every ramp as a highlight.)  The MAD varies slowly, so windows are centred every
    ``window`` pixels (they tile the image) and the caller interpolates: 1.6 ms on a
    240x320 grid, against 5.2 ms for windows every ``window // 2 + 1`` pixels.

    Returns
    -------
    mad : ndarray, shape (ceil(H / window), ceil(W / window)), float32
    """
    step = window
    half = window // 2
    padded = np.pad(image, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (window, window))[::step, ::step]
    centre_median = median[::step, ::step].astype(np.int16)
    deviation = np.abs(windows.astype(np.int16) - centre_median[:, :, None, None]).reshape(
        *centre_median.shape, window * window)
    middle = window * window // 2
    return np.partition(deviation, middle, axis=-1)[:, :, middle].astype(np.float32)


def highlight_mask(gray8: np.ndarray, valid_mask: np.ndarray, *, window: int, k: float) -> np.ndarray:
    """Detect saliva highlights: pixels brighter than their window's median + k scaled MADs.

    Parameters
    ----------
    gray8 : ndarray, shape (H, W), uint8
        Grayscale frame.
    valid_mask : ndarray, shape (H, W), bool
        Only valid pixels are tested, and only they shape the window statistics (the
        field stop and blank regions enter as a balanced 0/255 checkerboard).
    window : int
        Odd side of the window, in full-resolution pixels.
    k : float
        Number of scaled median absolute deviations (the paper's 3).

    Returns
    -------
    highlights : ndarray, shape (H, W), bool
    """
    height, width = gray8.shape
    # Plain subsampling, not area averaging: a decimated pixel must not mix the black
    # outside the valid region into the statistics of its edge.
    small = np.ascontiguousarray(gray8[::2, ::2])
    small_invalid = ~valid_mask[::2, ::2]
    # Pixels without estimate become a 0/255 checkerboard: in any window they add as
    # many values below as above the valid pixels' median, so the median stays that of
    # the valid pixels, and their large deviations can only raise the MAD (fewer flags
    # at the edge of the field, never more).  A constant fill (nearest valid value)
    # instead makes a zero-spread plateau next to the edge that flags the edge itself.
    checker = (np.indices(small.shape).sum(axis=0) % 2 * 255).astype(np.uint8)
    small[small_invalid] = checker[small_invalid]
    small_window = max(3, (window // 2) | 1)
    small_median = cv2.medianBlur(small, small_window)
    median = cv2.resize(small_median, (width, height), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    mad = cv2.resize(_window_mad(small, small_median, small_window), (width, height),
                     interpolation=cv2.INTER_LINEAR)
    # The one-grey-level floor: see the module docstring.
    return (gray8.astype(np.float32) - median > k * np.maximum(MAD_SCALE * mad, 1.0)) & valid_mask


def preprocess(image: np.ndarray, config: PreprocessConfig, camera: CameraConfig) -> Preprocessed:
    """Run the paper's preprocessing (Sec. IV) on one frame.

    Parameters
    ----------
    image : ndarray
        See :func:`to_gray` for the accepted shapes and dtypes.
    config : PreprocessConfig
        Field stop, blanking and highlight parameters.
    camera : CameraConfig
        Its ``gamma`` linearizes the brightness.

    Returns
    -------
    Preprocessed
    """
    gray = to_gray(image)
    if config.field_stop:
        field = field_stop_mask(gray, threshold=config.field_stop_threshold)
    else:
        field = np.ones(gray.shape, bool)
    valid = field & (gray >= config.dark_threshold)
    gray8 = np.round(gray * 255.0).astype(np.uint8)
    highlights = highlight_mask(gray8, valid, window=config.highlight_window, k=config.highlight_k)
    # The replacement is the nearest valid non-outlier: a blank or field-stop pixel is
    # not a measurement of the mucosa.
    cleaned = _nearest_fill(gray, valid & ~highlights, highlights)
    if camera.gamma != 1.0:
        # cv2.pow is ~5x faster than np.power on float32 (0.6 vs 2.7 ms per 480x640).
        brightness = cv2.pow(cleaned, camera.gamma)
    else:
        # Never hand out ``gray`` itself twice: the two fields must not share memory.
        brightness = cleaned.copy() if cleaned is gray else cleaned
    return Preprocessed(brightness=brightness.astype(np.float32, copy=False), gray=gray, field_mask=field,
                        valid_mask=valid, highlight_mask=highlights)
