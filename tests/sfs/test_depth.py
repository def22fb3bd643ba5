"""The depth contract (sfs.depth): every model, the working size, bad inputs."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from sfs.config import WORK_WIDTH, CameraConfig, SFSConfig
from sfs.depth import MODELS, DepthEstimator, DepthResult, estimate_depth, normalize_depth
from sfs.errors import ImageFormatError, SFSConfigError
from sfs.preprocess import fit_field_stop
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from tests.sfs.scenes import DIM_CAMERA, DIM_POSE, dim_rendering, fitted_pearson, to_uint8

CAMERA = EndoscopeCamera(width=160, height=120)


@pytest.fixture(scope="module")
def elbow():
    """An endoscope frame inside the oral elbow (circular field stop, dark lumen ahead)."""
    return render_elbow(ElbowScene(), CAMERA, TipPose(s_mm=5.0), seed=1)


def _config(model: str, **changes) -> SFSConfig:
    return SFSConfig(model=model, camera=CameraConfig(intrinsics=CAMERA.intrinsics), **changes)


def _check_contract(result: DepthResult, shape: tuple[int, int], model: str) -> None:
    assert result.model == model
    assert result.depth.dtype == np.float32 and result.depth.shape == shape
    assert result.brightness.dtype == np.float32 and result.brightness.shape == shape
    for mask in (result.field_mask, result.valid_mask, result.highlight_mask):
        assert mask.dtype == bool and mask.shape == shape
    finite = result.depth[result.valid_mask]
    assert np.isfinite(finite).all() and finite.min() >= 0.0 and finite.max() <= 1.0
    assert np.array_equal(result.valid_mask, ~np.isnan(result.depth))
    assert not (result.valid_mask & ~result.field_mask).any()
    assert result.side_view.profile_y.shape == (shape[0],) and result.side_view.profile_x.shape == (shape[1],)
    assert result.top_view.levels.shape == shape
    assert np.array_equal(result.top_view.levels < 0, ~result.valid_mask)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_contract_for_each_model(elbow, model):
    result = DepthEstimator(_config(model))(elbow.image)
    _check_contract(result, elbow.image.shape[:2], model)
    # NaN outside the field stop; both ends of the range used.
    assert np.isnan(result.depth[~elbow.field_mask]).all()
    assert np.nanmin(result.depth) == 0.0 and np.nanmax(result.depth) == 1.0


@pytest.mark.parametrize("model", sorted(MODELS))
def test_depth_follows_the_rendered_truth(elbow, model):
    result = DepthEstimator(_config(model))(elbow.image)
    mask = result.valid_mask & np.isfinite(elbow.depth)
    # Measured on this frame: paper r = 0.90, inverse-sqrt r = 0.94.  Bound 0.8: the
    # deep end must be the lumen, and the walls must deepen toward it.
    assert fitted_pearson(result.depth, elbow.depth, mask) > 0.8


@pytest.mark.parametrize("model", sorted(MODELS))
def test_work_size_returns_the_input_size(elbow, model):
    full = DepthEstimator(_config(model))(elbow.image)
    small = DepthEstimator(_config(model, work_size=(80, 60)))(elbow.image)
    _check_contract(small, elbow.image.shape[:2], model)
    both = small.valid_mask & full.valid_mask
    # Half the resolution, the same depth map: r > 0.95 against the full-size result.
    assert fitted_pearson(small.depth, full.depth, both) > 0.95


def test_gray_and_colour_inputs_agree(elbow):
    gray = cv2.cvtColor(elbow.image, cv2.COLOR_BGR2GRAY)
    estimator = DepthEstimator(_config("paper"))
    # Equal up to float32 FFT round-off (pocketfft's SIMD path depends on buffer alignment).
    np.testing.assert_allclose(estimator(gray).depth, estimator(elbow.image).depth, atol=1e-6, equal_nan=True)


def test_estimator_is_repeatable_and_leaves_the_input_alone(elbow):
    image = elbow.image.copy()
    estimator = DepthEstimator(_config("inverse-sqrt"))
    first = estimator(image)
    second = estimator(image)
    np.testing.assert_array_equal(first.depth, second.depth)
    np.testing.assert_array_equal(image, elbow.image)


def test_estimate_depth_uses_the_default_config(elbow):
    result = estimate_depth(elbow.image)
    assert result.model == SFSConfig().model
    _check_contract(result, elbow.image.shape[:2], result.model)


def test_normalize_maps_the_robust_range_to_unit():
    raw = np.linspace(-5.0, 5.0, 10000).reshape(100, 100)
    raw[0, 0] = 1e6  # one spike must not squeeze the rest
    depth = normalize_depth(raw, np.ones(raw.shape, bool))
    assert depth[0, 0] == 1.0
    # 1st..99th percentile -> 0..1: the middle of the ramp stays within 1 % of 0.5.
    assert float(np.median(depth)) == pytest.approx(0.5, abs=0.01)
    assert (depth == 0.0).mean() == pytest.approx(0.01, abs=0.005)


def test_normalize_flat_depth_is_nearest():
    depth = normalize_depth(np.full((8, 8), 3.0), np.ones((8, 8), bool))
    assert np.all(depth == 0.0)


def test_no_valid_pixel_gives_all_nan():
    result = estimate_depth(np.zeros((32, 32), np.uint8))
    assert np.isnan(result.depth).all() and not result.valid_mask.any()
    assert np.isnan(result.side_view.profile_y).all()


def test_rejects_a_config_that_is_not_sfsconfig():
    with pytest.raises(SFSConfigError, match="SFSConfig"):
        DepthEstimator({"model": "paper"})  # type: ignore[arg-type]


def test_rejects_bad_image():
    with pytest.raises(ImageFormatError, match="dtype"):
        DepthEstimator(SFSConfig())(np.zeros((32, 32), np.int64))


def test_unregistered_model_is_a_config_error(monkeypatch):
    # A name sfs.config accepts but the registry lacks (a model module left out).
    monkeypatch.delitem(MODELS, "near-light")
    with pytest.raises(SFSConfigError, match="not available"):
        DepthEstimator(SFSConfig(model="near-light"))


# --- the working size ---------------------------------------------------------------------

@pytest.mark.parametrize(("work_size", "input_hw", "expected"), [
    ("auto", (480, 640), (WORK_WIDTH, round(480 * WORK_WIDTH / 640))),
    ("auto", (720, 1280), (WORK_WIDTH, round(720 * WORK_WIDTH / 1280))),
    ("auto", (475, 475), (WORK_WIDTH, WORK_WIDTH)),
    ("auto", (120, WORK_WIDTH), (WORK_WIDTH, 120)),  # not wider than WORK_WIDTH: the input size
    ("auto", (10, 4 * WORK_WIDTH), (WORK_WIDTH, 10)),  # the height floor never exceeds the input height
    ("full", (720, 1280), (1280, 720)),
    ((200, 100), (480, 640), (200, 100)),
])
def test_working_size(work_size, input_hw, expected):
    assert SFSConfig(work_size=work_size).working_size(*input_hw) == expected


def test_auto_is_the_default_and_keeps_a_narrow_input_at_full_size(elbow):
    # The 160x120 test frame is narrower than WORK_WIDTH: "auto" and "full" are the same run.
    assert SFSConfig().work_size == "auto"
    auto = DepthEstimator(_config("near-light"))(elbow.image)
    full = DepthEstimator(_config("near-light", work_size="full"))(elbow.image)
    np.testing.assert_array_equal(auto.depth, full.depth)


def test_auto_work_size_of_a_wide_frame_follows_the_full_size_depth():
    camera = EndoscopeCamera(width=640, height=480)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=12.0), highlights=6, seed=2)
    config = SFSConfig(camera=CameraConfig(intrinsics=camera.intrinsics))
    auto = DepthEstimator(config)(rendering.image)
    _check_contract(auto, (480, 640), config.model)
    full = DepthEstimator(replace(config, work_size="full"))(rendering.image)
    # Measured: r 0.98 against the truth at both sizes on this frame; bound 0.95 (the accuracy
    # benchmark compares them on many frames).
    for result in (auto, full):
        assert fitted_pearson(result.depth, rendering.depth, result.valid_mask & np.isfinite(rendering.depth)) > 0.95


@pytest.mark.parametrize("work_size", ["half", "", None, (320,), (320, 240, 1), (320.0, 240), (8, 240), [320, 240]])
def test_rejects_a_bad_work_size(work_size):
    with pytest.raises(SFSConfigError, match="work_size"):
        SFSConfig(work_size=work_size)


# --- the working size's own pinhole (issue 14) ---------------------------------------------

def test_a_non_proportional_working_size_has_its_own_pinhole():
    # 640x480 at 90 degrees has fx = fy = 320; squeezed to 320x320, x halves and y shrinks by 2/3.
    fx, fy, cx, cy = CameraConfig().working_pinhole((480, 640), (320, 320))
    assert (fx, fy) == pytest.approx((160.0, 320.0 * 320 / 480))
    assert (cx, cy) == pytest.approx((159.5, 159.5))
    # Proportional resizes agree with the field of view evaluated at the working size.
    assert CameraConfig().working_pinhole((480, 640), (180, 240)) == pytest.approx(CameraConfig().pinhole(180, 240))


def test_a_non_proportional_working_size_measures_like_a_proportional_one():
    camera = EndoscopeCamera(width=640, height=480)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=12.0), highlights=6, seed=2)
    scores = {}
    for work_size in ((320, 240), (320, 320), (240, 320)):
        result = DepthEstimator(SFSConfig(work_size=work_size))(rendering.image)
        _check_contract(result, (480, 640), result.model)
        assert result.work_depth.shape == (work_size[1], work_size[0])
        scores[work_size] = fitted_pearson(result.depth, rendering.depth,
                                           result.valid_mask & np.isfinite(rendering.depth))
    # Measured: r 0.976 (320x240), 0.972 (320x320), 0.973 (240x320).  (With the old fy of a
    # squeezed image, 160 instead of 213.3, 0.973 at 320x320: the near-light correction is
    # mild, so the wrong rays hardly showed in r; the ray cosines and Rerun's pinhole did.)
    assert min(scores.values()) > 0.95
    assert max(scores.values()) - min(scores.values()) < 0.01


def test_the_result_carries_the_working_size_and_resizes_on_demand():
    camera = EndoscopeCamera(width=640, height=480)
    rendering = render_elbow(ElbowScene(), camera, TipPose(s_mm=12.0), seed=3)
    result = DepthEstimator(SFSConfig())(rendering.image)
    assert result.input_shape == (480, 640) and result.work_shape == (180, WORK_WIDTH)
    assert result.work_intrinsics == pytest.approx(CameraConfig().pinhole(180, WORK_WIDTH))
    assert result.intrinsics == pytest.approx(CameraConfig().pinhole(480, 640))
    # The input-size depth is the linear resize of the working one, computed once.
    expected = cv2.resize(result.work_depth, (640, 480), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(result.depth, expected)
    assert result.depth is result.depth
    assert np.array_equal(result.work_valid_mask, ~np.isnan(result.work_depth))
    assert result.work_top_view.levels.shape == (180, WORK_WIDTH)
    with pytest.raises(AttributeError, match="read-only"):
        result.model = "paper"  # type: ignore[misc]


def test_a_result_built_at_one_size_is_its_own_working_size(elbow):
    built = DepthEstimator(_config("near-light"))(elbow.image)
    again = DepthResult(depth=built.depth, brightness=built.brightness, field_mask=built.field_mask,
                        valid_mask=built.valid_mask, highlight_mask=built.highlight_mask, side_view=built.side_view,
                        top_view=built.top_view, model=built.model)
    assert again.work_depth is again.depth and again.input_shape == again.work_shape == elbow.image.shape[:2]
    assert again.top_view is built.top_view and again.intrinsics is None


# --- the kept field stop (DepthEstimator re-fits only when a frame disagrees with it) ------------------

STREAM_CAMERA = EndoscopeCamera(width=240, height=180, noise_sigma=1.0)


def _narrowed(image: np.ndarray, *, scale: float = 1.0, shift: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """``image`` seen through a circular stop ``scale`` times the inscribed one, its centre moved by ``shift`` px."""
    height, width = image.shape[:2]
    y, x = np.mgrid[:height, :width]
    radius = scale * (min(height, width) - 1) / 2.0
    inside = (x - (width - 1) / 2.0 - shift[0]) ** 2 + (y - (height - 1) / 2.0 - shift[1]) ** 2 <= radius**2
    return np.where(inside[:, :, None], image, 0).astype(np.uint8)


@pytest.fixture(scope="module")
def moving_tip():
    """Twelve frames of a tip advancing and swaying (the scope's circular stop throughout)."""
    return [render_elbow(ElbowScene(), STREAM_CAMERA, TipPose(s_mm=4.0 + 2.0 * k, yaw_deg=6.0 * np.sin(k / 2.0)),
                         seed=10 + k) for k in range(12)]


def test_a_kept_field_stop_measures_like_a_fit_every_frame(moving_tip):
    # Measured on these frames: the kept mask differs from each frame's own fit by 0-4 rim pixels of
    # 43200, the depth by more than 0.01 on at most 0.4 % of the valid pixels (the near-light
    # correction next to those pixels), r against the truth by less than 0.0005.  Bounds: 0.05 % of
    # the pixels, 1 % of the valid ones, r at most 0.002 lower.
    estimator = DepthEstimator(SFSConfig())
    streamed = [estimator(rendering.image) for rendering in moving_tip]
    fresh = [estimate_depth(rendering.image) for rendering in moving_tip]
    # The stop was fitted once and kept: the same mask serves every frame.
    assert all(result.work_field_mask is streamed[0].work_field_mask for result in streamed)
    r_streamed, r_fresh = [], []
    for kept, fitted, rendering in zip(streamed, fresh, moving_tip, strict=True):
        assert np.count_nonzero(kept.work_field_mask != fitted.work_field_mask) <= 0.0005 * kept.work_field_mask.size
        both = kept.work_valid_mask & fitted.work_valid_mask
        assert np.count_nonzero(np.abs(kept.work_depth - fitted.work_depth)[both] > 0.01) <= 0.01 * both.sum()
        truth = cv2.resize(rendering.depth, kept.work_shape[::-1], interpolation=cv2.INTER_NEAREST)
        for results, result in ((r_streamed, kept), (r_fresh, fitted)):
            mask = result.work_valid_mask & np.isfinite(truth)
            results.append(fitted_pearson(result.work_depth, truth, mask))
    assert np.mean(r_streamed) >= np.mean(r_fresh) - 0.002


@pytest.mark.parametrize("change", ["narrower", "shifted", "crop", "none"])
def test_a_change_of_field_stop_is_picked_up_on_the_first_frame_that_shows_it(moving_tip, change):
    before = [rendering.image for rendering in moving_tip[:3]]
    if change == "narrower":
        after = [_narrowed(image, scale=0.8) for image in before]
    elif change == "shifted":
        after = [_narrowed(image, scale=0.9, shift=(12.0, 0.0)) for image in before]
    else:
        camera = replace(STREAM_CAMERA, field_stop=change)
        after = [render_elbow(ElbowScene(), camera, TipPose(s_mm=4.0 + 2.0 * k), seed=k).image for k in range(3)]
    estimator = DepthEstimator(SFSConfig())
    for image in before:
        estimator(image)
    for segment in (after, before):
        for k, image in enumerate(segment):
            kept, fitted = estimator(image).work_field_mask, estimate_depth(image).work_field_mask
            if k == 0:
                # The first frame through the new stop is fitted anew: exactly its own fit.
                np.testing.assert_array_equal(kept, fitted)
            else:
                assert np.count_nonzero(kept != fitted) <= 0.0005 * kept.size


def test_a_kept_field_stop_is_refitted_for_another_image_size(moving_tip):
    estimator = DepthEstimator(SFSConfig(work_size="full"))
    estimator(moving_tip[0].image)
    small = cv2.resize(moving_tip[1].image, (160, 120), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(estimator(small).field_mask,
                                  estimate_depth(small, SFSConfig(work_size="full")).field_mask)


def test_a_kept_field_stop_survives_a_frame_too_dark_to_fit():
    # The dim view lit as bench_nav renders it, then at a quarter of the light: most of its rim is
    # under the blade's shadow and the rest below the threshold, no fit finds a circle (the whole
    # frame the field).  The kept stop does not hold (its rim is dim) but the frame is dark outside
    # it, so the estimator keeps it, not the fit.  Bounds: IoU >= 0.98 with the renderer's field.
    bright, truth = dim_rendering(TipPose(s_mm=12.0, yaw_deg=25.0, pitch_deg=10.0), seed=3)
    dark, _ = dim_rendering(DIM_POSE, seed=3, camera=replace(DIM_CAMERA, light_power=30.0))
    assert fit_field_stop(dark, threshold=0.04).circle is None
    estimator = DepthEstimator(SFSConfig())
    estimator(to_uint8(bright))
    assert estimator.field_stop.circle is not None
    mask = estimator(to_uint8(dark)).work_field_mask
    assert np.count_nonzero(mask & truth) >= 0.98 * np.count_nonzero(mask | truth)
