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
    camera/image/steer     steering arrow from the image centre (only on frames with a steering point)
    camera/image/lumen_region  the chosen lumen region's outline (green: valid, orange: not)
    camera/image/runner_up the runner-up region's centre
    camera/image/status    the command's reason (ok, covered, overexposed, dark, ...) in the corner
    camera/depth           Pinhole at the display size (static) and the DepthImage: a 3-D surface
    sfs/brightness         preprocessed grayscale that SFS shaded from (display size)
    sfs/top_view           contour levels of the 3-D contour map (segmentation, display size)
    sfs/top_view/lumen     measured lumen centroid
    side_view/lines        per-row depth profile, its envelope and navigation's fitted slope (one class each)
    side_view/axes         the side view's axes, ticks and their labels (static)
    metrics/{fps,latency_ms,stage_ms}   stage_ms: one series per pipeline stage
    nav/{lumen,steer}                 x and y of the measured lumen and the smoothed steering point
    nav/{confidence,slope,margin}

Everything per frame is gathered into a batch (:class:`ColumnBatch`) and sent as arrow
columns (``rerun_bindings.send_arrow_chunk``, what ``rr.send_columns`` calls), one chunk
per entity per batch, every :data:`FLUSH_S` of wall time when
a viewer is a target (:data:`FILE_FLUSH_S` when the only target is a file) or every
:data:`FLUSH_MAX_FRAMES` frames: per frame only Python lists grow, and Rerun converts each
batch's arrays at once.  Each row carries its whole archetype (an image its format, an
arrow its origin and class), so an entity exists only where its required component does:
a run where navigation is never valid has no arrow, and no "component does not exist"
error in the viewer.

