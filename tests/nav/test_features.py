"""lumen_features on analytic depth maps whose deep region is known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import rankdata

from nav.config import NavConfig
from nav.errors import NavInputError
from nav.features import _ranks, lumen_features
from nav.regions import compactness as _compactness
from sfs.views import side_view

H, W = 120, 160
CONFIG = NavConfig()
#: The side view's claim at full strength (NavConfig.agreement_linearity off): the point-mirrored blob's side view
#: below is a bump, not a ramp, which the rule weighs down (tests/nav/test_agreement_linearity.py); here it stands
#: in for a firm claim, to test the agreement's own formula.
FULL_CLAIM = NavConfig(agreement_linearity=False)


def _grid(h: int = H, w: int = W) -> tuple[np.ndarray, np.ndarray]:
    """Normalized coordinates of pixel centres (x right, y down, -1..1 over half sizes)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    return (x - (w - 1) / 2) / (w / 2), (y - (h - 1) / 2) / (h / 2)


def _blob(x0: float, y0: float, *, sigma: float = 0.25, h: int = H, w: int = W) -> np.ndarray:
    """Depth of a round deep region at (x0, y0) (round in pixels), normalized to [0, 1]."""
    x, y = _grid(h, w)
    r2 = ((x - x0) * w / 2) ** 2 + ((y - y0) * h / 2) ** 2
    depth = np.exp(-r2 / (2 * (sigma * h / 2) ** 2))
    return ((depth - depth.min()) / (depth.max() - depth.min())).astype(np.float32)


def _all_valid(depth: np.ndarray) -> np.ndarray:
    return np.ones(depth.shape, dtype=bool)


@pytest.mark.parametrize(("x0", "y0"), [(0.0, 0.0), (-0.4, -0.3), (0.5, 0.2), (0.1, 0.5), (-0.3, 0.45)])
def test_centroid_of_a_known_deep_blob(x0, y0):
    # The deepest tenth of a round Gaussian blob is a disc centred on it: centroid within 0.02.
    depth = _blob(x0, y0)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    assert features.valid
    assert abs(features.lumen_x - x0) < 0.02 and abs(features.lumen_y - y0) < 0.02
    assert features.distinctness > 0.9


def test_blank_hole_in_the_field_is_the_lumen():
    # Sec. IV-B: where no light came back the SFS stage blanks the pixel; that is the far
    # lumen.  A blank disc at (0.3, -0.2) inside a near wall (depth increasing toward it,
    # NaN in the hole) gives a centroid within 0.02 of the disc centre.
    x, y = _grid()
    r2 = ((x - 0.3) * W / 2) ** 2 + ((y + 0.2) * H / 2) ** 2
    hole = r2 < 15.0**2
    depth = (0.8 * np.exp(-r2 / (2 * 40.0**2))).astype(np.float32)
    depth[hole] = np.nan
    features = lumen_features(depth, ~hole, config=CONFIG)
    assert features.valid
    assert abs(features.lumen_x - 0.3) < 0.02 and abs(features.lumen_y + 0.2) < 0.02
    assert features.support == pytest.approx(1.0 - hole.mean(), abs=0.02)


def test_field_mask_limits_the_search():
    # A deeper spot outside the field (the scope's black border) must not be the lumen.
    depth = _blob(0.2, 0.1)
    x, y = _grid()
    field = x**2 + y**2 < 0.9**2
    depth[~field] = 1.0
    features = lumen_features(depth, field.copy(), config=CONFIG, field_mask=field)
    assert abs(features.lumen_x - 0.2) < 0.02 and abs(features.lumen_y - 0.1) < 0.02


@pytest.mark.parametrize("sign", [1, -1])
def test_side_view_slope_gives_the_bend(sign):
    # Depth rising toward +y (sign 1) or -y (sign -1): the side view's descending slope has
    # that sign, bend follows it, and the ramp's slope 0.25 is recovered within 0.05.
    _, y = _grid()
    depth = (0.5 + 0.25 * sign * y).astype(np.float32)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    assert features.bend == sign
    assert features.slope == pytest.approx(sign * 0.25, abs=0.05)


def test_centred_blob_has_no_bend():
    depth = _blob(0.0, 0.0)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    assert features.bend == 0 and abs(features.slope) < CONFIG.bend_slope


def test_wall_is_less_distinct_than_a_lumen():
    # Facing a tilted wall the deepest tenth is a band along one edge: low distinctness
    # (< 0.3), while a lumen blob scores > 0.9.
    x, _ = _grid()
    wall = ((x + 1) / 2).astype(np.float32)
    features = lumen_features(wall, _all_valid(wall), config=CONFIG)
    assert features.distinctness < 0.3
    assert features.confidence < 0.3


def test_noise_has_no_distinct_deep_region():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    assert features.distinctness < 0.1
    assert features.confidence < CONFIG.min_confidence


