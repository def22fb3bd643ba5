"""The Rerun child's arrow columns, static data and blueprint against the ``rerun`` SDK's own conversion.

The child (:mod:`stream.sinks.rerun_child`) does not import the ``rerun`` package; it builds
what the package's archetypes would hand to ``rerun_bindings``.  Each test here builds the
same values both ways, the SDK way being what the child did before (``rr.DepthImage.columns(...)``,
``rr.log(..., rr.Pinhole(...))``, ``rrb.Blueprint(...)``), and requires equal descriptors,
arrow types and values: a Rerun upgrade that changes any of them fails here.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import rerun.blueprint as rrb

import stream.sinks.rerun_child as child
from stream.config import AppConfig
from stream.palette import NO_ESTIMATE_RGB
from stream.sinks import rerun_arrow as ra
from stream.sinks.jpeg import JpegCache
from stream.sinks.rerun_protocol import DEPTH_METER, DEPTH_NEAR, ChildTargets
from stream.sinks.rerun_sink import RerunSink, level_colors
from tests.stream.test_mcap_sink import make_frames

Key = tuple[str, str | None, str | None]


def _key(descriptor: Any) -> Key:
    return descriptor.component, descriptor.archetype, descriptor.component_type


def ours(columns: ra.Columns) -> dict[Key, pa.Array]:
    return {_key(descriptor): array for descriptor, array in columns.items()}


def sdk(columns: Any) -> dict[Key, pa.Array]:
    """``rr.X.columns(...)`` (component columns) or an archetype (component batches) as ``{key: array}``."""
    if hasattr(columns, "as_component_batches"):
        return {_key(batch.component_descriptor()): batch.as_arrow_array()
                for batch in columns.as_component_batches()}
    return {_key(column.component_descriptor()): column.as_arrow_array() for column in columns}


def assert_same(mine: dict[Key, pa.Array], theirs: dict[Key, pa.Array]) -> None:
    assert sorted(mine) == sorted(theirs)
    for key, array in theirs.items():
        assert mine[key].type == array.type, key
        assert mine[key].equals(array), (key, mine[key].to_pylist()[:3], array.to_pylist()[:3])


# ----------------------------------------------------------------------------- the SDK's readings

def _finite_runs(values: np.ndarray) -> list[np.ndarray]:
    finite = np.isfinite(values)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], finite.astype(np.int8), [0]))))
    return [np.arange(start, stop) for start, stop in zip(edges[::2], edges[1::2], strict=True) if stop - start > 1]


def sdk_profile_strips(profile: np.ndarray, *, width: float) -> list[np.ndarray]:
    """The side view's strips as the child built them for ``rr.LineStrips2D``, one array per strip."""
    return [np.column_stack((profile[rows] * width, rows)).astype(np.float32) for rows in _finite_runs(profile)]


def sdk_columns(entity: str, values: list[Any], logger: child.RerunLogger) -> Any:
    """What the child sent for ``entity``'s batched ``values`` through ``rr.send_columns``."""
    layout = logger._layout
    assert layout is not None
    count = len(values)
    width, height = layout.display
    if entity in ("camera/image", "sfs/brightness"):
        return rr.EncodedImage.columns(blob=values, media_type=["image/jpeg"] * count)
    if entity == "camera/depth":
        return rr.DepthImage.columns(buffer=np.stack(values).reshape(count, -1).view(np.uint8),
                                     format=[rr.components.ImageFormat(width=width, height=height,
                                                                       channel_datatype="U16")] * count,
                                     meter=np.full(count, DEPTH_METER, np.float32), colormap=["turbo"] * count)
    if entity == "sfs/top_view":
        return rr.SegmentationImage.columns(buffer=np.stack(values).reshape(count, -1),
                                            format=[rr.components.ImageFormat(width=width, height=height,
                                                                              channel_datatype="U8")] * count)
    if entity == "camera/image/highlight":
        positions = rr.Points2D.columns(positions=np.concatenate(values))
        return [*positions.partition([len(points) for points in values]),
                *rr.Points2D.columns(radii=np.full(count, 0.5, np.float32),
                                     class_ids=np.full(count, child.HIGHLIGHT_CLASS, np.uint16))]
    if entity == "camera/image/steer":
        table = np.asarray(values, np.float32)
        centre = np.float32([layout.width / 2.0, layout.height / 2.0])
        return rr.Arrows2D.columns(vectors=table[:, :2], origins=np.tile(centre, (count, 1)),
                                   radii=np.full(count, 2.0, np.float32), class_ids=table[:, 2].astype(np.uint16))
    if entity in ("sfs/top_view/lumen", "camera/image/runner_up"):
        radius, color, label = (4.0, (255, 255, 255), "lumen") if entity == "sfs/top_view/lumen" \
            else (3.0, (170, 170, 255), "runner-up")
        return rr.Points2D.columns(positions=np.asarray(values, np.float32), radii=np.full(count, radius, np.float32),
                                   colors=[color] * count, labels=[label] * count)
    if entity == "camera/image/lumen_region":
        return rr.LineStrips2D.columns(strips=[outline for outline, _ in values],
                                       class_ids=np.fromiter((cls for _, cls in values), np.uint16, count),
                                       radii=np.full(count, 1.5, np.float32))
    if entity == "camera/image/status":
        return rr.Points2D.columns(positions=np.tile(np.float32([[8.0, 8.0]]), (count, 1)),
                                   radii=np.full(count, 0.5, np.float32), labels=values,
                                   colors=[(255, 255, 255)] * count, show_labels=np.ones(count, bool))
    if entity == "metrics/stage_ms":
        table = np.full((count, len(logger._stages)), np.nan)
        for row, durations in enumerate(values):
            for stage, duration_ms in durations.items():
                table[row, logger._stages.index(stage)] = duration_ms
        return rr.Scalars.columns(scalars=table)
    assert entity.startswith(("nav/", "metrics/")), entity
    return rr.Scalars.columns(scalars=np.asarray(values, np.float64))


