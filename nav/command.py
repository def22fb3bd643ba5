"""The steering command published on ``/nav/command`` once per frame.

Coordinates follow the image convention of the paper's top view: x to the right,
y down, both normalized to -1..1 over the half width and half height, origin at the
image centre.  A lumen up-left of centre has negative x and negative y, and so does
the steering direction toward it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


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
        Raw measured lumen centroid (normalized image coordinates); NaN when not measured.
    slope : float
        Side-view descending slope of the depth profile (normalized depth per normalized
        image height); NaN when not measured.
    steer_x, steer_y : float
        Kalman-smoothed direction the tip should turn toward (normalized image coordinates).
    advance : bool
        True when moving forward is judged safe: the lumen is ahead and not a wall.
    confidence : float
        Evidence behind this frame's measurement, 0..1.
    valid : bool
        False when the frame gave nothing to steer by (blank, saturated, occluded).
    innovation_nis : float
        Normalized innovation squared of the measurement (Mahalanobis distance squared);
        NaN when no measurement was offered to the filter.
    gated : bool
        True when the measurement was rejected by the chi-square gate.
    coasting : bool
        True when the filter only predicted on this frame.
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

    def to_json_dict(self) -> dict[str, Any]:
        """Plain dict for JSON: NaN becomes ``None`` (JSON has no NaN)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
        return out