def test_side_view_disagreeing_with_the_lumen_lowers_confidence():
    # A wide deep region tilts the per-row and per-column medians toward it (agreement > 0.9);
    # the side view of the point-mirrored map points away from the lumen (agreement < 0.2).
    depth = _blob(0.5, 0.3, sigma=0.6)
    agreeing = lumen_features(depth, _all_valid(depth), config=CONFIG)
    flipped = side_view(depth[::-1, ::-1].copy())
    disagreeing = lumen_features(depth, _all_valid(depth), config=FULL_CLAIM, side=flipped)
    assert agreeing.agreement > 0.9
    assert disagreeing.agreement < 0.2
    assert disagreeing.confidence < 0.25 * agreeing.confidence


@pytest.mark.parametrize("radius", [0.19, 0.21, 0.25, 0.3, 0.35, 0.4, 0.5])
def test_agreement_falls_continuously_as_the_lumen_leaves_the_centre(radius):
    # The side view of the point-mirrored map points straight away from the lumen (cos = -1).
    # Within _CENTRE_RADIUS 0.2 the lumen claims no direction (agreement 1); from 0.4 on the
    # claim is firm and the agreement is (1 + cos) / 2 = 0; in between it falls linearly with
    # the radius, 1 - (r / 0.2 - 1) within 0.06 (the slopes are firm here, |slope| > 2 bend_slope).
    # It used to drop from 1 to 0 at 0.2: a near-centred lumen with a side view barely tilted
    # the other way lost all its confidence.
    depth = _blob(0.8 * radius, 0.6 * radius, sigma=0.6)
    features = lumen_features(depth, _all_valid(depth), config=FULL_CLAIM, side=side_view(depth[::-1, ::-1].copy()))
    assert np.hypot(features.lumen_x, features.lumen_y) == pytest.approx(radius, abs=0.01)
    assert np.hypot(features.slope_x, features.slope) > 2 * CONFIG.bend_slope
    assert features.agreement == pytest.approx(float(np.clip(2.0 - radius / 0.2, 0.0, 1.0)), abs=0.06)


def test_mirrored_depth_mirrors_the_features():
    depth = _blob(0.35, -0.25)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    mirrored = lumen_features(depth[:, ::-1].copy(), _all_valid(depth), config=CONFIG)
    # Within a quarter pixel (0.003 of the half width): ties at a level's threshold can put one
    # boundary pixel on either side.
    assert mirrored.lumen_x == pytest.approx(-features.lumen_x, abs=0.003)
    assert mirrored.lumen_y == pytest.approx(features.lumen_y, abs=0.003)
    assert mirrored.confidence == pytest.approx(features.confidence, abs=0.01)


def test_large_frame_uses_the_same_geometry():
    # A 480x640 frame is read on a strided grid; the centroid stays within 0.02.
    depth = _blob(-0.3, 0.2, h=480, w=640)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG)
    assert abs(features.lumen_x + 0.3) < 0.02 and abs(features.lumen_y - 0.2) < 0.02


def test_blank_frame_is_not_valid():
    depth = np.full((H, W), np.nan, dtype=np.float32)
    features = lumen_features(depth, np.zeros((H, W), dtype=bool), config=CONFIG)
    assert not features.valid and features.confidence == 0.0 and features.support == 0.0
    assert features.lumen is None


def test_saturated_frame_is_not_valid():
    depth = _blob(0.2, 0.2)
    brightness = np.ones((H, W), dtype=np.float32)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG, brightness=brightness)
    assert not features.valid and features.support == 0.0


def test_empty_field_is_not_valid():
    depth = _blob(0.2, 0.2)
    none = np.zeros((H, W), dtype=bool)
    features = lumen_features(depth, none, config=CONFIG, field_mask=none)
    assert not features.valid


def test_rejects_1d_depth():
    with pytest.raises(NavInputError, match="2-D"):
        lumen_features(np.zeros(10, np.float32), np.ones(10, bool), config=CONFIG)


def test_rejects_integer_depth():
    with pytest.raises(NavInputError, match="float32 or float64"):
        lumen_features(np.zeros((H, W), np.uint8), np.ones((H, W), bool), config=CONFIG)


def test_rejects_valid_mask_of_wrong_shape():
    with pytest.raises(NavInputError, match="valid_mask"):
        lumen_features(np.zeros((H, W), np.float32), np.ones((H, W + 1), bool), config=CONFIG)


def test_rejects_non_bool_field_mask():
    with pytest.raises(NavInputError, match="field_mask"):
        lumen_features(np.zeros((H, W), np.float32), np.ones((H, W), bool), config=CONFIG,
                       field_mask=np.ones((H, W), np.uint8))


def test_rejects_ray_cosine_of_wrong_shape():
    with pytest.raises(NavInputError, match="ray_cosine"):
        lumen_features(np.zeros((H, W), np.float32), np.ones((H, W), bool), config=CONFIG,
                       ray_cosine=np.ones((W, H), np.float32))


def test_rejects_brightness_of_wrong_shape():
    with pytest.raises(NavInputError, match="brightness"):
        lumen_features(np.zeros((H, W), np.float32), np.ones((H, W), bool), config=CONFIG,
                       brightness=np.ones((H, 3), np.float32))


