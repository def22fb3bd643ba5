"""NavStage: the Stage protocol around the Navigator."""

from __future__ import annotations

import numpy as np
import pytest

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavInputError
from stream.frame import Frame
from stream.nav_stage import NavStage
from stream.stage import Stage
from tests.nav.scenes import NARROW_CAMERA, blob_result


def _frame(index: int, depth=None) -> Frame:
    return Frame(index=index, timestamp_ns=index * 33_333_333, image=np.zeros((120, 160), np.uint8),
                 source="test://", depth=depth)


def test_is_a_stage_named_nav():
    stage = NavStage(NavConfig())
    assert isinstance(stage, Stage) and stage.name == "nav"


def test_adds_the_command_and_leaves_the_input_frame_alone():
    stage = NavStage(NavConfig(), camera=NARROW_CAMERA)
    frame = _frame(7, blob_result(-0.3, 0.2))
    out = stage.process(frame)
    assert frame.nav is None
    assert isinstance(out.nav, NavCommand)
    assert out.nav.frame == 7 and out.nav.timestamp_ns == frame.timestamp_ns
    assert out.depth is frame.depth and out.image is frame.image
    assert out.nav.lumen_x == pytest.approx(-0.3, abs=0.02)
    stage.close()
    stage.close()


def test_frames_share_one_filter():
    stage = NavStage(NavConfig())
    commands = [stage.process(_frame(k, blob_result(0.1, 0.1))).nav for k in range(3)]
    assert np.isnan(commands[0].innovation_nis) and np.isfinite(commands[2].innovation_nis)


def test_frame_without_depth_says_run_sfs_first():
    with pytest.raises(NavInputError, match="SFS stage must run before"):
        NavStage(NavConfig()).process(_frame(0))
