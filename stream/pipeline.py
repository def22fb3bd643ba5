"""The one pipeline loop: source -> stages -> sinks.

The loop owns pacing, the drop policy, timing and shutdown; sources, stages and sinks
only read, compute and write.  :class:`Pipeline` is the loop as an iterator of
:class:`Step` (the Python API, :mod:`stream.api`); :func:`run_pipeline`, which the CLI
calls, drives it to the end, so both share one code path.

Capture runs on its own reader thread, which hands frames to the loop:

* a **live** source (``source.live``) keeps only the newest frame: when a frame is
  still waiting as the next one arrives, the waiting one is dropped and counted, so a
  slow frame never stalls the camera nor piles up latency;
* a file or a replay at pace ``"realtime"`` plays **like a live camera**: the reader
  releases frame ``k`` at ``t0 + (timestamp_k - timestamp_0)`` (``t0``: the first
  release), stamping ``capture_ns`` then, and the newest frame wins when the loop is
  behind, so latency stays bounded by a few frames' processing on a machine that cannot
  keep up;
* with ``pipeline.no_drop`` a realtime file never drops: the loop paces it, and frames
  wait (the reader blocks while ``pipeline.queue_size`` frames are waiting);
* pace ``"asap"`` releases a file's frames as fast as the stages take them, never
  dropping one (regression, recording).

Latency is measured from ``frame.capture_ns`` to the end of the last stage.  A live
source stamps ``capture_ns`` when the camera delivered the image, a realtime file when
the frame was released; at ``"asap"`` or with ``no_drop`` the loop restamps it when it
takes the frame, so latency never counts the time a file frame waited for its turn.

Stages: with :class:`~stream.stage.OverlappedStage` first (the SFS worker process,
:mod:`stream.sfs_worker`, with ``pipeline.sfs_worker``), the loop hands it the next frame, when one is already waiting,
before it runs the later stages and the sinks on the current one; frames leave in the order
they came.  It never waits for a frame to take ahead, and a paced ``no_drop`` file takes none.

Shutdown: SIGINT, SIGTERM, SIGHUP or SIGQUIT lets the frames in flight finish (the current
one, and the next one when it was already handed to the SFS worker), then stops (a frame
waiting on the pacer is dropped); a second SIGINT raises ``KeyboardInterrupt`` at
once (see :func:`_stop_on_signals`).
Either way every sink, stage and the source are closed (sinks first), and the command
links last (their final stop is the run's last datagram), before returning.

Outputs: the files of the default sinks (``config.sinks.mcap``, ``config.sinks.rrd``) go
through :mod:`stream.outputs`, on the CLI and the Python API alike: checked against the
source and each other before anything is opened, written as ``X.part`` under an advisory
lock, and renamed to ``X`` when the run ends, also on a ``break`` (or an exception in the
caller's loop body: the pipeline sees the caller stop, and the files are complete).  An
error of the run itself removes them before the first frame was written (the previous
``X`` stays) and keeps them as ``X.part`` after it; a second Ctrl-C keeps a cut file as
``X.part`` (``oralstream recover`` rescues it).

A sink whose output is lost (a full disk, a write error) does not stop the run: the
other sinks go on, and the result names the failed sink and the frames it lost
(:attr:`RunResult.sink_failures`), which makes the exit status :data:`EXIT_SINK_FAILED`.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, cast, runtime_checkable

from stream import interrupts
from stream.config import AppConfig
from stream.errors import SinkError
from stream.frame import Frame
from stream.outputs import OutputSet, check_numbered_siblings, check_outputs, mcap_is_finalized, reserve_outputs
from stream.sinks.writer import WriterStats
from stream.sources import open_source
from stream.stage import OverlappedStage, Sink, Source, Stage
from stream.stats import RunStats

if TYPE_CHECKING:
    from nav.command import NavCommand
    from sfs.depth import DepthResult

#: Exit status of a run by why it stopped: 128 + the signal number for signals.
#: ``"stopped"``: the caller ended it (``Pipeline.stop()``, a ``break``); ``"error"``: an exception did.
#: (A stop by signal is 128 + its number, :meth:`RunResult.exit_code`.)
EXIT_CODES = {"end": 0, "max_frames": 0, "stopped": 0, "error": 1}
#: Exit status of a run that reached its end but lost (part of) an output.
EXIT_SINK_FAILED = 1

# How often the loop looks at the stop flag while waiting for a frame.
_POLL_S = 0.1
# How long shutdown waits for the reader thread before closing the source under it.
_READER_JOIN_S = 1.0

_LOG = logging.getLogger(__name__)


@runtime_checkable
class CountingSink(Sink, Protocol):
    """A sink that counts what happened to its frames (every sink of :mod:`stream.sinks` does)."""

    def stats(self) -> WriterStats: ...


@dataclass(frozen=True, slots=True)
class SinkFailure:
    """A sink whose output stopped for good during the run.

    Attributes
    ----------
    sink : str
        The sink's ``name`` (``"mcap"``, ``"rerun"``).
    reason : str
        What stopped it (:attr:`stream.sinks.writer.WriterStats.failure`).
    written : int
        Frames it wrote before it stopped.
    given : int
        Frames the pipeline handed it.
    """

    sink: str
    reason: str
    written: int
    given: int

    @property
    def lost(self) -> int:
        """Frames handed to the sink that it did not write."""
        return self.given - self.written


@dataclass(frozen=True, slots=True)
class RunResult:
    """How a run ended.

    Attributes
    ----------
    stats : dict
        The ``--stats-json`` report (see :meth:`stream.stats.RunStats.to_json_dict`).
    stop_reason : str
        ``"end"`` (end of stream), ``"max_frames"``, ``"SIGINT"`` or ``"SIGTERM"``.
    sink_failures : tuple of SinkFailure
        The sinks whose output was lost, in the order they were opened; empty when all
        completed.
    """

    stats: dict[str, Any]
    stop_reason: str
    sink_failures: tuple[SinkFailure, ...] = ()

    @property
    def exit_code(self) -> int:
        """128 + signal number when stopped by a signal; else 1 if an output was lost, 0 for a complete run.

        A signal keeps its status even when an output failed, as shells and service
        managers read 130 / 143 as "stopped on request"; the failure is in the summary.
        """
        if self.stop_reason.startswith("SIG"):
            return 128 + int(signal.Signals[self.stop_reason])
        status = EXIT_CODES[self.stop_reason]
        if status == 0 and self.sink_failures:
            return EXIT_SINK_FAILED
        return status


def _sink_failures(sinks: Sequence[Sink], *, frames: int) -> tuple[SinkFailure, ...]:
    """The closed ``sinks`` that report a lost output, each with the ``frames`` it was handed."""
    failures = []
    for sink in sinks:
        if isinstance(sink, CountingSink):
            counts = sink.stats()
            if counts.failure is not None:
                failures.append(SinkFailure(sink=sink.name, reason=counts.failure, written=counts.written,
                                            given=frames))
    return tuple(failures)


def default_stages(config: AppConfig, *, log: Callable[[str], None] | None = None) -> list[Stage]:
    """The processing stages of a run, in order: SFS depth (in a worker process when
    ``config.pipeline.uses_sfs_worker``, :mod:`stream.sfs_worker`; ``log`` hears it if that
    process ends mid-run and the depth goes on in this one), then navigation."""
    # Imported here: only a run with default stages needs the SFS and nav cores.
    from stream.nav_stage import NavStage
    from stream.sfs_stage import SFSStage

    sfs: Stage | None = None
    if config.pipeline.uses_sfs_worker:
        from stream.sfs_worker import SFSWorkerStage

        try:
            sfs = SFSWorkerStage(config.sfs, log=log)
        except OSError as error:  # no shared memory or no process to be had (e.g. a file size limit)
            _LOG.info("estimating depth in this process: the SFS worker could not start (%s)", error)
    if sfs is None:
        sfs = SFSStage(config.sfs)
    return [sfs, NavStage(config.nav, camera=config.sfs.camera)]


class _Stop:
    """The stop request shared by the signal handlers, the loop and the reader."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        self.reason = self.reason or reason
        self.event.set()


