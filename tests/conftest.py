"""Shared test fixtures: small endoscope-like frames and clips written to ``tmp_path``.

``endoscope_frame(index, size)`` gives frame ``index`` of a short synthetic sequence:
one physically rendered view inside the oral elbow (:func:`sfs.render.render_elbow`,
rendered once per size and cached, ~0.6 s at 160x120) rolled sideways by ``index``
pixels, so consecutive frames differ like a scope sweeping slowly.

``make_clip(frames=..., size=..., fps=...)`` writes those frames as an MJPG ``.avi``
(this OpenCV wheel cannot write H.264) and returns its path.

Under pytest-xdist (the README's test command runs ``-n 2 --dist loadgroup``) each test file runs
whole in one worker, so a module's fixtures and ``functools.cache`` renders are made once, as in a
serial run; files that import another file's cached render share its worker (``SHARED_RENDERS``).
"""

from __future__ import annotations

import functools
import signal
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


def pytest_configure(config: pytest.Config) -> None:
    """Give the tests Ctrl-C at Python's default even when pytest was started with SIGINT ignored.

    A shell without job control starts a background command (``.ci/run &``, ``nohup``) with SIGINT
    ignored, and the command and its children inherit that: the CLI rightly keeps an ignored SIGINT
    ignored, so the tests of its Ctrl-C handling (tests/stream/test_interrupts.py,
    tests/reliability/test_file_safety.py) would fail for the way the suite was started, not for the
    code.  They test a terminal's Ctrl-C; child processes started from here inherit the default.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


#: Test files that use another file's ``functools.cache``-d render, and the group they run in under
#: ``--dist loadgroup``: the torus clips of seeds 9005 and 9006 (tests/nav/test_ray_distance.py,
#: ~20 s of rendering and SFS each) and the swinging elbow video (tests/nav/test_rendered.py).
SHARED_RENDERS = {
    "tests/nav/test_ray_distance.py": "torus-clips",
    "tests/nav/test_depth_point.py": "torus-clips",
    "tests/nav/test_silhouette.py": "torus-clips",
    "tests/nav/test_rendered.py": "swinging-video",
    "tests/nav/test_dark_blend.py": "swinging-video",
}

#: Test files whose tests are spread over the workers one by one: the viewer check, whose tests wait
#: (``SETTLE_S``) in a headless viewer each worker starts for itself.
SPREAD = {"tests/stream/test_viewer.py"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group each test by its file (or its ``SHARED_RENDERS`` group) for ``--dist loadgroup``."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        path = item.path.relative_to(config.rootpath).as_posix()
        if path in SPREAD:
            continue
        item.add_marker(pytest.mark.xdist_group(name=SHARED_RENDERS.get(path, path)))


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
