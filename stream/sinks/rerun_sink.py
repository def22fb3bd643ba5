"""Rerun visualization: the camera, depth in 3-D, the paper's side and top views, and time series.

:func:`stream.sinks.choose_targets` is the one place that decides where the data goes (a
file, a running viewer, a served web viewer or a spawned desktop viewer), like Rerun's
``script_setup``; :class:`RerunSink` only logs.  Static data (the pinhole camera,
annotation colours, the view layout) is logged once; per frame the ``frame`` and
``media_time`` timelines are set and everything else is logged.

The logging runs in a child process, :mod:`stream.sinks.rerun_child`, which owns the
``rr.RecordingStream``: the Rerun SDK builds its archetypes in Python (19 ``rec.log`` calls,
~6 ms of interpreter work per 640x480 frame), and on a thread of the pipeline process that
work held the interpreter lock the SFS stage waits for (with both sinks SFS took 15.4 ms
wall for ~9 ms of CPU).  The sink's writer thread only reduces a frame to its payload
(:meth:`RerunSink._payload`: the camera JPEG from the shared cache, the SFS outputs at the
display size in the form Rerun logs, floats) and writes it to the child's stdin
(:func:`write_message`: JSON and raw array buffers).  The child is started when the sink
opens and not waited for: frames queue in the pipe while it imports Rerun.  A plain
subprocess, not :mod:`multiprocessing`: its stdin reaching EOF is the one stop signal,
whether the sink closes or this process dies (even by SIGKILL), nothing of this process's
``__main__`` is imported again, and the child's process group is its own,
so a Ctrl-C at the terminal reaches only this process, which coordinates the stop.

The SFS outputs (depth, brightness, top view) are shown at a display size at most
:data:`DISPLAY_WIDTH` wide: SFS runs at that width by default and resizes its results up
to the input size, so showing them smaller loses nothing and cuts what Rerun encodes and
writes by 7x at 640x480.  The depth therefore has its own pinhole, at the display size,
beside the input image's (both at the same pose, ``camera``).  The entity paths are
listed in :mod:`stream.sinks.rerun_child`.
"""

from __future__ import annotations

import errno
import glob
import select
import socket
import subprocess
import threading
import uuid
from collections.abc import Callable
from dataclasses import asdict, replace
from functools import lru_cache
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import cv2
import numpy as np
import rerun_cli

from sfs.config import WORK_WIDTH
from sfs.views import resize_profile
from stream.config import AppConfig
from stream.errors import ConfigError, SinkError
from stream.frame import Frame
from stream.outputs import is_foreign
from stream.sinks.jpeg import JpegCache
from stream.sinks.rerun_protocol import (
    DEPTH_METER,
    DEPTH_NEAR,
    ChildTargets,
    StaticLayout,
    rrd_final_path,
    rrd_segment_path,
)
from stream.sinks.rerun_start import start_child, take_prestarted
from stream.sinks.rerun_targets import GRPC_PORT, WEB_VIEWER_PORT, RerunTargets, grpc_url, is_loopback, web_viewer_url
from stream.sinks.writer import CLOSE_TIMEOUT_S, BackgroundWriter, WriterStats, latency_ms
from stream.wire import read_message, write_message

