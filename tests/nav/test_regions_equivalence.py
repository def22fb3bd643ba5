"""The lumen regions and features are the straightforward implementation's, bit for bit.

``tests/nav/reference/`` holds ``nav.regions`` and ``nav.features`` as they were at 2a636b9, before
their per-frame cost was cut (the field's rim, distance map and score weight kept per field stop,
the top level labelled once, the components' rim and outline counts per level, BBDT labelling,
single-``kth`` partitions).  Every field of their results must be the same float, on rendered
frames (clean, and with a blade's rim shadow that the band rule removes) and on random inputs.
"""

from __future__ import annotations

import dataclasses
import functools
import struct

import cv2
import numpy as np
import pytest

import nav.features as features
import nav.regions as regions
from nav.config import NavConfig
from sfs.camera import ray_cosine
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, RimShadow, TipPose, occlude, render_elbow
from tests.nav.reference import features_2a636b9 as reference_features
from tests.nav.reference import regions_2a636b9 as reference_regions

#: 2a636b9's settings: the frozen copies predate NavConfig.dark_blend (round 7) and ray_distance_power
#: (round 8) and silhouette_pull (round 9), so the blend and the pull are off and the distance the ray
#: distance here.
# The reference has no side view weighed by its linearity (NavConfig.agreement_linearity, test_agreement_linearity.py).
CONFIG = NavConfig(dark_blend=0.0, ray_distance_power=1.0, depth_point=0.0, silhouette_pull=0.0,
                   agreement_linearity=False)


def _bits(value):
    """A value as comparable bits: floats by their IEEE pattern (NaN equal to NaN, -0.0 not 0.0)."""
    if isinstance(value, float | np.floating):
        return struct.pack("<d", float(value))
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, tuple | list):
        return tuple(_bits(v) for v in value)
    if dataclasses.is_dataclass(value):
        return tuple((f.name, _bits(getattr(value, f.name))) for f in dataclasses.fields(value))
    return value


def _assert_same(new, old) -> None:
    assert type(new).__name__ == type(old).__name__
    if dataclasses.is_dataclass(old):
        for field in dataclasses.fields(old):
            assert _bits(getattr(new, field.name)) == _bits(getattr(old, field.name)), field.name
    else:
        assert _bits(new) == _bits(old)


def _assert_same_choice(new, old) -> None:
    """Two :class:`nav.regions.RegionChoice` alike: best, runner-up, margin and the core's compactness."""
    for name in ("best", "runner_up"):
        a, b = getattr(new, name), getattr(old, name)
        assert (a is None) == (b is None)
        if b is not None:
            _assert_same(a, b)
    assert _bits(new.margin) == _bits(old.margin)
    assert _bits(new.core_compactness) == _bits(old.core_compactness)


