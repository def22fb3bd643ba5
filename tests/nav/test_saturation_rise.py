"""The saturated share's rise as a gain step (NavConfig.saturation_rise_step).

The frames are a rendered elbow coloured as tissue, lit by a narrow beam from a light guide off the lens
(3.4 mm) onto the near wall, a blade's shadow and a dark instrument over the rest, as the rendered family
fresh16's clip 10806 (benchmarks/bench_nav.py).  At gain x6 the lit spot saturates at once (a third of the
field) while the rest stays dark: the median, held where the red clipped, rises less than ``gain_step``
times, under half the field saturates and less than ``saturating_step_fraction``, the darkest tenth stays
dark, and the colour-clipped share rises by less than ``exposure_jump``: every other rule lets it through.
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

HFOV_DEG = 79.3
SCENE = ElbowScene(semi_axes_mm=(7.8, 11.7), bend_radius_mm=27.0, bend_angle_deg=110.0, bend_direction_deg=84.0,
                   albedo=0.445, albedo_variation=0.71, albedo_seed=6)
POSE = TipPose(s_mm=30.0, yaw_deg=35.0, pitch_deg=10.0)
OCCLUDERS = (RimShadow(angle_deg=150.0, span_deg=195.0, depth=0.45, darkness=0.24),
             ToolBar(angle_deg=314.0, length=0.44, width=0.365, darkness=0.26, highlight=22.0))
#: The rule before round 15.
OLD = NavConfig(saturation_rise_step=False)


@functools.cache
def _result(gain: float) -> DepthResult:
    camera = EndoscopeCamera(width=160, height=120, hfov_deg=HFOV_DEG, light_offset_mm=(-1.42, 3.12),
                             beam_sigma_deg=20.0, light_power=300.0 * gain, noise_sigma=1.0)
    rendering = render_elbow(SCENE, camera, POSE, highlights=39, seed=0)
    image, _ = occlude(rendering.image, rendering.field_mask, OCCLUDERS)
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=HFOV_DEG)))(image)


def test_a_gain_on_a_dark_scene_stops_short_of_every_other_rule():
    cfg = NavConfig()
    sound, bright = result_quality(_result(1.0)), result_quality(_result(6.0))
    assert sound.ok and bright.ok
    assert bright.saturated < cfg.saturating_step_fraction <= cfg.overexposed_fraction
    assert bright.clipped - sound.clipped < cfg.exposure_jump
    ratio = (bright.level + 0.01) / (sound.level + 0.01)
    assert cfg.saturating_step_ratio <= ratio < cfg.gain_step
    # ... but a third of the field saturated at once.
    assert bright.saturated - sound.saturated >= cfg.saturation_rise


def test_a_gain_on_a_dark_scene_is_over_exposure_until_the_gain_is_back():
    # The view is onto the wall, the lumen out of it, so the frames back read as the frames before the step.
    assert_gain_stretch_is_overexposure(_result(1.0), _result(6.0), OLD, hfov_deg=HFOV_DEG)


@pytest.mark.parametrize("margin, gated", [(0.95, True), (1.05, False)])
def test_the_saturation_rise_is_the_configured_one(margin, gated):
    rise = result_quality(_result(6.0)).saturated - result_quality(_result(1.0)).saturated
    commands = navigate([_result(1.0)] * 5 + [_result(6.0)] * 3, NavConfig(saturation_rise=rise * margin),
                        hfov_deg=HFOV_DEG)
    assert (commands[5].reason == "overexposed") is gated


@pytest.mark.parametrize("kwargs", [{"saturation_rise": 0.0}, {"saturation_rise": 1.5},
                                    {"saturation_rise_step": 1}])
def test_saturation_rise_settings_are_validated(kwargs):
    with pytest.raises(NavConfigError):
        NavConfig(**kwargs)
