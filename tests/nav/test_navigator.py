"""Navigator: features + filter -> NavCommand, on analytic depth sequences."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavConfigError, NavInputError, NavTimestampError
from nav.navigator import Navigator
from tests.nav.scenes import NARROW_CAMERA, blank_result, blob_depth, blob_result, depth_result

FRAME_NS = 33_333_333


def test_lumen_up_left_steers_up_left_and_not_forward():
    # Sign convention: up-left of centre is negative x and y; 0.75 off centre is beyond
    # advance_radius 0.5, so forward motion is not allowed.
    # The silhouette's pull (NavConfig.silhouette_pull) off: the blob's region runs into the frame's top edge,
    # which leaves its steep boundary on the lower side, and the pull moves the point to (-0.49, -0.48).
    navigator = Navigator(NavConfig(silhouette_pull=0.0), camera=NARROW_CAMERA)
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
    # The next frame with a lumen is valid at once; forward motion waits advance_settle_frames (3)
    # frames that pass the quality gates, this one included.
    settle = NavConfig().advance_settle_frames
    for k in range(25, 25 + settle):
        command = navigator.update(blob_result(0.2, 0.1), frame=k, timestamp_ns=k * FRAME_NS)
        assert command.valid and not command.coasting and not command.gated
        assert command.advance == (k == 24 + settle)


@pytest.mark.parametrize("settle", [0, 1, 3, 6])
def test_advance_after_a_gated_frame_waits_settle_frames(settle):
    # advance_settle_frames N: after a gated (covered) frame, advance comes back on the N-th
    # consecutive frame that passes the gates (at once for N <= 1); valid comes back at once.
    navigator = Navigator(NavConfig(advance_settle_frames=settle), camera=NARROW_CAMERA)
    before = [navigator.update(blob_result(0.1, 0.0), frame=k, timestamp_ns=k * FRAME_NS) for k in range(10)]
    assert before[-1].advance
    assert not navigator.update(blank_result(), frame=10, timestamp_ns=10 * FRAME_NS).advance
    after = [navigator.update(blob_result(0.1, 0.0), frame=k, timestamp_ns=k * FRAME_NS) for k in range(11, 20)]
    assert all(c.valid for c in after)
    assert [c.advance for c in after] == [n + 1 >= settle for n in range(len(after))]


def test_wall_ahead_gives_low_confidence_and_no_advance():
    # Facing a tilted wall (depth a ramp rising to the right): the deepest tenth is a band
    # along the right edge, not a compact lumen.  Turning toward the deeper side is right,
    # but with confidence < 0.3 (a lumen scores ~1) and never forward.
    _, x = np.mgrid[0:120, 0:160].astype(np.float32)
    wall = x / 159.0
    # The silhouette's pull (NavConfig.silhouette_pull) off: it moves the band's point to 0.75.
    navigator = Navigator(NavConfig(silhouette_pull=0.0), camera=NARROW_CAMERA)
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


def _with_confidence(confidence: float):
    """A centred lumen whose confidence is ``confidence``: the field is saturated outside a disc.

    With a compact lumen agreeing with the side view, confidence = min(1, support / 0.5) (see
    :func:`nav.features.lumen_features`), and the support is the unsaturated share of the field.
    """
    result = blob_result(0.0, 0.0)
    h, w = result.depth.shape
    y, x = np.mgrid[0:h, 0:w]
    inside = (x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2 <= confidence / 2 * h * w / np.pi
    return depth_result(result.depth, result.valid_mask, brightness=np.where(inside, 0.5, 1.0))


def _run(config: NavConfig, confidences: list[float | None]) -> list[NavCommand]:
    # None stands for a lens-covered frame.  The confidence is set by saturating the field, which
    # the over-exposure and covered-lens gates (a flat saturated field has no contrast and a lit
    # darkest tenth; tests/nav/test_quality.py) would reject and the advance rule's saturated
    # ceiling would stop: all are off here.
    navigator = Navigator(dataclasses.replace(config, overexposed_fraction=1.0, overexposed_floor=1.0,
                                              covered_contrast=0.0, advance_max_saturated=1.0),
                          camera=NARROW_CAMERA)
    return [navigator.update(blank_result() if c is None else _with_confidence(c), frame=k, timestamp_ns=k * FRAME_NS)
            for k, c in enumerate(confidences)]


def _flips(values: list[bool]) -> int:
    return sum(a != b for a, b in itertools.pairwise(values))


@pytest.mark.parametrize("confidence", [0.15, 0.3, 0.8])
def test_partly_saturated_field_sets_the_confidence(confidence):
    # The lever the hysteresis tests below use: within 0.01 of the intended confidence.
    command = _run(NavConfig(), [confidence])[0]
    assert command.confidence == pytest.approx(confidence, abs=0.01)


def test_confidence_hovering_at_min_confidence_does_not_chatter():
    # After a confident start, the confidence alternates 0.15 / 0.25 about min_confidence 0.2:
    # a plain threshold (margin 0) flips valid on every frame; the default band 0.1..0.3 keeps
    # the measurement in use throughout.
    confidences = [0.8] * 5 + [0.15, 0.25] * 10
    plain = _run(NavConfig(confidence_margin=0.0), confidences)
    banded = _run(NavConfig(), confidences)
    assert _flips([c.valid for c in plain]) == 20
    assert all(c.valid and not c.coasting for c in banded)


def test_confidence_hovering_at_advance_confidence_does_not_chatter():
    # 0.35 / 0.45 about advance_confidence 0.4: advance flips on every frame with margin 0;
    # with the default band (on at 0.5, off below 0.4, a hard floor) it stops on the first
    # 0.35 and stays stopped, as 0.45 never reaches 0.5.
    confidences = [0.8] * 5 + [0.35, 0.45] * 10
    plain = _run(NavConfig(confidence_margin=0.0), confidences)
    banded = _run(NavConfig(), confidences)
    assert _flips([c.advance for c in plain[4:]]) == 20
    assert all(c.advance for c in banded[1:5]) and not any(c.advance for c in banded[5:])


def test_advance_never_runs_below_advance_confidence():
    # Confidence drifting down from 0.8 to 0.2: advance holds to the last frame at or above
    # advance_confidence (0.4) and no further, whatever the margin.
    confidences = [0.8] * 5 + list(np.linspace(0.8, 0.2, 25))
    for margin in (0.0, 0.1, 0.3):
        commands = _run(NavConfig(confidence_margin=margin), confidences)
        assert all(c.confidence >= 0.4 - 0.01 for c in commands if c.advance)
        assert any(c.advance for c in commands[5:])


def test_acquisition_needs_min_confidence_plus_margin():
    # From the start (or after a loss) a frame is valid from min_confidence + margin = 0.3 on.
    commands = _run(NavConfig(), [0.25, 0.25, 0.35, 0.25])
    assert [c.valid for c in commands] == [False, False, True, True]


@pytest.mark.parametrize("margin", [0.0, 0.1, 0.3])
def test_loss_of_the_lumen_stops_on_its_first_frame(margin):
    # Lens covered: valid and advance drop on the blank frame itself, whatever the margin, and
    # come back on the next confident one (the filter kept its state) when no settling is asked
    # (advance_settle_frames 0; its own test above).
    commands = _run(NavConfig(confidence_margin=margin, advance_settle_frames=0), [0.8] * 5 + [None, 0.9])
    assert [(c.valid, c.advance) for c in commands[4:]] == [(True, True), (False, False), (True, True)]


def test_falling_below_advance_confidence_stops_on_that_frame():
    # 0.35 < advance_confidence = 0.4: no advance from that frame on, while the measurement
    # stays in use (0.35 > min_confidence - margin = 0.1).
    commands = _run(NavConfig(), [0.8] * 5 + [0.35, 0.35])
    assert [(c.valid, c.advance) for c in commands[4:]] == [(True, True), (True, False), (True, False)]


def test_low_confidence_measurements_still_steer_but_are_not_valid():
    # A drifting lumen with a rival nearly as deep (0.9 of its depth): the margin keeps the
    # confidence near 0.35, under min_confidence 0.5 + margin 0.1 to acquire.  The command is never
    # valid nor advances, but the filter follows the lumen, so that the steering is on it when the
    # confidence returns, not on a stale prediction.
    config = NavConfig(min_confidence=0.5, confidence_margin=0.1, advance_confidence=0.6)
    navigator = Navigator(config, camera=NARROW_CAMERA)
    positions = [(-0.5 + 0.03 * k, -0.4 + 0.02 * k) for k in range(16)]
    commands = []
    for k, (x, y) in enumerate(positions):
        depth = np.maximum(blob_depth(x, y, sigma=0.15), 0.9 * blob_depth(0.5, 0.5, sigma=0.15))
        commands.append(navigator.update(depth_result(depth, np.ones(depth.shape, bool)), frame=k,
                                         timestamp_ns=k * FRAME_NS))
    assert all(c.confidence < 0.4 and not c.valid and not c.advance for c in commands)
    assert {c.reason for c in commands} == {"low_confidence"}
    last = commands[-1]
    assert not last.coasting
    assert last.steer_x == pytest.approx(positions[-1][0], abs=0.03)
    assert last.steer_y == pytest.approx(positions[-1][1], abs=0.03)
