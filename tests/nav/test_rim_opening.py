"""An opening cut by the frame's edge judged as the opening, not as the sliver in view (NavConfig.rim_opening)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nav.config import NavConfig
from nav.features import lumen_features
from tests.nav.scenes import blob_depth, depth_result

CONFIG = NavConfig()
H, W = 120, 160
#: A dark patch on the near wall: a disc of this normalized centre and radius (in half widths).
PATCH = (0.4, -0.45, 0.25)


def _scene(*, opening_y: float, opening_sigma: float, patch_y: float, albedo: float,
           field: np.ndarray | None = None):
    """A deep opening centred at (0, ``opening_y``) and a compact patch of ``albedo`` on the near wall.

    The light falls off with the square of the distance, as inside a tube lit from the tip (the distance
    growing 10x over the depth range, tests.nav.scenes.depth_result): the opening reads near black, with a
    step to the lit wall round it.  The patch is dark by its albedo alone; a shading-based depth reads it as
    deep (its z ~ 1 / sqrt(E)), so its depth is raised to 0.6 where it lies, as the SFS stage would read it.
    """
    opening = blob_depth(0.0, opening_y, shape=(H, W), sigma=opening_sigma)
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    px, _, radius = PATCH
    across = np.hypot((x - (W - 1) / 2) / (W / 2) - px, ((y - (H - 1) / 2) / (H / 2) - patch_y) * H / W)
    patch = across <= radius
    depth = np.where(patch, np.maximum(opening, 0.6), opening).astype(np.float32)
    light = (0.85 / (1.0 + 9.0 * opening) ** 2 * np.where(patch, albedo, 1.0)).astype(np.float32)
    valid = np.ones((H, W), bool) if field is None else field.copy()
    if field is not None:
        depth, light = np.where(field, depth, 0.0), np.where(field, light, 0.0)
    return depth_result(depth, valid, field_mask=field, brightness=light), opening


def _old() -> NavConfig:
    """Round 12's choice: the rule off."""
    return dataclasses.replace(CONFIG, rim_opening=False)


def _features(result, config):
    return lumen_features(result.depth, result.valid_mask, config=config, field_mask=result.field_mask,
                          brightness=result.brightness, side=result.side_view)


def _in_opening(features, opening) -> bool:
    """The lumen point on the opening's visible part: its depth at least a quarter of the deepest in view (the
    sliver's samples that are near black, under a tenth of the wall's brightness)."""
    row = round(features.lumen_y * H / 2 + (H - 1) / 2)
    col = round(features.lumen_x * W / 2 + (W - 1) / 2)
    return 0 <= row < H and 0 <= col < W and bool(opening[row, col] >= 0.25)


def test_an_opening_cut_by_the_frame_edge_beats_a_compact_dark_patch():
    # The opening's centre lies below the frame (1.2 half heights): a sliver of 0.04 of the frame is in view
    # along the bottom edge, thin and elongated; the patch (albedo 0.45, a near-wall pigment or shade) is a
    # compact disc of 0.06.  Judged on the sliver's own shape the patch wins (measured: the point at
    # (0.40, -0.45), confidence 0.04); near black against its border (ratio far above rim_opening_contrast),
    # the sliver is judged as the opening: the point on it, (0.00, 0.91), confidence 0.51.
    result, opening = _scene(opening_y=1.2, opening_sigma=0.15, patch_y=PATCH[1], albedo=0.45)
    features = _features(result, CONFIG)
    assert features.valid and _in_opening(features, opening)
    assert features.lumen_y > 0.8 and abs(features.lumen_x) < 0.1
    old = _features(result, _old())
    assert not _in_opening(old, opening)
    assert old.lumen_x == pytest.approx(PATCH[0], abs=0.05) and old.lumen_y == pytest.approx(PATCH[1], abs=0.05)


@pytest.mark.parametrize("patch_y", [-0.8, -0.9])
def test_a_patch_only_somewhat_darker_than_its_surround_at_the_edge_is_no_opening(patch_y):
    # The same patch cut by the top edge, its albedo 0.45 (its border about 2.2 times as bright: under
    # rim_opening_contrast 3), beside an opening in view: the rule changes nothing.
    result, opening = _scene(opening_y=0.2, opening_sigma=0.3, patch_y=patch_y, albedo=0.45)
    features, old = _features(result, CONFIG), _features(result, _old())
    assert _in_opening(features, opening)
    assert (features.lumen_x, features.lumen_y, features.confidence) == (old.lumen_x, old.lumen_y, old.confidence)


