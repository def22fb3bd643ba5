"""Run statistics: exact percentiles on short runs, bounded memory and unbiased percentiles on long ones."""

from __future__ import annotations

import numpy as np
import pytest

from stream.errors import ConfigError
from stream.sinks.writer import WriterStats
from stream.stats import RESERVOIR_SIZE, Reservoir, RunStats


def test_short_run_percentiles_are_exact() -> None:
    rng = np.random.default_rng(0)
    latency_ms = rng.uniform(5.0, 50.0, 300)
    sfs_ms = rng.uniform(1.0, 4.0, 300)
    stats = RunStats()
    for k, (latency, sfs) in enumerate(zip(latency_ms, sfs_ms, strict=True)):
        stats.add_frame(start_ns=k * 10_000_000, end_ns=k * 10_000_000 + 5_000_000,
                        latency_ns=round(latency * 1e6), timings_ns={"sfs": round(sfs * 1e6)})
    report = stats.to_json_dict()
    # Inputs were rounded to whole ns; 1e-6 ms is that rounding.
    expected = np.percentile(np.round(latency_ms * 1e6) / 1e6, [50, 95, 99])
    got = [report["latency_ms"][key] for key in ("p50", "p95", "p99")]
    assert np.allclose(got, expected, rtol=0, atol=1e-9)
    assert report["latency_ms"]["max"] == pytest.approx(latency_ms.max(), abs=1e-6)
    assert report["stages_ms"]["sfs"]["p50"] == pytest.approx(np.median(np.round(sfs_ms * 1e6) / 1e6), abs=1e-9)
    # 300 frames from the first start (0) to the last end (2.995 s).
    assert report["frames"] == 300 and report["fps"] == pytest.approx(300 / 2.995)


def test_long_run_keeps_a_fixed_sample_with_unbiased_percentiles() -> None:
    values = np.random.default_rng(1).uniform(0.0, 1.0, 20 * RESERVOIR_SIZE)
    reservoir = Reservoir()
    for value in values:
        reservoir.add(value)
    assert len(reservoir) == RESERVOIR_SIZE and reservoir.seen == values.size
    p50, p95 = reservoir.percentiles((50.0, 95.0))
    # A uniform sample of 4096 values: the standard error of a percentile is below 0.01; allow 3 of them.
    assert abs(p50 - 0.5) < 0.03 and abs(p95 - 0.95) < 0.03
    assert reservoir.max == values.max()  # the maximum is tracked exactly


def test_empty_run_reports_none_not_nan() -> None:
    report = RunStats().to_json_dict()
    assert report["frames"] == 0 and report["fps"] == 0.0
    assert report["latency_ms"] == {"p50": None, "p95": None, "p99": None, "max": None}
    assert report["stages_ms"] == {} and report["sinks"] == {}


def test_reservoir_size_must_be_positive() -> None:
    with pytest.raises(ConfigError, match="got 0"):
        Reservoir(0)


def test_sinks_report_their_counts_against_the_frames_they_were_given() -> None:
    stats = RunStats()
    for k in range(12):
        stats.add_frame(start_ns=k, end_ns=k + 1, latency_ns=1, timings_ns={})
    stats.add_sink("mcap", WriterStats(written=12))
    stats.add_sink("rerun", WriterStats(written=5, dropped_overflow=3, errors=4, failure="viewer lost"))
    assert stats.to_json_dict()["sinks"] == {
        "mcap": {"given": 12, "written": 12, "dropped": 0, "errors": 0, "failure": None},
        "rerun": {"given": 12, "written": 5, "dropped": 3, "errors": 4, "failure": "viewer lost"},
    }


def test_a_sink_name_recorded_twice_is_rejected() -> None:
    stats = RunStats()
    stats.add_sink("mcap", WriterStats())
    with pytest.raises(ConfigError, match="'mcap' is recorded twice"):
        stats.add_sink("mcap", WriterStats())


def test_percentiles_are_numpys_without_importing_numpy_ma() -> None:
    # np.percentile imports numpy.ma on its first call (~45 ms of CPU at the end of every run); the report's
    # values must be np.percentile's all the same, with ties, one value, and the edges of the range.
    script = """
import sys
import numpy as np
from stream.stats import Reservoir
rng = np.random.default_rng(2)
samples = [rng.uniform(0.0, 80.0, 300), rng.uniform(0.0, 80.0, 1), np.round(rng.uniform(0.0, 3.0, 500)),
           rng.exponential(5.0, 4096)]
qs = (0.0, 1.0, 50.0, 95.0, 99.0, 100.0)
reported = []
for values in samples:
    reservoir = Reservoir()
    for value in values:
        reservoir.add(float(value))
    reported.append(reservoir.percentiles(qs))
assert "numpy.ma" not in sys.modules
for values, got in zip(samples, reported):
    assert got == [float(v) for v in np.percentile(values, qs)], values.size
"""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
