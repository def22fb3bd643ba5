"""Rerun's archetypes as arrow columns, built with pyarrow and ``rerun_bindings`` alone.

The Rerun logging child (:mod:`stream.sinks.rerun_child`) sends what the ``rerun`` Python
package's archetypes would send (``rr.DepthImage.columns(...)``, ``rr.log(..., rr.Pinhole(...))``,
``rr.send_blueprint(...)``): the same entity paths, component descriptors and arrow arrays,
handed to the same native calls (``rerun_bindings.send_arrow_chunk``, ``log_arrow_msg``).
It does not import the ``rerun`` package: that import alone took the child ~0.4 s of CPU
(its ~200 archetype classes are built on import), more than the rest of its start-up, and
its per-row conversions (a line strip at a time) most of the child's Python time per frame.
``tests/stream/test_rerun_arrow.py`` checks every builder here against the SDK's own
conversion of the same values (descriptors, types and values equal), so a Rerun upgrade that
changes a type fails there, not in the viewer.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa
from rerun_bindings import ComponentDescriptor

#: A component column, ready for ``send_arrow_chunk``/``log_arrow_msg``: descriptor -> arrow array.
Columns = dict[ComponentDescriptor, pa.Array]

VEC2 = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
LINE_STRIP = pa.list_(pa.field("item", VEC2, nullable=False))
BLOB = pa.list_(pa.field("item", pa.uint8(), nullable=False))
IMAGE_FORMAT = pa.struct([pa.field("width", pa.uint32(), nullable=False),
                          pa.field("height", pa.uint32(), nullable=False),
                          pa.field("pixel_format", pa.uint8()), pa.field("color_model", pa.uint8()),
                          pa.field("channel_datatype", pa.uint8())])
_ANNOTATION_INFO = pa.struct([pa.field("id", pa.uint16(), nullable=False), pa.field("label", pa.string()),
                              pa.field("color", pa.uint32())])
_KEYPOINT_PAIR = pa.struct([pa.field("keypoint0", pa.uint16(), nullable=False),
                            pa.field("keypoint1", pa.uint16(), nullable=False)])
_CLASS_DESCRIPTION = pa.struct([
    pa.field("info", _ANNOTATION_INFO, nullable=False),
    pa.field("keypoint_annotations", pa.list_(pa.field("item", _ANNOTATION_INFO, nullable=False)), nullable=False),
    pa.field("keypoint_connections", pa.list_(pa.field("item", _KEYPOINT_PAIR, nullable=False)), nullable=False)])
ANNOTATION_CONTEXT = pa.list_(pa.field("item", pa.struct([
    pa.field("class_id", pa.uint16(), nullable=False),
    pa.field("class_description", _CLASS_DESCRIPTION, nullable=False)]), nullable=False))

#: ``rerun.datatypes.ChannelDatatype`` values.
U8, U16 = 6, 8
#: ``rerun.components.Colormap.Turbo``.
TURBO = 5
#: ``rerun.components.ViewCoordinates.RDF``: right, down, forward.
RDF = (3, 2, 5)
#: ``rerun.blueprint.components.ContainerKind`` and ``PanelState`` values.
HORIZONTAL, VERTICAL = 2, 3
COLLAPSED = 2


def descriptor(archetype: str, field: str, component_type: str) -> ComponentDescriptor:
    """The descriptor of ``archetype``'s ``field`` (``rerun.archetypes.<archetype>``; ``blueprint.``-prefixed
    names are Rerun's blueprint archetypes), of type ``component_type`` (``rerun.components.<...>``, or a
    ``blueprint.``-prefixed name)."""
    name = archetype.rsplit(".", 1)[-1]
    return ComponentDescriptor(f"{name}:{field}", archetype=f"rerun.{_module(archetype, 'archetypes')}",
                               component_type=f"rerun.{_module(component_type, 'components')}")


def _module(name: str, kind: str) -> str:
    if name.startswith("blueprint."):
        return f"blueprint.{kind}.{name.removeprefix('blueprint.')}"
    return f"{kind}.{name}"


def rgba(color: Sequence[int]) -> int:
    """``(r, g, b)`` or ``(r, g, b, a)`` as Rerun's packed ``0xRRGGBBAA``."""
    r, g, b, *rest = (int(value) for value in color)
    return (r << 24) | (g << 16) | (b << 8) | (rest[0] if rest else 255)


def one_per_row(values: pa.Array) -> pa.ListArray:
    """A column of ``len(values)`` rows holding one value each."""
    return pa.ListArray.from_arrays(pa.array(np.arange(len(values) + 1, dtype=np.int32)), values)


