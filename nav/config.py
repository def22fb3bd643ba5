"""Typed, validated configuration of the navigation stage."""

from __future__ import annotations

from dataclasses import dataclass

from nav.errors import NavConfigError


@dataclass(frozen=True, slots=True)
class NavConfig:
    """Parameters of the lumen features and the steering Kalman filter.

    Attributes
    ----------
    deep_fraction : float
        The lumen is the deepest ``deep_fraction`` of the valid depth pixels.
    process_noise : float
        Spectral density of the white-acceleration process noise (normalized image
        units^2 / s^3).
    measurement_noise : float
        Standard deviation of a full-confidence lumen measurement (normalized units).
    gate_chi2 : float
        Mahalanobis gate on the innovation (chi-square, 2 degrees of freedom).
    max_gated : int
        After this many consecutive gated measurements the gate opens (re-acquire).
    reset_gap_s : float
        A gap between frames longer than this resets the filter.
    min_confidence : float
        Measurements below this confidence are not used (predict only).
    """

    deep_fraction: float = 0.1
    process_noise: float = 2.0
    measurement_noise: float = 0.05
    gate_chi2: float = 13.8
    max_gated: int = 5
    reset_gap_s: float = 1.0
    min_confidence: float = 0.2

    def __post_init__(self) -> None:
        checks = [
            (0.0 < self.deep_fraction < 1.0, "deep_fraction must be in (0, 1)", self.deep_fraction),
            (self.process_noise > 0.0, "process_noise must be > 0", self.process_noise),
            (self.measurement_noise > 0.0, "measurement_noise must be > 0", self.measurement_noise),
            (self.gate_chi2 > 0.0, "gate_chi2 must be > 0", self.gate_chi2),
            (isinstance(self.max_gated, int) and self.max_gated >= 1, "max_gated must be an integer >= 1",
             self.max_gated),
            (self.reset_gap_s > 0.0, "reset_gap_s must be > 0", self.reset_gap_s),
            (0.0 <= self.min_confidence <= 1.0, "min_confidence must be in [0, 1]", self.min_confidence),
        ]
        for ok, message, value in checks:
            if not ok:
                raise NavConfigError(f"{message}, got {value!r}")
