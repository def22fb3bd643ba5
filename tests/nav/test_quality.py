"""Frame-quality gates (nav.quality) on rendered frames with known exposure, cover and blur.

Each gate is tested on both sides of its threshold: a rendered frame of the oral elbow passes,
the same frame covered, over-exposed, dark or motion-blurred fails with its reason.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pytest

from nav.config import NavConfig
from nav.navigator import Navigator
from nav.quality import GATES, GRID_WIDTH, FrameQuality, frame_quality
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow

CONFIG = NavConfig()
CAMERA = EndoscopeCamera(width=320, height=240, light_offset_mm=(2.0, 1.0), noise_sigma=1.0)
FRAME_NS = 33_333_333
SCENE = ElbowScene(albedo_variation=0.35, albedo_seed=3)
POSES = (TipPose(s_mm=5.0), TipPose(s_mm=30.0, yaw_deg=20.0), TipPose(s_mm=50.0, pitch_deg=15.0))


@functools.cache
def _estimator() -> DepthEstimator:
    return DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=CAMERA.hfov_deg)))


@functools.cache
def _frame(pose_index: int, gain: float = 1.0) -> np.ndarray:
    camera = EndoscopeCamera(width=CAMERA.width, height=CAMERA.height, light_offset_mm=CAMERA.light_offset_mm,
                             noise_sigma=CAMERA.noise_sigma, light_power=CAMERA.light_power * gain)
    return render_elbow(SCENE, camera, POSES[pose_index], highlights=6, seed=pose_index).image


def _quality(image: np.ndarray, config: NavConfig = CONFIG):
    result = _estimator()(image)
    return frame_quality(result.brightness, result.field_mask, result.valid_mask, config=config)


def _covered(level: float, seed: int = 0) -> np.ndarray:
    """A lens pressed on lit tissue: mid-grey, the beam's 8 % falloff to the rim, sensor noise, in the field stop."""
    rng = np.random.default_rng(seed)
    field = render_elbow(SCENE, CAMERA, POSES[0]).field_mask
    h, w = field.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (w / 2) ** 2
    gray = level * (1.0 - 0.08 * r2) + rng.normal(0.0, 1.0, (h, w))
    gray[~field] = 0
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)


def _textured(image: np.ndarray) -> np.ndarray:
    """The frame with a real mucosa's fine texture (rendered mucosa is far smoother): +-20 % speckle of 1-2 px."""
    rng = np.random.default_rng(5)
    speckle = cv2.GaussianBlur(rng.normal(0.0, 1.0, image.shape[:2]).astype(np.float32), (0, 0), 0.8)
    speckle *= 0.2 / speckle.std()
    return np.clip(image * (1.0 + speckle[..., None]), 0, 255).astype(np.uint8)


def _motion_blur(image: np.ndarray, length: int) -> np.ndarray:
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    return cv2.filter2D(image, -1, kernel)


@pytest.mark.parametrize("pose_index", range(len(POSES)))
def test_rendered_frames_pass_every_gate(pose_index):
    quality = _quality(_frame(pose_index))
    assert quality.ok, quality
    # Inside a tube lit from the tip the falloff gives contrast far above the covered threshold.
    assert quality.contrast > 0.5 > CONFIG.covered_contrast


@pytest.mark.parametrize("level", [60.0, 110.0, 160.0])
def test_lens_covered_by_lit_tissue_is_gated(level):
    # Contrast (p90 - p10) / (p90 + p10) of the low-passed field: ~0.05 for a uniform mid-grey
    # field, under covered_contrast 0.12, at any grey level.
    quality = _quality(_covered(level))
    assert quality.reason == "covered"
    assert quality.contrast < CONFIG.covered_contrast


def test_covered_threshold_is_the_configured_one():
    # The lit, uniform field also has a lit darkest tenth: the floor gate is off to see the contrast one alone.
    quality = _quality(_covered(110.0))
    assert _quality(_covered(110.0), NavConfig(covered_contrast=quality.contrast * 0.9, overexposed_floor=1.0)).ok
    assert _quality(_covered(110.0), NavConfig(covered_contrast=quality.contrast * 1.1)).reason == "covered"


@pytest.mark.parametrize("pose_index", range(len(POSES)))
def test_over_exposed_frames_are_gated(pose_index):
    # Gain x6: more than overexposed_fraction (0.5) of the field saturates.
    quality = _quality(_frame(pose_index, gain=6.0))
    assert quality.reason == "overexposed"
    assert quality.saturated > CONFIG.overexposed_fraction


