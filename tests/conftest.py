"""Shared test fixtures: small endoscope-like frames and clips written to ``tmp_path``.

``endoscope_frame(index, size)`` gives frame ``index`` of a short synthetic sequence:
one physically rendered view inside the oral elbow (:func:`sfs.render.render_elbow`,
rendered once per size and cached, ~0.6 s at 160x120) rolled sideways by ``index``
pixels, so consecutive frames differ like a scope sweeping slowly.

``make_clip(frames=..., size=..., fps=...)`` writes those frames as an MJPG ``.avi``
(this OpenCV wheel cannot write H.264) and returns its path.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


@functools.cache
def _elbow_view(width: int, height: int) -> np.ndarray:
    camera = EndoscopeCamera(width=width, height=height)
    return render_elbow(ElbowScene(), camera, TipPose(s_mm=10.0), seed=0).image


def endoscope_frame(index: int, size: tuple[int, int] = (160, 120)) -> np.ndarray:
    """Frame ``index`` of the synthetic sequence: (H, W, 3) uint8 BGR for ``size = (W, H)``."""
    return np.roll(_elbow_view(*size), index, axis=1)


@pytest.fixture
def make_clip(tmp_path: Path) -> Callable[..., Path]:
    """Factory writing ``endoscope_frame`` 0..frames-1 as an MJPG .avi in ``tmp_path``.

    Call as ``make_clip(frames=12, size=(160, 120), fps=20.0, name="clip.avi")``.
    """
    def make(frames: int = 12, size: tuple[int, int] = (160, 120), fps: float = 20.0,
             name: str = "clip.avi") -> Path:
        path = tmp_path / name
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
        assert writer.isOpened(), f"OpenCV cannot write MJPG to {path}"
        for index in range(frames):
            writer.write(endoscope_frame(index, size))
        writer.release()
        return path

    return make
