"""`saturated_spots=False` reproduces the paper's highlight rule alone; True adds large spots."""

from __future__ import annotations

import numpy as np

from sfs.config import CameraConfig, PreprocessConfig
from sfs.preprocess import highlight_mask, highlight_window_px, preprocess, saturated_spot_mask
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


def _wet_frame() -> np.ndarray:
    camera = EndoscopeCamera(width=320, height=240, color=False)
    return render_elbow(ElbowScene(), camera, TipPose(s_mm=15.0), highlights=6, seed=7).image


def test_paper_rule_alone_when_the_saturation_step_is_off() -> None:
    image = _wet_frame()
    config = PreprocessConfig(saturated_spots=False)
    pre = preprocess(image, config, CameraConfig())
    gray8 = np.round(image.astype(np.float32)).astype(np.uint8)
    window = highlight_window_px(config, CameraConfig().pinhole(*image.shape[:2])[0])
    expected = highlight_mask(gray8, pre.valid_mask, window=window, k=config.highlight_k)
    assert np.array_equal(pre.highlight_mask, expected)


def test_saturation_step_flags_spots_the_window_rule_misses() -> None:
    image = _wet_frame()
    paper = preprocess(image, PreprocessConfig(saturated_spots=False), CameraConfig())
    both = preprocess(image, PreprocessConfig(), CameraConfig())
    spots = saturated_spot_mask(image, both.valid_mask)
    assert spots.any()
    # Every saturated spot pixel is flagged with the step on, and the step adds pixels
    # the window rule alone left (spots wider than half the 15 px window).
    assert both.highlight_mask[spots].all()
    assert (spots & ~paper.highlight_mask).sum() > 0
