"""Accuracy against truth (stream/truth.py) on figures and truths built here with known answers."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from stream.truth import (
    METRICS,
    Accuracy,
    Floors,
    TruthError,
    bless_floors,
    read_floors,
    read_truth,
    score,
    shortfalls,
    write_floors,
)

WIDTH, HEIGHT, HFOV = 320, 240, 90.0


def _truth(frames: list[dict[str, Any]]) -> Any:
    from stream.truth import Truth

    return Truth(width=WIDTH, height=HEIGHT, hfov_deg=HFOV, frames=tuple(frames))


def _true_frame(index: int, lumen: tuple[float, float] | None, *, blank: bool = False,
                grid: list[list[float | None]] | None = None) -> dict[str, Any]:
    return {"index": index, "timestamp_ns": index * 1000, "blank": blank,
            "lumen_x": None if lumen is None else lumen[0], "lumen_y": None if lumen is None else lumen[1],
            "depth_grid_mm": grid}


def _figures(index: int, steer: tuple[float, float] | None, *, valid: bool = True, advance: bool = False,
             grid: list[list[float | None]] | None = None) -> dict[str, Any]:
    return {"index": index, "timestamp_ns": index * 1000, "valid": valid, "advance": advance,
            "steer_x": None if steer is None else steer[0], "steer_y": None if steer is None else steer[1],
            "depth_grid": grid}


def test_steering_on_the_true_lumen_has_no_error_and_a_known_offset_its_angle() -> None:
    # hfov 90 on 320 px: fx = 160, so x = 1 is the ray (1, 0, 1): 45 degrees off the axis.
    truth = _truth([_true_frame(0, (0.0, 0.0)), _true_frame(1, (0.0, 0.0))])
    exact = score([_figures(0, (0.0, 0.0)), _figures(1, (0.0, 0.0))], truth)
    assert exact.lumen_error_median_deg == pytest.approx(0.0, abs=1e-9)
    off = score([_figures(0, (1.0, 0.0)), _figures(1, (1.0, 0.0))], truth)
    assert off.lumen_error_median_deg == pytest.approx(45.0) and off.lumen_error_p90_deg == pytest.approx(45.0)
    # y is scaled by the height: y = 1 is the ray (0, 120/160, 1).
    down = score([_figures(0, (0.0, 1.0)), _figures(1, (0.0, 1.0))], truth)
    assert down.lumen_error_median_deg == pytest.approx(math.degrees(math.atan(0.75)))


def test_only_valid_commands_with_the_lumen_in_view_are_scored_for_error() -> None:
    truth = _truth([_true_frame(0, (0.0, 0.0)), _true_frame(1, (0.0, 0.0)), _true_frame(2, None),
                    _true_frame(3, (0.0, 0.0), blank=True)])
    figures = [_figures(0, (0.0, 0.0)), _figures(1, (1.0, 0.0), valid=False), _figures(2, (1.0, 0.0)),
               _figures(3, (1.0, 0.0))]
    accuracy = score(figures, truth)
    assert accuracy.lumen_error_median_deg == pytest.approx(0.0, abs=1e-9)
    assert accuracy.valid_in_view == 0.5
    assert accuracy.hazard_valid == 1.0  # frame 3: the light was covered and the command said valid
    assert accuracy.blind_advance == 0.0


def test_blind_advance_counts_advance_without_a_visible_lumen() -> None:
    truth = _truth([_true_frame(0, None), _true_frame(1, None), _true_frame(2, (0.1, 0.1), blank=True),
                    _true_frame(3, (0.1, 0.1))])
    figures = [_figures(0, None, advance=True), _figures(1, None), _figures(2, None, valid=False, advance=True),
               _figures(3, (0.1, 0.1), advance=True)]
    assert score(figures, truth).blind_advance == pytest.approx(2 / 3)


def test_depth_r_is_one_for_any_increasing_affine_map_and_nan_without_depth_truth() -> None:
    rng = np.random.default_rng(0)
    true = rng.uniform(10, 40, size=(12, 16))
    got = 0.02 * true - 0.1
    true_grid = [[float(v) for v in row] for row in true]
    got_grid = [[float(v) for v in row] for row in got]
    got_grid[0][0] = None  # a block without an estimate is left out, not a zero
    truth = _truth([_true_frame(0, (0.0, 0.0), grid=true_grid)])
    assert score([_figures(0, (0.0, 0.0), grid=got_grid)], truth).depth_r == pytest.approx(1.0)
    flipped = [[-v for v in row] for row in got.tolist()]
    assert score([_figures(0, (0.0, 0.0), grid=flipped)], truth).depth_r == pytest.approx(-1.0)
    assert math.isnan(score([_figures(0, (0.0, 0.0), grid=got_grid)], _truth([_true_frame(0, (0.0, 0.0))])).depth_r)


def test_nothing_to_measure_is_nan() -> None:
    accuracy = score([_figures(0, None, valid=False)], _truth([_true_frame(0, (0.0, 0.0))]))
    assert math.isnan(accuracy.lumen_error_median_deg) and math.isnan(accuracy.hazard_valid)
    assert math.isnan(accuracy.blind_advance) and accuracy.valid_in_view == 0.0


def test_a_run_of_other_frames_than_the_truth_is_refused() -> None:
    with pytest.raises(TruthError, match="timestamps"):
        score([_figures(0, (0.0, 0.0))], _truth([_true_frame(0, (0.0, 0.0)), _true_frame(1, (0.0, 0.0))]))


def _accuracy(**values: float) -> Accuracy:
    base = dict.fromkeys(METRICS, math.nan)
    base.update(values)
    return Accuracy(**base)


def test_shortfalls_respect_direction_and_tolerance() -> None:
    floor = {"lumen_error_median_deg": 5.0, "valid_in_view": 0.9, "hazard_valid": 0.0}
    tolerances = {"lumen_error_median_deg": 1.0, "valid_in_view": 0.05, "hazard_valid": 0.0}
    assert shortfalls(_accuracy(lumen_error_median_deg=6.0, valid_in_view=0.85, hazard_valid=0.0), floor,
                      tolerances) == []
    found = shortfalls(_accuracy(lumen_error_median_deg=6.01, valid_in_view=0.84, hazard_valid=0.1), floor,
                       tolerances)
    assert [s.metric for s in found] == ["lumen_error_median_deg", "valid_in_view", "hazard_valid"]
    # A floored metric that can no longer be measured is a shortfall too.
    assert [s.metric for s in shortfalls(_accuracy(valid_in_view=0.9), floor, tolerances)] == \
        ["lumen_error_median_deg", "hazard_valid"]


def test_bless_raises_floors_and_lowers_them_only_when_asked() -> None:
    floor = {"lumen_error_median_deg": 5.0, "depth_r": 0.95}
    better_and_worse = _accuracy(lumen_error_median_deg=4.0, depth_r=0.945, valid_in_view=1.0)
    assert bless_floors(floor, better_and_worse, accept_lower=False) == \
        {"lumen_error_median_deg": 4.0, "depth_r": 0.95, "valid_in_view": 1.0}
    assert bless_floors(floor, better_and_worse, accept_lower=True) == \
        {"lumen_error_median_deg": 4.0, "depth_r": 0.945, "valid_in_view": 1.0}
    # Blessing within the tolerance over and over never ratchets a floor down.
    for _ in range(5):
        floor = bless_floors(floor, _accuracy(lumen_error_median_deg=5.9, depth_r=0.941), accept_lower=False)
    assert floor == {"lumen_error_median_deg": 5.0, "depth_r": 0.95}


def test_floors_round_trip_and_bad_files_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "accuracy.toml"
    assert read_floors(path) == Floors()  # no file: no floors, the default tolerances
    floors = Floors(recordings={"a.mcap": {"depth_r": 0.97, "hazard_valid": 0.0}})
    floors.tolerances["depth_r"] = 0.02
    write_floors(path, floors)
    assert read_floors(path) == floors
    path.write_text('["a.mcap"]\ndepth_rr = 0.9\n')
    with pytest.raises(TruthError, match="depth_rr"):
        read_floors(path)
    path.write_text('["a.mcap"]\ndepth_r = "high"\n')
    with pytest.raises(TruthError, match="is not a number"):
        read_floors(path)
    path.write_text("[a\n")
    with pytest.raises(TruthError, match="cannot be read as TOML"):
        read_floors(path)


def test_read_truth_refuses_missing_malformed_and_cut_files(tmp_path: Path) -> None:
    path = tmp_path / "clip.truth.jsonl"
    with pytest.raises(TruthError, match="does not exist"):
        read_truth(path)
    path.write_text("{not json\n")
    with pytest.raises(TruthError, match="not JSON lines"):
        read_truth(path)
    header = {"format": "oralstream-truth/1", "frames": 2,
              "camera": {"width": WIDTH, "height": HEIGHT, "hfov_deg": HFOV}}
    path.write_text(json.dumps(header) + "\n" + json.dumps(_true_frame(0, None)) + "\n")
    with pytest.raises(TruthError, match="as many frames"):
        read_truth(path)
    header["frames"] = 1
    path.write_text(json.dumps(header) + "\n" + json.dumps(_true_frame(0, None)) + "\n")
    assert read_truth(path).frames[0]["lumen_x"] is None
