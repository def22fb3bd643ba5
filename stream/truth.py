"""Accuracy of the pipeline against a recording's ground truth, and the floors it must keep.

A rendered recording ``<clip>.mcap`` has its truth beside it, ``<clip>.truth.jsonl``
(``scripts/make_recordings.py``): a header with the camera, then per frame the true
lumen position (null when out of view), whether the light was covered (``blank``), and
the 12x16 block means of the true depth (``depth_grid_mm``, on the grid of
:func:`stream.regress.depth_grid`).  :func:`score` turns a run's per-frame figures
(:func:`stream.regress.frame_figures`) into an :class:`Accuracy`:

* ``lumen_error_median_deg`` / ``lumen_error_p90_deg``: angle between the steering ray
  (``steer_x, steer_y``) and the true lumen ray, over the frames whose lumen is in view
  and whose command is ``valid``;
* ``valid_in_view``: the fraction of frames with the lumen in view (light on) whose
  command is ``valid``;
* ``hazard_valid``: the fraction of hazard frames (light covered) whose command is
  ``valid`` (it must be 0);
* ``blind_advance``: the fraction of frames without a visible lumen (out of view or
  light covered) whose command says ``advance`` (it must be 0);
* ``depth_r``: Pearson r between the depth grid and the true depth grid, mean over the
  frames with at least 3 finite blocks on both.

A metric with nothing to measure (no hazard frame, no depth truth) is NaN and is not
judged.  The floors (``recordings/accuracy.toml``, :func:`read_floors`) hold, per
recording, the accuracy each metric must keep, and one tolerance per metric:
``oralstream regress`` fails when a metric is worse than its floor by more than its
tolerance, and ``--bless`` only moves a floor toward better accuracy unless
``--accept-lower-accuracy`` is given (:func:`bless_floors`).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stream.errors import StreamError
from stream.outputs import write_text_output
from stream.paths import read_input

TRUTH_FORMAT = "oralstream-truth/1"
#: Suffix of a recording's truth file, next to ``<clip>.mcap``.
TRUTH_SUFFIX = ".truth.jsonl"
#: Name of the floors file in a folder of recordings.
FLOORS_NAME = "accuracy.toml"
#: Largest truth or golden file read, in bytes (a frame's line is a few hundred bytes: over a day
#: of 30 fps frames); anything larger is not one of ours.
MAX_JSONL_BYTES = 1 << 30
#: Largest floors file read, in bytes (ours is under 1 KiB).
MAX_FLOORS_BYTES = 1 << 20


class TruthError(StreamError, ValueError):
    """A truth or floors file is malformed, or does not fit the run it is compared with."""


@dataclass(frozen=True, slots=True)
class Metric:
    """How one accuracy figure is judged.

    Attributes
    ----------
    higher_is_better : bool
        Direction of better accuracy.
    tolerance : float
        Default allowed worsening beyond the floor (the floors file may state its own).
    unit : str
        For reports.
    """

    higher_is_better: bool
    tolerance: float
    unit: str = ""


#: Every accuracy metric with its default tolerance.  The errors' tolerances are about a
#: tenth of their typical value (README "Navigation": 6-8 degrees median); one frame in
#: 40 is 0.025 of a fraction; a covered light or a blind advance is never tolerated.
METRICS: dict[str, Metric] = {
    "lumen_error_median_deg": Metric(higher_is_better=False, tolerance=1.0, unit=" deg"),
    "lumen_error_p90_deg": Metric(higher_is_better=False, tolerance=2.0, unit=" deg"),
    "valid_in_view": Metric(higher_is_better=True, tolerance=0.05),
    "hazard_valid": Metric(higher_is_better=False, tolerance=0.0),
    "blind_advance": Metric(higher_is_better=False, tolerance=0.0),
    "depth_r": Metric(higher_is_better=True, tolerance=0.01),
}


@dataclass(frozen=True, slots=True)
class Truth:
    """A recording's ground truth.

    Attributes
    ----------
    width, height : int
        Image size the truth was rendered at.
    hfov_deg : float
        The rendering camera's horizontal field of view (square pixels, centred).
    frames : tuple of dict
        One entry per frame: ``timestamp_ns``, ``lumen_x``, ``lumen_y`` (None out of
        view), ``blank``, and ``depth_grid_mm`` where the file has it.
    """

    width: int
    height: int
    hfov_deg: float
    frames: tuple[dict[str, Any], ...]


def truth_path(recording: str | Path) -> Path:
    """Where the truth of ``recording`` (``<clip>.mcap`` or ``<clip>.avi``) lives."""
    p = Path(recording)
    return p.with_name(p.stem + TRUTH_SUFFIX)


def has_truth(recording: str | Path) -> bool:
    """Whether anything is at ``recording``'s truth path: a file, or a FIFO, a directory or a broken link,
    which :func:`read_truth` then refuses in one line (skipping it as "no truth" would hide the clip's
    accuracy check without a word)."""
    return os.path.lexists(truth_path(recording))


def read_truth(path: str | Path) -> Truth:
    """Read a truth file.

    Raises
    ------
    TruthError
        Not JSON lines, another format, or a frame count that does not match its header.
    """
    p = Path(path)
    try:
        data = read_input(p, what="truth", fix="regenerate it with `python scripts/make_recordings.py`",
                          limit=MAX_JSONL_BYTES, error=TruthError)
        header, *frames = (json.loads(line) for line in data.decode("utf-8").splitlines())
    except FileNotFoundError:
        raise TruthError(f"truth {str(p)!r} does not exist; regenerate it with `python scripts/make_recordings.py`") \
            from None
    except TruthError:
        raise
    except (OSError, ValueError) as exc:
        raise TruthError(f"truth {str(p)!r} is not JSON lines ({exc}); regenerate it with "
                         "`python scripts/make_recordings.py --truth-only`") from None
    if not isinstance(header, dict) or header.get("format") != TRUTH_FORMAT or header.get("frames") != len(frames):
        raise TruthError(f"truth {str(p)!r} is not an {TRUTH_FORMAT!r} file of as many frames as its header says; "
                         "regenerate it with `python scripts/make_recordings.py --truth-only`")
    camera = header["camera"]
    return Truth(width=int(camera["width"]), height=int(camera["height"]), hfov_deg=float(camera["hfov_deg"]),
                 frames=tuple(frames))


@dataclass(frozen=True, slots=True)
class Accuracy:
    """One run's accuracy against its truth (see the module docstring for each metric; NaN: not measurable)."""

    lumen_error_median_deg: float
    lumen_error_p90_deg: float
    valid_in_view: float
    hazard_valid: float
    blind_advance: float
    depth_r: float

    def as_dict(self) -> dict[str, float]:
        """Metric name -> value, in :data:`METRICS` order."""
        return asdict(self)


