"""The lumen features and regions are main's (a744901, before round 9's perf9n), bit for bit.

``tests/nav/reference/features_a744901.py`` and ``regions_a744901.py`` are frozen copies of ``nav.features``
and ``nav.regions`` as they were before their per-frame cost was cut again (the z-deepest point's percentile
and standard deviations by numpy's own steps, the ray cosines' grid and power kept for the last pinhole, the
regions' means and the runner-up's overlap from the levels' labels).  Every field of their results must be
the same float, with this tree's default settings (the z-deepest point, the dark blend, the ray-distance
power) and others, on rendered frames (with and without a blade's rim shadow, textured like real mucosa, at
odd working sizes), on random inputs with NaN and infinities, and the helpers against numpy itself.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

import nav.features as features
import nav.regions as regions
from nav import reductions
from nav.config import NavConfig
from sfs.camera import ray_cosine
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import RimShadow, occlude, render_elbow
from tests.nav.reference import features_a744901 as reference_features
from tests.nav.reference import regions_a744901 as reference_regions
from tests.nav.test_regions_equivalence import (
    CAMERA,
    POSES,
    SCENE,
    _assert_same,
    _assert_same_choice,
    _bits,
    _circle,
    _random_case,
)

# a744901 had no silhouette pull (nav9m's rule, tested in test_silhouette.py), no rim opening (nav14r's rule,
# tested in test_rim_opening.py) and no side view weighed by its linearity (nav16v's agreement_linearity, tested in
# test_agreement_linearity.py): they are off here, so that the frozen copies compute the same features.
_NO_PULL = dict(silhouette_pull=0.0, rim_opening=False, agreement_linearity=False)
CONFIGS = (NavConfig(**_NO_PULL), NavConfig(depth_point=0.0, **_NO_PULL),
           NavConfig(ray_distance_power=1.0, dark_blend=0.0, **_NO_PULL),
           NavConfig(lit_penalty=0.0, deep_fraction=0.3, **_NO_PULL),
           NavConfig(ray_distance_power=0.0, depth_roughness=0.17, **_NO_PULL))


def _random_values(rng: np.random.Generator, trial: int) -> np.ndarray:
    n = int(rng.choice([1, 2, 3, 4, 5, 7, 8, 9, 16, 17, int(rng.integers(1, 12000))]))
    values = (rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e4])).astype(np.float32 if trial % 2 else np.float64)
    if trial % 3 == 0:
        values = np.round(values * 4) / 4  # ties, signed zeros among them
    if trial % 7 == 0:
        values[rng.integers(0, n)] = np.nan
    if trial % 5 == 0:
        values[rng.integers(0, n)] = np.inf
    if trial % 11 == 0:
        values[rng.integers(0, n)] = -np.inf
    return values


def test_percentile_is_numpys_bit_for_bit():
    rng = np.random.default_rng(17)
    for trial in range(1500):
        values = _random_values(rng, trial)
        q = float(rng.choice([0.0, 10.0, 50.0, 80.0, 100.0, rng.uniform(0.0, 100.0)]))
        with np.errstate(invalid="ignore"):
            expected, got = np.percentile(values, q), reductions.percentile(values, q)
        assert type(got) is type(expected)
        # Equal order statistics may be found in another order: a -0.0 for a 0.0 (they compare equal).
        assert (got + 0.0).tobytes() == (expected + 0.0).tobytes(), (values, q)


def test_std_is_numpys_bit_for_bit():
    rng = np.random.default_rng(19)
    for trial in range(1500):
        values = _random_values(rng, trial)
        with np.errstate(invalid="ignore"):
            expected, got = np.std(values), reductions.std(values)
        assert type(got) is type(expected)
        assert got.tobytes() == expected.tobytes()


def test_mean_is_numpys_bit_for_bit():
    rng = np.random.default_rng(23)
    for trial in range(1500):
        values = _random_values(rng, trial)
        if trial % 4 == 3:  # sample indices (np.nonzero's intp) and masks: summed in float64
            values = rng.integers(0, 2**40, size=values.size) if trial % 8 == 3 else rng.random(values.size) < 0.5
        with np.errstate(invalid="ignore"):
            expected, got = values.mean(), reductions.mean(values)
        assert type(got) is type(expected)
        assert got.tobytes() == expected.tobytes()


@functools.cache
def _rendered() -> list:
    """Rendered elbow frames, clean and with a blade's shadow, smooth and textured, at two working sizes."""
    scene, camera, poses = SCENE, CAMERA, POSES
    estimators = (DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg))),
                  DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg), work_size=(241, 181))))
    rng = np.random.default_rng(29)
    results = []
    for seed, pose in enumerate(poses):
        rendering = render_elbow(scene, camera, pose, highlights=8, seed=seed)
        shadowed, _ = occlude(rendering.image, rendering.field_mask,
                              (RimShadow(angle_deg=194.275, span_deg=119.662, depth=0.24, darkness=0.074),))
        # Real mucosa's fine texture (vessels, specular edges) makes the z map rough (NavConfig.depth_roughness).
        texture = cv2.GaussianBlur(rng.normal(0.0, 1.0, rendering.image.shape[:2]).astype(np.float32), (0, 0), 1.2)
        textured = np.clip(rendering.image * (1.0 + 0.35 * texture[..., None]), 0, 255).astype(np.uint8)
        for image in (rendering.image, shadowed, textured):
            results.append(estimators[seed % 2](image))
    return results