#: Log data a served viewer buffers for late-connecting browsers.
SERVER_MEMORY_LIMIT = "1GiB"
#: Seconds the child waits for buffered data to reach the file or viewer at the end.
FLUSH_TIMEOUT_S = 10.0
#: With ``--connect`` the flush waits for a viewer that may be gone, and Rerun's disconnect
#: then waits up to 5 s more for a last connection attempt (not configurable in the SDK):
#: a stop must end within 5 s, so the flush gets this long and ``close`` gives up on the
#: child (and kills it) after CONNECT_CLOSE_TIMEOUT_S.  A reachable viewer on a LAN takes a
#: run's tail in well under a second.
CONNECT_FLUSH_TIMEOUT_S = 1.0
CONNECT_CLOSE_TIMEOUT_S = 2.0
#: Seconds opening the sink waits for a ``--connect`` viewer to accept a TCP connection.
#: Rerun's own connect blocks 5 s for a viewer that is not there, and then buffers
#: everything for it; a viewer that does not answer this probe is not streamed to.
CONNECT_PROBE_TIMEOUT_S = 1.0
#: Seconds the child has to import Rerun and open every target (~1 s; starting the desktop
#: viewer takes a few) before the sink gives up on it.
OPEN_TIMEOUT_S = 30.0
#: Widest display of the SFS outputs: SFS's default working width, so at the default
#: settings the display holds every pixel SFS computed (and no more).
DISPLAY_WIDTH = WORK_WIDTH
#: The navigation command's numbers the child logs (``advance`` goes along as a bool).
_NAV_FIELDS = ("lumen_x", "lumen_y", "steer_x", "steer_y", "confidence", "slope", "runner_up_x", "runner_up_y",
               "margin")


def existing_segments(rrd: str, *, force: bool) -> tuple[str, ...]:
    """The later segments of ``rrd`` already on disk (``run.001.rrd``, ...), checked before the run.

    Each is replaced by this run's segment of that number or, beyond this run's last one,
    removed at its end (:attr:`ChildTargets.stale_segments`).  Only Rerun files are taken
    for a run's segments: a file of another kind under such a name is refused.

    Raises
    ------
    ConfigError
        One of them is not a Rerun .rrd file (unless ``force``).
    """
    first = Path(rrd_segment_path(rrd, 1))
    stem = first.name[: -len(f".001{first.suffix}")]
    found = sorted(first.parent.glob(f"{glob.escape(stem)}.[0-9][0-9][0-9]{glob.escape(first.suffix)}"))
    for path in found:
        if not force and path.is_file() and is_foreign(path, "rrd"):
            raise ConfigError(f"--rrd segment {str(path)!r} exists and is not a Rerun .rrd file: this run's later "
                              f"segments would replace it; pass another --rrd path, or --force to replace it")
    return tuple(str(path) for path in found)


