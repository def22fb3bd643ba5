"""The lumen point's blend toward the darkest tenth's centroid (``NavConfig.dark_blend``).

The chosen region's cores (:mod:`nav.regions`) locate the far end of the lumen, but they are a few
percent of the field, re-thresholded every frame, and their weighted centroid jumps by degrees from
frame to frame where the true lumen moves smoothly; the centroid of the field's darkest tenth is an
average over a tenth of the field and moves with the scene.  Only its samples inside the chosen
region's widest part count: a dark instrument or another opening elsewhere has no say.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from nav.navigator import Navigator
from tests.nav.scenes import blob_depth, depth_result
from tests.nav.test_rendered import FRAME_NS, _angle_deg, _depth, _ray, _swinging_video

# The blend applies to the region's point: the z-deepest point (NavConfig.depth_point) and the silhouette's
# pull (NavConfig.silhouette_pull, round 9) off, so that the blend is seen alone; so is the command's smoothing
# (NavConfig.steer_smoothing, round 12), which damps the same frame-to-frame wobble after the filter (with it the
# near-light jitter reads 0.80 with the blend against 0.91 without, a ratio of 0.88).
BLEND = NavConfig(depth_point=0.0, silhouette_pull=0.0, steer_smoothing=0.0)


def _features(result, config):
    return lumen_features(result.depth, result.valid_mask, config=config, field_mask=result.field_mask,
                          brightness=result.brightness, side=result.side_view)


def _scene(dark_x: float, dark_y: float):
    """A deep blob at (0.4, 0) lit by the inverse-square falloff, and a black patch (a tool) at (dark_x, dark_y).

    The patch, 0.5 by 1.0 normalized units, covers an eighth of the field: it is the darkest tenth.
    """
    depth = blob_depth(0.4, 0.0, sigma=0.2)
    result = depth_result(depth, np.ones(depth.shape, dtype=bool))
    h, w = depth.shape
    y, x = np.mgrid[0:h, 0:w]
    patch = (np.abs(x - (w - 1) / 2 - dark_x * w / 2) < 0.25 * w / 2) & (np.abs(y - (h - 1) / 2 - dark_y * h / 2)
                                                                          < 0.5 * h / 2)
    brightness = np.where(patch, 0.0, result.brightness).astype(np.float32)
    # The patch is black but near (no depth there): the depth alone does not rank it deep.
    return depth_result(depth, np.ones(depth.shape, dtype=bool), brightness=brightness)


def test_a_dark_patch_outside_the_region_does_not_move_the_point():
    # The darkest tenth is the black patch at (-0.6, 0), outside the deep region's widest part: the
    # point is the region's own.
    result = _scene(-0.6, 0.0)
    blended, plain = _features(result, BLEND), _features(result, dataclasses.replace(BLEND, dark_blend=0.0))
    assert plain.valid and blended.valid and plain.lumen_x > 0.2
    assert (blended.lumen_x, blended.lumen_y) == (plain.lumen_x, plain.lumen_y)


def test_the_darkest_tenth_inside_the_region_pulls_the_point_toward_it():
    # The darkest tenth is a black patch over the deep region's lower half: the point moves down,
    # toward the patch's part inside the region, by up to dark_blend of the way.
    result = _scene(0.4, 0.35)
    blended, plain = _features(result, BLEND), _features(result, dataclasses.replace(BLEND, dark_blend=0.0))
    assert plain.valid and blended.valid
    assert blended.lumen_y > plain.lumen_y + 0.02
    assert blended.lumen_y < 0.35 + 0.5
    assert abs(blended.lumen_x - plain.lumen_x) < 0.1


def test_dark_blend_range():
    for value in (-0.1, 1.5):
        with pytest.raises(ValueError):
            NavConfig(dark_blend=value)


def _excess_and_median(config, source: str) -> tuple[float, float]:
    """bench_nav's excess jitter (deg/frame beyond the true change) and median error of the steering, lumen in view."""
    video = _swinging_video()
    navigator = Navigator(config)
    rays, truth = [], []
    for k, rendering in enumerate(video):
        command = navigator.update(_depth(rendering, source), frame=k, timestamp_ns=k * FRAME_NS)
        in_view = rendering.lumen_xy is not None and math.isfinite(command.steer_x)
        rays.append(_ray(command.steer_x, command.steer_y) if in_view else None)
        truth.append(np.array(rendering.lumen_dir) if in_view else None)
    pairs = [(a, b, ta, tb) for a, b, ta, tb in zip(rays, rays[1:], truth, truth[1:], strict=False)
             if a is not None and b is not None]
    assert len(pairs) >= 10
    excess = [max(0.0, _angle_deg(b, a) - _angle_deg(tb, ta)) for a, b, ta, tb in pairs]
    errors = [_angle_deg(r, t) for r, t in zip(rays, truth, strict=True) if r is not None]
    return float(np.mean(excess)), float(np.median(errors))


@pytest.mark.parametrize(("source", "bound"), [("near-light", 0.9), ("paper", 1.2)])
def test_the_blend_steadies_the_steering_on_a_rendered_swing(source, bound):
    # The rendered swinging clip (true lumen known): the steering's excess jitter is under ``bound``
    # deg/frame (the region point alone, as on 2a636b9: near-light 1.00, paper 1.36; with the blend 0.80,
    # 1.01, measured), at most 0.85 of the region point's alone, and its median error stays within
    # 1.5 deg of it (7.9 -> 8.4, 8.4 -> 8.5 deg).
    jitter, median = _excess_and_median(BLEND, source)
    assert jitter < bound
    plain_jitter, plain_median = _excess_and_median(dataclasses.replace(BLEND, dark_blend=0.0), source)
    assert jitter <= 0.85 * plain_jitter
    assert median <= plain_median + 1.5
