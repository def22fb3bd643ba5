"""Golden replays need bit-reproducible depth: the same image must give the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


@pytest.mark.parametrize("model", ["paper", "inverse-sqrt", "near-light"])
def test_repeated_runs_are_bit_identical(model: str) -> None:
    image = render_elbow(ElbowScene(), EndoscopeCamera(width=160, height=120), TipPose(s_mm=20.0), seed=3).image
    estimator = DepthEstimator(SFSConfig(model=model))
    first = estimator(image).depth
    for _ in range(4):
        # A fresh copy each time: a different buffer address is what exposed the SIMD
        # alignment dependence of cv2.magnitude.
        again = estimator(np.array(image, copy=True)).depth
        assert np.array_equal(first, again, equal_nan=True)
