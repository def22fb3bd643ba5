"""The SFS stage: depth added to each frame, at whatever size each frame comes."""

from __future__ import annotations

import numpy as np

from sfs.config import SFSConfig
from stream.frame import Frame
from stream.sfs_stage import SFSStage
from tests.conftest import endoscope_frame


def frame(k: int, size: tuple[int, int] = (160, 120)) -> Frame:
    return Frame(index=k, timestamp_ns=k * 33_000_000, image=endoscope_frame(k, size), source="test")


def test_adds_normalized_depth_and_leaves_the_input_frame_alone() -> None:
    stage = SFSStage(SFSConfig())
    original = frame(0)
    result = stage.process(original)
    stage.close()
    assert original.depth is None  # frames are immutable: the stage returned a new one
    assert result.index == original.index and result.image is original.image
    depth = result.depth.depth
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    valid = depth[np.isfinite(depth)]
    assert valid.size > 0.5 * depth.size and valid.min() >= 0.0 and valid.max() <= 1.0
    assert stage.name == "sfs"


def test_a_change_of_image_size_mid_stream_is_estimated_at_the_new_size() -> None:
    stage = SFSStage(SFSConfig())
    outputs = [stage.process(frame(k)) for k in range(3)]
    resized = stage.process(frame(3, size=(80, 60)))  # a camera reopened at another resolution
    assert all(out.depth.depth.shape == (120, 160) for out in outputs)
    assert resized.depth.depth.shape == (60, 80)


def test_an_unreadable_frame_names_the_frame_and_one_fix() -> None:
    import pytest

    from stream.errors import SourceError
    stage = SFSStage(SFSConfig())
    cases = {"NaN": (np.full((120, 160), np.nan), "pass a finite image in [0, 1]"),
             "bool": (np.ones((120, 160), bool), "pass 8- or 16-bit gray or colour images of at least 8x8 pixels")}
    for image, fix in cases.values():
        with pytest.raises(SourceError) as raised:
            stage.process(Frame(index=3, timestamp_ns=0, image=image, source="api"))
        message = str(raised.value)
        assert message.startswith("'api' frame 3: ") and message.endswith(fix) and message.count("; pass ") == 1
    stage.close()