def rows_of(values: pa.Array, counts: Sequence[int] | np.ndarray) -> pa.ListArray:
    """A column whose row i holds the next ``counts[i]`` of ``values``."""
    offsets = np.zeros(len(counts) + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), values)


def repeated(value: pa.Array, count: int) -> pa.ListArray:
    """A column of ``count`` rows each holding ``value`` (a one-element array)."""
    return one_per_row(pa.concat_arrays([value] * count) if count else value.slice(0, 0))


def floats(values: Any) -> pa.Array:
    return pa.array(np.ascontiguousarray(values, np.float32).reshape(-1))


def vec2(points: np.ndarray) -> pa.FixedSizeListArray:
    """(N, 2) points as Rerun's 2-D vectors."""
    flat = np.ascontiguousarray(points, np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat), type=VEC2)


def line_strips(points: np.ndarray, lengths: Sequence[int] | np.ndarray) -> pa.ListArray:
    """Strips of ``lengths[i]`` consecutive points of ``points`` (N, 2) as ``rerun.components.LineStrip2D``."""
    offsets = np.zeros(len(lengths) + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), vec2(points), type=LINE_STRIP)


def blobs(values: Sequence[bytes] | Sequence[np.ndarray]) -> pa.ListArray:
    """One blob per value (bytes, or an array's memory), as ``rerun.components.Blob``/``ImageBuffer``."""
    if values and isinstance(values[0], bytes):
        sizes = np.fromiter((len(value) for value in values), np.int64, len(values))
        flat = np.frombuffer(b"".join(values), np.uint8)  # type: ignore[arg-type]
    else:
        flat = np.stack(values).reshape(-1).view(np.uint8) if values else np.zeros(0, np.uint8)
        sizes = np.full(len(values), flat.size // max(len(values), 1), np.int64)
    offsets = np.zeros(len(values) + 1, np.int32)
    np.cumsum(sizes, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat), type=BLOB)


def image_format(width: int, height: int, channel_datatype: int) -> pa.StructArray:
    return pa.array([{"width": width, "height": height, "pixel_format": None, "color_model": None,
                      "channel_datatype": channel_datatype}], IMAGE_FORMAT)


def annotation_context(classes: Sequence[tuple[int, str, Sequence[int]]]) -> pa.Array:
    """``rr.AnnotationContext([(id, label, colour), ...])`` as its one-row array."""
    rows = [{"class_id": class_id, "class_description": {"info": {"id": class_id, "label": label,
                                                                  "color": rgba(color)},
                                                         "keypoint_annotations": [], "keypoint_connections": []}}
            for class_id, label, color in classes]
    return pa.array([rows], ANNOTATION_CONTEXT)


# ----------------------------------------------------------------------------- static archetypes

def pinhole(fx: float, fy: float, cx: float, cy: float, *, width: int, height: int,
            image_plane_distance: float) -> Columns:
    """``rr.Pinhole(focal_length=[fx, fy], principal_point=[cx, cy], width=, height=, camera_xyz=RDF,
    image_plane_distance=)``."""
    matrix = pa.FixedSizeListArray.from_arrays(floats([fx, 0.0, 0.0, 0.0, fy, 0.0, cx, cy, 1.0]),
                                               type=pa.list_(pa.field("item", pa.float32(), nullable=False), 9))
    resolution = pa.FixedSizeListArray.from_arrays(floats([width, height]), type=VEC2)
    xyz = pa.FixedSizeListArray.from_arrays(pa.array(np.uint8(RDF)),
                                            type=pa.list_(pa.field("item", pa.uint8(), nullable=False), 3))
    return {descriptor("Pinhole", "image_from_camera", "PinholeProjection"): matrix,
            descriptor("Pinhole", "resolution", "Resolution"): resolution,
            descriptor("Pinhole", "camera_xyz", "ViewCoordinates"): xyz,
            descriptor("Pinhole", "image_plane_distance", "ImagePlaneDistance"): floats([image_plane_distance])}


def annotations(classes: Sequence[tuple[int, str, Sequence[int]]]) -> Columns:
    """``rr.AnnotationContext(classes)``."""
    return {descriptor("AnnotationContext", "context", "AnnotationContext"): annotation_context(classes)}


def static_strips(strips: Sequence[np.ndarray], *, color: Sequence[int], radius: float) -> Columns:
    """``rr.LineStrips2D(strips, colors=color, radii=radius)``."""
    return {descriptor("LineStrips2D", "strips", "LineStrip2D"): line_strips(np.concatenate(strips),
                                                                            [len(strip) for strip in strips]),
            descriptor("LineStrips2D", "radii", "Radius"): floats([radius]),
            descriptor("LineStrips2D", "colors", "Color"): pa.array([rgba(color)], pa.uint32())}