def test_at_a_field_stop_the_rule_does_not_apply():
    # The first scene seen through a circular field stop inside the frame: the rim is the stop, not the frame's
    # edge.  A rendered blade's shadow along a stop is as black against its border as an opening
    # (docs/accuracy.md, round 13: tuning-occluded), so there the sliver keeps being judged by its shape.
    y, x = np.mgrid[0:H, 0:W]
    field = np.hypot(x - (W - 1) / 2, y - (H - 1) / 2) <= 58.0
    result, _ = _scene(opening_y=1.2, opening_sigma=0.15, patch_y=PATCH[1], albedo=0.45, field=field)
    features, old = _features(result, CONFIG), _features(result, _old())
    assert (features.lumen_x, features.lumen_y, features.confidence) == (old.lumen_x, old.lumen_y, old.confidence)


def test_bad_settings_are_refused():
    from nav.errors import NavConfigError

    with pytest.raises(NavConfigError, match="rim_opening_contrast"):
        NavConfig(rim_opening_contrast=0.5)
    with pytest.raises(NavConfigError, match="rim_opening_ring"):
        NavConfig(rim_opening_ring=0)


def test_a_blank_band_on_the_frame_edge_is_no_opening(monkeypatch):
    # A band along the bottom edge with no estimate at all (no light came back: the outside of a field stop the
    # SFS stage's fit missed, a black occluder; rendered fresh5) beside an opening in view at (0, -0.4).  It is
    # black, not near black: the rule leaves it alone and the point stays on the opening, as without the rule.
    # Without the blank gate (OPENING_MAX_BLANK above 1) the band is judged an opening and wins (measured:
    # (0.00, 0.97)).
    import nav.regions

    result, opening = _scene(opening_y=-0.4, opening_sigma=0.2, patch_y=5.0, albedo=0.45)
    y, x = np.mgrid[0:H, 0:W]
    band = (y > (H - 1) / 2 + 0.94 * H / 2) & (np.abs(x - (W - 1) / 2) < 0.7 * W / 2)
    valid = ~band
    blank_band = depth_result(np.where(valid, result.depth, 0.0), valid,
                              brightness=np.where(valid, result.brightness, 0.0))
    features, old = _features(blank_band, CONFIG), _features(blank_band, _old())
    assert _in_opening(features, opening) and features.lumen_y == pytest.approx(-0.4, abs=0.05)
    assert (features.lumen_x, features.lumen_y) == (old.lumen_x, old.lumen_y)
    monkeypatch.setattr(nav.regions, "OPENING_MAX_BLANK", 1.01)
    ungated = _features(blank_band, CONFIG)
    assert not _in_opening(ungated, opening) and ungated.lumen_y > 0.9


def test_a_concave_near_black_region_on_the_frame_edge_is_no_opening():
    # A near-black U along the bottom edge (a band with two horns rising from it: the shape of the black outside
    # of a round stop, or of a shadow round an arc; solidity 0.33, under rim_opening_solidity 0.6) beside an opening
    # in view at (0, -0.4).  An opening and the frame are convex, so is what the frame shows of it: the rule leaves
    # the U alone.  Without the solidity gate the U is judged an opening and wins (measured: (0.00, 0.92)).
    result, opening = _scene(opening_y=-0.4, opening_sigma=0.2, patch_y=5.0, albedo=0.45)
    y, x = np.mgrid[0:H, 0:W]
    nx, ny = (x - (W - 1) / 2) / (W / 2), (y - (H - 1) / 2) / (H / 2)
    u_shape = ((ny > 0.94) & (np.abs(nx) < 0.7)) | ((np.abs(np.abs(nx) - 0.65) < 0.05) & (ny > 0.7))
    scene = depth_result(np.where(u_shape, 0.8, result.depth), np.ones((H, W), bool),
                         brightness=np.where(u_shape, 0.01, result.brightness))
    features, old = _features(scene, CONFIG), _features(scene, _old())
    assert _in_opening(features, opening) and features.lumen_y == pytest.approx(-0.4, abs=0.05)
    assert (features.lumen_x, features.lumen_y) == (old.lumen_x, old.lumen_y)
    ungated = _features(scene, dataclasses.replace(CONFIG, rim_opening_solidity=0.0))
    assert not _in_opening(ungated, opening) and ungated.lumen_y > 0.9
