"""Frame-quality gates, checked before any lumen measurement.

A frame that cannot show the lumen must not produce one: a lens covered by lit tissue is a
near-uniform grey field whose darkest tenth is noise, and an over-exposed frame has no
shading left.  Each gate reads the SFS stage's output (linear brightness, field and validity
masks) on a grid at most :data:`GRID_WIDTH` samples wide, so that its statistics mean the same
at any input and working size, and compares one statistic with one threshold of
:class:`~nav.config.NavConfig`:

``covered``
    Contrast below ``covered_contrast``: ``(p90 - p10) / (p90 + p10)`` of the brightness
    low-passed over the field (sigma 4 % of the grid width).  Inside a tube lit from the tip the
    light falls off with the square of the distance, so the walls near the tip are several times
    brighter than the far end and the contrast is 0.4-0.9; a lens pressed on lit tissue sees the
    same distance everywhere (contrast below 0.1).  The low-pass drops the sensor noise and the
    fine texture, which carry no depth structure.
``overexposed``
    The fraction of the field at or above ``saturation_level`` exceeds ``overexposed_fraction``, or
    the darkest tenth of the field is lit: its brightness (the 10th percentile of the field on the
    grid, over ``saturation_level``) exceeds ``overexposed_floor``.  With the light at the tip the
    lumen, the far end of the field, gets the inverse-square falloff of its distance and reads
    near black (rendered tuning frames and real laryngoscopy frames 0.002-0.09); raising the gain
    lifts it in proportion (gain x6: 0.24-0.44) long before half the field saturates (a scene lit
    dimly to begin with saturates only a third at gain x6, while ordinary frames near a wall
    saturate up to half).  A lens on lit tissue is as bright (0.38-0.56) but has no contrast: it is
    named ``covered``, the floor being checked after the contrast.  The floor rule also needs
    some clipping (at least ``overexposed_min_saturated`` of the field saturated): a scene whose
    lumen is not black because of how it is lit (another renderer's colon: floor 0.25, nothing
    saturated) is not over-exposed.  And the field's median must be near saturation (at least
    ``overexposed_min_level``): a gain lifts the whole field, while a light guide far from the lens
    lifts the darkest tenth of an ordinary frame without lifting its median (the fresh6 family: floor
    up to 0.34, median mostly under 0.6; gain x6 frames 0.70-1.02).
``dark``
    The fraction of the field without an estimate (blank: darker than the SFS dark threshold)
    exceeds ``dark_fraction``: nothing lit is left to read a direction from.
``blur``
    Motion blur: the sharpness along the blurriest of four directions over the sharpest (the
    blur effect of Crete et al. 2007 per direction, on the grid, away from the rim) below
    ``blur_sharpness``.  Motion smears detail along one direction and keeps it across; the ratio
    does not depend on how much texture the scene has, which an absolute sharpness does (the
    rendered mucosa is far smoother than real mucosa).  Frames with no fine detail in any
    direction (smooth shading) are not judged.  And the smear must be one direction over the
    frame: at least ``blur_agreement`` of the 3 x 3 tiles of the field (those with fine detail)
    must be blurriest along the frame's blurriest direction.  Oriented texture or shading scores a
    low ratio too, but its orientation changes across the frame: on the rendered tuning family
    (never blurred) 26 of 393 frames had a ratio of 0.45-0.65, their tiles agreeing 0.17-0.71;
    motion blur agrees 0.89-1.0 (the tests' 15 and 31 px blurs, real laryngoscopy sequences 1-2
    blurred by 21-31 px).

The gates are pure functions of the frame: the navigator's hysteresis and filter decide what
follows from a gated frame (``valid`` false, the filter coasts, no advance).  What depends on the
field mask alone (its grid, the normalized convolution's weight, the core and its neighbour pairs)
is kept for the last field mask seen, compared byte for byte, since the SFS stage keeps its field
stop from frame to frame; ``tests/nav/test_quality.py`` checks every statistic bit for bit against a
straightforward reading that recomputes everything.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from nav.config import NavConfig
from nav.fieldcache import LastField
from sfs.stats import percentiles

#: The gates' statistics are computed on a grid at most this many samples wide (INTER_AREA).
GRID_WIDTH = 160
#: Low-pass of the contrast statistic, in grid samples (4 % of the grid width).
_CONTRAST_SIGMA = 6.4
#: Field samples within this many grid samples of the rim are left out of the sharpness
#: statistic: the field stop's step is the sharpest edge of every frame, blurred or not.
_RIM_MARGIN = 3

#: Width (grid samples) of the box blur of the sharpness statistic (Crete et al. 2007 use 9 px).
_REBLUR = 9
#: Below this largest directional sharpness a frame has no fine detail to judge blur by.
_MIN_DETAIL = 0.55

#: The blur gate's direction test divides the field's core into this many tiles per side.
_BLUR_TILES = 3
#: A tile with fewer grid samples than this is not judged.
_MIN_TILE_SAMPLES = 50

#: Reason codes of a gated frame, in the order the gates are checked.
GATES = ("dark", "overexposed", "covered", "blur")


@dataclass(frozen=True, slots=True)
class FrameQuality:
    """The gates' statistics of one frame and the first gate it failed.

    Attributes
    ----------
    contrast : float
        ``(p90 - p10) / (p90 + p10)`` of the low-passed field brightness, 0..1 (NaN without field).
    saturated : float
        Fraction of the field at or above ``saturation_level``.
    floor : float
        Brightness of the darkest tenth of the field (10th percentile on the grid) over
        ``saturation_level``, at most 1 (NaN without field).
    level : float
        The field's median brightness over ``saturation_level`` (NaN without field): what the
        navigator's brightening rule and its gain-step gate compare from frame to frame.
    blank : float
        Fraction of the field without a depth estimate.
    sharpness : float
        Sharpness along the blurriest direction over the sharpest, 0..1 (NaN when the frame has
        no fine detail to judge, or failed a gate before the blur gate: it is measured for that gate alone).
    reason : str
        ``"ok"`` or the first failed gate of :data:`GATES`.
    blur_agreement : float
        Share of the frame's tiles with fine detail that are blurriest along the frame's blurriest
        direction (NaN unless the sharpness is below ``blur_sharpness``, or with fewer than 3 such tiles).
        NaN too when the frame failed a gate before the blur gate.
    clipped : float
        Fraction of the field with a colour channel clipped (``DepthResult.work_clipped_mask``;
        NaN without that mask): what the navigator's exposure-jump rule follows from frame to frame.
    upper : float
        The field's 90th percentile of brightness over ``saturation_level`` (NaN without field): with
        ``level``, what the navigator's gain-step gate compares from frame to frame.
    """

    contrast: float
    saturated: float
    floor: float
    blank: float
    sharpness: float
    reason: str
    blur_agreement: float = math.nan
    level: float = math.nan
    clipped: float = math.nan
    upper: float = math.nan

    @property
    def ok(self) -> bool:
        """True when the frame passed every gate."""
        return self.reason == "ok"


def _grid(array: np.ndarray, width: int) -> np.ndarray:
    h, w = array.shape
    if w <= width:
        return array.astype(np.float32, copy=False)
    size = (width, max(2, round(h * width / w)))
    return cv2.resize(array.astype(np.float32, copy=False), size, interpolation=cv2.INTER_AREA)


#: The four directions of the sharpness statistic: (row, column) steps.
_DIRECTIONS = ((0, 1), (1, 0), (1, 1), (1, -1))


def _line_kernel(direction: tuple[int, int]) -> np.ndarray:
    kernel = np.zeros((_REBLUR, _REBLUR), np.float32)
    centre = _REBLUR // 2
    for k in range(-centre, centre + 1):
        kernel[centre + k * direction[0], centre + k * direction[1]] = 1.0
    return kernel / kernel.sum()


_LINE_KERNELS = tuple(_line_kernel(direction) for direction in _DIRECTIONS)
_CORE_KERNEL = np.ones((2 * _RIM_MARGIN + 1,) * 2, np.uint8)


@dataclass(frozen=True, slots=True)
class _Pairs:
    """The grid's neighbour pairs along one direction: ``light[there] - light[here]``.

    ``inner`` marks the pairs (at ``here``) whose two samples are both in the core;
    ``keep`` is it over ``here`` as a bit mask (all ones or zeros per sample), which zeroes the
    other pairs' float32 bit patterns exactly (outside ``here`` there is no pair).
    """

    here: tuple[slice, slice]
    there: tuple[slice, slice]
    inner: np.ndarray
    keep: np.ndarray


class _FieldGrid:
    """What the gates derive from the field mask alone, on the grid.

    The field stop is a property of the optics (the SFS stage keeps the one it fitted), so
    consecutive frames share it: ``_field_grid`` (:class:`nav.fieldcache.LastField`) keeps the
    last one, and the gates' field statistics, the normalized convolution's weight and the
    sharpness statistic's pairs are computed once per field stop rather than per frame.
    """

    __slots__ = ("_tiles", "any_inside", "core", "denominator", "inside", "n_field", "pairs")

    def __init__(self, field_mask: np.ndarray) -> None:
        self.n_field = int(np.count_nonzero(field_mask))
        field = _grid(field_mask.astype(np.float32), GRID_WIDTH)
        self.inside = field > 0.99
        self.any_inside = bool(self.inside.any())
        # Normalized convolution: the field stop's black does not darken the samples next to it.
        weight = cv2.GaussianBlur(field, (0, 0), _CONTRAST_SIGMA)
        self.denominator = np.maximum(weight, np.float32(1e-3))[self.inside]
        self.core = cv2.erode(self.inside.astype(np.uint8), _CORE_KERNEL).astype(bool)
        h, w = field.shape
        pairs = []
        for dr, dc in _DIRECTIONS:
            c0, c1 = max(0, -dc), w - max(0, dc)
            here = (slice(0, h - dr), slice(c0, c1))
            there = (slice(dr, h), slice(c0 + dc, c1 + dc))
            inner = np.zeros((h, w), bool)
            inner[here] = self.core[here] & self.core[there]
            keep = np.where(inner[here], np.int32(-1), np.int32(0))
            pairs.append(_Pairs(here=here, there=there, inner=inner, keep=keep))
        self.pairs = tuple(pairs)
        self._tiles: list[_Tile] | None = None
        # Shared by every frame with this field: read-only, so that no caller can change them under the next one.
        for array in (self.inside, self.denominator, self.core, *(p.inner for p in pairs), *(p.keep for p in pairs)):
            array.flags.writeable = False

    def tiles(self) -> list[_Tile]:
        """The :data:`_BLUR_TILES` x :data:`_BLUR_TILES` tiles of the core with at least :data:`_MIN_TILE_SAMPLES`."""
        if self._tiles is None:
            tiles = _core_tiles(self.core)
            for _, mask in tiles:
                mask.flags.writeable = False
            self._tiles = tiles
        return self._tiles


#: The last field's grid (see :class:`_FieldGrid`).
_field_grid: LastField[_FieldGrid] = LastField(_FieldGrid)


def _sharpness_maps(light: np.ndarray, pairs: tuple[_Pairs, ...]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per direction of :data:`_DIRECTIONS`, the terms of the blur effect of Crete et al. (2007).

    Re-blurring a sharp image along a direction lowers its neighbour differences along it a lot,
    re-blurring an image already blurred along it hardly.  For each direction: the absolute
    neighbour differences ``d_F`` and their decrease under a ``_REBLUR``-sample line blur
    ``max(d_F - d_B, 0)``, on the grid (a sample and its neighbour both in the core; zero
    elsewhere), and the mask of the samples counted.  ``s_V / s_F``, their sums' ratio over a
    region, is the sharpness along that direction.
    """
    maps = []
    # Finite (no NaN or infinity in it, else the sum is not finite): then the gain's max(., 0) is OpenCV's
    # threshold to zero, the same floats in a third of the time (d_F - d_B is never -0.0: d_F is an absolute
    # difference or a zeroed one, +0.0).  numpy's maximum keeps a NaN, which OpenCV's does not.
    finite = math.isfinite(float(np.add.reduce(light, axis=None)))
    # The eight zeroed maps in one allocation: each a contiguous (h, w) block of it, summed as an array of its own.
    zeroed = np.zeros((2 * len(pairs), *light.shape), np.float32)
    for k, (kernel, pair) in enumerate(zip(_LINE_KERNELS, pairs, strict=True)):
        here, there = pair.here, pair.there
        reblurred = cv2.filter2D(light, -1, kernel, borderType=cv2.BORDER_REFLECT)
        # cv2.absdiff, cv2.bitwise_and and np.subtract write into the views of the zeroed maps: |a - b| and
        # the zeroed pairs are the same float32 values as numpy's abs and a masked assignment, in one pass each.
        d_f = zeroed[2 * k]
        d_f_here = d_f[here]
        cv2.absdiff(light[there], light[here], dst=d_f_here)
        cv2.bitwise_and(d_f_here.view(np.int32), pair.keep, dst=d_f_here.view(np.int32))
        d_b = cv2.absdiff(reblurred[there], reblurred[here])
        gain = zeroed[2 * k + 1]
        gain_here = gain[here]
        # Zero where d_F was zeroed (d_B >= 0), so no mask is needed.
        if finite:
            cv2.subtract(d_f_here, d_b, dst=gain_here)
            cv2.threshold(gain_here, 0.0, 0.0, cv2.THRESH_TOZERO, dst=gain_here)
        else:
            np.subtract(d_f_here, d_b, out=gain_here)
            np.maximum(gain_here, np.float32(0.0), out=gain_here)
        maps.append((d_f, gain, pair.inner))
    return maps


