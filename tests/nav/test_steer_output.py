"""The steering command after the filter: it does not carry a swing past its end (``NavConfig.steer_no_overshoot``),
does not follow a one-frame switch between candidate regions (``NavConfig.switch_hold``) and damps the measured
point's wobble on a steady view (``NavConfig.steer_smoothing``).

The swing:

Rendered oral-elbow frames (sfs.render, the true lumen direction known): the tip holds, swings its
yaw by 30 degrees over 2 frames and holds again.  The constant-velocity filter, raised to its largest
process noise by the swing, carries the swing's velocity past the frame the lumen stopped at; the
command then swings past where the lumen is, and back.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

CAMERA = EndoscopeCamera(width=160, height=120)
FRAME_NS = 33_333_333
#: Frames before the swing, of the swing, and after it.
HOLD, SWING, AFTER = 8, 2, 10
SWING_DEG = 30.0


def _ray(x: float, y: float) -> np.ndarray:
    fx, fy, _, _ = CAMERA.intrinsics
    v = np.array([x * CAMERA.width / (2 * fx), y * CAMERA.height / (2 * fy), 1.0])
    return v / np.linalg.norm(v)


def _yaw_deg(ray: np.ndarray) -> float:
    return math.degrees(math.atan2(ray[0], ray[2]))


@functools.cache
def _swing_clip():
    yaws = [0.0] * HOLD + [SWING_DEG * (k + 1) / SWING for k in range(SWING)] + [SWING_DEG] * AFTER
    scene = ElbowScene(albedo_variation=0.2)
    return [render_elbow(scene, CAMERA, TipPose(s_mm=12.0, yaw_deg=-15.0 + yaw), highlights=3, seed=k)
            for k, yaw in enumerate(yaws)]


def _run(config: NavConfig):
    estimator = DepthEstimator(SFSConfig())
    navigator = Navigator(config)
    commands = [navigator.update(estimator(r.image), frame=k, timestamp_ns=k * FRAME_NS)
                for k, r in enumerate(_swing_clip())]
    truth = [_yaw_deg(np.asarray(r.lumen_dir)) for r in _swing_clip()]
    steer = [_yaw_deg(_ray(c.steer_x, c.steer_y)) for c in commands]
    raw = [_yaw_deg(_ray(c.lumen_x, c.lumen_y)) for c in commands]
    return commands, truth, steer, raw


def test_the_swing_is_rendered_as_intended():
    # The truth swings (the lumen moves in the image against the tip's yaw) and holds after it.
    _, truth, _, _ = _run(NavConfig())
    end = HOLD + SWING
    assert abs(truth[end - 1] - truth[HOLD - 1]) > 0.5 * SWING_DEG
    assert max(truth[end - 1:]) - min(truth[end - 1:]) < 1.0


@pytest.mark.parametrize("no_overshoot", [True, False])
def test_command_does_not_swing_past_the_lumen(no_overshoot):
    # After the swing, how far the command's yaw goes past the true lumen's, in the swing's direction, is
    # no more than the raw lumen point's (+0.5 deg): the command may lag the measurement, never lead it.
    # Measured: the filter alone (False, before round 9) goes 0.8 deg past the lumen (its yaw -15.7, -15.8,
    # then back, the truth -15.0) where the raw point stops 1.3 deg short of it; the rule stops 1.4 short.
    commands, truth, steer, raw = _run(NavConfig(steer_no_overshoot=no_overshoot))
    assert all(c.valid for c in commands[HOLD - 2:])
    end = HOLD + SWING
    sign = math.copysign(1.0, truth[end - 1] - truth[HOLD - 1])
    past_steer = max(sign * (s - t) for s, t in zip(steer[end - 1:], truth[end - 1:], strict=True))
    past_raw = max(sign * (r - t) for r, t in zip(raw[end - 1:], truth[end - 1:], strict=True))
    if no_overshoot:
        assert past_steer <= past_raw + 0.5
    else:
        # The reason for the rule: without it the filter's position does swing past the lumen.
        assert past_steer > past_raw + 1.5


def test_the_filter_state_is_kept():
    # The rule shapes the command only: the filter's state, whose prediction feeds the region choice, is the
    # same with and without it, so the raw lumen points are the same frame for frame.
    a = _run(NavConfig())[0]
    b = _run(NavConfig(steer_no_overshoot=False))[0]
    assert [(c.lumen_x, c.lumen_y) for c in a] == [(c.lumen_x, c.lumen_y) for c in b]
    assert [(c.innovation_nis, c.gated) for c in a] == [(c.innovation_nis, c.gated) for c in b]


def test_the_command_stays_between_the_last_one_and_the_measurement():
    # The invariant itself, on every frame whose measurement the filter took.
    commands = _run(NavConfig())[0]
    for previous, command in itertools.pairwise(commands):
        if command.coasting:
            continue
        for last, steer, lumen in ((previous.steer_x, command.steer_x, command.lumen_x),
                                   (previous.steer_y, command.steer_y, command.lumen_y)):
            assert min(last, lumen) - 1e-12 <= steer <= max(last, lumen) + 1e-12


def test_settings_validated():
    assert NavConfig().steer_smoothing == 0.0
    with pytest.raises(Exception, match="steer_smoothing"):
        NavConfig(steer_smoothing=-1.0)
    with pytest.raises(Exception, match="steer_smoothing_floor"):
        NavConfig(steer_smoothing_floor=1.5)
    with pytest.raises(Exception, match="switch_hold"):
        NavConfig(switch_hold=-0.1)
    with pytest.raises(Exception, match="steer_no_overshoot"):
        dataclasses.replace(NavConfig(), steer_no_overshoot=1)


#: The switch: a near-black disc (a dark instrument's end, a shadow) on one frame, 0.47 of the half image from the
#: lumen on a path that otherwise sways by 2 degrees; the region choice takes the disc on that frame, the lumen's
#: region its runner-up.
LEAP, N_SWITCH = 10, 14


@functools.cache
def _switch_clip():
    scene = ElbowScene(albedo_variation=0.2)
    renderings = [render_elbow(scene, CAMERA, TipPose(s_mm=12.0, yaw_deg=-40.0 + 2.0 * math.sin(k / 3)), highlights=3,
                               seed=k) for k in range(N_SWITCH)]
    images = []
    for k, r in enumerate(renderings):
        image = r.image.copy()
        if k == LEAP:
            h, w = image.shape[:2]
            yy, xx = np.mgrid[0:h, 0:w]
            image[(xx - 1.3 * w / 2) ** 2 + (yy - 1.55 * h / 2) ** 2 < (0.2 * h / 2) ** 2] = 2
        images.append(image)
    return renderings, images


def _run_switch(config: NavConfig):
    renderings, images = _switch_clip()
    estimator = DepthEstimator(SFSConfig())
    navigator = Navigator(config)
    commands = [navigator.update(estimator(image), frame=k, timestamp_ns=k * FRAME_NS)
                for k, image in enumerate(images)]
    truth = [np.asarray(r.lumen_dir) for r in renderings]
    return commands, truth


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a @ b, -1.0, 1.0))))


def _excess(commands, truth, frames) -> float:
    """The command's change beyond the true lumen's (bench_nav's excess jitter), summed over ``frames``."""
    rays = [_ray(c.steer_x, c.steer_y) for c in commands]
    return sum(max(0.0, _angle_deg(rays[k], rays[k - 1]) - _angle_deg(truth[k], truth[k - 1])) for k in frames)


@pytest.mark.parametrize("hold", [0.1, 0.0])
def test_command_holds_on_a_one_frame_switch_between_regions(hold):
    # On the switch frame the raw point leaps onto the disc (over 0.3 of the half image; more than 5 deg further
    # from the lumen) and the runner-up is where the lumen's point was; the frame after, the lumen is chosen again.
    # Held, the command barely moves over the two frames; followed (0, before round 9), it swings 13 deg toward
    # the disc and back.  Measured: excess 0.0 deg held, 26.1 deg followed; the command's error on the switch
    # frame 15.2 deg held, 18.8 followed, 14.7 the frame before.
    commands, truth = _run_switch(NavConfig(switch_hold=hold))
    before, leap, after = commands[LEAP - 1], commands[LEAP], commands[LEAP + 1]
    assert all(c.valid for c in commands[LEAP - 3:])
    assert math.hypot(leap.lumen_x - before.lumen_x, leap.lumen_y - before.lumen_y) > 0.3
    assert math.hypot(leap.runner_up_x - before.lumen_x, leap.runner_up_y - before.lumen_y) <= 0.1
    assert math.hypot(after.lumen_x - before.lumen_x, after.lumen_y - before.lumen_y) < 0.05
    error = [_angle_deg(_ray(c.steer_x, c.steer_y), t) for c, t in zip(commands, truth, strict=True)]
    raw_error = [_angle_deg(_ray(c.lumen_x, c.lumen_y), t) for c, t in zip(commands, truth, strict=True)]
    assert raw_error[LEAP] > raw_error[LEAP - 1] + 5.0
    excess = _excess(commands, truth, (LEAP, LEAP + 1))
    if hold:
        assert excess < 2.0
        assert error[LEAP] < error[LEAP - 1] + 1.5
    else:
        assert excess > 5.0
        assert error[LEAP] > error[LEAP - 1] + 3.0


#: The steady view: the tip held at one place but for a small sway (0.3 mm, 1.5 deg of yaw), the wet highlights
#: and the sensor noise drawn anew each frame.
N_STEADY = 20


@functools.cache
def _steady_clip():
    scene = ElbowScene(albedo_variation=0.2)
    return [render_elbow(scene, CAMERA, TipPose(s_mm=12.0, offset_mm=(0.3 * math.sin(k / 2.0), 0.0),
                                                yaw_deg=-15.0 + 1.5 * math.sin(k / 3.0)), highlights=3, seed=k)
            for k in range(N_STEADY)]


def _run_steady(config: NavConfig):
    estimator = DepthEstimator(SFSConfig())
    navigator = Navigator(config)
    commands = [navigator.update(estimator(r.image), frame=k, timestamp_ns=k * FRAME_NS)
                for k, r in enumerate(_steady_clip())]
    return commands, [np.asarray(r.lumen_dir) for r in _steady_clip()]


def test_command_wobble_is_damped_on_a_steady_view():
    # The measured point wobbles by a few hundredths of the half image from frame to frame (the highlights move,
    # the noise is new); the command moves by less than it, the true lumen's own motion aside, without moving off
    # the lumen.  Measured (frames 3-19): excess 0.65 deg with the smoothing, 2.12 without it (0, before round
    # 12 and after it, the default), the raw point 3.63; median error 6.55 against 6.47 deg.
    frames = range(3, N_STEADY)
    smoothed, truth = _run_steady(NavConfig(steer_smoothing=0.5))
    followed, _ = _run_steady(NavConfig(steer_smoothing=0.0))
    assert all(c.valid for c in smoothed[3:])
    excess_smoothed = _excess(smoothed, truth, frames)
    excess_followed = _excess(followed, truth, frames)
    assert excess_smoothed < 0.5 * excess_followed

    def median_error(commands):
        return float(np.median([_angle_deg(_ray(c.steer_x, c.steer_y), truth[k]) for k, c in enumerate(commands)
                                if k in frames]))

    assert median_error(smoothed) < median_error(followed) + 0.5


def test_smoothing_follows_a_swing_at_once():
    # A swing is a step far beyond the measurement's noise: followed on its frames, not damped into a lag.  From
    # the frame after the swing the command is within 1.5 deg of the raw point (measured: -11.7 on the swing's last
    # frame, then -14.0, -14.1, -14.2 against the raw point's -14.9, -14.6, -14.4, -14.5 and the truth's -15.0).
    _, truth, steer, raw = _run(NavConfig(steer_smoothing=0.5))
    end = HOLD + SWING
    assert abs(steer[end - 1] - truth[end - 1]) < abs(steer[HOLD - 1] - truth[end - 1]) * 0.3
    assert all(abs(s - r) < 1.5 for s, r in zip(steer[end:], raw[end:], strict=True))
