"""The second renderer (benchmarks/torus_render.py) that bench_nav_torus reports on: its geometry and its truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.torus_render import TorusPose, TorusRenderer, TorusScene, intersect_torus, intrinsics, lumen_truth


def _on_torus(points: np.ndarray, big: float, small: float) -> np.ndarray:
    """Distance of points (relative to the torus centre) from the torus surface."""
    ring = np.hypot(points[:, 0], points[:, 2])
    return np.abs(np.hypot(ring - big, points[:, 1]) - small)


def test_every_ray_from_inside_hits_the_wall_at_its_first_crossing() -> None:
    big, small = 20.0, 6.0
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(500, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origin = np.array([-big + 1.5, 2.0, 0.5])  # inside the tube, off its core circle
    t = intersect_torus(origin, directions, big, small)
    assert np.all(np.isfinite(t)) and np.all(t > 0)
    hits = origin + t[:, None] * directions
    assert _on_torus(hits, big, small).max() < 1e-6
    # The first crossing: every point before it is inside the tube (brute-force march).
    s = np.linspace(0.0, 1.0, 200)[None, :, None] * 0.999
    before = (origin + s * (t[:, None, None] * directions[:, None, :])).reshape(-1, 3)
    ring = np.hypot(before[:, 0], before[:, 2])
    assert np.hypot(ring - big, before[:, 1]).max() < small


@pytest.mark.parametrize("big", [5000.0, 60.0, 25.0])
def test_the_lumen_is_where_the_chord_grazes_the_wall(big: float) -> None:
    # From the centreline, the chord to the centreline point at bend angle phi leaves the core
    # circle by R (1 - cos(phi / 2)) at its middle and makes phi / 2 with the view axis: the
    # farthest point seen is at cos(phi / 2) = 1 - 0.97 r / R.
    small = 8.0
    ahead = lumen_truth(TorusScene(bend_radius_mm=big, tube_radius_mm=small), TorusPose())
    expected = math.degrees(math.acos(1.0 - 0.97 * small / big))
    step = math.degrees(0.5 / big)  # the centreline's sampling, as an angle at the chord
    assert math.degrees(math.atan2(ahead[0], ahead[2])) == pytest.approx(expected, abs=step + 1e-6)
    assert abs(ahead[1]) < 1e-9
    yawed = lumen_truth(TorusScene(bend_radius_mm=big, tube_radius_mm=small), TorusPose(yaw_deg=20.0))
    # The camera turned toward the bend by 20 degrees: the lumen is 20 degrees nearer its axis.
    assert math.degrees(math.atan2(yawed[0], yawed[2])) == pytest.approx(expected - 20.0, abs=step + 1e-6)


def test_the_lumen_of_a_bend_lies_toward_the_bend_and_is_seen() -> None:
    scene = TorusScene(bend_radius_mm=25.0, tube_radius_mm=8.0)
    ahead = lumen_truth(scene, TorusPose())
    # The bend turns toward +x; a tighter bend puts the lumen further off the axis.
    assert ahead[0] > 0.3 and abs(ahead[1]) < 1e-9
    tighter = lumen_truth(TorusScene(bend_radius_mm=15.0, tube_radius_mm=8.0), TorusPose())
    assert tighter[0] / tighter[2] > ahead[0] / ahead[2]
    # Seen: the wall along the lumen ray lies beyond the centreline point.
    t = intersect_torus(np.array([-25.0, 0.0, 0.0]), ahead[None, :], 25.0, 8.0)[0]
    phis = np.arange(1, 2000) * 0.5 / 25.0
    points = np.stack([25.0 * (1 - np.cos(phis)), np.zeros_like(phis), 25.0 * np.sin(phis)], axis=1)
    nearest = points[np.argmin(np.linalg.norm(np.cross(points, ahead), axis=1) + 1e3 * (points @ ahead < 0))]
    assert t >= np.linalg.norm(nearest) * 0.97


def test_brightness_falls_with_the_distance_to_the_wall() -> None:
    # The light is at the tip: without highlights, far walls are darker (rank correlation).
    scene = TorusScene(bend_radius_mm=40.0, tube_radius_mm=8.0, specular=0.0, seed=3)
    width, height = 160, 120
    frame = TorusRenderer(scene, width, height).frame(TorusPose(yaw_deg=25.0))
    assert frame.stretch == "normal" and frame.lumen_xy is not None
    fx, fy, cx, cy = intrinsics(width, height, scene.hfov_deg)
    rows, cols = np.nonzero(frame.field_mask)
    rays = np.stack([(cols - cx) / fx, (rows - cy) / fy, np.ones(cols.size)], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    yaw = math.radians(25.0)
    world = rays @ np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]]).T
    distance = intersect_torus(np.array([-40.0, 0.0, 0.0]), world, 40.0, 8.0)
    gray = frame.image.mean(axis=2)[rows, cols]
    rank = np.argsort(np.argsort(distance)), np.argsort(np.argsort(gray))
    assert np.corrcoef(*rank)[0, 1] < -0.6
    # Nothing outside the field stop; in the image, black but for the JPEG's ringing near its edge.
    renderer = TorusRenderer(scene, width, height)
    assert np.all(np.isnan(renderer.radiance(TorusPose(yaw_deg=25.0))[~frame.field_mask]))
    assert frame.image[~frame.field_mask].mean() < 2.0


def test_covered_and_over_exposed_stretches() -> None:
    renderer = TorusRenderer(TorusScene(seed=4), 160, 120)
    covered = renderer.frame(TorusPose(yaw_deg=25.0), "lens covered").image.mean(axis=2)
    inside = renderer.field_mask
    # Near-uniform: small spread about a mid level.
    assert 60 < np.median(covered[inside]) < 200 and np.std(covered[inside]) < 12
    normal = renderer.frame(TorusPose(yaw_deg=25.0)).image
    bright = renderer.frame(TorusPose(yaw_deg=25.0), "over-exposed", gain=6.0).image
    assert (bright[inside].max(axis=1) == 255).mean() > (normal[inside].max(axis=1) == 255).mean() + 0.2
