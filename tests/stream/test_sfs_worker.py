"""The SFS stage in a worker process: the same depth as in this process, frames in order, errors and stops."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sfs.camera import CameraConfig
from sfs.config import SFSConfig
from sfs.flatfield import FlatField
from stream.config import AppConfig, PipelineConfig
from stream.errors import ConfigError, SourceError
from stream.frame import Frame
from stream.pipeline import Pipeline, default_stages
from stream.processes import child_environment
from stream.sfs_stage import SFSStage
from stream.sfs_worker import SLOT_BYTES, SFSWorkerStage, can_fork
from tests.conftest import endoscope_frame

ARRAYS = ("depth", "brightness", "field_mask", "valid_mask", "highlight_mask", "work_depth", "work_brightness",
          "work_field_mask", "work_valid_mask", "work_highlight_mask", "work_clipped_mask")


def frame(k: int, size: tuple[int, int] = (160, 120)) -> Frame:
    return Frame(index=k, timestamp_ns=k * 33_000_000, image=endoscope_frame(k, size), source="test")


def assert_same_depth(a, b) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), name
    for name in ("profile_y", "lower_y", "upper_y", "profile_x", "lower_x", "upper_x"):
        assert np.array_equal(getattr(a.side_view, name), getattr(b.side_view, name), equal_nan=True), name
    assert np.array_equal(a.top_view.levels, b.top_view.levels)
    assert (a.work_recorded_brightness is None) == (b.work_recorded_brightness is None)
    if a.work_recorded_brightness is not None:
        assert np.array_equal(a.work_recorded_brightness, b.work_recorded_brightness)
    assert (a.model, a.n_levels, a.input_shape, a.work_shape, a.intrinsics, a.work_intrinsics) == (
        b.model, b.n_levels, b.input_shape, b.work_shape, b.intrinsics, b.work_intrinsics)


@pytest.mark.parametrize("ready_after", [0, 1, 4], ids=["child-from-the-first", "hand-over-after-1",
                                                        "hand-over-after-4"])
@pytest.mark.parametrize("config", [SFSConfig(), SFSConfig(work_size="full"), SFSConfig(model="paper"),
                                    SFSConfig(camera=CameraConfig(flat_field=FlatField((-2.0, -0.3), 50.0)))],
                         ids=["default", "full-size", "paper", "flat-field"])
def test_bit_for_bit_the_in_process_stage_frame_after_frame_overlapped_and_across_a_size_change(
        config, ready_after) -> None:
    # The estimator keeps its field stop between frames: the child must end up with every frame, in
    # order, also those estimated in this process while it started (the hand-over replays them).
    frames = [frame(k) for k in range(6)] + [frame(6, (80, 60)), frame(7, (80, 60)), frame(8)]
    local = SFSStage(config)
    worker = SFSWorkerStage(config)
    try:
        expected = [local.process(f) for f in frames]
        got = []
        for k, f in enumerate(frames):
            if k == ready_after:
                assert worker.ready(timeout=60.0)
            worker.submit(f)  # two in flight, as the pipeline keeps them
            if k:
                got.append(worker.collect())
        got.append(worker.collect())
        assert worker._local is None  # the last frames were the child's
    finally:
        worker.close()
    assert [f.index for f, _ in got] == [f.index for f in frames]
    for (out, duration_ns), want in zip(got, expected, strict=True):
        assert out.image is want.image or np.array_equal(out.image, want.image)
        assert duration_ns > 0
        assert_same_depth(out.depth, want.depth)


def test_an_image_larger_than_a_slot_goes_inline_with_the_same_depth() -> None:
    width = int(np.sqrt(SLOT_BYTES / 3 * 4 / 3)) + 8  # 4:3, more bytes than a slot
    big = Frame(index=0, timestamp_ns=0, image=endoscope_frame(0, (width, width * 3 // 4)), source="test")
    assert big.image.nbytes > SLOT_BYTES
    worker = SFSWorkerStage(SFSConfig())
    try:
        assert_same_depth(worker.process(big).depth, SFSStage(SFSConfig()).process(big).depth)
    finally:
        worker.close()


def test_a_bad_image_raises_the_in_process_stage_error_and_the_worker_goes_on() -> None:
    bad = Frame(index=3, timestamp_ns=0, image=np.zeros((4, 4), np.uint8), source="cam")
    with pytest.raises(SourceError) as local:
        SFSStage(SFSConfig()).process(bad)
    worker = SFSWorkerStage(SFSConfig())
    try:
        with pytest.raises(SourceError) as remote:
            worker.process(bad)
        assert str(remote.value) == str(local.value)
        assert worker.process(frame(0)).depth.depth.shape == (120, 160)
    finally:
        worker.close()


@pytest.mark.parametrize("in_flight", [1, 2])
def test_a_worker_that_dies_mid_run_hands_the_frames_to_this_process_without_losing_one(in_flight) -> None:
    # Killed (by the OOM killer, say) after frame 0; then 1 or 2 frames handed to it at once (in
    # flight), then one at a time: every frame comes back, in order, with depth, and from frame 1
    # on it is a fresh in-process estimator's on those frames (its field stop fitted again), bit
    # for bit.  Said once.
    lines: list[str] = []
    worker = SFSWorkerStage(SFSConfig(), log=lines.append)
    frames = [frame(k) for k in range(6)]
    try:
        assert worker.ready(timeout=60.0)
        got = [worker.process(frames[0])]
        os.kill(worker._child.pid, signal.SIGKILL)
        worker._child.wait(10)
        for f in frames[1:1 + in_flight]:
            worker.submit(f)
        got += [worker.collect()[0] for _ in range(in_flight)]
        got += [worker.process(f) for f in frames[1 + in_flight:]]
        assert not worker.ready(timeout=0.0)
    finally:
        worker.close()
    assert [f.index for f in got] == [f.index for f in frames]
    assert len(lines) == 1 and "SFS worker process ended" in lines[0] and "the run goes on" in lines[0]
    fresh = SFSStage(SFSConfig())
    for f, want in zip(got[1:], [fresh.process(f) for f in frames[1:]], strict=True):
        assert_same_depth(f.depth, want.depth)


def test_a_pipeline_whose_worker_is_killed_yields_every_frame_with_a_command() -> None:
    config = AppConfig(pipeline=PipelineConfig(pace="asap", sfs_worker="always"))
    lines: list[str] = []
    with Pipeline(config, source=Frames(12), sinks=[], log=lines.append) as running:
        out = []
        for step in running:
            out.append(step.frame)
            if len(out) == 4:
                worker = running._stages[0]
                assert isinstance(worker, SFSWorkerStage)
                os.kill(worker._child.pid, signal.SIGKILL)
                worker._child.wait(10)
    assert [f.index for f in out] == list(range(12))
    assert all(f.depth is not None and f.nav is not None for f in out)
    assert running.result.stop_reason == "end"
    assert sum("SFS worker process ended" in line for line in lines) == 1


#: Run in a fresh process of one thread (OpenBLAS at one, as the command sets it), where the worker is forked.
_FORKED_RUN = r"""
import os