def labelled_points(positions: np.ndarray, labels: Sequence[str], *, radius: float, color: Sequence[int]) -> Columns:
    """``rr.Points2D(positions, labels=labels, radii=radius, colors=color, show_labels=True)``."""
    return {descriptor("Points2D", "positions", "Position2D"): vec2(positions),
            descriptor("Points2D", "radii", "Radius"): floats([radius]),
            descriptor("Points2D", "colors", "Color"): pa.array([rgba(color)], pa.uint32()),
            descriptor("Points2D", "labels", "Text"): pa.array(list(labels), pa.string()),
            descriptor("Points2D", "show_labels", "ShowLabels"): pa.array([True], pa.bool_())}


def series_lines(names: Sequence[str], colors: Sequence[Sequence[int]] | None = None) -> Columns:
    """``rr.SeriesLines(names=names, colors=colors)``."""
    columns: Columns = {}
    if colors is not None:
        columns[descriptor("SeriesLines", "colors", "Color")] = pa.array([rgba(c) for c in colors], pa.uint32())
    columns[descriptor("SeriesLines", "names", "Name")] = pa.array(list(names), pa.string())
    return columns


# ----------------------------------------------------------------------------- the blueprint

def blueprint_entries(layout: tuple[Any, ...], *, column_shares: Sequence[float],
                      new_id: Any = uuid.uuid4) -> list[tuple[str, Columns]]:
    """The blueprint's ``(entity path, columns)`` in the order ``rrb.Blueprint(...)`` logs them.

    ``layout`` is a tree: ``("horizontal" | "vertical", child, ...)`` for a container and
    ``("view", class, origin, name, contents)`` for a view (``class``: ``"2D"``, ``"3D"`` or
    ``"TimeSeries"``; ``contents``: None for everything under the origin).  The root container
    has ``column_shares``; the blueprint, selection and time panels are collapsed
    (``collapse_panels=True``).  ``new_id`` makes each container's and view's id.
    """
    entries: list[tuple[str, Columns]] = []

    def add(node: tuple[Any, ...], shares: Sequence[float] | None) -> str:
        path_id = new_id()
        if node[0] == "view":
            _, view_class, origin, name, contents = node
            path = f"view/{path_id}"
            entries.append((f"{path}/ViewContents", {
                descriptor("blueprint.ViewContents", "query", "blueprint.QueryExpression"):
                    pa.array([contents or "$origin/**"], pa.string())}))
            entries.append((path, {
                descriptor("blueprint.ViewBlueprint", "class_identifier", "blueprint.ViewClass"):
                    pa.array([view_class], pa.string()),
                descriptor("blueprint.ViewBlueprint", "display_name", "Name"): pa.array([name], pa.string()),
                descriptor("blueprint.ViewBlueprint", "space_origin", "blueprint.ViewOrigin"):
                    pa.array([origin], pa.string())}))
            return path
        kind, *children = node
        child_paths = [add(child, None) for child in children]
        path = f"container/{path_id}"
        columns: Columns = {
            descriptor("blueprint.ContainerBlueprint", "container_kind", "blueprint.ContainerKind"):
                pa.array([HORIZONTAL if kind == "horizontal" else VERTICAL], pa.uint8()),
            descriptor("blueprint.ContainerBlueprint", "contents", "blueprint.IncludedContent"):
                pa.array(child_paths, pa.string())}
        if shares is not None:
            columns[descriptor("blueprint.ContainerBlueprint", "col_shares", "blueprint.ColumnShare")] = \
                pa.array(np.asarray(shares, np.float32))
        entries.append((path, columns))
        return path

    root = add(layout, column_shares)
    root_bytes = uuid.UUID(root.removeprefix("container/")).bytes
    entries.append(("viewport", {
        descriptor("blueprint.ViewportBlueprint", "root_container", "blueprint.RootContainer"):
            pa.FixedSizeListArray.from_arrays(pa.array(np.frombuffer(root_bytes, np.uint8)),
                                              type=pa.list_(pa.field("item", pa.uint8(), nullable=False), 16))}))
    for panel in ("blueprint_panel", "selection_panel"):
        entries.append((panel, {descriptor("blueprint.PanelBlueprint", "state", "blueprint.PanelState"):
                                pa.array([COLLAPSED], pa.uint8())}))
    entries.append(("time_panel", {descriptor("blueprint.TimePanelBlueprint", "state", "blueprint.PanelState"):
                                   pa.array([COLLAPSED], pa.uint8())}))
    return entries
