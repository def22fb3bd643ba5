"""Preprocessing of an endoscope frame, in the paper's order (Sec. IV).

1. Grayscale: a colour frame becomes one brightness channel in [0, 1].
2. Field stop: the endoscope's black border (a circular view, a circle cut by the
   sensor's edges, a rectangular crop, or none) is found and excluded.  It is a fixed
   geometric mask, fitted to where the border steps from black to lit, so a dark lumen
   reaching the edge of the view stays inside the field (see :func:`field_stop_mask`).
3. Blanking: "there is almost no light illumination in the deep part of the mouth ...
   The dark area is processed as blank" (Sec. IV-B).  Pixels inside the field darker
   than ``dark_threshold`` get no estimate.
4. Saliva highlights: "If an element differs from the area median by more than three
   times the absolute deviation of the median, we consider it an outlier and replace it
   with its nearest non-outlier" (Sec. IV-B); saturated specular spots are added to the
   outliers (a departure, below).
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
  full-resolution pixel, at a fraction of a full-resolution ``cv2.medianBlur``'s cost
  (``benchmarks/results/costs.md``).  (Subsampling by 3 halves the detection again but
  flags mucosal texture: 53 instead of 0 pixels on a textured rendered frame.)
* The rule only catches spots smaller than about half the window: inside a larger
  specular patch the window's median is itself bright.  The window's side is
  ``PreprocessConfig.highlight_window_f`` of the focal length (0.125 by default: 15 px at
  the default working size of a 90-degree view, 240 px wide), so it covers the same view
  angle at every working size, and at least 15 px, which small images need for its
  statistics (:func:`highlight_window_px`).
* Departure: saturated specular spots (:func:`saturated_spot_mask`) are outliers too,
  whatever their size, and are left out of the window statistics.  A mirror reflection
  of the light saturates and stands far above the diffuse wall around it; a broad
  saturated region is over-exposure and is left as it is, for navigation to see.
* Departure: the replacement is the nearest non-outlier at least ``_FILL_GUARD`` px from
  every outlier.  The pixels right next to a flagged one are the spot's faint tail, below
  three MADs but still raised above the mucosa.  On 30 rendered bent-tube frames with 6
  wet spots each (the navigation benchmark's camera), the mean error on the pixels the
  spots changed by more than 3 grey levels is 0.195 in the raw frame, 0.175 after the
  paper's rule alone, 0.150 with the saturated spots, 0.113 with the guard as well; the
  saturated-spot step flags no pixel of the clean renderings of the same frames.
* Only valid pixels (not field stop, not blank) should count in a window's statistics:
  otherwise a window straddling the black border, the rim of a dark lumen or a lit
  object's silhouette has a black median, and every bright pixel along the inside of
  that edge looks like a highlight.  Invalid pixels are set to a 0/255 checkerboard,
  which leaves the median of the valid ones in place (see :func:`highlight_mask`).
* ``gray`` in :class:`Preprocessed` is the input's grayscale before linearization and
  before highlight replacement, for display; ``brightness`` is what SFS uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from sfs.config import CameraConfig, PreprocessConfig
from sfs.errors import ImageFormatError
from sfs.resize import area_resize_gray8

#: 8-bit grey level at and above which a pixel is saturated.
_SATURATED_LEVEL = 250
#: Extra pixels around the highlights' box of the nearest fill, so that the nearest site of each lies well inside it
#: (:func:`_nearest_fill`): with 4 the box held on 123 of 126 frames of bench_sfsspeed's set, with 6 and 8 on all.
_FILL_SLACK = 6
#: A saturated region is a specular spot when the valid pixels within this many px of it ...
_SPOT_RING = 5
#: ... average at most this fraction of full scale ...
_SPOT_RING_LEVEL = 0.86
#: ... and it covers at most this fraction of the valid pixels.
_SPOT_MAX_AREA = 0.02
#: Highlights are replaced from pixels at least this many px away from any of them.
_FILL_GUARD = 2
#: Scale that makes the MAD a consistent estimate of a Gaussian's standard deviation.
MAD_SCALE = 1.4826
#: Smallest side, in pixels, of the highlight window (the paper-sized window of the defaults).
MIN_HIGHLIGHT_WINDOW = 15
#: Smallest image side the SFS core accepts (window statistics and gradients need room).
MIN_SIDE = 8
#: A border row or column belongs to a rectangular crop of the sensor when this fraction
#: of it is dark.
_STOP_LINE = 0.95
#: Side of the window, in pixels, within which a field stop's edge steps from black ...
_STEP_REACH = 5
#: ... (the dark side stays below this fraction of the field stop threshold) ...
_STEP_DARK = 0.5
#: ... to lit (the lit side reaches this multiple of it).
_STEP_LIT = 2.0
#: Without a circle, a dark region reaching the crop's edge keeps its own shape as the
#: stop when at least this fraction of its boundary is a step.
_STEP_SHARE = 0.5
#: Fewest step points, and fewest on the circle, to fit one.
_MIN_STEP_POINTS = 20
#: Circle hypotheses tried, each through three step points, and step points each is scored on.
_RANSAC_TRIALS = 128
_RANSAC_SCORED = 256
#: Steps of the 3-D R-sequence, powers of the inverse of the plastic number's 3-D analogue
#: (the real root of x**4 = x + 1).
_R3_STEPS = 1.0 / 1.2207440846057596 ** np.arange(1, 4)
#: A step point lies on a circle when within this fraction of its radius (or 1.5 px,
#: whichever is larger) ...
_CIRCLE_RESIDUAL = 0.01
#: ... and the circle is the stop when this fraction of the step points does ...
_CIRCLE_SUPPORT = 0.6
#: ... spread over an arc of at least this many degrees (counted in bins of
#: ``_ARC_BIN_DEG``) ...
_MIN_ARC_DEG = 90.0
_ARC_BIN_DEG = 5.0
#: ... with a radius of at least this fraction of the image's smaller side ...
_MIN_RADIUS = 0.25
#: ... and at most this fraction of the lit pixels more than 2 px outside it.
_OUTSIDE_LIT = 0.01
_OPEN_KERNEL = np.ones((5, 5), np.uint8)
_EDGE_KERNEL = np.ones((3, 3), np.uint8)
#: Value the flood fill gives the border-connected dark regions (the dark mask is 0 / 1).
_BORDER_DARK = 2
#: A kept circular stop holds while this share of the ring ``_RIM_INSET`` px inside its
#: circle is lit (:meth:`FieldStop.holds`): the fit's minimum arc.
_RIM_LIT_SHARE = _MIN_ARC_DEG / 360.0
_RIM_INSET = (3.0, 1.0)
#: ... and at most this share less of it is lit than on the frame it was fitted to.
_RIM_LIT_DROP = 0.2
#: Lowest fraction of the field stop threshold a fit without a circle is retried at (halving):
#: 1/8 of the default 0.04 is 1.3 grey levels of 255, just above the black of a rendered
#: frame's stop (0, its noise clipped); on fresh5's dark clips the rim's median is ~0.01 and
#: a fit at 0.04 found a circle on 36 of 150 frames of clip 9701, at 0.005 on 136.
_DIM_FLOOR = 0.125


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


class FieldStop:
    """The field stop fitted to one frame, and whether it still holds for a later one.

    The stop is a property of the optics, not of the scene, so a stream can keep the circle
    it fitted and re-fit only when a new frame disagrees with it (:meth:`holds`), which costs
    a few percent of a fit.  Only a circular stop is kept: a crop without circle, an irregular
    stop and no stop are re-fitted every frame.

    Parameters
    ----------
    mask : ndarray, shape (H, W), bool
        True inside the field; made read-only (a kept stop's mask serves many frames).
    threshold : float
        The field stop threshold it was fitted with.
    circle : tuple (cx, cy, r) or None
        The fitted circle, in pixels; None for a stop that is not a circle.
    crop : tuple (top, bottom, left, right) or None
        The sensor's rectangular crop (slice bounds) that cuts the circle.
    gray : ndarray, shape (H, W), float32, or None
        The frame a circle was fitted to (required with ``circle``): how much of its rim is lit.
    provisional : bool
        True for a circle :func:`fit_field_stop` found only below its threshold, on a dark frame: a
        halo just outside the stop (a soft or JPEG-ringing edge: torus clip 9402 at q71, the outside's
        99th percentile 0.05-0.07) passes a lowered threshold and widens the circle (by 1.8 px at
        0.02, 3.5 px at 0.01 there, of 81), so it never :meth:`holds`: each frame is fitted anew
        until a fit at the threshold finds the stop.
    """

    __slots__ = ("_beyond", "_rim", "_rim_lit", "circle", "mask", "provisional", "threshold")

    def __init__(self, mask: np.ndarray, threshold: float, *, circle: tuple[float, float, float] | None = None,
                 crop: tuple[int, int, int, int] | None = None, gray: np.ndarray | None = None,
                 provisional: bool = False) -> None:
        mask.flags.writeable = False
        self.mask, self.threshold, self.circle, self.provisional = mask, float(threshold), circle, provisional
        self._beyond = self._rim = np.empty(0, np.intp)
        self._rim_lit = 0.0
        if circle is None:
            return
        if gray is None or gray.shape != mask.shape:
            raise ImageFormatError("a circular FieldStop needs the frame it was fitted to (gray) of the mask's shape; "
                                   "build it with fit_field_stop")
        height, width = mask.shape
        cx, cy, r = circle
        top, bottom, left, right = crop if crop is not None else (0, height, 0, width)
        yy = np.arange(height, dtype=np.float32)[:, None] - np.float32(cy)
        xx = np.arange(width, dtype=np.float32)[None, :] - np.float32(cx)
        squared = xx * xx + yy * yy
        in_crop = np.zeros((height, width), bool)
        in_crop[top:bottom, left:right] = True
        # The pixels the fit requires (almost) unlit, as _fit_disc tests them, and the crop's outside.
        self._beyond = np.flatnonzero((squared > np.float32((r + 2.0) ** 2)) | ~in_crop)
        inner, outer = (max(r - offset, 0.0) for offset in _RIM_INSET)
        self._rim = np.flatnonzero((squared > np.float32(inner ** 2)) & (squared <= np.float32(outer ** 2)) & in_crop)
        self._rim_lit = self._rim_lit_share(gray)

    def _rim_lit_share(self, gray: np.ndarray) -> float:
        """Share of the rim ring's pixels as bright as a step's lit side (0 for an empty ring)."""
        if self._rim.size == 0:
            return 0.0
        lit = np.count_nonzero(gray.ravel()[self._rim] >= np.float32(_STEP_LIT * self.threshold))
        return lit / self._rim.size

    def holds(self, gray: np.ndarray) -> bool:
        """Whether ``gray`` is still seen through this stop, so that its mask may be reused.

        True for a circular stop when (1) at most ``_OUTSIDE_LIT`` of the frame's lit pixels
        (at least ``threshold``) lie more than 2 px outside the circle or outside the crop,
        the fit's own test: a wider, shifted or vanished stop lights them; and (2) at least
        ``_RIM_LIT_SHARE`` (the fit's minimum arc, 90 of 360 degrees) of the ring 1 to 3 px
        inside the circle is as bright as a step's lit side, and at most ``_RIM_LIT_DROP``
        less of it than on the fitted frame: a narrower or shifted stop inside the circle
        darkens most of it.  A dark lumen moving over the rim may fail (2) too, and then the
        next fit decides.  Always False for a stop that is not a circle, a ``provisional`` one or
        a frame of another size.
        """
        if self.circle is None or self.provisional or gray.shape != self.mask.shape or self._rim.size == 0:
            return False
        threshold = np.float32(self.threshold)
        lit = np.count_nonzero(gray >= threshold)
        if np.count_nonzero(gray.ravel()[self._beyond] >= threshold) > _OUTSIDE_LIT * lit:
            return False
        return self._rim_lit_share(gray) >= max(_RIM_LIT_SHARE, self._rim_lit - _RIM_LIT_DROP)

    def dark_beyond(self, gray: np.ndarray) -> bool:
        """Whether ``gray`` is dark outside this circular stop: test (1) of :meth:`holds` alone.

        A frame that fails only test (2), its rim dim, does not contradict the stop (a weak beam
        or a lumen over the rim); a wider, shifted or vanished stop lights pixels outside it.
        False for a stop that is not a circle or a frame of another size.
        """
        if self.circle is None or gray.shape != self.mask.shape:
            return False
        threshold = np.float32(self.threshold)
        lit = np.count_nonzero(gray >= threshold)
        return np.count_nonzero(gray.ravel()[self._beyond] >= threshold) <= _OUTSIDE_LIT * lit


def gray_levels(image: np.ndarray) -> tuple[np.ndarray, np.float32]:
    """:func:`to_gray`'s checks and colour conversion: the grey in the input's levels, and the factor to [0, 1]."""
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
    return image, np.float32(scale)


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
    image, scale = gray_levels(image)
    gray = image.astype(np.float32)  # always a copy, scaled in place
    gray *= scale
    return gray


def working_gray(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.resize(to_gray(image), size, interpolation=cv2.INTER_AREA)``, bit for bit (``to_gray`` at the same size).

    An 8-bit frame at a ratio :func:`sfs.resize.area_plan` has a plan for (640x480 -> 240x180)
    is resized by :func:`sfs.resize.area_resize_gray8` from its 8-bit grey, without the float
    grey at the input size; any other by ``cv2.resize``.

    Raises
    ------
    ImageFormatError
        As :func:`to_gray`.
    """
    return resize_gray_levels(*gray_levels(image), size)


def resize_gray_levels(levels: np.ndarray, scale: np.float32, size: tuple[int, int]) -> np.ndarray:
    """:func:`working_gray` of what :func:`gray_levels` returned."""
    if (levels.shape[1], levels.shape[0]) == tuple(size):
        gray = levels.astype(np.float32)
        gray *= scale
        return gray
    if levels.dtype == np.uint8:
        resized = area_resize_gray8(np.ascontiguousarray(levels), scale, size)
        if resized is not None:
            return resized
    gray = levels.astype(np.float32)
    gray *= scale
    return cv2.resize(gray, tuple(size), interpolation=cv2.INTER_AREA)


#: A channel at or above this share of its full scale is clipped (250 of 255 in 8 bits): JPEG
#: ringing spreads a clipped area's 255 over 250-255.
CLIP_LEVEL = 0.98


def clipped_mask(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixels with any colour channel clipped (at or above :data:`CLIP_LEVEL` of full scale), at ``size``.

    The grey :func:`to_gray` makes of a clipped colour pixel is not clipped: endoscopic tissue is
    red, so its red channel clips first, and an over-exposed frame can hold no grey pixel at full
    scale (a red 255 with green and blue at half is a grey of 0.6).  This mask is what the
    navigation's exposure gates read (:mod:`nav.quality`).

    Parameters
    ----------
    image : ndarray
        A frame :func:`to_gray` accepts (its checks already passed); an alpha channel is ignored.
    size : (width, height)
        The working size: the mask is sampled to it (nearest pixel; it feeds shares of the field).

    Returns
    -------
    ndarray, shape (height, width), bool
    """
    if image.dtype == np.uint8:
        top: float = math.ceil(CLIP_LEVEL * 255) - 1
        full: float = 255
    elif image.dtype == np.uint16:
        top, full = math.ceil(CLIP_LEVEL * 65535) - 1, 65535
    else:
        top, full = float(np.nextafter(np.float32(CLIP_LEVEL), np.float32(0.0))), 1.0
        image = image.astype(np.float32, copy=False)
    channels = 1 if image.ndim == 2 else image.shape[2]
    lower = (0,) * channels if channels > 1 else 0
    upper = (top, top, top, full)[:channels] if channels > 1 else top
    if channels == 1 and image.ndim == 3:
        image = image[:, :, 0]
    if (image.shape[1], image.shape[0]) != tuple(size):
        # Nearest-pixel sampling picks the same pixels from the image as from its mask, and a test
        # per pixel commutes with it: sampling first tests only the working size's pixels (a
        # quarter of the CPU at 640x480 -> 240x180; the same mask).
        image = cv2.resize(image, tuple(size), interpolation=cv2.INTER_NEAREST)
    # inRange marks the pixels whose every channel is below the level.
    return cv2.inRange(image, lower, upper) == 0


def _is_gray(image: object) -> bool:
    """True for what :func:`to_gray` returns (its checks already passed): skip converting it again."""
    return (isinstance(image, np.ndarray) and image.dtype == np.float32 and image.ndim == 2
            and min(image.shape) >= MIN_SIDE)


def field_stop_mask(gray: np.ndarray, *, threshold: float) -> np.ndarray:
    """Find the endoscope's field of view (the mask of :func:`fit_field_stop`).

    The field stop is a fixed geometric mask: a rectangular crop of the sensor, a circle
    (an endoscope's round view, possibly cut by the sensor's edges) inside it, or
    nothing.  The dark region connected to the image border (pixels below
    ``threshold``, opened by 5 px) is where to look for it, but it is not the stop
    itself: a dark lumen reaching the edge of the view merges with it.  So:

    1. Rows and columns that are (almost) entirely dark are the crop.
    2. Boundary points of the remaining field where the brightness steps from black to
       lit within 2 px are the stop's edge; where it fades through the threshold, it is
       a lumen (see :func:`_step_edge`).
    3. A circle fitted robustly to those step points (RANSAC, then least squares on the
       inliers) is the stop when it is supported along an arc of at least 90 degrees and
       leaves out almost no lit pixel (:func:`_fit_disc`).
    4. Without such a circle, dark regions that reach the crop's edge through steps keep
       their own shape (an irregular stop); those that fade into it are lumen, inside
       the field.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32
        Brightness in [0, 1].
    threshold : float
        Brightness under which a border-connected pixel may belong to the field stop.

    Returns
    -------
    field_mask : ndarray, shape (H, W), bool
        True inside the field.  All True when the image has no dark border, all False
        when it is dark throughout.
    """
    return fit_field_stop(gray, threshold=threshold).mask


def fit_field_stop(gray: np.ndarray, *, threshold: float) -> FieldStop:
    """Fit the field stop of one frame (see :func:`field_stop_mask` for how).

    A dark view (a weak or narrow beam) leaves most of the field's rim below ``threshold``:
    the lit disc then merges with the stop's black, its few step points on the rim are
    outnumbered by the sharp edges of a black lumen inside, and no circle passes.  The rim
    is still there, only dimmer: the stop's outside is the sensor's black, the tissue just
    inside it is not.  So when no circle is found, the fit is retried at the threshold
    halved, down to ``threshold * _DIM_FLOOR``, and the first circle found is the stop
    (every test of :func:`_fit_disc` applied at that threshold, including the lit pixels
    outside it, so a noisy black outside that reaches the lower threshold gives no circle).
    Without a circle at any of them, the fit at ``threshold`` is the result.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32
        Brightness in [0, 1].
    threshold : float
        Brightness under which a border-connected pixel may belong to the field stop.

    Returns
    -------
    FieldStop
        Its ``mask`` is :func:`field_stop_mask`'s result; a circular stop can be checked
        against later frames (:meth:`FieldStop.holds`); one found below ``threshold`` is
        ``provisional``.
    """
    stop = _fit_at(gray, threshold)
    dim = threshold
    while stop.circle is None and dim > threshold * _DIM_FLOOR * 1.5:
        dim *= 0.5
        retry = _fit_at(gray, dim, provisional=True)
        if retry.circle is not None:
            return retry
    return stop


def _fit_at(gray: np.ndarray, threshold: float, *, provisional: bool = False) -> FieldStop:
    """:func:`fit_field_stop` at one threshold (a circle found ``provisional``: see :class:`FieldStop`)."""
    height, width = gray.shape
    dark = (gray < threshold).view(np.uint8)
    # A stop is a region, not a line of dark pixels: open away anything thinner than 5 px.
    dark = cv2.morphologyEx(dark, cv2.MORPH_OPEN, _OPEN_KERNEL)
    # The dark regions touching the image border: a one-pixel dark frame around the image
    # touches all of them, so one 4-connected flood fill from the frame's corner marks
    # them all (0.2 ms per 480x640 frame, against ~2 ms to label every region).
    framed = cv2.copyMakeBorder(dark, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=1)
    cv2.floodFill(framed, None, (0, 0), _BORDER_DARK, flags=4)
    border_dark = framed[1:-1, 1:-1] == _BORDER_DARK
    if not border_dark.any():
        return FieldStop(np.ones((height, width), bool), threshold)
    crop = np.zeros((height, width), bool)
    sides = _crop_sides(border_dark)
    if sides is None:
        return FieldStop(crop, threshold)
    top, bottom, left, right = sides
    crop[top:bottom, left:right] = True
    inner_dark = border_dark & crop
    if not inner_dark.any():
        return FieldStop(crop, threshold)
    edge, step = _step_edge(gray, inner_dark, (top, bottom, left, right), threshold=threshold)
    fitted = _fit_disc(step, gray >= threshold)
    if fitted is not None:
        disc, circle = fitted
        return FieldStop(disc & crop, threshold, circle=circle, crop=sides, gray=gray, provisional=provisional)
    if step.sum() >= _STEP_SHARE * edge.sum():
        return FieldStop(crop & ~inner_dark, threshold)
    return FieldStop(crop, threshold)


def _crop_sides(border_dark: np.ndarray) -> tuple[int, int, int, int] | None:
    """Sides ``(top, bottom, left, right)`` (slice bounds) of the sensor's rectangular crop.

    A side is a run of dark rows (or columns) from the image border that ends in a
    straight cut: the first line inside is mostly lit.  A run that ends in a mostly dark
    line is the outside of a circle, or a lumen filling the circle's chord there, and
    does not crop.  None when the image is dark throughout.
    """
    # count / length is the mean, exactly, without converting the mask to float64; an int32
    # sum of booleans counts about twice as fast as count_nonzero along an axis.
    lit_rows = np.flatnonzero(border_dark.sum(axis=1, dtype=np.int32) / border_dark.shape[1] < _STOP_LINE)
    lit_cols = np.flatnonzero(border_dark.sum(axis=0, dtype=np.int32) / border_dark.shape[0] < _STOP_LINE)
    if lit_rows.size == 0 or lit_cols.size == 0:
        return None
    height, width = border_dark.shape
    top, bottom, left, right = lit_rows[0], lit_rows[-1] + 1, lit_cols[0], lit_cols[-1] + 1
    inside = border_dark[top:bottom, left:right]
    top = top if inside[0].mean() <= 0.5 else 0
    bottom = bottom if inside[-1].mean() <= 0.5 else height
    left = left if inside[:, 0].mean() <= 0.5 else 0
    right = right if inside[:, -1].mean() <= 0.5 else width
    return int(top), int(bottom), int(left), int(right)


def _step_edge(gray: np.ndarray, dark: np.ndarray, crop: tuple[int, int, int, int], *,
               threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Boundary of the lit field against ``dark`` inside the crop, and its step points.

    A field stop is black and noise-free right up to a lit wall: within 2 px of a step
    point the dark side stays below ``_STEP_DARK * threshold`` and the lit side reaches
    ``_STEP_LIT * threshold``.  A lumen's brightness instead fades through the threshold
    over several pixels, so its rim fails one of the two.  The crop's own sides (the
    sensor's straight cut) are not boundary.

    Returns
    -------
    edge, step : ndarray, shape (H, W), bool
    """
    top, bottom, left, right = crop
    field = np.zeros(gray.shape, np.uint8)
    np.logical_not(dark[top:bottom, left:right], out=field[top:bottom, left:right].view(bool))
    # erode's default border keeps the image's sides from eroding; the crop's sides do.
    edge = cv2.subtract(field, cv2.erode(field, _EDGE_KERNEL)).view(bool)
    edge[[top, bottom - 1], :] = False
    edge[:, [left, right - 1]] = False
    # The brightest pixel, and the brightest dark one, within reach of each edge point: the
    # 5x5 maximum cv2.dilate would give, taken at the few thousand edge points only.
    # Brightness is >= 0, so padding with 0 leaves every maximum as it is.
    half = _STEP_REACH // 2
    points = np.flatnonzero(edge)
    rows, cols = np.divmod(points, gray.shape[1])
    padded_width = gray.shape[1] + 2 * half
    # Flat indices of each point's window in the padded images (its top-left corner is the
    # point itself, shifted by the padding): one gather, ~5x faster than fancy indexing a
    # sliding-window view.
    reach = np.arange(_STEP_REACH)
    windows = (rows * padded_width + cols)[:, None] + (reach[:, None] * padded_width + reach).ravel()
    near = cv2.copyMakeBorder(gray, half, half, half, half, cv2.BORDER_CONSTANT, value=0.0).ravel()[windows]
    near_dark = cv2.copyMakeBorder(dark.view(np.uint8), half, half, half, half, cv2.BORDER_CONSTANT,
                                   value=0).ravel()[windows].view(bool)
    is_step = ((near.max(axis=1) >= _STEP_LIT * threshold)
               & (np.where(near_dark, near, np.float32(0.0)).max(axis=1) <= _STEP_DARK * threshold))
    step = np.zeros_like(edge)
    step.ravel()[points[is_step]] = True
    return edge, step


def _fit_disc(step: np.ndarray, lit: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]] | None:
    """Return the disc of the field stop's circle through the step points and the circle ``(cx, cy, r)``, or None.

    RANSAC over deterministic point triples (the same frame always gives the same mask)
    picks the circle with most step points within ``max(1.5 px, _CIRCLE_RESIDUAL * r)``;
    two algebraic (Kasa) least-squares refits on those inliers follow.  The circle is
    the stop when its centre lies in the image, its radius is between
    ``_MIN_RADIUS * min(H, W)`` and half the image diagonal, at least ``_CIRCLE_SUPPORT``
    of the step points lie on it along an arc of ``_MIN_ARC_DEG`` or more, and at most
    ``_OUTSIDE_LIT`` of the lit pixels fall more than 2 px outside it.
    """
    height, width = step.shape
    # flatnonzero, not np.nonzero: the 2-D form is ~20x slower.
    rows, cols = np.divmod(np.flatnonzero(step), width)
    if rows.size < _MIN_STEP_POINTS:
        return None
    x, y = cols.astype(np.float64), rows.astype(np.float64)
    # Triples from the 3-D R-sequence (Roberts 2018), a low-discrepancy sequence: spread
    # over all combinations, cheap, and the same for the same frame.
    triples = (((0.5 + np.arange(1, _RANSAC_TRIALS + 1)[:, None] * _R3_STEPS) % 1.0) * x.size).astype(np.intp)
    centre_x, centre_y, radius = _circumcircles(x[triples], y[triples])
    plausible = ((centre_x >= 0) & (centre_x <= width - 1) & (centre_y >= 0) & (centre_y <= height - 1)
                 & (radius >= _MIN_RADIUS * min(height, width)) & (radius <= 0.5 * np.hypot(height, width)))
    if not plausible.any():
        return None
    centre_x, centre_y, radius = centre_x[plausible], centre_y[plausible], radius[plausible]
    # Hypotheses are scored on an even subsample of the points: the circle that gathers
    # the most of all points gathers the most of a uniform share of them.
    stride = max(1, x.size // _RANSAC_SCORED)
    squared = (x[::stride] - centre_x[:, None]) ** 2 + (y[::stride] - centre_y[:, None]) ** 2
    tolerance = np.maximum(1.5, _CIRCLE_RESIDUAL * radius)[:, None]
    near = (squared > (radius[:, None] - tolerance) ** 2) & (squared < (radius[:, None] + tolerance) ** 2)
    best = np.argmax(near.sum(axis=1))
    cx, cy, r = centre_x[best], centre_y[best], radius[best]
    on_circle = _on_circle(x, y, cx, cy, r)
    for _ in range(2):
        circle = _kasa_circle(x[on_circle], y[on_circle])
        if circle is None:
            return None
        cx, cy, r = circle
        on_circle = _on_circle(x, y, cx, cy, r)
        if on_circle.sum() < _MIN_STEP_POINTS:
            return None
    if not (0 <= cx <= width - 1 and 0 <= cy <= height - 1
            and _MIN_RADIUS * min(height, width) <= r <= 0.5 * np.hypot(height, width)):
        return None
    if on_circle.mean() < _CIRCLE_SUPPORT:
        return None
    angles = np.degrees(np.arctan2(y[on_circle] - cy, x[on_circle] - cx)) + 180.0
    n_bins = round(360.0 / _ARC_BIN_DEG)
    arc_bins = np.count_nonzero(np.bincount((angles / _ARC_BIN_DEG).astype(np.intp) % n_bins, minlength=n_bins))
    if arc_bins * _ARC_BIN_DEG < _MIN_ARC_DEG:
        return None
    yy = np.arange(height, dtype=np.float32)[:, None] - np.float32(cy)
    xx = np.arange(width, dtype=np.float32)[None, :] - np.float32(cx)
    squared = xx * xx + yy * yy
    if np.count_nonzero(lit & (squared > np.float32((r + 2.0) ** 2))) > _OUTSIDE_LIT * np.count_nonzero(lit):
        return None
    # The step points are the outermost field pixels, so the circle passes through their
    # centres; half a pixel more keeps them inside.
    return squared <= np.float32((r + 0.5) ** 2), (float(cx), float(cy), float(r))


def _on_circle(x: np.ndarray, y: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Points within ``max(1.5 px, _CIRCLE_RESIDUAL * r)`` of the circle (squared distances: no square root)."""
    tolerance = max(1.5, _CIRCLE_RESIDUAL * r)
    squared = (x - cx) ** 2 + (y - cy) ** 2
    return (squared > max(r - tolerance, 0.0) ** 2) & (squared < (r + tolerance) ** 2)


def _circumcircles(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circles through point triples ``x, y`` of shape (N, 3): centres and radii, shape (N,).

    Collinear triples give an infinite radius, which no plausibility bound accepts.
    """
    ax, bx, cx = x.T
    ay, by, cy = y.T
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    det = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    with np.errstate(divide="ignore", invalid="ignore"):
        centre_x = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / det
        centre_y = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / det
    radius = np.hypot(ax - centre_x, ay - centre_y)
    radius[~np.isfinite(radius)] = np.inf
    return centre_x, centre_y, radius


def _kasa_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Least-squares (Kasa) circle ``(cx, cy, radius)`` through points, or None if degenerate.

    Fits ``u^2 + v^2 = A u + B v + C`` in coordinates ``u, v`` centred on the points' mean,
    where the normal equations split into ``C = mean(u^2 + v^2)`` and a 2x2 system: the
    least-squares circle of ``np.linalg.lstsq`` on the raw coordinates (to within 1e-8 px) at a
    fraction of its cost, and better conditioned.  Collinear points have no circle.
    """
    mean_x, mean_y = x.mean(), y.mean()
    u, v = x - mean_x, y - mean_y
    z = u * u + v * v
    suu, suv, svv = u @ u, u @ v, v @ v
    det = suu * svv - suv * suv
    if not det > 1e-12 * suu * svv:
        return None
    suz, svz = u @ z, v @ z
    half_a = 0.5 * (svv * suz - suv * svz) / det
    half_b = 0.5 * (suu * svz - suv * suz) / det
    radius_sq = z.mean() + half_a * half_a + half_b * half_b
    if not np.isfinite(radius_sq) or radius_sq <= 0.0:
        return None
    return float(mean_x + half_a), float(mean_y + half_b), float(np.sqrt(radius_sq))


def _nearest_fill(values: np.ndarray, sites: np.ndarray, targets: np.ndarray, *, pad: int) -> np.ndarray:
    """Replace each ``targets`` pixel by the value of its nearest ``sites`` pixel.

    Works on the bounding box of the targets padded by ``pad + _FILL_SLACK`` pixels when the
    box's result is provably the whole image's: either the box's outermost ring holds only
    sites (or the image edge), so every target's nearest site is inside the box (the box is
    convex); or every target's distance to its nearest site in the box is below the
    distance to any pixel outside the box (the 5x5 chamfer distance is at least the
    Chebyshev distance, so no site outside can be as near; box sides on the image edge have
    nothing beyond).  Otherwise the whole image is used (the highlights of a frame spread
    over it, so the ring alone held on 1 of 126 frames of bench_sfsspeed's set and the
    distance test on 126 of 126; ``tests/sfs/test_preprocess.py`` holds the box to the
    whole-image fill bit for bit).  Returns ``values`` itself when there is nothing to
    replace or no site.
    """
    left, top, box_width, box_height = cv2.boundingRect(targets.view(np.uint8))
    if box_width == 0:
        return values
    height, width = values.shape
    reach = pad + _FILL_SLACK
    top, bottom = max(top - reach, 0), min(top + box_height + reach, height)
    left, right = max(left - reach, 0), min(left + box_width + reach, width)
    box_sites = sites[top:bottom, left:right]
    box_targets = targets[top:bottom, left:right]
    labels = None
    if box_sites.any():
        # Zero pixels of the source are the sites; DIST_LABEL_PIXEL numbers each site in
        # raster order, so label k - 1 indexes the k-th site of the box.  The 5x5 mask
        # approximates the Euclidean distance to ~1 %, so on a near tie "nearest" may be a
        # neighbour of the exact nearest site.
        distance, labels = cv2.distanceTransformWithLabels((~box_sites).view(np.uint8), cv2.DIST_L2,
                                                           cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL)
        ring = np.ones(box_sites.shape, bool)
        ring[1:-1, 1:-1] = False
        if not box_sites[ring].all() and not _inside_nearer(distance, box_targets, (top, bottom, left, right),
                                                            (height, width)):
            labels = None
    if labels is None:
        top, bottom, left, right = 0, height, 0, width
        box_sites, box_targets = sites, targets
        if not box_sites.any():
            return values
        _, labels = cv2.distanceTransformWithLabels((~box_sites).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
    box_values = values[top:bottom, left:right]
    filled = values.copy()
    filled[top:bottom, left:right][box_targets] = box_values[box_sites][labels[box_targets] - 1]
    return filled


def _inside_nearer(distance: np.ndarray, targets: np.ndarray, box: tuple[int, int, int, int],
                   shape: tuple[int, int]) -> bool:
    """Whether every target's distance to a site of the box is below its distance to any pixel beyond the box.

    ``distance`` is the box's chamfer distance transform; a pixel beyond a side of the box is
    at least (rows or columns to that side + 1) away, and a side on the image edge has none.
    Half a pixel of margin: the transform's floats approximate its integer chamfer weights.
    """
    top, bottom, left, right = box
    rows, cols = np.nonzero(targets)
    far = shape[0] + shape[1]
    bound = np.full(rows.shape, far, np.int64)
    if top > 0:
        np.minimum(bound, rows + 1, out=bound)
    if bottom < shape[0]:
        np.minimum(bound, (bottom - top) - rows, out=bound)
    if left > 0:
        np.minimum(bound, cols + 1, out=bound)
    if right < shape[1]:
        np.minimum(bound, (right - left) - cols, out=bound)
    return bool(np.all(distance[rows, cols] <= bound - 0.5))


def _window_mad(image: np.ndarray, median: np.ndarray, window: int) -> np.ndarray:
    """The window's median absolute deviation about *its* median, on a coarse grid.

    ``median_j |I_j - m|`` over the window centred on a grid pixel, ``m`` that window's
    median.  (The cheaper ``medianBlur(|I - medianBlur(I)|)`` takes each ``I_j`` about its
    own window's median: on a smooth brightness ramp that is ~0 and flags the top of
    every ramp as a highlight.)  The MAD varies slowly, so windows are centred every
    ``window`` pixels (they tile the image) and the caller interpolates, about a third of the
    cost of windows every ``window // 2 + 1`` pixels (``benchmarks/results/costs.md``).

    Returns
    -------
    mad : ndarray, shape (ceil(H / window), ceil(W / window)), float32
    """
    step = window
    half = window // 2
    # Replicated border, as np.pad(mode="edge") but ~10x faster.
    padded = cv2.copyMakeBorder(image, half, half, half, half, cv2.BORDER_REPLICATE)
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
    np.copyto(small, _checkerboard(small.shape), where=small_invalid)
    small_window = max(3, (window // 2) | 1)
    small_median = cv2.medianBlur(small, small_window)
    median = cv2.resize(small_median, (width, height), interpolation=cv2.INTER_LINEAR)
    # gray8 - median in int16 and k * max(MAD_SCALE * MAD, 1) in place: the same numbers
    # as in float32, with half the full-size passes.  The floor: see the module docstring.
    deviation = cv2.subtract(gray8, median, dtype=cv2.CV_16S)
    threshold = cv2.resize(_window_mad(small, small_median, small_window), (width, height),
                           interpolation=cv2.INTER_LINEAR)
    threshold *= MAD_SCALE
    np.maximum(threshold, 1.0, out=threshold)
    threshold *= k
    return np.greater(deviation, threshold) & valid_mask


@lru_cache(maxsize=8)
def _checkerboard(shape: tuple[int, int]) -> np.ndarray:
    """The 0/255 checkerboard that stands in for pixels without estimate (read-only, cached per shape)."""
    checker = (np.indices(shape).sum(axis=0) % 2 * 255).astype(np.uint8)
    checker.flags.writeable = False
    return checker


def saturated_spot_mask(gray8: np.ndarray, valid_mask: np.ndarray) -> np.ndarray:
    """Detect specular spots that saturate the sensor, with their unsaturated rim.

    A departure from the paper, whose window rule (:func:`highlight_mask`) misses any
    spot wider than about half its window.  A saturated region (grey level >=
    ``_SATURATED_LEVEL``) is a specular spot when it stands out from its surroundings:
    the valid pixels within ``_SPOT_RING`` px of it average at most ``_SPOT_RING_LEVEL``
    of full scale (a mirror reflection of the light is far brighter than the diffuse wall
    around it, while a near wall that over-exposes fades out of saturation slowly), and
    it covers at most ``_SPOT_MAX_AREA`` of the valid pixels (a broad saturated region
    is over-exposure, which navigation must see as such).  A spot's rim, the specular
    lobe's bright but unsaturated flank, is the ring pixels more than halfway from the
    ring's mean up to saturation (the lobe's extent at half its height above the wall).

    Parameters
    ----------
    gray8 : ndarray, shape (H, W), uint8
        Grayscale frame.
    valid_mask : ndarray, shape (H, W), bool
        Pixels with an estimate; only they are tested and only they form the rings.

    Returns
    -------
    spots : ndarray, shape (H, W), bool
    """
    spots = np.zeros(gray8.shape, bool)
    saturated = (gray8 >= _SATURATED_LEVEL) & valid_mask
    if not saturated.any():
        return spots
    # Everything below happens within _SPOT_RING px of a saturated pixel: only the bounding box
    # of the saturated pixels, widened by that, is labelled, dilated and searched.  The same
    # result as on the whole frame: the labels keep their raster order, the dilation sees no
    # label beyond the box (all 0 there), and the ring pixels are visited in the same order.
    height, width = gray8.shape
    left, top, box_width, box_height = cv2.boundingRect(saturated.view(np.uint8))
    box = (slice(max(top - _SPOT_RING, 0), min(top + box_height + _SPOT_RING, height)),
           slice(max(left - _SPOT_RING, 0), min(left + box_width + _SPOT_RING, width)))
    max_area = _SPOT_MAX_AREA * np.count_nonzero(valid_mask)
    spots[box] = _spots_in(np.ascontiguousarray(gray8[box]), np.ascontiguousarray(valid_mask[box]),
                           np.ascontiguousarray(saturated[box]), max_area)
    return spots


def _spots_in(gray8: np.ndarray, valid_mask: np.ndarray, saturated: np.ndarray, max_area: float) -> np.ndarray:
    """:func:`saturated_spot_mask` on contiguous arrays holding every saturated pixel and its ring."""
    spots = np.zeros(gray8.shape, bool)
    # Areas by a count over the saturated pixels: the statistics of connectedComponentsWithStats
    # cost 2 ms per 480x640 frame, the labelling alone 0.3 ms.
    count, labels = cv2.connectedComponents(saturated.view(np.uint8), connectivity=8)
    saturated_index = np.flatnonzero(saturated)
    area = np.bincount(labels.ravel()[saturated_index], minlength=count)
    small = area <= max_area
    small[0] = False
    if not small.any():
        return spots
    # Dilating the label image gives each pixel near a region that region's label (the
    # larger one where two are that close), in the smallest type that holds every label
    # exactly: uint8 dilates ~4x faster than float32.
    label_type = np.uint8 if count <= 2**8 else np.uint16 if count <= 2**16 else np.float32
    ring_side = 2 * _SPOT_RING + 1
    near_label = cv2.dilate(labels.astype(label_type), np.ones((ring_side, ring_side), np.uint8))
    ring_index = np.flatnonzero((near_label > 0) & ~saturated & valid_mask)
    ring_label = near_label.ravel()[ring_index].astype(np.intp)
    ring_value = gray8.ravel()[ring_index]
    ring_count = np.bincount(ring_label, minlength=count)
    ring_sum = np.bincount(ring_label, weights=ring_value, minlength=count)
    is_spot = small & (ring_count > 0) & (ring_sum <= _SPOT_RING_LEVEL * 255.0 * ring_count)
    if not is_spot.any():
        return spots
    spots.ravel()[saturated_index[is_spot[labels.ravel()[saturated_index]]]] = True
    # The lobe's rim: ring pixels more than halfway from their ring's mean up to saturation.
    rim_level = (ring_sum / np.maximum(ring_count, 1) + _SATURATED_LEVEL) / 2.0
    spots.ravel()[ring_index[is_spot[ring_label] & (ring_value > rim_level[ring_label])]] = True
    return spots


def highlight_window_px(config: PreprocessConfig, fx: float, shape: tuple[int, int] | None = None) -> int:
    """Side in pixels of the highlight window: ``config.highlight_window_f`` of the focal length, odd.

    At least :data:`MIN_HIGHLIGHT_WINDOW` px: below that the window's median and MAD rest on
    too few pixels (measured, at 160x120 an 11-px window lowered the near-light depth's r
    from 0.96 to 0.95 on a rendered elbow, ``tests/sfs/test_nearlight.py``).  At most the
    image's smaller side (``shape``, odd), which a nearly orthographic camera (a huge fx)
    would otherwise exceed many times over.
    """
    window = max(MIN_HIGHLIGHT_WINDOW, 2 * int(min(config.highlight_window_f * fx, 1e6) / 2.0) + 1)
    if shape is not None:
        window = min(window, max(MIN_HIGHLIGHT_WINDOW, (min(shape) - 1) | 1))
    return window


def preprocess(image: np.ndarray, config: PreprocessConfig, camera: CameraConfig, *,
               fx: float | None = None, field_mask: np.ndarray | None = None) -> Preprocessed:
    """Run the paper's preprocessing (Sec. IV) on one frame.

    Parameters
    ----------
    image : ndarray
        See :func:`to_gray` for the accepted shapes and dtypes.
    config : PreprocessConfig
        Field stop, blanking and highlight parameters.
    camera : CameraConfig
        Its ``gamma`` linearizes the brightness.
    fx : float or None
        Horizontal focal length in pixels of ``image``, which sizes the highlight window
        (a resized working image has its own, :meth:`sfs.camera.CameraConfig.working_pinhole`);
        None: ``camera``'s for an image of this size.
    field_mask : ndarray, shape (H, W), bool, or None
        The field stop's mask when the caller already has it (a kept :class:`FieldStop`);
        None: fitted to this frame if ``config.field_stop``, else all True.

    Returns
    -------
    Preprocessed

    Raises
    ------
    ImageFormatError
        For an unusable image, or a ``field_mask`` of another shape or type.
    """
    gray = image if _is_gray(image) else to_gray(image)
    if fx is None:
        fx = camera.pinhole(*gray.shape)[0]
    if field_mask is not None:
        if not (isinstance(field_mask, np.ndarray) and field_mask.dtype == bool and field_mask.shape == gray.shape):
            raise ImageFormatError(f"field_mask must be a bool array of the image's shape {gray.shape}, got "
                                   f"{getattr(field_mask, 'dtype', type(field_mask).__name__)} "
                                   f"{getattr(field_mask, 'shape', '')}; pass FieldStop.mask of this frame's size")
        field = field_mask
    elif config.field_stop:
        field = field_stop_mask(gray, threshold=config.field_stop_threshold)
    else:
        field = np.ones(gray.shape, bool)
    valid = field & (gray >= config.dark_threshold)
    gray8 = np.round(gray * 255.0).astype(np.uint8)
    # Saturated spots are left out of the window statistics, so their rims stand out there.
    spots = saturated_spot_mask(gray8, valid) if config.saturated_spots else np.zeros(gray.shape, bool)
    highlights = highlight_mask(gray8, valid & ~spots, window=highlight_window_px(config, fx, gray.shape),
                                k=config.highlight_k) | spots
    # The replacement is the nearest valid non-outlier (a blank or field-stop pixel is
    # not a measurement of the mucosa) at least _FILL_GUARD px from any outlier.
    guard_side = 2 * _FILL_GUARD + 1
    guarded = cv2.dilate(highlights.view(np.uint8), np.ones((guard_side, guard_side), np.uint8)).view(bool)
    cleaned = _nearest_fill(gray, valid & ~guarded, highlights, pad=_FILL_GUARD + 1)
    if camera.gamma != 1.0:
        # cv2.pow is ~5x faster than np.power on float32 (0.6 vs 2.7 ms per 480x640).
        brightness = cv2.pow(cleaned, camera.gamma)
    else:
        # Never hand out ``gray`` itself twice: the two fields must not share memory.
        brightness = cleaned.copy() if cleaned is gray else cleaned
    return Preprocessed(brightness=brightness.astype(np.float32, copy=False), gray=gray, field_mask=field,
                        valid_mask=valid, highlight_mask=highlights)
