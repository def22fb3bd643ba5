"""The exposure-jump gate (NavConfig.exposure_jump): a step in the clipped colour share is over-exposure.

The frames are the rendered oral elbow coloured as tissue (red: the red channel is the grey, green
and blue at 0.55 and 0.45 of it), so a gain step clips the red channel while the grey the other
gates read stays below full scale.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from nav.config import NavConfig
from nav.errors import NavConfigError
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from tests.nav.scenes import FRAME_NS, navigate, result_quality

CAMERA = EndoscopeCamera(width=320, height=240, light_offset_mm=(2.0, 1.0), noise_sigma=1.0)
SCENE = ElbowScene(albedo_variation=0.35, albedo_seed=3)
POSE = TipPose(s_mm=5.0)
#: BGR reflectance of tissue relative to its red.
TINT = np.array([0.45, 0.55, 1.0])


@functools.cache
def _gray(gain: float) -> np.ndarray:
    camera = EndoscopeCamera(width=CAMERA.width, height=CAMERA.height, light_offset_mm=CAMERA.light_offset_mm,
                             noise_sigma=CAMERA.noise_sigma, light_power=CAMERA.light_power * gain)
    image = render_elbow(SCENE, camera, POSE, highlights=0, seed=0).image
    return image if image.ndim == 2 else image.mean(axis=2)


def _red(gain: float, red_gain: float = 1.0) -> np.ndarray:
    gray = _gray(gain).astype(np.float64)
    return np.clip(np.rint(gray[..., None] * TINT * np.array([1.0, 1.0, red_gain])), 0, 255).astype(np.uint8)


@functools.cache
def _result(gain: float, red_gain: float = 1.0) -> DepthResult:
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=CAMERA.hfov_deg)))(_red(gain, red_gain))




def _clipped_share(result: DepthResult) -> float:
    return float(result.work_clipped_mask[result.work_field_mask].mean())


def test_a_gain_step_that_clips_red_is_over_exposure_the_grey_cannot_see():
    sound, bright = _result(1.0), _result(6.0)
    # The grey never reaches full scale: the saturation gates pass the gain x6 frame alone...
    assert navigate([bright], hfov_deg=CAMERA.hfov_deg)[0].reason == "ok"
    # ... while its red channel clips over far more of the field than before.
    assert _clipped_share(bright) - _clipped_share(sound) >= NavConfig().exposure_jump
    commands = navigate([sound] * 10 + [bright] * 8 + [sound] * 15, hfov_deg=CAMERA.hfov_deg)
    assert all(c.valid for c in commands[5:10])
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[10:18])
    back = next(k for k, c in enumerate(commands[18:]) if c.valid)
    assert back <= 10
    # The rule is what decides: off, the gain x6 frames pass as ok (with the gain-step gate off too, which
    # sees this step as well: the median rises several times and the clipped red holds the p90).
    off = navigate([sound] * 10 + [bright] * 8, NavConfig(exposure_jump=1.0, exposure_release=0.0, gain_step=1e6),
                   hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason == "ok" for c in off[10:18])


def test_a_camera_that_always_clips_red_is_not_over_exposed():
    # SimCol3D's colon clips red over 0.42-0.48 of every ordinary frame: steady, no step.
    steady = _result(1.0, red_gain=4.0)
    assert _clipped_share(steady) > NavConfig().exposure_jump
    commands = navigate([steady] * 30, hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason != "overexposed" for c in commands)


def test_a_clipped_share_that_stays_up_is_released_after_the_longest_hold():
    config = NavConfig(exposure_max_hold_s=1.0)
    commands = navigate([_result(1.0)] * 10 + [_result(6.0)] * 60, config, hfov_deg=CAMERA.hfov_deg)
    held = [c.reason == "overexposed" for c in commands[10:]]
    hold = round(config.exposure_max_hold_s * 1e9 / FRAME_NS)
    assert all(held[: hold + 1]) and not any(held[hold + 2:])


def test_the_gain_going_back_while_the_view_changes_ends_the_jump():
    # After the step, the clipped share falls by a jump's worth but stays above the share before
    # it: the gain went back while the tip came nearer a red-saturating wall.
    before, bright, after = _result(1.0), _result(6.0, red_gain=1.5), _result(1.0, red_gain=2.5)
    assert _clipped_share(after) > _clipped_share(before) + NavConfig().exposure_release
    assert _clipped_share(bright) - _clipped_share(after) >= NavConfig().exposure_jump
    commands = navigate([before] * 10 + [bright] * 5 + [after] * 5, hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason == "overexposed" for c in commands[10:15])
    assert all(c.reason != "overexposed" for c in commands[15:])


def test_without_colour_information_the_rule_does_not_judge():
    # A result built by keyword carries no clipped mask: the other gates alone decide.
    sound, bright = _result(1.0), _result(6.0)
    strip = [DepthResult(depth=r.work_depth, brightness=r.work_brightness, field_mask=r.work_field_mask,
                         valid_mask=r.work_valid_mask, highlight_mask=r.work_highlight_mask,
                         side_view=r.work_side_view, top_view=r.work_top_view, model=r.model) for r in (sound, bright)]
    commands = navigate([strip[0]] * 10 + [strip[1]] * 8, hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason == "ok" for c in commands[10:18])


@pytest.mark.parametrize("field, value", [("exposure_jump", 0.0), ("exposure_jump", 1.5),
                                          ("exposure_release", -0.1), ("exposure_release", 0.4),
                                          ("exposure_max_hold_s", 0.0), ("exposure_max_hold_s", 1e9)])
def test_exposure_settings_out_of_range_are_refused(field, value):
    with pytest.raises(NavConfigError, match=field):
        NavConfig(**{field: value})


def test_the_gain_step_gate_sees_a_red_clipping_step_by_its_clipped_p90():
    # The same step with the exposure-jump rule off: the median rises over gain_step times, the p90 less
    # (the brightest tenth's grey is held where its red clipped), but half the field is colour-clipped,
    # so the p90 counts as risen as far as it could (NavConfig.gain_step).
    def levels(result: DepthResult) -> tuple[float, float]:
        q = result_quality(result)
        return q.level + 0.01, q.upper + 0.01

    (m0, u0), (m1, u1) = levels(_result(1.0)), levels(_result(6.0))
    assert m1 / m0 >= NavConfig().gain_step > u1 / u0
    assert _clipped_share(_result(6.0)) >= 0.1
    sound, bright = _result(1.0), _result(6.0)
    commands = navigate([sound] * 10 + [bright] * 8 + [sound] * 15, NavConfig(exposure_jump=1.0, exposure_release=0.0),
                        hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[10:18])
    assert next(k for k, c in enumerate(commands[18:]) if c.valid) <= 10


def _covered(seed: int) -> DepthResult:
    """A lens pressed on lit tissue (bench_nav's covered_image): a near-uniform tinted mid-grey, clipping nothing."""
    field = render_elbow(SCENE, CAMERA, POSE, highlights=0, seed=0).field_mask
    h, w = field.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (w / 2) ** 2
    rng = np.random.default_rng(seed)
    level = rng.uniform(90.0, 150.0) * (1.0 - 0.08 * r2)
    image = level[..., None] * (TINT / TINT.mean())[None, None, :] + rng.normal(0.0, 1.0, (h, w, 3))
    image[~field] = 0
    image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=CAMERA.hfov_deg)))(image)


