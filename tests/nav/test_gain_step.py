"""The gain-step gate (NavConfig.gain_step): a whole brightness distribution lifted at once is over-exposure.

The frames are a dimly lit rendered elbow (weak light next to the lens, a wide beam, a narrow field of
view, as the rendered family fresh5 of benchmarks/bench_nav.py) with a black blade shadow over a large
arc of the rim and a near-black instrument laid on (sfs.render.occlude).  At gain x6 the walls are lifted
into the grey while the occluders keep the darkest tenth black and under half the field saturates,
and the colour-clipped share rises by less than exposure_jump: neither saturation rule nor the
exposure-jump rule sees it.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, ToolBar, occlude, render_elbow
from tests.nav.scenes import FRAME_NS, navigate, result_quality

HFOV_DEG = 55.0
SCENE = ElbowScene(semi_axes_mm=(15.0, 8.7), bend_radius_mm=50.0, bend_angle_deg=34.0, bend_direction_deg=120.0,
                   albedo=0.67, albedo_variation=0.75, albedo_seed=7)
POSE = TipPose(s_mm=20.0, yaw_deg=8.0, pitch_deg=5.0)
OCCLUDERS = (RimShadow(angle_deg=180.0, span_deg=180.0, depth=0.42, darkness=0.02),
             ToolBar(angle_deg=20.0, length=1.1, width=0.3, darkness=0.05, highlight=240.0))


@functools.cache
def _result(gain: float) -> DepthResult:
    camera = EndoscopeCamera(width=160, height=120, hfov_deg=HFOV_DEG, light_offset_mm=(0.3, 0.2),
                             beam_sigma_deg=85.0, light_power=400.0 * gain, noise_sigma=1.0)
    rendering = render_elbow(SCENE, camera, POSE, highlights=8, seed=0)
    image, _ = occlude(rendering.image, rendering.field_mask, OCCLUDERS)
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))(image)






def _rise(sound: DepthResult, bright: DepthResult) -> float:
    """The smaller of the median's and the p90's ratio, as the gate reads them (plus 0.01)."""
    a, b = result_quality(sound), result_quality(bright)
    return min((b.level + 0.01) / (a.level + 0.01), (b.upper + 0.01) / (a.upper + 0.01))


def test_a_gain_step_of_a_dim_occluded_scene_passes_every_other_gate():
    sound, bright = result_quality(_result(1.0)), result_quality(_result(6.0))
    assert sound.ok and bright.ok
    # The occluders keep the darkest tenth black, under half the field saturates ...
    assert bright.floor < NavConfig().overexposed_floor
    assert bright.saturated < NavConfig().overexposed_fraction
    assert bright.clipped - sound.clipped < NavConfig().exposure_jump
    # ... but the median and the p90 both rose several times over.
    assert _rise(_result(1.0), _result(6.0)) > NavConfig().gain_step
    assert bright.level - sound.level > NavConfig().gain_step_min_rise


def test_a_gain_step_is_over_exposure_until_the_gain_is_back():
    sound, bright = _result(1.0), _result(6.0)
    commands = navigate([sound] * 10 + [bright] * 8 + [sound] * 12, hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[10:18])
    # The release needs two frames that look released: the first frame back is still gated.
    assert commands[18].reason == "overexposed"
    assert all(c.reason != "overexposed" for c in commands[19:])
    # The rule is what decides: off, the gain x6 frames pass the gates.
    off = navigate([sound] * 10 + [bright] * 8, NavConfig(gain_step=1e6), hfov_deg=HFOV_DEG)
    assert all(c.reason != "overexposed" for c in off[10:18])


def test_a_gain_step_is_not_released_by_one_dark_frame():
    # A swing onto the black shadow reads like the gain going back for one frame (fresh5, clip 9702).
    sound, bright, dark = _result(1.0), _result(6.0), _result(0.05)
    commands = navigate([sound] * 10 + [bright] * 3 + [dark] + [bright] * 4, hfov_deg=HFOV_DEG)
    assert all(c.reason in ("overexposed", "dark") and not c.valid for c in commands[10:18])


def test_a_gain_that_stays_up_is_the_scene_s_own_after_the_hold():
    sound, bright = _result(1.0), _result(6.0)
    hold = round(NavConfig().exposure_max_hold_s * 1e9 / FRAME_NS)
    commands = navigate([sound] * 5 + [bright] * (hold + 10), hfov_deg=HFOV_DEG)
    assert commands[5].reason == "overexposed"
    assert commands[-1].reason != "overexposed"


@pytest.mark.parametrize("margin, gated", [(0.95, True), (1.05, False)])
def test_the_gain_step_is_the_configured_one(margin, gated):
    rise = _rise(_result(1.0), _result(6.0))
    commands = navigate([_result(1.0)] * 5 + [_result(6.0)] * 3, NavConfig(gain_step=rise * margin), hfov_deg=HFOV_DEG)
    assert (commands[5].reason == "overexposed") is gated


def test_a_small_rise_near_black_is_no_gain_step():
    # gain_step_min_rise: the same ratio with the median rising less than the threshold is not a step.
    rise = result_quality(_result(6.0)).level - result_quality(_result(1.0)).level
    commands = navigate([_result(1.0)] * 5 + [_result(6.0)] * 3, NavConfig(gain_step_min_rise=min(1.0, rise + 0.01)),
                        hfov_deg=HFOV_DEG)
    assert commands[5].reason != "overexposed"


@pytest.mark.parametrize("kwargs", [{"gain_step": 1.0}, {"gain_step": 0.5}, {"gain_step_min_rise": -0.1},
                                    {"gain_step_min_rise": 1.5}])
def test_gain_step_settings_are_validated(kwargs):
    with pytest.raises(NavConfigError):
        NavConfig(**kwargs)


def test_the_gain_step_reference_is_a_frame_that_passed_the_gates():
    # After a dark (blank) frame there is no reference: a lit frame is not a "step" from black.
    sound = _result(1.0)
    dark = _result(0.02)
    assert result_quality(dark).reason == "dark"
    commands = navigate([sound] * 3 + [dark] * 3 + [sound] * 3, hfov_deg=HFOV_DEG)
    assert all(c.reason != "overexposed" for c in commands)
    assert np.isfinite(commands[-1].lumen_x)


def test_a_clipped_gain_step_is_released_when_the_clipping_is_gone():
    # The torus renderer's gain x6 (benchmarks/bench_nav_torus.py, seed 9210): the step was seen by its clipped
    # share (0.37 -> 0.77 of the field colour-clipped), its p90 held at 0.435 by the clip.  When the gain
    # goes back the view has moved: the median falls / 3.1 and the p90 / 2.1, neither by a step from the
    # highest nor back to the levels before (0.047, 0.187), but the clipping is gone (0.00).  Two such
    # frames release the step (one alone does not: a swing onto a dark region).
    from nav.navigator import _GainStep

    config = NavConfig()
    step = _GainStep(before=(0.047, 0.187), highest=(0.314, 0.435), since_ns=0, clipped=0.369)
    for k, (levels, clipped) in enumerate([((0.434, 0.435), 0.768), ((0.135, 0.210), 0.0)]):
        step = step.follow(levels, clipped, (k + 1) * FRAME_NS, config)
        assert step is not None
    assert step.releasing
    assert step.follow((0.147, 0.222), 0.0, 3 * FRAME_NS, config) is None
    # Still clipped: the same levels hold the step.
    held = _GainStep(before=(0.047, 0.187), highest=(0.434, 0.435), since_ns=0, clipped=0.768)
    for k in range(3):
        held = held.follow((0.135, 0.210), 0.5, (k + 1) * FRAME_NS, config)
        assert held is not None
    # Without colour information (the rule before: levels only) the step holds on these frames too.
    blind = _GainStep(before=(0.047, 0.187), highest=(0.434, 0.435), since_ns=0)
    for k in range(3):
        blind = blind.follow((0.135, 0.210), float("nan"), (k + 1) * FRAME_NS, config)
        assert blind is not None