def test_over_exposure_threshold_is_the_configured_one():
    saturated = _quality(_frame(0, gain=6.0)).saturated
    assert _quality(_frame(0, gain=6.0), NavConfig(overexposed_fraction=min(1.0, saturated + 0.02),
                                                   overexposed_floor=1.0)).ok
    assert _quality(_frame(0, gain=6.0), NavConfig(overexposed_fraction=saturated - 0.02)).reason == "overexposed"


@functools.cache
def _dim_frame(pose_index: int, gain: float) -> np.ndarray:
    """A dimly lit scene (light power 180, a 45-degree beam) at ``gain``: at x6 it saturates under half the field."""
    camera = EndoscopeCamera(width=CAMERA.width, height=CAMERA.height, light_offset_mm=CAMERA.light_offset_mm,
                             noise_sigma=CAMERA.noise_sigma, light_power=180.0 * gain, beam_sigma_deg=45.0)
    return render_elbow(SCENE, camera, POSES[pose_index], highlights=6, seed=pose_index).image


@pytest.mark.parametrize("pose_index", range(len(POSES)))
def test_over_exposure_of_a_dim_scene_is_gated_by_its_lit_darkest_tenth(pose_index):
    # Gain x6 on a dim scene: 14-42 % of the field saturates (below overexposed_fraction 0.5),
    # but the darkest tenth, near black at gain x1 (floor < 0.05), is lifted above
    # overexposed_floor 0.15.
    sound, over = _quality(_dim_frame(pose_index, 1.0)), _quality(_dim_frame(pose_index, 6.0))
    assert sound.ok and sound.floor < 0.05
    assert over.saturated < CONFIG.overexposed_fraction
    assert over.floor > CONFIG.overexposed_floor and over.reason == "overexposed"


def test_over_exposure_floor_is_the_configured_one():
    floor = _quality(_dim_frame(0, 6.0)).floor
    assert _quality(_dim_frame(0, 6.0), NavConfig(overexposed_floor=min(1.0, floor + 0.02))).ok
    assert _quality(_dim_frame(0, 6.0), NavConfig(overexposed_floor=floor - 0.02)).reason == "overexposed"


def test_under_exposed_frame_is_gated_as_dark():
    # Gain 1/50: nearly the whole field falls below the SFS dark threshold (blank).
    quality = _quality(_frame(1, gain=0.02))
    assert quality.reason == "dark"
    assert quality.blank > CONFIG.dark_fraction


def test_black_frame_is_dark():
    quality = _quality(np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8))
    assert quality.reason == "dark"


def _field_blur(image: np.ndarray, length: int) -> np.ndarray:
    """Motion blur inside the field stop (the stop is in front of the sensor: its black does not smear)."""
    field = render_elbow(SCENE, CAMERA, POSES[0]).field_mask
    blurred = _motion_blur(image, length) if length else image.copy()
    blurred[~field] = 0
    return blurred


@pytest.mark.parametrize("pose_index", range(len(POSES)))
def test_sharp_textured_frames_pass_the_blur_gate(pose_index):
    # With a real mucosa's texture a sharp frame scores ~0.9 (blurriest over sharpest direction).
    quality = _quality(_field_blur(_textured(_frame(pose_index)), 0))
    assert quality.ok and quality.sharpness > 0.85


@pytest.mark.parametrize("length", [15, 31])
def test_strong_motion_blur_is_gated(length):
    # A horizontal motion blur of 15 or 31 px (5 or 10 % of the width) drops the ratio to 0.53 /
    # 0.37, below blur_sharpness 0.7.
    quality = _quality(_field_blur(_textured(_frame(1)), length))
    assert quality.reason == "blur" and quality.sharpness < CONFIG.blur_sharpness
    assert quality.blur_agreement == 1.0


def test_blur_gate_limit_a_heavily_blurred_frame_without_detail_is_not_judged():
    # The gate's known limit: a 31 px blur leaves the frame of pose 0 with no fine detail in any
    # direction (largest directional sharpness < 0.55), like a smooth rendering, and it is not
    # judged (sharpness NaN) rather than gated.
    quality = _quality(_field_blur(_textured(_frame(0)), 31))
    assert math.isnan(quality.sharpness) and quality.reason == "ok"