def test_a_scene_that_clips_red_is_not_over_exposed_after_a_covered_lens():
    # fresh10's clip 10203: a bright scene clipping red over half its field, then a lens-covered stretch
    # (clipped 0.00); measured against the covered frame, its first lit frame read as a jump and the track
    # was held 'overexposed' for exposure_max_hold_s.  A frame that failed a gate is no reference.
    steady = _result(1.0, red_gain=4.0)
    covered = [_covered(seed) for seed in range(6)]
    assert all(_clipped_share(c) == 0.0 for c in covered)
    assert _clipped_share(steady) >= NavConfig().exposure_jump
    sequence = [steady] * 10 + covered + [steady] * 20
    commands = navigate(sequence, hfov_deg=CAMERA.hfov_deg)
    assert all(c.valid for c in commands[5:10])
    assert all(c.reason == "covered" and not c.valid and not c.advance for c in commands[10:16])
    back = next(k for k, c in enumerate(commands[16:]) if c.valid)
    assert back <= 10
    assert all(c.reason == "ok" for c in commands[16 + back:])
    # The rule is what decides: measured against the covered frame, the scene is held over-exposed.
    old = navigate(sequence, NavConfig(exposure_jump_gated_reference=False), hfov_deg=CAMERA.hfov_deg)
    assert all(c.reason == "overexposed" and not c.valid for c in old[16:])