def _cosine(result) -> np.ndarray:
    fx, fy, cx, cy = result.work_intrinsics
    return ray_cosine(result.work_shape, fx=fx, fy=fy, cx=cx, cy=cy)


@pytest.mark.parametrize("config", CONFIGS)
def test_lumen_features_are_mains_bit_for_bit_on_rendered_frames(config):
    for result in _rendered():
        for prior in (None, (0.1, -0.2), (-0.6, 0.4)):
            kwargs = dict(config=config, field_mask=result.work_field_mask, brightness=result.work_brightness,
                          side=result.work_side_view, ray_cosine=_cosine(result), prior=prior)
            new = features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs)
            old = reference_features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs)
            _assert_same(new, old)


def test_lumen_features_are_mains_bit_for_bit_through_changes_of_pinhole_and_field():
    # The ray cosines' grid and power are kept for the last pinhole, the field's geometry for the last field:
    # alternating two of each must give each its own.
    results = _rendered()[:2] + _rendered()[3:5]
    for _ in range(2):
        for result in results:
            for config in CONFIGS[:3]:
                kwargs = dict(config=config, field_mask=result.work_field_mask, brightness=result.work_brightness,
                              side=result.work_side_view, ray_cosine=_cosine(result))
                _assert_same(features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs),
                             reference_features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs))


def test_lumen_features_are_mains_bit_for_bit_on_random_inputs():
    rng = np.random.default_rng(31)
    for trial in range(40):
        shape = ((120, 160), (75, 101), (240, 320), (181, 241), (7, 9))[trial % 5]
        depth = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 6.0)
        depth = (depth - depth.min()) / (depth.max() - depth.min())
        if trial % 4 == 1:
            depth = depth.astype(np.float64)
        depth[rng.random(shape) < 0.05] = np.nan
        if trial % 3 == 0:
            depth[rng.random(shape) < 0.01] = np.inf
        valid = ~np.isnan(depth)
        field = _circle(shape, 0.75) if trial % 2 else None
        brightness = None if trial % 4 == 3 else (1.0 - depth if trial % 3 else rng.random(shape)).astype(np.float32)
        if brightness is not None:
            brightness = np.nan_to_num(brightness, nan=0.0, posinf=1.0)
        cosine = None if trial % 5 == 4 else cv2.resize(_cosine(_rendered()[0]), shape[::-1])
        kwargs = dict(config=CONFIGS[trial % len(CONFIGS)], field_mask=field, brightness=brightness,
                      ray_cosine=cosine, prior=None if trial % 2 else (0.2, 0.1))
        _assert_same(features.lumen_features(depth, valid, **kwargs),
                     reference_features.lumen_features(depth, valid, **kwargs))


def test_z_roughness_is_mains_bit_for_bit():
    rng = np.random.default_rng(37)
    for trial in range(60):
        shape = ((90, 120), (91, 121), (5, 4), (2, 2))[trial % 4]
        d = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 2.0)
        if trial % 2:
            d = d.astype(np.float64)
        d[rng.random(shape) < rng.choice([0.0, 0.1, 0.99])] = rng.choice([np.nan, np.inf])
        field = _circle(shape, 0.8) if trial % 3 else np.ones(shape, bool)
        assert _bits(features.z_roughness(d, field)) == _bits(reference_features.z_roughness(d, field))


def test_find_regions_is_mains_bit_for_bit_on_random_score_maps():
    for seed in range(60):
        case = _random_case(seed)
        new, old = regions.find_regions(**case), reference_regions.find_regions(**case)
        _assert_same_choice(new, old)
        assert (new.widest is None) == (old.widest is None)
        if old.widest is not None:
            np.testing.assert_array_equal(new.widest, old.widest)


def test_the_cases_cover_the_rim_the_runner_up_and_both_sides_of_the_roughness_gate():
    # The cases above choose regions at the rim (the random score maps) and with rivals, so the rim point and
    # the overlap test run, and the z-deepest point is taken and refused (CONFIGS[4]'s depth_roughness 0.17).
    choices = [regions.find_regions(**_random_case(seed)) for seed in range(60)]
    assert sum(c.best is not None and c.best.at_rim for c in choices) >= 2
    assert sum(c.runner_up is not None for c in choices) >= 10
    roughness = [features.z_roughness(features._on_grid(result.work_depth, 2),
                                      features._on_grid(result.work_field_mask, 2)) for result in _rendered()]
    assert min(roughness) < CONFIGS[4].depth_roughness < max(roughness)


def test_partitioned_is_numpys_partition():
    rng = np.random.default_rng(43)
    for trial in range(300):
        values = _random_values(rng, trial)
        kth = int(rng.integers(-values.size, values.size))
        assert reductions.partitioned(values, kth).tobytes() == np.partition(values, kth).tobytes()


def test_mean_of_few_is_numpys_bit_for_bit():
    rng = np.random.default_rng(41)
    specials = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324]
    for _ in range(3000):
        values = [float(rng.choice(specials)) if rng.random() < 0.4
                  else float(rng.normal() * 10.0 ** rng.integers(-5, 5)) for _ in range(int(rng.integers(1, 4)))]
        with np.errstate(invalid="ignore", over="ignore"):
            expected = float(np.mean(values))
        assert _bits(reductions.mean_of_few(values)) == _bits(expected), values
