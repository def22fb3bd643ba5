"""The Rerun sink: where data goes, and what an .rrd written by it holds."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import rerun_cli
from rerun.chunk import RrdReader

from stream.config import AppConfig, SinkConfig
from stream.errors import ConfigError, SinkError
from stream.figure import write_depth_figure
from stream.palette import NO_ESTIMATE_RGB
from stream.sinks import RerunTargets, choose_targets, is_loopback, open_sinks, web_viewer_url
from stream.sinks.rerun_child import (
    LOWER_CLASS,
    PROFILE_CLASS,
    SLOPE_CLASS,
    UPPER_CLASS,
    _slope_line,
)
from stream.sinks.rerun_sink import (
    DEPTH_METER,
    DEPTH_NEAR,
    DISPLAY_WIDTH,
    RerunSink,
    _pixel_centres,
    depth_u16,
    display_size,
    read_message,
    rrd_segment_path,
    write_message,
)
from stream.sinks.rerun_start import CHILD_NICE
from tests.stream.test_mcap_sink import make_frames, write_all

NOW = datetime(2026, 12, 13, 9, 5, 7)
NO_DISPLAY: dict[str, str] = {}
RERUN = Path(rerun_cli.__file__).parent / "rerun"
REPO_ROOT = Path(__file__).resolve().parents[2]


def frames_logged(path: Path) -> dict[str, set[int]]:
    """``{entity path: frame indices}`` of the temporal data in an .rrd file."""
    logged: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        if not chunk.is_static and "frame" in chunk.timeline_names:
            logged[chunk.entity_path].update(chunk.to_record_batch().column("frame").to_pylist())
    return logged


def static_entities(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream() if chunk.is_static}


def first_row(path: Path, entity: str, column: str, *, static: bool = False) -> Any:
    """The first value logged to ``column`` (e.g. ``"Pinhole:resolution"``) of ``entity``."""
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and chunk.is_static == static and column in batch.schema.names:
            return batch.column(column).to_pylist()[0][0]
    raise AssertionError(f"{entity} has no {column}")


def unused_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_rrd_holds_every_view_once_per_frame(tmp_path: Path) -> None:
    frames = make_frames(6, nav_every=2)
    path = tmp_path / "run.rrd"
    logs: list[str] = []
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=logs.append)
    write_all(sink, frames)
    sink.close()
    sink.close()

    assert sink.stats().written == len(frames) and sink.stats().errors == 0
    logged = frames_logged(path)
    every = set(range(len(frames)))
    for entity in ("/camera/image", "/camera/depth", "/camera/image/highlight", "/sfs/brightness", "/sfs/top_view",
                   "/side_view/lines", "/metrics/latency_ms", "/metrics/stage_ms"):
        assert logged[entity] == every, entity
    with_nav = {f.index for f in frames if f.nav is not None}
    for entity in ("/nav/steer", "/nav/confidence", "/nav/slope", "/camera/image/steer"):
        assert logged[entity] == with_nav, entity
    # Frame 0's lumen_y is NaN: neither the lumen series (x and y together) nor its marker gets a point.
    assert logged["/nav/lumen"] == with_nav - {0}
    assert logged["/sfs/top_view/lumen"] == with_nav - {0}
    assert logged["/metrics/fps"] == every - {0}
    assert {"/camera/image", "/camera/depth", "/camera/image/highlight", "/sfs/top_view", "/side_view/axes",
            "/side_view/axes/labels"} <= static_entities(path)
    # The side view: profile, min and max on every frame, the slope line on frames with a command.
    classes = side_classes(path)
    assert all({PROFILE_CLASS, LOWER_CLASS, UPPER_CLASS} <= classes[index] for index in every)
    assert {index for index in every if SLOPE_CLASS in classes[index]} == with_nav
    assert len(RrdReader(path).blueprints()) == 1
    assert any(str(path) in line for line in logs)
    # Rerun's own check that the file loads, footer (the index of every chunk) included.
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_navigation_overlays_show_the_region_the_runner_up_and_the_reason(tmp_path: Path) -> None:
    # Frame 0: a valid command with a region and a runner-up; frame 2: gated, no region; 4: no runner-up.
    frames = make_frames(6, nav_every=2)
    square = ((-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1))
    changes = {0: dict(outline=square, runner_up_x=0.5, runner_up_y=-0.5, margin=0.4, reason="ok"),
               2: dict(valid=False, reason="covered"), 4: dict(outline=square[:3], reason="low_confidence")}
    frames = [frame.with_(nav=dataclasses.replace(frame.nav, **changes[frame.index])) if frame.index in changes
              else frame for frame in frames]
    path = tmp_path / "run.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    assert sink.stats().errors == 0
    logged = frames_logged(path)
    assert logged["/camera/image/status"] == {0, 2, 4}  # every frame with a command says why
    assert logged["/camera/image/lumen_region"] == {0, 4}
    assert logged["/camera/image/runner_up"] == {0}
    assert logged["/nav/margin"] == {0}
    labels = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/camera/image/status" and not chunk.is_static:
            batch = chunk.to_record_batch()
            column = next(name for name in batch.schema.names if name.endswith("Points2D:labels"))
            frame_column = next(name for name in batch.schema.names if name == "frame")
            for frame_index, row in zip(batch.column(frame_column).to_pylist(), batch.column(column).to_pylist(),
                                        strict=True):
                labels[frame_index] = row[0]
    assert labels == {0: "ok", 2: "covered", 4: "low_confidence"}
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def side_classes(path: Path) -> dict[int, set[int]]:
    """``{frame: class ids of its side_view/lines strips}``."""
    classes: dict[int, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/side_view/lines" and not chunk.is_static:
            for frame, ids in zip(batch.column("frame").to_pylist(), batch.column("LineStrips2D:class_ids")
                                  .to_pylist(), strict=True):
                classes[frame].update(ids)
    return classes


def test_chunks_are_one_per_entity_per_batch_not_per_frame(tmp_path: Path) -> None:
    """A batch of frames is one chunk per entity: fewer chunks than frames x entities by the batch length."""
    frames = make_frames(40)
    path = tmp_path / "run.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames, wait=False)
    sink.close()
    temporal = [chunk for chunk in RrdReader(path).stream() if not chunk.is_static and chunk.entity_path != "/"
                and "frame" in chunk.timeline_names]
    entities = {chunk.entity_path for chunk in temporal}
    rows = sum(chunk.num_rows for chunk in temporal)
    # 40 frames handed over at once reach the child within FILE_FLUSH_S: one batch, one chunk per entity.
    assert len(temporal) <= 2 * len(entities) and rows >= len(frames) * 8, (len(temporal), len(entities), rows)


def test_the_child_runs_below_the_pipeline_priority_and_its_threads_too(tmp_path: Path) -> None:
    # CHILD_NICE steps lower (capped at 19): the logging child yields the CPU to the steering
    # pipeline; its threads, started after it lowered itself, inherit it.  Its spool thread, which
    # only reads the pipe, keeps the pipeline's priority (stream.sinks.rerun_spool).
    sink = RerunSink(RerunTargets(rrd=str(tmp_path / "nice.rrd")), config=AppConfig(), log=lambda line: None)
    try:
        write_all(sink, make_frames(3), wait=True)
        pid = sink._process.pid
        expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + CHILD_NICE)
        deadline = time.monotonic() + 30.0  # until Rerun's own threads have started (beside the spool)
        while len(list(Path(f"/proc/{pid}/task").iterdir())) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        threads = list(Path(f"/proc/{pid}/task").iterdir())
        assert len(threads) > 2
        nice = sorted(int((task / "stat").read_text().rsplit(")", 1)[1].split()[16]) for task in threads)
        # The spool is the one thread at the pipeline's priority (Python 3.11 does not name its threads).
        assert nice == sorted([os.getpriority(os.PRIO_PROCESS, 0)] + [expected] * (len(threads) - 1)), nice
    finally:
        sink.close()


def test_frames_without_depth_or_nav_log_only_the_image_and_timing(tmp_path: Path) -> None:
    frames = [f.with_(depth=None, nav=None) for f in make_frames(3)]
    path = tmp_path / "plain.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    logged = frames_logged(path)
    assert logged["/camera/image"] == {0, 1, 2}
    assert not any(entity.startswith(("/camera/depth", "/sfs", "/side_view", "/nav")) for entity in logged)


def test_without_display_or_target_the_data_goes_to_a_timestamped_file(tmp_path: Path) -> None:
    targets = choose_targets(SinkConfig(), environ=NO_DISPLAY, now=NOW, cwd=tmp_path)
    assert targets == RerunTargets(rrd=str(tmp_path / "oralstream-20261213-090507.rrd"), rrd_is_default=True)


@pytest.mark.parametrize("variable", ["DISPLAY", "WAYLAND_DISPLAY"])
def test_with_a_display_the_viewer_is_spawned(variable: str, tmp_path: Path) -> None:
    targets = choose_targets(SinkConfig(), environ={variable: ":0"}, now=NOW, cwd=tmp_path)
    assert targets == RerunTargets(spawn=True)


def test_explicit_targets_replace_the_default_viewer(tmp_path: Path) -> None:
    config = SinkConfig(rrd="a.rrd", connect="rerun+http://127.0.0.1:9876/proxy")
    targets = choose_targets(config, environ={"DISPLAY": ":0"}, now=NOW, cwd=tmp_path)
    assert targets == RerunTargets(rrd="a.rrd", connect="rerun+http://127.0.0.1:9876/proxy")


def test_serve_binds_loopback_unless_told_otherwise(tmp_path: Path) -> None:
    default = choose_targets(SinkConfig(serve=True), environ=NO_DISPLAY, now=NOW, cwd=tmp_path)
    assert default == RerunTargets(serve_bind="127.0.0.1") and is_loopback(default.serve_bind)
    wide = choose_targets(SinkConfig(serve=True, bind="0.0.0.0"), environ=NO_DISPLAY, now=NOW, cwd=tmp_path)
    assert wide.serve_bind == "0.0.0.0" and not is_loopback(wide.serve_bind)
    assert web_viewer_url("127.0.0.1").startswith("http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1")


def test_headless_without_targets_means_no_rerun_sink(tmp_path: Path) -> None:
    assert choose_targets(SinkConfig(headless=True), environ={"DISPLAY": ":0"}, now=NOW, cwd=tmp_path) is None
    assert open_sinks(AppConfig(sinks=SinkConfig(headless=True)), log=lambda line: None) == []


def test_headless_keeps_an_explicit_file(tmp_path: Path) -> None:
    targets = choose_targets(SinkConfig(headless=True, rrd="a.rrd"), environ={"DISPLAY": ":0"}, now=NOW,
                             cwd=tmp_path)
    assert targets == RerunTargets(rrd="a.rrd")


def test_headless_and_serve_contradict(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--headless"):
        choose_targets(SinkConfig(headless=True, serve=True), environ=NO_DISPLAY, now=NOW, cwd=tmp_path)


def test_open_sinks_without_display_saves_to_the_cwd_and_says_where(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    logs: list[str] = []
    sinks = open_sinks(AppConfig(), log=logs.append)
    assert [type(s).__name__ for s in sinks] == ["RerunSink"]
    write_all(sinks[0], make_frames(2))
    sinks[0].close()
    saved = list(tmp_path.glob("oralstream-*.rrd"))
    assert len(saved) == 1 and frames_logged(saved[0])["/camera/image"] == {0, 1}
    assert any(str(saved[0]) in line and "no display" in line for line in logs)


def test_rrd_path_that_is_a_directory_is_refused_before_the_first_frame(tmp_path: Path) -> None:
    with pytest.raises(SinkError, match=r"--rrd .* is a directory"):
        open_sinks(AppConfig(sinks=SinkConfig(rrd=str(tmp_path))), log=lambda line: None)


def test_a_frame_rerun_cannot_take_is_counted_and_reported_once(tmp_path: Path) -> None:
    frames = make_frames(4)
    frames[1] = frames[1].with_(image=frames[1].image[..., :2].copy())  # two channels: not an image
    logs: list[str] = []
    sink = RerunSink(RerunTargets(rrd=str(tmp_path / "bad.rrd")), config=AppConfig(), log=logs.append)
    write_all(sink, frames)
    sink.close()
    assert (sink.stats().written, sink.stats().errors) == (3, 1)
    assert sum("could not be logged" in line for line in logs) == 1


def shown_depth(path: Path) -> np.ndarray:
    """The first DepthImage of ``/camera/depth`` as logged (uint16, display size)."""
    depth_format = first_row(path, "/camera/depth", "DepthImage:format")
    buffer = np.frombuffer(bytes(first_row(path, "/camera/depth", "DepthImage:buffer")), np.uint16)
    return buffer.reshape(depth_format["height"], depth_format["width"])


def test_sfs_outputs_are_shown_at_the_display_size_under_a_pinhole_with_the_same_rays(tmp_path: Path) -> None:
    """640x480 frames: the depth at DISPLAY_WIDTH wide, each pixel on the ray of its input pixels."""
    frames = make_frames(3, height=480, width=640)
    path = tmp_path / "vga.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()

    width, height = display_size(480, 640)
    assert width == DISPLAY_WIDTH < 640 and height == round(480 * DISPLAY_WIDTH / 640)
    assert shown_depth(path).shape == (height, width)
    assert first_row(path, "/camera/depth", "Pinhole:resolution", static=True) == [width, height]
    assert first_row(path, "/camera/image", "Pinhole:resolution", static=True) == [640.0, 480.0]
    # image_from_camera is column-major: fx, 0, 0, 0, fy, 0, cx, cy, 1.
    full = first_row(path, "/camera/image", "Pinhole:image_from_camera", static=True)
    shown = first_row(path, "/camera/depth", "Pinhole:image_from_camera", static=True)
    # Display pixel centre u covers input coordinate (u + 0.5) / scale - 0.5: the same ray in both pinholes.
    scale = width / 640
    for u in (0.0, width / 3, width - 1.0):
        np.testing.assert_allclose((u - shown[6]) / shown[0], ((u + 0.5) / scale - 0.5 - full[6]) / full[0],
                                   atol=1e-9)
    for v in (0.0, height - 1.0):
        np.testing.assert_allclose((v - shown[7]) / shown[4], ((v + 0.5) / scale - 0.5 - full[7]) / full[4],
                                   atol=1e-9)
    # The lumen marker is on the top view, at the display size (frame 0's lumen is NaN: frame 2 has the first).
    nav = frames[2].nav
    assert nav is not None
    lumen = first_row(path, "/sfs/top_view/lumen", "Points2D:positions")
    np.testing.assert_allclose(lumen, [width / 2 * (1.0 + nav.lumen_x), height / 2 * (1.0 + nav.lumen_y)], atol=1e-3)


@pytest.mark.parametrize(("height", "width"), [(360, 480), (300, 500)], ids=["integer-factor", "fractional"])
def test_each_shown_depth_is_its_nearest_source_pixel(height: int, width: int, tmp_path: Path) -> None:
    """Nearest pixel as OpenCV picks it (source index floor(i * H / h)), no blending; NaN (no depth) is 0."""
    frames = make_frames(1, height=height, width=width)
    path = tmp_path / "depth.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    shown_width, shown_height = display_size(height, width)
    shown = shown_depth(path)
    assert shown.shape == (shown_height, shown_width)
    rows, cols = np.arange(shown_height) * height // shown_height, np.arange(shown_width) * width // shown_width
    source = frames[0].depth.depth[np.ix_(rows, cols)]
    finite = np.isfinite(source)
    assert finite.any() and (~finite).any()
    # The shown depth is DEPTH_NEAR + d (1 - DEPTH_NEAR) in units of 1 / DEPTH_METER.
    np.testing.assert_allclose(shown[finite] / DEPTH_METER, DEPTH_NEAR + source[finite] * (1 - DEPTH_NEAR),
                               atol=1.0 / DEPTH_METER)
    assert not shown[~finite].any()


def test_an_unreachable_viewer_is_reported_once_and_counts_every_frame_as_lost(tmp_path: Path) -> None:
    viewer = f"rerun+http://127.0.0.1:{unused_port()}/proxy"
    frames = make_frames(4)
    logs: list[str] = []
    sink = RerunSink(RerunTargets(connect=viewer), config=AppConfig(), log=logs.append)
    write_all(sink, frames)
    sink.close()
    stats = sink.stats()
    assert (stats.written, stats.errors) == (0, len(frames))
    assert stats.failure is not None and "no viewer answered" in stats.failure
    assert sum(viewer in line and "not streaming" in line for line in logs) == 1


def test_an_unreachable_viewer_leaves_the_rrd_whole(tmp_path: Path) -> None:
    viewer = f"rerun+http://127.0.0.1:{unused_port()}/proxy"
    frames = make_frames(4)
    path = tmp_path / "run.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path), connect=viewer), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    assert sink.stats().written == len(frames) and "no viewer answered" in sink.stats().failure
    assert frames_logged(path)["/camera/image"] == set(range(len(frames)))


def test_slope_line_is_the_least_squares_fit_of_the_side_view() -> None:
    """The drawn slope line goes through a linear profile exactly (x = depth x height, y = row)."""
    rows = 101
    coord = (np.arange(rows) - (rows - 1) / 2.0) / (rows / 2.0)
    profile = 0.5 + 0.2 * coord
    profile[:10] = np.nan  # rows without an estimate at the top
    line = _slope_line(profile, 0.2, width=float(rows))
    assert line is not None
    np.testing.assert_allclose(line[:, 1], [10, rows - 1])
    np.testing.assert_allclose(line[:, 0], profile[[10, rows - 1]] * rows, rtol=1e-5)
    assert _slope_line(np.full(rows, np.nan), 0.2, width=float(rows)) is None


def _ended(pid: int) -> bool:
    """True once ``pid`` has exited (gone, or a zombie nobody has reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_logging_process_ignores_sigint_and_logs_every_frame(tmp_path: Path) -> None:
    """A Ctrl-C reaching the child does not cut the .rrd: the pipeline process coordinates the stop."""
    frames = make_frames(6)
    path = tmp_path / "run.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames[:3])
    os.kill(sink._process.pid, signal.SIGINT)
    write_all(sink, frames[3:])
    sink.close()
    assert sink.stats().written == len(frames) and sink.stats().failure is None
    assert sink._process.returncode == 0
    assert frames_logged(path)["/camera/image"] == set(range(len(frames)))


def test_a_crashed_logging_process_is_reported_once_and_close_returns(tmp_path: Path) -> None:
    frames = make_frames(6)
    logs: list[str] = []
    sink = RerunSink(RerunTargets(rrd=str(tmp_path / "run.rrd")), config=AppConfig(), log=logs.append)
    write_all(sink, frames[:2])
    sink._process.kill()
    sink._process.wait()
    write_all(sink, frames[2:])
    sink.close()
    stats = sink.stats()
    assert stats.failure is not None and "ended unexpectedly" in stats.failure and "-9" in stats.failure
    # The frames after the crash are lost (the one whose write found the pipe closed, if any, among them).
    assert stats.written + stats.errors == len(frames) and stats.errors >= len(frames) - 2 - 1
    assert sum("ended unexpectedly" in line for line in logs) == 1


PARENT = """
import sys, time
from stream.config import AppConfig
from stream.sinks import RerunTargets
from stream.sinks.rerun_sink import RerunSink
from tests.stream.test_mcap_sink import make_frames
sink = RerunSink(RerunTargets(rrd=sys.argv[1]), config=AppConfig(), log=lambda line: None)
frames = make_frames(int(sys.argv[2]))
for frame in frames:
    sink.write(frame)
while sink.stats().written < len(frames):
    time.sleep(0.05)
print(sink._process.pid, flush=True)
time.sleep(60)
"""


def test_after_the_pipeline_process_is_killed_the_child_finalizes_the_rrd_and_exits(tmp_path: Path) -> None:
    """SIGKILL of the sink's process: the child sees EOF, writes everything it was handed, and ends."""
    path, count = tmp_path / "killed.rrd", 5
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(path), str(count)], cwd=REPO_ROOT,
                              stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    try:
        child_pid = int(parent.stdout.readline())
    finally:
        parent.kill()
        parent.wait()
        parent.stdout.close()
    deadline = time.monotonic() + 30.0  # generous: the bound here is "ends", not how fast
    while not _ended(child_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _ended(child_pid), "the Rerun logging process outlived its parent"
    assert frames_logged(path)["/camera/image"] == set(range(count))


def test_a_message_reads_back_as_written_through_a_pipe() -> None:
    """Arrays (empty, strided, any dtype) and bytes travel raw, the rest as JSON with NaN; EOF ends the stream."""
    rng = np.random.default_rng(7)
    depth = rng.random((6, 8), dtype=np.float32)
    fields = {"index": 3, "latency_ms": float("nan"), "nav": None, "stage_ms": {"sfs": 8.5}, "jpeg": b"\xff\xd8jpeg",
              "depth": depth[::2, ::2], "levels": rng.integers(-1, 5, (3, 4)).astype(np.int16),
              "highlights": np.zeros((0, 2), np.float32)}
    read_end, write_end = os.pipe()
    with os.fdopen(write_end, "wb") as out:
        write_message(out, "frame", fields)
    with os.fdopen(read_end, "rb") as source:
        kind, got = read_message(source)
        assert read_message(source) is None
    assert kind == "frame" and set(got) == set(fields)
    assert got["index"] == 3 and np.isnan(got["latency_ms"]) and got["nav"] is None and got["stage_ms"] == {"sfs": 8.5}
    assert got["jpeg"] == fields["jpeg"]
    for name in ("depth", "levels", "highlights"):
        assert got[name].dtype == fields[name].dtype and got[name].shape == fields[name].shape, name
        np.testing.assert_array_equal(got[name], fields[name])


def test_a_message_cut_short_is_the_end_of_the_stream() -> None:
    read_end, write_end = os.pipe()
    with os.fdopen(write_end, "wb") as out:
        out.write(b"\x10\x00\x00\x00\x00\x00\x00\x00{\"kind\"")  # a header promising 16 bytes, then 7
    with os.fdopen(read_end, "rb") as source:
        assert read_message(source) is None


def test_no_estimate_is_one_colour_in_the_top_view_and_in_the_figure(tmp_path: Path) -> None:
    """The top view's class 0 (level -1) and the figure's masked top-view pixels are both NO_ESTIMATE_RGB."""
    frames = make_frames(1)
    result = frames[0].depth
    assert (result.top_view.levels < 0).any()  # the scene has pixels without an estimate
    path = tmp_path / "run.rrd"
    sink = RerunSink(RerunTargets(rrd=str(path)), config=AppConfig(), log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    classes = {entry["class_id"]: entry["class_description"]["info"]
               for entry in first_row(path, "/sfs/top_view", "AnnotationContext:context", static=True)}
    red, green, blue = NO_ESTIMATE_RGB
    assert classes[0]["color"] == (red << 24) | (green << 16) | (blue << 8) | 0xFF  # Rerun's RGBA u32
    figure = tmp_path / "figure.png"
    write_depth_figure(figure, frames[0].image, result, dpi=40)
    pixels = cv2.imread(str(figure))[..., ::-1].reshape(-1, 3)
    assert (pixels == NO_ESTIMATE_RGB).all(axis=1).sum() >= 0.2 * (result.top_view.levels < 0).sum() * (40 / 110) ** 2



@pytest.mark.parametrize("quiet", [False, True], ids=["default", "quiet"])
def test_where_the_rrd_goes_is_a_notice_not_a_warning_and_quiet_silences_it(quiet: bool, tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    command = [sys.executable, "-m", "stream", "--source", str(REPO_ROOT / "recordings" / "oral_elbow_pass.mcap"),
               "--pace", "asap", "--max-frames", "2", "--rrd", str(rrd)] + (["--quiet"] if quiet else [])
    done = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    assert done.returncode == 0, done.stderr
    assert "warning" not in done.stderr
    notices = [line for line in done.stderr.splitlines() if f"rerun: saving to {rrd}" in line]
    more = f", a new file every 10 min of media ({tmp_path / 'run.001.rrd'}, ...)"
    assert notices == ([] if quiet else [f"oralstream: rerun: saving to {rrd}{more}; open it with `rerun {rrd}`"])
    assert frames_logged(rrd)["/camera/image"] == {0, 1}


def test_a_long_recording_is_segmented_into_rrd_files_of_one_recording(tmp_path: Path) -> None:
    """Half a second of media per file at 30 fps: frames 0-14, 15-29 and 30-39, each file whole and complete."""
    frames = make_frames(40)
    path = tmp_path / "run.rrd"
    logs: list[str] = []
    config = AppConfig(sinks=SinkConfig(rrd_segment_minutes=0.5 / 60))
    sink = RerunSink(RerunTargets(rrd=str(path)), config=config, log=logs.append)
    write_all(sink, frames)
    sink.close()
    assert sink.stats().written == len(frames) and sink.stats().failure is None
    segments = [path, tmp_path / "run.001.rrd", tmp_path / "run.002.rrd"]
    assert sorted(tmp_path.glob("*.rrd")) == sorted(segments)
    assert [rrd_segment_path(str(path), k) for k in range(3)] == [str(segment) for segment in segments]
    recordings = set()
    for segment, shown in zip(segments, (range(0, 15), range(15, 30), range(30, 40)), strict=True):
        assert frames_logged(segment)["/camera/image"] == set(shown), segment
        assert {"/camera/image", "/camera/depth", "/sfs/top_view", "/side_view/axes"} <= static_entities(segment)
        assert len(RrdReader(segment).blueprints()) == 1
        recordings |= {entry.recording_id for entry in RrdReader(segment).recordings()}
        verify = subprocess.run([str(RERUN), "rrd", "verify", str(segment)], capture_output=True, text=True,
                                timeout=60)
        assert verify.returncode == 0, verify.stderr
    assert len(recordings) == 1  # one recording: `rerun run.rrd run.001.rrd run.002.rrd` shows one timeline
    assert any(f"{tmp_path / 'run.001.rrd'}, ...)" in line for line in logs)


def test_segments_of_a_run_under_the_output_guard_are_named_after_the_users_file(tmp_path: Path) -> None:
    """The CLI hands the sink the guard's ``run.rrd.part``: the later segments are ``run.001.rrd``, ..., written
    as ``run.001.rrd.part`` while open and renamed when the recording closes, so no ``.part`` is left behind."""
    frames = make_frames(40)
    part = tmp_path / "run.rrd.part"
    config = AppConfig(sinks=SinkConfig(rrd_segment_minutes=0.5 / 60))
    assert rrd_segment_path(str(part), 1) == str(tmp_path / "run.001.rrd")
    sink = RerunSink(RerunTargets(rrd=str(part)), config=config, log=lambda line: None)
    write_all(sink, frames)
    sink.close()
    assert sink.stats().failure is None
    # Segment 0 stays the guard's to publish; the later ones are already in place.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.001.rrd", "run.002.rrd", "run.rrd.part"]
    assert frames_logged(tmp_path / "run.002.rrd")["/camera/image"] == set(range(30, 40))


def test_a_run_with_segments_publishes_every_file_under_its_name(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    config_file = tmp_path / "segments.toml"
    config_file.write_text("[sinks]\nrrd_segment_minutes = 0.01\n", encoding="utf-8")  # 0.6 s of media a file
    done = subprocess.run([sys.executable, "-m", "stream", "--source",
                           str(REPO_ROOT / "recordings" / "oral_elbow_pass.mcap"), "--pace", "asap", "--rrd",
                           str(rrd), "--config", str(config_file), "--quiet"], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    assert done.returncode == 0, done.stderr
    names = sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".rrd", ".part"))
    assert names[0] == "run.001.rrd" and names[-1] == "run.rrd" and not any(n.endswith(".part") for n in names)
    shown = set()
    for name in names:
        shown |= frames_logged(tmp_path / name)["/camera/image"]
    assert shown == set(range(40))  # the 2 s clip, every frame in exactly one of the files


# 1e308 min overflowed the sink's nanosecond count (an OverflowError traceback, exit 1), 1e-300 rounded to
# 0 ns (one file, without a word): both refused in round 16.
@pytest.mark.parametrize("minutes", [-1.0, float("nan"), float("inf"), 1e308, 1e-300])
def test_a_segment_length_that_is_not_a_duration_is_refused(minutes: float) -> None:
    with pytest.raises(ConfigError, match=r"sinks\.rrd_segment_minutes"):
        SinkConfig(rrd_segment_minutes=minutes)


@pytest.mark.parametrize(("small", "large"), [((180, 240), (480, 640)), ((120, 160), (480, 640)),
                                              ((240, 320), (240, 640)), ((50, 70), (37, 333)),
                                              ((181, 241), (720, 1280)), ((60, 80), (60, 80))])
def test_highlight_points_of_a_working_size_mask_are_those_of_its_nearest_resize(small, large):
    # The sink draws the highlights in input pixels from the working-size mask, without building the
    # input-size mask: the same points, in the same order, as the centres of the resized mask's pixels
    # (enlarged, shrunk, one axis only, the same size).
    mask = np.random.default_rng(sum(small)).random(small) < 0.05
    mask[0, 0] = mask[-1, -1] = True
    resized = cv2.resize(mask.view(np.uint8), large[::-1], interpolation=cv2.INTER_NEAREST).view(bool)
    rows, cols = np.nonzero(resized)
    expected = np.column_stack((cols, rows)).astype(np.float32) + np.float32(0.5)
    np.testing.assert_array_equal(_pixel_centres(mask, large), expected)
    assert _pixel_centres(np.zeros(small, bool), large).shape == (0, 2)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_shown_depth_in_uint16_with_no_depth_as_zero(dtype):
    depth = np.array([[0.0, 0.5, 1.0], [np.nan, 0.25, np.nan]], dtype)
    shown = depth_u16(depth)
    assert shown.dtype == np.uint16
    assert shown[1, 0] == shown[1, 2] == 0
    finite = ~np.isnan(depth)
    expected = (depth[finite] * np.float32((1.0 - DEPTH_NEAR) * DEPTH_METER) + np.float32(DEPTH_NEAR * DEPTH_METER))
    np.testing.assert_array_equal(shown[finite], expected.astype(np.uint16))
    assert shown[finite].min() > 0  # the nearest depth is DEPTH_NEAR, never "no depth"


def test_the_side_view_shown_is_the_input_size_ones_rows(tmp_path: Path) -> None:
    # The sink resizes only the per-row profiles it shows; they must be the input-size side view's.
    from sfs.config import SFSConfig
    from sfs.depth import DepthEstimator

    image = cv2.resize(make_frames(1)[0].image, (640, 480), interpolation=cv2.INTER_LINEAR)
    result = DepthEstimator(SFSConfig())(image)
    assert result.resized
    frame = make_frames(1)[0].with_(image=image, depth=result)
    sink = RerunSink(RerunTargets(rrd=str(tmp_path / "run.rrd")), config=AppConfig(), log=lambda line: None)
    try:
        payload = sink._payload(frame, time.monotonic_ns(), display_size(480, 640))
    finally:
        sink.close()
    for name in ("profile_y", "lower_y", "upper_y"):
        np.testing.assert_array_equal(payload[name], getattr(result.side_view, name))


def test_frames_that_change_size_are_all_logged_with_the_layout_again(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    # A folder of images of mixed sizes: before, the child refused every frame of another size
    # (its side view did not fit the first frame's layout) and, once the layout was re-sent, a
    # batch mixing two sizes failed to stack and lost the whole batch.
    from sfs.render import ElbowScene, EndoscopeCamera, elbow_path, render_elbow
    from stream.cli import main

    folder = tmp_path / "frames"
    folder.mkdir()
    scene = ElbowScene()
    sizes = [(160, 120), (160, 120), (320, 240), (100, 300), (160, 120)]
    for k, (pose, (width, height)) in enumerate(zip(elbow_path(scene, len(sizes), start_mm=20.0, end_mm=30.0), sizes,
                                                    strict=True)):
        cv2.imwrite(str(folder / f"f{k:02d}.png"), render_elbow(scene, EndoscopeCamera(width=width, height=height),
                                                               pose, seed=k).image)
    path = tmp_path / "run.rrd"
    assert main(["--source", str(folder), "--headless", "--pace", "asap", "--rrd", str(path)]) == 0
    err = capsys.readouterr().err
    assert "frame 2 is 320x240, not 160x120 as before" in err
    assert "could not be logged" not in err and "refused" not in err
    logged = frames_logged(path)
    for entity in ("/camera/image", "/camera/depth", "/sfs/top_view", "/side_view/lines", "/nav/confidence"):
        assert logged[entity] == set(range(len(sizes))), entity
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