def test_dark_deep_region_wins_over_a_lit_one():
    # Two equally deep blobs; the left one is lit (a wall at grazing incidence reads deep in
    # shading-based depth but is bright), the right one is dark.  The lumen is dark and
    # deep: the lumen point lies within 0.05 of the dark blob.  With darkness_weight 0 the depth
    # alone cannot tell them apart: the regions tie (margin < 0.05, so no confidence), and the
    # point is on one of them, never between them as a percentile centroid would be.
    depth = np.maximum(_blob(-0.5, 0.0, sigma=0.15), _blob(0.5, 0.0, sigma=0.15))
    x, _ = _grid()
    brightness = np.where(x < 0.0, 0.8, 0.1).astype(np.float32)
    features = lumen_features(depth, _all_valid(depth), config=CONFIG, brightness=brightness)
    assert abs(features.lumen_x - 0.5) < 0.05 and abs(features.lumen_y) < 0.05
    assert features.margin > 0.5
    depth_only = lumen_features(depth, _all_valid(depth), config=NavConfig(darkness_weight=0.0),
                                brightness=brightness)
    assert abs(abs(depth_only.lumen_x) - 0.5) < 0.05 and depth_only.margin < 0.05
    assert depth_only.confidence < CONFIG.min_confidence


def test_uniform_brightness_leaves_the_depth_ranking_alone():
    # Ranks: a constant brightness ties everywhere and adds the same score to every pixel (the
    # same regions; their scores' powers shift, so within a quarter pixel).
    depth = _blob(0.3, -0.2)
    without = lumen_features(depth, _all_valid(depth), config=CONFIG)
    uniform = lumen_features(depth, _all_valid(depth), config=CONFIG, brightness=np.full((H, W), 0.4, np.float32))
    assert uniform.lumen_x == pytest.approx(without.lumen_x, abs=0.003)
    assert uniform.lumen_y == pytest.approx(without.lumen_y, abs=0.003)


def test_ray_distance_leans_toward_the_periphery():
    # A flat wall facing the camera has one z-depth everywhere; its ray distance
    # z / cos(alpha) grows toward the corners.  With the ray cosines of a 90 deg field the
    # deepest pixels are the four corners (four equal regions: one of them is chosen, with no
    # margin over the others, so no confidence); with
    # all cosines 1 ranking by ray distance is ranking by z-depth.
    x, y = _grid()
    fx = (W / 2) / np.tan(np.radians(45.0))
    cos_alpha = 1.0 / np.sqrt(1.0 + (x * W / 2 / fx) ** 2 + (y * H / 2 / fx) ** 2)
    tilted = _blob(0.4, 0.3)
    by_z = lumen_features(tilted, _all_valid(tilted), config=CONFIG)
    by_ones = lumen_features(tilted, _all_valid(tilted), config=CONFIG, ray_cosine=np.ones((H, W)))
    assert by_ones.lumen_x == by_z.lumen_x and by_ones.lumen_y == by_z.lumen_y
    wall = np.full((H, W), 0.5, np.float32)
    corners = lumen_features(wall, _all_valid(wall), config=CONFIG, ray_cosine=cos_alpha)
    assert abs(corners.lumen_x) > 0.6 and abs(corners.lumen_y) > 0.6
    assert corners.margin < 0.05 and corners.distinctness < 0.05


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ranks_are_the_mean_ranks_of_the_values(seed):
    # The key-sort ranking against scipy's tie-averaged ranks, on float32 values of both
    # signs, a zero of each sign (equal values), many ties, infinities and extreme magnitudes.
    rng = np.random.default_rng(seed)
    values = np.concatenate([
        rng.normal(0.0, 1.0, 3000), np.round(rng.normal(0.0, 1.0, 3000), 1), [0.0, -0.0, np.inf, -np.inf],
        rng.choice([-1.0, 1.0], 500) * 10.0 ** rng.uniform(-40, 38, 500),
    ]).astype(np.float32)
    rng.shuffle(values)
    expected = (rankdata(values, method="average") - 1.0) / (values.size - 1)
    np.testing.assert_allclose(_ranks(values), expected, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize("aspect", [1.0, 2.0, 4.0, 8.0])
def test_compactness_is_the_axis_ratio_of_an_ellipse(aspect):
    # A uniform ellipse sampled on the pixel grid: compactness = min(1, 2 * minor / major) within 3 %.
    minor = 12.0
    y, x = np.mgrid[-100:101, -100:101].astype(np.float64)
    inside = (x / (minor * aspect)) ** 2 + (y / minor) ** 2 <= 1.0
    # Rotated by 30 deg: the covariance has an off-diagonal term.
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    xs, ys = c * x[inside] - s * y[inside], s * x[inside] + c * y[inside]
    assert _compactness(xs, ys, 1.0) == pytest.approx(min(1.0, 2.0 / aspect), rel=0.03)