#: The signals that stop a run cleanly: Ctrl-C, ``kill``, a closed terminal or SSH session, Ctrl-\\.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
#: Signals whose default action also ends the process (``kill -USR1``, a CPU-time limit's
#: SIGXCPU, an alarm or timer nobody handles, a UPS's SIGPWR): each would end the run with its
#: outputs unfinished (``.part`` files) and no final stop sent to the robot.  They stop the run
#: cleanly like :data:`STOP_SIGNALS`, but only while their disposition is the default: a handler
#: or ``SIG_IGN`` that the embedding program (or a profiler, or pytest-timeout) installed is left
#: alone.
DEFAULT_FATAL_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGUSR1", "SIGUSR2", "SIGALRM", "SIGXCPU", "SIGVTALRM", "SIGPROF",
                                       "SIGPWR", "SIGIO")
    if hasattr(signal, name))


def stop_signals() -> tuple[int, ...]:
    """The signals to turn into a clean stop now: :data:`STOP_SIGNALS` and the
    :data:`DEFAULT_FATAL_SIGNALS` that still have their default (fatal) disposition, or one of
    oralstream's own stop handlers (:func:`mark_stop_handler`)."""
    def ours(signum: int) -> bool:
        handler = signal.getsignal(signum)
        return handler is signal.SIG_DFL or getattr(handler, "oralstream_stop", False)

    return STOP_SIGNALS + tuple(signum for signum in DEFAULT_FATAL_SIGNALS if ours(signum))