def _rays(x: np.ndarray, y: np.ndarray, truth: Truth) -> np.ndarray:
    """Unit camera rays of normalized image points (x right, y down, -1..1; nav/command.py's convention)."""
    focal = (truth.width / 2.0) / math.tan(math.radians(truth.hfov_deg) / 2.0)
    rays = np.stack([x * truth.width / (2.0 * focal), y * truth.height / (2.0 * focal), np.ones_like(x)], axis=-1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def _fraction(flags: Sequence[bool]) -> float:
    return float(np.mean(flags)) if len(flags) else math.nan


def _grid_r(got: Any, true: Any) -> float:
    if got is None or true is None:
        return math.nan
    a = np.asarray(got, dtype=np.float64)
    b = np.asarray(true, dtype=np.float64)  # None (JSON null) is NaN here
    both = np.isfinite(a) & np.isfinite(b)
    if both.sum() < 3 or np.ptp(a[both]) == 0.0 or np.ptp(b[both]) == 0.0:
        return math.nan
    return float(np.corrcoef(a[both], b[both])[0, 1])


def score(figures: Sequence[Mapping[str, Any]], truth: Truth) -> Accuracy:
    """Score a run's per-frame figures against ``truth``.

    Parameters
    ----------
    figures : sequence of dict
        :func:`stream.regress.frame_figures` of every frame of the run, in order.
    truth : Truth
        The recording's truth; it must hold the same frames (same timestamps).

    Raises
    ------
    TruthError
        The run and the truth do not hold the same frames.
    """
    got_times = [f["timestamp_ns"] for f in figures]
    true_times = [t["timestamp_ns"] for t in truth.frames]
    if got_times != true_times:
        raise TruthError(f"the run has {len(got_times)} frames and its truth {len(true_times)}, or their timestamps "
                         "differ; score a whole recording against the truth made with it")
    in_view = [f for f, t in zip(figures, truth.frames, strict=True) if t["lumen_x"] is not None and not t["blank"]]
    truth_in_view = [t for t in truth.frames if t["lumen_x"] is not None and not t["blank"]]
    steered = [(f, t) for f, t in zip(in_view, truth_in_view, strict=True)
               if f["valid"] and f["steer_x"] is not None and f["steer_y"] is not None]
    if steered:
        got = _rays(np.array([f["steer_x"] for f, _ in steered]), np.array([f["steer_y"] for f, _ in steered]), truth)
        true = _rays(np.array([t["lumen_x"] for _, t in steered]), np.array([t["lumen_y"] for _, t in steered]),
                     truth)
        errors = np.degrees(np.arccos(np.clip(np.sum(got * true, axis=1), -1.0, 1.0)))
        median, p90 = (float(v) for v in np.percentile(errors, (50, 90)))
    else:
        median = p90 = math.nan
    pairs = list(zip(figures, truth.frames, strict=True))
    depth_r = [_grid_r(f["depth_grid"], t.get("depth_grid_mm")) for f, t in pairs]
    depth_r = [r for r in depth_r if math.isfinite(r)]
    return Accuracy(
        lumen_error_median_deg=median,
        lumen_error_p90_deg=p90,
        valid_in_view=_fraction([bool(f["valid"]) for f in in_view]),
        hazard_valid=_fraction([bool(f["valid"]) for f, t in pairs if t["blank"]]),
        blind_advance=_fraction([bool(f["advance"]) for f, t in pairs if t["lumen_x"] is None or t["blank"]]),
        depth_r=float(np.mean(depth_r)) if depth_r else math.nan,
    )


@dataclass(frozen=True, slots=True)
class Floors:
    """The accuracy floors of a folder of recordings (``accuracy.toml``).

    Attributes
    ----------
    tolerances : dict of str to float
        Allowed worsening beyond the floor, per metric.
    recordings : dict of str to dict of str to float
        Recording file name -> metric -> floor.
    """

    tolerances: dict[str, float] = field(default_factory=lambda: {k: m.tolerance for k, m in METRICS.items()})
    recordings: dict[str, dict[str, float]] = field(default_factory=dict)


def floors_path(directory: str | Path) -> Path:
    """The floors file of a folder of recordings."""
    return Path(directory) / FLOORS_NAME


def read_floors(path: str | Path) -> Floors:
    """Read a floors file; a missing file gives no floors and the default tolerances.

    Raises
    ------
    TruthError
        Not TOML, an unknown metric, or a value that is not a number.
    """
    p = Path(path)
    try:
        data = tomllib.loads(read_input(p, what="floors file", fix="fix it or re-create it with `oralstream regress "
                                        "--bless`", limit=MAX_FLOORS_BYTES, error=TruthError).decode("utf-8"))
    except FileNotFoundError:
        return Floors()
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TruthError(f"floors {str(p)!r} cannot be read as TOML ({exc}); fix it or re-create it with "
                         "`oralstream regress --bless --accept-lower-accuracy`") from None
    floors = Floors()
    for table, values in data.items():
        if not isinstance(values, dict):
            raise TruthError(f"floors {str(p)!r}: {table!r} must be a table of metrics")
        for name, value in values.items():
            if name not in METRICS or isinstance(value, bool) or not isinstance(value, int | float):
                raise TruthError(f"floors {str(p)!r}: [{table}] {name} = {value!r} is not a number of a known "
                                 f"metric ({', '.join(METRICS)})")
        target = floors.tolerances if table == "tolerances" else floors.recordings.setdefault(table, {})
        target.update({name: float(value) for name, value in values.items()})
    return floors


def floors_text(floors: Floors) -> str:
    """``floors`` as TOML (the tolerances first, then one table per recording)."""
    lines = ["# Accuracy floors of `oralstream regress` against the recordings' *.truth.jsonl (stream/truth.py).",
             "# A metric worse than its floor by more than its tolerance fails `regress`, even after --bless;",
             "# --bless raises a floor when accuracy improves, and lowers one only with --accept-lower-accuracy.",
             "", "[tolerances]"]
    lines += [f"{name} = {floors.tolerances[name]!r}" for name in METRICS if name in floors.tolerances]
    for recording in sorted(floors.recordings):
        lines += ["", f'["{recording}"]']
        lines += [f"{name} = {round(value, 4)!r}" for name, value in floors.recordings[recording].items()]
    return "\n".join(lines) + "\n"


def write_floors(path: str | Path, floors: Floors) -> None:
    """Write ``floors`` (:func:`floors_text`) through ``path.part``, renamed when complete."""
    write_text_output(path, floors_text(floors), flag="floors")


@dataclass(frozen=True, slots=True)
class Shortfall:
    """A metric worse than its floor by more than its tolerance."""

    metric: str
    floor: float
    got: float
    tolerance: float

    def describe(self) -> str:
        """One phrase: the metric, what it got, its floor and tolerance."""
        unit = METRICS[self.metric].unit
        got = f"{self.got:.4g}{unit}" if math.isfinite(self.got) else "not measurable (no frame to score)"
        return f"{self.metric} {got} against the floor {self.floor:.4g}{unit} (tolerance {self.tolerance:.4g})"


def shortfalls(accuracy: Accuracy, floor: Mapping[str, float], tolerances: Mapping[str, float]) -> list[Shortfall]:
    """The metrics of ``accuracy`` worse than ``floor`` beyond their tolerance; a floored metric now NaN is one too."""
    found = []
    for name, value in accuracy.as_dict().items():
        if name not in floor:
            continue
        tolerance = tolerances.get(name, METRICS[name].tolerance)
        bound = floor[name] - tolerance if METRICS[name].higher_is_better else floor[name] + tolerance
        worse = value < bound if METRICS[name].higher_is_better else value > bound
        if not math.isfinite(value) or worse:
            found.append(Shortfall(metric=name, floor=floor[name], got=value, tolerance=tolerance))
    return found


def bless_floors(floor: Mapping[str, float], accuracy: Accuracy, *, accept_lower: bool) -> dict[str, float]:
    """The new floor of one recording after ``--bless``.

    Each measurable metric's floor moves to this run's value when that is better (or when
    there was no floor); a worse value keeps the old floor, so blessing within the
    tolerance again and again cannot ratchet the accuracy down.  With ``accept_lower``
    every floor is this run's value (the caller has checked :func:`shortfalls` first).
    """
    new: dict[str, float] = {}
    for name, value in accuracy.as_dict().items():
        if not math.isfinite(value):
            continue
        old = floor.get(name)
        if old is None or accept_lower:
            new[name] = value
        else:
            new[name] = max(old, value) if METRICS[name].higher_is_better else min(old, value)
    return new


def describe(accuracy: Accuracy) -> str:
    """One line of the measurable metrics."""
    return ", ".join(f"{name} {value:.4g}{METRICS[name].unit}" for name, value in accuracy.as_dict().items()
                     if math.isfinite(value)) or "nothing measurable"


__all__ = ["METRICS", "Accuracy", "Floors", "Shortfall", "Truth", "TruthError", "bless_floors", "describe",
           "floors_path", "read_floors", "read_truth", "score", "shortfalls", "truth_path", "write_floors"]
