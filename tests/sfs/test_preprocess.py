"""Preprocessing (sfs.preprocess): grayscale, field stop, blanking, saliva highlights."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sfs.config import CameraConfig, PreprocessConfig
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.preprocess import (
    FieldStop,
    _kasa_circle,
    field_stop_mask,
    fit_field_stop,
    highlight_mask,
    highlight_window_px,
    preprocess,
    saturated_spot_mask,
    to_gray,
)
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from tests.sfs.scenes import DIM_POSE, dim_rendering, sphere, to_uint8

NO_STOP = PreprocessConfig(field_stop=False)
#: The navigation benchmark's textured oral elbow (benchmarks/bench_nav.py).
HARD_SCENE = ElbowScene(albedo_variation=0.35, albedo_seed=3)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _vignetted(height: int = 240, width: int = 320, *, seed: int = 0) -> np.ndarray:
    """A smooth lit wall with mild noise: brightness 0.3..0.8, no highlights, float32."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:height, :width].astype(np.float32)
    r2 = ((x - width / 2) / width) ** 2 + ((y - height / 2) / height) ** 2
    wall = 0.8 - 1.5 * r2 + 0.05 * np.sin(x / 17.0) * np.cos(y / 23.0)
    return np.clip(wall + rng.normal(0.0, 1.0 / 255.0, wall.shape), 0.0, 1.0).astype(np.float32)


# --- grayscale and camera response -------------------------------------------------------

def test_bgr_matches_opencv_luma():
    rng = np.random.default_rng(1)
    bgr = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
    expected = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0
    gray = to_gray(bgr)
    assert gray.dtype == np.float32
    # cvtColor rounds to an 8-bit level; to_gray returns that level exactly.
    assert np.abs(gray - expected).max() < 1e-6


def test_bgra_ignores_alpha():
    rng = np.random.default_rng(2)
    bgr = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    bgra = np.dstack([bgr, rng.integers(0, 256, (16, 16), dtype=np.uint8)])
    assert np.array_equal(to_gray(bgra), to_gray(bgr))


def test_uint16_and_uint8_agree_on_the_same_levels():
    levels = np.arange(256, dtype=np.uint16).reshape(16, 16)
    gray8 = to_gray(levels.astype(np.uint8))
    gray16 = to_gray(levels * 257)  # 8-bit level v is 16-bit level 257 v: same fraction of full scale
    assert np.abs(gray8 - gray16).max() < 1e-6


def test_gamma_linearizes_brightness():
    image = np.full((16, 16), 128, np.uint8)
    pre = preprocess(image, NO_STOP, CameraConfig(gamma=2.2))
    assert abs(float(pre.brightness[8, 8]) - (128 / 255) ** 2.2) < 1e-5
    assert abs(float(pre.gray[8, 8]) - 128 / 255) < 1e-6


# --- field stop --------------------------------------------------------------------------

def _with_circular_stop(wall: np.ndarray, *, radius: float, centre_y: float) -> tuple[np.ndarray, np.ndarray]:
    height, width = wall.shape
    y, x = np.mgrid[:height, :width]
    field = (x - (width - 1) / 2) ** 2 + (y - centre_y) ** 2 <= radius**2
    return np.where(field, wall, 0.0).astype(np.float32), field


