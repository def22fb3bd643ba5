"""Navigation on rendered oral-elbow frames (sfs.render): steering against the true lumen.

Angles are between 3-D rays: a normalized image point (x, y) is the camera ray
(x W / 2 fx, y H / 2 fy, 1); the truth is ``Rendering.lumen_dir``.  Unlike 2-D directions
from the image centre, this stays well defined when the lumen is near the centre.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.cues import ray_cosine
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, elbow_path, render_elbow
from tests.nav.scenes import truth_result

CAMERA = EndoscopeCamera(width=160, height=120)
FRAME_NS = 33_333_333


def _depth(rendering, source: str):
    if source == "truth":
        return truth_result(rendering)
    return DepthEstimator(SFSConfig(model=source))(rendering.image)


def _ray(x: float, y: float) -> np.ndarray:
    fx, fy, _, _ = CAMERA.intrinsics
    v = np.array([x * CAMERA.width / (2 * fx), y * CAMERA.height / (2 * fy), 1.0])
    return v / np.linalg.norm(v)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a @ b, -1.0, 1.0))))


@functools.cache
def _bend_frame(direction_deg: float):
    # 10 mm before the bend, looking down the tube's axis.
    return render_elbow(ElbowScene(bend_direction_deg=direction_deg), CAMERA, TipPose(s_mm=25.0))


def _poses() -> list[TipPose]:
    """24 poses advancing toward the bend while swaying and swinging (lumen mostly in view)."""
    return [TipPose(s_mm=5 + 1.2 * k, offset_mm=(1.5 * math.sin(k / 4), math.cos(k / 5)),
                    yaw_deg=12 * math.sin(k / 4), pitch_deg=-8 + 8 * math.sin(k / 5 + 1)) for k in range(24)]


@functools.cache
def _swinging_video(noise_sigma: float = CAMERA.noise_sigma):
    scene = ElbowScene(albedo_variation=0.2)
    camera = dataclasses.replace(CAMERA, noise_sigma=noise_sigma)
    return [render_elbow(scene, camera, pose, highlights=3, seed=k) for k, pose in enumerate(_poses())]


@pytest.mark.parametrize("source", ["truth", "inverse-sqrt", "paper"])
@pytest.mark.parametrize(("direction_deg", "axis", "sign"), [(90.0, "y", 1), (270.0, "y", -1), (0.0, "x", 1),
                                                             (180.0, "x", -1)])
def test_side_view_slope_shows_which_way_the_elbow_bends(source, direction_deg, axis, sign):
    # The paper (Sec. IV-B, V): the side view's descending slope shows the bend.  A tube
    # bending down (90 deg) gives slope > bend_slope and bend +1, up gives -1; left/right
    # bends show in the per-column view; the lumen centroid lies on the same side.
    config = NavConfig()
    depth = _depth(_bend_frame(direction_deg), source)
    features = lumen_features(depth.depth, depth.valid_mask, config=config, field_mask=depth.field_mask,
                              brightness=depth.brightness, side=depth.side_view)
    slope, lumen = (features.slope, features.lumen_y) if axis == "y" else (features.slope_x, features.lumen_x)
    assert sign * slope > config.bend_slope
    assert sign * lumen > 0.2
    if axis == "y":
        assert features.bend == sign


@pytest.mark.parametrize(("source", "bound_deg"), [("truth", 13.0), ("inverse-sqrt", 13.0), ("paper", 13.0)])
def test_steering_points_at_the_true_lumen(source, bound_deg):
    # Median angle between the smoothed steering ray and the true lumen direction over the
    # frames with the lumen in view (measured with the region finder: truth 11.5, inverse-sqrt
    # 10.7, paper 10.8 deg; with the earlier top-5 % centroid 9.0, 10.5, 13.3: the true depth's
    # blank far end makes a region whose weighted centroid sits a little off the lumen point).
    navigator = Navigator(NavConfig())
    errors = []
    for k, rendering in enumerate(_swinging_video()):
        command = navigator.update(_depth(rendering, source), frame=k, timestamp_ns=k * FRAME_NS)
        assert math.isfinite(command.steer_x) and math.isfinite(command.steer_y)
        if rendering.lumen_xy is not None:
            errors.append(_angle_deg(_ray(command.steer_x, command.steer_y), np.array(rendering.lumen_dir)))
    assert len(errors) >= 10
    assert np.median(errors) < bound_deg


def test_smoothing_reduces_frame_to_frame_jitter():
    # The second difference of the direction, |r(k+1) - 2 r(k) + r(k-1)|, is near zero for a
    # smooth swing and large for noise.  With a noisy sensor (6 grey levels, a dim scene at
    # high gain) the raw lumen of the paper model jitters; the filtered ray's median second
    # difference is below the raw one's.  At the default 0.5 grey levels the smoothed lumen score
    # leaves the raw ray as smooth as the swing itself.  At a process noise of 0.3: the default
    # (30, chosen for lag on fast swings, benchmarks/bench_nav.py) follows the measurement closely
    # and trades this smoothing away.  With the near-black gate off: it leaves this raw lumen as
    # smooth as the filtered one (median second difference 0.0328 raw, 0.0336 filtered, measured),
    # so the filter's smoothing is tested on the raw point without it.
    navigator = Navigator(NavConfig(process_noise=0.3, lit_penalty=0.0))
    raw, smoothed = [], []
    for k, rendering in enumerate(_swinging_video(noise_sigma=6.0)):
        command = navigator.update(_depth(rendering, "paper"), frame=k, timestamp_ns=k * FRAME_NS)
        raw.append(_ray(command.lumen_x, command.lumen_y) if command.valid else None)
        smoothed.append(_ray(command.steer_x, command.steer_y) if command.valid else None)

    def jitter(rays):
        triples = zip(rays, rays[1:], rays[2:], strict=False)
        return np.median([np.linalg.norm(c - 2 * b + a) for a, b, c in triples
                          if a is not None and b is not None and c is not None])

    assert sum(r is not None for r in raw) >= 12
    assert jitter(smoothed) < jitter(raw)


@pytest.mark.parametrize(("source", "bound_deg"), [("truth", 12.0), ("inverse-sqrt", 20.0), ("paper", 20.0)])
def test_light_guide_far_off_the_lens_still_points_at_the_lumen(source, bound_deg):
    # The light guide 6.7 mm off the lens: walls facing away from it fall into shadow, dark
    # but near.  Median error over the frames with the lumen in view stays within the bound
    # (measured: truth 8.9, inverse-sqrt 12.3, paper 15.2 deg).
    camera = dataclasses.replace(CAMERA, light_offset_mm=(6.0, -3.0))
    scene = ElbowScene(albedo_variation=0.2)
    navigator = Navigator(NavConfig())
    errors = []
    for k, pose in enumerate(_poses()):
        rendering = render_elbow(scene, camera, pose, highlights=3, seed=k)
        command = navigator.update(_depth(rendering, source), frame=k, timestamp_ns=k * FRAME_NS)
        if rendering.lumen_xy is not None and math.isfinite(command.steer_x):
            errors.append(_angle_deg(_ray(command.steer_x, command.steer_y), np.array(rendering.lumen_dir)))
    assert len(errors) >= 10
    assert np.median(errors) < bound_deg


@pytest.mark.parametrize("source", ["truth", "inverse-sqrt", "paper"])
def test_lumen_out_of_view_turns_toward_its_edge_without_advancing(source):
    # The tip swung 60 deg left of the tube: the lumen lies beyond the right edge of the
    # image.  The command turns right (image-plane direction within 25 deg of the lumen's;
    # measured 18-20), never advances, and the confidence is below 0.5 (measured 0.34-0.39;
    # 0.65 is the mean with the lumen in view on benchmarks/bench_nav.py).
    rendering = render_elbow(ElbowScene(albedo_variation=0.2), CAMERA, TipPose(s_mm=10.0, yaw_deg=-60.0))
    assert rendering.lumen_xy is None
    navigator = Navigator(NavConfig())
    for k in range(10):
        command = navigator.update(_depth(rendering, source), frame=k, timestamp_ns=k * FRAME_NS)
        assert not command.advance
    lumen = np.array(rendering.lumen_dir[:2])
    steer = np.array([command.steer_x * CAMERA.width / CAMERA.height, command.steer_y])  # square pixels
    cosine = steer @ lumen / (np.linalg.norm(steer) * np.linalg.norm(lumen))
    assert math.degrees(math.acos(min(1.0, cosine))) < 25.0
    assert command.confidence < 0.5


@pytest.mark.parametrize("source", ["truth", "paper"])
def test_ray_distance_brings_a_lumen_at_the_rim_closer(source):
    # Tip turned 35 deg left: the lumen sits at 0.7 of the half width, near the field stop,
    # where z = r cos(alpha) understates how far it is.  Ranking by ray distance puts the
    # lumen closer to the truth than ranking by z-depth (measured truth 8.3 -> 7.7,
    # paper 11.0 -> 7.8 deg).
    rendering = render_elbow(ElbowScene(), CAMERA, TipPose(s_mm=10.0, yaw_deg=-35.0))
    depth = _depth(rendering, source)
    fx, fy, cx, cy = CAMERA.intrinsics
    errors = []
    for cosines in (None, ray_cosine(depth.depth.shape, fx=fx, fy=fy, cx=cx, cy=cy)):
        # The region's point: the z-deepest point (NavConfig.depth_point) does not use the ray distance;
        # the silhouette's pull (round 9) off too, so that the ranking is seen alone.
        features = lumen_features(depth.depth, depth.valid_mask, config=NavConfig(depth_point=0.0, silhouette_pull=0.0),
                                  field_mask=depth.field_mask,
                                  brightness=depth.brightness, side=depth.side_view, ray_cosine=cosines)
        errors.append(_angle_deg(_ray(features.lumen_x, features.lumen_y), np.array(rendering.lumen_dir)))
    by_z, by_ray = errors
    assert by_ray < by_z


def test_tip_along_the_tube_keeps_its_confidence_toward_the_bend():
    # The tip aligned with the tube (sway 0.8 mm, swing 4 deg) from 2 to 30 mm, the lumen in
    # view on all 40 frames, from near the centre to low in the image as the bend nears.  On true depth the confidence
    # stays at or above 0.3 on every frame (measured min 0.38; it was 0.02 on two frames where
    # the lumen sat just past the centre radius with the side view barely tilted the other way)
    # and every frame is valid.
    scene = ElbowScene(albedo_variation=0.2)
    camera = dataclasses.replace(CAMERA, light_offset_mm=(2.0, 1.0))
    navigator = Navigator(NavConfig())
    poses = elbow_path(scene, 40, start_mm=2.0, end_mm=30.0, sway_mm=0.8, swing_deg=4.0, seed=1)
    for k, pose in enumerate(poses):
        rendering = render_elbow(scene, camera, pose, seed=k)
        assert rendering.lumen_xy is not None
        command = navigator.update(truth_result(rendering), frame=k, timestamp_ns=k * FRAME_NS)
        assert command.confidence >= 0.3 and command.valid
