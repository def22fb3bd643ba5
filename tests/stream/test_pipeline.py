"""The pipeline loop: pacing, the drop policy, statistics, shutdown on signals and on errors."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from sfs.errors import SFSConfigError
from stream import pipeline
from stream.config import AppConfig, PipelineConfig, SinkConfig
from stream.errors import SinkError, SourceError
from stream.frame import Frame
from stream.pipeline import EXIT_SINK_FAILED, RunResult, SinkFailure, run_pipeline
from stream.sinks.writer import BackgroundWriter, WriterStats


def config(**pipeline) -> AppConfig:
    return AppConfig(pipeline=PipelineConfig(**pipeline))


class ListSource:
    """A file-like source of ``n`` tiny frames at ``fps``; can fail at a given read."""

    live = False

    def __init__(self, n: int, *, fps: float = 100.0, fail_at: int | None = None) -> None:
        self.uri, self.fps = "list", fps
        self._n, self._fail_at, self._next = n, fail_at, 0
        self.closed = False
        self.reads = 0

    def read(self) -> Frame | None:
        self.reads += 1
        k = self._next
        if k == self._fail_at:
            raise SourceError(f"read {k} failed")
        if k >= self._n:
            return None
        self._next += 1
        return Frame(index=k, timestamp_ns=round(k * 1e9 / self.fps), image=np.full((8, 8), k % 256, np.uint8),
                     source=self.uri)

    def close(self) -> None:
        self.closed = True


class SteppedLiveSource:
    """A live camera that delivers a frame only when allowed, so drops happen deterministically."""

    live = True

    def __init__(self) -> None:
        self.uri, self.fps = "fake-camera", 30.0
        self._allowed = threading.Semaphore(1)
        self._reads_started = 0
        self._started = threading.Condition()
        self._closed = threading.Event()
        self.closed = False

    def allow(self, frames: int) -> None:
        """Let ``frames`` more frames through and wait until each was handed to the pipeline."""
        with self._started:
            # The reader is blocked in read number `started`; it loops read -> hand over -> read, so
            # once read number started + frames begins, the frames allowed here were all handed over.
            target = self._reads_started + frames
        self._allowed.release(frames)
        with self._started:
            assert self._started.wait_for(lambda: self._reads_started >= target, timeout=5.0)

    def read(self) -> Frame | None:
        with self._started:
            k = self._reads_started
            self._reads_started += 1
            self._started.notify_all()
        while not self._allowed.acquire(timeout=0.05):
            if self._closed.is_set():
                return None
        return Frame(index=k, timestamp_ns=k * 33_000_000, image=np.zeros((8, 8), np.uint8), source=self.uri,
                     capture_ns=time.monotonic_ns())

    def close(self) -> None:
        self.closed = True
        self._closed.set()


class Stage:
    """Records what it saw; sleeps ``delay_s``; runs ``action(frame)`` if given."""

    def __init__(self, name: str = "work", *, delay_s: float = 0.0, action=None) -> None:
        self.name, self._delay_s, self._action = name, delay_s, action
        self.seen: list[int] = []
        self.closed = False

    def process(self, frame: Frame) -> Frame:
        self.seen.append(frame.index)
        if self._delay_s:
            time.sleep(self._delay_s)
        if self._action is not None:
            self._action(frame)
        return frame

    def close(self) -> None:
        self.closed = True


class Sink:
    name = "record"

    def __init__(self) -> None:
        self.frames: list[Frame] = []
        self.closed = False

    def write(self, frame: Frame) -> None:
        self.frames.append(frame)

    def close(self) -> None:
        self.closed = True


class DiskFullSink:
    """A sink on a real writer thread whose output fails with ENOSPC from frame ``fail_at`` on."""

    name = "disk"

    def __init__(self, fail_at: int) -> None:
        self._fail_at = fail_at
        self.logs: list[str] = []
        self._writer = BackgroundWriter("disk", self._handle, finish=lambda: None, log=self.logs.append)

    def _handle(self, frame: Frame, arrival_ns: int) -> None:
        if frame.index >= self._fail_at:
            raise OSError(28, "No space left on device")

    def write(self, frame: Frame) -> None:
        self._writer.submit(frame)

    def close(self) -> None:
        self._writer.close()

    def stats(self) -> WriterStats:
        return self._writer.stats()


def test_a_lost_output_gives_exit_1_naming_the_sink_and_its_lost_frames_while_the_other_sink_completes() -> None:
    broken, whole = DiskFullSink(fail_at=4), Sink()
    result = run_pipeline(config(pace="asap"), source=ListSource(10), stages=[], sinks=[broken, whole])
    assert result.stop_reason == "end" and result.exit_code == EXIT_SINK_FAILED == 1
    (failure,) = result.sink_failures
    assert (failure.sink, failure.written, failure.given, failure.lost) == ("disk", 4, 10, 6)
    assert failure.reason.startswith("write failed at frame 4:") and "No space left on device" in failure.reason
    assert [f.index for f in whole.frames] == list(range(10))
    # The report counts the same (the recording sink keeps no counts, so it has no entry).
    assert result.stats["sinks"] == {"disk": {"given": 10, "written": 4, "dropped": 0, "errors": 6,
                                              "failure": failure.reason}}


def test_a_signal_keeps_its_exit_status_when_an_output_was_lost() -> None:
    failure = SinkFailure(sink="mcap", reason="write failed at frame 3: disk full", written=3, given=9)
    assert RunResult(stats={}, stop_reason="SIGINT", sink_failures=(failure,)).exit_code == 130
    assert RunResult(stats={}, stop_reason="max_frames", sink_failures=(failure,)).exit_code == EXIT_SINK_FAILED


def test_asap_file_never_drops_even_behind_a_slow_stage() -> None:
    sink = Sink()
    result = run_pipeline(config(pace="asap", queue_size=2), source=ListSource(20), stages=[Stage(delay_s=0.005)],
                          sinks=[sink])
    assert result.stop_reason == "end" and result.exit_code == 0
    assert [f.index for f in sink.frames] == list(range(20))
    assert result.stats["frames"] == 20 and result.stats["dropped"] == 0


@pytest.mark.parametrize("no_drop", [False, True], ids=["live-style", "no-drop"])
def test_realtime_file_plays_at_its_own_rate(make_clip, no_drop: bool) -> None:
    path = make_clip(frames=10, fps=20.0)  # 9 frame periods: 0.45 s from first to last frame
    sink = Sink()
    started = time.monotonic()
    result = run_pipeline(config(pace="realtime", no_drop=no_drop), source=str(path), stages=[], sinks=[sink])
    elapsed = time.monotonic() - started
    # Live-style, a machine too loaded to take a frame within its period drops it (and counts it).
    assert result.stats["frames"] + result.stats["dropped"] == 10
    assert result.stats["dropped"] == 0 or not no_drop
    assert elapsed >= 0.8 * 0.45
    # Each frame was released no earlier than its media time after the first.
    release = [f.capture_ns for f in sink.frames]
    media = [f.timestamp_ns for f in sink.frames]
    assert all(r - release[0] >= m - media[0] for r, m in zip(release, media, strict=True))


def test_live_source_behind_a_slow_stage_keeps_only_the_newest_frame() -> None:
    source = SteppedLiveSource()
    # While frame k is processed the camera delivers three more: the loop must take the last of them.
    stage = Stage(action=lambda frame: source.allow(3))
    sink = Sink()
    result = run_pipeline(config(max_frames=4, queue_size=4), source=source, stages=[stage], sinks=[sink])
    assert stage.seen == [0, 3, 6, 9]
    assert result.stats["dropped"] == 4 * 2 and result.stop_reason == "max_frames"
    assert source.closed and sink.closed


def test_stats_report_is_complete_and_consistent() -> None:
    stages = [Stage("slow", delay_s=0.01), Stage("fast")]
    result = run_pipeline(config(pace="asap"), source=ListSource(15), stages=stages, sinks=[Sink()])
    stats = result.stats
    assert set(stats) == {"frames", "dropped", "restamped", "fps", "latency_ms", "stages_ms", "sinks"}
    assert set(stats["latency_ms"]) == {"p50", "p95", "p99", "max"}
    assert set(stats["stages_ms"]) == {"slow", "fast"}
    assert stats["frames"] == 15 and stats["dropped"] == 0
    latency = stats["latency_ms"]
    assert latency["p50"] <= latency["p95"] <= latency["p99"] <= latency["max"]
    slow = stats["stages_ms"]["slow"]
    assert 10.0 <= slow["p50"] <= slow["p95"] <= slow["max"]  # sleep(0.01) lasts at least 10 ms
    # Each frame's latency contains its stage times, so every order statistic does too.
    assert latency["p50"] >= slow["p50"] and latency["max"] >= slow["max"]
    # Every frame took at least 10 ms of processing wall time.
    assert 0.0 < stats["fps"] <= 100.0


def test_max_frames_stops_early_and_closes_everything() -> None:
    source, stage, sink = ListSource(50), Stage(), Sink()
    result = run_pipeline(config(pace="asap", max_frames=7), source=source, stages=[stage], sinks=[sink])
    assert result.stop_reason == "max_frames" and len(sink.frames) == 7
    assert source.closed and stage.closed and sink.closed


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129),
                                             (signal.SIGUSR1, 138), (signal.SIGXCPU, 152)])
def test_a_signal_finishes_the_frame_in_flight_then_stops(signum: int, code: int) -> None:
    def send_at_third(frame: Frame) -> None:
        if frame.index == 2:
            os.kill(os.getpid(), signum)

    source, stage, sink = ListSource(100), Stage(action=send_at_third), Sink()
    previous = signal.getsignal(signum)
    result = run_pipeline(config(pace="asap"), source=source, stages=[stage], sinks=[sink])
    assert result.stop_reason == signal.Signals(signum).name and result.exit_code == code
    assert [f.index for f in sink.frames] == [0, 1, 2]  # the frame in flight reached the sinks
    assert source.closed and stage.closed and sink.closed
    assert signal.getsignal(signum) is previous  # handlers restored


def test_a_handler_the_embedding_program_installed_is_left_alone() -> None:
    # SIGUSR1 is only taken over while its disposition is the default (fatal) one: a program
    # that handles it itself keeps its handler during the run, and the run goes on.
    seen: list[int] = []

    def own(signum: int, _frame: object) -> None:
        seen.append(signum)

    def send_at_third(frame: Frame) -> None:
        if frame.index == 2:
            os.kill(os.getpid(), signal.SIGUSR1)

    previous = signal.signal(signal.SIGUSR1, own)
    try:
        sink = Sink()
        result = run_pipeline(config(pace="asap", max_frames=5), source=ListSource(100),
                              stages=[Stage(action=send_at_third)], sinks=[sink])
        assert signal.getsignal(signal.SIGUSR1) is own
    finally:
        signal.signal(signal.SIGUSR1, previous)
    assert seen == [signal.SIGUSR1]
    assert result.stop_reason == "max_frames" and len(sink.frames) == 5


def test_a_second_sigint_interrupts_at_once_and_still_closes_the_sinks() -> None:
    def send_twice(frame: Frame) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)

    source, sink = ListSource(100), Sink()
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(config(pace="asap"), source=source, stages=[Stage(action=send_twice)], sinks=[sink])
    assert sink.closed and source.closed


def test_a_failing_stage_propagates_after_closing_everything() -> None:
    def fail(frame: Frame) -> None:
        if frame.index == 3:
            raise SinkError("disk full")

    source, sink = ListSource(10), Sink()
    with pytest.raises(SinkError, match="disk full"):
        run_pipeline(config(pace="asap"), source=source, stages=[Stage(action=fail)], sinks=[sink])
    assert len(sink.frames) == 3 and sink.closed and source.closed


def test_a_source_error_mid_stream_reaches_the_caller() -> None:
    source, sink = ListSource(10, fail_at=4), Sink()
    with pytest.raises(SourceError, match="read 4 failed"):
        run_pipeline(config(pace="asap"), source=source, stages=[], sinks=[sink])
    assert [f.index for f in sink.frames] == [0, 1, 2, 3] and sink.closed and source.closed


def test_a_bad_sink_path_fails_before_the_first_frame(tmp_path) -> None:
    source, stage = ListSource(10), Stage()
    bad = AppConfig(sinks=SinkConfig(mcap=str(tmp_path / "missing" / "run.mcap"), headless=True))
    with pytest.raises(SinkError, match="does not exist"):
        run_pipeline(bad, source=source, stages=[stage])
    assert stage.seen == [] and source.closed and stage.closed


def test_a_bad_stage_setting_fails_before_the_source_is_read(monkeypatch) -> None:
    def reject(config: AppConfig, **_: object) -> list:
        raise SFSConfigError("model 'magic' is not available")

    monkeypatch.setattr(pipeline, "default_stages", reject)
    source = ListSource(10)
    with pytest.raises(SFSConfigError, match="magic"):
        run_pipeline(AppConfig(), source=source, sinks=[])
    assert source.reads == 0 and source.closed  # never read, still closed


def test_default_stages_share_one_camera_model():
    """Navigation ranks the lumen by ray distance, so it must use the SFS stage's intrinsics."""
    from stream.config import load_config
    from stream.pipeline import default_stages

    config = load_config(overrides={"sfs": {"camera": {"hfov_deg": 120.0}}})
    _, nav_stage = default_stages(config)
    assert nav_stage._navigator.camera == config.sfs.camera


