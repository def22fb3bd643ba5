"""The Rerun logging process of :class:`stream.sinks.rerun_sink.RerunSink`: owns the recording, logs every frame.

Started by the sink as ``python -m stream.sinks.rerun_child``.  It reads messages
(:func:`stream.sinks.rerun_sink.read_message`) from stdin: ``open`` first (the fields of
:class:`~stream.sinks.rerun_sink.ChildTargets`), then ``static`` with the first frame (those
of :class:`~stream.sinks.rerun_sink.StaticLayout`) and one ``frame`` per frame (see
:meth:`stream.sinks.rerun_sink.RerunSink._payload`).  Its replies go to its stdout, which it
keeps for them alone (anything else printed goes to stderr):

- ``ready`` (``viewer_memory_limit``) or ``failed`` (``what``: ``"output"`` or ``"viewer"``, ``reason``)
  once the targets are open;
- ``lost`` (``index``, ``reason``) for a frame Rerun could not take;
- ``done`` (``failure``: None when every target got everything) at the end.

EOF on stdin is the end, whether the sink closed the pipe or its process died (even by
SIGKILL): the child flushes, disconnects and exits, so no file is left without its tail
and no process outlives the run by more than the flush (:data:`END_MARGIN_S`).  It ignores
SIGINT and SIGTERM: the pipeline process coordinates the stop and closes the pipe after the
last frame.

Entity paths::

    camera/image           Pinhole at the input size (static) and the input frame as JPEG
    camera/image/highlight saliva highlight pixels (points over the image)
    camera/image/steer     steering arrow from the image centre
    camera/depth           Pinhole at the display size (static) and the DepthImage: a 3-D surface
    sfs/brightness         preprocessed grayscale that SFS shaded from (display size)
    sfs/top_view           contour levels of the 3-D contour map (segmentation, display size)
    sfs/top_view/lumen     measured lumen centroid
    side_view/{profile,lower,upper}   per-row depth profile and its envelope
    side_view/slope                   navigation's fitted descending slope of that profile
    metrics/{fps,latency_ms,stage_ms/<stage>}
    nav/{lumen,steer}                 x and y of the measured lumen and the smoothed steering point
    nav/{confidence,slope}
"""

from __future__ import annotations

import os
import signal
import sys
from typing import IO, Any

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from stream.errors import StreamError
from stream.sinks import GRPC_PORT, grpc_url
from stream.sinks.rerun_sink import ChildTargets, StaticLayout, read_message, write_message

APPLICATION_ID = "oralstream"
#: The spawned viewer drops the oldest data beyond this; a long run must not eat the machine.
VIEWER_MEMORY_LIMIT = "25%"
#: The normalized depth d in [0, 1] is shown at distance DEPTH_NEAR + d * (1 - DEPTH_NEAR):
#: relative depth has no scale, the offset keeps the nearest wall off the camera centre,
#: and Rerun reserves 0 for "no depth", which is where NaN goes.
DEPTH_NEAR = 0.25
#: The shown depth is logged as uint16 in units of 1 / DEPTH_METER (a 1e-4 step, far below
#: what the colormap or the 3-D view can show); 0 is Rerun's "no depth".
DEPTH_METER = 10_000.0
#: Annotation classes: the highlight points, and the steering arrow's two states.
HIGHLIGHT_CLASS = 1
ADVANCE_CLASS = 1
HOLD_CLASS = 2
#: Seconds past the flush timeout the end may take (Rerun's disconnect waits about 5 s for
#: a gone viewer) before SIGALRM ends the child regardless: what the flush delivered is on
#: disk by then, and a child whose pipeline process was killed outlives it by at most the
#: flush timeout plus this (6 s with ``--connect``).
END_MARGIN_S = 5


class ViewerStartError(StreamError, RuntimeError):
    """The desktop viewer could not be started."""


def _blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera/image", name="camera"),
                rrb.Spatial2DView(origin="sfs/brightness", name="brightness (SFS input)"),
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="/", contents=["camera/depth"], name="depth 3-D"),
                rrb.Horizontal(
                    rrb.Spatial2DView(origin="sfs/top_view", name="top view"),
                    rrb.Spatial2DView(origin="side_view", name="side view (depth per row)"),
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="nav", name="steering"),
                rrb.TimeSeriesView(origin="metrics", name="timing"),
            ),
            column_shares=[2, 2, 1],
        ),
        collapse_panels=True,
    )