def mark_stop_handler(handler: Callable[[int, Any], None]) -> Callable[[int, Any], None]:
    """Mark ``handler`` as an oralstream stop handler, which :func:`stop_signals` may replace."""
    handler.oralstream_stop = True  # type: ignore[attr-defined]
    return handler


@contextmanager
def _stop_on_signals(stop: _Stop) -> Iterator[None]:
    """Turn each of :func:`stop_signals` into a stop request.

    A second SIGINT (Ctrl-C twice) interrupts at once with ``KeyboardInterrupt``; a repeated
    SIGTERM, SIGHUP, SIGQUIT or any other stop signal does not: the stop is already under way, and a service manager
    or a closing terminal that sends it again must not cut the outputs short (SIGKILL is for
    that).  The run then ends with the first signal's status, summary and stats.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # Python delivers signals to the main thread only; nothing to install.
        return

    @mark_stop_handler
    def handler(signum: int, _frame: object) -> None:
        if stop.event.is_set():
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return
        stop.request(signal.Signals(signum).name)

    previous = {signum: signal.signal(signum, handler) for signum in stop_signals()}
    if interrupts.take():
        # A Ctrl-C came before these handlers and its KeyboardInterrupt was lost (raised inside a
        # __del__ or a garbage collection, where Python ignores it: stream.interrupts): stop now.
        stop.request(signal.Signals.SIGINT.name)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


_END = object()


@dataclass(frozen=True, slots=True)
class _ReaderFailure:
    error: BaseException


class _Handoff:
    """Frames from the reader thread to the loop, with the source's drop policy.

    Parameters
    ----------
    capacity : int
        Frames that may wait (files); a live source keeps one, the newest.
    keep_newest : bool
        Drop the waiting frame when a newer one arrives (live), rather than block.
    """

    def __init__(self, capacity: int, *, keep_newest: bool) -> None:
        self._items: deque[object] = deque()
        self._capacity = 1 if keep_newest else capacity
        self._keep_newest = keep_newest
        self._changed = threading.Condition()
        self._closed = False
        self.dropped = 0

    def put(self, item: object, *, final: bool = False) -> bool:
        """Hand over a frame (or, with ``final``, the end marker, never dropped nor blocked).

        Returns False when the loop has closed the handoff (the reader should stop).
        """
        with self._changed:
            if not final:
                if self._keep_newest:
                    while len(self._items) >= self._capacity:
                        self._items.popleft()
                        self.dropped += 1
                while len(self._items) >= self._capacity and not self._closed:
                    self._changed.wait()
            if self._closed:
                return False
            self._items.append(item)
            self._changed.notify_all()
            return True

    def get(self, timeout: float) -> object | None:
        """The oldest waiting item, or None when nothing arrived within ``timeout``."""
        with self._changed:
            if not self._items:
                self._changed.wait(timeout)
            if not self._items:
                return None
            item = self._items.popleft()
            self._changed.notify_all()
            return item

    def close(self) -> None:
        """Wake and release the reader: later puts return False."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()


class _MediaClock:
    """Releases a file's frames at their media time: frame ``k`` at ``t0 + (timestamp_k - timestamp_0)``.

    ``t0`` is when the first frame was released.  A released frame is restamped
    (``capture_ns``) with its release, as if a camera had delivered it then.
    """

    def __init__(self, stop: _Stop) -> None:
        self._stop = stop
        self._origin: tuple[int, int] | None = None

    def due_ns(self, timestamp_ns: int) -> int:
        """When (monotonic ns) a frame of media time ``timestamp_ns`` is due; call after the first release."""
        assert self._origin is not None, "due_ns before the first release"
        first_release_ns, first_timestamp_ns = self._origin
        return first_release_ns + timestamp_ns - first_timestamp_ns

    def release(self, frame: Frame) -> Frame | None:
        """Wait until ``frame`` is due and return it restamped; None when a stop came first."""
        if self._origin is None:
            self._origin = (time.monotonic_ns(), frame.timestamp_ns)
        due_s = (self.due_ns(frame.timestamp_ns) - time.monotonic_ns()) / 1e9
        if due_s > 0.0 and self._stop.event.wait(due_s):
            return None
        return frame.with_(capture_ns=time.monotonic_ns())


