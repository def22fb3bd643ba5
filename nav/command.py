"""The steering command published on ``/nav/command`` once per frame.

Coordinates follow the image convention of the paper's top view: x to the right,
y down, both normalized to -1..1 over the half width and half height, origin at the
image centre.  A lumen up-left of centre has negative x and negative y, and so does
the steering direction toward it.  With intrinsics ``fx, fy`` of a W x H image, a point
``(x, y)`` is the ray ``(x W / (2 fx), y H / (2 fy), 1)`` in the camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: The values of :attr:`NavCommand.reason`.
REASONS = ("ok", "dark", "overexposed", "covered", "blur", "no_region", "low_confidence", "gated")


@dataclass(frozen=True, slots=True)
class NavCommand:
    """One frame's navigation output.

    Attributes
    ----------
    frame : int
        Index of the frame the command was computed from.
    timestamp_ns : int
        That frame's timestamp (ns).
    lumen_x, lumen_y : float
        Raw measured lumen centroid, this frame only (normalized image coordinates); NaN
        when the frame gave no measurement.
    slope : float
        Side-view descending slope: least-squares slope of the per-row median depth
        against normalized y (normalized depth per normalized half height).  Positive:
        deeper toward the bottom of the image, the elbow bends toward +y.  NaN when fewer
        than three rows have depth.
    steer_x, steer_y : float
        Kalman-smoothed point the tip should turn toward (normalized image coordinates;
        may leave -1..1 while coasting extrapolates past the edge).  NaN while the filter
        has no state (before the first measurement, after ``reset_gap_s`` without one):
        hold still.
    advance : bool
        True when moving forward is judged safe: this frame's measurement was accepted,
        the smoothed lumen is within ``NavConfig.advance_radius`` of the centre (ahead, not
        off to a wall) and the confidence is at least ``NavConfig.advance_confidence`` (with the
        hysteresis of ``NavConfig.confidence_margin``: reached + margin to start; it stops below
        ``advance_confidence`` itself, which forward motion never undercuts), the last
        ``NavConfig.advance_settle_frames`` frames passed the quality gates, and at most
        ``NavConfig.advance_max_saturated`` of the field is saturated.
    confidence : float
        Evidence behind this frame's measurement, 0..1: support x distinctness of the
        deep region x agreement of the top and side views.
    valid : bool
        False when the frame gave nothing to steer by (blank, saturated, occluded, or too
        little evidence: confidence below ``NavConfig.min_confidence``, with the hysteresis of
        ``NavConfig.confidence_margin``: a frame becomes valid at ``min_confidence + margin``, or at
        ``min_confidence - margin`` when a lost track's point is found again where it was last valid
        (``NavConfig.rejoin``), and stays valid down to ``min_confidence - margin``).
    innovation_nis : float
        Normalized innovation squared of the measurement (Mahalanobis distance squared);
        NaN when no measurement was offered to the filter or it (re)started on it.
    gated : bool
        True when the measurement was rejected by the chi-square gate.
    coasting : bool
        True when the filter only predicted on this frame (no valid measurement, or gated).
    bend : int
        Bend direction read from ``slope``: +1 toward +y (down), -1 toward -y (up), 0 when
        ``|slope|`` is below ``NavConfig.bend_slope``.
    support : float
        Fraction of the field of view with a usable (valid, unsaturated) depth, 0..1 (NaN in a command
        built by hand without it).
    reason : str
        Why the frame is (not) valid, one of :data:`REASONS`: ``"ok"`` (a measurement was accepted);
        a frame-quality gate failed before any measurement (:mod:`nav.quality`): ``"dark"``,
        ``"overexposed"``, ``"covered"``, ``"blur"``; ``"no_region"`` (too little usable field or no
        candidate region); ``"low_confidence"`` (below ``min_confidence`` with its hysteresis);
        ``"gated"`` (the filter's chi-square gate rejected the measurement: ``valid`` stays true, the
        measurement was usable, ``gated`` is true).  Every other reason but ``"ok"`` comes with
        ``valid`` false; all of them with coasting and no advance.
    margin : float
        The chosen lumen region's score margin over the runner-up, ``1 - runner_up / best``, 0..1
        (1 without a rival, :mod:`nav.regions`); NaN when no region was chosen.
    runner_up_x, runner_up_y : float
        The runner-up region's lumen point (normalized image coordinates); NaN when there is none.
    outline : tuple of (x, y)
        The chosen region's outline in normalized image coordinates, at most 32 points; empty
        when no region was chosen.
    at_rim : bool
        The chosen region runs out of the field: ``lumen_x, lumen_y`` is where it meets the rim,
        not its centroid.
    """

    frame: int
    timestamp_ns: int
    lumen_x: float
    lumen_y: float
    slope: float
    steer_x: float
    steer_y: float
    advance: bool
    confidence: float
    valid: bool
    innovation_nis: float
    gated: bool
    coasting: bool
    bend: int = 0
    support: float = math.nan
    reason: str = "ok"
    margin: float = math.nan
    runner_up_x: float = math.nan
    runner_up_y: float = math.nan
    outline: tuple[tuple[float, float], ...] = ()
    at_rim: bool = False

    def to_json_dict(self) -> dict[str, Any]:
        """Plain dict for JSON: NaN becomes ``None`` (JSON has no NaN)."""
        # Field by field: every field is a scalar but ``outline``, rebuilt below, so this is
        # ``dataclasses.asdict`` without its deep copies (0.45 -> ~0.02 ms a command).
        out = {name: getattr(self, name) for name in self.__dataclass_fields__}
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
        out["outline"] = [list(point) for point in self.outline]
        return out
