"""``Frame.with_`` copies every field (it names them instead of ``dataclasses.replace``'s walk)."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import numpy as np
import pytest

from stream.frame import Frame


def _distinct_frame() -> Frame:
    values = {"index": 3, "timestamp_ns": 5, "image": np.zeros((2, 2, 3), np.uint8), "source": "s", "capture_ns": 7,
              "depth": object(), "nav": object(), "timings_ns": MappingProxyType({"sfs": 1}), "camera_jpeg": b"j"}
    assert set(values) == {f.name for f in dataclasses.fields(Frame)}, "a field was added: name it in Frame.with_"
    return Frame(**values)


def test_with_keeps_every_field_and_applies_the_changes():
    frame = _distinct_frame()
    for f in dataclasses.fields(Frame):
        copy = frame.with_()
        assert getattr(copy, f.name) is getattr(frame, f.name), f.name
        changed = frame.with_(**{f.name: "changed"})
        assert getattr(changed, f.name) == "changed"
        assert changed == dataclasses.replace(frame, **{f.name: "changed"})


def test_with_rejects_an_unknown_name_as_replace_does():
    with pytest.raises(TypeError):
        _distinct_frame().with_(colour=1)


def test_with_timing_adds_to_the_timings():
    frame = _distinct_frame().with_timing("nav", 9.0)
    assert dict(frame.timings_ns) == {"sfs": 1, "nav": 9} and frame.camera_jpeg == b"j"
