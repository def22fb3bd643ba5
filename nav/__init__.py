"""Navigation core: depth maps and timestamps in, a steering command out (pure, no clock, no I/O).

Start with :class:`nav.navigator.Navigator`.
"""

from __future__ import annotations

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavConfigError, NavError, NavInputError, NavTimestampError
from nav.features import LumenFeatures, lumen_features
from nav.filter import FilterStep, SteeringFilter
from nav.navigator import DepthLike, Navigator

__all__ = [
    "DepthLike",
    "FilterStep",
    "LumenFeatures",
    "NavCommand",
    "NavConfig",
    "NavConfigError",
    "NavError",
    "NavInputError",
    "NavTimestampError",
    "Navigator",
    "SteeringFilter",
    "lumen_features",
]
