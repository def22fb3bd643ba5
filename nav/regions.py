"""Candidate lumen regions from the lumen score map, and the choice among them.

A percentile centroid falls between two dark regions, or on a dark band at the edge (a
laryngoscope blade's shadow), a dark instrument, or half of an opening that runs out of the
frame.  Here the lumen is a *region*: the score map (:mod:`nav.features`: the ranks of ray
distance and darkness, 0..1) is thresholded at a few levels, each level's connected components
are candidates, and each candidate is scored by

* its mean lumen score ``s`` (deep and dark), raised to :data:`SCORE_POWER`;
* its compactness ``c`` (:func:`compactness`: 1 for a disc up to aspect 2, so also for a half
  disc, an opening the rim cuts through its middle; near 0 for a band);
* its area share ``a`` of the field, raised to :data:`AREA_POWER` (larger openings are surer);
* its rim contact: the share ``r`` of the region's outline on the field's rim.  A band along the
  rim (contact and elongation together) is the classic shadow false positive, so the score is
  multiplied by ``1 - RIM_PENALTY * r * (1 - c)``;
* its continuity with the lumen tracked so far (the filter's prediction ``prior``): the score is
  multiplied by ``1 + CONTINUITY_GAIN * exp(-d^2 / (2 CONTINUITY_RADIUS^2))``, d the distance of
  the region's centroid from the prior (normalized image units).

The chosen region is the best, and its lumen point the mean of the score-weighted centroids of
its parts in the top two levels (its cores: the levels choose the region, the cores locate the
far end in it, :data:`CORE_LEVELS`);
the runner-up is the best candidate that does not overlap it
(the levels nest, so a region's own larger or smaller versions are not rivals).  The margin is
``1 - runner_up / best`` (1 without a rival).  A chosen region whose rim contact is at least
:data:`AT_RIM_CONTACT` points out of the field: its lumen point is where the ray from the image centre through its
centroid leaves the field (the steering points at the rim in the region's direction), not the
centroid, which lies inward of the true lumen.

Before the levels, the top level's components that hug the rim (a thin band along it, the shadow of
a laryngoscope blade at the frame's edge: :data:`BAND_HUG`) are taken out of the candidates.  So are those
on a round field stop's rim that are mostly blank and hug it closer than ``NavConfig.rim_shadow_hug``
(``NavConfig.rim_shadow_blank``): a near-black blade shadow, however short and thick; a lumen in view is dim,
not blank.

**An opening cut by the frame's edge** (``NavConfig.rim_opening``): a candidate on the frame's edge (at
least :data:`BAND_RIM` of its outline; :func:`_frame_edge`), convex, not mostly blank
(:data:`OPENING_MAX_BLANK`) and near black against its own border (the median brightness of the field
samples within ``rim_opening_ring`` grid samples outside it at least ``rim_opening_contrast`` times its
own) is a far opening running out of the view, not a dark patch on a near wall, whatever the shape of
the sliver the edge leaves of it.  It is judged as the opening it is part of: compact (1, so no
rim penalty either), and at least as large as the disc on its chord along the rim (an opening is at
least as wide as the stretch of the rim it crosses); and it is no rim band.

These weights were chosen on the tuning split only (rendered tuning family and vocalfolds
sequences 1-2; benchmarks/bench_nav.py prints both splits).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from nav import reductions
from nav.fieldcache import LastField

#: Score levels, in multiples of ``NavConfig.deep_fraction``: the candidates are the components of
#: these top fractions of the field's score.
LEVELS = (1.0, 2.0, 4.0)
#: Candidates smaller than this share of the field are noise.
MIN_AREA = 0.004
SCORE_POWER = 4.0
AREA_POWER = 0.5
RIM_PENALTY = 0.8
CONTINUITY_GAIN = 0.5
CONTINUITY_RADIUS = 0.3
#: The lumen point is the mean of the score-weighted centroids of the chosen region's parts in the
#: top this-many levels (its cores).  The top level's alone (1) leans past the true lumen to the far
#: wall, more eccentric than the lumen on the rendered tuning family (a 33-degree swing read as 51), so
#: its swings overshoot.  2, chosen on the tuning split (bench_nav tuning family, raw point median / p90
#: deg and excess jitter deg/frame, then vocalfolds sequences 1-2 hit rate / median angle deg):
#: 1 gives 6.7 / 12.0, 0.57 and 1.00 / 7.9; 2 gives 6.9 / 11.3, 0.48 and 1.00 / 6.6 (steering 7.0 / 12.3,
#: 0.64 -> 7.0 / 11.7, 0.56); the second level's centroid alone 7.7 / 11.5, 0.41 and 1.00 / 7.7.
CORE_LEVELS = 2
#: A component of the top level touching the rim on at least BAND_RIM of its outline whose mean
#: distance to the rim is below BAND_HUG of its equivalent radius ``sqrt(area / pi)`` hugs the rim: a
#: band (a blade's shadow), removed from the candidates.  A half disc cut by the rim scores
#: ``(4 / (3 pi)) sqrt(2) = 0.6``, a band of length L over thickness t ``0.5 sqrt(pi t / L)`` (0.44 at
#: L = 4 t); the rendered tuning family's rim-touching components score 0.59 and up (5th percentile),
#: the shadow-merged ones of bench_nav's tuning-occluded family 0.28-0.36 (lower quartile).  It must
#: also be elongated, compactness below BAND_COMPACT (aspect above about 2.7): a quarter disc in a
#: corner of a frame without a field stop hugs its two edges as closely and is an opening running out
#: of the frame.  On the tuning split (bench_nav): tuning-occluded raw point on an occluder 183 -> 72 of
#: 393 in-view frames, p90 25.5 -> 20.9 deg; the tuning family and vocalfolds 1-2 unchanged (BAND_HUG
#: 0.5: 55 of 393, steering median 7.7 -> 8.0).  The price: an opening of which less than about 0.4
#: of its diameter is in view, stretched along the rim, reads as a band.
BAND_HUG = 0.45
BAND_RIM = 0.2
BAND_COMPACT = 0.75
#: The frame's edge cuts the view where the field runs along the grid's border for at least this share of the
#: side (:func:`_frame_edge`): a round field stop inscribed in the frame touches the border over 15 of 160 grid
#: samples (0.09: bench_nav's rendered families, 320 x 240 with the stop's radius half the height).
EDGE_RUN = 0.25
#: An opening cut by the frame's edge (``NavConfig.rim_opening``) is near black, not black: its far walls send a
#: little light back (patient 1 sequence 4's glottis slivers: median linear brightness 0.008-0.034, none of them
#: blank).  A candidate with more than this share of its samples blank (no light came back at all: the outside of
#: a field stop the SFS stage's fit missed, a black occluder; rendered fresh5, seen) shows nothing of what is there.
OPENING_MAX_BLANK = 0.5
#: The ring round a blank rim component in which ``NavConfig.rim_shadow_blank`` looks for light, in grid samples
#: (``NavConfig.rim_opening_ring``'s width: 2.5 % of the width at most 160 samples across).
SHADOW_RING = 4
#: A region with at least this share of its outline on the rim leaves the view.
AT_RIM_CONTACT = 0.5
#: Outlines are simplified to at most this many points.
MAX_OUTLINE = 32
#: A region elongated up to this aspect ratio (as an ellipse) still counts as fully compact.
COMPACT_ASPECT = 2.0


@dataclass(frozen=True, slots=True)
class Region:
    """One candidate region, in normalized image coordinates.

    Attributes
    ----------
    x, y : float
        Lumen point: the centroid, or when ``at_rim`` the point where the ray from the image centre
        through the centroid leaves the field.
    centroid_x, centroid_y : float
        Centroid of the region, weighted by the score above its level's threshold.
    area : float
        Share of the field, 0..1.
    mean_score, compactness, rim_contact : float
        The terms of its score (see the module docstring), each 0..1.
    score : float
        The combined score.
    at_rim : bool
        Rim contact at least :data:`AT_RIM_CONTACT`.
    outline : tuple of (x, y)
        The outer outline, at most :data:`MAX_OUTLINE` points; traced for the chosen region only
        (empty for the others).
    mask : ndarray, shape (h, w), bool
        The region on the grid it was found on.
    """

    x: float
    y: float
    centroid_x: float
    centroid_y: float
    area: float
    mean_score: float
    compactness: float
    rim_contact: float
    score: float
    at_rim: bool
    outline: tuple[tuple[float, float], ...]
    mask: np.ndarray


@dataclass(frozen=True, slots=True)
class RegionChoice:
    """The chosen region, its runner-up, the margin between them, and the compactness of its core.

    The core is the part of the chosen region in the top level (``deep_fraction``): a band along
    a wall stays a thin band there even when a lower level widens it into a compact patch.
    """

    best: Region | None
    runner_up: Region | None
    margin: float
    core_compactness: float = 0.0
    #: The component labels of the widest level (the last of :data:`LEVELS`; 0 outside them), or None
    #: with no choice.  The levels nest: the chosen region lies in one of its components.
    widest: np.ndarray | None = None
    #: Whether the held region (``find_regions``'s ``held``) was kept over a higher-scoring rival.
    held_over: bool = False


def compactness(xs: np.ndarray, ys: np.ndarray, cell_area: float) -> float:
    """1 for a disc (up to aspect :data:`COMPACT_ASPECT`), falling as the region stretches into a band.

    For a uniform ellipse of area A and major-axis variance l, ``A / (4 pi l)`` is its minor
    over major axis ratio; a band along a wall scores near 0.
    """
    n = xs.size
    if n < 3:
        return 0.0
    # The sum over n is np.mean's own arithmetic (numpy's _mean: the sum, then a true division by the count);
    # np.add.reduce is the sum without ndarray.sum's wrapper.
    dx, dy = xs - np.add.reduce(xs) / n, ys - np.add.reduce(ys) / n
    var_x, var_y, cov_xy = float(dx @ dx) / (n - 1), float(dy @ dy) / (n - 1), float(dx @ dy) / (n - 1)
    largest_variance = 0.5 * (var_x + var_y) + math.hypot(0.5 * (var_x - var_y), cov_xy)
    if largest_variance <= 0.0:
        return 0.0
    ratio = n * cell_area / (4.0 * math.pi * largest_variance)
    return min(1.0, COMPACT_ASPECT * ratio)


def _normalized(cols: np.ndarray, rows: np.ndarray, stride: int, shape: tuple[int, int]) -> tuple:
    h, w = shape
    return (cols * stride - (w - 1) / 2.0) / (w / 2.0), (rows * stride - (h - 1) / 2.0) / (h / 2.0)


def _outline(mask: np.ndarray, stride: int, shape: tuple[int, int]) -> tuple[tuple[float, float], ...]:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return ()
    contour = max(contours, key=cv2.contourArea)
    epsilon = 0.5
    while len(contour) > MAX_OUTLINE:
        contour = cv2.approxPolyDP(contour, epsilon, closed=True)
        epsilon *= 1.5
    points = contour.reshape(-1, 2).astype(np.float64)
    xs, ys = _normalized(points[:, 0], points[:, 1], stride, shape)
    return tuple(zip(xs.tolist(), ys.tolist(), strict=True))


class _FieldGeometry:
    """What the regions derive from the field on the grid alone: its size, its rim, the distance to its outside.

    The SFS stage keeps its field stop from frame to frame, so ``_field_geometry``
    (:class:`nav.fieldcache.LastField`) keeps the last one, and the rim's dilation and the
    distance transform are computed once per field stop rather than per frame.
    """

    __slots__ = ("_field", "_rim_distance", "edge", "n_field", "rim", "rim_index")

    def __init__(self, field: np.ndarray) -> None:
        self._field = field.copy()
        self.n_field = int(np.count_nonzero(field))
        # The rim: field samples next to the outside of the field, or on the grid's border.
        padded = np.pad(field, 1, constant_values=False)
        near_outside = cv2.dilate((~padded).astype(np.uint8), np.ones((3, 3), np.uint8))[1:-1, 1:-1].astype(bool)
        self.rim = field & near_outside
        self.rim.flags.writeable = False
        self.rim_index = np.flatnonzero(self.rim)
        self.rim_index.flags.writeable = False
        self.edge = _frame_edge(field)
        self.edge.flags.writeable = False
        self._rim_distance: np.ndarray | None = None

    def rim_distance(self) -> np.ndarray:
        """Per grid sample, the distance to the nearest sample outside the field (or off the grid)."""
        if self._rim_distance is None:
            distance = cv2.distanceTransform(np.pad(self._field, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
            distance.flags.writeable = False
            self._rim_distance = distance
        return self._rim_distance


def _frame_edge(field: np.ndarray) -> np.ndarray:
    """The frame's edge where it cuts the view: the field samples on the grid's border in straight runs along it of
    at least :data:`EDGE_RUN` of that side (the whole border without a field stop; the top and bottom of a stop
    wider than the frame; nothing of a round stop inside the frame, which meets the border at a point if at all)."""
    edge = np.zeros(field.shape, bool)
    for index in ((0, slice(None)), (-1, slice(None)), (slice(None), 0), (slice(None), -1)):
        line = field[index]
        # The runs of the field along this side: their starts and ends from the steps of the padded line.
        steps = np.diff(np.concatenate(([0], line.view(np.uint8), [0])).astype(np.int8))
        starts, ends = (steps == 1).nonzero()[0], (steps == -1).nonzero()[0]
        on_side = np.zeros(line.size, bool)
        for start, end in zip(starts, ends, strict=True):
            if end - start >= EDGE_RUN * line.size:
                on_side[start:end] = True
        edge[index] |= on_side
    return edge


#: The last field's geometry (see :class:`_FieldGeometry`).
_field_geometry: LastField[_FieldGeometry] = LastField(_FieldGeometry)


@functools.lru_cache(maxsize=4)
def _coordinates(grid_shape: tuple[int, int], stride: int, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Per grid sample: its normalized x and y (:func:`_normalized`), its column and row times ``stride``
    and its column and row (float64), each the same float a sample's own computation gives; and the
    first four stacked, shape (4, h, w)."""
    gh, gw = grid_shape
    cols, rows = np.arange(gw), np.arange(gh)
    xs, ys = _normalized(cols, rows, stride, shape)
    per_column = (xs, cols * float(stride), cols.astype(np.float64))
    per_row = (ys, rows * float(stride), rows.astype(np.float64))
    grids = []
    for column, row in zip(per_column, per_row, strict=True):
        grids += [np.ascontiguousarray(np.broadcast_to(column, grid_shape)),
                  np.ascontiguousarray(np.broadcast_to(row[:, None], grid_shape))]
    # The first four stacked: one gather reads them all for a region (its rows contiguous, in that order).
    stacked = np.stack(grids[:4])
    x, y, col_scaled, row_scaled, col, row = grids
    for grid in (*grids, stacked):
        grid.flags.writeable = False
    return x, y, col_scaled, row_scaled, col, row, stacked


