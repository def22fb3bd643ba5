"""Rerun visualization: the camera, depth in 3-D, the paper's side and top views, and time series.

:func:`stream.sinks.choose_targets` is the one place that decides where the data goes (a
file, a running viewer, a served web viewer or a spawned desktop viewer), like Rerun's
``script_setup``; :class:`RerunSink` only logs.  Static data (the pinhole camera,
annotation colours, the view layout) is logged once; per frame the ``frame`` and
``media_time`` timelines are set and everything else is logged on the writer thread.

The SFS outputs (depth, brightness, top view) are shown at a display size at most
:data:`DISPLAY_WIDTH` wide: SFS runs at that width by default and resizes its results up
to the input size, so showing them smaller loses nothing and cuts what Rerun encodes and
writes by 7x at 640x480.  The depth therefore has its own pinhole, at the display size,
beside the input image's (both at the same pose, ``camera``).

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

import socket
import subprocess
import uuid
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli

from sfs.config import WORK_WIDTH
from stream.config import AppConfig
from stream.errors import SinkError
from stream.frame import Frame
from stream.sinks import GRPC_PORT, WEB_VIEWER_PORT, RerunTargets, grpc_url, is_loopback, web_viewer_url
from stream.sinks.jpeg import JpegCache
from stream.sinks.writer import CLOSE_TIMEOUT_S, BackgroundWriter, WriterStats, latency_ms

APPLICATION_ID = "oralstream"
#: The spawned viewer drops the oldest data beyond this; a long run must not eat the machine.
VIEWER_MEMORY_LIMIT = "25%"
#: Log data a served viewer buffers for late-connecting browsers.
SERVER_MEMORY_LIMIT = "1GiB"
#: Seconds ``close`` waits for buffered data to reach the file or viewer.
FLUSH_TIMEOUT_S = 10.0
#: With ``--connect`` the flush waits for a viewer that may be gone, and Rerun's disconnect
#: then waits up to 5 s more for a last connection attempt (not configurable in the SDK):
#: a stop must end within 5 s, so the flush gets this long and ``close`` gives up on the
#: writer thread after CONNECT_CLOSE_TIMEOUT_S.  A reachable viewer on a LAN takes a
#: run's tail in well under a second.
CONNECT_FLUSH_TIMEOUT_S = 1.0
CONNECT_CLOSE_TIMEOUT_S = 2.0
#: Seconds opening the sink waits for a ``--connect`` viewer to accept a TCP connection.
#: Rerun's own connect blocks 5 s for a viewer that is not there, and then buffers
#: everything for it; a viewer that does not answer this probe is not streamed to.
CONNECT_PROBE_TIMEOUT_S = 1.0
#: The normalized depth d in [0, 1] is shown at distance DEPTH_NEAR + d * (1 - DEPTH_NEAR):
#: relative depth has no scale, the offset keeps the nearest wall off the camera centre,
#: and Rerun reserves 0 for "no depth", which is where NaN goes.
DEPTH_NEAR = 0.25
#: The shown depth is logged as uint16 in units of 1 / DEPTH_METER (a 1e-4 step, far below
#: what the colormap or the 3-D view can show); 0 is Rerun's "no depth".
DEPTH_METER = 10_000.0
#: Widest display of the SFS outputs: SFS's default working width, so at the default
#: settings the display holds every pixel SFS computed (and no more).
DISPLAY_WIDTH = WORK_WIDTH
#: Annotation classes: the highlight points, and the steering arrow's two states.
HIGHLIGHT_CLASS = 1
ADVANCE_CLASS = 1
HOLD_CLASS = 2


def _require_free_port(bind: str, port: int) -> None:
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((bind, port))
        except OSError as exc:
            raise SinkError(f"cannot serve the Rerun viewer on {bind}:{port}: {exc.strerror}; stop the program "
                            f"using that port (another viewer?) or pass --connect to use it") from exc


class _WebViewerServer:
    """A ``rerun --serve-web`` process bound to one address.

    The SDK's own ``serve_web_viewer`` always listens on every interface; the CLI
    takes ``--bind``, so a loopback bind really is loopback-only.
    """

    def __init__(self, bind: str) -> None:
        for port in (GRPC_PORT, WEB_VIEWER_PORT):
            _require_free_port(bind, port)
        executable = Path(rerun_cli.__file__).parent / "rerun"
        self._process = subprocess.Popen(
            [str(executable), "--serve-web", "--bind", bind, "--port", str(GRPC_PORT),
             "--web-viewer-port", str(WEB_VIEWER_PORT), "--server-memory-limit", SERVER_MEMORY_LIMIT],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.grpc_url = grpc_url(bind)

    def stop(self) -> None:
        self._process.terminate()
        try:
            self._process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


def viewer_unreachable(url: str) -> str | None:
    """Why nothing accepts a connection at the host and port of ``url``; None when something does.

    A URL Rerun cannot parse is left to Rerun's own error (None).
    """
    parts = urlsplit(url)
    try:
        host, port = parts.hostname, parts.port or GRPC_PORT
    except ValueError:
        return None
    if host is None:
        return None
    try:
        with socket.create_connection((host, port), timeout=CONNECT_PROBE_TIMEOUT_S):
            return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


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


def display_size(height: int, width: int) -> tuple[int, int]:
    """``(width, height)`` the SFS outputs of a ``height`` x ``width`` frame are shown at (aspect kept)."""
    if width <= DISPLAY_WIDTH:
        return width, height
    return DISPLAY_WIDTH, max(1, round(height * DISPLAY_WIDTH / width))


def _depth_u16(depth: np.ndarray) -> np.ndarray:
    """Normalized depth (NaN = none) to the shown depth ``DEPTH_NEAR + d * (1 - DEPTH_NEAR)`` in uint16 units."""
    shown = depth * np.float32((1.0 - DEPTH_NEAR) * DEPTH_METER) + np.float32(DEPTH_NEAR * DEPTH_METER)
    return np.nan_to_num(shown, nan=0.0, copy=False).astype(np.uint16)


def _resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at ``size = (width, height)`` by nearest pixel (NaN and labels stay as they are)."""
    step_y, step_x = image.shape[0] // size[1], image.shape[1] // size[0]
    if image.shape[:2] == (size[1] * step_y, size[0] * step_x):
        # An integer factor (480x360 or 960x540 to 240 wide): every step-th pixel is the
        # one cv2's nearest resize picks, as a view; cv2 would spread the work on threads.
        return image[::step_y, ::step_x]
    return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)