from sfs.camera import CameraConfig
from sfs.config import SFSConfig
from sfs.flatfield import FlatField
from stream.sfs_stage import SFSStage
from stream.sfs_worker import SFSWorkerStage, can_fork
from tests.stream.test_sfs_worker import assert_same_depth, frame

print("before")  # still in this process's buffer at the fork: stdout is a pipe
assert can_fork()
worker = SFSWorkerStage(SFSConfig())
later = SFSWorkerStage(SFSConfig())  # forked while the first worker's pipes are open here
assert worker.ready(timeout=60.0) and later.ready(timeout=60.0)
print(open(f"/proc/{worker._child.pid}/comm").read().strip())
folder = f"/proc/{later._child.pid}/fd"
descriptors = {int(fd): os.readlink(f"{folder}/{fd}") for fd in os.listdir(folder)}
print(descriptors[0], descriptors[1], len(descriptors))  # its two pipes, the shared memory, stderr
local = SFSStage(SFSConfig())
frames = [frame(k) for k in range(4)] + [frame(4, (80, 60))]
for k, f in enumerate(frames):
    worker.submit(f)  # two in flight, as the pipeline keeps them
    if k:
        got, _ = worker.collect()
        assert_same_depth(got.depth, local.process(frames[k - 1]).depth)