#: A tile of the core: its rectangle of the grid and the core's samples within it.
_Tile = tuple[tuple[slice, slice], np.ndarray]


def _directional_sharpness(maps: list, tile: _Tile | None = None) -> list[float]:
    """Per direction, ``s_V / s_F`` over ``tile`` (the whole core when None); 0 without differences.

    A tile's samples are gathered from its rectangle, in the order a mask over the whole grid
    gathers them (row by row), so their sums are the same floats at a fraction of the cost.
    """
    values = []
    for d_f, gain, _ in maps:
        if tile is None:
            s_f, s_v = float(np.add.reduce(d_f, axis=None)), float(np.add.reduce(gain, axis=None))
        else:
            rectangle, mask = tile
            s_f, s_v = float(np.add.reduce(d_f[rectangle][mask])), float(np.add.reduce(gain[rectangle][mask]))
        values.append(s_v / s_f if s_f > 0.0 else 0.0)
    return values


def _core_tiles(core: np.ndarray) -> list[_Tile]:
    rows, cols = np.nonzero(core)
    if rows.size == 0:
        return []
    row_edges = np.linspace(rows.min(), rows.max() + 1, _BLUR_TILES + 1).astype(int)
    col_edges = np.linspace(cols.min(), cols.max() + 1, _BLUR_TILES + 1).astype(int)
    tiles = []
    for i, j in itertools.product(range(_BLUR_TILES), repeat=2):
        rectangle = (slice(row_edges[i], row_edges[i + 1]), slice(col_edges[j], col_edges[j + 1]))
        mask = np.ascontiguousarray(core[rectangle])
        if np.count_nonzero(mask) >= _MIN_TILE_SAMPLES:
            tiles.append((rectangle, mask))
    return tiles