def test_field_stop_found_on_a_circular_view():
    image, field = _with_circular_stop(_vignetted(), radius=110.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    assert _iou(found, field) > 0.99


def test_field_stop_found_on_a_circle_cut_by_the_sensor():
    # The circle is wider than the image is tall: cut at top and bottom ("cropped" view).
    image, field = _with_circular_stop(_vignetted(), radius=150.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    assert _iou(found, field) > 0.99


def test_field_stop_circle_survives_a_dark_lumen_touching_the_border():
    wall = _vignetted()
    y, x = np.mgrid[:240, :320]
    wall[(x - 160) ** 2 + (y - 225) ** 2 < 30**2] = 0.0  # lumen reaching the stop at the bottom
    image, field = _with_circular_stop(wall, radius=110.0, centre_y=119.5)
    found = field_stop_mask(image, threshold=0.04)
    # The robust disc fit keeps the lumen inside the field instead of calling it stop.
    assert _iou(found, field) > 0.99


def test_field_stop_found_on_a_rectangular_crop():
    wall = _vignetted()
    field = np.zeros(wall.shape, bool)
    field[:, 40:280] = True
    found = field_stop_mask(np.where(field, wall, 0.0).astype(np.float32), threshold=0.04)
    assert _iou(found, field) > 0.99


def _fading_lumen(wall: np.ndarray, *, centre: tuple[float, float], radius: float) -> np.ndarray:
    """Darken ``wall`` into a lumen: black (noise only) within ``radius``, fading back over 25 px."""
    height, width = wall.shape
    y, x = np.mgrid[:height, :width]
    distance = np.hypot(x - centre[0], y - centre[1])
    fade = np.clip((distance - radius) / 25.0, 0.0, 1.0)
    noise = np.abs(np.random.default_rng(5).normal(0.0, 1.0 / 255.0, wall.shape))
    return (wall * fade + np.where(fade == 0.0, noise, 0.0)).astype(np.float32)


def test_field_stop_crop_keeps_a_fading_lumen_at_its_edge():
    # A rectangular crop whose left edge the lumen reaches: the crop is the field, the lumen inside it.
    wall = _fading_lumen(_vignetted(), centre=(50.0, 120.0), radius=30.0)
    field = np.zeros(wall.shape, bool)
    field[:, 40:280] = True
    found = field_stop_mask(np.where(field, wall, 0.0).astype(np.float32), threshold=0.04)
    assert _iou(found, field) > 0.99


def test_field_stop_of_an_irregular_sharp_stop_keeps_its_shape():
    # Neither circle nor rectangle (a hexagonal stop): the dark border itself is the stop.
    wall = _vignetted()
    hexagon = cv2.ellipse2Poly((160, 120), (115, 115), 0, 0, 360, 60)
    field = cv2.fillConvexPoly(np.zeros(wall.shape, np.uint8), hexagon, 1).astype(bool)
    found = field_stop_mask(np.where(field, wall, 0.0).astype(np.float32), threshold=0.04)
    assert _iou(found, field) > 0.99


def test_dark_frame_has_an_empty_field():
    # Lens covered: no pixel of the frame can be told from the stop.
    assert not field_stop_mask(np.zeros((240, 320), np.float32), threshold=0.04).any()


@pytest.mark.parametrize(("field_stop", "pose"), [
    ("circle", TipPose(s_mm=80.0, yaw_deg=25.0, pitch_deg=20.0)),
    ("circle", TipPose(s_mm=65.0, yaw_deg=-25.0, pitch_deg=25.0)),
    ("crop", TipPose(s_mm=70.0, yaw_deg=30.0)),
])
def test_field_stop_of_a_rendered_elbow_with_the_lumen_on_the_border(field_stop, pose):
    # The tip swung toward the wall puts the dark lumen against the field stop (the
    # navigation benchmark's hard frames); the former border-connected rule cut it out
    # (IoU 0.85-0.87, 4-6 % of the lumen kept).  Measured now: IoU >= 0.997, >= 99.7 %
    # of the lumen kept.  Bounds: IoU >= 0.98 with the renderer's field, >= 98 % of the
    # lumen (field pixels darker than the stop threshold) inside the found field.
    camera = EndoscopeCamera(width=320, height=240, field_stop=field_stop, light_offset_mm=(2.0, 1.0),
                             noise_sigma=1.0)
    rendering = render_elbow(HARD_SCENE, camera, pose, seed=1)
    gray = to_gray(rendering.image)
    lumen = rendering.field_mask & (gray < 0.04)
    assert lumen.sum() > 0.05 * rendering.field_mask.sum()
    found = field_stop_mask(gray, threshold=0.04)
    assert _iou(found, rendering.field_mask) >= 0.98
    assert (found & lumen).sum() >= 0.98 * lumen.sum()


def test_rendered_elbow_without_a_stop_keeps_the_lumen_at_the_image_edge():
    camera = EndoscopeCamera(width=320, height=240, field_stop="none", light_offset_mm=(2.0, 1.0), noise_sigma=1.0)
    rendering = render_elbow(HARD_SCENE, camera, TipPose(s_mm=80.0, yaw_deg=25.0, pitch_deg=20.0), seed=1)
    gray = to_gray(rendering.image)
    assert (gray < 0.04).mean() > 0.1  # the lumen reaches the image's edge
    assert field_stop_mask(gray, threshold=0.04).all()


def test_no_field_stop_gives_an_all_true_mask():
    assert field_stop_mask(_vignetted(), threshold=0.04).all()


def test_field_stop_disabled_by_config():
    image, _ = _with_circular_stop(_vignetted(), radius=110.0, centre_y=119.5)
    pre = preprocess(image, NO_STOP, CameraConfig())
    assert pre.field_mask.all()


# --- blanking ----------------------------------------------------------------------------

def test_dark_pixels_inside_the_field_are_blank():
    wall = _vignetted()
    wall[100:140, 140:180] = 0.01  # below dark_threshold 0.02, not connected to the border
    pre = preprocess(wall, PreprocessConfig(), CameraConfig())
    assert pre.field_mask[100:140, 140:180].all()
    assert not pre.valid_mask[100:140, 140:180].any()
    assert pre.valid_mask.sum() == wall.size - 40 * 40


# --- saliva highlights -------------------------------------------------------------------

def _add_spots(image: np.ndarray, *, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Add small Gaussian specular spots (sigma 1.5 px, +0.6 peak); return image and spot mask."""
    rng = np.random.default_rng(seed)
    height, width = image.shape
    y, x = np.mgrid[:height, :width]
    spots = np.zeros(image.shape, np.float32)
    for _ in range(count):
        cy, cx = rng.uniform(20, height - 20), rng.uniform(20, width - 20)
        spots += np.exp(-((y - cy) ** 2 + (x - cx) ** 2) / (2 * 1.5**2)).astype(np.float32)
    return np.clip(image + 0.6 * spots, 0.0, 1.0).astype(np.float32), spots > 0.1


def test_highlights_are_replaced_by_their_surroundings():
    clean = _vignetted()
    spotted, spot_mask = _add_spots(clean, count=15, seed=4)
    pre = preprocess(spotted, NO_STOP, CameraConfig())
    before = np.abs(spotted - clean)[spot_mask].mean()
    after = np.abs(pre.brightness - clean)[spot_mask].mean()
    # Measured: 0.21 -> 0.017 (0.054 when the nearest non-outlier may be a spot's faint
    # tail; the replacement now comes from at least 2 px away from any outlier).
    # Bound: at least 65 % of the spots' error removed, at most 1.5x the spot area flagged.
    assert after < 0.35 * before
    assert pre.highlight_mask.sum() < 1.5 * spot_mask.sum()
    assert (pre.highlight_mask & ~spot_mask).sum() < 0.1 * spot_mask.sum()


def test_clean_image_is_left_untouched():
    clean = _vignetted()
    pre = preprocess(clean, NO_STOP, CameraConfig())
    # Noise of 1 grey level must not look like saliva: at most 0.1 % flagged, each
    # replaced value within 3 grey levels of the original.
    assert pre.highlight_mask.mean() < 1e-3
    assert np.abs(pre.brightness - clean).max() <= 3.0 / 255.0


def test_clean_sphere_rim_is_not_a_highlight():
    # A lit object's silhouette against black must not look like a bright outlier.
    image = to_uint8(sphere().brightness)
    pre = preprocess(image, NO_STOP, CameraConfig())
    assert not pre.highlight_mask.any()


def test_flat_image_flags_nothing():
    # MAD = 0 everywhere: the one-grey-level floor keeps a flat frame clean.
    pre = preprocess(np.full((64, 64), 100, np.uint8), NO_STOP, CameraConfig())
    assert not pre.highlight_mask.any()


def test_saturated_patch_larger_than_the_window_is_replaced():
    # A flat saturated disc 24 px across on a bright wall: inside it the 15 px window's
    # median is itself saturated, so the paper's rule alone flags only its rim (26 %).
    clean = _vignetted()
    y, x = np.mgrid[:240, :320]
    distance = np.hypot(x - 160.0, y - 120.0)
    lobe = np.where(distance <= 12.0, 1.0, np.exp(-((distance - 12.0) ** 2) / 8.0))
    spotted = np.maximum(clean, lobe).astype(np.float32)
    patch = np.abs(spotted - clean) > 3.0 / 255.0
    gray8 = np.round(spotted * 255.0).astype(np.uint8)
    paper_only = highlight_mask(gray8, np.ones(clean.shape, bool), window=15, k=3.0)
    assert (paper_only & patch).sum() < 0.5 * patch.sum()
    pre = preprocess(spotted, NO_STOP, CameraConfig())
    # Measured: 93 % of the patch flagged (its faint tail is not), error 0.19 -> 0.013.
    # Bounds: >= 90 % flagged, >= 90 % of the error removed.
    assert (pre.highlight_mask & patch).sum() >= 0.9 * patch.sum()
    assert np.abs(pre.brightness - clean)[patch].mean() < 0.1 * np.abs(spotted - clean)[patch].mean()


SPOT_POSE = TipPose(s_mm=53.0, offset_mm=(-3.4, -2.8), yaw_deg=18.0, pitch_deg=9.0)
BENCH_CAMERA = EndoscopeCamera(width=320, height=240, light_offset_mm=(2.0, 1.0), noise_sigma=1.0)


@pytest.mark.parametrize("seed", [7, 8])
def test_rendered_wet_spots_are_replaced(seed):
    # The renderer's default saliva droplets (12, up to ~25 px across, many saturated)
    # against the same frame rendered without them (same seed, same sensor noise).
    # Error on the pixels the spots raised by more than 3 grey levels, measured:
    # paper's rule alone 0.96 / 0.81 of the raw error (seeds 7 / 8), now 0.57 / 0.38.
    # Bound: at most 0.7 of the raw error left.
    spotted = render_elbow(HARD_SCENE, BENCH_CAMERA, SPOT_POSE, highlights=12, seed=seed)
    clean = to_gray(render_elbow(HARD_SCENE, BENCH_CAMERA, SPOT_POSE, seed=seed).image)
    pre = preprocess(spotted.image, PreprocessConfig(), CameraConfig())
    raised = spotted.highlight_mask & pre.valid_mask & (np.abs(pre.gray - clean) > 3.0 / 255.0)
    assert raised.sum() > 300
    before = np.abs(pre.gray - clean)[raised].mean()
    after = np.abs(pre.brightness - clean)[raised].mean()
    assert after <= 0.7 * before


def test_clean_rendering_is_left_untouched():
    # The same frame without spots: no pixel flagged, by either rule.
    pre = preprocess(render_elbow(HARD_SCENE, BENCH_CAMERA, SPOT_POSE, seed=7).image, PreprocessConfig(),
                     CameraConfig())
    assert not pre.highlight_mask.any()
    assert np.array_equal(pre.brightness, pre.gray)


def test_over_exposure_is_not_a_specular_spot():
    # 40x the light: ~93 % of the field saturates.  That is over-exposure, which navigation
    # must see as saturated brightness, not a spot to paint over.
    camera = EndoscopeCamera(width=320, height=240, light_offset_mm=(2.0, 1.0), noise_sigma=1.0,
                             light_power=40.0 * BENCH_CAMERA.light_power)
    pre = preprocess(render_elbow(HARD_SCENE, camera, SPOT_POSE, seed=7).image, PreprocessConfig(), CameraConfig())
    gray8 = np.round(pre.gray * 255.0).astype(np.uint8)
    assert (gray8[pre.field_mask] >= 250).mean() > 0.8
    assert not saturated_spot_mask(gray8, pre.valid_mask).any()
    assert np.array_equal(pre.brightness >= 0.98, pre.gray >= 0.98)


def test_dark_outliers_are_kept():
    clean = _vignetted()
    dark = clean.copy()
    dark[118:122, 158:162] -= 0.3  # a small shadow: shading signal, not saliva
    pre = preprocess(dark, NO_STOP, CameraConfig())
    assert not pre.highlight_mask[118:122, 158:162].any()
    assert np.array_equal(pre.brightness[118:122, 158:162], dark[118:122, 158:162])


# --- bad inputs --------------------------------------------------------------------------

def test_rejects_wrong_ndim():
    with pytest.raises(ImageFormatError, match="shape"):
        to_gray(np.zeros((4, 16, 16, 3), np.uint8))


def test_rejects_wrong_channel_count():
    with pytest.raises(ImageFormatError, match="shape"):
        to_gray(np.zeros((16, 16, 2), np.uint8))


def test_rejects_empty_image():
    with pytest.raises(ImageFormatError, match=">= 8"):
        to_gray(np.zeros((0, 16), np.uint8))


def test_rejects_tiny_image():
    with pytest.raises(ImageFormatError, match=">= 8"):
        to_gray(np.zeros((4, 16), np.uint8))


def test_rejects_integer_dtype_other_than_uint8_uint16():
    with pytest.raises(ImageFormatError, match="dtype"):
        to_gray(np.zeros((16, 16), np.int32))


def test_rejects_nan():
    image = np.full((16, 16), 0.5, np.float32)
    image[3, 3] = np.nan
    with pytest.raises(ImageFormatError, match="NaN"):
        to_gray(image)


def test_rejects_float_out_of_range():
    with pytest.raises(ImageFormatError, match=r"\[0, 1\]"):
        to_gray(np.full((16, 16), 255.0, np.float32))


def test_rejects_non_array():
    with pytest.raises(ImageFormatError, match="numpy array"):
        to_gray([[0, 1], [2, 3]])  # type: ignore[arg-type]


# --- the field stop's circle fit ------------------------------------------------------------

def test_circle_fit_equals_the_least_squares_solution_on_pixel_arcs():
    # The centred normal equations against np.linalg.lstsq on the raw coordinates (the
    # algebraic Kasa fit both solve), on rounded pixel coordinates of arcs from 30 to 360
    # degrees: measured max difference 2.4e-9 px over 2000 arcs; bound 1e-6 px.
    rng = np.random.default_rng(7)
    for _ in range(200):
        count, arc, radius = rng.integers(20, 2000), rng.uniform(0.5, 2 * np.pi), rng.uniform(50.0, 400.0)
        angle = rng.uniform(0.0, arc, count)
        x = np.round(rng.uniform(0, 640) + radius * np.cos(angle))
        y = np.round(rng.uniform(0, 480) + radius * np.sin(angle))
        solution, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), x * x + y * y, rcond=None)
        cx, cy = solution[0] / 2.0, solution[1] / 2.0
        expected = (cx, cy, np.sqrt(solution[2] + cx * cx + cy * cy))
        np.testing.assert_allclose(_kasa_circle(x, y), expected, rtol=0.0, atol=1e-6)


def test_collinear_points_have_no_circle():
    x = np.arange(30.0)
    assert _kasa_circle(x, 2.0 * x + 5.0) is None



# --- the highlight window follows the focal length (issue 14) -------------------------------

@pytest.mark.parametrize(("fx", "expected"), [(120.0, 15), (320.0, 41), (160.0, 21), (80.0, 15), (1e4, 1251)])
def test_the_highlight_window_is_a_fraction_of_the_focal_length(fx, expected):
    # 0.125 of fx, odd: 15 px at the default working size (240 px wide, 90 degrees), never below 15.
    assert highlight_window_px(PreprocessConfig(), fx) == expected


@pytest.mark.parametrize(("shape", "expected"), [((240, 320), 239), ((121, 160), 121), ((20, 20), 19), ((8, 8), 15)])
def test_the_highlight_window_of_an_orthographic_camera_is_at_most_the_image(shape, expected):
    # fx 1e6 (a stand-in orthographic camera) would ask for a 125,000-px window.
    assert highlight_window_px(PreprocessConfig(), 1e6, shape) == expected


@pytest.mark.parametrize("fraction", [0.0, -0.1, 1.5, "wide"])
def test_rejects_a_bad_highlight_window(fraction):
    with pytest.raises(SFSConfigError, match="highlight_window_f"):
        PreprocessConfig(highlight_window_f=fraction)


def _rendered_gray(field_stop: str = "circle") -> np.ndarray:
    camera = EndoscopeCamera(width=240, height=180, field_stop=field_stop, noise_sigma=1.0)
    return to_gray(render_elbow(ElbowScene(), camera, TipPose(s_mm=6.0), seed=2).image)


def test_a_fitted_circular_stop_holds_for_its_own_frame_and_not_for_a_dark_one():
    gray = _rendered_gray()
    stop = fit_field_stop(gray, threshold=0.04)
    assert stop.circle is not None
    np.testing.assert_array_equal(stop.mask, field_stop_mask(gray, threshold=0.04))
    assert stop.holds(gray)
    assert not stop.holds(np.zeros_like(gray))  # lens covered: nothing lit on the rim
    assert not stop.holds(np.full_like(gray, 0.5))  # stop gone: lit all around it
    assert not stop.holds(gray[:, :-8])  # another size


def test_a_stop_that_is_not_a_circle_never_holds():
    gray = _rendered_gray("none")
    stop = fit_field_stop(gray, threshold=0.04)
    assert stop.circle is None and stop.mask.all()
    assert not stop.holds(gray)


def test_a_kept_mask_is_read_only():
    stop = fit_field_stop(_rendered_gray(), threshold=0.04)
    with pytest.raises(ValueError, match="read-only"):
        stop.mask[0, 0] = True


def test_a_circular_stop_without_its_frame_is_rejected():
    mask = np.ones((180, 240), bool)
    with pytest.raises(ImageFormatError, match="fit_field_stop"):
        FieldStop(mask, 0.04, circle=(120.0, 90.0, 89.0), crop=(0, 180, 0, 240))


def test_preprocess_uses_a_given_field_mask():
    gray = _rendered_gray()
    mask = fit_field_stop(gray, threshold=0.04).mask
    given = preprocess(gray, PreprocessConfig(), CameraConfig(), field_mask=mask)
    fitted = preprocess(gray, PreprocessConfig(), CameraConfig())
    assert given.field_mask is mask
    for name in ("brightness", "valid_mask", "highlight_mask"):
        np.testing.assert_array_equal(getattr(given, name), getattr(fitted, name))


@pytest.mark.parametrize("field_mask", [np.ones((180, 200), bool), np.ones((180, 240), np.uint8), [[True]]])
def test_preprocess_rejects_a_field_mask_that_does_not_fit(field_mask):
    with pytest.raises(ImageFormatError, match="field_mask"):
        preprocess(_rendered_gray(), PreprocessConfig(), CameraConfig(), field_mask=field_mask)


@pytest.mark.parametrize("seed", range(6))
def test_saturated_spots_in_their_box_are_those_of_the_whole_frame(seed):
    # The spot search runs on the box of the saturated pixels widened by the ring; its mask must be
    # the one the same search gives on the whole frame: spots of every size (some over the area
    # cap), near the edges, close enough for their rings to overlap, and, for seed 5, over 255
    # regions (the uint16 label path).  Whole-frame search: _spots_in on the whole frame.
    from sfs.preprocess import _SPOT_MAX_AREA, _spots_in, saturated_spot_mask

    rng = np.random.default_rng(seed)
    height, width = 120, 160
    gray8 = rng.integers(60, 200, (height, width)).astype(np.uint8)
    valid = np.ones((height, width), bool)
    valid[:, :6] = False
    valid[rng.random((height, width)) < 0.05] = False
    count = 400 if seed == 5 else 3 if seed == 4 else 12
    for _ in range(count):
        # Seed 4: three spots in the lower right quarter only (a box well inside the frame).
        low_y, low_x = (height // 2, width // 2) if seed == 4 else (0, 0)
        y, x = rng.integers(low_y, height), rng.integers(low_x, width)
        radius = 0 if seed == 5 else int(rng.integers(0, 6))
        gray8[max(y - radius, 0):y + radius + 1, max(x - radius, 0):x + radius + 1] = rng.integers(250, 256)
    saturated = (gray8 >= 250) & valid
    whole = _spots_in(gray8, valid, saturated, _SPOT_MAX_AREA * np.count_nonzero(valid))
    assert whole.any()
    np.testing.assert_array_equal(saturated_spot_mask(gray8, valid), whole)


def test_field_stop_of_a_dark_rendered_view_is_the_renderers():
    # Most of the rim is below the stop threshold (0.04) there: the lit disc merges with the stop's
    # black and the fit at 0.04 alone found no circle (the whole frame the field, 41 % of it wrong).
    # The rim is still lit above the stop's black, so the fit retried at a lower threshold finds it.
    # Bounds: IoU >= 0.98 with the renderer's field.
    gray, truth = dim_rendering(DIM_POSE, seed=10)
    rim = truth & ~cv2.erode(truth.view(np.uint8), np.ones((7, 7), np.uint8)).view(bool)
    assert np.mean(gray[rim] >= 0.04) < 0.5  # a dark rim: most of it under the threshold
    stop = fit_field_stop(gray, threshold=0.04)
    assert stop.circle is not None
    assert _iou(stop.mask, truth) >= 0.98
    # Found below the threshold: a dark frame's guess, fitted anew on the next frame.
    assert stop.provisional and not stop.holds(gray)