def _pixel_centres(mask: np.ndarray) -> np.ndarray:
    """Image coordinates (x, y) of the centres of the True pixels of ``mask``, shape (N, 2) float32."""
    rows, cols = np.divmod(np.flatnonzero(mask), mask.shape[1])
    return np.column_stack((cols, rows)).astype(np.float32) + np.float32(0.5)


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


class RerunSink:
    """Log frames to Rerun from a background thread.

    Parameters
    ----------
    targets : RerunTargets
        From :func:`stream.sinks.choose_targets`.
    config : AppConfig
        The camera model (pinhole intrinsics) and the number of contour levels.
    log : callable (str) -> None
        Receives where the data goes, one line per problem, and the final counts.
    queue_size : int
        Frames that may wait for the writer thread.
    drop_when_full : bool
        Drop and count frames that find the queue full (a live source) instead of making
        ``write`` wait (a file or replay).
    jpeg : JpegCache or None
        The camera image's JPEG, shared with the other sinks; None makes the sink its own
        at ``config.sinks.jpeg_quality``.
    """

    name = "rerun"

    def __init__(self, targets: RerunTargets, *, config: AppConfig, log: Callable[[str], None],
                 queue_size: int = 16, drop_when_full: bool = False, jpeg: JpegCache | None = None) -> None:
        self._config = config
        self._jpeg = jpeg if jpeg is not None else JpegCache(quality=config.sinks.jpeg_quality)
        self._log = log
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        self._server: _WebViewerServer | None = None
        #: ``(width, height)`` of the SFS outputs as shown; None until the first frame.
        self._display: tuple[int, int] | None = None
        self._prev_arrival_ns: int | None = None
        self._closed = False
        #: Why the ``--connect`` viewer is not streamed to; None when it is, or was not asked for.
        self._viewer_lost: str | None = None
        self._flush_timeout_s = CONNECT_FLUSH_TIMEOUT_S if targets.connect else FLUSH_TIMEOUT_S
        # Strict mode turns a frame Rerun cannot take into ValueError/TypeError, which the
        # writer reports once and counts, instead of a RerunWarning per frame on stderr.
        rr.set_strict_mode(True)
        try:
            sinks = self._log_sinks(targets)
            #: False when the only target was an unreachable viewer: then nothing is logged.
            self._has_target = bool(sinks)
            if self._has_target:
                self._rec.set_sinks(*sinks)
            self._rec.send_blueprint(_blueprint())
        except BaseException as exc:
            if self._server is not None:
                self._server.stop()
            if isinstance(exc, RuntimeError):
                # Rerun's native side failed, e.g. writing the .rrd header to a full disk.
                raise SinkError(f"cannot start the Rerun output: {exc}; free disk space or pass another --rrd "
                                f"or --connect") from exc
            raise
        self._writer = BackgroundWriter("rerun", self._handle, finish=self._finish, log=log, fatal=(OSError,),
                                        transient=(ValueError, TypeError, cv2.error),
                                        queue_size=queue_size, drop_when_full=drop_when_full,
                                        close_timeout_s=CONNECT_CLOSE_TIMEOUT_S if targets.connect
                                        else CLOSE_TIMEOUT_S)

    def _log_sinks(self, targets: RerunTargets) -> list[Any]:
        sinks: list[Any] = []
        if targets.rrd:
            # Without the footer (an index of every chunk, for random access) the file sink's
            # memory stays flat: the footer's index is held in memory until the file is closed,
            # ~7 KiB per chunk, about one chunk per frame (4-7 MiB more per 1000 frames, 0.4-0.7
            # GiB an hour at 30 fps; measured in docs/faults.md's soak).  The file is a valid
            # .rrd that the viewer, `rerun rrd print` and rerun.chunk.RrdReader.stream() read
            # front to back; `rerun rrd optimize` adds a footer offline.
            sinks.append(rr.FileSink(targets.rrd, write_footer=False))
            reason = " (no display found; pass --headless for no Rerun output)" if targets.rrd_is_default else ""
            self._log(f"rerun: saving to {targets.rrd}{reason}; open it with `rerun {targets.rrd}`")
        if targets.connect:
            problem = viewer_unreachable(targets.connect)
            if problem is None:
                sinks.append(rr.GrpcSink(targets.connect))
                self._log(f"rerun: streaming to the viewer at {targets.connect}")
            else:
                self._viewer_lost = f"no viewer answered ({problem})"
                self._log(f"rerun: no Rerun viewer at {targets.connect} ({problem}); not streaming to it (start the "
                          f"viewer, e.g. `rerun`, before the run)")
        if targets.serve_bind:
            self._server = _WebViewerServer(targets.serve_bind)
            sinks.append(rr.GrpcSink(self._server.grpc_url))
            reach = "loopback only: this machine" if is_loopback(targets.serve_bind) \
                else f"reachable by anyone who can reach {targets.serve_bind}"
            self._log(f"rerun: web viewer at {web_viewer_url(targets.serve_bind)} ({reach}); it stops when "
                      f"this run ends")
        if targets.spawn:
            try:
                rr.spawn(connect=False, port=GRPC_PORT, memory_limit=VIEWER_MEMORY_LIMIT, recording=self._rec)
            except RuntimeError as exc:
                raise SinkError(f"cannot start the Rerun viewer: {exc}; pass --rrd PATH, --connect URL or "
                                f"--headless") from exc
            sinks.append(rr.GrpcSink(grpc_url("127.0.0.1")))
            self._log(f"rerun: spawned the viewer (memory limit {VIEWER_MEMORY_LIMIT})")
        return sinks

    def write(self, frame: Frame) -> None:
        """Queue ``frame`` (logging runs on the writer thread); waits only for a full queue."""
        self._writer.submit(frame)

    def close(self) -> None:
        """Log what is queued, flush to every target and disconnect; idempotent.

        With ``--connect`` this takes at most :data:`CONNECT_CLOSE_TIMEOUT_S`, even when
        the viewer is gone.
        """
        if self._closed:
            return
        self._closed = True
        self._writer.close()
        if self._writer.running:
            # Given up on while Rerun waits for an unreachable viewer: Rerun's exit handler
            # would wait for that same viewer again and hold the process seconds past the stop.
            rr.unregister_shutdown()
        if self._server is not None:
            self._server.stop()

    def stats(self) -> WriterStats:
        """Frames logged, dropped for a full queue, and lost to errors so far.

        An unreachable ``--connect`` viewer is a failure; when it was the only target, every
        frame given counts as lost.
        """
        stats = self._writer.stats()
        if self._viewer_lost is None:
            return stats
        if not self._has_target:
            stats = replace(stats, written=0, errors=stats.errors + stats.written)
        return replace(stats, failure=stats.failure or self._viewer_lost)

    def _log_static(self, height: int, width: int, display: tuple[int, int]) -> None:
        rec = self._rec
        camera = self._config.sfs.camera
        display_width, display_height = display
        for entity, (h, w, scale) in (("camera/image", (height, width, 1.0)),
                                      ("camera/depth", (display_height, display_width, display_width / width))):
            fx, fy, cx, cy = camera.pinhole(h, w, scale=scale)
            rec.log(entity, rr.Pinhole(focal_length=[fx, fy], principal_point=[cx, cy], width=w, height=h,
                                       camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=DEPTH_NEAR),
                    static=True)
        # What does not change from frame to frame is logged once, static: per frame only the
        # positions (and the arrow's class) are converted and written.
        rec.log("camera/image/highlight", rr.AnnotationContext([(HIGHLIGHT_CLASS, "saliva highlight", (255, 0, 255))]),
                static=True)
        rec.log("camera/image/highlight", rr.Points2D.from_fields(radii=0.5, class_ids=HIGHLIGHT_CLASS), static=True)
        rec.log("camera/image/steer", rr.AnnotationContext([(ADVANCE_CLASS, "advance", (0, 220, 0)),
                                                            (HOLD_CLASS, "hold", (255, 160, 0))]), static=True)
        # Normalized coordinates span -1..1 over the half width/height around the centre.
        rec.log("camera/image/steer", rr.Arrows2D.from_fields(origins=[(width / 2.0, height / 2.0)], radii=2.0),
                static=True)
        levels = [(k + 1, f"level {k}", color) for k, color in enumerate(_level_colors(self._config.sfs.n_levels))]
        rec.log("sfs/top_view", rr.AnnotationContext(levels), static=True)
        rec.log("sfs/top_view/lumen", rr.Points2D.from_fields(radii=4.0, colors=[(255, 255, 255)], labels=["lumen"]),
                static=True)
        rec.log("side_view/slope", rr.LineStrips2D.from_fields(colors=[(255, 80, 80)], labels=["slope"]), static=True)
        rec.log("nav/lumen", rr.SeriesLines(names=["lumen x (measured)", "lumen y (measured)"],
                                            colors=[(200, 120, 0), (240, 190, 90)]), static=True)
        rec.log("nav/steer", rr.SeriesLines(names=["steer x (smoothed)", "steer y (smoothed)"],
                                            colors=[(0, 160, 255), (120, 210, 255)]), static=True)

    def _handle(self, frame: Frame, arrival_ns: int) -> None:
        if not self._has_target:
            return  # logged data would pile up in memory for a sink that never comes
        rec = self._rec
        height, width = frame.image.shape[:2]
        if self._display is None:
            self._display = display_size(height, width)
            self._log_static(height, width, self._display)
        display = self._display
        rec.set_time("frame", sequence=frame.index)
        rec.set_time("media_time", duration=np.timedelta64(frame.timestamp_ns, "ns"))

        # A uint16 gray frame is shown by its top 8 bits (baseline JPEG is 8-bit).
        rec.log("camera/image", rr.EncodedImage(contents=self._jpeg.jpeg(frame), media_type="image/jpeg"))
        self._log_depth(frame, display)
        self._log_nav(frame, height, width, display)
        self._log_metrics(frame, arrival_ns)

    def _log_depth(self, frame: Frame, display: tuple[int, int]) -> None:
        result = frame.depth
        if result is None:
            return
        rec = self._rec
        # Display data goes in the smallest form that shows it without visible loss: uint16
        # depth, highlight pixels as points, JPEG brightness and uint8 levels, rather than
        # float32 depth and full-frame uint8 / uint16 images, cut the sink's CPU per 640x480
        # frame from ~15 to ~11 ms (encoding and writing the .rrd), measured side by side; the
        # display size, styling logged once and x/y series in pairs took it to ~7 ms.
        # Nearest-pixel resizing keeps NaN (no depth) and the levels exact.
        rec.log("camera/depth", rr.DepthImage(_depth_u16(_resized(result.depth, display)), meter=DEPTH_METER,
                                              colormap="turbo"))
        rec.log("camera/image/highlight", rr.Points2D.from_fields(positions=_pixel_centres(result.highlight_mask)))
        brightness = cv2.convertScaleAbs(_resized(result.brightness, display), alpha=255.0)
        ok, jpeg = cv2.imencode(".jpg", brightness, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg.quality])
        if not ok:
            raise ValueError(f"OpenCV could not encode the brightness of frame {frame.index} as JPEG")
        rec.log("sfs/brightness", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
        # Level -1 (no estimate) becomes class 0, level k class k + 1 (n_levels <= 64 fits in uint8).
        levels = _resized(result.top_view.levels, display)
        rec.log("sfs/top_view", rr.SegmentationImage((levels + 1).astype(np.uint8)))
        side = result.side_view
        height = float(len(side.profile_y))
        for name, profile in (("profile", side.profile_y), ("lower", side.lower_y), ("upper", side.upper_y)):
            rec.log(f"side_view/{name}", rr.LineStrips2D(_profile_strips(np.asarray(profile), width=height)))

    def _log_nav(self, frame: Frame, height: int, width: int, display: tuple[int, int]) -> None:
        nav = frame.nav
        if nav is None:
            return
        rec = self._rec
        # x and y of a point are measured (or smoothed) together: one entity, two series.
        lumen_known = np.isfinite(nav.lumen_x) and np.isfinite(nav.lumen_y)
        steer_known = np.isfinite(nav.steer_x) and np.isfinite(nav.steer_y)
        if lumen_known:
            rec.log("nav/lumen", rr.Scalars([nav.lumen_x, nav.lumen_y]))
        if steer_known:
            rec.log("nav/steer", rr.Scalars([nav.steer_x, nav.steer_y]))
        for name in ("confidence", "slope"):
            value = float(getattr(nav, name))
            if np.isfinite(value):
                rec.log(f"nav/{name}", rr.Scalars(value))
        if steer_known:
            vector = (nav.steer_x * width / 2.0, nav.steer_y * height / 2.0)
            rec.log("camera/image/steer", rr.Arrows2D.from_fields(vectors=[vector], class_ids=ADVANCE_CLASS
                                                                  if nav.advance else HOLD_CLASS))
        if np.isfinite(nav.slope) and frame.depth is not None:
            line = _slope_line(np.asarray(frame.depth.side_view.profile_y), nav.slope, width=float(height))
            if line is not None:
                rec.log("side_view/slope", rr.LineStrips2D.from_fields(strips=[line]))
        if lumen_known:
            # On the top view, which is at the display size.
            lumen = (display[0] / 2.0 * (1.0 + nav.lumen_x), display[1] / 2.0 * (1.0 + nav.lumen_y))
            rec.log("sfs/top_view/lumen", rr.Points2D.from_fields(positions=[lumen]))

    def _log_metrics(self, frame: Frame, arrival_ns: int) -> None:
        rec = self._rec
        # Processing rate: frames handed to the sink per second of wall time (the media
        # rate is fixed by the file and says nothing about keeping up).
        if self._prev_arrival_ns is not None and arrival_ns > self._prev_arrival_ns:
            rec.log("metrics/fps", rr.Scalars(1e9 / (arrival_ns - self._prev_arrival_ns)))
        self._prev_arrival_ns = arrival_ns
        latency = latency_ms(frame, arrival_ns)
        if latency is not None:
            rec.log("metrics/latency_ms", rr.Scalars(latency))
        for stage, duration_ns in frame.timings_ns.items():
            rec.log(f"metrics/stage_ms/{stage}", rr.Scalars(duration_ns / 1e6))

    def _finish(self) -> None:
        try:
            self._rec.flush(timeout_sec=self._flush_timeout_s)
        except RuntimeError as exc:
            raise SinkError(f"not all Rerun data was delivered: {exc}") from exc
        finally:
            self._rec.disconnect()