class _IncreasingTimestamps:
    """The source's frames, with timestamps that always increase.

    Every stage downstream relies on it: the steering filter takes its time step from the
    timestamps and refuses one that does not increase (:class:`nav.errors.NavTimestampError`),
    and an MCAP reader orders by them.  The file and camera sources already keep them
    increasing, but a recording from elsewhere (an MCAP with two frames at one log time) or a
    source of the Python API need not: before, one such frame ended the run, and a robot lost
    its command mid-stream.  A frame whose timestamp is not after the previous frame's is kept
    (never dropped: a file's replay stays lossless) and given the previous one's + 1 ns; the
    first is reported once and all are counted (``restamped`` in the stats).
    """

    def __init__(self, source: Source, log: Callable[[str], None]) -> None:
        self._source, self._log = source, log
        self._last_ns: int | None = None
        self.restamped = 0

    def __getattr__(self, name: str) -> object:  # uri, live, fps and whatever else the source offers
        return getattr(self._source, name)

    def read(self) -> Frame | None:
        frame = self._source.read()
        if frame is None:
            return None
        last = self._last_ns
        if last is not None and frame.timestamp_ns <= last:
            if not self.restamped:
                self._log(f"source {self._source.uri!r}: frame {frame.index}'s timestamp {frame.timestamp_ns} ns is "
                          f"not after the previous frame's {last} ns; it is given {last + 1} ns so time keeps "
                          "increasing (later ones are counted as 'restamped' in the stats)")
            self.restamped += 1
            frame = frame.with_(timestamp_ns=last + 1)
        self._last_ns = frame.timestamp_ns
        return frame

    def close(self) -> None:
        self._source.close()


#: With ``pipeline.read_after_command``, the capture thread starts decoding the next frame at the latest this
#: long before it is due, or twice the longest of its last :data:`READ_MARGIN_READS` reads (wall time) if that is
#: longer: a 640x480 MJPG frame's decode took 1.0-1.5 ms of CPU on the shared 2-core machine, but 10-30 ms of wall
#: time at load 10, where a fixed 5 ms made more frames late than reading ahead at once (docs/performance.md,
#: round 16); a machine that slow reads ahead at once again.
READ_MARGIN_MS = 5.0
#: Reads whose wall time sets the margin (see :data:`READ_MARGIN_MS`): half a second at 60 fps.
READ_MARGIN_READS = 30


class _LoopProgress:
    """The loop's word to the capture thread that a frame is done (its command sent, the sinks handed it).

    With ``pipeline.read_after_command`` the reader of a file played like a camera waits for it
    before decoding the next frame (see :func:`_read_frames`).
    """

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._done_index = -1
        self._closed = False

    def done(self, index: int) -> None:
        """Frame ``index`` (and every frame before it) needs nothing more of the loop's thread."""
        with self._changed:
            self._done_index = index
            self._changed.notify_all()

    def wait(self, index: int, deadline_ns: int) -> None:
        """Return once frame ``index`` is done, at ``deadline_ns`` (monotonic) or at :meth:`close`."""
        with self._changed:
            while self._done_index < index and not self._closed:
                left_s = (deadline_ns - time.monotonic_ns()) / 1e9
                if left_s <= 0.0:
                    return
                self._changed.wait(left_s)

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify_all()


def _read_frames(source: Source, handoff: _Handoff, stop: _Stop, clock: _MediaClock | None,
                 progress: _LoopProgress | None = None) -> None:
    """Reader thread: move frames from the source into the handoff until the end or a stop.

    With ``clock`` each frame is handed over at its media time (a file played like a camera).
    With ``progress`` too, the next frame is read once the loop is done with the one just handed
    over, or a margin (:data:`READ_MARGIN_MS`) before the next one is due (one frame interval after
    this one by the last two timestamps), whichever comes first.
    """
    floor_ns = round(READ_MARGIN_MS * 1e6)
    reads_ns: deque[int] = deque(maxlen=READ_MARGIN_READS)
    previous_ns: int | None = None
    try:
        while not stop.event.is_set():
            began_ns = time.monotonic_ns()
            frame = source.read()
            reads_ns.append(time.monotonic_ns() - began_ns)
            if frame is None:
                handoff.put(_END, final=True)
                return
            if clock is not None:
                frame = clock.release(frame)
                if frame is None:
                    return
            if not handoff.put(frame):
                return
            if clock is not None and progress is not None and previous_ns is not None:
                next_ns = frame.timestamp_ns + (frame.timestamp_ns - previous_ns)
                progress.wait(frame.index, clock.due_ns(next_ns) - max(floor_ns, 2 * max(reads_ns)))
            previous_ns = frame.timestamp_ns
    except Exception as exc:  # Not swallowed: the loop re-raises it on the main thread.
        handoff.put(_ReaderFailure(exc), final=True)


