"""The darkest tenth's rise as a gain step (NavConfig.floor_step).

The frames are a rendered elbow coloured as tissue, lit from a light guide off the lens (4.6 mm) with a blade's
shadow and a dark instrument over the rim, the view turned onto the wall, as the rendered family fresh12's clip
10404 (benchmarks/bench_nav.py) at its gain x6 stretch.  At gain x6 the median, held where the red clipped, rises
about x3 (under ``gain_step``), a fifth of the field saturates at once (under ``saturation_rise``, under
``saturating_step_fraction`` and ``overexposed_fraction``), the colour-clipped share rises by a fifth (under
``exposure_jump``), and the darkest tenth, lit over ``overexposed_floor``, comes with a median under
``overexposed_min_level``: every other rule lets it through.  The darkest tenth, far from the clip, rose by
nearly the whole gain.
"""

from __future__ import annotations

import functools

import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, ToolBar, occlude, render_elbow
from tests.nav.scenes import assert_gain_stretch_is_overexposure, navigate, result_quality

HFOV_DEG = 115.2
SCENE = ElbowScene(semi_axes_mm=(6.77, 10.86), straight_mm=35.0, bend_radius_mm=40.7, bend_angle_deg=157.6,
                   bend_direction_deg=202.7, exit_mm=40.0, albedo=0.609, albedo_variation=0.331, albedo_seed=10404)
POSE = TipPose(s_mm=92.5, offset_mm=(0.31, 1.05), yaw_deg=-30.0, pitch_deg=12.7)
OCCLUDERS = (RimShadow(angle_deg=77.1, span_deg=183.0, depth=0.431, darkness=0.311),
             ToolBar(angle_deg=204.0, length=0.212, width=0.302, darkness=0.064, highlight=252.4))
#: The rule before round 16.
OLD = NavConfig(floor_step=False)


def _ratio(a: float, b: float) -> float:
    return (a + 0.01) / (b + 0.01)


@functools.cache
def _result(gain: float) -> DepthResult:
    camera = EndoscopeCamera(width=160, height=120, hfov_deg=HFOV_DEG, light_offset_mm=(-4.34, -1.49),
                             beam_sigma_deg=33.0, light_power=319.5 * gain, noise_sigma=1.0)
    rendering = render_elbow(SCENE, camera, POSE, highlights=29, seed=0)
    image, _ = occlude(rendering.image, rendering.field_mask, OCCLUDERS)
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))(image)


def test_a_gain_held_at_the_median_stops_short_of_every_other_rule():
    cfg = NavConfig()
    sound, bright = result_quality(_result(1.0)), result_quality(_result(6.0))
    assert sound.ok and bright.ok
    assert bright.saturated < cfg.saturating_step_fraction <= cfg.overexposed_fraction
    assert bright.saturated - sound.saturated < cfg.saturation_rise
    assert bright.clipped - sound.clipped < cfg.exposure_jump
    assert bright.floor > cfg.overexposed_floor and bright.level < cfg.overexposed_min_level
    assert cfg.saturating_step_ratio <= _ratio(bright.level, sound.level) < cfg.gain_step
    # ... but the darkest tenth rose by more than a step, and the brightest tenth reached the clip.
    assert _ratio(bright.floor, sound.floor) >= cfg.gain_step
    assert bright.upper >= 1.0


def test_a_gain_held_at_the_median_is_over_exposure_until_the_gain_is_back():
    assert_gain_stretch_is_overexposure(_result(1.0), _result(6.0), OLD, hfov_deg=HFOV_DEG)


@pytest.mark.parametrize("margin, gated", [(0.95, True), (1.05, False)])
def test_the_floor_rise_is_gain_step(margin, gated):
    rise = _ratio(result_quality(_result(6.0)).floor, result_quality(_result(1.0)).floor)
    # saturating_step_ratio kept under the median's rise (it must stay under gain_step).
    commands = navigate([_result(1.0)] * 5 + [_result(6.0)] * 3,
                        NavConfig(gain_step=rise * margin, saturating_step_ratio=2.5),
                        hfov_deg=HFOV_DEG)
    assert (commands[5].reason == "overexposed") is gated


def test_floor_step_is_validated():
    with pytest.raises(NavConfigError):
        NavConfig(floor_step=1)