def _random_labels_masks(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    masks = []
    for shape in ((90, 120), (60, 80), (91, 121), (7, 5), (1, 30)):
        noise = rng.random(shape).astype(np.float32)
        for sigma in (0.7, 2.0, 5.0):
            smooth = cv2.GaussianBlur(noise, (0, 0), sigma)
            for level in np.quantile(smooth, (0.3, 0.6, 0.9)):
                masks.append(np.ascontiguousarray(smooth >= level))
    return masks


@pytest.mark.parametrize("threads", [1, 0])
def test_bbdt_labelling_is_opencvs_default_labelling(threads):
    previous = cv2.getNumThreads()
    try:
        if threads:
            cv2.setNumThreads(threads)
        for seed in range(4):
            for mask in _random_labels_masks(seed):
                image = mask.view(np.uint8)
                n, labels, stats, _ = cv2.connectedComponentsWithStats(image, connectivity=8)
                m, labels_bbdt, stats_bbdt, _ = cv2.connectedComponentsWithStatsWithAlgorithm(image, 8, cv2.CV_32S,
                                                                                             cv2.CCL_BBDT)
                assert n == m
                np.testing.assert_array_equal(labels_bbdt, labels)
                np.testing.assert_array_equal(stats_bbdt, stats)
    finally:
        cv2.setNumThreads(previous)


def test_median_is_numpys_bit_for_bit():
    rng = np.random.default_rng(7)
    for trial in range(400):
        n = int(rng.integers(1, 2000))
        values = (rng.random(n) * rng.choice([1e-3, 1.0, 1e6])).astype(np.float32 if trial % 2 else np.float64)
        if trial % 5 == 0:
            values = np.round(values * 10) / 10  # ties
        if trial % 7 == 0:
            values[rng.integers(0, n)] = np.nan
        expected, got = np.median(values), features._median(values)
        assert np.asarray(got).dtype == np.asarray(expected).dtype
        assert np.asarray(got).tobytes() == np.asarray(expected).tobytes()



def test_the_median_from_the_darkness_order_is_numpys():
    # _lumen_score reads lit_samples' median from the darkness ranking's order (round 10): numpy's median of the
    # brightness, but for the sign of a zero, and the same lit samples.
    rng = np.random.default_rng(8)
    config = NavConfig()
    for trial in range(400):
        n = int(rng.integers(2, 3000))
        brightness = (rng.random(n) * rng.choice([1e-3, 1.0, 30.0])).astype(np.float32)
        if trial % 3 == 0:
            brightness = np.round(brightness * 8) / np.float32(8)  # ties, zeros
        if trial % 4 == 0:
            brightness[rng.random(n) < 0.6] = rng.choice([0.0, -0.0])  # the median a zero of either sign
        darkness = -brightness
        _, order = features._ranked(darkness)
        expected, got = np.median(brightness), features._median_of_negated(darkness, order)
        assert np.asarray(got).dtype == np.asarray(expected).dtype
        assert got == expected and (got != 0.0 or expected == 0.0)
        if expected != 0.0:
            assert np.asarray(got).tobytes() == np.asarray(expected).tobytes()
        lit = features._lit(-darkness, got, config=config)
        assert np.array_equal(lit, features.lit_samples(brightness, config=config))


def _circle(shape: tuple[int, int], radius: float) -> np.ndarray:
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    return np.hypot((xx - (w - 1) / 2) / (w / 2), (yy - (h - 1) / 2) / (w / 2)) <= radius


def _random_case(seed: int) -> dict:
    """A score map with a few dark blobs and, on odd seeds, a band along the rim of a circular field."""
    rng = np.random.default_rng(seed)
    shape = ((90, 120), (60, 80), (45, 61))[seed % 3]
    h, w = shape
    field = _circle(shape, 0.72) if seed % 4 != 2 else np.ones(shape, bool)
    yy, xx = np.mgrid[0:h, 0:w]
    score = 0.1 * rng.random(shape)
    for _ in range(int(rng.integers(1, 4))):
        cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(3, 15)
        score += rng.uniform(0.5, 1.0) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r**2))
    if seed % 2:
        rim_distance = cv2.distanceTransform(np.pad(field, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
        angle = np.arctan2(yy - (h - 1) / 2, xx - (w - 1) / 2)
        band = field & (rim_distance <= 3) & (np.abs(angle - rng.uniform(-3, 3)) < 1.2)
        score[band] += 2.0
    score = (score / score.max()).astype(np.float32)
    candidates = field & (rng.random(shape) > 0.05)
    if seed % 5 == 3:
        candidates |= rng.random(shape) > 0.9  # samples outside the field: other callers' inputs
    prior = None if seed % 3 == 0 else (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)))
    return dict(score=score, candidates=candidates, field=field, stride=int(rng.integers(1, 4)),
                shape=(h * 2, w * 2), prior=prior, deep_fraction=float(rng.choice([0.05, 0.1, 0.2, 0.4, 0.9])))