def _depth_u16(depth: np.ndarray) -> np.ndarray:
    """Normalized depth (NaN = none) to the shown depth ``DEPTH_NEAR + d * (1 - DEPTH_NEAR)`` in uint16 units."""
    shown = depth * np.float32((1.0 - DEPTH_NEAR) * DEPTH_METER) + np.float32(DEPTH_NEAR * DEPTH_METER)
    return np.nan_to_num(shown, nan=0.0, copy=False).astype(np.uint16)


def _level_colors(n_levels: int) -> list[tuple[int, int, int]]:
    """One colour per contour level, 0 (near) to n_levels - 1 (deep), as the paper's figures: deep is blue."""
    ramp = np.linspace(255, 0, n_levels).astype(np.uint8).reshape(-1, 1)
    bgr = cv2.applyColorMap(ramp, cv2.COLORMAP_JET).reshape(-1, 3)
    return [(int(r), int(g), int(b)) for b, g, r in bgr]


def _finite_runs(values: np.ndarray) -> list[np.ndarray]:
    """Indices of the maximal runs of finite values (a line strip must not cross a NaN gap)."""
    finite = np.isfinite(values)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], finite.astype(np.int8), [0]))))
    return [np.arange(start, stop) for start, stop in zip(edges[::2], edges[1::2], strict=True) if stop - start > 1]


def _profile_strips(profile: np.ndarray, *, width: float) -> list[np.ndarray]:
    """Side view strips: x = depth scaled to ``width`` pixels, y = image row."""
    strips = []
    for rows in _finite_runs(profile):
        strips.append(np.column_stack((profile[rows] * width, rows)).astype(np.float32))
    return strips


def _slope_line(profile: np.ndarray, slope: float, *, width: float) -> np.ndarray | None:
    """The side view's fitted descending-slope line, in the side view's coordinates.

    ``slope`` is navigation's least-squares slope of ``profile`` against the row coordinate
    normalized to -1..1 (``nav.features``); the line passes through the profile's mean at
    the mean coordinate of its finite rows, as a least-squares line does.
    """
    rows = np.flatnonzero(np.isfinite(profile))
    if rows.size < 2:
        return None
    coord = (rows - (profile.size - 1) / 2.0) / (profile.size / 2.0)
    intercept = float(profile[rows].mean()) - slope * float(coord.mean())
    ends = np.array([rows[0], rows[-1]], np.float64)
    depth = intercept + slope * (ends - (profile.size - 1) / 2.0) / (profile.size / 2.0)
    return np.column_stack((depth * width, ends)).astype(np.float32)