def test_smooth_frame_is_not_judged_for_blur():
    # Rendered mucosa without fine detail: blurring it says nothing, so the statistic is NaN.
    quality = _quality(_motion_blur(_frame(0), 31))
    assert math.isnan(quality.sharpness) and quality.reason != "blur"


def test_gated_frame_coasts_and_never_advances_then_recovers():
    # 10 good frames, 6 covered, 6 over-exposed, then good again: every gated frame is not
    # valid, coasts and gives no advance with its reason; valid again within 10 frames after.
    navigator = Navigator(CONFIG, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
    good = _estimator()(_frame(0))
    covered = _estimator()(_covered(110.0))
    over = _estimator()(_frame(0, gain=6.0))
    sequence = [good] * 10 + [covered] * 6 + [over] * 6 + [good] * 10
    commands = [navigator.update(r, frame=k, timestamp_ns=k * FRAME_NS) for k, r in enumerate(sequence)]
    assert all(c.valid and c.reason == "ok" for c in commands[2:10])
    gated = commands[10:22]
    assert [c.reason for c in gated] == ["covered"] * 6 + ["overexposed"] * 6
    assert not any(c.valid or c.advance for c in gated) and all(c.coasting for c in gated)
    after = [c.valid for c in commands[22:]]
    assert True in after and after.index(True) < 10


def test_advance_needs_the_field_readable_up_to_the_configured_saturated_share():
    # The lumen straight ahead at gain x3: valid and advancing, with a share of the field saturated;
    # a ceiling below that share stops the advance (the steering goes on), one above keeps it.
    result = _estimator()(_frame(0, gain=3.0))
    saturated = _quality(_frame(0, gain=3.0)).saturated
    assert 0.0 < saturated < CONFIG.advance_max_saturated
    for ceiling, advancing in ((saturated - 0.02, False), (saturated + 0.02, True)):
        navigator = Navigator(NavConfig(advance_max_saturated=ceiling), camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
        commands = [navigator.update(result, frame=k, timestamp_ns=k * FRAME_NS) for k in range(6)]
        assert all(c.valid and c.reason == "ok" for c in commands[2:])
        assert all(c.advance == advancing for c in commands[2:])


def test_over_exposure_the_floor_gate_misses_never_advances():
    # A dim scene at gain x8 with the floor gate switched off: valid (under half the field
    # saturates), lumen ahead, but more of the field saturated than advance_max_saturated allows.
    result = _estimator()(_dim_frame(0, 8.0))
    quality = _quality(_dim_frame(0, 8.0))
    assert CONFIG.advance_max_saturated < quality.saturated < CONFIG.overexposed_fraction
    for ceiling, advancing in ((CONFIG.advance_max_saturated, False), (1.0, True)):
        config = NavConfig(overexposed_floor=1.0, advance_max_saturated=ceiling)
        navigator = Navigator(config, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
        commands = [navigator.update(result, frame=k, timestamp_ns=k * FRAME_NS) for k in range(6)]
        assert all(c.valid for c in commands[2:])
        assert any(c.advance for c in commands) == advancing


@pytest.mark.parametrize("release, held", [(CONFIG.overexposed_release, True), (CONFIG.overexposed_floor, False)])
def test_over_exposure_holds_until_the_darkest_tenth_is_dark_again(release, held):
    # A dim scene: gain x6 fails the floor gate; easing to gain x4 brings the darkest tenth just under
    # overexposed_floor, still above overexposed_release: the stretch stays over-exposed until the
    # gain is back (with release = overexposed_floor, no hysteresis, x4 passes).
    sound, over, easing = (_estimator()(_dim_frame(0, gain)) for gain in (1.0, 6.0, 4.0))
    floor = _quality(_dim_frame(0, 4.0)).floor
    assert CONFIG.overexposed_release < floor < CONFIG.overexposed_floor
    # The exposure-jump rule off: these grey frames clip 0.49 of the field at x6 and 0.19 at x4, a fall
    # just short of a jump's worth, so that rule alone would hold the eased frames (nav/navigator.py).
    config = NavConfig(overexposed_release=release, exposure_jump=1.0, exposure_release=0.0)
    navigator = Navigator(config, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
    sequence = [sound] * 5 + [over] * 3 + [easing] * 4 + [sound] * 6
    commands = [navigator.update(r, frame=k, timestamp_ns=k * FRAME_NS) for k, r in enumerate(sequence)]
    assert [c.reason for c in commands[5:8]] == ["overexposed"] * 3
    eased = commands[8:12]
    if held:
        assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in eased)
    else:
        assert all(c.reason == "ok" for c in eased)
    assert all(c.valid for c in commands[12:]) and commands[-1].advance


def _oriented_frame() -> tuple[np.ndarray, DepthEstimator]:
    """A rendered frame (the bench's tuning clip 102, frame 122) whose shading and vessel texture are
    oriented: never blurred, yet its blurriest direction's sharpness is about half its sharpest's."""
    scene = ElbowScene(semi_axes_mm=(11.736, 7.797), bend_radius_mm=30.74, bend_angle_deg=89.278,
                       bend_direction_deg=105.654, albedo=0.756, albedo_variation=0.399, albedo_seed=102)
    camera = EndoscopeCamera(width=320, height=240, hfov_deg=88.764, light_offset_mm=(-1.424, -0.853),
                             beam_sigma_deg=57.425, light_power=276.558, noise_sigma=1.0)
    pose = TipPose(s_mm=68.239, offset_mm=(1.310, 2.335), yaw_deg=-25.0, pitch_deg=-3.873)
    image = render_elbow(scene, camera, pose, highlights=8, seed=122).image
    return image, DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg)))