@dataclass(frozen=True, slots=True)
class _Level:
    """One level's components: ``connectedComponentsWithStats`` of its samples, and per label the samples
    on the rim and the interior samples (all eight neighbours in the level, hence in the same component)."""

    labels: np.ndarray
    stats: np.ndarray
    rim_count: np.ndarray
    interior_count: np.ndarray

    @classmethod
    def of(cls, top: np.ndarray, rim_index: np.ndarray) -> _Level:
        # BBDT: the labels of OpenCV's default (Spaghetti, also a 2 x 2 block scan), with the statistics in
        # about a third of its time on these grids (tests/nav/test_regions_equivalence.py checks the labels).
        n_labels, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(top.view(np.uint8), 8, cv2.CV_32S,
                                                                                   cv2.CCL_BBDT)
        # Outside the grid counts as outside the level (erode's default border would keep the samples
        # on the grid's edge inside, and a frame without a field stop has its rim there).
        interior = cv2.erode(top.view(np.uint8), _SQUARE, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        interior_count = np.bincount(labels[interior.view(bool)], minlength=n_labels)
        # The rim samples on the components' outlines: all of them when the level lies in the field (a
        # rim sample has a neighbour outside it, or off the grid), so the mask only guards other callers.
        rim_labels = labels.ravel()[rim_index]
        rim_count = np.bincount(rim_labels[interior.ravel()[rim_index] == 0], minlength=n_labels)
        return cls(labels=labels, stats=stats, rim_count=rim_count, interior_count=interior_count)

    def rim_contact(self, label: int) -> float:
        """The share of the component's outline (its samples that are not interior) on the rim."""
        n_boundary = int(self.stats[label, cv2.CC_STAT_AREA] - self.interior_count[label])
        return float(self.rim_count[label]) / max(1, n_boundary)


_SQUARE = np.ones((3, 3), np.uint8)


def _box(stat: np.ndarray) -> tuple[slice, slice]:
    """A component's bounding box (``connectedComponentsWithStats``' row of it) as slices of the grid."""
    left, top = int(stat[cv2.CC_STAT_LEFT]), int(stat[cv2.CC_STAT_TOP])
    return slice(top, top + int(stat[cv2.CC_STAT_HEIGHT])), slice(left, left + int(stat[cv2.CC_STAT_WIDTH]))


def _order_statistics(ranked: np.ndarray, kth: list[int], placed: tuple[int, np.ndarray] | None = None) -> list:
    """``np.partition(ranked, kth)[k]`` for each ``k`` of ``kth`` (non-increasing): the same values.

    One single-``kth`` partition per level, each on the part below the previous one (numpy's
    ``partition`` with several ``kth`` at once takes several times as long; :func:`sfs.stats.percentiles`).
    An order statistic is one value whichever way it is found.  ``placed``: ``(k, np.partition(ranked, k))``
    already at hand.
    """
    values, part, previous, value = [], ranked, None, None
    if placed is not None and kth and kth[0] == placed[0]:
        previous, part, value = placed[0], placed[1][:placed[0]], placed[1][placed[0]]
    for k in kth:
        if k != previous:
            # The k-th of the whole is the k-th of the part below a higher one.
            placed = reductions.partitioned(part if previous is not None and k < previous else ranked, k)
            value = placed[k]
            part, previous = placed[:k], k
        values.append(value)
    return values


@dataclass(frozen=True, slots=True)
class RimOpening:
    """The evidence of an opening cut by the rim (``NavConfig.rim_opening``; see the module docstring).

    Attributes
    ----------
    brightness : ndarray, shape (h, w), float
        Linear brightness on the score's grid.
    contrast : float
        The least ratio of the border's median brightness to the candidate's (``rim_opening_contrast``).
    ring : int
        The border's width in grid samples (``rim_opening_ring``).
    solidity : float
        The least area over convex hull's area (:func:`hull_solidity`, ``rim_opening_solidity``).
    blank : ndarray, shape (h, w), bool, or None
        The field's samples with no estimate (no light came back); a candidate more than
        :data:`OPENING_MAX_BLANK` of them is black, not near black (None: no sample is blank).
    """

    brightness: np.ndarray
    contrast: float
    ring: int
    solidity: float = 0.0
    blank: np.ndarray | None = None

    def near_black(self, inside: np.ndarray, top: int, left: int, field: np.ndarray) -> bool:
        """Whether the samples ``inside`` (a bool array whose corner is the grid sample (top, left)) are near
        black against their border: the field samples within ``ring`` outside them, in a box ``ring`` wider."""
        ring = self.ring
        rows, cols = field.shape
        r0, c0 = max(0, top - ring), max(0, left - ring)
        r1, c1 = min(rows, top + inside.shape[0] + ring), min(cols, left + inside.shape[1] + ring)
        region = np.zeros((r1 - r0, c1 - c0), bool)
        region[top - r0:top - r0 + inside.shape[0], left - c0:left - c0 + inside.shape[1]] = inside
        size = 2 * ring + 1
        grown = cv2.dilate(region.view(np.uint8), np.ones((size, size), np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=0).view(bool)
        box = (slice(r0, r1), slice(c0, c1))
        border = grown & ~region & field[box]
        if not border.any() or not region.any():
            return False
        if self.blank is not None and np.count_nonzero(self.blank[box] & region) > OPENING_MAX_BLANK * np.count_nonzero(
                region):
            return False
        brightness = self.brightness[box]
        own = float(np.median(brightness[region]))
        return float(np.median(brightness[border])) >= self.contrast * max(own, 1e-4)


def find_regions(score: np.ndarray, candidates: np.ndarray, field: np.ndarray, *, stride: int,
                 shape: tuple[int, int], prior: tuple[float, float] | None, deep_fraction: float,
                 held: tuple[float, float] | None = None, hold_margin: float = 0.0,
                 hold_radius: float = 0.0, opening: RimOpening | None = None,
                 shadow_blank: np.ndarray | None = None, shadow_hug: float = 0.0,
                 shadow_brightness: np.ndarray | None = None, shadow_border: float = 0.0) -> RegionChoice:
    """Candidate regions of the score map and the choice among them (see the module docstring).

    Parameters
    ----------
    score : ndarray, shape (h, w), float
        Lumen score 0..1 on the feature grid.
    candidates : ndarray, shape (h, w), bool
        Grid samples that may belong to the lumen (usable or blank, inside the field).
    field : ndarray, shape (h, w), bool
        The field of view on the grid.
    stride : int
        Grid stride in full-resolution pixels.
    shape : tuple of 2 ints
        Full-resolution image shape (H, W).
    prior : tuple of 2 floats or None
        The tracked lumen position (normalized), or None.
    deep_fraction : float
        The smallest level (``NavConfig.deep_fraction``); the others are its :data:`LEVELS` multiples.
    held : tuple of 2 floats or None
        The centroid of the region chosen on the last frame (normalized), or None: the best region whose
        centroid lies within ``hold_radius`` of it is kept over a rival far from it unless the rival's
        score is more than ``1 / (1 - hold_margin)`` times its own (``NavConfig.region_hold``).
    hold_margin, hold_radius : float
        See ``held``; ``hold_margin`` 0 keeps nothing.
    opening : RimOpening or None
        The evidence of an opening cut by the rim (``NavConfig.rim_opening``), or None: no candidate is
        judged as one.
    shadow_blank : ndarray, shape (h, w), bool, or None
        The field's blank samples (no light came back) for ``NavConfig.rim_shadow_blank``: a top-level
        component at a round field stop, more than :data:`OPENING_MAX_BLANK` of it blank and hugging the rim
        closer than ``shadow_hug``, and black round it too (the median of ``shadow_brightness`` over the field
        samples within :data:`SHADOW_RING` outside it under ``shadow_border`` times the field's median), is a blade's
        shadow whatever its compactness.  None: the rule is off.
    shadow_hug, shadow_border : float
        See ``shadow_blank``.
    shadow_brightness : ndarray, shape (h, w), float, or None
        Linear brightness on the grid, for ``shadow_blank``; None: the rule is off.

    Returns
    -------
    RegionChoice
    """
    geometry = _field_geometry(field)
    n_field = geometry.n_field
    if n_field == 0 or np.count_nonzero(candidates) == 0:  # np.any's wrapper and reduction cost ~4x a count
        return RegionChoice(best=None, runner_up=None, margin=math.nan)
    # The top level of all candidates, labelled once: its components that hug the rim are a blade's
    # shadow, not an opening, and their samples are no candidates (_rim_bands); without such a band it
    # is also the first of the levels below, the same samples at the same threshold.
    ranked = score[candidates]
    k_top = ranked.size - max(1, math.ceil(min(1.0, deep_fraction) * ranked.size))
    placed = reductions.partitioned(ranked, k_top)
    threshold = placed[k_top]
    top = candidates & (score >= threshold)
    labelled = _Level.of(top, geometry.rim_index)
    shadow = None
    if shadow_blank is not None and shadow_brightness is not None:
        shadow = _BlankShadow(blank=shadow_blank, brightness=shadow_brightness, hug=shadow_hug, border=shadow_border)
    bands = _rim_bands(labelled, geometry, field, opening, shadow)
    if bands is not None:
        candidates = candidates & ~bands
        ranked = score[candidates]
        if ranked.size == 0:
            return RegionChoice(best=None, runner_up=None, margin=math.nan)
    regions: list[Region] = []
    # Each region's level: two components of one level never overlap.
    region_levels: list[int] = []
    # The top levels' samples and thresholds: the cores that locate the lumen in the chosen region.
    cores: list[tuple[np.ndarray, float]] = []
    # Each level's threshold is the score ranked n_top from the top.
    kth = [ranked.size - max(1, math.ceil(min(1.0, level * deep_fraction) * ranked.size)) for level in LEVELS]
    thresholds = _order_statistics(ranked, kth, None if bands is not None else (k_top, placed))
    min_area = max(3, MIN_AREA * n_field)
    coordinates = _coordinates(score.shape, stride, shape)
    for level, threshold in enumerate(thresholds):
        if level > 0 or bands is not None:
            top = candidates & (score >= threshold)
            labelled = _Level.of(top, geometry.rim_index)
        if len(cores) < CORE_LEVELS:
            cores.append((top, float(threshold)))
        areas = labelled.stats[:, cv2.CC_STAT_AREA]
        for label in (areas[1:] >= min_area).nonzero()[0] + 1:
            regions.append(_region(labelled, int(label), score, field, coordinates, stride=stride, shape=shape,
                                   n_field=n_field, prior=prior, threshold=float(threshold),
                                   opening=opening, edge=geometry.edge))
            region_levels.append(level)
    if not regions:
        return RegionChoice(best=None, runner_up=None, margin=math.nan)
    # regions.sort(key=score, reverse=True), with each region's level: the same stable order.
    order = sorted(range(len(regions)), key=lambda i: regions[i].score, reverse=True)
    held_over = False
    if held is not None and hold_margin > 0.0:
        # The held region stays unless a rival beats it clearly (NavConfig.region_hold).
        def near(i: int) -> bool:
            return math.hypot(regions[i].centroid_x - held[0], regions[i].centroid_y - held[1]) <= hold_radius
        if not near(order[0]):
            kept = next((i for i in order[1:] if near(i)), None)
            if kept is not None and regions[kept].score >= (1.0 - hold_margin) * regions[order[0]].score:
                order.remove(kept)
                order.insert(0, kept)
                held_over = True
    best, best_level = regions[order[0]], region_levels[order[0]]
    runner_up = next((regions[i] for i in order[1:] if region_levels[i] == best_level
                      or np.count_nonzero(regions[i].mask & best.mask) == 0), None)
    # A held region may score under its runner-up: the margin is between the two, whichever leads.
    high = None if runner_up is None else max(best.score, runner_up.score)
    margin = 1.0 if runner_up is None else 1.0 - min(best.score, runner_up.score) / high if high > 0.0 else 0.0
    # The levels choose the region; its cores locate the lumen in it.  A wide level's centroid
    # sits in the middle of the whole dark opening, short of its far end (where the tube bends
    # away), by a quarter of the half height on the rendered elbow recordings; the top level's
    # alone sits beyond it, on the far wall (see CORE_LEVELS).
    points = []
    flat_score = score.ravel()
    # A core's samples in row-major order, their normalized coordinates and (the top core's, for its
    # compactness) their scaled columns and rows in one np.take of the coordinate grids (_region's way).
    stacked = coordinates[-1].reshape(4, -1)
    top_core = None
    for core, threshold in cores:
        core_index = (core & best.mask).ravel().nonzero()[0]
        if top_core is None:
            top_core = stacked.take(core_index, axis=1)
            xs, ys = top_core[0], top_core[1]
        else:
            xs, ys = stacked[:2].take(core_index, axis=1)
        if core_index.size:
            weight = flat_score[core_index].astype(np.float64) - threshold + 1e-6
            total = np.add.reduce(weight)
            points.append((float(xs @ weight / total), float(ys @ weight / total)))
    x, y = best.x, best.y
    if points:
        x, y = reductions.mean_of_few([p[0] for p in points]), reductions.mean_of_few([p[1] for p in points])
        if best.at_rim:
            x, y = _rim_point(field, x, y, stride=stride, shape=shape)
    # dataclasses.replace(best, x=x, y=y, outline=...) without its generic field walk.
    best = Region(x=x, y=y, centroid_x=best.centroid_x, centroid_y=best.centroid_y, area=best.area,
                  mean_score=best.mean_score, compactness=best.compactness, rim_contact=best.rim_contact,
                  score=best.score, at_rim=best.at_rim, outline=_outline(best.mask, stride, shape), mask=best.mask)
    core_compactness = compactness(top_core[2], top_core[3], float(stride**2))
    return RegionChoice(best=best, runner_up=runner_up, margin=float(margin), core_compactness=core_compactness,
                        widest=labelled.labels, held_over=held_over)


def _rim_bands(level: _Level, geometry: _FieldGeometry, field: np.ndarray,
               opening: RimOpening | None = None, shadow: _BlankShadow | None = None) -> np.ndarray | None:
    """Samples of the top level's components that hug the field's rim (:data:`BAND_HUG`): a blade's shadow.

    None when no component is a band.  A component near black against its border (``opening``) is an
    opening cut by the rim, no band.  A component off the frame's edge (a round field stop), mostly blank, black
    round it and hugging the rim (``shadow``, :meth:`_BlankShadow.takes`) is a blade's shadow however short and
    thick (``NavConfig.rim_shadow_blank``).  Each component is read inside its
    bounding box: outside it lies none of it, and inside it its samples come in the same row-major order as on the
    whole grid.
    """
    # Only components with a sample on the rim can touch it (such a sample is on their boundary).
    touching = level.rim_count[1:].nonzero()[0] + 1
    if touching.size == 0:
        return None
    rim_distance = geometry.rim_distance()
    bands = None
    for label in touching:
        if level.rim_contact(label) < BAND_RIM:
            continue  # from the counts alone: not a band, whatever its distance to the rim
        stat = level.stats[label]
        box = _box(stat)
        inside = level.labels[box] == label
        n = int(stat[cv2.CC_STAT_AREA])
        hug = float(reductions.mean(rim_distance[box][inside])) / math.sqrt(n / math.pi)
        if shadow is not None and hug < shadow.hug and shadow.takes(inside, box, field, geometry.edge):
            if bands is None:
                bands = np.zeros(level.labels.shape, bool)
            bands[box] |= inside
            continue
        if hug < BAND_HUG:
            _, _, _, _, col, row, _ = _coordinates(level.labels.shape, 1, level.labels.shape)
            # Elongated too (BAND_COMPACT): a quarter disc in a corner hugs its two edges as closely.
            if compactness(col[box][inside], row[box][inside], 1.0) < BAND_COMPACT:
                if _opening_chord(level, label, box, inside, field, geometry.edge, opening) is not None:
                    continue  # an opening the frame's edge cuts, not a shadow along it
                if bands is None:
                    bands = np.zeros(level.labels.shape, bool)
                bands[box] |= inside
    return bands


@dataclass(slots=True)
class _BlankShadow:
    """A near-black blade shadow on a round field stop's rim (``NavConfig.rim_shadow_blank``).

    An airway in view, however far, fades into its blackness: the walls leading into it are dim but lit, so the
    samples round its blank core send light back.  A blade in front of the light casts a multiplicative shadow, and
    a near-black one (fresh15's clip 10701: the image times 0.005) leaves no light over all of it, so the deepest
    part of it the score picks out is black and so is the ring round it.  At the frame's edge a black sliver may be
    the part of an opening the frame cuts, which ``NavConfig.rim_opening`` judges instead.
    """

    blank: np.ndarray
    brightness: np.ndarray
    hug: float
    border: float
    _field_median: float | None = None

    def takes(self, inside: np.ndarray, box: tuple[slice, slice], field: np.ndarray, edge: np.ndarray) -> bool:
        """Whether the rim component ``inside`` (its bounding box ``box`` on the grid) is such a shadow: none of it
        on the frame's edge, more than :data:`OPENING_MAX_BLANK` of it blank, and the median brightness of the
        field samples within :data:`SHADOW_RING` outside it under ``border`` times the field's median."""
        if np.count_nonzero(inside & edge[box]):
            return False
        if np.count_nonzero(self.blank[box] & inside) <= OPENING_MAX_BLANK * np.count_nonzero(inside):
            return False
        rows, cols = field.shape
        r0, c0 = max(0, box[0].start - SHADOW_RING), max(0, box[1].start - SHADOW_RING)
        r1, c1 = min(rows, box[0].stop + SHADOW_RING), min(cols, box[1].stop + SHADOW_RING)
        region = np.zeros((r1 - r0, c1 - c0), bool)
        region[box[0].start - r0:box[0].stop - r0, box[1].start - c0:box[1].stop - c0] = inside
        size = 2 * SHADOW_RING + 1
        grown = cv2.dilate(region.view(np.uint8), np.ones((size, size), np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=0).view(bool)
        ring = grown & ~region & field[r0:r1, c0:c1]
        if not ring.any():
            return False
        if self._field_median is None:
            self._field_median = float(np.median(self.brightness[field]))
        return float(np.median(self.brightness[r0:r1, c0:c1][ring])) < self.border * self._field_median


def _opening_chord(level: _Level, label: int, box: tuple[slice, slice], inside: np.ndarray, field: np.ndarray,
                   edge: np.ndarray, opening: RimOpening | None) -> float | None:
    """The chord (grid samples) along the frame's edge of a component that is an opening the edge cuts
    (``NavConfig.rim_opening``), else None.

    An opening: at least :data:`BAND_RIM` of the component's outline on the frame's edge (``edge``,
    :func:`_frame_edge`), convex (:func:`hull_solidity` at least ``opening.solidity``: an opening and the
    frame are convex, so is what the frame shows of it) and near black against its border
    (:meth:`RimOpening.near_black`).
    The chord is the diagonal of the box round its samples on the edge.
    """
    if opening is None:
        return None
    on_edge = inside & edge[box]
    n_boundary = int(level.stats[label, cv2.CC_STAT_AREA] - level.interior_count[label])
    if np.count_nonzero(on_edge) < BAND_RIM * max(1, n_boundary):
        return None
    if hull_solidity(inside) < opening.solidity or not opening.near_black(inside, box[0].start, box[1].start, field):
        return None
    rows, cols = on_edge.nonzero()
    return math.hypot(float(np.ptp(cols)), float(np.ptp(rows)))


def hull_solidity(inside: np.ndarray) -> float:
    """The count of ``inside``'s samples over the area of their convex hull, the hull of the sample centres grown by
    half a sample round its perimeter (its area plus half its perimeter plus 1: a lone sample, a straight run and a
    sampled rectangle read 1; a sampled disc about 0.97; a crescent or the black corner outside a round field stop
    far less)."""
    rows, cols = inside.nonzero()
    if rows.size < 3:
        return 1.0
    hull = cv2.convexHull(np.stack([cols, rows], axis=1).astype(np.int32))
    return rows.size / (cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0)


def _rim_point(field: np.ndarray, x: float, y: float, *, stride: int, shape: tuple[int, int]) -> tuple[float, float]:
    """Where the ray from the image centre through (x, y) leaves the field (normalized coordinates)."""
    h, w = shape
    norm = math.hypot(x, y)
    if norm == 0.0:
        return x, y
    # Half a grid sample per step, in full-resolution pixels along the ray.
    dx, dy = x / norm * (w / 2.0), y / norm * (h / 2.0)
    length = math.hypot(dx, dy)
    step = 0.5 * stride / length
    last = (x, y)
    t = norm
    while True:
        t += step
        px, py = t * dx + (w - 1) / 2.0, t * dy + (h - 1) / 2.0
        row, col = round(py / stride), round(px / stride)
        if not (0 <= row < field.shape[0] and 0 <= col < field.shape[1]) or not field[row, col]:
            return last
        last = (t * x / norm, t * y / norm)


def _region(level: _Level, label: int, score: np.ndarray, field: np.ndarray, coordinates: tuple, *, stride: int,
            shape: tuple[int, int], n_field: int, prior: tuple[float, float] | None, threshold: float,
            opening: RimOpening | None = None, edge: np.ndarray | None = None) -> Region:
    stat = level.stats[label]
    mask = level.labels == label
    # The samples in row-major order, their four coordinates in one np.take: C-ordered, each row
    # contiguous (a boolean index of the stack gives a strided result, whose sums and dots are other floats).
    index = mask.ravel().nonzero()[0]
    xs, ys, cols, rows = coordinates[-1].reshape(4, -1).take(index, axis=1)
    # Weighted by the score above the level's threshold: the centroid leans to the region's
    # deepest, darkest part, so a wide low level does not pull it toward the rim or the centre.
    values = score.ravel()[index]
    # values - threshold + 1e-6 in float64 (the float32 values cast exactly), the sum in place: the same two roundings.
    weight = np.subtract(values, threshold, dtype=np.float64)
    weight += 1e-6
    total = np.add.reduce(weight)
    centroid_x, centroid_y = float(xs @ weight / total), float(ys @ weight / total)
    rim_contact = level.rim_contact(label)
    # A half disc (an opening the rim cuts through its middle) has aspect 2 and still counts as
    # compact; a band along the rim does not.
    compact = compactness(cols, rows, float(stride**2))
    mean_score = float(reductions.mean(values))
    area = int(stat[cv2.CC_STAT_AREA]) / n_field
    if opening is not None and edge is not None and rim_contact >= BAND_RIM:
        box = _box(stat)
        chord = _opening_chord(level, label, box, mask[box], field, edge, opening)
        if chord is not None:
            # An opening cut by the frame's edge (NavConfig.rim_opening): compact, at least the disc on its chord.
            compact = 1.0
            area = max(area, math.pi * chord * chord / 4.0 / n_field)
    value = mean_score**SCORE_POWER * compact * area**AREA_POWER
    value *= 1.0 - RIM_PENALTY * rim_contact * (1.0 - compact)
    if prior is not None:
        d2 = (centroid_x - prior[0]) ** 2 + (centroid_y - prior[1]) ** 2
        value *= 1.0 + CONTINUITY_GAIN * math.exp(-d2 / (2.0 * CONTINUITY_RADIUS**2))
    at_rim = rim_contact >= AT_RIM_CONTACT
    x, y = centroid_x, centroid_y
    if at_rim:
        x, y = _rim_point(field, centroid_x, centroid_y, stride=stride, shape=shape)
    return Region(x=x, y=y, centroid_x=centroid_x, centroid_y=centroid_y, area=area, mean_score=mean_score,
                  compactness=compact, rim_contact=rim_contact, score=value, at_rim=at_rim,
                  outline=(), mask=mask)
