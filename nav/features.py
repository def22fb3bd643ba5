"""Per-frame navigation features read from the depth map and its two views.

The paper's conclusion (Sec. V) decomposes the endoscope's next move in two:

* on the oral section plane, from the **top view** of the 3-D contour map: where the
  section's centre, the dark deep lumen, lies relative to the image centre.  Here: the
  chosen lumen region of the score map (:mod:`nav.regions`), in normalized image coordinates
  (x right, y down, -1..1 over half width and half height, 0 at the image centre).
* perpendicular to it, from the **side (left) view**: "the curve's descending slope"
  (Sec. IV-B) shows which way the oral elbow bends.  Here: the least-squares slope of the
  per-row median depth against normalized y (``sfs.views.side_view``); positive means
  deeper toward the bottom of the image, an elbow bending toward +y.

"Deepest" ranks pixels by a lumen score, not by the normalized z-depth itself:

* **Ray distance, not z-depth.**  The lumen is the far end of the tube along the line of
  sight, and z = r cos(alpha) shrinks toward the periphery (alpha the ray's angle to the
  optical axis), which pulled a lumen at the edge of the field toward the image centre.
  The normalized depth d is z up to an unknown scale and offset, z ~ d + ``depth_offset``
  (the nearest z in units of the depth range; not recoverable from d, so configured), and
  the ray distance is r ~ (d + ``depth_offset``) / cos(alpha).  The SFS models no beam and no
  vignetting, so a falloff ``cos(alpha)^k`` of the camera that it does not model inflates its z at
  the periphery by ``cos(alpha)^(-k/2)`` (its falloff cue is ``z ~ 1 / sqrt(E)``): the ranked
  distance is ``(d + depth_offset) / cos(alpha)^(1 - k/2)``, ``1 - k/2`` being
  ``NavConfig.ray_distance_power``.
* **Dark and deep.**  Walls at grazing incidence read as deep in shading-based depth but
  are lit; the lumen is both far and dark.  The score is the mean of the pixel's rank by r
  and its rank by darkness (linear brightness), weighted by ``darkness_weight``: ranks, so
  that neither cue's units or affine normalization matter.
* The score is smoothed over a few grid samples (depth noise would otherwise scatter
  the deep region into specks); its connected components at a few levels are the candidate
  regions (:mod:`nav.regions`), and the lumen is the chosen one, not a percentile centroid,
  which falls between two dark regions.
* **The z-deepest point where the z map can be trusted.**  The lumen point is the centroid of the
  deepest fifth of the z-depth inside the chosen region's widest part (``NavConfig.depth_point``),
  not the score's cores blended toward the darkest tenth, where the z map is smooth
  (``NavConfig.depth_roughness``: Lambertian walls; real mucosa's vessels and specular edges make
  it rough and put its maxima on edges) and that fifth lies mostly in the chosen region
  (``NavConfig.depth_agreement``).
* **Toward the near wall's silhouette.**  In a bend the farthest centreline point seen lies just past the
  inner wall's occluding contour, where the dark far region meets the bright near wall: the point moves
  ``NavConfig.silhouette_pull`` of the way toward the centroid of the chosen region's boundary samples with
  the steepest log-brightness step, where the z map is smooth (``NavConfig.silhouette_roughness``).  A shift
  toward the image centre applies only to a non-convex region (``NavConfig.silhouette_outward`` and
  ``silhouette_solidity``): a convex one is a lumen seen end-on, whose centre-facing arc is the steepest
  because the wall there is nearer the beam's axis, no occluding contour.

Pixels inside the field that the SFS stage "processed as blank" (Sec. IV-B: no light
reached them) are the farthest of all, so they score highest; saturated pixels carry
no shading and score lowest.  The features also say how much of the field supported the
estimate, how distinct the deep region is, whether the two views agree, and a confidence
made of these three.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from nav import reductions
from nav.config import NavConfig
from nav.errors import NavInputError
from nav.fieldcache import LastField
from nav.regions import RimOpening, find_regions
from sfs.views import SideView, side_view

#: Feature maps are computed on a grid at most this many samples wide: the lumen is a large
#: region, and a strided grid keeps the per-frame cost to a few milliseconds.
_GRID_WIDTH = 160
#: Standard deviation (grid samples) of the Gaussian that smooths the lumen score: about
#: 1 % of the grid width, well below a lumen's size, enough to merge noise specks.
_SCORE_SIGMA = 1.5
#: The lumen centroid is "at the centre" (no direction to agree or disagree with) within this radius;
#: its direction counts fully from twice this radius (see ``_agreement``).
_CENTRE_RADIUS = 0.2
#: Full support score when at least this fraction of the field has a usable depth.
_FULL_SUPPORT = 0.5


@dataclass(frozen=True, slots=True)
class LumenFeatures:
    """What one depth map says about where to steer.

    Attributes
    ----------
    lumen_x, lumen_y : float
        The chosen lumen region's point (:mod:`nav.regions`; normalized image coordinates), moved
        toward the darkest tenth of the region's widest part (``NavConfig.dark_blend``); NaN when not
        valid.
    slope : float
        Side-view slope d(depth)/d(y) over rows (normalized depth per normalized image
        half height); NaN when fewer than three rows have depth.
    slope_x : float
        The same over columns, d(depth)/d(x).
    bend : int
        Bend direction the side view implies along y: +1 toward +y (down), -1 toward -y
        (up), 0 when ``|slope| < bend_slope``.
    support : float
        Fraction of the field with a usable (valid, unsaturated) depth, 0..1.
    distinctness : float
        How clearly the lumen is one compact region well ahead of its rival, 0..1: the geometric
        mean of the compactness of the chosen region and of its deepest core, times ``margin``.
    agreement : float
        Agreement of the side-view slopes with the lumen's direction, 0..1; the slopes' claim counts as far
        as the profiles are a ramp (``NavConfig.agreement_linearity``).
    confidence : float
        ``support score * distinctness * agreement``, 0..1; 0 when not valid.
    valid : bool
        False when the frame has nothing to steer by (blank, saturated, occluded field).
    area : float
        The chosen region's share of the field (:mod:`nav.regions`); NaN when not valid.
    margin : float
        The chosen region's score margin over the runner-up, ``1 - runner_up / best``, 0..1
        (1 without a rival); NaN when not valid.
    runner_up_x, runner_up_y : float
        The runner-up region's lumen point; NaN when there is none.
    outline : tuple of (x, y)
        The chosen region's outline (normalized coordinates, at most 32 points); empty when none.
    at_rim : bool
        The chosen region runs out of the field: the lumen point is where it meets the rim.
    """

    lumen_x: float
    lumen_y: float
    slope: float
    slope_x: float
    bend: int
    support: float
    distinctness: float
    agreement: float
    confidence: float
    valid: bool
    area: float = math.nan
    margin: float = math.nan
    runner_up_x: float = math.nan
    runner_up_y: float = math.nan
    outline: tuple[tuple[float, float], ...] = ()
    at_rim: bool = False
    centroid_x: float = math.nan
    centroid_y: float = math.nan
    held_over: bool = False

    @property
    def lumen(self) -> np.ndarray | None:
        """``(lumen_x, lumen_y)`` as an array of shape (2,), or None when not valid."""
        return np.array([self.lumen_x, self.lumen_y]) if self.valid else None


def _check_inputs(depth: np.ndarray, valid_mask: np.ndarray, field_mask: np.ndarray | None,
                  brightness: np.ndarray | None, ray_cosine: np.ndarray | None) -> None:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or min(depth.shape) < 2:
        raise NavInputError(
            f"depth must be a 2-D array of at least 2x2, got shape {getattr(depth, 'shape', type(depth))}"
        )
    if depth.dtype not in (np.float32, np.float64):
        raise NavInputError(f"depth must be float32 or float64 (NaN = no estimate), got {depth.dtype}")
    for name, mask in (("valid_mask", valid_mask), ("field_mask", field_mask)):
        if mask is None and name == "field_mask":
            continue
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != depth.shape:
            raise NavInputError(
                f"{name} must be a bool array of the depth's shape {depth.shape}, got "
                f"{getattr(mask, 'dtype', type(mask))} {getattr(mask, 'shape', '')}"
            )
    for name, array in (("brightness", brightness), ("ray_cosine", ray_cosine)):
        if array is not None and (not isinstance(array, np.ndarray) or array.shape != depth.shape):
            raise NavInputError(
                f"{name} must be an array of the depth's shape {depth.shape}, got "
                f"{getattr(array, 'shape', type(array))}"
            )


def _profile_slope(profile: np.ndarray) -> float:
    """Least-squares slope of a profile against its normalized coordinate (-1..1)."""
    n = profile.size
    coord, coord_centred, coord_norm = _profile_coordinate(n)
    finite = np.isfinite(profile)
    n_finite = int(np.count_nonzero(finite))
    if n_finite < 3:
        return math.nan
    if n_finite == n:  # the usual case: the whole coordinate, centred once per length
        p = profile.astype(np.float64)
        return float(coord_centred @ (p - reductions.mean(p)) / coord_norm)
    c, p = coord[finite], profile[finite].astype(np.float64)
    c_centred = c - reductions.mean(c)
    return float(c_centred @ (p - reductions.mean(p)) / (c_centred @ c_centred))


def _profile_linearity(profile: np.ndarray, slope: float) -> float:
    """The share of a profile's variance its least-squares line (:func:`_profile_slope`'s ``slope``) explains:
    R^2 in [0, 1], 0 for a flat profile or without a slope."""
    if not math.isfinite(slope):
        return 0.0
    coord = _profile_coordinate(profile.size)[0]
    finite = np.isfinite(profile)
    c, p = coord[finite], profile[finite].astype(np.float64)
    c_centred, p_centred = c - reductions.mean(c), p - reductions.mean(p)
    variance = float(p_centred @ p_centred)
    # For a least-squares line R^2 = slope^2 * var(c) / var(p), at most 1 (Cauchy-Schwarz; rounded).
    return 0.0 if variance <= 0.0 else min(1.0, slope * slope * float(c_centred @ c_centred) / variance)


def _side_view_linearity(side: SideView, slopes: tuple[float, float]) -> float:
    """The side view's R^2 (:func:`_profile_linearity`) over columns and rows, weighted by each axis' slope
    (``slopes``: x, y): how far the direction the slopes claim is a ramp of the depth
    (``NavConfig.agreement_linearity``)."""
    weights = [abs(v) if math.isfinite(v) else 0.0 for v in slopes]
    total = sum(weights)
    if total == 0.0:
        return 0.0
    fits = (_profile_linearity(side.profile_x, slopes[0]), _profile_linearity(side.profile_y, slopes[1]))
    return sum(w * f for w, f in zip(weights, fits, strict=True)) / total


@functools.lru_cache(maxsize=8)
def _profile_coordinate(n: int) -> tuple[np.ndarray, np.ndarray, np.float64]:
    """A profile's normalized coordinate (-1..1), it centred, and the centred one's squared norm."""
    coord = (np.arange(n) - (n - 1) / 2.0) / (n / 2.0)
    centred = coord - coord.mean()
    for array in (coord, centred):
        array.flags.writeable = False
    return coord, centred, centred @ centred


def _claim_strength(norm: float, floor: float) -> float:
    """0 up to ``floor``, rising linearly to 1 at twice ``floor``: how firmly a direction is claimed."""
    return min(1.0, max(0.0, norm / floor - 1.0))


def _agreement(lumen: tuple[float, float], slopes: tuple[float, float], bend_slope: float,
               linearity: float = 1.0) -> float:
    """``1 - strength * (1 - cos) / 2``, the cosine of the angle between the slope vector and the lumen's direction.

    The side view points where depth increases; the lumen is the deepest place.  A centred
    lumen, or a flat profile, makes no directional claim, so there is nothing to disagree with.
    ``strength`` is the product of the two claims' strengths (:func:`_claim_strength` of the
    lumen's radius over ``_CENTRE_RADIUS`` and of the slope over ``bend_slope``), so that the
    agreement is continuous: with a step at the two floors, a lumen at radius 0.21 and a side
    view barely tilted the other way (both within noise of "centred, flat") scored 0.05, and an
    aligned tip looking down the rendered elbow dropped below ``min_confidence`` on 4 of 40 frames.
    Two firm claims give ``(1 + cos) / 2``.  ``linearity`` (0..1) scales the side view's claim: the share of
    its profiles' variance that their slopes' line explains (``NavConfig.agreement_linearity``).
    """
    lx, ly = lumen
    gx, gy = (0.0 if not math.isfinite(s) else s for s in slopes)
    lumen_norm, slope_norm = math.hypot(lx, ly), math.hypot(gx, gy)
    strength = (_claim_strength(lumen_norm, _CENTRE_RADIUS) * _claim_strength(slope_norm, max(bend_slope, 1e-9))
                * linearity)
    if strength == 0.0:
        return 1.0
    cosine = (lx * gx + ly * gy) / (lumen_norm * slope_norm)
    return 1.0 - strength * 0.5 * (1.0 - cosine)


def _ranks(values: np.ndarray) -> np.ndarray:
    """Rank of each value among all, scaled to [0, 1]; ties share their mean rank (a constant scores 0.5).

    ``values`` is float32 without NaN, fewer than 2**30 of them.
    """
    return _ranked(values)[0]


def _ranked(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ranks` and the sort's order: ``values[order]`` ascending (equal values, and -0.0 with 0.0, side by
    side in an order of their indices: rising for positive values and zeros, falling for negative ones when all
    are finite)."""
    n = values.size
    if n < 2:
        return np.full(n, 0.5), np.arange(n, dtype=np.intp)
    if values.dtype != np.float32 or n > _INDEX_MASK:
        return _ranked_by_bits(values)
    # An argsort by one sort of float64 keys, each value's float64 (exact) with its index in the 29 low bits of
    # its significand, which a float32's 24 bits leave zero: numpy sorts float64 with SIMD, about five times as
    # fast as it argsorts float32.
    # * adding 0 turns -0.0 into 0.0, so that equal values have equal bits;
    # * the index moves a key by less than one float32 step, toward zero's far side for a negative value: the
    #   keys of unequal values keep their order, those of equal ones sort together (by their index, rising for
    #   a positive value, falling for a negative one), and a key without its index is its value's;
    # * an infinity with its index reads as NaN, which sorts last, and without it sorts first or last: then
    #   the sorted keys do not begin and end finite, and the values take _ranked_by_bits.
    keys = values.astype(np.float64)
    keys += 0.0
    bits = keys.view(np.int64)
    index = _index(n)
    bits |= index
    keys.sort()
    if not (math.isfinite(keys[0]) and math.isfinite(keys[-1])):
        return _ranked_by_bits(values)
    order = (bits & _INDEX_MASK).astype(np.intp, copy=False)
    bits >>= _INDEX_BITS
    return _mean_ranks(bits, order, n)


