"""The lumen point at the z-deepest part of the chosen region (``NavConfig.depth_point``) and its two gates.

Where the SFS's z map is a smooth surface (Lambertian walls), the deepest fifth of its z inside the chosen
region's widest part lies nearer the true lumen than the score's cores blended toward the darkest tenth:
the darkness is drawn outward by a beam and vignetting the SFS does not model, the z much less (the torus
renderer, ``benchmarks/torus_render.py``, true lumen known).  Where the z map is rough at the finest scale
(real mucosa: vessels and specular edges, which the SFS reads as steps in depth) its maximum lies on an edge,
and the point stays the region's (``NavConfig.depth_roughness``); so it does when the deepest fifth lies
mostly outside the region the score chose (``NavConfig.depth_agreement``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from benchmarks.bench_nav import RANGES, EndoscopeCamera, angle_deg, family_clip, ray, sample_family
from nav.config import NavConfig
from nav.features import lumen_features, z_roughness
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from tests.nav.scenes import blob_depth, depth_result
from tests.nav.test_ray_distance import _raw_errors

FRAME_NS = 33_333_333


def test_the_z_deepest_fifth_is_nearer_the_true_lumen_on_a_torus_clip():
    # Torus seed 9006 (a cos^2.7 beam and cos^4 vignetting the SFS does not model; every other pose of
    # the benchmark's clip), measured: the raw point's median error 16.9 deg with depth_point 0 (nav8r's
    # placement), 13.4 with the default.  (Seed 9005: 12.9 -> 9.9.)
    # The silhouette's pull (NavConfig.silhouette_pull, round 9) off in both: the z point seen alone.
    errors, _ = _raw_errors(9006, NavConfig(silhouette_pull=0.0))
    region_errors, _ = _raw_errors(9006, NavConfig(depth_point=0.0, silhouette_pull=0.0))
    assert len(errors) >= 40 and len(region_errors) >= 40
    assert np.median(errors) <= np.median(region_errors) - 2.0


def _features(result, config):
    return lumen_features(result.depth, result.valid_mask, config=config, field_mask=result.field_mask,
                          brightness=result.brightness, side=result.side_view)


def _striped(amplitude: float):
    """A deep round region at (0.3, 0) and, to its left over |x| < 0.2, one-sample diagonal lines every 6
    samples raised ``amplitude`` of the way to the deepest z: texture edges an SFS reads as deep steps."""
    depth = blob_depth(0.3, 0.0, sigma=0.35).astype(np.float64)
    h, w = depth.shape
    y, x = np.mgrid[0:h, 0:w]
    lines = ((x + y) % 6 == 0) & (np.abs(x - (w - 1) / 2) < 0.2 * w / 2)
    depth = np.clip(depth + amplitude * lines * (1.0 - depth), 0.0, 1.0).astype(np.float32)
    return depth_result(depth, np.ones(depth.shape, dtype=bool))


def test_a_smooth_z_map_puts_the_point_at_its_deepest_part():
    result = _striped(0.0)
    assert z_roughness(result.depth, result.field_mask) < NavConfig().depth_roughness
    point = _features(result, NavConfig())
    assert point.valid and abs(point.lumen_x - 0.3) < 0.02 and abs(point.lumen_y) < 0.02


def test_a_rough_z_map_keeps_the_regions_point():
    # Measured: roughness 0.48; the point 0.259 with the gate (the region's, as with depth_point 0), 0.146
    # without it (the deepest fifth on the lines); the truth 0.3.
    result = _striped(1.0)
    assert z_roughness(result.depth, result.field_mask) > NavConfig().depth_roughness
    gated, ungated = _features(result, NavConfig()), _features(result, NavConfig(depth_roughness=100.0))
    region = _features(result, NavConfig(depth_point=0.0))
    assert gated.valid and ungated.valid
    assert (gated.lumen_x, gated.lumen_y) == (region.lumen_x, region.lumen_y)
    assert abs(gated.lumen_x - 0.3) < 0.06
    assert abs(ungated.lumen_x - 0.3) > 0.1


@functools.cache
def _tuning_clip(seed: int):
    family = sample_family(next(r for r in RANGES if r.name == "tuning"), seed)
    frames = family_clip(family, 60, 320, 240, None)
    camera = CameraConfig(hfov_deg=family.hfov_deg)
    estimator = DepthEstimator(SFSConfig(camera=camera))
    intrinsics = EndoscopeCamera(width=320, height=240, hfov_deg=family.hfov_deg).intrinsics
    return frames, [estimator(f.image) for f in frames], camera, intrinsics


def _tuning_errors(seed: int, config: NavConfig) -> list[float]:
    frames, results, camera, intrinsics = _tuning_clip(seed)
    navigator = Navigator(config, camera=camera)
    errors = []
    for k, (frame, result) in enumerate(zip(frames, results, strict=True)):
        command = navigator.update(result, frame=k, timestamp_ns=k * FRAME_NS)
        if frame.stretch == "normal" and math.isfinite(command.lumen_x):
            errors.append(angle_deg(ray(command.lumen_x, command.lumen_y, intrinsics, (320, 240)), frame.lumen_dir))
    return errors


def test_a_z_deepest_fifth_outside_the_chosen_region_is_not_used():
    # bench_nav's tuning clip 103 (the light guide 1.5-2.5 mm off the lens), 60 frames: where the
    # deepest fifth of the z lies mostly outside the region the score chose, the z is the one misled.
    # Measured (120 frames): raw median 7.4 deg with the default, 8.8 with depth_agreement 0, 7.2 with
    # depth_point 0.
    # The silhouette's pull (NavConfig.silhouette_pull, round 9) off in both: the agreement gate seen alone.
    errors = _tuning_errors(103, NavConfig(silhouette_pull=0.0))
    unchecked = _tuning_errors(103, NavConfig(depth_agreement=0.0, silhouette_pull=0.0))
    assert len(errors) >= 30
    assert np.median(errors) <= np.median(unchecked) - 0.7


@pytest.mark.parametrize("name", ["depth_point", "depth_agreement", "depth_blend"])
def test_shares_range(name):
    for value in (-0.1, 1.5):
        with pytest.raises(ValueError):
            NavConfig(**{name: value})


def test_depth_roughness_range():
    with pytest.raises(ValueError):
        NavConfig(depth_roughness=-0.1)