class RerunLogger:
    """The recording and everything logged to it.

    Parameters
    ----------
    targets : ChildTargets
        Where the data goes.

    Raises
    ------
    ViewerStartError
        The desktop viewer did not start.
    RuntimeError
        Rerun could not open a target (e.g. the .rrd header on a full disk).
    """

    def __init__(self, targets: ChildTargets) -> None:
        self._targets = targets
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=targets.recording_id)
        self._layout: StaticLayout | None = None
        # Strict mode turns a frame Rerun cannot take into ValueError/TypeError, which the
        # sink counts (and reports once), instead of a RerunWarning per frame on stderr.
        rr.set_strict_mode(True)
        sinks: list[rr.sinks.LogSinkLike] = []
        if targets.rrd:
            # Without the footer (an index of every chunk, for random access) the file sink's
            # memory stays flat: the footer's index is held in memory until the file is closed,
            # ~7 KiB per chunk, about one chunk per frame (4-7 MiB more per 1000 frames, 0.4-0.7
            # GiB an hour at 30 fps; measured in docs/faults.md's soak).  The file is a valid
            # .rrd that the viewer, `rerun rrd print` and rerun.chunk.RrdReader.stream() read
            # front to back; `rerun rrd optimize` adds a footer offline.
            sinks.append(rr.FileSink(targets.rrd, write_footer=False))
        sinks.extend(rr.GrpcSink(url) for url in targets.grpc_urls)
        if targets.spawn:
            try:
                rr.spawn(connect=False, port=GRPC_PORT, memory_limit=VIEWER_MEMORY_LIMIT, recording=self._rec)
            except RuntimeError as exc:
                raise ViewerStartError(str(exc)) from exc
            sinks.append(rr.GrpcSink(grpc_url("127.0.0.1")))
        self._rec.set_sinks(*sinks)
        self._rec.send_blueprint(_blueprint())

    def log_static(self, layout: StaticLayout) -> None:
        """Log what does not change from frame to frame, once; per frame only positions and classes follow."""
        self._layout = layout
        rec = self._rec
        display_width, display_height = layout.display
        for entity, (h, w), (fx, fy, cx, cy) in (("camera/image", (layout.height, layout.width), layout.image_pinhole),
                                                 ("camera/depth", (display_height, display_width),
                                                  layout.depth_pinhole)):
            rec.log(entity, rr.Pinhole(focal_length=[fx, fy], principal_point=[cx, cy], width=w, height=h,
                                       camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=DEPTH_NEAR),
                    static=True)
        rec.log("camera/image/highlight", rr.AnnotationContext([(HIGHLIGHT_CLASS, "saliva highlight", (255, 0, 255))]),
                static=True)
        rec.log("camera/image/highlight", rr.Points2D.from_fields(radii=0.5, class_ids=HIGHLIGHT_CLASS), static=True)
        rec.log("camera/image/steer", rr.AnnotationContext([(ADVANCE_CLASS, "advance", (0, 220, 0)),
                                                            (HOLD_CLASS, "hold", (255, 160, 0))]), static=True)
        # Normalized coordinates span -1..1 over the half width/height around the centre.
        rec.log("camera/image/steer", rr.Arrows2D.from_fields(origins=[(layout.width / 2.0, layout.height / 2.0)],
                                                              radii=2.0), static=True)
        levels = [(k + 1, f"level {k}", color) for k, color in enumerate(_level_colors(self._targets.n_levels))]
        rec.log("sfs/top_view", rr.AnnotationContext(levels), static=True)
        rec.log("sfs/top_view/lumen", rr.Points2D.from_fields(radii=4.0, colors=[(255, 255, 255)], labels=["lumen"]),
                static=True)
        rec.log("side_view/slope", rr.LineStrips2D.from_fields(colors=[(255, 80, 80)], labels=["slope"]), static=True)
        rec.log("nav/lumen", rr.SeriesLines(names=["lumen x (measured)", "lumen y (measured)"],
                                            colors=[(200, 120, 0), (240, 190, 90)]), static=True)
        rec.log("nav/steer", rr.SeriesLines(names=["steer x (smoothed)", "steer y (smoothed)"],
                                            colors=[(0, 160, 255), (120, 210, 255)]), static=True)

    def log_frame(self, payload: dict[str, Any]) -> None:
        """Log one frame; raises ValueError/TypeError (strict mode) or cv2.error for data Rerun cannot take."""
        layout = self._layout
        if layout is None:
            raise ValueError(f"frame {payload['index']} came before the static layout")
        rec = self._rec
        rec.set_time("frame", sequence=payload["index"])
        rec.set_time("media_time", duration=np.timedelta64(payload["timestamp_ns"], "ns"))
        rec.log("camera/image", rr.EncodedImage(contents=payload["jpeg"], media_type="image/jpeg"))
        if "depth" in payload:
            self._log_depth(payload)
        if payload["nav"] is not None:
            self._log_nav(payload, layout)
        self._log_metrics(payload)

    def _log_depth(self, payload: dict[str, Any]) -> None:
        rec = self._rec
        # Display data goes in the smallest form that shows it without visible loss: uint16
        # depth, highlight pixels as points, JPEG brightness and uint8 levels, rather than
        # float32 depth and full-frame uint8 / uint16 images, cut the sink's CPU per 640x480
        # frame from ~15 to ~11 ms (encoding and writing the .rrd), measured side by side; the
        # display size, styling logged once and x/y series in pairs took it to ~7 ms.
        rec.log("camera/depth", rr.DepthImage(_depth_u16(payload["depth"]), meter=DEPTH_METER, colormap="turbo"))
        rec.log("camera/image/highlight", rr.Points2D.from_fields(positions=payload["highlights"]))
        brightness = cv2.convertScaleAbs(payload["brightness"], alpha=255.0)
        ok, jpeg = cv2.imencode(".jpg", brightness, [cv2.IMWRITE_JPEG_QUALITY, self._targets.jpeg_quality])
        if not ok:
            raise ValueError(f"OpenCV could not encode the brightness of frame {payload['index']} as JPEG")
        rec.log("sfs/brightness", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
        # Level -1 (no estimate) becomes class 0, level k class k + 1 (n_levels <= 64 fits in uint8).
        rec.log("sfs/top_view", rr.SegmentationImage((payload["levels"] + 1).astype(np.uint8)))
        height = float(len(payload["profile_y"]))
        for name in ("profile", "lower", "upper"):
            rec.log(f"side_view/{name}", rr.LineStrips2D(_profile_strips(payload[f"{name}_y"], width=height)))

    def _log_nav(self, payload: dict[str, Any], layout: StaticLayout) -> None:
        nav = payload["nav"]
        rec = self._rec
        # x and y of a point are measured (or smoothed) together: one entity, two series.
        lumen_known = np.isfinite(nav["lumen_x"]) and np.isfinite(nav["lumen_y"])
        steer_known = np.isfinite(nav["steer_x"]) and np.isfinite(nav["steer_y"])
        if lumen_known:
            rec.log("nav/lumen", rr.Scalars([nav["lumen_x"], nav["lumen_y"]]))
        if steer_known:
            rec.log("nav/steer", rr.Scalars([nav["steer_x"], nav["steer_y"]]))
        for name in ("confidence", "slope"):
            if np.isfinite(nav[name]):
                rec.log(f"nav/{name}", rr.Scalars(nav[name]))
        if steer_known:
            vector = (nav["steer_x"] * layout.width / 2.0, nav["steer_y"] * layout.height / 2.0)
            rec.log("camera/image/steer", rr.Arrows2D.from_fields(vectors=[vector], class_ids=ADVANCE_CLASS
                                                                  if nav["advance"] else HOLD_CLASS))
        if np.isfinite(nav["slope"]) and "profile_y" in payload:
            line = _slope_line(payload["profile_y"], nav["slope"], width=float(layout.height))
            if line is not None:
                rec.log("side_view/slope", rr.LineStrips2D.from_fields(strips=[line]))
        if lumen_known:
            # On the top view, which is at the display size.
            display_width, display_height = layout.display
            lumen = (display_width / 2.0 * (1.0 + nav["lumen_x"]), display_height / 2.0 * (1.0 + nav["lumen_y"]))
            rec.log("sfs/top_view/lumen", rr.Points2D.from_fields(positions=[lumen]))

    def _log_metrics(self, payload: dict[str, Any]) -> None:
        rec = self._rec
        if payload["fps"] is not None:
            rec.log("metrics/fps", rr.Scalars(payload["fps"]))
        if payload["latency_ms"] is not None:
            rec.log("metrics/latency_ms", rr.Scalars(payload["latency_ms"]))
        for stage, duration_ms in payload["stage_ms"].items():
            rec.log(f"metrics/stage_ms/{stage}", rr.Scalars(duration_ms))

    def finish(self) -> str | None:
        """Flush to every target and disconnect; why not everything was delivered, or None."""
        try:
            self._rec.flush(timeout_sec=self._targets.flush_timeout_s)
        except RuntimeError as exc:
            return str(exc)
        finally:
            self._rec.disconnect()
        return None


def serve(requests: IO[bytes], replies: IO[bytes]) -> int:
    """Log what ``requests`` carries until it ends (see the module docstring); returns the exit status."""
    opening = read_message(requests)
    if opening is None:
        return 0  # the sink went away before sending anything
    targets = ChildTargets(**opening[1])
    try:
        logger = RerunLogger(targets)
    except ViewerStartError as exc:
        _reply(replies, "failed", what="viewer", reason=str(exc))
        return 1
    except RuntimeError as exc:
        _reply(replies, "failed", what="output", reason=str(exc))
        return 1
    _reply(replies, "ready", viewer_memory_limit=VIEWER_MEMORY_LIMIT)
    while (message := read_message(requests)) is not None:
        kind, fields = message
        if kind == "static":
            logger.log_static(StaticLayout(**fields))
            continue
        try:
            logger.log_frame(fields)
        except (ValueError, TypeError, cv2.error) as exc:
            _reply(replies, "lost", index=fields["index"], reason=str(exc))
    # The end bounds the rest: a disconnect stuck on a gone viewer must not keep the process.
    signal.alarm(int(targets.flush_timeout_s) + END_MARGIN_S)
    _reply(replies, "done", failure=logger.finish())
    return 0


def _reply(replies: IO[bytes], kind: str, **fields: Any) -> None:
    try:
        write_message(replies, kind, fields)
    except BrokenPipeError:
        return  # the sink's process is gone (killed): the logging goes on to the end of its data regardless


def main() -> int:
    """Entry point of the child: keep stdout for the replies, ignore the stop signals, serve stdin."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(signum, signal.SIG_IGN)
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    return serve(sys.stdin.buffer, replies)


if __name__ == "__main__":
    sys.exit(main())
