"""The lumen point pulled toward the near wall's silhouette (``NavConfig.silhouette_pull``).

In a bend the farthest centreline point the camera sees lies just past the inner wall's occluding contour:
in the image, where the dark far region meets the bright, near inner wall, the chosen region's boundary with
the steepest brightness step.  The region's deepest or darkest part lies beyond it, on the far outer wall,
darkened further by a beam and vignetting the SFS does not model.  The torus renderer
(``benchmarks/torus_render.py``, true lumen direction known) shows it; a synthetic frame whose dark region
is bounded by a brightness step on one side and a soft ramp on the other shows the direction of the pull.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, elbow_path, render_elbow
from tests.nav.test_ray_distance import _raw_errors


def test_the_pull_brings_the_point_nearer_the_true_lumen_on_torus_clips():
    # Torus tuning seeds 9005 and 9006 (every other pose of the benchmark's clip, 60 frames each), measured:
    # the raw point's median error 10.75 -> 9.91 and 14.13 -> 13.32 deg with the pull off (round 8's
    # placement) -> on, p90 over both 18.6 -> 18.0.  (Seed 9003: 9.10 -> 8.84, p90 30.7 -> 24.4.)
    pooled, pooled_off = [], []
    for seed in (9005, 9006):
        errors, _ = _raw_errors(seed, NavConfig())
        off, _ = _raw_errors(seed, NavConfig(silhouette_pull=0.0))
        assert len(errors) >= 40 and len(off) >= 40
        assert np.median(errors) <= np.median(off) - 0.5, seed
        pooled += errors
        pooled_off += off
    assert np.percentile(pooled, 90) <= np.percentile(pooled_off, 90)


def _step_frame():
    """A dark disc at (0.2, 0) whose right half ends in a sharp step to a bright wall, the left half in a slow
    ramp, with z deepest at its centre (a smooth z map)."""
    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w]
    nx, ny = (x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2)
    r = np.hypot(nx - 0.2, ny)
    depth = np.clip(1.0 - r / 0.9, 0.0, 1.0).astype(np.float32)
    brightness = np.where(nx > 0.2, np.where(r < 0.35, 0.01, 0.8), 0.01 + 0.6 * np.clip((r - 0.1) / 0.8, 0.0, 1.0))
    return depth, brightness.astype(np.float32)


def test_the_point_moves_toward_the_steep_edge():
    depth, brightness = _step_frame()
    valid = np.ones(depth.shape, dtype=bool)
    on = lumen_features(depth, valid, config=NavConfig(), brightness=brightness)
    off = lumen_features(depth, valid, config=NavConfig(silhouette_pull=0.0), brightness=brightness)
    assert on.valid and off.valid
    # The steep edge lies at x = 0.2 + 0.35 on the right: the pull moves the point right, not up or down.
    assert on.lumen_x > off.lumen_x + 0.02
    assert abs(on.lumen_y - off.lumen_y) < 0.05


def test_a_gain_does_not_move_the_pull():
    depth, brightness = _step_frame()
    valid = np.ones(depth.shape, dtype=bool)
    one = lumen_features(depth, valid, config=NavConfig(), brightness=brightness)
    dimmer = lumen_features(depth, valid, config=NavConfig(), brightness=brightness * np.float32(0.5))
    assert math.isclose(one.lumen_x, dimmer.lumen_x, abs_tol=0.02)
    assert math.isclose(one.lumen_y, dimmer.lumen_y, abs_tol=0.02)


def _pass_errors(config: NavConfig) -> list[float]:
    """The raw point's ray angle to the true lumen (deg) on frames 19-39 of the bundled pass clip's path
    (scripts/make_recordings.py's scene and poses, rendered at 160 x 120): the tip goes round the elbow, the
    lumen entering from the frame's lower edge (truth lumen_y 0.95 -> 0.02)."""
    scene = ElbowScene(albedo_variation=0.15, albedo_seed=3)
    camera = EndoscopeCamera(width=160, height=120)
    fx, fy, _, _ = camera.intrinsics
    poses = elbow_path(scene, 40, start_mm=30.0, end_mm=85.0, sway_mm=1.5, swing_deg=8.0, seed=2)[19:]
    estimator = DepthEstimator(SFSConfig())
    navigator = Navigator(config)
    errors = []
    for k, pose in enumerate(poses):
        rendering = render_elbow(scene, camera, pose)
        command = navigator.update(estimator(rendering.image), frame=k, timestamp_ns=k * 33_333_333)
        if not math.isfinite(command.lumen_x) or rendering.lumen_dir is None:
            continue
        ray = np.array([command.lumen_x * camera.width / (2 * fx), command.lumen_y * camera.height / (2 * fy), 1.0])
        truth = np.asarray(rendering.lumen_dir, dtype=np.float64)
        cosine = float(ray @ truth / np.linalg.norm(ray) / np.linalg.norm(truth))
        errors.append(math.degrees(math.acos(min(1.0, max(-1.0, cosine)))))
    return errors


def test_no_pull_toward_the_image_centre_on_the_pass_clip():
    # The lumen seen end-on in the frame's lower half: the region is the far hole and the truth its middle;
    # its steepest boundary fifth is its upper arc (the lit wall between it and the image centre), no
    # occluding contour past which the lumen lies, and the hole is convex (NavConfig.silhouette_outward and
    # silhouette_solidity).  Measured, the raw point's median / p90 error: pull as in nav9m (every shift,
    # silhouette_outward=-1) 3.42 / 5.19 deg, with the gate 0.89 / 2.13, pull off 0.89 / 2.13.
    gated = _pass_errors(NavConfig())
    always = _pass_errors(NavConfig(silhouette_outward=-1.0))
    off = _pass_errors(NavConfig(silhouette_pull=0.0))
    assert len(gated) == len(always) == len(off) >= 20
    assert np.median(gated) <= 1.5 and np.median(always) >= 2.5
    assert np.median(gated) <= np.median(off) + 0.2


def test_the_outward_gate():
    from nav.features import _outward
    assert _outward((0.1, 0.7), (0.0, 0.5), 0.0)
    assert not _outward((0.0, 0.3), (0.0, 0.5), 0.0)
    assert _outward((0.0, 0.3), (0.0, 0.5), -1.0)
    assert not _outward((0.3, 0.0), (0.0, 0.0), 0.0)
    # Sideways (cosine 0) passes 0, not 0.5.
    assert _outward((0.2, 0.5), (0.0, 0.5), 0.0) and not _outward((0.2, 0.5), (0.0, 0.5), 0.5)


def test_solidity_tells_a_crescent_from_a_disc():
    from nav.features import _solidity
    y, x = np.mgrid[0:90, 0:120]
    disc = np.hypot(x - 60, y - 45) < 20
    crescent = disc & ~(np.hypot(x - 70, y - 45) < 16)
    assert _solidity(disc) > 0.96
    assert _solidity(crescent) < 0.7


def test_silhouette_ranges():
    for name, value in (("silhouette_pull", -0.1), ("silhouette_pull", 1.5), ("silhouette_share", 0.0),
                        ("silhouette_share", 1.5), ("silhouette_pull", math.nan), ("silhouette_outward", -1.5),
                        ("silhouette_outward", 1.5), ("silhouette_outward", math.nan), ("silhouette_solidity", -0.1),
                        ("silhouette_solidity", 1.5), ("silhouette_solidity", math.nan)):
        with pytest.raises(ValueError):
            NavConfig(**{name: value})



def _sobel_at_reference(smooth: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """nav9m's Sobel magnitude at the boundary samples: np.pad's reflect border and 2-D fancy indices."""
    padded = np.pad(smooth, 1, mode="reflect")
    r, c = rows + 1, cols + 1
    left = padded[r - 1, c - 1] + 2.0 * padded[r, c - 1] + padded[r + 1, c - 1]
    right = padded[r - 1, c + 1] + 2.0 * padded[r, c + 1] + padded[r + 1, c + 1]
    up = padded[r - 1, c - 1] + 2.0 * padded[r - 1, c] + padded[r - 1, c + 1]
    down = padded[r + 1, c - 1] + 2.0 * padded[r + 1, c] + padded[r + 1, c + 1]
    return np.hypot(right - left, down - up)


def test_the_sobel_at_the_samples_is_the_reference_bit_for_bit():
    from nav.features import _sobel_magnitude_at

    rng = np.random.default_rng(11)
    for h, w in ((2, 2), (3, 7), (19, 10), (58, 56), (120, 160)):
        image = (rng.standard_normal((h, w)) * rng.choice([1e-3, 1.0, 1e3])).astype(np.float32)
        rows, cols = np.nonzero(rng.random((h, w)) < 0.3)
        got = _sobel_magnitude_at(image, rows, cols)
        assert got.dtype == np.float32
        assert got.tobytes() == _sobel_at_reference(image, rows, cols).tobytes(), (h, w)


def _silhouette_point_reference(brightness, field, part, *, stride, shape, share):
    """nav9m's ``_silhouette_point`` on the whole grid: np.pad and 2-D fancy indices for the Sobel at the boundary."""
    import cv2

    from nav.features import _normalized_mean, _silhouette_geometry

    inner, weight = _silhouette_geometry(field)
    core = cv2.erode(part.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    rows, cols = np.nonzero(part & ~core & inner)
    if rows.size < 5:
        return None
    log_b = np.log(np.maximum(brightness, np.float32(1e-4))).astype(np.float32, copy=False)
    smooth = cv2.GaussianBlur(np.where(field, log_b, np.float32(0.0)), (0, 0), 2.0) / weight
    values = _sobel_at_reference(smooth, rows, cols)
    steep = values >= np.percentile(values, 100.0 * (1.0 - share), method="higher")
    return _normalized_mean(rows[steep], cols[steep], stride, shape)


def test_the_silhouette_point_is_the_reference_reading_bit_for_bit():
    # _silhouette_point's Sobel by cv2.copyMakeBorder and flat `take`s on the boundary's box (round 10) against
    # nav9m's np.pad and 2-D fancy indices on the whole grid: the same point on random frames and parts, parts
    # on the grid's edges and frames with and without a field stop included.
    import cv2

    from nav.features import _silhouette_point

    rng = np.random.default_rng(10)
    h, w = 90, 120
    y, x = np.mgrid[0:h, 0:w]
    disc = np.hypot((x - 59.5) / 64, (y - 44.5) / 48) < 1.0
    checked = 0
    for case in range(60):
        brightness = rng.random((h, w), dtype=np.float32) ** 2
        if case % 3 == 0:
            brightness = cv2.GaussianBlur(brightness, (0, 0), 3.0)
        part = np.hypot(y - rng.uniform(0, h), x - rng.uniform(0, w)) < rng.uniform(4, 40)
        field = disc if case % 2 else np.ones((h, w), bool)
        share = float(rng.choice([0.1, 0.25, 0.5, 1.0]))
        kwargs = {"stride": 3, "shape": (h * 3, w * 3), "share": share}
        new = _silhouette_point(brightness, field, part, **kwargs)
        old = _silhouette_point_reference(brightness, field, part, **kwargs)
        assert (new is None) == (old is None), case
        if new is not None:
            checked += 1
            assert np.float64(new).tobytes() == np.float64(old).tobytes(), case
    assert checked >= 30


def test_the_boundary_on_the_parts_box_is_the_whole_grids():
    import cv2

    from nav.features import _boundary

    rng = np.random.default_rng(12)
    h, w = 60, 80
    y, x = np.mgrid[0:h, 0:w]
    for case in range(300):
        if case % 3 == 0:
            part = rng.random((h, w)) < rng.uniform(0.0, 0.3)  # scattered samples, the edges included
        else:
            part = np.hypot(y - rng.uniform(-10, h + 10), x - rng.uniform(-10, w + 10)) < rng.uniform(0, 50)
        inside = rng.random((h, w)) < 0.9 if case % 2 else np.ones((h, w), bool)
        core = cv2.erode(part.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
        expected = np.nonzero(part & ~core & inside)
        rows, cols = _boundary(part, inside)
        assert rows.dtype == expected[0].dtype and cols.dtype == expected[1].dtype
        assert np.array_equal(rows, expected[0]) and np.array_equal(cols, expected[1]), case
