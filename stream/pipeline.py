"""The one pipeline loop: source -> stages -> sinks.

The loop owns pacing, the drop policy, timing and shutdown; sources, stages and sinks
only read, compute and write.

Capture runs on its own reader thread, which hands frames to the loop:

* a **live** source (``source.live``) keeps only the newest frame: when a frame is
  still waiting as the next one arrives, the waiting one is dropped and counted, so a
  slow frame never stalls the camera nor piles up latency;
* a file or a replay never drops: the reader blocks while ``pipeline.queue_size``
  frames are waiting.

Pacing ``"realtime"`` releases frame ``k`` of a file no earlier than
``t0 + (timestamp_k - timestamp_0)``, ``t0`` being when the first frame was released;
``"asap"`` releases frames as fast as the stages take them.  A live source is already
real time and is never paced.

Latency is measured from ``frame.capture_ns`` to the end of the last stage.  A live
source stamps ``capture_ns`` when the camera delivered the image; for a file or a
replay the loop restamps it when the frame is released, so latency never counts the
time a file frame waited for its turn.

Shutdown: SIGINT or SIGTERM lets the frame in flight finish, then stops (a frame
waiting on the pacer is dropped); a second signal raises ``KeyboardInterrupt`` at once.
Either way every sink, stage and the source are closed (sinks first) before returning.

A sink whose output is lost (a full disk, a write error) does not stop the run: the
other sinks go on, and the result names the failed sink and the frames it lost
(:attr:`RunResult.sink_failures`), which makes the exit status :data:`EXIT_SINK_FAILED`.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, cast, runtime_checkable

from stream.config import AppConfig
from stream.frame import Frame
from stream.sinks.writer import WriterStats
from stream.sources import open_source
from stream.stage import Sink, Source, Stage
from stream.stats import RunStats

#: Exit status of a run by why it stopped: 128 + the signal number for signals.
EXIT_CODES = {"end": 0, "max_frames": 0, "SIGINT": 130, "SIGTERM": 143}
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


def default_stages(config: AppConfig) -> list[Stage]:
    """The processing stages of a run, in order: SFS depth, then navigation."""
    # Imported here: only a run with default stages needs the SFS and nav cores.
    from stream.nav_stage import NavStage
    from stream.sfs_stage import SFSStage

    return [SFSStage(config.sfs), NavStage(config.nav, camera=config.sfs.camera)]


class _Stop:
    """The stop request shared by the signal handlers, the loop and the reader."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        self.reason = self.reason or reason
        self.event.set()


