"""A paced run's scheduling: the writer threads give way to the frame in the stages, and CPython's
switch interval is lowered while the run is open and restored after (behaviour, not timing)."""

from __future__ import annotations

import sys
import threading

import pytest

from stream import pipeline
from stream.pipeline import PACED_SWITCH_INTERVAL_S, run_pipeline
from stream.sinks import writer as writer_module
from stream.sinks.writer import FOREGROUND, BackgroundWriter, Foreground
from tests.stream.test_mcap_sink import make_frames, read_by_topic
from tests.stream.test_pipeline import ListSource, Stage, SteppedLiveSource, config


class WriterSink:
    """A sink on a real writer thread that records, per frame, whether a loop had a frame in its stages."""

    name = "writer"

    def __init__(self) -> None:
        self.handled: list[int] = []
        self._writer = BackgroundWriter("writer", self._handle, finish=lambda: None, log=lambda line: None)

    def _handle(self, frame, arrival_ns: int) -> None:
        self.handled.append(frame.index)

    def write(self, frame) -> None:
        self._writer.submit(frame)

    def close(self) -> None:
        self._writer.close()

    def stats(self):
        return self._writer.stats()


def test_a_writer_does_not_take_a_frame_while_the_loop_is_busy(monkeypatch) -> None:
    monkeypatch.setattr(writer_module, "GIVE_WAY_MAX_S", 30.0)
    handled = threading.Event()
    writer = BackgroundWriter("test", lambda frame, arrival_ns: handled.set(), finish=lambda: None,
                              log=lambda line: None)
    try:
        with FOREGROUND.busy():
            writer.submit(make_frames(1)[0])
            assert not handled.wait(0.2)  # queued, and held while the frame is in the stages
        assert handled.wait(30.0)  # written once the loop is idle
    finally:
        assert writer.close().written == 1


def test_a_loop_that_stays_busy_holds_a_writer_no_longer_than_the_cap(monkeypatch) -> None:
    monkeypatch.setattr(writer_module, "GIVE_WAY_MAX_S", 0.01)
    handled = threading.Event()
    writer = BackgroundWriter("test", lambda frame, arrival_ns: handled.set(), finish=lambda: None,
                              log=lambda line: None)
    with FOREGROUND.busy():
        writer.submit(make_frames(1)[0])
        assert handled.wait(30.0)  # written although the loop never went idle
    assert writer.close().written == 1


def test_foreground_counts_overlapping_loops() -> None:
    foreground = Foreground()
    assert not foreground.is_busy and foreground.wait_idle(0.0)
    with foreground.busy():
        with foreground.busy():
            assert foreground.is_busy
        assert foreground.is_busy and not foreground.wait_idle(0.0)
    assert not foreground.is_busy and foreground.wait_idle(0.0)


@pytest.mark.parametrize(("pace", "no_drop", "paced"), [("realtime", False, True), ("realtime", True, True),
                                                        ("asap", False, False)])
def test_a_paced_run_marks_its_stages_busy_and_lowers_the_switch_interval(pace: str, no_drop: bool,
                                                                          paced: bool) -> None:
    before = sys.getswitchinterval()
    seen: list[tuple[bool, float]] = []
    sink = WriterSink()
    frames = 12
    result = run_pipeline(config(pace=pace, no_drop=no_drop), source=ListSource(frames, fps=200.0), sinks=[sink],
                          stages=[Stage(action=lambda frame: seen.append((FOREGROUND.is_busy,
                                                                          sys.getswitchinterval())))])
    assert sys.getswitchinterval() == before  # restored after the run
    assert not FOREGROUND.is_busy
    expected_interval = min(before, PACED_SWITCH_INTERVAL_S) if paced else before
    assert seen and all(busy == paced and interval == pytest.approx(expected_interval) for busy, interval in seen)
    # No frame lost between the loop and the writer thread; no_drop and asap keep every frame of the file.
    assert sink.handled == [index for index in range(frames) if index in sink.handled]
    assert len(sink.handled) == result.stats["frames"] == frames - result.stats["dropped"]
    if no_drop or not paced:
        assert result.stats["dropped"] == 0 and sink.handled == list(range(frames))