def _stop_reader(thread: threading.Thread, handoff: _Handoff, stop: _Stop, log: Callable[[str], None],
                 progress: _LoopProgress | None = None) -> None:
    stop.event.set()
    handoff.close()
    if progress is not None:
        progress.close()
    thread.join(_READER_JOIN_S)
    if thread.is_alive():
        log(f"the capture thread did not stop within {_READER_JOIN_S:g} s; closing the source under it")


@dataclass(frozen=True, slots=True)
class Step:
    """One processed frame, as :class:`Pipeline` yields it after every sink has been handed it.

    Attributes
    ----------
    frame : Frame
        The frame with every stage's result (``frame.depth``, ``frame.nav``, ``frame.timings_ns``).
    """

    frame: Frame

    @property
    def depth(self) -> DepthResult | None:
        """The SFS stage's result (None without that stage)."""
        return self.frame.depth

    @property
    def command(self) -> NavCommand | None:
        """The navigation stage's steering command (None without that stage)."""
        return self.frame.nav


class _Release:
    """How frames of this run go from the source to the loop, decided once from the config and the source.

    * a live source: as the camera delivers them, the newest wins;
    * a file at ``"realtime"``: released at media time by the reader, the newest wins
      (like a camera), or with ``no_drop`` paced by the loop and every frame kept;
    * a file at ``"asap"``: as fast as the loop takes them, every frame kept.
    """

    def __init__(self, config: AppConfig, source: Source) -> None:
        realtime = config.pipeline.pace == "realtime"
        file_like_camera = realtime and not source.live and not config.pipeline.no_drop
        self.keep_newest = source.live or file_like_camera
        self.clock_in_reader = file_like_camera
        self.clock_in_loop = realtime and not source.live and config.pipeline.no_drop
        # A camera's frames, and a file's released like a camera's, carry their delivery time.
        self.restamp = not self.keep_newest


#: Threads of OpenCV's own pool while a pipeline is open (see :func:`_opencv_threads`).
OPENCV_THREADS = 1
#: The environment variable by which a user sets OpenCV's pool size; when set, it is left alone.
OPENCV_THREADS_ENV = "OPENCV_FOR_THREADS_NUM"


@contextmanager
def _opencv_threads() -> Iterator[None]:
    """Run OpenCV's parallel loops on :data:`OPENCV_THREADS` thread while the pipeline is open; restore it after.

    SFS, navigation, both writer threads and the Rerun child already share two cores, and on the
    240x180 working images and 640x480 frames OpenCV's pool bought no wall time but cost CPU:
    both sinks, 640x480 asap, 6 alternated runs each, 18.5 -> 16.8 ms of CPU a frame (all processes)
    at 86.0 -> 92.6 fps, and in a second set 18.8 -> 17.2 ms at 89.9 -> 89.6 fps (the SFS stage alone
    3.94 -> 3.70 ms of CPU, 3.75 -> 3.71 ms wall).  The count is
    process-wide: the previous one is restored on close.  A user who set ``OPENCV_FOR_THREADS_NUM``
    chose a size, which is left as it is.
    """
    if OPENCV_THREADS_ENV in os.environ:
        yield
        return
    import cv2  # here: the pipeline's own module needs no OpenCV otherwise

    previous = cv2.getNumThreads()
    cv2.setNumThreads(OPENCV_THREADS)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