assert_same_depth(worker.collect()[0].depth, local.process(frames[-1]).depth)
worker.close()  # its child sees the end of its input only if the later child holds no copy of that pipe
print(worker._child.returncode)
later.close()
print(later._child.returncode)
print("after")
"""


def test_from_a_process_of_one_thread_the_worker_is_forked_gives_the_same_depth_and_holds_nothing_of_it() -> None:
    # Forked, the child has numpy, OpenCV and sfs imported already.  It must give the in-process depth,
    # leave without flushing this process's buffered output a second time, and hold no descriptor of
    # this process's but its own: the first child ends at the end of its input (status 0), not killed
    # after close()'s wait (-9) because the second child kept the first one's pipe open.
    root = Path(__file__).resolve().parents[2]
    env = child_environment() | {"OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", _FORKED_RUN], cwd=root, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n") == ["before", "oralstream-sfs", "/dev/null /dev/null 6", "0", "0", "after",
                                      ""]


def test_beside_another_thread_the_worker_is_a_fresh_interpreter_with_the_same_depth() -> None:
    # A fork would copy a lock another thread may hold: the child is spawned as before.
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert not can_fork()
        worker = SFSWorkerStage(SFSConfig())
    finally:
        release.set()
        other.join()
    local = SFSStage(SFSConfig())
    try:
        assert worker.ready(timeout=60.0)
        with open(f"/proc/{worker._child.pid}/cmdline", "rb") as command:
            assert b"stream.sfs_worker" in command.read()
        for f in [frame(k) for k in range(3)]:
            assert_same_depth(worker.process(f).depth, local.process(f).depth)
    finally:
        worker.close()
    assert worker._child.returncode == 0


def test_close_ends_the_child_and_is_idempotent() -> None:
    worker = SFSWorkerStage(SFSConfig())
    worker.submit(frame(0))  # left in flight
    worker.close()
    worker.close()
    assert worker._child.returncode is not None


@pytest.mark.parametrize(("pace", "mode", "worker"), [
    ("asap", None, True), ("realtime", None, False), ("asap", "asap", True), ("realtime", "asap", False),
    ("realtime", "always", True),
    ("asap", "never", False)])
def test_default_stages_use_the_worker_only_where_told(pace, mode, worker) -> None:
    options = {} if mode is None else {"sfs_worker": mode}
    stages = default_stages(AppConfig(pipeline=PipelineConfig(pace=pace, **options)))
    try:
        assert isinstance(stages[0], SFSWorkerStage if worker else SFSStage)
    finally:
        for stage in stages:
            stage.close()


def test_a_mode_that_does_not_exist_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="sfs_worker"):
        PipelineConfig(sfs_worker="sometimes")


class Frames:
    live, fps, uri = False, 30.0, "frames"

    def __init__(self, n: int) -> None:
        self._frames = [frame(k) for k in range(n)]
        self.reads = 0

    def read(self) -> Frame | None:
        self.reads += 1
        return self._frames.pop(0) if self._frames else None

    def close(self) -> None:
        pass


def run(n: int, **pipeline) -> list[Frame]:
    config = AppConfig(pipeline=PipelineConfig(**{"pace": "asap", "sfs_worker": "asap", **pipeline}))
    with Pipeline(config, source=Frames(n), sinks=[]) as running:
        return [step.frame for step in running]


@pytest.mark.parametrize("max_frames", [None, 1, 4])
def test_pipeline_with_the_worker_yields_every_frame_in_order_with_the_same_depth_and_commands(max_frames) -> None:
    overlapped = run(7, max_frames=max_frames)
    serial = run(7, max_frames=max_frames, sfs_worker="never")
    assert [f.index for f in overlapped] == [f.index for f in serial] == list(range(max_frames or 7))
    for a, b in zip(overlapped, serial, strict=True):
        assert_same_depth(a.depth, b.depth)
        assert a.nav == b.nav
        assert set(a.timings_ns) == {"sfs", "nav"}


def test_a_stop_finishes_the_frames_in_flight_and_yields_each() -> None:
    config = AppConfig(pipeline=PipelineConfig(pace="asap", sfs_worker="asap"))
    source = Frames(20)
    with Pipeline(config, source=source, sinks=[]) as running:
        seen = []
        for step in running:
            seen.append(step.frame.index)
            if len(seen) == 3:
                running.stop()
    # The frame taken ahead of the stop is finished too; nothing is taken after it.
    assert seen in ([0, 1, 2], [0, 1, 2, 3])
    assert running.result.stop_reason == "stopped" and running.stats.frames == len(seen)


class Overlapped:
    """An OverlappedStage that computes nothing and records how many frames were in flight."""

    name, depth = "fake", 2

    def __init__(self) -> None:
        self.queue: list[Frame] = []
        self.most_in_flight = 0

    def submit(self, frame: Frame) -> None:
        self.queue.append(frame)
        self.most_in_flight = max(self.most_in_flight, len(self.queue))

    def collect(self) -> tuple[Frame, int]:
        time.sleep(0.005)  # the reader has frames waiting by now
        return self.queue.pop(0), 1

    def process(self, frame: Frame) -> Frame:
        self.submit(frame)
        return self.collect()[0]

    def close(self) -> None:
        pass


@pytest.mark.parametrize(("pace", "no_drop", "most"), [("asap", False, 2), ("realtime", True, 1)])
def test_the_loop_takes_the_next_frame_ahead_only_when_it_need_not_wait_for_it(pace, no_drop, most) -> None:
    stage = Overlapped()
    config = AppConfig(pipeline=PipelineConfig(pace=pace, no_drop=no_drop))
    source = Frames(12)
    source.fps = 500.0
    with Pipeline(config, source=source, stages=[stage], sinks=[]) as running:
        indices = [step.frame.index for step in running]
    assert indices == list(range(12))
    assert stage.most_in_flight == most


def _narrowed(image: np.ndarray, scale: float) -> np.ndarray:
    """``image`` through a circular stop ``scale`` times the inscribed one (another scope's field stop)."""
    height, width = image.shape[:2]
    y, x = np.mgrid[:height, :width]
    radius = scale * (min(height, width) - 1) / 2.0
    inside = (x - (width - 1) / 2.0) ** 2 + (y - (height - 1) / 2.0) ** 2 <= radius**2
    return np.where(inside[..., None], image, 0).astype(np.uint8)


@pytest.mark.parametrize("change", ["stop", "size", "none"])
def test_the_hand_over_replays_only_the_frame_whose_field_stop_is_kept_and_the_depth_stays_bit_for_bit(
        change) -> None:
    # Frames estimated here while the child starts: a change of field stop or of size among them re-fits the
    # stop.  The child is given the one image the kept stop was fitted to, not every frame, and from then on
    # its depths are the in-process stage's, bit for bit (its estimator keeps the same stop).
    frames = [frame(k) for k in range(8)]
    if change == "stop":
        frames[2:] = [f.with_(image=_narrowed(f.image, 0.8)) for f in frames[2:]]
    elif change == "size":
        frames[2:] = [frame(k, (80, 60)) for k in range(2, 8)]
    local = SFSStage(SFSConfig())
    expected = [local.process(f) for f in frames]
    worker = SFSWorkerStage(SFSConfig())
    replays: list[str] = []
    send = worker._send
    worker._send = lambda kind, fields: (replays.append(kind) if kind == "replay" else None, send(kind, fields))
    try:
        got = [worker.process(f) for f in frames[:4]]  # not asked to be ready: estimated here
        assert worker.ready(timeout=60.0)
        got += [worker.process(f) for f in frames[4:]]
        assert worker._local is None
    finally:
        worker.close()
    assert replays.count("replay") <= 1
    for out, want in zip(got, expected, strict=True):
        assert_same_depth(out.depth, want.depth)