def sdk_side_columns(payloads: list[dict[str, Any]]) -> Any:
    strips, classes, per_frame = [], [], []
    for payload in payloads:
        rows = float(len(payload["profile_y"]))
        frame_strips: list[np.ndarray] = []
        frame_classes: list[int] = []
        for name, class_id in (("profile", child.PROFILE_CLASS), ("lower", child.LOWER_CLASS),
                               ("upper", child.UPPER_CLASS)):
            name_strips = sdk_profile_strips(payload[f"{name}_y"], width=rows)
            frame_strips += name_strips
            frame_classes += [class_id] * len(name_strips)
        nav = payload["nav"]
        if nav is not None and np.isfinite(nav["slope"]):
            line = child._slope_line(payload["profile_y"], nav["slope"], width=rows)
            if line is not None:
                frame_strips.append(line)
                frame_classes.append(child.SLOPE_CLASS)
        strips += frame_strips
        classes += frame_classes
        per_frame.append(len(frame_strips))
    return rr.LineStrips2D.columns(strips=strips, class_ids=np.asarray(classes, np.uint16)).partition(per_frame)


# ----------------------------------------------------------------------------- fixtures

def targets(tmp_path: Path) -> ChildTargets:
    return ChildTargets(recording_id="test", rrd=str(tmp_path / "run.rrd"), rrd_segment_ns=0, grpc_urls=(),
                        spawn=False, flush_timeout_s=5.0, level_colors=level_colors(10))


def payloads(count: int = 8) -> tuple[list[dict[str, Any]], Any]:
    """The sink's payloads of synthetic frames, with NaN gaps in the side view, outlines and runner-ups."""
    config = AppConfig()
    sink = RerunSink.__new__(RerunSink)
    sink._config, sink._jpeg, sink._prev_arrival_ns = config, JpegCache(quality=90), None
    layout = sink._layout_of(480, 640)
    frames = make_frames(count, height=480, width=640)
    for k, frame in enumerate(frames):
        if frame.nav is not None and k % 4 == 0:
            outline = tuple((0.1 * math.cos(a) - 0.2, 0.1 * math.sin(a)) for a in np.linspace(0, 6, 7 + k))
            frames[k] = dataclasses.replace(frame, nav=dataclasses.replace(
                frame.nav, outline=outline, runner_up_x=0.4, runner_up_y=-0.3, margin=0.2, valid=k % 8 == 0,
                reason="ok" if k % 8 == 0 else "covered"))
    out = []
    for k, frame in enumerate(frames):
        payload = sink._payload(frame, 10**9 + k * 33_000_000, layout.display)
        for name in ("profile_y", "lower_y", "upper_y"):
            profile = payload[name].copy()
            profile[10 + k: 14 + 2 * k] = np.nan  # gaps: more than one strip per profile
            profile[40 + k] = np.nan  # a one-row run between gaps is no strip
            profile[42 + k] = np.nan
            payload[name] = profile
        out.append(payload)
    return out, layout