# Live-style realtime playback of files: a 100 fps file behind a stage that takes 3 frame periods.
SLOW_STAGE_S = 0.03
FILE_FRAMES = 60


def test_realtime_file_behind_a_slow_stage_drops_like_a_camera_with_latency_bounded_by_frames() -> None:
    stage, sink = Stage(delay_s=SLOW_STAGE_S), Sink()
    result = run_pipeline(config(pace="realtime"), source=ListSource(FILE_FRAMES, fps=100.0), stages=[stage],
                          sinks=[sink])
    stats = result.stats
    assert result.stop_reason == "end"
    # Every frame was either processed or counted as dropped; the newest won, the last one included.
    assert stats["frames"] + stats["dropped"] == FILE_FRAMES and stats["dropped"] >= FILE_FRAMES // 3
    assert stage.seen == sorted(stage.seen) and stage.seen[-1] == FILE_FRAMES - 1
    # Latency: about a frame waiting for the one in flight, then its own processing (2 stage times),
    # whatever the position in the file; keeping every frame, the last one would wait ~1.2 s (40 stage
    # times). The bound leaves room for a loaded machine's scheduling delays.
    assert stats["latency_ms"]["max"] < 8 * SLOW_STAGE_S * 1000
    # The sinks got exactly the frames that were processed, each released at its media time or later.
    assert [f.index for f in sink.frames] == stage.seen
    release = [f.capture_ns for f in sink.frames]
    media = [f.timestamp_ns for f in sink.frames]
    assert all(r - release[0] >= m - media[0] for r, m in zip(release, media, strict=True))


