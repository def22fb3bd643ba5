"""Golden regression over the recordings in ``recordings/``.

Each recording ``<clip>.mcap`` (raw input frames, lossless) has a golden file
``<clip>.golden.jsonl``: a header line, then one JSON line per frame with the
pipeline's figures for that frame (:data:`FIELDS`): depth statistics, a downsampled
depth map, and the navigation command.  ``oralstream regress`` replays every recording
through the pipeline as fast as possible, recomputes the figures and compares them
with stated tolerances; ``oralstream regress --bless`` rewrites the goldens after a
deliberate change.

Decisions:

* Only figures that depend on the input pixels and the configuration are stored:
  nothing from a wall clock (stage timings, latency) ever enters a golden.
* Floats are rounded to fixed decimals per figure (``Tolerance.decimals``) before
  they are written, so a golden diffs line by line and the rounding stays far below
  every tolerance.  NaN is written as ``null`` (JSON has no NaN) and compares equal to NaN
  only: one side NaN and the other a number is a mismatch.
* A float matches when ``|got - expected| <= atol + rtol * |expected|`` (the
  ``numpy.isclose`` rule); integers and booleans (``valid``, ``advance``, ``gated``,
  ``coasting``) must match exactly.
* The header records the SFS and navigation configuration the golden was made with,
  so a mismatch report can name the settings that changed since.
* Goldens accept outputs, not worse accuracy: where a recording has a truth file
  (``<clip>.truth.jsonl``), the same run is scored against it (:mod:`stream.truth`) and
  held to the floors of ``<recordings>/accuracy.toml``.  ``regress`` fails on a metric
  worse than its floor beyond its tolerance, or on a recording with truth but no floor;
  ``--bless`` refuses to write anything while a metric is below its floor, raises the
  floors that improved, and lowers one only with ``--accept-lower-accuracy``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stream.config import AppConfig, load_config
from stream.errors import ConfigError, StoppedBySignal, StreamError
from stream.frame import Frame
from stream.outputs import PlannedOutput, check_outputs, reserved_outputs
from stream.paths import read_input
from stream.pipeline import run_pipeline
from stream.truth import (
    FLOORS_NAME,
    MAX_JSONL_BYTES,
    Accuracy,
    Floors,
    Shortfall,
    bless_floors,
    describe,
    floors_path,
    floors_text,
    has_truth,
    read_floors,
    read_truth,
    score,
    shortfalls,
    truth_path,
)

#: Format tag of the header line; bump it when the figures change meaning.
GOLDEN_FORMAT = "oralstream-golden/1"
#: Suffix of a recording's golden file, next to ``<clip>.mcap``.
GOLDEN_SUFFIX = ".golden.jsonl"
#: Rows and columns of the block-mean depth map stored per frame.
GRID_SHAPE = (12, 16)
#: Depth percentiles stored per frame.
PERCENTILES = (5, 25, 50, 75, 95)
class GoldenError(StreamError, ValueError):
    """A golden file is missing, malformed or of another format version, or a frame is too
    small to make its figures."""


@dataclass(frozen=True, slots=True)
class Tolerance:
    """How close a recomputed figure must be to its golden value.

    ``exact`` figures (integers, booleans) must be equal; float figures pass when
    ``|got - expected| <= atol + rtol * |expected|``, and NaN matches only NaN.
    ``decimals`` is how a float figure is written: fixed decimals (not significant
    digits, which would write the ulp noise of a value near 0), fine enough that the
    rounding uses at most 5 % of ``atol``.
    """

    atol: float = 0.0
    rtol: float = 0.0
    exact: bool = False
    decimals: int = 0

    def allows(self, expected: float) -> float:
        """Return the largest allowed ``|got - expected|`` around ``expected``."""
        return self.atol + self.rtol * abs(expected)


_EXACT = Tolerance(exact=True)
#: Normalized depth lives in [0, 1]: 1e-4 of the range is far above float32 round-off
#: differences between FFT/BLAS builds and far below any visible change.
_DEPTH = Tolerance(atol=1e-4, rtol=1e-4, decimals=5)
#: Block means near the valid-region border change when one pixel flips validity.
_GRID = Tolerance(atol=1e-3, rtol=1e-3, decimals=4)
#: Normalized image coordinates (-1..1, 160 px per unit on a 320-pixel-wide frame) and
#: confidences (0..1): 1e-3 is a sixth of a pixel there.
_NAV = Tolerance(atol=1e-3, rtol=1e-3, decimals=5)
#: The NIS is a squared, covariance-scaled quantity: it amplifies small differences.
_NIS = Tolerance(atol=1e-3, rtol=1e-2, decimals=5)

#: Every per-frame figure, in file order, with its tolerance.
FIELDS: dict[str, Tolerance] = {
    "index": _EXACT,
    "timestamp_ns": _EXACT,
    "depth_nan_fraction": Tolerance(atol=1e-3, decimals=5),
    "depth_mean": _DEPTH,
    "depth_std": _DEPTH,
    **{f"depth_p{p:02d}": _DEPTH for p in PERCENTILES},
    "lumen_x": _NAV,
    "lumen_y": _NAV,
    "slope": _NAV,
    "steer_x": _NAV,
    "steer_y": _NAV,
    "confidence": _NAV,
    "innovation_nis": _NIS,
    "valid": _EXACT,
    "advance": _EXACT,
    "gated": _EXACT,
    "coasting": _EXACT,
    "depth_grid": _GRID,
}

_NAV_FIELDS = ("lumen_x", "lumen_y", "slope", "steer_x", "steer_y", "confidence", "innovation_nis",
               "valid", "advance", "gated", "coasting")


def _round(value: float, name: str) -> float | None:
    """Round to the decimals of figure ``name``; NaN becomes None (JSON null), -0.0 becomes 0.0."""
    value = float(value)
    return round(value, FIELDS[name].decimals) + 0.0 if math.isfinite(value) else None


def depth_grid(depth: np.ndarray, shape: tuple[int, int] = GRID_SHAPE) -> np.ndarray:
    """Block means of ``depth`` over its finite pixels.

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        Depth with NaN where invalid; ``H >= rows`` and ``W >= cols``.
    shape : (rows, cols)
        Number of blocks; block edges are ``linspace(0, H, rows + 1)`` rounded down.

    Returns
    -------
    ndarray, shape (rows, cols), float64
        Mean of the finite pixels of each block, NaN where a block has none.
    """
    rows, cols = shape
    height, width = depth.shape
    if height < rows or width < cols:
        raise GoldenError(f"depth of shape {depth.shape} is smaller than the {rows}x{cols} grid; "
                          "regress needs frames of at least that many pixels")
    finite = np.isfinite(depth)
    values = np.where(finite, depth, 0.0).astype(np.float64)
    row_starts = np.linspace(0, height, rows + 1).astype(int)[:-1]
    col_starts = np.linspace(0, width, cols + 1).astype(int)[:-1]

    def block_sums(a: np.ndarray) -> np.ndarray:
        return np.add.reduceat(np.add.reduceat(a, row_starts, axis=0), col_starts, axis=1)

    sums = block_sums(values)
    counts = block_sums(finite.astype(np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def frame_figures(frame: Frame) -> dict[str, Any]:
    """The golden figures of one processed frame (JSON-ready, floats rounded).

    Depth figures come from ``frame.depth.work_depth`` (normalized, NaN invalid), the depth
    at the size ``/sfs/depth`` stores it (SFS's working size), and the navigation figures
    from ``frame.nav``; a stage that did not run leaves its figures null.
    """
    figures: dict[str, Any] = {"index": frame.index, "timestamp_ns": frame.timestamp_ns}
    depth_names = ["depth_nan_fraction", "depth_mean", "depth_std", *(f"depth_p{p:02d}" for p in PERCENTILES)]
    if frame.depth is None:
        figures.update(dict.fromkeys(depth_names))
        grid = None
    else:
        # A DepthResult-alike without a working size (a test's stand-in) is its own stored size.  Not
        # getattr's default: that would be evaluated, resizing every frame to the input size for nothing.
        work = getattr(frame.depth, "work_depth", None)
        depth = np.asarray(frame.depth.depth if work is None else work)
        finite = depth[np.isfinite(depth)].astype(np.float64)
        if finite.size:
            stats = [1.0 - finite.size / depth.size, finite.mean(), finite.std(),
                     *np.percentile(finite, PERCENTILES)]
        else:
            stats = [1.0] + [math.nan] * (len(depth_names) - 1)
        figures.update({name: _round(v, name) for name, v in zip(depth_names, stats, strict=True)})
        grid = [[_round(v, "depth_grid") for v in row] for row in depth_grid(depth)]
    if frame.nav is None:
        figures.update(dict.fromkeys(_NAV_FIELDS))
    else:
        for name in _NAV_FIELDS:
            value = getattr(frame.nav, name)
            figures[name] = value if isinstance(value, bool) else _round(value, name)
    figures["depth_grid"] = grid
    return {name: figures[name] for name in FIELDS}


def config_fingerprint(config: AppConfig) -> dict[str, Any]:
    """The settings a golden depends on: the SFS and navigation sections."""
    return {"sfs": dataclasses.asdict(config.sfs), "nav": dataclasses.asdict(config.nav)}


def golden_text(figures: Sequence[dict[str, Any]], *, recording: str, config: AppConfig) -> str:
    """A golden file's text: the header line, then one line of figures per frame."""
    header = {"format": GOLDEN_FORMAT, "recording": recording, "frames": len(figures),
              "config": config_fingerprint(config)}
    lines = [json.dumps(header, sort_keys=True)]
    lines += [json.dumps(f, allow_nan=False) for f in figures]
    return "\n".join(lines) + "\n"


def write_golden(path: str | Path, figures: Sequence[dict[str, Any]], *, recording: str,
                 config: AppConfig, source: str | Path | None = None, force: bool = False) -> None:
    """Write a golden file (:func:`golden_text`) through the output guard.

    ``source``, the recording replayed, is the guard's input: a golden that is that recording
    (through a symlink or a hard link) is refused instead of overwritten.  An existing file there
    that is not a golden is refused unless ``force``.  A failed write keeps the previous golden whole.
    """
    planned = check_outputs(inputs={"recording": source}, outputs={"golden": path}, formats={"golden": "golden"},
                            force=force)
    with reserved_outputs(planned) as reserved:
        reserved.part("golden").write_text(golden_text(figures, recording=recording, config=config),
                                           encoding="utf-8")


def read_golden(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Read a golden file; return ``(header, figures)``.

    Raises
    ------
    GoldenError
        The file is missing, not JSON lines, of another format, or its frame count
        does not match its header.
    """
    p = Path(path)
    try:
        data = read_input(p, what="golden", fix="move it away and re-bless with `oralstream regress --bless`",
                          limit=MAX_JSONL_BYTES, error=GoldenError)
    except FileNotFoundError:
        raise GoldenError(f"golden {str(p)!r} does not exist; create it with `oralstream regress --bless`") \
            from None
    except OSError as exc:
        raise GoldenError(f"golden {str(p)!r} cannot be read ({exc.strerror}); check it, or move it away and "
                          f"re-bless with `oralstream regress --bless`") from None
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise GoldenError(f"golden {str(p)!r} is not UTF-8 text ({exc}); re-bless with `oralstream regress "
                          f"--bless`") from None
    try:
        header, *figures = (json.loads(line) for line in lines)
    except (json.JSONDecodeError, ValueError) as exc:
        raise GoldenError(f"golden {str(p)!r} is not JSON lines ({exc}); re-bless with `oralstream regress "
                          "--bless`") from None
    if not isinstance(header, dict) or header.get("format") != GOLDEN_FORMAT:
        raise GoldenError(f"golden {str(p)!r} has format {header.get('format') if isinstance(header, dict) else None!r}"
                          f", expected {GOLDEN_FORMAT!r}; re-bless with `oralstream regress --bless`")
    if header.get("frames") != len(figures):
        raise GoldenError(f"golden {str(p)!r} says {header.get('frames')!r} frames but holds {len(figures)}; "
                          "it was cut or edited: re-bless with `oralstream regress --bless`")
    return header, figures


@dataclass(frozen=True, slots=True)
class Mismatch:
    """One figure that differs from its golden value beyond its tolerance.

    Attributes
    ----------
    frame : int
        Position of the frame in the recording.
    field : str
        Figure name; ``depth_grid[r,c]`` for one block of the depth map.
    expected, got : float, bool, int or None
        Golden and recomputed values (None is NaN / not computed).
    difference : float or None
        ``|got - expected|`` for two finite numbers, else None.
    allowed : float or None
        The tolerance ``atol + rtol * |expected|`` for two finite numbers, else None.
    """

    frame: int
    field: str
    expected: Any
    got: Any
    difference: float | None
    allowed: float | None

    def describe(self) -> str:
        """One line: frame, field, expected vs got and by how much."""
        text = f"frame {self.frame}, {self.field}: expected {self.expected!r}, got {self.got!r}"
        if self.difference is not None and self.allowed is not None:
            return text + f" (|diff| {self.difference:.3g} > allowed {self.allowed:.3g})"
        if self.expected is None or self.got is None:
            return text + " (NaN or missing on one side only)"
        return text + " (must match exactly)"


def _compare_value(tolerance: Tolerance, expected: Any, got: Any) -> tuple[bool, float | None, float | None]:
    """Return ``(matches, |difference|, allowed)`` for one scalar figure."""
    if tolerance.exact:
        return (type(expected) is type(got) and expected == got), None, None
    if expected is None or got is None:
        return expected is None and got is None, None, None
    difference = abs(got - expected)
    allowed = tolerance.allows(expected)
    return difference <= allowed, difference, allowed


@dataclass(frozen=True, slots=True)
class Comparison:
    """The outcome of comparing one recording's figures with its golden.

    Attributes
    ----------
    recording : str
        Name of the recording.
    frames_expected, frames_got : int
        Frame counts of the golden and of the new run.
    mismatches : tuple of Mismatch
        Every figure beyond tolerance, in frame then field order.
    config_changes : tuple of str
        Settings that differ from those the golden was made with (``sfs.x: a -> b``).
    """

    recording: str
    frames_expected: int
    frames_got: int
    mismatches: tuple[Mismatch, ...]
    config_changes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True when every frame is present and every figure is within tolerance."""
        return not self.mismatches and self.frames_expected == self.frames_got

    def report(self) -> str:
        """A short text: OK, or the first diverging frame and field and a per-field tally."""
        if self.ok:
            return f"{self.recording}: OK ({self.frames_got} frames)"
        lines = [f"{self.recording}: MISMATCH"]
        if self.frames_expected != self.frames_got:
            lines.append(f"  frame count: expected {self.frames_expected}, got {self.frames_got}")
        if self.mismatches:
            frames = sorted({m.frame for m in self.mismatches})
            lines.append(f"  first divergence: {self.mismatches[0].describe()}")
            lines.append(f"  {len(frames)} of {min(self.frames_expected, self.frames_got)} frames differ")
            tally: dict[str, int] = {}
            for m in self.mismatches:
                name = m.field.split("[")[0]
                tally[name] = tally.get(name, 0) + 1
            lines.append("  fields: " + ", ".join(f"{name} ({n})" for name, n in tally.items()))
        if self.config_changes:
            lines.append("  settings changed since the golden: " + "; ".join(self.config_changes))
        return "\n".join(lines)


def _flatten(prefix: str, value: Any) -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, sub in value.items():
            out.update(_flatten(f"{prefix}.{key}" if prefix else key, sub))
        return out
    return {prefix: list(value) if isinstance(value, tuple) else value}


def config_changes(golden_config: dict[str, Any], config: AppConfig) -> tuple[str, ...]:
    """The settings of ``config`` that differ from a golden header's ``config`` (``sfs.x: a -> b``)."""
    old = _flatten("", golden_config)
    new = _flatten("", json.loads(json.dumps(config_fingerprint(config))))
    return tuple(f"{key}: {old.get(key)!r} -> {new.get(key)!r}" for key in sorted(old.keys() | new.keys())
                 if old.get(key) != new.get(key))


def compare_figures(expected: Sequence[dict[str, Any]], got: Sequence[dict[str, Any]], *, recording: str,
                    tolerances: dict[str, Tolerance] = FIELDS) -> Comparison:
    """Compare recomputed figures with golden ones, frame by frame, field by field.

    Parameters
    ----------
    expected, got : sequence of dict
        Per-frame figures as written by :func:`write_golden` / made by :func:`frame_figures`.
    recording : str
        Name used in the report.
    tolerances : dict
        Tolerance per field (default :data:`FIELDS`).
    """
    mismatches: list[Mismatch] = []
    for position, (exp, new) in enumerate(zip(expected, got, strict=False)):
        for name, tolerance in tolerances.items():
            e, g = exp.get(name), new.get(name)
            if name == "depth_grid" and e is not None and g is not None:
                if np.shape(e) != np.shape(g):
                    mismatches.append(Mismatch(position, name, f"shape {np.shape(e)}", f"shape {np.shape(g)}",
                                               None, None))
                    continue
                for r, (row_e, row_g) in enumerate(zip(e, g, strict=True)):
                    for c, (ve, vg) in enumerate(zip(row_e, row_g, strict=True)):
                        ok, difference, allowed = _compare_value(tolerance, ve, vg)
                        if not ok:
                            mismatches.append(Mismatch(position, f"{name}[{r},{c}]", ve, vg, difference, allowed))
                continue
            ok, difference, allowed = _compare_value(tolerance, e, g)
            if not ok:
                mismatches.append(Mismatch(position, name, e, g, difference, allowed))
    return Comparison(recording=recording, frames_expected=len(expected), frames_got=len(got),
                      mismatches=tuple(mismatches))


class FiguresSink:
    """A sink that keeps the golden figures of every frame it is given (no files)."""

    name = "figures"

    def __init__(self) -> None:
        self.figures: list[dict[str, Any]] = []

    def write(self, frame: Frame) -> None:
        self.figures.append(frame_figures(frame))

    def close(self) -> None:
        """Nothing to flush: the figures stay in memory."""


def regress_config(config: AppConfig | None = None) -> AppConfig:
    """``config`` (default: the project defaults) with the replay run as fast as possible, unbounded."""
    base = config if config is not None else load_config()
    return dataclasses.replace(base, pipeline=dataclasses.replace(base.pipeline, pace="asap", max_frames=None))


def run_recording(recording: str | Path, config: AppConfig, *, log: Callable[[str], None] = lambda _: None
                  ) -> list[dict[str, Any]]:
    """Replay ``recording`` through the pipeline (asap, no output sinks); return its figures per frame."""
    sink = FiguresSink()
    result = run_pipeline(regress_config(config), source=str(recording), sinks=[sink], log=log)
    if result.stop_reason.startswith("SIG"):
        # A cut replay is not the recording's figures: a golden made from it, or a check against
        # one, would be wrong.  (Before, a signal mid-bless wrote a golden of the frames so far.)
        raise StoppedBySignal(f"stopped by {result.stop_reason} while replaying {str(recording)!r} (after "
                              f"{len(sink.figures)} frames); no golden or floor was written",
                              signal_name=result.stop_reason)
    return sink.figures


def golden_path(recording: str | Path) -> Path:
    """Where the golden of ``recording`` (``<clip>.mcap``) lives."""
    p = Path(recording)
    return p.with_name(p.stem + GOLDEN_SUFFIX)


def bless(recording: str | Path, config: AppConfig, *, log: Callable[[str], None] = lambda _: None,
          force: bool = False) -> Path:
    """Recompute and (over)write the golden of ``recording``; return its path."""
    path = golden_path(recording)
    # Checked before the replay: a golden that cannot be written fails in a second, not after it.
    check_outputs(inputs={"recording": recording}, outputs={"golden": path}, formats={"golden": "golden"},
                  force=force)
    figures = run_recording(recording, config, log=log)
    write_golden(path, figures, recording=Path(recording).name, config=config, source=recording, force=force)
    return path


def check(recording: str | Path, config: AppConfig, *, log: Callable[[str], None] = lambda _: None) -> Comparison:
    """Replay ``recording`` and compare it with its golden."""
    return check_with_figures(recording, config, log=log)[0]


def check_with_figures(recording: str | Path, config: AppConfig, *, log: Callable[[str], None] = lambda _: None
                       ) -> tuple[Comparison, list[dict[str, Any]]]:
    """:func:`check`, also returning the replay's figures (to score them against the truth)."""
    header, expected = read_golden(golden_path(recording))
    got = run_recording(recording, config, log=log)
    comparison = compare_figures(expected, got, recording=Path(recording).name)
    return dataclasses.replace(comparison, config_changes=config_changes(header.get("config", {}), config)), got


@dataclass(frozen=True, slots=True)
class AccuracyCheck:
    """A replay's accuracy against its truth, judged by its floors.

    Attributes
    ----------
    recording : str
        Name of the recording (its key in ``accuracy.toml``).
    accuracy : Accuracy
        What this run measured.
    floor : dict of str to float
        The recording's floors (empty: none yet).
    shortfalls : tuple of Shortfall
        The metrics worse than their floor beyond the tolerance.
    """

    recording: str
    accuracy: Accuracy
    floor: dict[str, float]
    shortfalls: tuple[Shortfall, ...]

    @property
    def ok(self) -> bool:
        """True when the recording has floors and no metric falls below them."""
        return bool(self.floor) and not self.shortfalls

    def report(self) -> str:
        """One indented line: accuracy OK, below its floor, or without a floor."""
        if not self.floor:
            return (f"  accuracy: no floor for {self.recording} in {FLOORS_NAME} (measured {describe(self.accuracy)});"
                    " set it with `oralstream regress --bless`")
        if self.shortfalls:
            return "  ACCURACY BELOW FLOOR: " + "; ".join(s.describe() for s in self.shortfalls)
        return f"  accuracy OK: {describe(self.accuracy)}"


def check_accuracy(recording: str | Path, figures: Sequence[dict[str, Any]], floors: Floors) -> AccuracyCheck | None:
    """Score a replay of ``recording`` against its truth file and floors; None when it has no truth."""
    truth = truth_path(recording)
    if not has_truth(recording):
        return None
    accuracy = score(figures, read_truth(truth))
    name = Path(recording).name
    floor = dict(floors.recordings.get(name, {}))
    return AccuracyCheck(recording=name, accuracy=accuracy, floor=floor,
                         shortfalls=tuple(shortfalls(accuracy, floor, floors.tolerances)))


def find_recordings(directory: str | Path) -> list[Path]:
    """The ``*.mcap`` recordings of ``directory``, sorted by name.

    Raises
    ------
    ConfigError
        ``directory`` is missing, not a directory, or holds no recording.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ConfigError(f"--recordings {str(d)!r} is not a directory; pass the folder holding <clip>.mcap files")
    recordings = sorted(d.glob("*.mcap"))
    if not recordings:
        raise ConfigError(f"--recordings {str(d)!r} holds no .mcap recording; regenerate them with "
                          "`python scripts/make_recordings.py`")
    return recordings


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream regress``."""
    parser = subparsers.add_parser(
        "regress", help="replay the regression recordings and compare with their goldens",
        description="Replay every recording in --recordings through the pipeline (as fast as possible, no "
                    "sinks) and compare per-frame depth and navigation figures with the golden files. "
                    "Exit 1 with a report on mismatch.")
    parser.add_argument("--recordings", default="recordings", help="folder of <clip>.mcap recordings and goldens "
                                                                    "(default: recordings)")
    parser.add_argument("--bless", action="store_true", help="rewrite the goldens from this run (after a "
                                                             "deliberate change); refused while accuracy against "
                                                             "the truth is below its floor")
    parser.add_argument("--accept-lower-accuracy", action="store_true",
                        help="with --bless: also lower the accuracy floors to this run's figures (a deliberate "
                             "trade, e.g. a new navigation)")
    parser.add_argument("--force", action="store_true",
                        help="with --bless: replace an existing file at a golden's path even if it is not a golden")
    parser.add_argument("--config", default=None, help="TOML configuration to run with (default: project "
                                                       "defaults)")
    return parser


def plan_bless(recordings: Sequence[Path], floors_file: Path, *, config_path: str | Path | None = None,
               force: bool = False) -> dict[str, PlannedOutput]:
    """Check every file ``--bless`` writes before anything is replayed or written.

    The inputs are the recordings, their truth files and the configuration; the outputs are the
    goldens and the floors file.  No output may be one of the inputs or another output (by path,
    symlink or hard link); an existing file at a golden's path must be a golden (or ``force``).

    Raises
    ------
    ConfigError, SinkError
        As :func:`stream.outputs.check_outputs`, naming the file and the fix.
    """
    inputs: dict[str, str | Path | None] = {"--config": config_path}
    for recording in recordings:
        inputs[f"recording {recording.name!r}:"] = recording
        inputs[f"truth of {recording.name!r}:"] = truth_path(recording)
    goldens: dict[str, str | Path | None] = {f"golden of {r.name!r}:": golden_path(r) for r in recordings}
    # The floors file needs no format check: read_floors has parsed it (or it does not exist).
    try:
        return check_outputs(inputs=inputs, outputs=goldens | {"floors": floors_file},
                             formats=dict.fromkeys(goldens, "golden"), force=force)
    except ConfigError as exc:
        # A golden's path follows from its recording's name: there is no output path to pass.
        raise ConfigError(str(exc).replace("pass a different output path", "remove that link or rename the file")
                          .replace("pass another path, or --force", "move it away, or pass --force")) from None


def _bless_all(recordings: Sequence[Path], config: AppConfig, floors: Floors, *, floors_file: Path,
               accept_lower: bool, planned: dict[str, PlannedOutput]) -> int:
    """Bless every recording, or none of them when accuracy fell below a floor (unless ``accept_lower``).

    The goldens and the floors (``planned``, :func:`plan_bless`) are written as one set of reserved
    outputs: each is put in place only when every one was written, so an error or a signal
    midway leaves the previous goldens and floors whole.
    """
    runs = [(recording, run_recording(recording, config)) for recording in recordings]
    checks = [(recording, check_accuracy(recording, figures, floors)) for recording, figures in runs]
    below = [c for _, c in checks if c is not None and c.shortfalls]
    if below and not accept_lower:
        for c in below:
            print(f"{c.recording}: accuracy below its floor: " + "; ".join(s.describe() for s in c.shortfalls))
        print("regress: nothing blessed; fix the regression, or lower the floors deliberately with "
              "`oralstream regress --bless --accept-lower-accuracy`")
        return 1
    scored = [(recording, c) for recording, c in checks if c is not None]
    if not scored:
        planned = {flag: output for flag, output in planned.items() if flag != "floors"}
    messages = []
    with reserved_outputs(planned) as reserved:
        for recording, figures in runs:
            text = golden_text(figures, recording=recording.name, config=config)
            reserved.part(f"golden of {recording.name!r}:").write_text(text, encoding="utf-8")
            messages.append(f"{recording.name}: blessed {golden_path(recording)}")
        for recording, c in scored:
            floors.recordings[recording.name] = bless_floors(c.floor, c.accuracy, accept_lower=accept_lower)
            lowered = "; lowered: " + ", ".join(s.metric for s in c.shortfalls) if c.shortfalls else ""
            messages.append(f"{recording.name}: accuracy floors {describe(c.accuracy)}{lowered}")
        if scored:
            reserved.part("floors").write_text(floors_text(floors), encoding="utf-8")
            messages.append(f"regress: accuracy floors in {floors_file}")
    print("\n".join(messages))
    return 0


def run(args: argparse.Namespace) -> int:
    """Check (or ``--bless``) every recording; print one report each; exit 1 on any mismatch or accuracy drop."""
    if args.accept_lower_accuracy and not args.bless:
        raise ConfigError("--accept-lower-accuracy lowers the floors when blessing; pass it with --bless")
    config = regress_config(load_config(args.config))
    recordings = find_recordings(args.recordings)
    floors_file = floors_path(args.recordings)
    floors = read_floors(floors_file)
    if args.force and not args.bless:
        raise ConfigError("--force replaces files at the goldens' paths when blessing; pass it with --bless")
    if args.bless:
        planned = plan_bless(recordings, floors_file, config_path=args.config, force=args.force)
        return _bless_all(recordings, config, floors, floors_file=floors_file, accept_lower=args.accept_lower_accuracy,
                          planned=planned)
    failed = 0
    for recording in recordings:
        comparison, figures = check_with_figures(recording, config)
        accuracy = check_accuracy(recording, figures, floors)
        print(comparison.report())
        if accuracy is not None:
            print(accuracy.report())
        failed += 0 if comparison.ok and (accuracy is None or accuracy.ok) else 1
    return 1 if failed else 0
