"""The gain-step gate on a bright scene that already clips (NavConfig.saturating_step) and measured from a
near-black reference (NavConfig.gain_step_blank_hold_s).

The frames are a rendered elbow coloured as tissue (sfs.render's mucosa tint: its red clips first) seen
obliquely, the far wall bright and a third of the rim under a blade's shadow, with wet highlights, as
the rendered family fresh11's clip 10303 (benchmarks/bench_nav.py).  At gain x6 half the field
saturates and the darkest tenth stays dark under the shadow, while the median rises less than
``gain_step`` times: its grey is held where the red clipped.  And a frame of the same view at a fraction
of the exposure is near black (most of its field without an estimate) but passes every gate.
"""

from __future__ import annotations

import functools

import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow
from tests.nav.scenes import FRAME_NS, navigate, result_quality

HFOV_DEG = 116.5
SCENE = ElbowScene(semi_axes_mm=(8.3, 9.7), bend_radius_mm=45.0, bend_angle_deg=34.0, bend_direction_deg=335.0,
                   albedo=0.44, albedo_variation=0.42, albedo_seed=3)
POSE = TipPose(s_mm=38.7, offset_mm=(-2.5, -1.1), yaw_deg=-30.0, pitch_deg=13.0)
SHADOW = RimShadow(angle_deg=300.0, span_deg=200.0, depth=0.45, darkness=0.3)
#: The old behaviour: neither rule (a step from a blank frame held as long as any other, whatever its frames show),
#: nor round 15's saturation_rise_step, which also sees this step (saturated 0.03 -> 0.48, the median x2.92).
OLD = NavConfig(saturating_step=False, gain_step_blank_hold_s=NavConfig().exposure_max_hold_s,
                gain_step_release_upper=0.0, saturation_rise_step=False)
#: Frames a step from a blank reference holds at most.
BLANK_HOLD = round(NavConfig().gain_step_blank_hold_s * 1e9 / FRAME_NS)


@functools.cache
def _result(gain: float) -> DepthResult:
    camera = EndoscopeCamera(width=160, height=120, hfov_deg=HFOV_DEG, light_offset_mm=(-0.35, 0.13),
                             beam_sigma_deg=50.0, light_power=160.0 * gain, noise_sigma=1.0)
    rendering = render_elbow(SCENE, camera, POSE, highlights=31, seed=0)
    image, _ = occlude(rendering.image, rendering.field_mask, (SHADOW,))
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))(image)






def test_a_gain_step_of_a_clipping_scene_stops_short_of_every_other_gate():
    cfg = NavConfig()
    sound, bright = result_quality(_result(1.0)), result_quality(_result(6.0))
    assert sound.ok and bright.ok
    # Half the field saturates, but not more than half; the darkest tenth stays under the floor rule's
    # threshold; the clipped share rises by less than an exposure jump ...
    assert cfg.saturating_step_fraction <= bright.saturated <= cfg.overexposed_fraction
    assert bright.floor < cfg.overexposed_floor
    assert bright.clipped - sound.clipped < cfg.exposure_jump
    # ... and the median rises by less than a gain step: its grey is held where the red clipped.
    ratio = (bright.level + 0.01) / (sound.level + 0.01)
    assert cfg.saturating_step_ratio <= ratio < cfg.gain_step


def test_a_gain_step_of_a_clipping_scene_is_over_exposure_until_the_field_desaturates():
    sound, bright = _result(1.0), _result(6.0)
    commands = navigate([sound] * 10 + [bright] * 8 + [sound] * 12, hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[10:18])
    # Released by the frame's own state, on the second frame back (one frame alone does not release).
    assert commands[18].reason == "overexposed"
    assert all(c.reason != "overexposed" for c in commands[19:])
    assert any(c.valid for c in commands[19:29])
    # The rule is what decides: without it the gain x6 frames pass the gates.
    old = navigate([sound] * 10 + [bright] * 8, OLD, hfov_deg=HFOV_DEG)
    assert all(c.reason != "overexposed" for c in old[10:18])