The child does not import the ``rerun`` Python package, only its native module
``rerun_bindings`` and pyarrow: :mod:`stream.sinks.rerun_arrow` builds each archetype's
columns, the static data and the blueprint as the package would (a test compares them).
That import took ~0.4 s of CPU at every start, more than the rest of the child's start-up.
"""

from __future__ import annotations

import atexit
import os
import signal
import time
from collections.abc import Callable, Sequence
from typing import IO, Any

import numpy as np
import pyarrow as pa
import rerun_bindings as bindings

from stream.errors import StreamError
from stream.palette import NO_ESTIMATE_RGB
from stream.sinks import rerun_arrow as ra
from stream.sinks.rerun_protocol import (
    DEPTH_METER,
    DEPTH_NEAR,
    ChildTargets,
    StaticLayout,
    rrd_segment_path,
    rrd_segment_write_path,
)
from stream.sinks.rerun_targets import GRPC_PORT, grpc_url
from stream.wire import read_message, write_message

APPLICATION_ID = "oralstream"
#: The spawned viewer drops the oldest data beyond this; a long run must not eat the machine.
VIEWER_MEMORY_LIMIT = "25%"
#: Annotation classes: the highlight points, and the steering arrow's two states.
HIGHLIGHT_CLASS = 1
ADVANCE_CLASS = 1
HOLD_CLASS = 2
#: Classes of ``side_view/lines``: ``(class id, label, colour)``.
SIDE_CLASSES = ((1, "median depth per row", (80, 160, 255)), (2, "min depth per row", (60, 110, 170)),
                (3, "max depth per row", (60, 110, 170)), (4, "fitted slope (navigation)", (255, 80, 80)))
PROFILE_CLASS, LOWER_CLASS, UPPER_CLASS, SLOPE_CLASS = (entry[0] for entry in SIDE_CLASSES)
#: Seconds of wall time a batch gathers frames before it is sent, with a viewer to keep live:
#: the latency Rerun's own batcher has by default (``ChunkBatcherConfig.DEFAULT``).  A batch
#: is sent when a frame arrives after this (or at the end): a stalled source holds the last one.
FLUSH_S = 0.2
#: The same with a file as the only target: longer batches, fewer chunks (each chunk is an
#: entry of the footer's index, which the file sink holds in memory until the file closes).
FILE_FLUSH_S = 1.0
#: A batch is sent at this many frames regardless (bounds what it holds: ~20 MB at 640x480).
FLUSH_MAX_FRAMES = 120
#: Seconds past the flush timeout the end may take (Rerun's disconnect waits about 5 s for
#: a gone viewer) before SIGALRM ends the child regardless: what the flush delivered is on
#: disk by then, and a child whose pipeline process was killed outlives it by at most the
#: flush timeout plus this (6 s with ``--connect``).
END_MARGIN_S = 5


class ViewerStartError(StreamError, RuntimeError):
    """The desktop viewer could not be started."""


#: The viewer's layout (:func:`stream.sinks.rerun_arrow.blueprint_entries`): what
#: ``rrb.Horizontal(rrb.Vertical(rrb.Spatial2DView(origin="camera/image", name="camera"), ...),
#: ..., column_shares=[2, 2, 1])`` with ``collapse_panels=True`` describes.
BLUEPRINT = ("horizontal",
             ("vertical", ("view", "2D", "camera/image", "camera", None),
              ("view", "2D", "sfs/brightness", "brightness (SFS input)", None)),
             ("vertical", ("view", "3D", "/", "depth 3-D", "camera/depth"),
              ("horizontal", ("view", "2D", "sfs/top_view", "top view", None),
               ("view", "2D", "side_view", "side view: depth (x) per image row (y)", None))),
             ("vertical", ("view", "TimeSeries", "nav", "steering", None),
              ("view", "TimeSeries", "metrics", "timing", None)))
BLUEPRINT_COLUMN_SHARES = (2.0, 2.0, 1.0)


def send_blueprint(rec: Any) -> None:
    """Send :data:`BLUEPRINT` to ``rec`` as ``rec.send_blueprint(...)`` does (active and default)."""
    blueprint = bindings.new_blueprint(application_id=APPLICATION_ID, make_default=False, make_thread_default=False,
                                       default_enabled=True)
    bindings.set_time_sequence("blueprint", 0, recording=blueprint)
    for entity, columns in ra.blueprint_entries(BLUEPRINT, column_shares=BLUEPRINT_COLUMN_SHARES):
        bindings.log_arrow_msg(entity, components=columns, static_=False, recording=blueprint)
    bindings.send_blueprint(bindings.memory_recording(recording=blueprint), True, True, recording=rec)


def side_strips(profiles: np.ndarray, *, width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Side view strips of many profiles (P, H) at once: ``(points (N, 2) float32, points per strip, profile of
    each strip)``, in the order of the profiles, then of the rows.

    x = depth scaled to ``width`` pixels, y = image row; one strip per maximal run of at least
    two finite values (a strip must not cross a NaN gap).  A batch's profiles go through here
    together: one profile at a time, the numpy calls' overhead cost more than their work.
    """
    count, height = profiles.shape
    finite = np.isfinite(profiles)
    padded = np.zeros((count, height + 2), np.int8)
    padded[:, 1:-1] = finite
    edges = np.diff(padded, axis=1)
    owners, starts = np.nonzero(edges == 1)
    lengths = np.nonzero(edges == -1)[1] - starts  # the stops, in the same (profile, row) order as the starts
    keep = lengths > 1
    owners, lengths = owners[keep], lengths[keep]
    # The strips' points are the finite values, less those of one-value runs, in row-major order.
    alone = finite & (padded[:, :-2] == 0) & (padded[:, 2:] == 0)
    shown = finite & ~alone
    points = np.empty((int(lengths.sum()), 2), np.float32)
    points[:, 0] = (profiles * width)[shown]
    points[:, 1] = np.nonzero(shown)[1]
    return points, lengths, owners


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


def side_axes(rows: int) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
    """The side view's axes for ``rows`` image rows: ``(line strips, label positions, labels)``.

    x is depth 0..1 drawn over ``rows`` pixels (as :func:`side_strips` draws it), y the
    image row (0 at the top, as in the image); a tick every 0.25 of depth and of the rows.
    """
    size = float(rows)
    tick = size / 40.0
    strips = [np.array([[0.0, size], [size, size]], np.float32), np.array([[0.0, 0.0], [0.0, size]], np.float32)]
    positions: list[tuple[float, float]] = []
    labels: list[str] = []
    for fraction in (0.0, 0.25, 0.5, 0.75, 1.0):
        at = fraction * size
        strips += [np.array([[at, size], [at, size + tick]], np.float32),
                   np.array([[0.0, at], [-tick, at]], np.float32)]
        positions += [(at, size + 2.5 * tick), (-2.5 * tick, at)]
        labels += [f"{fraction:g}", f"{round(fraction * (rows - 1))}"]
    positions += [(size / 2.0, size + 5.0 * tick), (-9.0 * tick, size / 2.0 + 0.125 * size)]
    labels += ["depth (0 near, 1 deep)", "image row"]
    return strips, np.array(positions, np.float32), labels


