"""Shared helpers of the benchmark scripts: depth metrics, timing statistics, data lookup.

Benchmarks are run on demand (``python benchmarks/<name>.py``), never by pytest.  Every
depth metric here is invariant to the unknown scale and offset of a relative depth map:

* :func:`pearson_affine` -- Pearson r between the truth and the prediction after the
  best least-squares scale + offset fit (equal to the plain Pearson r; the fit is
  returned too so a script can show it);
* :func:`rmse_fraction` -- RMSE of that fitted prediction as a fraction of the truth's
  range (max - min over the scored pixels);
* :func:`spearman` -- rank correlation, for sparse or only up-to-monotone references;
* :func:`time_call` -- median and inter-quartile range of a call's wall time.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.stats

#: Repository root (scripts put it on ``sys.path`` to import the project and ``benchmarks.common``).
REPO_ROOT = Path(__file__).resolve().parents[1]
#: Environment variable that overrides where the public benchmark data lives.
DATA_ENV = "ORALSTREAM_DATA"


def data_root() -> Path | None:
    """Folder of the public benchmark data (``$ORALSTREAM_DATA`` or ``<repo>/../shared/data``), None if absent."""
    candidates = [Path(os.environ[DATA_ENV])] if DATA_ENV in os.environ else []
    candidates.append(REPO_ROOT.parent / "shared" / "data")
    return next((path for path in candidates if path.is_dir()), None)


def _valid(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    prediction = np.asarray(prediction, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if prediction.shape != truth.shape:
        raise ValueError(f"prediction shape {prediction.shape} differs from truth shape {truth.shape}")
    valid = np.isfinite(prediction) & np.isfinite(truth)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    if valid.sum() < 3:
        raise ValueError(f"need at least 3 scored pixels, got {int(valid.sum())}; check the mask")
    return prediction[valid], truth[valid]


def affine_fit(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, float]:
    """Scale and offset ``(a, b)`` minimizing ``sum((a * prediction + b - truth)^2)`` over valid pixels."""
    x, y = _valid(prediction, truth, mask)
    design = np.stack([x, np.ones_like(x)], axis=1)
    (scale, offset), *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(scale), float(offset)


def pearson_affine(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Pearson r between truth and the affinely fitted prediction (NaNs and ``~mask`` ignored)."""
    x, y = _valid(prediction, truth, mask)
    if np.ptp(x) == 0.0 or np.ptp(y) == 0.0:
        return 0.0
    return float(np.corrcoef(x, y)[0, 1])


def rmse_fraction(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """RMSE of the affinely fitted prediction, as a fraction of the truth's range over the scored pixels."""
    x, y = _valid(prediction, truth, mask)
    scale, offset = affine_fit(prediction, truth, mask)
    span = float(np.ptp(y))
    if span == 0.0:
        raise ValueError("truth is constant over the scored pixels; its range cannot normalize the RMSE")
    return float(np.sqrt(np.mean((scale * x + offset - y) ** 2)) / span)


def spearman(prediction: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Spearman rank correlation over valid pixels or points."""
    x, y = _valid(prediction, truth, mask)
    return float(scipy.stats.spearmanr(x, y).statistic)


@dataclass(frozen=True)
class Timing:
    """Wall time of repeated calls, in milliseconds."""

    median_ms: float
    iqr_ms: float
    repeats: int

    def __str__(self) -> str:
        return f"{self.median_ms:.1f} ms (IQR {self.iqr_ms:.1f}, n={self.repeats})"


def timing_stats(samples_ns: Sequence[int]) -> Timing:
    """Median and inter-quartile range of durations given in nanoseconds."""
    ms = np.asarray(samples_ns, dtype=np.float64) / 1e6
    q1, median, q3 = np.percentile(ms, [25, 50, 75])
    return Timing(median_ms=float(median), iqr_ms=float(q3 - q1), repeats=len(ms))


def time_call(fn: Callable[[], object], *, repeats: int = 7, warmup: int = 1) -> Timing:
    """Time ``fn()`` ``repeats`` times after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - start)
    return timing_stats(samples)


def format_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Plain-text table with columns padded to their widest cell."""
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(lines)


def import_revision(revision: str, package: str, folder: Path, names: Sequence[tuple[str, str]]) -> tuple:
    """Objects of a git revision's ``package`` (``("nav.navigator", "Navigator")``, ...), apart from this tree's.

    The revision's package is unpacked into ``folder`` and imported under its own name; the
    modules it brings are then taken out of ``sys.modules`` again (its objects keep their own
    references), so this tree's package and the revision's run side by side in one process.
    """
    import importlib
    import io
    import subprocess
    import sys
    import tarfile

    root = Path(__file__).resolve().parents[1]
    archive = subprocess.run(["git", "-C", str(root), "archive", revision, package], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")

    def ours(name: str) -> bool:
        return name == package or name.startswith(package + ".")

    saved = {name: module for name, module in sys.modules.items() if ours(name)}
    for name in saved:
        del sys.modules[name]
    sys.path.insert(0, str(folder))
    try:
        return tuple(getattr(importlib.import_module(module), attribute) for module, attribute in names)
    finally:
        sys.path.remove(str(folder))
        for name in [n for n in sys.modules if ours(n)]:
            del sys.modules[name]
        sys.modules.update(saved)


def read_video(path: str | os.PathLike[str]) -> list[np.ndarray]:
    """Every frame of the video at ``path``, decoded by OpenCV (BGR), in order."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return frames
            frames.append(image)
    finally:
        capture.release()

