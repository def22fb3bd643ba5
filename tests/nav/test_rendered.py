"""Navigation on rendered oral-elbow frames (sfs.render): steering against the true lumen.

Angles are between 3-D rays: a normalized image point (x, y) is the camera ray
(x W / 2 fx, y H / 2 fy, 1); the truth is ``Rendering.lumen_dir``.  Unlike 2-D directions
from the image centre, this stays well defined when the lumen is near the centre.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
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


@functools.cache
def _swinging_video():
    """24 frames advancing toward the bend while swaying and swinging (lumen mostly in view)."""
    scene = ElbowScene(albedo_variation=0.2)
    poses = [TipPose(s_mm=5 + 1.2 * k, offset_mm=(1.5 * math.sin(k / 4), math.cos(k / 5)),
                     yaw_deg=12 * math.sin(k / 4), pitch_deg=-8 + 8 * math.sin(k / 5 + 1)) for k in range(24)]
    return [render_elbow(scene, CAMERA, pose, highlights=3, seed=k) for k, pose in enumerate(poses)]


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


@pytest.mark.parametrize(("source", "bound_deg"), [("truth", 10.0), ("inverse-sqrt", 15.0), ("paper", 18.0)])
def test_steering_points_at_the_true_lumen(source, bound_deg):
    # Median angle between the smoothed steering ray and the true lumen direction over the
    # frames with the lumen in view (measured: truth 6, inverse-sqrt 11, paper 13 deg).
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
    # smooth swing and large for noise: the filtered ray's median is below the raw one's.
    navigator = Navigator(NavConfig())
    raw, smoothed = [], []
    for k, rendering in enumerate(_swinging_video()):
        command = navigator.update(_depth(rendering, "inverse-sqrt"), frame=k, timestamp_ns=k * FRAME_NS)
        if command.valid:
            raw.append(_ray(command.lumen_x, command.lumen_y))
            smoothed.append(_ray(command.steer_x, command.steer_y))

    def jitter(rays):
        return np.median([np.linalg.norm(c - 2 * b + a) for a, b, c in zip(rays, rays[1:], rays[2:], strict=False)])

    assert len(raw) >= 12
    assert jitter(smoothed) < jitter(raw)
