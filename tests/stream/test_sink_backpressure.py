"""Sink queue policy: a file source's sinks wait for room (nothing lost); a live source's drop and count."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from stream.config import AppConfig, SinkConfig
from stream.frame import Frame
from stream.mcap_schema import TOPIC_DEPTH, TOPIC_IMAGE
from stream.sinks import open_sinks
from stream.sinks.mcap_sink import McapSink
from stream.sinks.writer import WRITER_NICENESS, BackgroundWriter
from tests.stream.test_mcap_sink import make_frames, read_by_topic


class _GatedHandler:
    """A writer's ``handle`` that holds every frame until ``gate`` opens."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.first = threading.Event()
        self.handled: list[int] = []

    def __call__(self, frame: Frame, arrival_ns: int) -> None:
        self.first.set()
        assert self.gate.wait(timeout=30.0), "the test never opened the gate"
        self.handled.append(frame.index)


def test_a_full_queue_makes_submit_wait_and_loses_nothing() -> None:
    handler = _GatedHandler()
    logs: list[str] = []
    writer = BackgroundWriter("test", handler, finish=lambda: None, log=logs.append, queue_size=2)
    frames = make_frames(8)
    submitted: list[int] = []

    def produce() -> None:
        for frame in frames:
            writer.submit(frame)
            submitted.append(frame.index)

    producer = threading.Thread(target=produce)
    producer.start()
    assert handler.first.wait(timeout=30.0)
    # One frame in the handler and two in the queue: the producer is held at the fourth.
    producer.join(timeout=0.2)
    assert producer.is_alive() and len(submitted) <= 3
    handler.gate.set()
    producer.join(timeout=30.0)
    stats = writer.close()
    assert (stats.written, stats.dropped_overflow, stats.errors) == (8, 0, 0)
    assert handler.handled == list(range(8))
    assert not logs


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_waiting_submit_gives_up_when_the_writer_thread_dies() -> None:
    gate = threading.Event()

    def crash_when_released(frame: Frame, arrival_ns: int) -> None:
        gate.wait(timeout=30.0)
        raise KeyError("a bug")  # not an I/O error: the writer thread dies

    writer = BackgroundWriter("test", crash_when_released, finish=lambda: None, log=lambda line: None,
                              queue_size=1)
    release = threading.Timer(0.2, gate.set)
    release.start()
    for frame in make_frames(4):  # the third waits for room that never comes, until the thread dies
        writer.submit(frame)
    release.join()
    stats = writer.close()
    assert (stats.written, stats.dropped_overflow) == (0, 0)
    assert stats.errors >= 2  # the frames after the crash; the queued one dies with the thread


def test_open_sinks_for_a_file_source_record_every_frame(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    config = AppConfig(sinks=SinkConfig(mcap=str(path), headless=True))
    (sink,) = open_sinks(config, log=lambda line: None, live=False)
    frames = make_frames(60)
    for frame in frames:  # far faster than the writer: the queue (32) fills and write waits
        sink.write(frame)
    sink.close()
    assert (sink.stats().written, sink.stats().dropped_overflow) == (60, 0)
    by_topic = read_by_topic(path.read_bytes())
    assert len(by_topic[TOPIC_IMAGE]) == len(by_topic[TOPIC_DEPTH]) == 60


def test_a_live_sources_sink_drops_and_counts_when_full() -> None:
    stalled = threading.Event()

    class StalledFile:
        """A file whose writes hang until released, as a stalled disk would."""

        def __init__(self) -> None:
            self.data = bytearray()
            self.hang = False

        def write(self, data: bytes) -> int:
            if self.hang:
                stalled.wait(timeout=30.0)
            self.data += data
            return len(data)

        def tell(self) -> int:
            return len(self.data)

        def flush(self) -> None:
            pass

    logs: list[str] = []
    output = StalledFile()
    sink = McapSink(output, log=logs.append, queue_size=2, drop_when_full=True)
    output.hang = True  # the header is written; every chunk now hangs
    # One frame per chunk span, so every frame makes the writer write (and hang).
    frames = [frame.with_(timestamp_ns=frame.index * 2_000_000_000) for frame in make_frames(10)]
    for frame in frames:
        sink.write(frame)
    stalled.set()
    sink.close()
    stats = sink.stats()
    assert stats.dropped_overflow >= 10 - 2 - 2  # at most one being written, two queued, one draining
    assert stats.written + stats.dropped_overflow == 10
    assert any("dropping frames" in line for line in logs)


@pytest.mark.skipif(not hasattr(os, "setpriority"), reason="threads cannot be reniced here")
def test_the_writer_thread_runs_nicer_than_the_pipeline() -> None:
    seen: list[int] = []

    def record_priority(frame: Frame, arrival_ns: int) -> None:
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    writer = BackgroundWriter("test", record_priority, finish=lambda: None, log=lambda line: None)
    writer.submit(make_frames(1)[0])
    writer.close()
    caller = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert seen == [min(19, caller + WRITER_NICENESS)]