# ----------------------------------------------------------------------------- the tests

def test_every_entitys_columns_are_the_sdks(tmp_path: Path) -> None:
    logger = child.RerunLogger(targets(tmp_path))
    batch, layout = payloads()
    logger.log_static(layout)
    for payload in batch:
        logger._batch.add(payload["index"], payload["timestamp_ns"], logger._frame_rows(payload))
    rows = logger._batch._rows
    assert {"camera/image/lumen_region", "camera/image/runner_up", "side_view/lines", "metrics/stage_ms",
            "nav/lumen", "camera/image/steer", "camera/image/status"} <= set(rows)
    for entity, entity_rows in rows.items():
        values = [row[2] for row in entity_rows]
        mine = ours(logger._builders()[entity](values))
        theirs = sdk(sdk_side_columns(batch) if entity == "side_view/lines" else sdk_columns(entity, values, logger))
        assert_same(mine, theirs)
    logger.finish()


def test_time_columns_are_the_sdks() -> None:
    rows = [(3, 100, None), (4, 133_333_333, None), (9, 10**12, None)]
    mine = child._time_columns(rows)
    theirs = {column.timeline_name(): column.as_arrow_array() for column in (
        rr.TimeColumn("frame", sequence=[3, 4, 9]),
        rr.TimeColumn("media_time", duration=np.array([100, 133_333_333, 10**12], "timedelta64[ns]")))}
    assert mine.keys() == theirs.keys()
    for name, array in theirs.items():
        assert mine[name].type == array.type and mine[name].equals(array)


@pytest.mark.parametrize("profile", [
    np.array([0.1, 0.2, np.nan, 0.4, np.nan, 0.5, 0.6, 0.7], np.float32),
    np.full(5, np.nan, np.float32),
    np.array([0.3], np.float32),
    np.array([np.nan, 0.3, 0.2], np.float32),
    np.linspace(0.0, 1.0, 9, dtype=np.float32)])
def test_side_view_strips_are_the_runs_of_finite_values(profile: np.ndarray) -> None:
    points, lengths, owners = child.side_strips(profile.reshape(1, -1), width=float(profile.size))
    expected = sdk_profile_strips(profile, width=float(profile.size))
    assert lengths.tolist() == [len(strip) for strip in expected] and owners.tolist() == [0] * len(expected)
    np.testing.assert_array_equal(points, np.concatenate(expected) if expected else np.zeros((0, 2), np.float32))


def test_the_static_data_is_what_the_sdks_archetypes_log(tmp_path: Path, monkeypatch) -> None:
    logged: list[tuple[str, dict[Key, pa.Array]]] = []

    class Recorder:
        def __getattr__(self, name: str) -> Any:
            return getattr(child.bindings, name) if name != "log_arrow_msg" else self.log_arrow_msg

        @staticmethod
        def log_arrow_msg(entity: str, *, components: ra.Columns, static_: bool, recording: Any) -> None:
            assert static_
            logged.append((entity, ours(components)))

    logger = child.RerunLogger(targets(tmp_path))
    _, layout = payloads(1)
    logger._stages = ["sfs", "nav"]
    real = child.bindings
    monkeypatch.setattr(child, "bindings", Recorder())
    logger.log_static(layout)
    monkeypatch.setattr(child, "bindings", real)
    levels = [(0, "no estimate", NO_ESTIMATE_RGB)] + [(k + 1, f"level {k}", color)
                                                       for k, color in enumerate(level_colors(10))]
    strips, positions, labels = child.side_axes(layout.height)
    expected = [("metrics/stage_ms", rr.SeriesLines(names=["sfs (ms)", "nav (ms)"]))]
    for entity, (h, w), (fx, fy, cx, cy) in (("camera/image", (480, 640), layout.image_pinhole),
                                             ("camera/depth", layout.display[::-1], layout.depth_pinhole)):
        expected.append((entity, rr.Pinhole(focal_length=[fx, fy], principal_point=[cx, cy], width=w, height=h,
                                            camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=DEPTH_NEAR)))
    expected += [
        ("camera/image/highlight", rr.AnnotationContext([(child.HIGHLIGHT_CLASS, "saliva highlight", (255, 0, 255))])),
        ("camera/image/steer", rr.AnnotationContext([(1, "advance", (0, 220, 0)), (2, "hold", (255, 160, 0))])),
        ("camera/image/lumen_region", rr.AnnotationContext([(1, "lumen region (valid)", (0, 220, 0)),
                                                            (2, "lumen region (not valid)", (255, 160, 0))])),
        ("sfs/top_view", rr.AnnotationContext(levels)),
        ("side_view/lines", rr.AnnotationContext(list(child.SIDE_CLASSES))),
        ("side_view/axes", rr.LineStrips2D(strips, colors=(160, 160, 160), radii=0.5)),
        ("side_view/axes/labels", rr.Points2D(positions, labels=labels, radii=0.1, colors=(200, 200, 200),
                                              show_labels=True)),
        ("nav/lumen", rr.SeriesLines(names=["lumen x (measured)", "lumen y (measured)"],
                                     colors=[(200, 120, 0), (240, 190, 90)])),
        ("nav/steer", rr.SeriesLines(names=["steer x (smoothed)", "steer y (smoothed)"],
                                     colors=[(0, 160, 255), (120, 210, 255)]))]
    assert [entity for entity, _ in logged] == [entity for entity, _ in expected]
    for (_, mine), (_, archetype) in zip(logged, expected, strict=True):
        assert_same(mine, sdk(archetype))
    logger.finish()


