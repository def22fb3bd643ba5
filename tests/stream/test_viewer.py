"""The real Rerun viewer, headless, shows every recording's .rrd without a view error (opt-in: ``-m viewer``).

Each bundled recording (``recordings/*.mcap``) and one run where navigation is never valid
(frames too dark to shade: no steering point on any frame) go through the ``oralstream``
command to an .rrd, which a headless viewer (``rerun.experimental.ViewerClient``, a software
Vulkan renderer such as Mesa's lavapipe) opens.  A view reports what it failed to visualize
the last time it was drawn, so each file is drawn (a screenshot) before ``get_state()`` is
read: every view of the blueprint must be visible and report nothing.  Without a Vulkan
driver the tests skip (``apt-get install -y mesa-vulkan-drivers`` provides one).
``ORALSTREAM_VIEWER_SHOTS=DIR`` keeps the screenshots.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.viewer

REPO = Path(__file__).resolve().parents[2]
RERUN = Path(sys.executable).parent / "rerun"
RECORDINGS = sorted((REPO / "recordings").glob("*.mcap"))
#: Seconds a software renderer needs after ``open()`` before its first frame can be captured.
SETTLE_S = 15.0
#: Where Vulkan drivers register themselves (the loader's search path).
VULKAN_ICD_DIRS = (Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d"))
#: The blueprint's views (stream/sinks/rerun_child.py, ``BLUEPRINT``).
VIEWS = 7


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def viewer() -> Iterator[object]:
    if not any(folder.is_dir() and any(folder.glob("*.json")) for folder in VULKAN_ICD_DIRS):
        pytest.skip("no Vulkan driver for a headless viewer; apt-get install -y mesa-vulkan-drivers")
    import rerun.experimental as rx

    try:
        client = rx.ViewerClient.spawn(headless=True, executable_path=str(RERUN), port=_free_port(),
                                       hide_welcome_screen=True)
    except (RuntimeError, TimeoutError, OSError) as exc:
        pytest.skip(f"the headless Rerun viewer did not start: {exc}")
    try:
        yield client
    finally:
        client.quit()


def record(source: Path, rrd: Path) -> None:
    """Run the ``oralstream`` command on ``source`` with the Rerun sink saving to ``rrd``."""
    done = subprocess.run([sys.executable, "-m", "stream", "--source", str(source), "--pace", "asap", "--headless",
                           "--rrd", str(rrd), "--quiet"], cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr


def view_errors(viewer, rrd: Path, shot: Path) -> list[str]:
    """Open ``rrd``, draw it, and list ``"view: severity: summary"`` for every view that reported a problem."""
    viewer.open(str(rrd))
    deadline = time.monotonic() + 60.0
    while viewer.get_state().loading and time.monotonic() < deadline:
        time.sleep(0.5)
    time.sleep(SETTLE_S)
    for attempt in range(3):
        try:
            shot.write_bytes(viewer.take_screenshot(max_size=1280))
            break
        except TimeoutError:
            if attempt == 2:
                raise
    state = viewer.get_state()
    viewer.close("all")
    views = [view for view in state.views if view.visible]
    assert len(views) == VIEWS, [view.name for view in state.views]
    return [f"{view.name}: {report.severity}: {report.summary}" for view in views for report in view.reports]


def _shot_path(tmp_path: Path, name: str) -> Path:
    folder = Path(os.environ.get("ORALSTREAM_VIEWER_SHOTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}.png"


@pytest.mark.parametrize("recording", RECORDINGS, ids=[path.stem for path in RECORDINGS])
def test_each_recording_shows_without_view_errors(viewer, recording: Path, tmp_path: Path) -> None:
    rrd = tmp_path / f"{recording.stem}.rrd"
    record(recording, rrd)
    assert view_errors(viewer, rrd, _shot_path(tmp_path, recording.stem)) == []


def test_a_run_where_navigation_is_never_valid_shows_without_view_errors(viewer, tmp_path: Path) -> None:
    """Frames too dark to shade: no command is ever valid, so no steering arrow is ever logged."""
    frames = tmp_path / "dark"
    frames.mkdir()
    for index in range(12):
        cv2.imwrite(str(frames / f"{index:03d}.png"), np.full((240, 320, 3), 3, np.uint8))
    rrd = tmp_path / "dark.rrd"
    record(frames, rrd)
    assert view_errors(viewer, rrd, _shot_path(tmp_path, "never_valid")) == []