class Pipeline:
    """The pipeline as an iterator of :class:`Step`: what ``oralstream run`` and the Python API both drive.

    Opening (``open()``, ``with``, or the first ``iter``) opens everything before the first
    frame, in this order: the command links (their heartbeat then runs while the rest opens),
    the stages, the outputs' reservation (:mod:`stream.outputs`), the source, the other sinks.
    Iterating processes one frame per step with the pacing and drop policy of
    ``config.pipeline``, hands it to every sink, and yields it.
    ``close()`` (leaving the ``with`` block, a ``break``, an exception, the end) closes the
    capture, the sinks (files finalized), the source, the stages and, last, the command links,
    whose final stop is then the run's last datagram.  It is idempotent.

    In the main thread SIGINT and SIGTERM stop the run cleanly from ``open()`` to ``close()``
    (a second one raises ``KeyboardInterrupt``); in another thread no signal handler is
    installed, and :meth:`stop` ends the run.

    Parameters
    ----------
    config : AppConfig
        ``pipeline`` sets pacing, drops, ``max_frames`` and the queue; the other sections
        configure what is opened here.
    source : Source or str
        An opened source, or a URI for :func:`stream.sources.open_source`.
    stages : sequence of Stage or None
        Defaults to :func:`default_stages`.
    sinks : sequence of Sink or None
        Defaults to the command links of ``config.sinks.command_out``
        (:func:`stream.sinks.command_sink.open_command_links`), then
        :func:`stream.sinks.open_sinks` (the files and viewers named in ``config.sinks``).
    log : callable
        Receives one-line warnings (source stalls, sink trouble); they name the outputs by
        the paths given, not by their temporary names.
    progress : callable or None
        Called with the running :class:`~stream.stats.RunStats` after every frame.
    info : callable
        Receives one-line notices that are no problem (where the Rerun data goes).
    inputs : mapping of flag -> path, optional
        Other files the caller reads (``{"--config": path}``); no output may be one of them.
    outputs : mapping of flag -> path, optional
        Other files the caller writes once the run has ended (``{"--stats-json": path}``):
        checked and reserved with the run's own; after a run that ended normally they are
        left to the caller in :attr:`outputs` (write :meth:`OutputSet.part`, then
        :meth:`OutputSet.commit` or :meth:`OutputSet.discard`), after an error they are settled
        with the rest.

    Raises
    ------
    ConfigError, SinkError
        On opening, after the command links (so a receiver still gets the final stop) and
        the stages, before the source or any file is opened: an output is the source, an input or
        another output (by path, symlink or hard link), cannot be a file, or is being
        written by another run (naming its pid).
    """

    def __init__(self, config: AppConfig, *, source: Source | str, stages: Sequence[Stage] | None = None,
                 sinks: Sequence[Sink] | None = None, log: Callable[[str], None] = _LOG.warning,
                 progress: Callable[[RunStats], None] | None = None,
                 info: Callable[[str], None] = _LOG.info,
                 inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
                 outputs: Mapping[str, str | os.PathLike[str] | None] | None = None) -> None:
        self._own_outputs = {} if sinks is not None else {"--mcap": config.sinks.mcap, "--rrd": config.sinks.rrd}
        self._inputs = {"--source": source if isinstance(source, str) else None, **(inputs or {})}
        self._other_outputs = dict(outputs or {})
        self._outputs = OutputSet()
        self._error: BaseException | None = None
        self.config = config
        self.stats = RunStats()
        self._source_arg = source
        self._stages_arg = stages
        self._sinks_arg = sinks
        self._log = lambda line: log(self._outputs.user_paths(line))
        self._info = lambda line: info(self._outputs.user_paths(line))
        self._progress = progress
        self._stop = _Stop()
        self._cleanup = ExitStack()
        self._state = "new"
        self._reason: str | None = None
        self._sinks: list[Sink] = []
        self._result: RunResult | None = None

    # -- opening and closing ---------------------------------------------------------------------------

    def open(self) -> Pipeline:
        """Open everything (see the class docstring); a failure closes what was opened and propagates."""
        if self._state != "new":
            return self
        self._state = "open"
        try:
            self._open()
        except BaseException as error:
            self._reason, self._error = "error", error
            self.close()
            raise
        return self

    def _open(self) -> None:
        config, cleanup, log = self.config, self._cleanup, self._log
        cleanup.enter_context(_stop_on_signals(self._stop))
        cleanup.enter_context(_opencv_threads())
        source = None if isinstance(self._source_arg, str) else self._source_arg
        if source is not None:
            cleanup.callback(source.close)
        links: list[Sink] = []
        if self._sinks_arg is None:
            # Imported here: only a run with default sinks needs them.
            from stream.sinks.command_sink import open_command_links

            # First, and closed last: holds go out while the rest opens, the final stop after it closed.
            for link in open_command_links(config.sinks.command_out, log=log):
                cleanup.callback(link.close)
                links.append(link)
        # Then stages (pure settings, cheapest to reject), the outputs, the source, then the other sinks;
        # a source that fails to open leaves no output file behind (its X.part is removed).
        self._stages = default_stages(config, log=log) if self._stages_arg is None else list(self._stages_arg)
        for stage in self._stages:
            cleanup.callback(stage.close)
        # The outputs, checked and reserved (X.part, locked) before the source or any file is opened, so a
        # clash or a second run on them stops here; settled in close(), after every sink has finished its file.
        planned = check_outputs(inputs=self._inputs, outputs={**self._own_outputs, **self._other_outputs},
                                examples={"--mcap": "run.mcap", "--rrd": "run.rrd", "--stats-json": "stats.json"},
                                formats={"--mcap": "mcap", "--rrd": "rrd", "--stats-json": "json"},
                                force=config.sinks.force)
        if config.sinks.rrd_segment_minutes and self._own_outputs.get("--rrd"):
            check_numbered_siblings("--rrd", cast(str, self._own_outputs["--rrd"]),
                                    {**self._inputs, **self._own_outputs, **self._other_outputs},
                                    what="the later .rrd segment")
        self._outputs = reserve_outputs(planned)
        # A second Ctrl-C keeps the outputs as X.part, except an MCAP its sink had already finished.
        self._outputs.complete_when_interrupted["--mcap"] = mcap_is_finalized
        if source is None:
            source = open_source(cast(str, self._source_arg), config.source, log=log)
            cleanup.callback(source.close)
        source = self._source = cast(Source, _IncreasingTimestamps(source, log))
        sinks = self._sinks_arg
        if sinks is None:
            from stream.sinks import open_sinks

            # A live source's sinks drop frames they have no room for; a file's wait (never lose one).
            # The sinks write to the temporary names; close() renames each to its own.
            parts = {flag[2:]: str(self._outputs.part(flag)) for flag in self._own_outputs if flag in planned}
            sinks = open_sinks(dataclasses.replace(config, sinks=dataclasses.replace(config.sinks, **parts)),
                               log=log, live=source.live, info=self._info)
        # The command links are written first, so no file sink's wait ages a command.
        self._sinks = [*links, *sinks]
        # Callbacks run last-in first-out: the reader stops first, then the sinks close (files complete
        # even if a later close fails), then the source, the stages and the command links.
        for sink in sinks:
            cleanup.callback(sink.close)
        self._policy = _Release(config, source)
        self._handoff = _Handoff(config.pipeline.queue_size, keep_newest=self._policy.keep_newest)
        clock = _MediaClock(self._stop) if self._policy.clock_in_reader else None
        self._loop_progress = (_LoopProgress() if clock is not None and config.pipeline.read_after_command
                               else None)
        reader = threading.Thread(target=_read_frames,
                                  args=(source, self._handoff, self._stop, clock, self._loop_progress),
                                  name="oralstream-reader", daemon=True)
        reader.start()
        cleanup.callback(_stop_reader, reader, self._handoff, self._stop, log, self._loop_progress)

    def __enter__(self) -> Pipeline:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, error: BaseException | None, _tb: object) -> None:
        if error is not None and not isinstance(error, GeneratorExit) and self._reason is None:
            self._reason, self._error = "error", error
        self.close()

    def stop(self) -> None:
        """Ask the run to stop after the frame in flight (from any thread); the reason is ``"stopped"``."""
        self._stop.request("stopped")

    def close(self) -> RunResult:
        """Close everything (idempotent) and return the :class:`RunResult`."""
        if self._result is not None:
            return self._result
        if self._state == "closing":
            raise RuntimeError("Pipeline.close() re-entered while closing")
        self._state = "closing"
        error = self._error
        try:
            self._cleanup.close()
        except BaseException as raised:  # a sink's close, or a second Ctrl-C while finishing
            error = raised
            raise
        finally:
            if hasattr(self, "_handoff"):
                self.stats.dropped = self._handoff.dropped
            if isinstance(getattr(self, "_source", None), _IncreasingTimestamps):
                self.stats.restamped = self._source.restamped
            # Read after the sinks closed: a failure in finalizing counts too.
            for sink in self._sinks:
                if isinstance(sink, CountingSink):
                    self.stats.add_sink(sink.name, sink.stats())
            reason = self._reason or self._stop.reason or "stopped"
            self._result = RunResult(stats=self.stats.to_json_dict(), stop_reason=reason,
                                     sink_failures=_sink_failures(self._sinks, frames=self.stats.frames))
            self._state = "closed"
            self._settle_outputs(error)
        return self._result

    def _settle_outputs(self, error: BaseException | None) -> None:
        """Commit, keep or discard the outputs now that every sink is closed (:meth:`OutputSet.settle`).

        The caller's own outputs stay open after a normal end, for it to write and commit.
        A rename that fails is raised once every other output is settled (the caller's too).
        """
        failure: SinkError | None = None
        for flag in self._outputs.pending():
            if error is None and flag in self._other_outputs:
                continue
            try:
                self._outputs.settle(error, (flag,))
            except SinkError as failed:
                failure = failure or failed
        if failure is not None:
            self._outputs.settle(failure)  # the caller's own too: it will not get to write them
            raise failure

    @property
    def outputs(self) -> OutputSet:
        """The reserved outputs (``X.part`` names, and the caller's own to commit after the run)."""
        return self._outputs

    @property
    def result(self) -> RunResult | None:
        """How the run ended, once closed; None before."""
        return self._result

    # -- the loop --------------------------------------------------------------------------------------

    def __iter__(self) -> Iterator[Step]:
        """Process and yield frames until the end, ``max_frames``, a stop or a signal; then close."""
        self.open()
        if self._state != "open":
            raise RuntimeError("this Pipeline has already run; make a new one")
        self._state = "running"
        try:
            self._reason = yield from self._steps()
        except GeneratorExit:
            self._reason = self._reason or "stopped"  # the caller broke out of its loop
            raise
        except BaseException as error:
            self._reason, self._error = "error", error
            raise
        finally:
            self.close()

    def _steps(self) -> Generator[Step, None, str]:
        """The loop.  An :class:`~stream.stage.OverlappedStage` first (the SFS worker) is handed the next
        frame, when one is already waiting, before the current one goes through the later stages and
        the sinks; frames come out in the order they went in, and a stop, the end or a reader failure
        first finishes the frames in flight (at most ``depth``)."""
        policy, handoff, stats, stop = self._policy, self._handoff, self.stats, self._stop
        clock = _MediaClock(stop) if policy.clock_in_loop else None
        max_frames = self.config.pipeline.max_frames
        first = self._stages[0] if self._stages and isinstance(self._stages[0], OverlappedStage) else None
        later = self._stages[1:] if first is not None else self._stages
        # A paced file (no_drop) waits for each frame's media time: no frame is taken ahead of it.
        depth = max(1, first.depth) if first is not None and clock is None else 1
        inflight: deque[tuple[Frame, int]] = deque()
        taken = 0
        ended: str | None = None
        failure: BaseException | None = None
        while True:
            # Take frames while there is room in flight: wait for one only when none is in flight.
            while (len(inflight) < depth and ended is None and not stop.event.is_set()
                   and (max_frames is None or taken < max_frames)):
                item = handoff.get(0.0 if inflight else _POLL_S)
                if item is None:
                    if inflight:
                        break
                    continue
                if item is _END:
                    ended = "end"
                    break
                if isinstance(item, _ReaderFailure):
                    ended, failure = "error", item.error
                    break
                frame = cast(Frame, item)
                if clock is not None:
                    released = clock.release(frame)
                    if released is None:
                        break
                    frame = released
                start_ns = time.monotonic_ns()
                if policy.restamp:
                    frame = frame.with_(capture_ns=start_ns)
                if first is not None:
                    first.submit(frame)
                inflight.append((frame, start_ns))
                taken += 1
            if not inflight:
                if failure is not None:
                    raise failure
                if ended is not None:
                    return ended
                if max_frames is not None and taken >= max_frames:
                    return "max_frames"
                return stop.reason or "end"
            frame, start_ns = inflight.popleft()
            if first is not None:
                frame, duration_ns = first.collect()
                frame = frame.with_timing(first.name, duration_ns)
            for stage in later:
                began_ns = time.perf_counter_ns()
                frame = stage.process(frame)
                frame = frame.with_timing(stage.name, time.perf_counter_ns() - began_ns)
            latency_ns = time.monotonic_ns() - frame.capture_ns
            for sink in self._sinks:
                sink.write(frame)
            if self._loop_progress is not None:
                self._loop_progress.done(frame.index)
            # An error from now on keeps the outputs (as X.part) rather than removing frames already written.
            self._outputs.keep_on_error = True
            stats.dropped = handoff.dropped
            stats.add_frame(start_ns=start_ns, end_ns=time.monotonic_ns(), latency_ns=latency_ns,
                            timings_ns=frame.timings_ns)
            if self._progress is not None:
                self._progress(stats)
            yield Step(frame)