def test_oriented_texture_is_not_motion_blur():
    # The frame's ratio is below blur_sharpness, but its tiles are blurriest along different
    # directions (agreement below blur_agreement): not gated.  Smeared by a 15 px motion blur,
    # every tile is blurriest along the smear: gated.
    image, estimator = _oriented_frame()
    result = estimator(image)
    quality = frame_quality(result.brightness, result.field_mask, result.valid_mask, config=CONFIG)
    assert quality.sharpness < CONFIG.blur_sharpness
    assert quality.blur_agreement < CONFIG.blur_agreement and quality.reason == "ok"
    blurred = estimator(_field_blur(_textured(image), 15))
    quality = frame_quality(blurred.brightness, blurred.field_mask, blurred.valid_mask, config=CONFIG)
    assert quality.reason == "blur" and quality.blur_agreement >= CONFIG.blur_agreement


def _lifted(image: np.ndarray, offset: int) -> np.ndarray:
    """The frame with its lumen lit by the scene (an ambient term): every field pixel + ``offset``, capped below
    the saturation level, the field stop left black."""
    field = render_elbow(SCENE, CAMERA, POSES[0]).field_mask
    lifted = image.astype(np.int32)
    lifted[field] += offset
    return np.clip(lifted, 0, 240).astype(np.uint8)


def test_a_lit_lumen_with_highlights_is_not_over_exposed_while_the_median_is_off_saturation():
    # A light guide far from the lens (the fresh6 family) lights the far lumen and its wet walls clip:
    # the darkest tenth is above overexposed_floor and over overexposed_min_saturated of the field
    # saturates, but the field's median stays well under saturation, which a gain would lift.  Here:
    # the rendered frame lifted by 70 grey levels (capped at 240) with a tenth of the field, its
    # brightest part, clipped at 255.
    image = _lifted(_frame(0), 70)
    field = render_elbow(SCENE, CAMERA, POSES[0]).field_mask
    grey = image.astype(np.float64).mean(axis=2) if image.ndim == 3 else image.astype(np.float64)
    image[field & (grey >= np.percentile(grey[field], 90))] = 255
    quality = _quality(image)
    assert quality.floor > CONFIG.overexposed_floor
    assert quality.saturated >= CONFIG.overexposed_min_saturated
    assert quality.level < CONFIG.overexposed_min_level
    assert quality.reason != "overexposed"
    # Without the median rule (main's gate) the same frame is gated: what the rule decides.
    assert _quality(image, NavConfig(overexposed_min_level=0.0)).reason == "overexposed"


def test_a_lumen_lit_by_the_scene_is_not_over_exposed_without_clipping():
    # Another renderer's colon (SimCol3D) lights its far lumen: floor 0.25, nothing saturated.  The
    # same here: the rendered frame lifted by 70 grey levels, capped at 240 of 255.  Its darkest tenth
    # is above overexposed_floor, but under overexposed_min_saturated of the field clips, so it is no
    # over-exposure; requiring no clipping at all (0) gates it, which is what the rule decides.
    image = _lifted(_frame(0), 70)
    quality = _quality(image)
    assert quality.floor > CONFIG.overexposed_floor
    assert quality.saturated < CONFIG.overexposed_min_saturated
    assert quality.reason != "overexposed"
    # (The median rule off too: the lifted frame's median, 0.5, is also under overexposed_min_level.)
    assert _quality(image, NavConfig(overexposed_min_saturated=0.0, overexposed_min_level=0.0)).reason == "overexposed"