@pytest.mark.parametrize("read_after_command", [True, False])
def test_a_realtime_file_decodes_the_next_frame_after_the_current_ones_command(read_after_command: bool) -> None:
    # A 10 fps file (100 ms apart) behind a 10 ms stage: with read_after_command the capture thread reads
    # frame k + 1 only after the loop has handed frame k to the sinks (95 ms after frame k was due at the
    # latest), so no read falls inside a stage; reading ahead at once, the next read is under way during it.
    source = ListSource(8, fps=10.0)
    reads: list[tuple[int, int, int]] = []

    class Recording(Stage):
        def process(self, frame: Frame) -> Frame:
            before = source.reads
            time.sleep(0.01)
            reads.append((frame.index, before, source.reads))
            return frame

    sink = Sink()
    result = run_pipeline(config(pace="realtime", read_after_command=read_after_command), source=source,
                          stages=[Recording()], sinks=[sink])
    assert result.stop_reason == "end" and [f.index for f in sink.frames] == list(range(8))
    later = reads[1:]  # frame 0 has no interval to the next one yet: frame 1 is read at once
    if read_after_command:
        assert all(before == after == index + 1 for index, before, after in later)
    else:
        assert any(after > index + 1 for index, _, after in later)


def test_no_drop_keeps_every_frame_of_a_realtime_file_behind_a_slow_stage() -> None:
    stage = Stage(delay_s=SLOW_STAGE_S)
    started = time.monotonic()
    result = run_pipeline(config(pace="realtime", no_drop=True), source=ListSource(FILE_FRAMES, fps=100.0),
                          stages=[stage], sinks=[Sink()])
    assert stage.seen == list(range(FILE_FRAMES)) and result.stats["dropped"] == 0
    assert time.monotonic() - started >= FILE_FRAMES * SLOW_STAGE_S  # it fell behind the media instead