def _time_columns(rows: Sequence[tuple[int, int, Any]]) -> dict[str, pa.Array]:
    """The ``frame`` and ``media_time`` index columns of ``rows``, as ``rr.TimeColumn`` builds them."""
    indices = np.fromiter((row[0] for row in rows), np.int64, len(rows))
    times_ns = np.fromiter((row[1] for row in rows), np.int64, len(rows))
    return {"frame": pa.array(indices, pa.int64()),
            "media_time": pa.array(times_ns.astype("timedelta64[ns]"), pa.duration("ns"))}


SCALARS = ra.descriptor("Scalars", "scalars", "Scalar")
BLOB = ra.descriptor("EncodedImage", "blob", "Blob")
MEDIA_TYPE = ra.descriptor("EncodedImage", "media_type", "MediaType")
DEPTH_BUFFER = ra.descriptor("DepthImage", "buffer", "ImageBuffer")
DEPTH_FORMAT = ra.descriptor("DepthImage", "format", "ImageFormat")
DEPTH_METER_COMPONENT = ra.descriptor("DepthImage", "meter", "DepthMeter")
DEPTH_COLORMAP = ra.descriptor("DepthImage", "colormap", "Colormap")
SEGMENTATION_BUFFER = ra.descriptor("SegmentationImage", "buffer", "ImageBuffer")
SEGMENTATION_FORMAT = ra.descriptor("SegmentationImage", "format", "ImageFormat")
POINTS_POSITIONS = ra.descriptor("Points2D", "positions", "Position2D")
POINTS_RADII = ra.descriptor("Points2D", "radii", "Radius")
POINTS_COLORS = ra.descriptor("Points2D", "colors", "Color")
POINTS_LABELS = ra.descriptor("Points2D", "labels", "Text")
POINTS_SHOW_LABELS = ra.descriptor("Points2D", "show_labels", "ShowLabels")
POINTS_CLASS_IDS = ra.descriptor("Points2D", "class_ids", "ClassId")
STRIPS = ra.descriptor("LineStrips2D", "strips", "LineStrip2D")
STRIPS_RADII = ra.descriptor("LineStrips2D", "radii", "Radius")
STRIPS_CLASS_IDS = ra.descriptor("LineStrips2D", "class_ids", "ClassId")
ARROWS_VECTORS = ra.descriptor("Arrows2D", "vectors", "Vector2D")
ARROWS_ORIGINS = ra.descriptor("Arrows2D", "origins", "Position2D")
ARROWS_RADII = ra.descriptor("Arrows2D", "radii", "Radius")
ARROWS_CLASS_IDS = ra.descriptor("Arrows2D", "class_ids", "ClassId")


def spawn_viewer() -> None:
    """Start the desktop viewer listening on :data:`GRPC_PORT`, as ``rr.spawn(connect=False, ...)`` does."""
    if os.environ.get("_RERUN_TEST_FORCE_SAVE") is not None:
        return  # Rerun's own tests' switch: every stream is saved to disk, a viewer would be pointless
    bindings.spawn(port=GRPC_PORT, memory_limit=VIEWER_MEMORY_LIMIT, server_memory_limit="1GiB",
                   hide_welcome_screen=False, detach_process=True, executable_name="rerun", executable_path=None,
                   extra_env=[("RERUN_APP_ONLY", "true")], headless=False)


#: What sending a batch's columns raises for data Rerun refuses (pyarrow's errors are
#: ValueError and TypeError subclasses; the native side raises ValueError or RuntimeError).
REFUSED = (ValueError, TypeError, RuntimeError)


