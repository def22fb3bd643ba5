"""What the Rerun sink and its logging child (:mod:`stream.sinks.rerun_child`) agree on: the messages' fields,
the shown depth's units and the names of the .rrd segments.

Kept apart from :mod:`stream.sinks.rerun_sink` so that the child imports nothing it does not use (the
sink's module imports OpenCV and the pipeline's configuration, hence ``sfs``).
"""

from __future__ import annotations

from dataclasses import dataclass

from stream.outputs import ALTERNATE_PART_SUFFIX, PART_SUFFIX, numbered_sibling

#: The normalized depth d in [0, 1] is shown at distance DEPTH_NEAR + d * (1 - DEPTH_NEAR):
#: relative depth has no scale, the offset keeps the nearest wall off the camera centre,
#: and Rerun reserves 0 for "no depth", which is where NaN goes.
DEPTH_NEAR = 0.25
#: The shown depth is logged as uint16 in units of 1 / DEPTH_METER (a 1e-4 step, far below
#: what the colormap or the 3-D view can show); 0 is Rerun's "no depth".
DEPTH_METER = 10_000.0


@dataclass(frozen=True, slots=True)
class ChildTargets:
    """What the child logs to, and how (the first message it reads).

    Attributes
    ----------
    recording_id : str
        The recording's id in the viewer.
    rrd : str or None
        Save to this .rrd file (the first segment: :func:`rrd_segment_path`).
    rrd_segment_ns : int
        Media time each .rrd segment holds (ns); 0: one file.
    grpc_urls : tuple of str
        Stream to the viewers (or served viewer) at these URLs.
    spawn : bool
        Start the desktop viewer and stream to it.
    flush_timeout_s : float
        How long the final flush waits.
    level_colors : tuple of (int, int, int)
        The top view's colour of each contour level, near to deep (``(r, g, b)``).
    stale_segments : tuple of str
        Later segments of an earlier run saved under the same name (``run.003.rrd``, Rerun files,
        found at the start): those beyond this run's last segment are removed once this run's
        segments are in place, so ``rerun run.rrd run.0*.rrd`` never mixes two runs.
    """

    recording_id: str
    rrd: str | None
    rrd_segment_ns: int
    grpc_urls: tuple[str, ...]
    spawn: bool
    flush_timeout_s: float
    level_colors: tuple[tuple[int, int, int], ...]
    stale_segments: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class StaticLayout:
    """The static data, sent with the first frame: the two pinholes and the display size.

    Attributes
    ----------
    height, width : int
        Input frame size (px).
    display : tuple of int
        ``(width, height)`` the SFS outputs are shown at.
    image_pinhole, depth_pinhole : tuple of float
        ``(fx, fy, cx, cy)`` at the input size and at the display size.
    """

    height: int
    width: int
    display: tuple[int, int]
    image_pinhole: tuple[float, float, float, float]
    depth_pinhole: tuple[float, float, float, float]


def rrd_segment_path(rrd: str, segment: int) -> str:
    """Name of .rrd segment ``segment`` of a recording saved to ``rrd``: ``run.rrd``, ``run.001.rrd``, ...

    The one place that names the .rrd files.  All segments hold the same recording (one id),
    so ``rerun run.rrd run.001.rrd`` shows one timeline.  When ``rrd`` is the output guard's
    temporary name (``run.rrd.part``, :mod:`stream.outputs`), the later segments are named
    after the user's ``run.rrd``, not after the temporary name.
    """
    if segment == 0:
        return rrd
    return str(numbered_sibling(rrd_final_path(rrd), segment))


def rrd_final_path(rrd: str) -> str:
    """The name the first segment ends under: ``rrd`` without the output guard's temporary suffix."""
    for suffix in (ALTERNATE_PART_SUFFIX, PART_SUFFIX):
        if rrd.endswith(suffix):
            return rrd[: -len(suffix)]
    return rrd


def rrd_segment_write_path(rrd: str, segment: int) -> str:
    """Where segment ``segment`` is written while the run goes on.

    Segment 0 is ``rrd`` itself (the output guard publishes it at the end of the run); each
    later one is written as ``<its name>.part`` and renamed to its name when the recording
    is closed, so a killed run leaves only ``.part`` files, never a cut file under a final name.
    """
    return rrd if segment == 0 else rrd_segment_path(rrd, segment) + PART_SUFFIX