@pytest.mark.parametrize("user_set", [False, True])
def test_opencv_runs_on_one_thread_during_a_run_unless_the_user_chose(monkeypatch, user_set: bool) -> None:
    import cv2

    if user_set:
        monkeypatch.setenv("OPENCV_FOR_THREADS_NUM", "2")
    else:
        monkeypatch.delenv("OPENCV_FOR_THREADS_NUM", raising=False)
    cv2.setNumThreads(2)
    seen: list[int] = []
    try:
        run_pipeline(config(pace="asap"), source=ListSource(3), sinks=[Sink()],
                     stages=[Stage(action=lambda frame: seen.append(cv2.getNumThreads()))])
        assert seen == [2 if user_set else 1] * 3
        assert cv2.getNumThreads() == 2  # restored after the run
    finally:
        cv2.setNumThreads(-1)


class StampedSource:
    """Rendered elbow frames at the given timestamps (ns), which need not increase."""

    live = False

    def __init__(self, stamps: list[int]) -> None:
        from sfs.render import ElbowScene, EndoscopeCamera, elbow_path, render_elbow
        scene, camera = ElbowScene(), EndoscopeCamera(width=96, height=72)
        poses = elbow_path(scene, len(stamps), start_mm=20.0, end_mm=30.0)
        self.images = [render_elbow(scene, camera, pose, seed=k).image for k, pose in enumerate(poses)]
        self.uri, self.fps, self._stamps, self._next = "stamped", 30.0, stamps, 0

    def read(self) -> Frame | None:
        k = self._next
        if k >= len(self._stamps):
            return None
        self._next += 1
        return Frame(index=k, timestamp_ns=self._stamps[k], image=self.images[k], source=self.uri)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("worker", ["never", "asap"])