def run_pipeline(config: AppConfig, *, source: Source | str, stages: Sequence[Stage] | None = None,
                 sinks: Sequence[Sink] | None = None, log: Callable[[str], None] = _LOG.warning,
                 progress: Callable[[RunStats], None] | None = None,
                 info: Callable[[str], None] = _LOG.info) -> RunResult:
    """Run source -> stages -> sinks until the end of the stream, ``max_frames`` or a signal.

    Drives a :class:`Pipeline` to its end (the Python API's code path too).  Everything is
    opened before the first frame is processed, so a bad source, stage setting or sink
    output fails before any work.  The pipeline owns what it is given: the source, every
    stage and every sink are closed when it returns or raises.

    Parameters
    ----------
    config, source, stages, sinks, log, progress, info
        As for :class:`Pipeline`.

    Returns
    -------
    RunResult
        With ``stop_reason`` ``"SIGINT"`` / ``"SIGTERM"`` when a signal stopped it, and
        ``sink_failures`` naming each sink whose output was lost.

    Raises
    ------
    StreamError, SFSError, NavError
        From opening or running any part; everything opened is closed first.
    KeyboardInterrupt
        On a second SIGINT (the first stop signal stops cleanly).
    """
    pipeline = Pipeline(config, source=source, stages=stages, sinks=sinks, log=log, progress=progress, info=info)
    for _ in pipeline:
        pass
    return pipeline.close()