def test_a_saturating_step_is_released_by_the_frame_not_by_the_levels_before_it():
    # After the step the view moved to a brighter wall: its median is far from the frame before the step,
    # so the release by the levels ('back') cannot come, but the field no longer saturates.
    from nav.navigator import _GainStep

    config = NavConfig()
    step = _GainStep(before=(0.05, 0.3), highest=(0.85, 1.02), since_ns=0, clipped=0.5, saturating=True)
    for k in range(2):
        step = step.follow((0.5, 1.02), 0.4, (k + 1) * FRAME_NS, config, saturated=0.2)
    assert step is None
    # The same levels with the field still saturated hold it, and a step seen by the levels (not
    # saturating) is not released by its saturated share.
    for saturating, saturated in ((True, 0.45), (False, 0.2)):
        held = _GainStep(before=(0.05, 0.3), highest=(0.85, 1.02), since_ns=0, clipped=0.5, saturating=saturating)
        for k in range(3):
            held = held.follow((0.5, 1.02), 0.4, (k + 1) * FRAME_NS, config, saturated=saturated)
            assert held is not None


@pytest.mark.parametrize("gain", [0.5, 1.0])
def test_a_step_measured_from_a_near_black_frame_holds_only_briefly(gain):
    # A near-black frame (most of the field without an estimate, yet every gate passes), then the view lit: a
    # dimmer exposure that clips almost nothing (as fresh11's clip 10305 swinging off its black lumen, frames
    # 58-59) or the sound one, which clips a quarter of the field.
    lit, black = _result(gain), _result(0.07)
    quality = result_quality(black)
    assert quality.ok and 0.5 < quality.blank < NavConfig().dark_fraction
    commands = navigate([lit] * 5 + [black] * 2 + [lit] * 40, hfov_deg=HFOV_DEG)
    # From the black frame the lit ones read as a gain step: held for gain_step_blank_hold_s, no longer; then
    # the track is valid again within 10 frames.
    assert commands[7].reason == "overexposed"
    assert all(c.reason != "overexposed" for c in commands[7 + BLANK_HOLD + 1:])
    assert any(c.valid for c in commands[7 + BLANK_HOLD + 1:7 + BLANK_HOLD + 11])
    # The rule is what decides: before it the step was held for exposure_max_hold_s.
    old = navigate([lit] * 5 + [black] * 2 + [lit] * 40, OLD, hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" for c in old[7:])


def test_a_gain_step_out_of_a_near_black_frame_is_still_over_exposure():
    # The view down the black lumen, then a gain on the same view that clips as the seen sets' gain x6 frames
    # after a black one do (fresh5's 9701: clipped 0.12-0.24, p90 0.73-0.89): its frames pass every other gate
    # (no more than a sound exposure saturates), the ratio to the black frame is all that shows the step.
    black, bright = _result(0.07), _result(0.84)
    quality = result_quality(bright)
    assert quality.ok and quality.clipped >= 0.1
    assert 8 <= BLANK_HOLD
    commands = navigate([_result(1.0)] * 5 + [black] * 3 + [bright] * 8 + [black] * 10, hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[8:16])
    assert all(c.reason != "overexposed" for c in commands[18:])


def test_a_gain_step_out_of_a_near_black_frame_that_clips_nothing_is_measured_from_its_third_frame():
    # Gain x6 on the black frame lands on a sound exposure (clipped 0.01, p90 0.44: NavConfig.gain_step_release_upper):
    # nothing in it is over-exposed, as nothing is in a view swung off the black lumen onto a wall, which reads the
    # same.  Its first two frames are held (one frame does not release), then it is measured; advance stays off.
    black, bright = _result(0.07), _result(0.42)
    quality = result_quality(bright)
    assert quality.ok and quality.clipped < 0.1 and quality.upper < NavConfig().gain_step_release_upper
    commands = navigate([_result(1.0)] * 5 + [black] * 3 + [bright] * 8 + [black] * 10, hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" and not c.valid for c in commands[8:10])
    assert all(c.reason != "overexposed" for c in commands[10:])
    assert not any(c.advance for c in commands[8:16])
    # With the release off (the rule before round 13) the whole stretch is held.
    old = navigate([_result(1.0)] * 5 + [black] * 3 + [bright] * 8, NavConfig(gain_step_release_upper=0.0),
                   hfov_deg=HFOV_DEG)
    assert all(c.reason == "overexposed" for c in old[8:16])


@pytest.mark.parametrize("kwargs", [{"saturating_step_ratio": 1.0}, {"saturating_step_fraction": 0.0},
                                    {"saturating_step_fraction": 1.5}, {"saturating_step": 1},
                                    {"gain_step_blank_hold_s": 0.0}, {"gain_step_blank_hold_s": -1.0},
                                    {"gain_step_blank_hold_s": float("inf")}, {"gain_step_blank_hold_s": float("nan")}])
def test_saturating_step_settings_are_validated(kwargs):
    with pytest.raises(NavConfigError):
        NavConfig(**kwargs)