def test_find_regions_is_the_reference_bit_for_bit_on_random_score_maps():
    bands = 0
    for seed in range(60):
        case = _random_case(seed)
        # The band rule's samples on the reference's own rim, to show the cases exercise it.
        outside = ~np.pad(case["field"], 1, constant_values=False)
        reference_rim = case["field"] & cv2.dilate(outside.astype(np.uint8), np.ones((3, 3), np.uint8))[1:-1, 1:-1] \
            .astype(bool)
        bands += bool(np.any(reference_regions._rim_bands(case["score"], case["candidates"], case["field"],
                                                          reference_rim, deep_fraction=case["deep_fraction"])))
        _assert_same_choice(regions.find_regions(**case), reference_regions.find_regions(**case))
    assert bands >= 5


def test_find_regions_keeps_no_state_from_another_field():
    # The field's geometry is kept for the last field: alternating two must give each its own.
    one, two = _random_case(1), _random_case(4)
    for case in (one, two, one, two):
        _assert_same(regions.find_regions(**case).best, reference_regions.find_regions(**case).best)


#: The rendered elbow of both frozen-copy tests (a tuning-family draw), its camera and tip poses.
SCENE = ElbowScene(semi_axes_mm=(11.736, 7.797), bend_radius_mm=30.74, bend_angle_deg=89.278,
                   bend_direction_deg=105.654, albedo=0.756, albedo_variation=0.399, albedo_seed=102)
CAMERA = EndoscopeCamera(width=320, height=240, hfov_deg=88.764, light_offset_mm=(-1.424, -0.853),
                         beam_sigma_deg=57.425, light_power=276.558, noise_sigma=1.0)
POSES = (TipPose(s_mm=12.859, offset_mm=(3.292, -2.192), yaw_deg=25.0, pitch_deg=16.133),
         TipPose(s_mm=30.0, yaw_deg=-20.0), TipPose(s_mm=5.0))


@functools.cache
def _rendered() -> list:
    scene, camera, poses = SCENE, CAMERA, POSES
    estimator = DepthEstimator(SFSConfig(camera=CameraConfig(hfov_deg=camera.hfov_deg)))
    results = []
    for seed, pose in enumerate(poses):
        rendering = render_elbow(scene, camera, pose, highlights=8, seed=seed)
        shadowed, _ = occlude(rendering.image, rendering.field_mask,
                              (RimShadow(angle_deg=194.275, span_deg=119.662, depth=0.24, darkness=0.074),))
        results += [estimator(rendering.image), estimator(shadowed)]
    return results


@pytest.mark.parametrize("config", [CONFIG, dataclasses.replace(CONFIG, lit_penalty=0.0),
                                    dataclasses.replace(CONFIG, deep_fraction=0.3)])
def test_lumen_features_are_the_reference_bit_for_bit_on_rendered_frames(config):
    for result in _rendered():
        fx, fy, cx, cy = result.work_intrinsics
        cosine = ray_cosine(result.work_shape, fx=fx, fy=fy, cx=cx, cy=cy)
        for prior in (None, (0.1, -0.2), (-0.6, 0.4)):
            kwargs = dict(config=config, field_mask=result.work_field_mask, brightness=result.work_brightness,
                          side=result.work_side_view, ray_cosine=cosine, prior=prior)
            new = features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs)
            old = reference_features.lumen_features(result.work_depth, result.work_valid_mask, **kwargs)
            _assert_same(new, old)
            assert new.valid


def test_lumen_features_are_the_reference_bit_for_bit_without_the_optional_inputs():
    rng = np.random.default_rng(3)
    for trial in range(12):
        shape = ((120, 160), (75, 101), (240, 320))[trial % 3]
        depth = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 6.0)
        depth = (depth - depth.min()) / (depth.max() - depth.min())
        depth[rng.random(shape) < 0.05] = np.nan
        valid = ~np.isnan(depth)
        field = _circle(shape, 0.75) if trial % 2 else None
        brightness = None if trial % 4 == 3 else (1.0 - depth if trial % 3 else rng.random(shape)).astype(np.float32)
        if brightness is not None:
            brightness = np.nan_to_num(brightness, nan=0.0)
        kwargs = dict(config=CONFIG, field_mask=field, brightness=brightness,
                      prior=None if trial % 2 else (0.2, 0.1))
        _assert_same(features.lumen_features(depth, valid, **kwargs),
                     reference_features.lumen_features(depth, valid, **kwargs))



