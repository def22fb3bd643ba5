"""The one frame type that flows through the pipeline.

A :class:`Frame` is frozen: each stage returns ``frame.with_(depth=...)`` instead of
mutating what it received, so a sink can hold a frame while the next is computed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from nav.command import NavCommand
    from sfs.depth import DepthResult


@dataclass(frozen=True, slots=True)
class Frame:
    """One image and everything computed from it.

    Attributes
    ----------
    index : int
        0-based position of the frame in its source (not counting frames the source
        failed to read; a live source's dropped frames do consume indices).
    timestamp_ns : int
        Media time in integer nanoseconds: the container's presentation time for a file,
        the capture time for a live camera, the recorded log time for a replay.  ``nav``
        takes its ``dt`` from this, never from a clock.
    image : ndarray, shape (H, W, 3) uint8 BGR, or (H, W) uint8/uint16 gray
        The input image as the source delivered it.
    source : str
        The source's URI as the user gave it.
    capture_ns : int
        ``time.monotonic_ns()`` when the source delivered the frame; used only to
        measure latency, never as data.
    depth : DepthResult or None
        Added by the SFS stage.
    nav : NavCommand or None
        Added by the navigation stage.
    timings_ns : Mapping[str, int]
        Wall time each stage spent on this frame, by stage name.
    camera_jpeg : bytes or None
        The JPEG file ``image`` was decoded from, when the source had one (an MJPG video, a
        replayed recording): the sinks store these bytes instead of encoding ``image`` again.
    """

    index: int
    timestamp_ns: int
    image: np.ndarray
    source: str
    capture_ns: int = 0
    depth: DepthResult | None = None
    nav: NavCommand | None = None
    timings_ns: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    camera_jpeg: bytes | None = None

    def with_(self, **changes: Any) -> Frame:
        """Return a copy with ``changes`` applied (``dataclasses.replace``, an unknown name a TypeError).

        The fields by name and the constructor called once: ``replace``'s generic walk over the fields took
        2.5x as long (10.6 against 4.3 us), and a frame takes five copies on its way through the loop.
        """
        fields = {"index": self.index, "timestamp_ns": self.timestamp_ns, "image": self.image, "source": self.source,
                  "capture_ns": self.capture_ns, "depth": self.depth, "nav": self.nav, "timings_ns": self.timings_ns,
                  "camera_jpeg": self.camera_jpeg}
        fields.update(changes)
        return type(self)(**fields)

    def with_timing(self, stage: str, duration_ns: int) -> Frame:
        """Return a copy with ``stage``'s wall time recorded."""
        timings = dict(self.timings_ns)
        timings[stage] = int(duration_ns)
        return self.with_(timings_ns=MappingProxyType(timings))