class ColumnBatch:
    """Rows waiting for the next ``send_columns``: per entity, ``(frame, media time ns, value)``.

    Parameters
    ----------
    builders : mapping of str to callable (list of values) -> list of component columns
        How each entity's values become columns.
    """

    def __init__(self, builders: dict[str, Callable[[list[Any]], Any]]) -> None:
        self._builders = builders
        self._rows: dict[str, list[tuple[int, int, Any]]] = {}
        #: Frames in the batch, and ``time.monotonic()`` at its first (None while empty).
        self.frames = 0
        self.started: float | None = None

    def add(self, index: int, timestamp_ns: int, rows: list[tuple[str, Any]]) -> None:
        """Add one frame's ``(entity, value)`` rows."""
        if self.started is None:
            self.started = time.monotonic()
        for entity, value in rows:
            self._rows.setdefault(entity, []).append((index, timestamp_ns, value))
        self.frames += 1

    def send(self, rec: Any) -> None:
        """Send every entity's rows as one chunk each, then start empty.

        Raises ValueError naming the first entity Rerun refused, after sending all the others.
        """
        rows, self._rows = self._rows, {}
        self.frames, self.started = 0, None
        refused: list[str] = []
        for entity, entity_rows in rows.items():
            try:
                columns = self._builders[entity]([row[2] for row in entity_rows])
                bindings.send_arrow_chunk(entity, timelines=_time_columns(entity_rows), components=columns,
                                          recording=rec)
            except REFUSED as exc:
                refused.append(f"{entity} (frames {entity_rows[0][0]}-{entity_rows[-1][0]}): {exc}")
        if refused:
            raise ValueError(f"Rerun refused {'; '.join(refused)}")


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
        # What ``rr.RecordingStream(APPLICATION_ID, recording_id=...)`` creates.
        self._rec = bindings.new_recording(application_id=APPLICATION_ID, recording_id=targets.recording_id,
                                           make_default=True, make_thread_default=True, default_enabled=True,
                                           send_properties=True, batcher_config=None)
        self._layout: StaticLayout | None = None
        #: The pipeline stages in the order of ``metrics/stage_ms``'s series (first seen first).
        self._stages: list[str] = []
        self._batch = ColumnBatch(self._builders())
        self._flush_s = FLUSH_S if targets.grpc_urls or targets.spawn else FILE_FLUSH_S
        #: The .rrd segment being written (:func:`stream.sinks.rerun_sink.rrd_segment_path`) and the
        #: media time (ns) at which the next one starts; None: one file (or none).
        self._segment = 0
        self._next_segment_ns: int | None = None
        self._viewer_sinks: list[Any] = [bindings.GrpcSink(url) for url in targets.grpc_urls]
        if targets.spawn:
            try:
                spawn_viewer()
            except RuntimeError as exc:
                raise ViewerStartError(str(exc)) from exc
            self._viewer_sinks.append(bindings.GrpcSink(grpc_url("127.0.0.1")))
        self._set_sinks()

    def _set_sinks(self) -> None:
        """Log to the current .rrd segment and every viewer, starting with the blueprint."""
        sinks = list(self._viewer_sinks)
        if self._targets.rrd:
            # With its footer (the index of every chunk, for random access), which the file
            # sink holds in memory until the file closes: batches keep it to one chunk per
            # entity per batch, and segments bound it.
            sinks.insert(0, bindings.FileSink(rrd_segment_write_path(self._targets.rrd, self._segment)))
        bindings.set_sinks(sinks, default_blueprint=None, recording=self._rec)
        send_blueprint(self._rec)

    def _start_next_segment(self) -> None:
        """Close this .rrd (its footer is written) and go on in the next, with the static data again."""
        self._batch.send(self._rec)
        self._segment += 1
        self._set_sinks()
        assert self._layout is not None
        self.log_static(self._layout)

    def _builders(self) -> dict[str, Callable[[list[Any]], ra.Columns]]:
        """How each entity's batched values become component columns (as ``rr.<Archetype>.columns`` builds them)."""

        def scalars(values: list[Any]) -> ra.Columns:
            table = np.asarray(values, np.float64)
            flat = pa.array(table.reshape(-1))
            column = ra.one_per_row(flat) if table.ndim == 1 else ra.rows_of(flat, [table.shape[1]] * len(table))
            return {SCALARS: column}

        def jpeg(values: list[bytes]) -> ra.Columns:
            return {BLOB: ra.one_per_row(ra.blobs(values)),
                    MEDIA_TYPE: ra.one_per_row(pa.array(["image/jpeg"] * len(values), pa.string()))}

        def stage_ms(values: list[dict[str, float]]) -> ra.Columns:
            # A stage first seen in a later frame is NaN (no point) in the earlier rows.
            table = np.full((len(values), len(self._stages)), np.nan)
            for row, durations in enumerate(values):
                for stage, duration_ms in durations.items():
                    table[row, self._stages.index(stage)] = duration_ms
            return scalars(table)  # type: ignore[arg-type]

        return {"camera/image": jpeg, "sfs/brightness": jpeg, "camera/depth": self._depth_columns,
                "sfs/top_view": self._levels_columns, "camera/image/highlight": self._highlight_columns,
                "side_view/lines": self._side_columns, "camera/image/steer": self._steer_columns,
                "sfs/top_view/lumen": self._lumen_columns, "camera/image/lumen_region": self._region_columns,
                "camera/image/runner_up": self._runner_up_columns, "camera/image/status": self._status_columns,
                "nav/lumen": scalars, "nav/steer": scalars, "nav/margin": scalars,
                "nav/confidence": scalars, "nav/slope": scalars, "metrics/fps": scalars,
                "metrics/latency_ms": scalars, "metrics/stage_ms": stage_ms}

    def _display_format(self, datatype: int, count: int) -> pa.ListArray:
        assert self._layout is not None
        width, height = self._layout.display
        return ra.repeated(ra.image_format(width, height, datatype), count)

    def _depth_columns(self, values: list[np.ndarray]) -> ra.Columns:
        count = len(values)
        return {DEPTH_BUFFER: ra.one_per_row(ra.blobs(values)), DEPTH_FORMAT: self._display_format(ra.U16, count),
                DEPTH_METER_COMPONENT: ra.one_per_row(pa.array(np.full(count, DEPTH_METER, np.float32))),
                DEPTH_COLORMAP: ra.one_per_row(pa.array(np.full(count, ra.TURBO, np.uint8)))}

    def _levels_columns(self, values: list[np.ndarray]) -> ra.Columns:
        return {SEGMENTATION_BUFFER: ra.one_per_row(ra.blobs(values)),
                SEGMENTATION_FORMAT: self._display_format(ra.U8, len(values))}

    def _highlight_columns(self, values: list[np.ndarray]) -> ra.Columns:
        count = len(values)
        return {POINTS_POSITIONS: ra.rows_of(ra.vec2(np.concatenate(values)), [len(points) for points in values]),
                POINTS_RADII: ra.one_per_row(pa.array(np.full(count, 0.5, np.float32))),
                POINTS_CLASS_IDS: ra.one_per_row(pa.array(np.full(count, HIGHLIGHT_CLASS, np.uint16)))}

    def _side_columns(self, values: list[tuple[np.ndarray, np.ndarray | None]]) -> ra.Columns:
        """Each frame's strips of its three profiles (median, min, max per row), then its slope line, if any."""
        profiles = np.stack([frame_profiles for frame_profiles, _ in values])
        frames, kinds, height = profiles.shape
        points, lengths, owners = side_strips(profiles.reshape(frames * kinds, height), width=float(height))
        classes = np.array([PROFILE_CLASS, LOWER_CLASS, UPPER_CLASS], np.uint16)[owners % kinds]
        run_ends = np.cumsum(np.bincount(owners // kinds, minlength=frames))
        point_starts = np.concatenate(([0], np.cumsum(lengths)))
        pieces: list[np.ndarray] = []
        strip_lengths: list[np.ndarray] = []
        strip_classes: list[np.ndarray] = []
        per_frame: list[int] = []
        first = 0
        for (_, line), last in zip(values, run_ends, strict=True):
            pieces.append(points[point_starts[first]:point_starts[last]])
            strip_lengths.append(lengths[first:last])
            strip_classes.append(classes[first:last])
            per_frame.append(int(last - first))
            if line is not None:
                pieces.append(line)
                strip_lengths.append(np.array([len(line)]))
                strip_classes.append(np.array([SLOPE_CLASS], np.uint16))
                per_frame[-1] += 1
            first = last
        strips = ra.line_strips(np.concatenate(pieces), np.concatenate(strip_lengths))
        return {STRIPS: ra.rows_of(strips, per_frame),
                STRIPS_CLASS_IDS: ra.rows_of(pa.array(np.concatenate(strip_classes).astype(np.uint16)), per_frame)}

    def _steer_columns(self, values: list[tuple[float, float, int]]) -> ra.Columns:
        assert self._layout is not None
        table = np.asarray(values, np.float32)
        count = len(values)
        centre = np.float32([self._layout.width / 2.0, self._layout.height / 2.0])
        return {ARROWS_VECTORS: ra.one_per_row(ra.vec2(table[:, :2])),
                ARROWS_ORIGINS: ra.one_per_row(ra.vec2(np.tile(centre, (count, 1)))),
                ARROWS_RADII: ra.one_per_row(pa.array(np.full(count, 2.0, np.float32))),
                ARROWS_CLASS_IDS: ra.one_per_row(pa.array(table[:, 2].astype(np.uint16)))}

    @staticmethod
    def _marker_columns(values: list[Any], *, radius: float, color: tuple[int, int, int], label: str) -> ra.Columns:
        count = len(values)
        return {POINTS_POSITIONS: ra.one_per_row(ra.vec2(np.asarray(values, np.float32).reshape(-1, 2))),
                POINTS_RADII: ra.one_per_row(pa.array(np.full(count, radius, np.float32))),
                POINTS_COLORS: ra.one_per_row(pa.array(np.full(count, ra.rgba(color), np.uint32))),
                POINTS_LABELS: ra.one_per_row(pa.array([label] * count, pa.string()))}

    def _lumen_columns(self, values: list[tuple[float, float]]) -> ra.Columns:
        return self._marker_columns(values, radius=4.0, color=(255, 255, 255), label="lumen")

    def _region_columns(self, values: list[tuple[np.ndarray, int]]) -> ra.Columns:
        count = len(values)
        strips = ra.line_strips(np.concatenate([outline for outline, _ in values]),
                                [len(outline) for outline, _ in values])
        return {STRIPS: ra.one_per_row(strips),
                STRIPS_CLASS_IDS: ra.one_per_row(pa.array(np.fromiter((cls for _, cls in values), np.uint16, count))),
                STRIPS_RADII: ra.one_per_row(pa.array(np.full(count, 1.5, np.float32)))}

    def _runner_up_columns(self, values: list[tuple[float, float]]) -> ra.Columns:
        return self._marker_columns(values, radius=3.0, color=(170, 170, 255), label="runner-up")

    def _status_columns(self, values: list[str]) -> ra.Columns:
        # The frame's navigation verdict (``ok``, ``covered``, ``overexposed``, ...) written in the
        # camera view's top-left corner, so a gated frame says why it gives no guidance.
        count = len(values)
        return {POINTS_POSITIONS: ra.one_per_row(ra.vec2(np.tile(np.float32([[8.0, 8.0]]), (count, 1)))),
                POINTS_RADII: ra.one_per_row(pa.array(np.full(count, 0.5, np.float32))),
                POINTS_COLORS: ra.one_per_row(pa.array(np.full(count, ra.rgba((255, 255, 255)), np.uint32))),
                POINTS_LABELS: ra.one_per_row(pa.array(values, pa.string())),
                POINTS_SHOW_LABELS: ra.one_per_row(pa.array(np.ones(count, bool)))}

    def _log(self, entity: str, columns: ra.Columns) -> None:
        bindings.log_arrow_msg(entity, components=columns, static_=True, recording=self._rec)

    def log_static(self, layout: StaticLayout) -> None:
        """Log what does not change from frame to frame, once per .rrd segment, each archetype whole.

        Again when the frames change size: the batch of the earlier size goes out first, as a
        batch's images are stacked into one column and must share a shape.
        """
        if self._batch.frames and self._layout is not None and self._layout != layout:
            self._batch.send(self._rec)
        self._layout = layout
        if self._stages:
            self._log_stage_names()
        display_width, display_height = layout.display
        for entity, (h, w), (fx, fy, cx, cy) in (("camera/image", (layout.height, layout.width), layout.image_pinhole),
                                                 ("camera/depth", (display_height, display_width),
                                                  layout.depth_pinhole)):
            self._log(entity, ra.pinhole(fx, fy, cx, cy, width=w, height=h, image_plane_distance=DEPTH_NEAR))
        self._log("camera/image/highlight", ra.annotations([(HIGHLIGHT_CLASS, "saliva highlight", (255, 0, 255))]))
        self._log("camera/image/steer", ra.annotations([(ADVANCE_CLASS, "advance", (0, 220, 0)),
                                                        (HOLD_CLASS, "hold", (255, 160, 0))]))
        self._log("camera/image/lumen_region", ra.annotations([(ADVANCE_CLASS, "lumen region (valid)", (0, 220, 0)),
                                                               (HOLD_CLASS, "lumen region (not valid)",
                                                                (255, 160, 0))]))
        # Class 0 is level -1: no estimate, in the one colour every output gives it.
        levels = [(0, "no estimate", NO_ESTIMATE_RGB)]
        levels += [(k + 1, f"level {k}", tuple(color)) for k, color in enumerate(self._targets.level_colors)]
        self._log("sfs/top_view", ra.annotations(levels))
        self._log("side_view/lines", ra.annotations(list(SIDE_CLASSES)))
        strips, positions, labels = side_axes(layout.height)
        self._log("side_view/axes", ra.static_strips(strips, color=(160, 160, 160), radius=0.5))
        self._log("side_view/axes/labels", ra.labelled_points(positions, labels, radius=0.1, color=(200, 200, 200)))
        self._log("nav/lumen", ra.series_lines(["lumen x (measured)", "lumen y (measured)"],
                                               [(200, 120, 0), (240, 190, 90)]))
        self._log("nav/steer", ra.series_lines(["steer x (smoothed)", "steer y (smoothed)"],
                                               [(0, 160, 255), (120, 210, 255)]))

    def log_frame(self, payload: dict[str, Any]) -> None:
        """Add one frame to the batch, and send the batch when it is due.

        Raises ValueError (a payload that does not fit the static layout)
        before the frame joins the batch, so a bad frame loses only itself.
        """
        layout = self._layout
        if layout is None:
            raise ValueError(f"frame {payload['index']} came before the static layout")
        timestamp_ns = payload["timestamp_ns"]
        segment_ns = self._targets.rrd_segment_ns
        if self._targets.rrd and segment_ns:
            if self._next_segment_ns is None:
                self._next_segment_ns = timestamp_ns + segment_ns
            elif timestamp_ns >= self._next_segment_ns:
                self._start_next_segment()
                self._next_segment_ns += segment_ns * (1 + (timestamp_ns - self._next_segment_ns) // segment_ns)
        rows = self._frame_rows(payload)
        batch = self._batch
        batch.add(payload["index"], timestamp_ns, rows)
        if batch.frames >= FLUSH_MAX_FRAMES or time.monotonic() - (batch.started or 0.0) >= self._flush_s:
            batch.send(self._rec)

    def _frame_rows(self, payload: dict[str, Any]) -> list[tuple[str, Any]]:
        """One frame's ``(entity, value)`` rows; raises ValueError for a payload that does not fit the layout."""
        layout = self._layout
        assert layout is not None
        rows: list[tuple[str, Any]] = [("camera/image", payload["jpeg"])]
        if "depth" in payload:
            rows += self._depth_rows(payload, layout)
        if payload["nav"] is not None:
            rows += self._nav_rows(payload, layout)
        rows += self._metrics_rows(payload)
        return rows

    def _depth_rows(self, payload: dict[str, Any], layout: StaticLayout) -> list[tuple[str, Any]]:
        display_width, display_height = layout.display
        for name in ("depth", "classes"):
            if payload[name].shape != (display_height, display_width):
                raise ValueError(f"frame {payload['index']}: {name} is {payload[name].shape}, not the display size "
                                 f"{(display_height, display_width)}")
        profiles = np.stack([payload[name] for name in ("profile_y", "lower_y", "upper_y")])
        if profiles.shape != (3, layout.height):
            raise ValueError(f"frame {payload['index']}: the side view's profiles are {profiles.shape[1:]}, not the "
                             f"input height {layout.height}")
        nav = payload["nav"]
        line = None
        if nav is not None and np.isfinite(nav["slope"]):
            line = _slope_line(payload["profile_y"], nav["slope"], width=float(layout.height))
        return [("camera/depth", payload["depth"]),
                ("camera/image/highlight", np.asarray(payload["highlights"], np.float32).reshape(-1, 2)),
                ("sfs/brightness", payload["brightness"]), ("sfs/top_view", payload["classes"]),
                ("side_view/lines", (profiles, line))]

    def _nav_rows(self, payload: dict[str, Any], layout: StaticLayout) -> list[tuple[str, Any]]:
        """The navigation command's series and overlays (the arrow, the lumen marker): new command fields go here."""
        nav = payload["nav"]
        rows: list[tuple[str, Any]] = []
        # x and y of a point are measured (or smoothed) together: one entity, two series.
        if np.isfinite(nav["lumen_x"]) and np.isfinite(nav["lumen_y"]):
            display_width, display_height = layout.display
            rows += [("nav/lumen", (nav["lumen_x"], nav["lumen_y"])),
                     # On the top view, which is at the display size.
                     ("sfs/top_view/lumen", (display_width / 2.0 * (1.0 + nav["lumen_x"]),
                                             display_height / 2.0 * (1.0 + nav["lumen_y"])))]
        if np.isfinite(nav["steer_x"]) and np.isfinite(nav["steer_y"]):
            # Normalized coordinates span -1..1 over the half width/height around the centre.
            rows += [("nav/steer", (nav["steer_x"], nav["steer_y"])),
                     ("camera/image/steer", (nav["steer_x"] * layout.width / 2.0,
                                             nav["steer_y"] * layout.height / 2.0,
                                             ADVANCE_CLASS if nav["advance"] else HOLD_CLASS))]
        rows += [(f"nav/{name}", nav[name]) for name in ("confidence", "slope", "margin") if np.isfinite(nav[name])]
        # The chosen region's outline and the runner-up, in input pixels (normalized -1..1 over the half size).
        half = np.float32([layout.width / 2.0, layout.height / 2.0])
        if len(nav["outline"]) >= 2:
            outline = (np.asarray(nav["outline"], np.float32) + 1.0) * half
            rows.append(("camera/image/lumen_region", (np.vstack([outline, outline[:1]]),
                                                       ADVANCE_CLASS if nav["valid"] else HOLD_CLASS)))
        if np.isfinite(nav["runner_up_x"]) and np.isfinite(nav["runner_up_y"]):
            rows.append(("camera/image/runner_up", tuple((np.float32([nav["runner_up_x"], nav["runner_up_y"]]) + 1.0)
                                                         * half)))
        rows.append(("camera/image/status", nav["reason"]))
        return rows

    def _metrics_rows(self, payload: dict[str, Any]) -> list[tuple[str, Any]]:
        rows: list[tuple[str, Any]] = [(f"metrics/{name}", payload[name]) for name in ("fps", "latency_ms")
                                       if payload[name] is not None]
        stage_ms = payload["stage_ms"]
        if stage_ms:
            new = [stage for stage in stage_ms if stage not in self._stages]
            if new:
                self._stages += new
                self._log_stage_names()
            rows.append(("metrics/stage_ms", stage_ms))
        return rows

    def _log_stage_names(self) -> None:
        self._log("metrics/stage_ms", ra.series_lines([f"{stage} (ms)" for stage in self._stages]))

    def finish(self) -> str | None:
        """Send the last batch, flush to every target and disconnect; why not everything was delivered, or None."""
        try:
            self._batch.send(self._rec)
        except (ValueError, TypeError) as exc:
            unsent = f"the last batch could not be logged: {exc}"
        else:
            unsent = None
        try:
            bindings.flush(timeout_sec=self._targets.flush_timeout_s, recording=self._rec)
        except RuntimeError as exc:
            return str(exc)  # the later segments stay .part: they may lack their tail
        finally:
            bindings.disconnect(recording=self._rec)
        return unsent or self._publish_segments()

    def _publish_segments(self) -> str | None:
        """Rename the later .rrd segments from their ``.part`` names once every file is closed."""
        if not self._targets.rrd:
            return None
        for segment in range(1, self._segment + 1):
            try:
                os.replace(rrd_segment_write_path(self._targets.rrd, segment),
                           rrd_segment_path(self._targets.rrd, segment))
            except OSError as exc:
                return f"segment {segment} could not be renamed into place: {exc}"
        written = {rrd_segment_path(self._targets.rrd, segment) for segment in range(1, self._segment + 1)}
        for path in self._targets.stale_segments:
            # An earlier run's segment beyond this run's last one (checked to be a Rerun file at the start).
            if path not in written:
                try:
                    os.unlink(path)
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    return f"an earlier run's segment {path} could not be removed: {exc}"
        return None


def serve(requests: IO[bytes], replies: IO[bytes]) -> int:
    """Log what ``requests`` carries until it ends (see the module docstring); returns the exit status."""
    # What importing ``rerun`` registers: Rerun's native side shuts down (its sinks flushed) at exit.
    atexit.register(bindings.shutdown)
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
        except REFUSED as exc:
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