@pytest.mark.parametrize("ceiling, held", [(CONFIG.advance_max_brightening, True), (1e6, False)])
def test_a_sudden_brightening_holds_advance_for_the_window(ceiling, held):
    # The lumen ahead, then the gain tripled: a valid, ungated frame (under advance_max_saturated of it
    # saturates), but its median brightness jumps over advance_max_brightening times the last half
    # second's: no advance for brightening_window_s (15 frames at 30 fps), then the new exposure is the
    # reference and the advance comes back.  With the rule off it never stops.
    sound, bright = (_estimator()(_frame(0, gain=gain)) for gain in (1.0, 3.0))
    levels = [_quality(_frame(0, gain=gain)).level for gain in (1.0, 3.0)]
    assert levels[1] > CONFIG.advance_max_brightening * levels[0]
    # The exposure-jump rule off: tripling the gain clips 0.44 of this grey frame's field (0.002 before),
    # which that rule gates as over-exposure (tests/nav/test_exposure_jump.py); here the brightening alone.
    config = NavConfig(advance_max_brightening=ceiling, exposure_jump=1.0, exposure_release=0.0)
    navigator = Navigator(config, camera=CameraConfig(hfov_deg=CAMERA.hfov_deg))
    sequence = [sound] * 10 + [bright] * 25
    commands = [navigator.update(r, frame=k, timestamp_ns=k * FRAME_NS) for k, r in enumerate(sequence)]
    assert commands[9].advance
    assert all(c.valid and c.reason == "ok" for c in commands[10:])
    window = round(CONFIG.brightening_window_s * 1e9 / FRAME_NS)
    assert [c.advance for c in commands[10:]] == [not held or k >= window for k in range(25)]


