"""The SFS stage: depth added to each frame, the previous result reused as prior, reset on a size change."""

from __future__ import annotations

import numpy as np

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from stream import sfs_stage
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


def test_previous_result_is_the_prior_until_the_size_changes(monkeypatch) -> None:
    priors = []

    class SpyEstimator(DepthEstimator):
        def __call__(self, image, *, prior=None):
            priors.append(prior)
            return super().__call__(image, prior=prior)

    monkeypatch.setattr(sfs_stage, "DepthEstimator", SpyEstimator)
    stage = SFSStage(SFSConfig())
    outputs = [stage.process(frame(k)) for k in range(3)]
    resized = stage.process(frame(3, size=(80, 60)))  # a camera reopened at another resolution
    assert priors[0] is None
    assert priors[1] is outputs[0].depth and priors[2] is outputs[1].depth
    assert priors[3] is None and resized.depth.depth.shape == (60, 80)