def _require_free_port(bind: str, port: int) -> None:
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((bind, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                raise SinkError(f"cannot serve the Rerun viewer on {bind}:{port}: {exc.strerror}; stop the program "
                                f"using that port (another viewer?) or pass --connect to use it") from exc
            # Not the port: the address is not one of this machine's, or not an address at all.
            raise SinkError(f"cannot serve the Rerun viewer on --bind {bind!r}: {exc.strerror}; pass an address of "
                            "this machine without brackets, e.g. 127.0.0.1, ::1 or 0.0.0.0 (every network)") from exc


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




def display_size(height: int, width: int) -> tuple[int, int]:
    """``(width, height)`` the SFS outputs of a ``height`` x ``width`` frame are shown at (aspect kept)."""
    if width <= DISPLAY_WIDTH:
        return width, height
    return DISPLAY_WIDTH, max(1, round(height * DISPLAY_WIDTH / width))


def _resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at ``size = (width, height)`` by nearest pixel (source ``floor(i * H / h)``, no blending).

    NaN (no depth) and the levels stay exact.  OpenCV's nearest resize costs a third of two
    ``numpy.take`` calls, and a tenth of a fancy index, per 640x480 float32 frame.
    """
    return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)


def _shown(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at the display ``size = (width, height)``: as it is when it already has that size."""
    return image if image.shape[1::-1] == size else _resized(image, size)


def depth_u16(depth: np.ndarray) -> np.ndarray:
    """Normalized depth (NaN = none) to the shown depth ``DEPTH_NEAR + d * (1 - DEPTH_NEAR)`` in uint16 units."""
    shown = depth * np.float32((1.0 - DEPTH_NEAR) * DEPTH_METER) + np.float32(DEPTH_NEAR * DEPTH_METER)
    if shown.dtype == np.float32:
        # No depth (NaN) becomes 0 in place: cv2.patchNaNs is ~3x faster than np.nan_to_num here (float32 only).
        cv2.patchNaNs(shown, 0.0)
    else:
        np.nan_to_num(shown, nan=0.0, copy=False)
    return shown.astype(np.uint16)


def level_colors(n_levels: int) -> tuple[tuple[int, int, int], ...]:
    """One colour per contour level, 0 (near) to n_levels - 1 (deep), as the paper's figures: deep is blue."""
    ramp = np.linspace(255, 0, n_levels).astype(np.uint8).reshape(-1, 1)
    bgr = cv2.applyColorMap(ramp, cv2.COLORMAP_JET).reshape(-1, 3)
    return tuple((int(r), int(g), int(b)) for b, g, r in bgr)


def _pixel_centres(mask: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Image coordinates (x, y) of the centres of the True pixels of ``mask`` resized to ``shape``, (N, 2) float32.

    ``shape = (H, W)`` (None: ``mask``'s own) is the size ``mask`` is resized to by nearest pixel,
    as :class:`sfs.depth.DepthResult` resizes its masks to the input size: the points are those of
    ``cv2.resize(mask, (W, H), interpolation=cv2.INTER_NEAREST)``, in the same (raster) order,
    computed from the few True pixels of the small mask, not from the resized one (a 640x480 resize
    and scan per frame for a few hundred points).
    """
    if shape is None or tuple(shape) == mask.shape:
        rows, cols = np.divmod(np.flatnonzero(mask), mask.shape[1])
        return np.column_stack((cols, rows)).astype(np.float32) + np.float32(0.5)
    (row_starts, row_stops), (col_starts, col_stops) = _nearest_spans(mask.shape, tuple(shape))
    rows, cols = np.divmod(np.flatnonzero(mask), mask.shape[1])
    # Each True pixel becomes the block of output rows and columns that take it (empty when
    # shrinking skips it); the blocks' flat output indices, sorted, are the raster order.
    first_row, first_col = row_starts[rows], col_starts[cols]
    height, width = row_stops[rows] - first_row, col_stops[cols] - first_col
    sizes = height * width
    pixel = np.repeat(np.arange(rows.size), sizes)
    within = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    block_width = width[pixel]
    flat = (first_row[pixel] + within // block_width) * shape[1] + first_col[pixel] + within % block_width
    out_rows, out_cols = np.divmod(np.sort(flat), shape[1])
    return np.column_stack((out_cols, out_rows)).astype(np.float32) + np.float32(0.5)


@lru_cache(maxsize=8)
def _nearest_spans(small: tuple[int, int], large: tuple[int, int]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """For each row and each column of a ``small`` (h, w) image, the span of ``large`` (H, W) rows or columns
    that a nearest-pixel ``cv2.resize`` from ``small`` to ``large`` fills from it: ``((row starts, row stops),
    (column starts, column stops))``, empty spans where none.  Read from OpenCV's own mapping (a resize of
    the index ramps), which is monotone, so each span is one run.
    """
    spans = []
    for length, target in zip(small, large, strict=True):
        source = cv2.resize(np.arange(length, dtype=np.int32).reshape(1, -1), (target, 1),
                            interpolation=cv2.INTER_NEAREST).ravel()
        starts = np.searchsorted(source, np.arange(length), side="left")
        stops = np.searchsorted(source, np.arange(length), side="right")
        spans.append((starts, stops))
    return tuple(spans)


class RerunSink:
    """Log frames to Rerun from a child process, fed by a background thread.

    Parameters
    ----------
    targets : RerunTargets
        From :func:`stream.sinks.choose_targets`.
    config : AppConfig
        The camera model (pinhole intrinsics) and the number of contour levels.
    log : callable (str) -> None
        Receives one line per problem, and the final counts.
    queue_size : int
        Frames that may wait for the writer thread.
    drop_when_full : bool
        Drop and count frames that find the queue full (a live source) instead of making
        ``write`` wait (a file or replay).
    jpeg : JpegCache or None
        The camera image's JPEG, shared with the other sinks; None makes the sink its own
        at ``config.sinks.jpeg_quality``.
    info : callable (str) -> None or None
        Receives where the data goes (no problem: the CLI prints it as a notice, not with
        ``--quiet``); None sends it to ``log``.
    """

    name = "rerun"

    def __init__(self, targets: RerunTargets, *, config: AppConfig, log: Callable[[str], None],
                 queue_size: int = 16, drop_when_full: bool = False, jpeg: JpegCache | None = None,
                 info: Callable[[str], None] | None = None) -> None:
        self._config = config
        self._jpeg = jpeg if jpeg is not None else JpegCache(quality=config.sinks.jpeg_quality,
                                                             use_camera_jpeg=config.sinks.camera_jpeg == "source")
        self._log = log
        self._info = log if info is None else info
        self._server: _WebViewerServer | None = None
        self._process: subprocess.Popen[bytes] | None = None
        #: The layout of the static data; None until the first frame.
        self._layout: StaticLayout | None = None
        #: True once a frame of another size has been reported (once per run).
        self._resized = False
        self._prev_arrival_ns: int | None = None
        self._closed = False
        #: Why the ``--connect`` viewer is not streamed to; None when it is, or was not asked for.
        self._viewer_lost: str | None = None
        #: Set once the child's first reply (its targets opened, or not) arrived, or it ended without one.
        self._child_started = threading.Event()
        #: Set once the child's final report arrived or the child ended without one.
        self._child_ended = threading.Event()
        #: The child's finalize failure (a flush that did not deliver everything); None when whole.
        self._finish_failure: str | None = None
        #: True once ``close`` gave up on the child and killed it: its end is no crash.
        self._killed = False
        #: True when the child could not open its targets: nothing it was handed was logged.
        self._open_failed = False
        try:
            child_targets = self._open_targets(targets)
            #: False when the only target was an unreachable viewer: then nothing is logged.
            self._has_target = bool(child_targets.rrd or child_targets.grpc_urls or child_targets.spawn)
            if self._has_target:
                self._start_child(child_targets)
        except BaseException:
            if self._server is not None:
                self._server.stop()
            raise
        self._writer = BackgroundWriter("rerun", self._handle, finish=self._finish, log=log, fatal=(OSError,),
                                        transient=(ValueError, TypeError, cv2.error),
                                        queue_size=queue_size, drop_when_full=drop_when_full,
                                        close_timeout_s=CONNECT_CLOSE_TIMEOUT_S if targets.connect
                                        else CLOSE_TIMEOUT_S)
        if self._process is not None:
            threading.Thread(target=self._read_replies, args=(child_targets,), name="oralstream-rerun-replies",
                             daemon=True).start()

    def _open_targets(self, targets: RerunTargets) -> ChildTargets:
        """Probe the viewer, start the web viewer server and say where the data goes; the child opens the rest."""
        grpc_urls: list[str] = []
        segment_min = self._config.sinks.rrd_segment_minutes
        stale: tuple[str, ...] = ()
        if targets.rrd:
            if segment_min:
                stale = existing_segments(targets.rrd, force=self._config.sinks.force)
            reason = " (no display found; pass --headless for no Rerun output)" if targets.rrd_is_default else ""
            more = (f", a new file every {segment_min:g} min of media ({rrd_segment_path(targets.rrd, 1)}, ...)"
                    if segment_min else "")
            final = rrd_final_path(targets.rrd)  # the name it has once the run ends (written as X.part until then)
            earlier = (f"; the {len(stale)} later segment file(s) of an earlier run there ({stale[0]}, ...) are "
                       f"replaced or removed when this run ends" if stale else "")
            self._info(f"rerun: saving to {final}{reason}{more}{earlier}; open it with `rerun {final}`")
        if targets.connect:
            problem = viewer_unreachable(targets.connect)
            if problem is None:
                grpc_urls.append(targets.connect)
                self._info(f"rerun: streaming to the viewer at {targets.connect}")
            else:
                self._viewer_lost = f"no viewer answered ({problem})"
                self._log(f"rerun: no Rerun viewer at {targets.connect} ({problem}); not streaming to it (start the "
                          f"viewer, e.g. `rerun`, before the run)")
        if targets.serve_bind:
            self._server = _WebViewerServer(targets.serve_bind)
            grpc_urls.append(self._server.grpc_url)
            reach = "loopback only: this machine" if is_loopback(targets.serve_bind) \
                else f"reachable by anyone who can reach {targets.serve_bind}"
            self._info(f"rerun: web viewer at {web_viewer_url(targets.serve_bind)} ({reach}); it stops when "
                      f"this run ends")
        return ChildTargets(recording_id=str(uuid.uuid4()), rrd=targets.rrd,
                            rrd_segment_ns=round(segment_min * 60e9), grpc_urls=tuple(grpc_urls),
                            spawn=targets.spawn,
                            flush_timeout_s=CONNECT_FLUSH_TIMEOUT_S if targets.connect else FLUSH_TIMEOUT_S,
                            level_colors=level_colors(self._config.sfs.n_levels), stale_segments=stale)

    def _start_child(self, child_targets: ChildTargets) -> None:
        """Start the child and hand it the targets; it opens them while this process goes on.

        The child needs about a second to import Rerun: meanwhile the source opens and the
        first frames are computed, and their payloads wait in the pipe and the writer queue
        (a file's frames are never dropped).  The command starts it before its own imports when
        its command line names a Rerun target (:func:`stream.sinks.rerun_start.prestart_for`), and
        the sink takes that one.  Whether the targets opened is the child's first reply
        (:meth:`_read_replies`).
        """
        # Started early by the command when its command line names a Rerun target (stream.sinks.rerun_start).
        process = take_prestarted() or start_child()
        self._process = process
        assert process.stdin is not None
        try:
            write_message(process.stdin, "open", asdict(child_targets))
        except BrokenPipeError:
            pass  # it ended at once: the reply reader says how

    def _opened(self, child_targets: ChildTargets) -> str | None:
        """Wait for the child's first reply; why its targets did not open, or None once they did."""
        process = self._process
        assert process is not None and process.stdout is not None
        if not select.select([process.stdout], [], [], OPEN_TIMEOUT_S)[0]:
            self._killed = True
            process.kill()
            return (f"the Rerun logging process did not open its outputs within {OPEN_TIMEOUT_S:g} s; pass "
                    f"--rrd PATH or --headless")
        reply = read_message(process.stdout)
        if reply is None:
            return (f"the Rerun logging process ended unexpectedly at start (exit status {process.wait()}; its "
                    f"traceback, if any, is on stderr); check that rerun-sdk is installed")
        kind, fields = reply
        if kind == "failed" and fields["what"] == "viewer":
            return f"cannot start the Rerun viewer: {fields['reason']}; pass --rrd PATH, --connect URL or --headless"
        if kind == "failed":
            # Rerun's native side failed, e.g. writing the .rrd header to a full disk.
            return (f"cannot start the Rerun output: {fields['reason']}; free disk space or pass another --rrd or "
                    f"--connect")
        if child_targets.spawn:
            self._info(f"rerun: spawned the viewer (memory limit {fields['viewer_memory_limit']})")
        return None

    def write(self, frame: Frame) -> None:
        """Queue ``frame`` (the writer thread hands it to the child); waits only for a full queue."""
        self._writer.submit(frame)

    def close(self) -> None:
        """Log what is queued, let the child flush to every target and end; idempotent.

        With ``--connect`` this takes at most :data:`CONNECT_CLOSE_TIMEOUT_S`, even when
        the viewer is gone: then the child is killed.
        """
        if self._closed:
            return
        self._closed = True
        if self._process is not None:
            # The close timeout is for delivering frames, not for the child's start (its imports).
            self._child_started.wait(OPEN_TIMEOUT_S)
        self._writer.close()
        process = self._process
        if process is not None:
            if self._writer.running:
                # Given up on while the child waits for an unreachable viewer (or a stuck disk).
                self._killed = True
                process.kill()
            elif process.poll() is None:
                # The writer thread ended without closing the pipe (it crashed): end the child the usual way.
                self._close_pipe()
            process.wait()
        if self._server is not None:
            self._server.stop()

    def stats(self) -> WriterStats:
        """Frames logged, dropped for a full queue, and lost to errors so far.

        An unreachable ``--connect`` viewer is a failure; when it was the only target, every
        frame given counts as lost, as every frame does when the child could not open its targets.
        """
        stats = self._writer.stats()
        if self._open_failed or (self._viewer_lost is not None and not self._has_target):
            stats = replace(stats, written=0, errors=stats.errors + stats.written)
        if self._viewer_lost is None:
            return stats
        return replace(stats, failure=stats.failure or self._viewer_lost)

    def _layout_of(self, height: int, width: int) -> StaticLayout:
        camera = self._config.sfs.camera
        display = display_size(height, width)
        return StaticLayout(height=height, width=width, display=display,
                            image_pinhole=camera.pinhole(height, width, scale=1.0),
                            depth_pinhole=camera.pinhole(display[1], display[0], scale=display[0] / width))

    def _handle(self, frame: Frame, arrival_ns: int) -> None:
        if not self._has_target:
            return  # nothing to log to
        process = self._process
        assert process is not None and process.stdin is not None
        messages: list[tuple[str, dict[str, Any]]] = []
        size = frame.image.shape[:2]
        if self._layout is None or (self._layout.height, self._layout.width) != size:
            if self._layout is not None and not self._resized:
                # A folder of images of mixed sizes, a camera that changed its format: before, every
                # frame of another size was refused by the child and lost to the recording.
                self._resized = True
                self._log(f"rerun: frame {frame.index} is {size[1]}x{size[0]}, not {self._layout.width}x"
                          f"{self._layout.height} as before; the camera's pinhole and views are logged again at the "
                          "new size (Rerun keeps one static layout: the viewer shows the newest for the whole "
                          "recording)")
            self._layout = self._layout_of(*size)
            messages.append(("static", asdict(self._layout)))
        messages.append(("frame", self._payload(frame, arrival_ns, self._layout.display)))
        try:
            for kind, fields in messages:
                write_message(process.stdin, kind, fields)
        except BrokenPipeError:
            # The child ended: wait for the reply reader, which reports why (once).
            self._child_ended.wait()
            raise SinkError(f"the Rerun logging process ended (exit status {process.wait()})") from None

    def _payload(self, frame: Frame, arrival_ns: int, display: tuple[int, int]) -> dict[str, Any]:
        """``frame`` reduced to what the child logs: numpy and OpenCV work, little interpreter time.

        ``index``, ``timestamp_ns``; ``jpeg`` (the input frame as a JPEG file); ``fps`` (frames
        handed to the sink per second since the previous one) and ``latency_ms`` (None when
        unknown); ``stage_ms`` (each stage's time); ``nav`` (the command's fields, or None);
        with depth, at the display size ``(h, w)`` and in the form Rerun logs: ``depth`` (uint16,
        :func:`depth_u16`, 0 = no depth), ``brightness`` (a JPEG file), ``classes`` (uint8, contour
        level + 1, 0 = no estimate), ``highlights`` (N, 2) float32 pixel centres at the input size,
        and the side view's ``profile_y``, ``lower_y``, ``upper_y`` (H,) float32.  Converted here,
        in numpy and OpenCV (which let go of the interpreter lock), so the pipe carries half the
        bytes and the child only logs.
        """
        # Processing rate: frames handed to the sink per second of wall time (the media
        # rate is fixed by the file and says nothing about keeping up).
        fps = None
        if self._prev_arrival_ns is not None and arrival_ns > self._prev_arrival_ns:
            fps = 1e9 / (arrival_ns - self._prev_arrival_ns)
        self._prev_arrival_ns = arrival_ns
        nav = frame.nav
        # A uint16 gray frame is shown by its top 8 bits (baseline JPEG is 8-bit).
        payload: dict[str, Any] = {
            "index": frame.index, "timestamp_ns": frame.timestamp_ns, "jpeg": self._jpeg.jpeg(frame), "fps": fps,
            "latency_ms": latency_ms(frame, arrival_ns),
            "stage_ms": {stage: duration_ns / 1e6 for stage, duration_ns in frame.timings_ns.items()},
            "nav": None if nav is None else {name: float(getattr(nav, name)) for name in _NAV_FIELDS}
            | {"advance": bool(nav.advance), "valid": bool(nav.valid), "reason": str(nav.reason),
               "outline": [[float(x), float(y)] for x, y in nav.outline]}}
        result = frame.depth
        if result is not None:
            # Only the per-row profiles are shown: resize those three, not the whole input-size side view.
            height = result.input_shape[0]
            side = [resize_profile(profile, height) if result.resized else profile
                    for profile in (result.work_side_view.profile_y, result.work_side_view.lower_y,
                                    result.work_side_view.upper_y)]
            # From the working-size arrays (at the default working size they are the display size):
            # the input-size views would be resized up only to be resized down again here.
            brightness = cv2.convertScaleAbs(_shown(result.work_brightness, display), alpha=255.0)
            ok, brightness_jpeg = cv2.imencode(".jpg", brightness, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg.quality])
            if not ok:
                raise ValueError(f"OpenCV could not encode the brightness of frame {frame.index} as JPEG")
            # Level -1 (no estimate) becomes class 0, level k class k + 1 (n_levels <= 64 fits in uint8).
            payload |= {"depth": depth_u16(_shown(result.work_depth, display)), "brightness": brightness_jpeg.tobytes(),
                        "classes": (_shown(result.work_top_view.levels, display) + 1).astype(np.uint8),
                        "highlights": _pixel_centres(result.work_highlight_mask, result.input_shape),
                        "profile_y": np.asarray(side[0]), "lower_y": np.asarray(side[1]),
                        "upper_y": np.asarray(side[2])}
        return payload

    def _read_replies(self, child_targets: ChildTargets) -> None:
        """Report targets that did not open; count the frames the child could not log; report a child that crashed."""
        process = self._process
        assert process is not None and process.stdout is not None
        problem = self._opened(child_targets)
        self._child_started.set()
        if problem is not None:
            self._open_failed = True
            self._writer.fail(problem)
            process.stdout.close()
            self._child_ended.set()
            return
        while (reply := read_message(process.stdout)) is not None:
            kind, fields = reply
            if kind == "lost":
                self._writer.lost_downstream(fields["index"], fields["reason"])
            elif kind == "done":
                self._finish_failure = fields["failure"]
                break
        else:
            status = process.wait()
            if not self._killed:
                self._writer.fail(f"the Rerun logging process ended unexpectedly (exit status {status}; its "
                                  f"traceback, if any, is on stderr)")
        process.stdout.close()
        self._child_ended.set()

    def _close_pipe(self) -> None:
        process = self._process
        assert process is not None and process.stdin is not None
        try:
            process.stdin.close()
        except BrokenPipeError:
            return  # the child already ended; the reply reader reports why

    def _finish(self) -> None:
        if self._process is None:
            return
        # EOF on its stdin makes the child flush, disconnect and send its final report.
        self._close_pipe()
        self._child_ended.wait()
        self._process.wait()
        if self._finish_failure is not None:
            raise SinkError(f"not all Rerun data was delivered: {self._finish_failure}")