def _blur_agreement(maps: list, tiles: list[_Tile], blurriest: int) -> float:
    """Share of the :data:`_BLUR_TILES` x :data:`_BLUR_TILES` tiles of the core (those with fine detail)
    whose blurriest direction is the frame's ``blurriest``; NaN when fewer than 3 tiles have detail.

    A moving scope smears the whole frame along one direction, so every tile is blurriest along
    it; texture or shading that is merely oriented (vessel-like lines, the tube's wall contours)
    changes its orientation across the frame.
    """
    agree, judged = 0, 0
    for tile in tiles:
        values = _directional_sharpness(maps, tile)
        if max(values) < _MIN_DETAIL:
            continue
        judged += 1
        agree += int(np.argmin(values)) == blurriest
    return agree / judged if judged >= 3 else math.nan


def frame_quality(brightness: np.ndarray, field_mask: np.ndarray, valid_mask: np.ndarray, *,
                  config: NavConfig, clipped_mask: np.ndarray | None = None) -> FrameQuality:
    """Measure one frame against the quality gates (see the module docstring).

    Parameters
    ----------
    brightness : ndarray, shape (H, W), float
        Linear brightness 0..1 (``DepthResult.brightness``).
    field_mask, valid_mask : ndarray, shape (H, W), bool
        The endoscope's field of view; the pixels with a depth estimate.
    config : NavConfig
        ``saturation_level``, ``covered_contrast``, ``overexposed_fraction``, ``overexposed_floor``,
        ``overexposed_min_saturated``, ``overexposed_min_level``, ``dark_fraction``
        and ``blur_sharpness`` are used.
    clipped_mask : ndarray, shape (H, W), bool, or None
        Pixels with a colour channel clipped; only measured (``FrameQuality.clipped``).

    Returns
    -------
    FrameQuality
    """
    grid = _field_grid(field_mask)
    n_field = grid.n_field
    if n_field == 0:
        return FrameQuality(contrast=math.nan, saturated=0.0, floor=math.nan, blank=1.0, sharpness=math.nan,
                            reason="dark")
    # cv2.copyTo: np.where(field_mask, brightness, 0) in a third of its time.
    in_field = cv2.copyTo(brightness, field_mask.view(np.uint8))
    if config.saturation_level > 0.0:
        # The field's samples at or above a positive level are in_field's (its zeros outside the field are not).
        n_saturated = np.count_nonzero(in_field >= config.saturation_level)
    else:
        n_saturated = np.count_nonzero((brightness >= config.saturation_level) & field_mask)
    saturated = float(n_saturated) / n_field
    # The field's samples without an estimate: the field's count less those with one.
    blank = float(n_field - np.count_nonzero(field_mask & valid_mask)) / n_field
    clipped = math.nan if clipped_mask is None else float(np.count_nonzero(field_mask & clipped_mask)) / n_field

    light = _grid(in_field, GRID_WIDTH)
    inside = grid.inside
    if grid.any_inside:
        smooth = cv2.GaussianBlur(light, (0, 0), _CONTRAST_SIGMA)[inside] / grid.denominator
        low, high = (float(v) for v in percentiles(smooth, (10, 90)))
        # Not the low-passed brightness: the low-pass would lift a small, far lumen by its bright surround.
        floor, level, upper = (float(v) / config.saturation_level for v in percentiles(light[inside], (10, 50, 90)))
    else:
        low, high, floor, level, upper = 0.0, 0.0, math.nan, math.nan, math.nan
    contrast = (high - low) / (high + low) if high + low > 0.0 else 0.0
    floor = min(1.0, floor)

    if blank > config.dark_fraction:
        reason = "dark"
    elif saturated > config.overexposed_fraction:
        reason = "overexposed"
    elif contrast < config.covered_contrast:
        reason = "covered"
    elif (floor > config.overexposed_floor and saturated >= config.overexposed_min_saturated
          and level >= config.overexposed_min_level):
        reason = "overexposed"
    else:
        reason = "ok"
    sharpness = agreement = math.nan
    # The blur statistic is read by the blur gate alone, the last one: a frame an earlier gate failed is not
    # measured for it (its four line blurs and eight maps are ~0.4 ms a frame).
    if reason == "ok":
        maps = _sharpness_maps(light, grid.pairs)
        directional = _directional_sharpness(maps)
        # A frame without fine detail in any direction (smooth shading) says nothing about blur.
        sharpness = min(directional) / max(directional) if max(directional) >= _MIN_DETAIL else math.nan
        if math.isfinite(sharpness) and sharpness < config.blur_sharpness:
            agreement = _blur_agreement(maps, grid.tiles(), int(np.argmin(directional)))
            if not agreement < config.blur_agreement:
                reason = "blur"
    return FrameQuality(contrast=contrast, saturated=saturated, floor=floor, blank=blank, sharpness=sharpness,
                        reason=reason, blur_agreement=agreement, level=level, clipped=clipped, upper=upper)
