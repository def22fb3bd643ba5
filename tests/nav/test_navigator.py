"""Navigator: features + filter -> NavCommand, on analytic depth sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavConfigError, NavInputError, NavTimestampError
from nav.navigator import Navigator
from tests.nav.scenes import NARROW_CAMERA, blank_result, blob_result, depth_result

FRAME_NS = 33_333_333


def test_lumen_up_left_steers_up_left_and_not_forward():
    # Sign convention: up-left of centre is negative x and y; 0.75 off centre is beyond
    # advance_radius 0.5, so forward motion is not allowed.
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    for k in range(10):
        command = navigator.update(blob_result(-0.5, -0.55), frame=k, timestamp_ns=k * FRAME_NS)
    assert command.valid and command.steer_x < 0 and command.steer_y < 0
    assert command.steer_x == pytest.approx(-0.5, abs=0.03) and command.steer_y == pytest.approx(-0.55, abs=0.03)
    assert not command.advance


def test_centred_lumen_allows_advance():
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    commands = [navigator.update(blob_result(0.1, -0.05), frame=k, timestamp_ns=k * FRAME_NS) for k in range(5)]
    assert all(c.advance for c in commands[1:])
    assert math.hypot(commands[-1].steer_x, commands[-1].steer_y) < 0.2


def test_moving_lumen_is_followed():
    # The lumen drifts right at 0.45 /s; the smoothed steering point stays within 0.03.
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    for k in range(60):
        x = -0.4 + 0.45 * k / 30
        command = navigator.update(blob_result(x, 0.2), frame=k, timestamp_ns=k * FRAME_NS)
        assert not command.gated
    assert command.steer_x == pytest.approx(x, abs=0.03)


def test_blank_frames_coast_then_recover():
    # Lens covered for 5 frames: no measurement (valid=False), the filter coasts on its last
    # state, forward motion stops; the next frame with a lumen is accepted again.
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    for k in range(20):
        navigator.update(blob_result(0.2, 0.1), frame=k, timestamp_ns=k * FRAME_NS)
    for k in range(20, 25):
        command = navigator.update(blank_result(), frame=k, timestamp_ns=k * FRAME_NS)
        assert not command.valid and command.coasting and not command.advance
        assert math.isnan(command.lumen_x) and math.isnan(command.innovation_nis)
        assert command.steer_x == pytest.approx(0.2, abs=0.03)
        assert command.support == 0.0
    command = navigator.update(blob_result(0.2, 0.1), frame=25, timestamp_ns=25 * FRAME_NS)
    assert command.valid and not command.coasting and not command.gated and command.advance


def test_wall_ahead_gives_low_confidence_and_no_advance():
    # Facing a tilted wall (depth a ramp rising to the right): the deepest tenth is a band
    # along the right edge, not a compact lumen.  Turning toward the deeper side is right,
    # but with confidence < 0.3 (a lumen scores ~1) and never forward.
    _, x = np.mgrid[0:120, 0:160].astype(np.float32)
    wall = x / 159.0
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    command = navigator.update(depth_result(wall, np.ones(wall.shape, bool)), frame=0, timestamp_ns=0)
    assert command.confidence < 0.3
    assert command.lumen_x > 0.8 and not command.advance


def test_saturated_frame_is_not_steered_by():
    result = blob_result(0.0, 0.0)
    saturated = depth_result(result.depth, result.valid_mask, brightness=np.ones(result.depth.shape))
    command = Navigator(NavConfig(), camera=NARROW_CAMERA).update(saturated, frame=0, timestamp_ns=0)
    assert not command.valid and not command.advance and math.isnan(command.steer_x)


def test_bend_is_read_from_the_side_view():
    # A wide deep region low in the image tilts the per-row medians: slope > 0, bend +1.
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    command = navigator.update(blob_result(0.0, 0.6, sigma=0.7), frame=0, timestamp_ns=0)
    assert command.slope > NavConfig().bend_slope and command.bend == 1


def test_command_serializes_without_nan():
    command = Navigator(NavConfig(), camera=NARROW_CAMERA).update(blank_result(), frame=3, timestamp_ns=99)
    assert isinstance(command, NavCommand)
    payload = command.to_json_dict()
    assert payload["frame"] == 3 and payload["steer_x"] is None and payload["valid"] is False


def test_rejects_non_increasing_timestamps():
    navigator = Navigator(NavConfig(), camera=NARROW_CAMERA)
    navigator.update(blob_result(0.0, 0.0), frame=0, timestamp_ns=FRAME_NS)
    with pytest.raises(NavTimestampError):
        navigator.update(blob_result(0.0, 0.0), frame=1, timestamp_ns=FRAME_NS)


def test_rejects_non_integer_frame():
    with pytest.raises(NavInputError, match="frame"):
        Navigator(NavConfig(), camera=NARROW_CAMERA).update(blob_result(0.0, 0.0), frame=1.0, timestamp_ns=0)


def test_rejects_wrong_camera_type():
    with pytest.raises(NavConfigError, match="CameraConfig"):
        Navigator(NavConfig(), camera={"hfov_deg": 90.0})


def test_rejects_wrong_config_type():
    with pytest.raises(NavConfigError, match="NavConfig"):
        Navigator({"gate_chi2": 10.0})
