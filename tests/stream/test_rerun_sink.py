"""The Rerun sink: where data goes, and what an .rrd written by it holds."""

from __future__ import annotations

from collections import defaultdict
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from stream.config import AppConfig, SinkConfig
from stream.errors import ConfigError, SinkError
from stream.sinks import RerunTargets, choose_targets, is_loopback, open_sinks, web_viewer_url
from stream.sinks.rerun_sink import RerunSink, _slope_line
from tests.stream.test_mcap_sink import make_frames, write_all

NOW = datetime(2026, 12, 13, 9, 5, 7)
NO_DISPLAY: dict[str, str] = {}


def frames_logged(path: Path) -> dict[str, set[int]]:
    """``{entity path: frame indices}`` of the temporal data in an .rrd file."""
    logged: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        if not chunk.is_static and "frame" in chunk.timeline_names:
            logged[chunk.entity_path].update(chunk.to_record_batch().column("frame").to_pylist())
    return logged


def static_entities(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream() if chunk.is_static}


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
    for entity in ("/camera/image", "/camera/depth", "/camera/highlight", "/sfs/brightness", "/sfs/top_view",
                   "/side_view/profile", "/side_view/lower", "/side_view/upper", "/metrics/latency_ms",
                   "/metrics/stage_ms/sfs", "/metrics/stage_ms/nav"):
        assert logged[entity] == every, entity
    with_nav = {f.index for f in frames if f.nav is not None}
    for entity in ("/nav/steer_x", "/nav/steer_y", "/nav/lumen_x", "/nav/confidence", "/camera/steer",
                   "/side_view/slope"):
        assert logged[entity] == with_nav, entity
    # Frame 0's lumen_y is NaN: neither the series nor the lumen marker gets a point.
    assert logged["/nav/lumen_y"] == with_nav - {0}
    assert logged["/sfs/top_view/lumen"] == with_nav - {0}
    assert logged["/metrics/fps"] == every - {0}
    assert {"/camera", "/camera/highlight", "/sfs/top_view"} <= static_entities(path)
    assert len(RrdReader(path).blueprints()) == 1
    assert any(str(path) in line for line in logs)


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