def test_timestamps_that_do_not_increase_are_restamped_and_the_run_goes_on(worker: str) -> None:
    # Two frames at one log time, then one from the past: before, the steering filter raised
    # NavTimestampError at the first repeat and the run ended there (a robot lost its command).
    stamps = [0, 33_000_000, 33_000_000, 66_000_000, 20_000_000, 99_000_000]
    warnings: list[str] = []

    from tests.reliability.helpers import RecordingSink

    sink = RecordingSink()
    result = run_pipeline(config(pace="asap", sfs_worker=worker), source=StampedSource(stamps), sinks=[sink],
                          log=warnings.append)
    assert result.stop_reason == "end"
    assert result.stats["frames"] == 6 and result.stats["restamped"] == 2
    got = [f.timestamp_ns for f in sink.frames]
    assert got == [0, 33_000_000, 33_000_001, 66_000_000, 66_000_001, 99_000_000]
    assert all(f.nav is not None and f.depth is not None for f in sink.frames)
    # The images are the source's, in its order: nothing dropped or reordered.
    assert [f.index for f in sink.frames] == list(range(6))
    restamp_notes = [w for w in warnings if "is not after the previous frame's" in w]
    assert len(restamp_notes) == 1 and "frame 2's timestamp 33000000 ns" in restamp_notes[0]


def test_increasing_timestamps_are_left_alone() -> None:
    stamps = [0, 1, 2, 40_000_000, 10**18]
    result = run_pipeline(config(pace="asap", sfs_worker="never"), source=StampedSource(stamps), stages=[],
                          sinks=[], log=lambda _m: None)
    assert result.stats["restamped"] == 0 and result.stats["frames"] == 5