@contextmanager
def _stop_on_signals(stop: _Stop) -> Iterator[None]:
    """Turn SIGINT/SIGTERM into a stop request; a second one interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield  # Python delivers signals to the main thread only; nothing to install.
        return

    def handler(signum: int, _frame: object) -> None:
        if stop.event.is_set():
            raise KeyboardInterrupt
        stop.request(signal.Signals(signum).name)

    previous = {signum: signal.signal(signum, handler) for signum in (signal.SIGINT, signal.SIGTERM)}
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


def _read_frames(source: Source, handoff: _Handoff, stop: _Stop) -> None:
    """Reader thread: move frames from the source into the handoff until the end or a stop."""
    try:
        while not stop.event.is_set():
            frame = source.read()
            if frame is None:
                handoff.put(_END, final=True)
                return
            if not handoff.put(frame):
                return
    except Exception as exc:  # Not swallowed: the loop re-raises it on the main thread.
        handoff.put(_ReaderFailure(exc), final=True)


def _stop_reader(thread: threading.Thread, handoff: _Handoff, stop: _Stop, log: Callable[[str], None]) -> None:
    stop.event.set()
    handoff.close()
    thread.join(_READER_JOIN_S)
    if thread.is_alive():
        log(f"the capture thread did not stop within {_READER_JOIN_S:g} s; closing the source under it")


def _loop(source: Source, stages: Sequence[Stage], sinks: Sequence[Sink], handoff: _Handoff, stats: RunStats,
          stop: _Stop, *, realtime: bool, max_frames: int | None,
          progress: Callable[[RunStats], None] | None) -> str:
    """Process frames until the stream ends, ``max_frames`` is reached or a stop is requested."""
    paced = realtime and not source.live
    first_release_ns: int | None = None
    first_timestamp_ns = 0
    while not stop.event.is_set():
        item = handoff.get(_POLL_S)
        if item is None:
            continue
        if item is _END:
            return "end"
        if isinstance(item, _ReaderFailure):
            raise item.error
        frame = cast(Frame, item)
        if paced:
            if first_release_ns is None:
                first_release_ns, first_timestamp_ns = time.monotonic_ns(), frame.timestamp_ns
            due_s = (first_release_ns + frame.timestamp_ns - first_timestamp_ns - time.monotonic_ns()) / 1e9
            if due_s > 0.0 and stop.event.wait(due_s):
                break
        start_ns = time.monotonic_ns()
        if not source.live:
            frame = frame.with_(capture_ns=start_ns)
        for stage in stages:
            began_ns = time.perf_counter_ns()
            frame = stage.process(frame)
            frame = frame.with_timing(stage.name, time.perf_counter_ns() - began_ns)
        latency_ns = time.monotonic_ns() - frame.capture_ns
        for sink in sinks:
            sink.write(frame)
        stats.dropped = handoff.dropped
        stats.add_frame(start_ns=start_ns, end_ns=time.monotonic_ns(), latency_ns=latency_ns,
                        timings_ns=frame.timings_ns)
        if progress is not None:
            progress(stats)
        if max_frames is not None and stats.frames >= max_frames:
            return "max_frames"
    return stop.reason or "end"


def run_pipeline(config: AppConfig, *, source: Source | str, stages: Sequence[Stage] | None = None,
                 sinks: Sequence[Sink] | None = None, log: Callable[[str], None] = _LOG.warning,
                 progress: Callable[[RunStats], None] | None = None,
                 info: Callable[[str], None] = _LOG.info) -> RunResult:
    """Run source -> stages -> sinks until the end of the stream, ``max_frames`` or a signal.

    Everything is opened before the first frame is processed, so a bad source, stage
    setting or sink output fails before any work.  The pipeline owns what it is given:
    the source, every stage and every sink are closed when it returns or raises.

    Parameters
    ----------
    config : AppConfig
        ``pipeline`` sets pacing, ``max_frames`` and the queue; the other sections
        configure what is opened here.
    source : Source or str
        An opened source, or a URI for :func:`stream.sources.open_source`.
    stages : sequence of Stage or None
        Defaults to :func:`default_stages`.
    sinks : sequence of Sink or None
        Defaults to :func:`stream.sinks.open_sinks` (the outputs named in ``config.sinks``).
    log : callable
        Receives one-line warnings (source stalls, sink trouble).
    info : callable
        Receives one-line notices that are no problem (where the Rerun data goes).
    progress : callable or None
        Called with the running :class:`~stream.stats.RunStats` after every frame.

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
        On a second SIGINT/SIGTERM (the first one stops cleanly).
    """
    stop = _Stop()
    stats = RunStats()
    with _stop_on_signals(stop), ExitStack() as cleanup:
        opened_source = None if isinstance(source, str) else source
        if opened_source is not None:
            cleanup.callback(opened_source.close)
        # Opening order: stages (pure settings, cheapest to reject), the source, then the sinks,
        # so a source that fails to open leaves no empty output file behind.
        stage_list = default_stages(config) if stages is None else list(stages)
        for stage in stage_list:
            cleanup.callback(stage.close)
        if opened_source is None:
            opened_source = open_source(source, config.source, log=log)
            cleanup.callback(opened_source.close)
        if sinks is None:
            from stream.sinks import open_sinks  # Imported here: only a default run needs every sink.

            # A live source's sinks drop frames they have no room for; a file's wait (never lose one).
            sinks = open_sinks(config, log=log, live=opened_source.live, info=info)
        sink_list = list(sinks)
        # Callbacks run last-in first-out: the reader stops first, then the sinks close (files complete
        # even if a later close fails), then the source and the stages.
        for sink in sink_list:
            cleanup.callback(sink.close)
        handoff = _Handoff(config.pipeline.queue_size, keep_newest=opened_source.live)
        reader = threading.Thread(target=_read_frames, args=(opened_source, handoff, stop),
                                  name="oralstream-reader", daemon=True)
        reader.start()
        cleanup.callback(_stop_reader, reader, handoff, stop, log)
        reason = _loop(opened_source, stage_list, sink_list, handoff, stats, stop,
                       realtime=config.pipeline.pace == "realtime", max_frames=config.pipeline.max_frames,
                       progress=progress)
        stats.dropped = handoff.dropped
    # Read after the ExitStack closed the sinks: a failure in finalizing counts too.
    for sink in sink_list:
        if isinstance(sink, CountingSink):
            stats.add_sink(sink.name, sink.stats())
    return RunResult(stats=stats.to_json_dict(), stop_reason=reason,
                     sink_failures=_sink_failures(sink_list, frames=stats.frames))
