"""Realtime playback at one clip rate, this tree against a baseline (or experiment variants), alternated:
where each frame's capture-to-command latency goes.

Each run is ``python -m stream --source CLIP --pace realtime --headless --mcap X --rrd Y`` (both sinks) on
bench_perf's distinct-render clip at ``--fps``, through ``realtime_probe.py``; per run it prints p50 / p99 /
max latency (the loop's own: release of the frame to the end of the last stage, as ``--stats-json`` and
bench_perf report it), drops, and the SFS + navigation stages' wall time split into CPU, run-queue wait
(another thread or process had the CPU) and sleep (waiting for the interpreter lock), on average and over the
slowest 5 % of frames; then the medians of the runs per tree.

::

    nice -n 5 .venv/bin/python benchmarks/bench_realtime.py --fps 81 --rounds 4 --baseline main
    nice -n 5 .venv/bin/python benchmarks/bench_realtime.py --fps 81 --rounds 3 --variants base,nowork,swi0.5
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_perf import RATIO_SIZE, distinct_clip, unpack_revision
from benchmarks.common import REPO_ROOT

PROBE = Path(__file__).with_name("realtime_probe.py")


def run_once(clip: Path, root: Path, variant: str) -> dict[str, Any]:
    """One realtime run of the tree at ``root``; its probe's record and stats."""
    with tempfile.TemporaryDirectory(prefix="bench-realtime-") as folder:
        out = Path(folder)
        command = [sys.executable, str(PROBE), str(out / "probe.json"), "--source", str(clip), "--pace", "realtime",
                   "--headless", "--mcap", str(out / "run.mcap"), "--rrd", str(out / "run.rrd"),
                   "--stats-json", str(out / "stats.json"), "--quiet"]
        env = dict(os.environ, PYTHONPATH=str(root), BENCH_REALTIME_VARIANT=variant)
        subprocess.run(command, check=True, env=env, cwd=root, stdout=subprocess.DEVNULL)
        return {"stats": json.loads((out / "stats.json").read_text()),
                "probe": json.loads((out / "probe.json").read_text())}


def summarize(run: dict[str, Any], period_ms: float) -> dict[str, float]:
    """The figures of one run (ms unless counted)."""
    probe, stats = run["probe"], run["stats"]
    latency = np.array([frame[2] for frame in probe["frames"]]) / 1e6
    stages: dict[int, np.ndarray] = {}
    for _name, index, _capture, queued, cpu, wall in probe["stages"]:
        stages.setdefault(index, np.zeros(3))
        stages[index] += np.array([wall, cpu, queued]) / 1e6
    # The stages of each processed frame, in order (the probe's frames are the processed ones, in order).
    split = np.array([stages[index] for index in sorted(stages)])[: len(latency)]
    wall, cpu, queued = split.T
    sleep = wall - cpu - queued
    slow = latency >= np.percentile(latency, 95)
    writes = Counter()
    longest = Counter()
    for name, _index, duration, _end in probe["sink_writes"]:
        if duration > 2e6:
            writes[name] += 1
        longest[name] = max(longest[name], duration)
    return {"p50": float(np.percentile(latency, 50)), "p99": float(np.percentile(latency, 99)),
            "max": float(latency.max()), "p99/period": float(np.percentile(latency, 99) / period_ms),
            "frames": stats["frames"], "dropped": stats["dropped"],
            "stages": float(wall.mean()), "cpu": float(cpu.mean()), "runq": float(queued.mean()),
            "sleep": float(sleep.mean()), "slow: stages": float(wall[slow].mean()),
            "slow: runq": float(queued[slow].mean()), "slow: sleep": float(sleep[slow].mean()),
            "slow: before stages": float((latency - wall)[slow].mean()),
            "sink writes > 2 ms": float(sum(writes.values())),
            "longest mcap write": longest["mcap"] / 1e6, "longest rerun write": longest["rerun"] / 1e6,
            **_others(probe), "late releases > 5 ms": float(sum(late > 5e6 for late in probe["late"])),
            "gc ms": sum(entry[1] for entry in probe["gc"]) / 1e6,
            "longest gc": max((entry[1] for entry in probe["gc"]), default=0) / 1e6}


def _others(probe: dict[str, Any]) -> dict[str, float]:
    """Mean CPU ms a frame of the reader, the writers and the Rerun child from the start of SFS to the end of
    navigation (``realtime_probe``'s ``others``)."""
    frames = probe["others"]
    groups = {"during stages: reader": ("oralstream-reader",), "writers": ("oralstream-mcap", "oralstream-rerun"),
              "child": ("children",)}
    return {label: float(np.mean([sum(cpu.get(name, 0) for name in names) for _, cpu in frames]) / 1e6)
            if frames else 0.0 for label, names in groups.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fps", type=float, required=True, help="the clip's frame rate")
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the clip")
    parser.add_argument("--rounds", type=int, default=3, help="alternated rounds")
    parser.add_argument("--baseline", help="a git revision run beside this tree (variant base)")
    parser.add_argument("--variants", default="base", help="comma-separated variants of this tree "
                        "(realtime_probe.py: base, nowork, swiX, gcfreeze, idle, childidle, sliceX; "
                        "joined with +)")
    args = parser.parse_args()
    clip = distinct_clip(RATIO_SIZE, max(round(args.seconds * args.fps), 10), fps=args.fps)
    period_ms = 1e3 / args.fps
    with tempfile.TemporaryDirectory(prefix="bench-realtime-baseline-") as folder:
        trees = [(f"this tree {variant}", REPO_ROOT, variant) for variant in args.variants.split(",")]
        if args.baseline:
            trees.append((f"baseline {args.baseline}", unpack_revision(args.baseline, Path(folder)), "base"))
        figures: dict[str, list[dict[str, float]]] = {label: [] for label, _, _ in trees}
        print(f"bench_realtime: {args.fps:g} fps (period {period_ms:.1f} ms), {args.rounds} alternated rounds, "
              f"load {os.getloadavg()}")
        for round_ in range(args.rounds):
            for label, root, variant in (trees if round_ % 2 == 0 else trees[::-1]):
                row = summarize(run_once(clip, root, variant), period_ms)
                figures[label].append(row)
                print(f"round {round_} {label:24s} " + "  ".join(f"{key} {value:.2f}" for key, value in row.items()),
                      flush=True)
    print(f"medians of {args.rounds} runs each (load at the end {os.getloadavg()}):")
    for label, rows in figures.items():
        print(f"  {label:24s} " + "  ".join(f"{key} {np.median([row[key] for row in rows]):.2f}" for key in rows[0]))


if __name__ == "__main__":
    main()