def _reference_quality(brightness: np.ndarray, field_mask: np.ndarray, valid_mask: np.ndarray,
                       config: NavConfig) -> FrameQuality:
    """The gates' statistics as the module docstring states them, straightforwardly: np.percentile, masked
    assignments, the grid and the field's blur recomputed for every frame, one tile mask at a time."""
    n_field = int(np.count_nonzero(field_mask))
    if n_field == 0:
        return FrameQuality(contrast=math.nan, saturated=0.0, floor=math.nan, blank=1.0, sharpness=math.nan,
                            reason="dark")
    saturated = float(np.count_nonzero(brightness[field_mask] >= config.saturation_level)) / n_field
    blank = float(np.count_nonzero(field_mask & ~valid_mask)) / n_field

    def grid(array: np.ndarray) -> np.ndarray:
        h, w = array.shape
        array = array.astype(np.float32, copy=False)
        if w <= GRID_WIDTH:
            return array
        return cv2.resize(array, (GRID_WIDTH, max(2, round(h * GRID_WIDTH / w))), interpolation=cv2.INTER_AREA)

    field, light = grid(field_mask.astype(np.float32)), grid(np.where(field_mask, brightness, 0.0))
    inside = field > 0.99
    weight = cv2.GaussianBlur(field, (0, 0), 6.4)
    smooth = cv2.GaussianBlur(light, (0, 0), 6.4) / np.maximum(weight, np.float32(1e-3))
    low, high = (float(v) for v in np.percentile(smooth[inside], (10, 90))) if inside.any() else (0.0, 0.0)
    contrast = (high - low) / (high + low) if high + low > 0.0 else 0.0
    floor, level, upper = ((float(v) / config.saturation_level for v in np.percentile(light[inside], (10, 50, 90)))
                           if inside.any() else (math.nan, math.nan, math.nan))
    floor = min(1.0, floor)

    core = cv2.erode(inside.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    h, w = light.shape
    maps = []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        kernel = np.zeros((9, 9), np.float32)
        for k in range(-4, 5):
            kernel[4 + k * dr, 4 + k * dc] = 1.0
        reblurred = cv2.filter2D(light, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)
        c0, c1 = max(0, -dc), w - max(0, dc)
        here, there = (slice(0, h - dr), slice(c0, c1)), (slice(dr, h), slice(c0 + dc, c1 + dc))
        inner = np.zeros((h, w), bool)
        inner[here] = core[here] & core[there]
        d_f, d_b = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
        d_f[here] = np.abs(light[there] - light[here])
        d_b[here] = np.abs(reblurred[there] - reblurred[here])
        d_f[~inner] = 0.0
        maps.append((d_f, np.maximum(d_f - d_b, 0.0) * inner))

    def directional(region: np.ndarray) -> list[float]:
        sums = [(float(d_f[region].sum()), float(gain[region].sum())) for d_f, gain in maps]
        return [s_v / s_f if s_f > 0.0 else 0.0 for s_f, s_v in sums]

    def whole() -> list[float]:
        sums = [(float(d_f.sum()), float(gain.sum())) for d_f, gain in maps]
        return [s_v / s_f if s_f > 0.0 else 0.0 for s_f, s_v in sums]

    values = whole()
    sharpness = min(values) / max(values) if max(values) >= 0.55 else math.nan
    agreement = math.nan
    if math.isfinite(sharpness) and sharpness < config.blur_sharpness:
        rows, cols = np.nonzero(core)
        row_edges = np.linspace(rows.min(), rows.max() + 1, 4).astype(int)
        col_edges = np.linspace(cols.min(), cols.max() + 1, 4).astype(int)
        agree = judged = 0
        for i in range(3):
            for j in range(3):
                tile = np.zeros(core.shape, bool)
                tile[row_edges[i]:row_edges[i + 1], col_edges[j]:col_edges[j + 1]] = True
                tile &= core
                tile_values = directional(tile) if np.count_nonzero(tile) >= 50 else [0.0]
                if max(tile_values) >= 0.55:
                    judged += 1
                    agree += int(np.argmin(tile_values)) == int(np.argmin(values))
        agreement = agree / judged if judged >= 3 else math.nan
    gates = [("dark", blank > config.dark_fraction), ("overexposed", saturated > config.overexposed_fraction),
             ("covered", contrast < config.covered_contrast),
             ("overexposed", floor > config.overexposed_floor and saturated >= config.overexposed_min_saturated
              and level >= config.overexposed_min_level),
             ("blur", math.isfinite(sharpness) and sharpness < config.blur_sharpness
              and not agreement < config.blur_agreement)]
    reason = next((name for name, failed in gates if failed), "ok")
    if reason not in ("ok", "blur"):
        # Measured for the blur gate alone: not for a frame an earlier gate failed.
        sharpness = agreement = math.nan
    return FrameQuality(contrast=contrast, saturated=saturated, floor=floor, blank=blank, sharpness=sharpness,
                        reason=reason, blur_agreement=agreement, level=level, upper=upper)


def _bits(quality: FrameQuality) -> tuple:
    return tuple(np.float64(v).tobytes() if isinstance(v, float) else v
                 for v in (getattr(quality, name) for name in FrameQuality.__slots__))


def test_the_gates_statistics_are_a_straightforward_readings_bit_for_bit():
    # frame_quality keeps the last field's grid (the field stop is kept from frame to frame) and finds the
    # order statistics its own way; every statistic must still be the straightforward reading's, bit for bit:
    # on sharp, textured, blurred, covered, over-exposed, dark and oriented frames, at the working and the
    # input size, through a change of field stop (a crop), and with the statistics of every tile computed.
    oriented, oriented_estimator = _oriented_frame()
    cropped = _frame(1).copy()
    cropped[:, :40] = 0
    images = [_frame(0), _field_blur(_textured(_frame(1)), 0), _field_blur(_textured(_frame(1)), 15), cropped,
              _field_blur(_textured(_frame(2)), 31), _covered(120), _frame(0, gain=6.0), _dim_frame(0, 6.0),
              _frame(1, gain=0.02), np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8), _frame(2)]
    results = [_estimator()(image) for image in images]
    results += [oriented_estimator(oriented), oriented_estimator(_field_blur(_textured(oriented), 15))]
    reasons = set()
    for config in (CONFIG, NavConfig(blur_sharpness=1.0)):
        for result in results:
            for arrays in ((result.work_brightness, result.work_field_mask, result.work_valid_mask),
                           (result.brightness, result.field_mask, result.valid_mask)):
                found, expected = frame_quality(*arrays, config=config), _reference_quality(*arrays, config)
                assert _bits(found) == _bits(expected), (found, expected)
                reasons.add(found.reason)
    assert reasons == set(GATES) | {"ok"}