def _ranked_by_bits(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ranked` by int64 keys, any float32 without NaN: the value's order-preserving bits above a 30-bit
    index (equal values, and -0.0 with 0.0, by their index)."""
    n = values.size
    # * adding 0 turns -0.0 into 0.0, so that equal values have equal bits;
    # * flipping all but the sign bit of a negative float32 makes its bits, read as int32, sort
    #   in float order; adding 2**31 makes them 0 .. 2**32 - 1;
    # * shifted above a 30-bit index, the keys stay below 2**62, and non-negative int64 below
    #   the NaN patterns sort like the float64 with the same bits.
    # (The temporaries are worked on in place: the same integers with fewer arrays of 10 000 made and freed.)
    bits = (values + np.float32(0.0)).view(np.int32)
    flip = bits >> 31
    flip &= np.int32(0x7FFFFFFF)
    flip ^= bits
    keys = flip.astype(np.int64)
    keys += 2**31
    keys <<= 30
    keys |= _index(n)
    keys.view(np.float64).sort()
    order = (keys & (2**30 - 1)).astype(np.intp, copy=False)
    keys >>= 30
    return _mean_ranks(keys, order, n)


#: The index bits of :func:`_ranked`'s float64 keys: below a float32's significand in a float64's.
_INDEX_BITS = 29
_INDEX_MASK = 2**_INDEX_BITS - 1


def _mean_ranks(keys: np.ndarray, order: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ranks of :func:`_ranked` from its sorted ``keys`` (one integer per value, ascending) and ``order``."""
    starts_group = np.empty(n, dtype=bool)
    starts_group[0] = True
    np.not_equal(keys[1:], keys[:-1], out=starts_group[1:])
    ranks = np.empty(n)
    if np.count_nonzero(starts_group) == n:
        # No ties: every group one value, starts + ends - 1 = 2 * starts (the same integers, the same quotients).
        ranks[order] = _twice(n) / (2.0 * (n - 1))
        return ranks, order
    starts = starts_group.nonzero()[0]
    ends = np.empty_like(starts)  # np.append(starts[1:], n) without its Python wrapper
    ends[:-1] = starts[1:]
    ends[-1] = n
    ranks[order] = np.repeat((starts + ends - 1) / (2.0 * (n - 1)), ends - starts)
    return ranks, order


#: 0, 1, 2, ... as int64, grown on demand (read-only; the ranking's indices).
_indices = np.arange(0, dtype=np.int64)


#: 0, 2, 4, ... as float64 (exact), grown on demand (read-only): twice the ranking's indices.
_twice_indices = np.arange(0, dtype=np.float64)


def _twice(n: int) -> np.ndarray:
    """``_index(n) * 2`` as float64: the integers a true division by a float converts them to."""
    global _twice_indices
    if _twice_indices.size < n:
        twice = _index(max(n, 2 * _twice_indices.size)) * 2.0
        twice.flags.writeable = False
        _twice_indices = twice
    return _twice_indices[:n]


def _index(n: int) -> np.ndarray:
    global _indices
    if _indices.size < n:
        indices = np.arange(max(n, 2 * _indices.size), dtype=np.int64)
        indices.flags.writeable = False
        _indices = indices
    return _indices[:n]


def lit_samples(brightness: np.ndarray, *, config: NavConfig) -> np.ndarray:
    """Samples at or above ``lit_level`` times the median of ``brightness`` (the samples given): not near black.

    The airway is near black (the inverse-square falloff of a far opening); the laryngoscope's
    blade, instruments and the folds' shadows are dark but lit (``NavConfig.lit_penalty``).  The
    level is relative, so a gain change does not move it.
    """
    if brightness.size == 0:
        return np.zeros(brightness.shape, bool)
    return _lit(brightness, _median(brightness), config=config)


def _lit(brightness: np.ndarray, median: np.floating, *, config: NavConfig) -> np.ndarray:
    return brightness >= np.float32(config.lit_level) * np.float32(median)


def _median_of_negated(negated: np.ndarray, order: np.ndarray) -> np.floating:
    """``_median(-negated)`` from ``negated``'s ascending ``order`` (:func:`_ranked`): its middle one or two
    values negated, numpy's mean of them (lower + upper, over 2) as :func:`_median` takes it.  Negating is
    exact; of equal values one is as good as another, but for the sign of a zero, which a threshold
    ``>= lit_level * median`` does not see."""
    n = negated.size
    half = n // 2
    # Ascending -negated: its k-th value is -negated[order[n - 1 - k]].
    upper = -negated[order[n - 1 - half]]
    middle = np.stack((-negated[order[n - half]], upper)) if n % 2 == 0 else upper.reshape(1)
    return reductions.mean(middle)


def _median(values: np.ndarray) -> np.floating:
    """``np.median(values)`` of a 1-D array, bit for bit: numpy's mean of its middle one or two order statistics.

    Each from a single-``kth`` partition (the lower of two the largest below the upper); numpy's own
    partitions with two ``kth`` at once, which takes several times as long (:func:`sfs.stats.percentiles`).
    """
    n = values.size
    if values.ndim != 1 or n < 2 or np.isnan(values.max()):
        return np.median(values)
    half = n // 2
    placed = reductions.partitioned(values, half)
    middle = placed[half:half + 1] if n % 2 else np.stack((placed[:half].max(), placed[half]))
    return reductions.mean(middle)


def _lumen_score(d: np.ndarray, usable: np.ndarray, blank: np.ndarray, field: np.ndarray, *, config: NavConfig,
                 divisor: np.ndarray | None, brightness: np.ndarray | None) -> np.ndarray:
    """Per grid sample, how much it looks like the lumen, 0..1 (see the module docstring).  ``divisor``: the ray
    cosines on the grid to ``NavConfig.ray_distance_power`` (:func:`_ray_divisor`), or None."""
    # Ranked in float32 (the SFS output's precision), which the fast ranking needs.
    distance = d[usable].astype(np.float32, copy=False) + np.float32(config.depth_offset)
    if divisor is not None:
        # Ray distance with the SFS's unmodelled falloff taken back (NavConfig.ray_distance_power); the power
        # of the kept pinhole's cosines kept with them.
        distance /= divisor[usable]
    rank = _ranks(distance)
    if brightness is not None:
        darkness = -brightness[usable].astype(np.float32, copy=False)
        # (1 - w) * rank + w * rank_darkness, in place: the same two products and their sum.
        dark_rank, dark_order = _ranked(darkness)
        rank *= 1.0 - config.darkness_weight
        dark_rank *= config.darkness_weight
        rank += dark_rank
        if config.lit_penalty > 0.0:
            # A lit sample is not the near-black airway: the blade, an instrument (NavConfig.lit_penalty).
            # rank * (1 - lit_penalty * lit): the lit samples' ranks times 1 - lit_penalty, the others' times 1.0
            # (the same floats), in place: the rank is this function's own array.
            # lit_samples(brightness[usable]): for float32 brightness its median from the darkness' order (-darkness
            # is the brightness itself), without a partition of its own.
            if brightness.dtype == np.float32 and darkness.size >= 2:
                lit = _lit(-darkness, _median_of_negated(darkness, dark_order), config=config)
            else:
                lit = lit_samples(brightness[usable], config=config)
            np.multiply(rank, 1.0 - config.lit_penalty, out=rank, where=lit)
    # Zero outside the field already: usable and blank samples lie in it.
    score = np.zeros(d.shape, dtype=np.float32)
    score[usable] = rank
    score[blank] = 1.0
    # Normalized convolution over the field, so the field stop's black does not read as near.
    smoothed = cv2.GaussianBlur(score, (0, 0), _SCORE_SIGMA)
    return smoothed / _score_weight(field)


def _kept(build: Callable[..., np.ndarray], array: np.ndarray, parameter: float) -> np.ndarray:
    """``build(array, parameter)`` (read-only), kept for the last ``array`` per ``build`` and ``parameter``
    (:class:`nav.fieldcache.LastField`): a stream keeps its pinhole, hence its ray cosines."""
    key = (build, parameter)
    cache = _kept_values.get(key)
    if cache is None:
        if len(_kept_values) >= 16:
            _kept_values.clear()
        cache = _kept_values[key] = LastField(functools.partial(_read_only, build, parameter=parameter))
    return cache(array)


def _read_only(build: Callable[..., np.ndarray], array: np.ndarray, *, parameter: float) -> np.ndarray:
    value = build(array, parameter)
    value.flags.writeable = False
    return value


#: :func:`_kept`'s values, per (build, parameter).
_kept_values: dict[tuple, LastField[np.ndarray]] = {}


def _raised(cos_alpha: np.ndarray, power: float) -> np.ndarray:
    """The ray cosines raised to ``power`` (float32): each the same float whether raised on the whole grid or on
    the usable samples alone."""
    return cos_alpha ** np.float32(power)


def _blurred_field(field: np.ndarray) -> np.ndarray:
    """The field blurred as the score is, floored at 1e-3 (read-only)."""
    weight = np.maximum(cv2.GaussianBlur(field.astype(np.float32), (0, 0), _SCORE_SIGMA), np.float32(1e-3))
    weight.flags.writeable = False
    return weight


#: The normalized convolution's weight, kept for the last field (:class:`nav.fieldcache.LastField`).
_score_weight: LastField[np.ndarray] = LastField(_blurred_field)


def _widest_part(widest: np.ndarray, region: np.ndarray) -> np.ndarray:
    """The component of the widest level's labels (:attr:`nav.regions.RegionChoice.widest`) holding ``region``."""
    overlap = np.bincount(widest[region], minlength=1)
    overlap[0] = 0
    return widest == int(np.argmax(overlap))


def _dark_blend(point: tuple[float, float], brightness: np.ndarray, field: np.ndarray, part: np.ndarray, *,
                stride: int, shape: tuple[int, int], weight: float) -> tuple[float, float]:
    """``point`` moved by ``weight`` toward the centroid of the field's darkest tenth within ``part``
    (``NavConfig.dark_blend``); unchanged when none of the darkest tenth lies in it."""
    values = brightness[field]
    k = values.size // 10
    threshold = reductions.partitioned(values, k)[k]
    rows, cols = (part & field & (brightness <= threshold)).nonzero()
    if rows.size == 0:
        return point
    dark_x, dark_y = _normalized_mean(rows, cols, stride, shape)
    return (1.0 - weight) * point[0] + weight * dark_x, (1.0 - weight) * point[1] + weight * dark_y


def z_roughness(d: np.ndarray, field: np.ndarray) -> float:
    """The z map's fine-scale roughness over the field: the standard deviation of ``d`` less its normalized
    Gaussian blur (sigma 1.5 grid samples) over that of ``d``, both over the field's finite samples; inf when
    fewer than 2 (``NavConfig.depth_roughness``)."""
    return _z_roughness(d, field & np.isfinite(d))


def _z_roughness(d: np.ndarray, known: np.ndarray) -> float:
    """:func:`z_roughness` over ``known``, the field's finite samples."""
    if np.count_nonzero(known) < 2:
        return math.inf
    # np.where(known, d, 0.0).astype(np.float32): for a float32 d, cv2.copyTo's zeroed rest, the same floats.
    z = cv2.copyTo(d, known.view(np.uint8)) if d.dtype == np.float32 else np.where(known, d, 0.0).astype(np.float32)
    weight = cv2.GaussianBlur(known.astype(np.float32), (0, 0), _SCORE_SIGMA)
    smooth = cv2.GaussianBlur(z, (0, 0), _SCORE_SIGMA) / np.maximum(weight, np.float32(1e-3))
    spread = float(reductions.std(z[known]))
    if spread == 0.0:
        return math.inf
    return float(reductions.std((z - smooth)[known])) / spread


def _depth_point(d: np.ndarray, field: np.ndarray, part: np.ndarray, region: np.ndarray, *, stride: int,
                 shape: tuple[int, int], fraction: float, max_roughness: float,
                 min_share: float, roughness: float | None = None,
                 known: np.ndarray | None = None) -> tuple[float, float] | None:
    """The centroid of the deepest ``fraction`` of ``part``'s finite z-depth (``NavConfig.depth_point``); None
    when the z map is rougher than ``max_roughness`` (:func:`z_roughness`, ``NavConfig.depth_roughness``), when
    less than ``min_share`` of that deepest part lies in ``region`` (``NavConfig.depth_agreement``), or when
    ``part`` has fewer than 5 finite samples.  ``roughness``: :func:`z_roughness` of ``d`` if already computed;
    ``known``: ``field & np.isfinite(d)`` if at hand."""
    known = field & np.isfinite(d) if known is None else known
    inside = part & known
    if np.count_nonzero(inside) < 5 or (_z_roughness(d, known) if roughness is None else roughness) > max_roughness:
        return None
    values = d[inside]
    threshold = reductions.percentile(values, 100.0 * (1.0 - fraction))
    deep = inside & (d >= threshold)
    n_deep = np.count_nonzero(deep)
    if n_deep == 0 or np.count_nonzero(deep & region) < min_share * n_deep:
        return None
    rows, cols = deep.nonzero()
    return _normalized_mean(rows, cols, stride, shape)


#: Standard deviation (grid samples) of the blur of the log brightness whose gradient finds the silhouette.
_SILHOUETTE_SIGMA = 2.0
#: Boundary samples within this many grid samples of the field's rim are no silhouette (the field stop's edge).
_SILHOUETTE_RIM = 3


def _silhouette_geometry(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The field less its rim band of :data:`_SILHOUETTE_RIM` samples, and its blur of sigma
    :data:`_SILHOUETTE_SIGMA` floored at 1e-3 (the normalized convolution's weight); both read-only."""
    size = 2 * _SILHOUETTE_RIM + 1
    inner = cv2.erode(field.view(np.uint8), np.ones((size, size), np.uint8)).view(bool)
    weight = np.maximum(cv2.GaussianBlur(field.astype(np.float32), (0, 0), _SILHOUETTE_SIGMA), np.float32(1e-3))
    for array in (inner, weight):
        array.flags.writeable = False
    return inner, weight


#: The silhouette's field geometry, kept for the last field (:class:`nav.fieldcache.LastField`).
_silhouette_field: LastField[tuple[np.ndarray, np.ndarray]] = LastField(_silhouette_geometry)


def _silhouette_point(brightness: np.ndarray, field: np.ndarray, part: np.ndarray, *, stride: int,
                      shape: tuple[int, int], share: float) -> tuple[float, float] | None:
    """The centroid of the ``share`` of ``part``'s boundary with the steepest log-brightness step
    (``NavConfig.silhouette_pull``); None when fewer than 5 boundary samples lie away from the field's rim.

    The log brightness (a gain does not move it), blurred by a normalized convolution over the field of
    sigma :data:`_SILHOUETTE_SIGMA`; its Sobel gradient's magnitude, taken at the boundary samples only
    (``part`` less its 3 x 3 erosion, at least :data:`_SILHOUETTE_RIM` samples inside the field), ranks them.
    """
    inner_field, weight = _silhouette_field(field)
    rows, cols = _boundary(part, inner_field)
    if rows.size < 5:
        return None
    # The blur over the boundary's bounding box and the blur kernel's reach beyond it (OpenCV's kernel of
    # sigma 2 has a radius of 8), plus one sample for the gradient: the same values there as over the grid.
    reach = 9
    top, left_col = max(0, int(rows.min()) - reach), max(0, int(cols.min()) - reach)
    bottom = min(field.shape[0], int(rows.max()) + reach + 1)
    right_col = min(field.shape[1], int(cols.max()) + reach + 1)
    box = (slice(top, bottom), slice(left_col, right_col))
    log_b = np.log(np.maximum(brightness[box], np.float32(1e-4))).astype(np.float32, copy=False)
    smooth = cv2.GaussianBlur(np.where(field[box], log_b, np.float32(0.0)), (0, 0), _SILHOUETTE_SIGMA)
    smooth /= weight[box]
    values = _sobel_magnitude_at(smooth, rows - top, cols - left_col)
    # np.percentile(values, 100 (1 - share))'s linear interpolation, as a threshold for ">=": the order
    # statistic at the ceiling of its position.
    k = math.ceil((values.size - 1) * (1.0 - share))
    threshold = np.partition(values, k)[k]
    steep = values >= threshold
    return _normalized_mean(rows[steep], cols[steep], stride, shape)


def _outward(edge_point: tuple[float, float], point: tuple[float, float], min_cosine: float) -> bool:
    """Whether the shift from ``point`` to ``edge_point`` points away from the image centre: the cosine of
    its angle with ``point``'s own direction from the centre is at least ``min_cosine``
    (``NavConfig.silhouette_outward``; -1 passes every shift, a point at the centre passes no other)."""
    if min_cosine <= -1.0:
        return True
    dx, dy = edge_point[0] - point[0], edge_point[1] - point[1]
    norm = math.hypot(dx, dy) * math.hypot(point[0], point[1])
    if norm == 0.0:
        return False
    return (dx * point[0] + dy * point[1]) / norm >= min_cosine


def _solidity(part: np.ndarray) -> float:
    """``part``'s area over its convex hull's (``NavConfig.silhouette_solidity``), the hull of the sample
    centres padded by half a sample along its perimeter: 1 for a convex region, about 0.98 for a sampled disc
    or ellipse, less for a crescent."""
    core = cv2.erode(part.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    rows, cols = np.nonzero(part & ~core)
    if rows.size < 3:
        return 1.0
    hull = cv2.convexHull(np.stack([cols, rows], axis=1).astype(np.int32))
    area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True)
    return float(np.count_nonzero(part)) / area if area > 0.0 else 1.0


def _boundary(part: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero(part & ~erode(part, 3 x 3) & inside)``: the samples of ``part`` (bool) with a neighbour outside it.

    Found on ``part``'s bounding box grown by one sample within the grid: outside it no sample is in ``part``,
    and inside it the erosion is the same as on the whole grid (the added samples are not in ``part``, and where
    the box meets the grid's edge, so does the whole grid's: OpenCV's erosion border keeps a sample there).
    The samples come in the whole grid's row-major order.
    """
    left, top, width, height = cv2.boundingRect(part.view(np.uint8))
    if width == 0:
        return np.nonzero(np.zeros((0, 0), bool))
    bottom, right = min(part.shape[0], top + height + 1), min(part.shape[1], left + width + 1)
    top, left = max(0, top - 1), max(0, left - 1)
    box = (slice(top, bottom), slice(left, right))
    near = part[box]
    core = cv2.erode(near.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    rows, cols = np.nonzero(near & ~core & inside[box])
    rows += top
    cols += left
    return rows, cols


def _sobel_magnitude_at(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``np.hypot`` of the 3 x 3 Sobel derivatives of ``image`` (float32) at the samples ``(rows, cols)`` alone.

    OpenCV's default border, reflect-101 (np.pad's "reflect", made by cv2.copyMakeBorder in a fifth of its
    time); each neighbour by one flat index per sample and one ``take`` per offset, a 2-D fancy index costing
    several times as much; the sums in the kernels' row order, ``a + 2 b + c``.
    """
    padded = cv2.copyMakeBorder(image, 1, 1, 1, 1, cv2.BORDER_REFLECT_101).ravel()
    span = image.shape[1] + 2
    at = (rows + 1) * span + (cols + 1)

    def near(dr: int, dc: int) -> np.ndarray:
        return padded.take(at + (dr * span + dc))

    up_left, up_right, down_left, down_right = near(-1, -1), near(-1, 1), near(1, -1), near(1, 1)
    left = up_left + 2.0 * near(0, -1) + down_left
    right = up_right + 2.0 * near(0, 1) + down_right
    up = up_left + 2.0 * near(-1, 0) + up_right
    down = down_left + 2.0 * near(1, 0) + down_right
    return np.hypot(right - left, down - up)


def _normalized_mean(rows: np.ndarray, cols: np.ndarray, stride: int, shape: tuple[int, int]) -> tuple[float, float]:
    h, w = shape
    return ((float(reductions.mean(cols)) * stride - (w - 1) / 2.0) / (w / 2.0),
            (float(reductions.mean(rows)) * stride - (h - 1) / 2.0) / (h / 2.0))


def _ray_divisor(ray_cosine: np.ndarray, stride: int, power: float) -> np.ndarray | None:
    """What the score divides the distance by (``NavConfig.ray_distance_power``): the ray cosines on the grid
    raised to ``power`` (read-only), None when ``power`` is 0; kept for the last read-only ``ray_cosine`` array.

    A navigator passes the one read-only array of its pinhole every frame (:func:`sfs.camera.ray_cosine`), so
    its grid copy and that copy's power (:func:`_kept`, keyed on the copy's bytes) are made once per stream
    rather than per frame: the same floats.  The array is held here, so no other can take its identity; a
    writeable one, which its owner may change between calls, is read afresh each time.
    """
    if not power > 0.0:
        return None
    global _last_divisor
    last = _last_divisor
    if last is not None and last[0] is ray_cosine and last[1] == stride and last[2] == power:
        return last[3]
    cos_alpha = _on_grid(ray_cosine, stride)
    divisor = cos_alpha if power == 1.0 else _kept(_raised, cos_alpha, power)
    if not ray_cosine.flags.writeable:
        divisor.flags.writeable = False
        _last_divisor = (ray_cosine, stride, power, divisor)
    return divisor


#: The last read-only ray cosine array given to :func:`_ray_divisor`, its stride and power, and its divisor.
_last_divisor: tuple[np.ndarray, int, float, np.ndarray] | None = None


def _on_grid(array: np.ndarray, stride: int) -> np.ndarray:
    """Every ``stride``-th sample of each ``stride``-th row, as a contiguous copy.

    Operations on the strided view cost several times more than on the copy, and each
    grid array is read a few times.
    """
    return np.ascontiguousarray(array[::stride, ::stride])


def _invalid(slope: float, slope_x: float, bend: int, support: float) -> LumenFeatures:
    return LumenFeatures(lumen_x=math.nan, lumen_y=math.nan, slope=slope, slope_x=slope_x, bend=bend,
                         support=support, distinctness=0.0, agreement=0.0, confidence=0.0, valid=False)


def lumen_features(
    depth: np.ndarray,
    valid_mask: np.ndarray,
    *,
    config: NavConfig,
    field_mask: np.ndarray | None = None,
    brightness: np.ndarray | None = None,
    side: SideView | None = None,
    ray_cosine: np.ndarray | None = None,
    prior: tuple[float, float] | None = None,
    held: tuple[float, float] | None = None,
) -> LumenFeatures:
    """Read the lumen position, the side-view bend and their evidence from one depth map.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32 or float64
        Relative depth normalized to [0, 1] (0 nearest, 1 farthest), NaN where no estimate.
    valid_mask : ndarray, shape (H, W), bool
        Pixels with a depth estimate.  Pixels of the field outside it are blank (no light
        came back) and score as the deepest.
    config : NavConfig
        ``deep_fraction``, ``depth_offset``, ``darkness_weight``, ``min_support``,
        ``saturation_level`` and ``bend_slope`` are used.
    field_mask : ndarray, shape (H, W), bool, optional
        The endoscope's field of view; default all True.
    brightness : ndarray, shape (H, W), float, optional
        Linear brightness 0..1; pixels at or above ``saturation_level`` are left out, and
        darker pixels score as more lumen-like.  Without it the score is the ray distance alone.
    side : SideView, optional
        The depth's side view if already computed (``DepthResult.side_view``); else it is
        computed here with :func:`sfs.views.side_view`.
    ray_cosine : ndarray, shape (H, W), float, optional
        Cosine of each pixel's ray to the optical axis (:func:`sfs.cues.ray_cosine`), to rank
        by ray distance rather than z-depth; without it the two are taken as equal (a
        narrow field of view).
    prior : tuple of 2 floats, optional
        The lumen position tracked so far (the filter's prediction), favouring the region that
        continues it (:mod:`nav.regions`).
    held : tuple of 2 floats, optional
        The centroid of the last frame's chosen region (``centroid_x``, ``centroid_y``), kept over a rival
        that does not beat it clearly (``NavConfig.region_hold``).

    Returns
    -------
    LumenFeatures
        ``confidence`` is ``min(1, support / 0.5) * distinctness * agreement``.
    """
    _check_inputs(depth, valid_mask, field_mask, brightness, ray_cosine)
    side = side_view(depth) if side is None else side
    slope, slope_x = _profile_slope(side.profile_y), _profile_slope(side.profile_x)
    bend = 0 if not math.isfinite(slope) or abs(slope) < config.bend_slope else int(math.copysign(1, slope))

    h, w = depth.shape
    stride = max(1, math.ceil(w / _GRID_WIDTH))
    d, valid = _on_grid(depth, stride), _on_grid(valid_mask, stride)
    field = np.ones(d.shape, dtype=bool) if field_mask is None else _on_grid(field_mask, stride)
    brightness = None if brightness is None else _on_grid(brightness, stride)
    # The field's finite samples, read again by the z map's roughness and deepest point.
    known = field & np.isfinite(d)
    usable = valid & known
    if brightness is not None:
        usable &= brightness < config.saturation_level
    blank = field & ~valid
    n_field = int(np.count_nonzero(field))
    support = float(np.count_nonzero(usable)) / n_field if n_field else 0.0
    if support < config.min_support:
        return _invalid(slope, slope_x, bend, support)

    score = _lumen_score(d, usable, blank, field, config=config,
                         divisor=None if ray_cosine is None else _ray_divisor(ray_cosine, stride,
                                                                              config.ray_distance_power),
                         brightness=brightness)
    candidates = usable | blank
    hold = held is not None and config.region_hold
    # An opening cut by the rim is judged by its darkness against its border (NavConfig.rim_opening).
    opening = (RimOpening(brightness=brightness, contrast=config.rim_opening_contrast, ring=config.rim_opening_ring,
                          solidity=config.rim_opening_solidity, blank=blank)
               if config.rim_opening and brightness is not None else None)
    choice = find_regions(score, candidates, field, stride=stride, shape=(h, w), prior=prior,
                          deep_fraction=config.deep_fraction, held=held if hold else None,
                          hold_margin=config.region_hold_margin, hold_radius=config.region_hold_radius,
                          opening=opening, shadow_blank=blank if config.rim_shadow_blank else None,
                          shadow_hug=config.rim_shadow_hug, shadow_brightness=brightness,
                          shadow_border=config.rim_shadow_border)
    best = choice.best
    if best is None:
        return _invalid(slope, slope_x, bend, support)
    lumen_x, lumen_y = best.x, best.y
    deep_point = None
    # The chosen region's widest part: where the z-deepest point and the dark blend look.
    wanted = config.depth_point > 0.0 or (brightness is not None and (config.dark_blend > 0.0
                                                                    or config.silhouette_pull > 0.0))
    part = _widest_part(choice.widest, best.mask) if wanted and not best.at_rim else None
    # The z map's roughness, read by both the z-deepest point's and the silhouette's gates.
    roughness = _z_roughness(d, known) if part is not None and (config.depth_point > 0.0
                                                                or config.silhouette_pull > 0.0) else math.inf
    if config.depth_point > 0.0 and part is not None:
        # Where the z map is smooth (Lambertian walls), its deepest part is the lumen (NavConfig.depth_point).
        deep_point = _depth_point(d, field, part, best.mask, stride=stride, shape=(h, w), fraction=config.depth_point,
                                  max_roughness=config.depth_roughness, min_share=config.depth_agreement,
                                  roughness=roughness, known=known)
    blend = config.dark_blend
    if deep_point is not None:
        lumen_x, lumen_y = deep_point
        blend = config.depth_blend
    if brightness is not None and blend > 0.0 and part is not None:
        # The cores' point jitters; the darkest tenth of the region's widest part is steady (NavConfig.dark_blend).
        # Its candidates are the choice's, without the rim bands: a blade's shadow is no part of it.
        lumen_x, lumen_y = _dark_blend((lumen_x, lumen_y), brightness, field, part, stride=stride, shape=(h, w),
                                       weight=blend)
    if (brightness is not None and config.silhouette_pull > 0.0 and part is not None
            and roughness <= config.silhouette_roughness):
        # The far lumen lies past the near wall's silhouette, the region's steepest edge (NavConfig.silhouette_pull).
        edge_point = _silhouette_point(brightness, field, part, stride=stride, shape=(h, w),
                                       share=config.silhouette_share)
        if edge_point is not None and (_outward(edge_point, (lumen_x, lumen_y), config.silhouette_outward)
                                       or _solidity(part) <= config.silhouette_solidity):
            pull = config.silhouette_pull
            lumen_x = (1.0 - pull) * lumen_x + pull * edge_point[0]
            lumen_y = (1.0 - pull) * lumen_y + pull * edge_point[1]
    # A clear winner is one compact region, compact down to its deepest core (a band along a wall
    # widens into a compact patch at the lower levels, not in its core), well ahead of its rival.
    distinctness = math.sqrt(choice.core_compactness * best.compactness) * choice.margin
    # A side view that is no ramp (a deep-reading dark patch off the lumen) claims no direction (NavConfig).
    linearity = _side_view_linearity(side, (slope_x, slope)) if config.agreement_linearity else 1.0
    agreement = _agreement((lumen_x, lumen_y), (slope_x, slope), config.bend_slope, linearity)
    confidence = min(1.0, support / _FULL_SUPPORT) * distinctness * agreement
    runner_up = choice.runner_up
    return LumenFeatures(lumen_x=lumen_x, lumen_y=lumen_y, slope=slope, slope_x=slope_x, bend=bend,
                         support=support, distinctness=distinctness, agreement=agreement,
                         confidence=confidence, valid=True, area=best.area, margin=choice.margin,
                         runner_up_x=math.nan if runner_up is None else runner_up.x,
                         runner_up_y=math.nan if runner_up is None else runner_up.y,
                         outline=best.outline, at_rim=best.at_rim, centroid_x=best.centroid_x,
                         centroid_y=best.centroid_y, held_over=choice.held_over)
