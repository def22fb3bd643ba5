"""Memory over a long asap playback: the short version of ``benchmarks/soak.py`` (slow; run with ``-m slow``).

Each test runs the soak script itself on 6000 frames at 160x120 and bounds how much the
resident memory of the ``oralstream`` process grows after the warm-up (the first 10 %):
the soak's rate, 1.3 KiB a frame (64 MiB over 50,000 frames), plus 8 MiB for the swing
between two samples of a flat run (+-4 MiB in the full soak), i.e. 16 MiB.  The slope the
full soak judges by is too noisy over a few thousand frames.

With the Rerun sink the warm-up is the first 25 %: its buffers (and the allocator's
arenas of its threads) fill over the first ~1500 frames, +10 MiB from frame 800 to 1500
and flat after that in a 6000-frame run; the 50,000-frame soak then stays within +2.7 MiB
(docs/reliability.md).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.reliability.helpers import REPO

FRAMES = 6000
BOUND_MIB = 64 * FRAMES / 50_000 + 8.0


def soak(sinks: str, tmp_path: Path, *, warmup: float = 0.1) -> dict:
    out = tmp_path / "soak.json"
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "soak.py"), "--frames", str(FRAMES),
                             "--sinks", sinks, "--warmup", str(warmup), "--json", str(out)], cwd=REPO,
                            capture_output=True, text=True, timeout=900)
    assert out.exists(), result.stdout + result.stderr
    figures = json.loads(out.read_text())
    assert figures["status"] == 0 and figures["frames"] == FRAMES, result.stdout
    assert len(figures["samples"]) >= 4, "too few memory samples to fit a slope"
    return figures


@pytest.mark.slow
def test_pipeline_and_mcap_memory_stays_flat(tmp_path: Path) -> None:
    figures = soak("mcap", tmp_path)
    assert figures["mcap_complete"]
    assert figures["growth_mib"] <= BOUND_MIB, figures["lines"]


@pytest.mark.slow
def test_memory_with_both_sinks_stays_flat(tmp_path: Path) -> None:
    # The .rrd's footer index is held in memory until the file closes: one chunk per entity per
    # batch of frames keeps it small, and every .rrd segment (10 min of media) releases it.
    figures = soak("both", tmp_path, warmup=0.25)
    assert figures["mcap_complete"] and figures["rrd_segments"] >= 1 and figures["rrd_unverified"] == []
    assert figures["growth_mib"] <= BOUND_MIB, figures["lines"]