_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def _normalized(entries: list[tuple[str, dict[Key, pa.Array]]]) -> list[tuple[str, dict[Key, Any]]]:
    """Blueprint entries with every container and view id replaced by its order of first appearance."""
    ids: dict[str, str] = {}

    def rename(text: str) -> str:
        return _UUID.sub(lambda match: ids.setdefault(match.group(0), f"id{len(ids)}"), text)

    out = []
    for path, columns in entries:
        values: dict[Key, Any] = {}
        for key, array in columns.items():
            value = array.to_pylist()
            if key[0] == "ViewportBlueprint:root_container":
                value = [rename(str(__import__("uuid").UUID(bytes=bytes(v)))) for v in value]
            elif pa.types.is_string(array.type):
                value = [rename(v) for v in value]
            values[key] = (str(array.type), value)
        out.append((rename(path), values))
    return out


def test_the_blueprint_is_what_rrb_logs() -> None:
    logged: list[tuple[str, dict[Key, pa.Array]]] = []

    class Stream:
        def log(self, path: str, archetype: Any) -> None:
            logged.append((path, sdk(archetype)))

    rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(origin="camera/image", name="camera"),
                         rrb.Spatial2DView(origin="sfs/brightness", name="brightness (SFS input)")),
            rrb.Vertical(rrb.Spatial3DView(origin="/", contents=["camera/depth"], name="depth 3-D"),
                         rrb.Horizontal(rrb.Spatial2DView(origin="sfs/top_view", name="top view"),
                                        rrb.Spatial2DView(origin="side_view",
                                                          name="side view: depth (x) per image row (y)"))),
            rrb.Vertical(rrb.TimeSeriesView(origin="nav", name="steering"),
                         rrb.TimeSeriesView(origin="metrics", name="timing")),
            column_shares=[2, 2, 1]),
        collapse_panels=True)._log_to_stream(Stream())  # type: ignore[arg-type]
    mine = [(path, ours(columns)) for path, columns in
            ra.blueprint_entries(child.BLUEPRINT, column_shares=child.BLUEPRINT_COLUMN_SHARES)]
    assert _normalized(mine) == _normalized(logged)


def test_batched_blobs_are_the_columns_rerun_builds_itself() -> None:
    # Images of different sizes (JPEG files) and stacks (uint16 depth, uint8 levels), as one arrow array per batch.
    rng = np.random.default_rng(3)
    files = [rng.integers(0, 256, size, dtype=np.uint8).tobytes() for size in (5, 300, 0, 17)]
    depth = [rng.integers(0, 2**16, (6, 8), dtype=np.uint16) for _ in range(3)]
    blob = sdk(rr.EncodedImage.columns(blob=files))[_key(child.BLOB)]
    assert ra.one_per_row(ra.blobs(files)).equals(blob)
    buffer = sdk(rr.DepthImage.columns(buffer=np.stack(depth).reshape(3, -1).view(np.uint8),
                                       format=[rr.components.ImageFormat(width=8, height=6,
                                                                         channel_datatype="U16")] * 3))
    assert ra.one_per_row(ra.blobs(depth)).equals(buffer[_key(child.DEPTH_BUFFER)])