def test_a_live_source_is_paced_even_at_asap() -> None:
    source = SteppedLiveSource()
    seen: list[tuple[bool, float]] = []

    def record_and_deliver_one(frame) -> None:
        seen.append((FOREGROUND.is_busy, sys.getswitchinterval()))
        source.allow(1)

    run_pipeline(config(pace="asap", max_frames=3), source=source, stages=[Stage(action=record_and_deliver_one)],
                 sinks=[WriterSink()])
    assert len(seen) == 3
    assert all(busy and interval <= PACED_SWITCH_INTERVAL_S for busy, interval in seen)


def test_the_switch_interval_set_by_someone_else_meanwhile_is_left_alone() -> None:
    before = sys.getswitchinterval()
    try:
        with pipeline._switch_interval(PACED_SWITCH_INTERVAL_S):
            sys.setswitchinterval(0.002)
        assert sys.getswitchinterval() == pytest.approx(0.002)
        sys.setswitchinterval(0.0001)
        with pipeline._switch_interval(PACED_SWITCH_INTERVAL_S):  # never raised
            assert sys.getswitchinterval() == pytest.approx(0.0001)
        assert sys.getswitchinterval() == pytest.approx(0.0001)
    finally:
        sys.setswitchinterval(before)


def test_a_writer_that_has_fallen_behind_does_not_give_way(monkeypatch) -> None:
    monkeypatch.setattr(writer_module, "GIVE_WAY_MAX_S", 30.0)
    release_first = threading.Event()
    handled: list[int] = []
    progressed = threading.Condition()

    def handle(frame, arrival_ns: int) -> None:
        if frame.index == 0:
            assert release_first.wait(30.0)
        with progressed:
            handled.append(frame.index)
            progressed.notify_all()

    writer = BackgroundWriter("test", handle, finish=lambda: None, log=lambda line: None, queue_size=4)
    frames = make_frames(5)
    writer.submit(frames[0])  # taken at once (the loop is idle) and held in the handler
    with FOREGROUND.busy():
        for frame in frames[1:]:
            writer.submit(frame)  # the queue full: behind
        release_first.set()
        with progressed:
            # Frames 1 and 2 leave at least half the queue behind them: written while the loop is busy;
            # frame 3 leaves one frame of four: it waits for the loop.
            assert progressed.wait_for(lambda: len(handled) >= 3, timeout=30.0)
            assert not progressed.wait_for(lambda: len(handled) >= 4, timeout=0.2)
    with progressed:
        assert progressed.wait_for(lambda: len(handled) == 5, timeout=30.0)
    assert handled == [0, 1, 2, 3, 4] and writer.close().written == 5


class FramesSource(ListSource):
    """:func:`make_frames`' frames (depth and commands) as a file at ``fps``."""

    def __init__(self, count: int, *, fps: float) -> None:
        super().__init__(count, fps=fps)
        self._frames = make_frames(count)

    def read(self):
        frame = super().read()
        return None if frame is None else self._frames[frame.index].with_(
            timestamp_ns=frame.timestamp_ns, capture_ns=0)


@pytest.mark.parametrize("no_drop", [False, True])
def test_a_realtime_run_writes_every_processed_frame_with_its_latency_to_the_mcap(tmp_path, no_drop: bool) -> None:
    from stream.mcap_schema import TOPIC_IMAGE, TOPIC_LATENCY
    from stream.sinks.mcap_sink import McapSink

    frames, logs = 20, []
    path = tmp_path / "run.mcap"
    result = run_pipeline(config(pace="realtime", no_drop=no_drop), source=FramesSource(frames, fps=100.0),
                          stages=[Stage()], sinks=[McapSink(path, log=logs.append)])
    topics = read_by_topic(path.read_bytes())
    latency = [decoded for _, _, decoded in topics[TOPIC_LATENCY]]
    assert len(topics[TOPIC_IMAGE]) == len(latency) == result.stats["frames"] == frames - result.stats["dropped"]
    if no_drop:
        assert [entry["frame"] for entry in latency] == list(range(frames))
    assert all(entry["latency_ms"] is not None and entry["latency_ms"] >= 0.0 and "work" in entry["stages_ms"]
               for entry in latency)
    assert not logs


def test_a_waiting_writer_goes_on_once_the_loop_has_finished_a_frame_even_if_it_is_busy_again() -> None:
    foreground = Foreground()
    done: list[bool] = []
    with foreground.busy():
        waiter = threading.Thread(target=lambda: done.append(foreground.wait_idle(30.0)))
        waiter.start()
        waiter.join(0.2)
        assert waiter.is_alive()  # the loop is still on its frame
    with foreground.busy():  # the next frame began before the waiter ran
        waiter.join(30.0)
        assert done == [True]
