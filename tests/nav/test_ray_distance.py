"""The lumen score's distance, ``(d + depth_offset) / cos(alpha)^p`` (``NavConfig.ray_distance_power``).

The SFS models neither a beam nor vignetting; a camera whose light and lens fall off with the ray's
angle makes the periphery read far, and the full ray distance (p = 1) multiplies that.  The torus
renderer (``benchmarks/torus_render.py``: a ``cos^m`` beam and ``cos^4`` vignetting the SFS does not
model; the true lumen direction known) shows it: with p = 1 the raw lumen point lies farther off
centre than the true lumen and farther from it than with the default.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from benchmarks.bench_nav_torus import clip_poses, sample_scene
from benchmarks.torus_render import TorusRenderer, intrinsics
from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import CameraConfig, SFSConfig
from sfs.depth import DepthEstimator

WIDTH, HEIGHT = 320, 240
FRAME_NS = 33_333_333


@functools.cache
def _clip(seed: int):
    """Every other pose of the benchmark's 120-frame clip of ``seed``, all in the normal stretch."""
    scene = sample_scene(seed)
    renderer = TorusRenderer(scene, WIDTH, HEIGHT)
    frames = [renderer.frame(pose, "normal", 1.0) for pose in clip_poses(scene, 120, seed)[::2]]
    camera = CameraConfig(hfov_deg=scene.hfov_deg, gamma=2.2)
    estimator = DepthEstimator(SFSConfig(camera=camera))
    return scene, camera, frames, [estimator(f.image) for f in frames]


def _raw_errors(seed: int, config: NavConfig) -> tuple[list[float], list[float]]:
    """Per frame with a point: its ray angle to the true lumen (deg), and its radius minus the truth's."""
    scene, camera, frames, results = _clip(seed)
    fx, fy, _, _ = intrinsics(WIDTH, HEIGHT, scene.hfov_deg)
    navigator = Navigator(config, camera=camera)
    errors, excess = [], []
    for k, (frame, result) in enumerate(zip(frames, results, strict=True)):
        command = navigator.update(result, frame=k, timestamp_ns=k * FRAME_NS)
        if not math.isfinite(command.lumen_x):
            continue
        truth = np.asarray(frame.lumen_dir, dtype=np.float64)
        ray = np.array([command.lumen_x * WIDTH / (2 * fx), command.lumen_y * HEIGHT / (2 * fy), 1.0])
        cosine = float(ray @ truth / np.linalg.norm(ray) / np.linalg.norm(truth))
        errors.append(math.degrees(math.acos(min(1.0, max(-1.0, cosine)))))
        truth_x, truth_y = truth[0] / truth[2] * 2 * fx / WIDTH, truth[1] / truth[2] * 2 * fy / HEIGHT
        excess.append(math.hypot(command.lumen_x, command.lumen_y) - math.hypot(truth_x, truth_y))
    return errors, excess


def test_the_unmodelled_falloff_does_not_push_the_point_outward():
    # Torus seed 9006 (beam cos^2.7 and cos^4 vignetting, 84 deg; every other pose of the benchmark's
    # clip), measured: the raw point's median error 19.5 deg with the ray distance (p = 1, main), 16.9
    # with the default; its radius beyond the truth's 0.190 -> 0.187 on average.  (Seed 9005: 13.6 ->
    # 12.9 deg, 0.116 -> 0.104; 9001 and 9004 within 0.3 deg.)
    # The region's point (the z-deepest point, NavConfig.depth_point, off: it does not use the distance; the
    # silhouette's pull, round 9, off too, so that the distance is seen alone).
    errors, excess = _raw_errors(9006, NavConfig(depth_point=0.0, silhouette_pull=0.0))
    ray_errors, ray_excess = _raw_errors(9006, NavConfig(depth_point=0.0, ray_distance_power=1.0,
                                                         silhouette_pull=0.0))
    assert len(errors) >= 40 and len(ray_errors) >= 40
    assert np.median(errors) <= np.median(ray_errors) - 1.5
    assert np.mean(excess) < np.mean(ray_excess)


def test_ray_distance_power_range():
    for value in (-0.1, 1.5, math.nan):
        with pytest.raises(ValueError):
            NavConfig(ray_distance_power=value)