def test_profile_slope_is_the_reference_bit_for_bit():
    rng = np.random.default_rng(11)
    for trial in range(200):
        n = int(rng.integers(1, 400))
        profile = np.cumsum(rng.normal(size=n)).astype(np.float32 if trial % 2 else np.float64)
        if trial % 3 == 1:
            profile[rng.random(n) < 0.2] = np.nan
        elif trial % 3 == 2:
            profile[rng.random(n) < 0.97] = np.nan  # fewer than three finite
        assert _bits(features._profile_slope(profile)) == _bits(reference_features._profile_slope(profile))


def test_order_statistics_are_numpys_partition():
    rng = np.random.default_rng(5)
    for trial in range(200):
        n = int(rng.integers(1, 500))
        values = np.round(rng.random(n).astype(np.float32) * rng.choice([5, 1000]))  # with ties
        kth = sorted(rng.integers(0, n, size=int(rng.integers(1, 4))).tolist(), reverse=True)
        if trial % 4 == 0:
            kth = kth[::-1]  # increasing too: each from the whole
        placed = None
        if trial % 3 == 0:
            placed = (kth[0], np.partition(values, kth[0]))
        expected = np.partition(values, kth)
        got = regions._order_statistics(values, list(kth), placed)
        assert [_bits(v) for v in got] == [_bits(expected[k]) for k in kth]


def test_ranks_are_the_reference_bit_for_bit():
    rng = np.random.default_rng(13)
    for trial in range(300):
        n = int(rng.integers(1, 3000))
        values = rng.normal(size=n).astype(np.float32)
        if trial % 3 == 1:
            values = np.round(values * 4) / 4  # ties
        elif trial % 3 == 2:
            values[rng.random(n) < 0.5] = -0.0
            values[rng.random(n) < 0.3] = 0.0
        assert _bits(features._ranks(values)) == _bits(reference_features._ranks(values))


def test_ranks_of_negative_ties_and_infinities_are_the_reference_bit_for_bit():
    # Round 16's float64 keys carry the index in their low bits (toward zero's far side for a negative value) and
    # hand values with an infinity to the int64 keys: the ranks of both are 2a636b9's, and the order sorts the values.
    rng = np.random.default_rng(16)
    for trial in range(300):
        n = int(rng.integers(2, 3000))
        values = -np.round(rng.random(n) * 255).astype(np.float32) / np.float32(255)  # -brightness, 8-bit ties
        if trial % 3 == 1:
            values = (rng.normal(size=n) * rng.choice([1e-40, 1.0, 1e30])).astype(np.float32)  # subnormal to huge
        if trial % 4 == 2:
            values[rng.random(n) < 0.05] = rng.choice([np.inf, -np.inf])
        ranks, order = features._ranked(values)
        assert _bits(ranks) == _bits(reference_features._ranks(values))
        ordered = values[order]
        assert np.all(ordered[1:] >= ordered[:-1]) and np.array_equal(np.sort(order), np.arange(n))


def test_the_ray_divisor_is_kept_only_for_a_read_only_array():
    # A read-only ray cosine array (as sfs.camera.ray_cosine gives) is read once; a writeable one is read afresh.
    cos = ray_cosine((180, 240), fx=200.0, fy=200.0, cx=119.5, cy=89.5)
    assert not cos.flags.writeable
    first = features._ray_divisor(cos, 2, 0.5)
    assert features._ray_divisor(cos, 2, 0.5) is first
    assert _bits(first) == _bits(np.ascontiguousarray(cos[::2, ::2]) ** np.float32(0.5))
    writeable = cos.copy()
    before = features._ray_divisor(writeable, 2, 1.0).copy()
    writeable *= np.float32(0.5)
    after = features._ray_divisor(writeable, 2, 1.0)
    assert _bits(after) == _bits(before * np.float32(0.5))
    assert features._ray_divisor(cos, 2, 0.0) is None
