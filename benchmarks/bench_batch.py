"""Throughput of ``oralstream batch`` (issue 16): a Dask LocalCluster against sequential runs of the same inputs.

The inputs are the bundled recordings' MJPG clips played forward and back (ping-pong)
to ``--frames`` frames, each from ``--clips`` different start frames, written once to
``$TMPDIR/oralstream-bench-batch``.  Each round runs, one after the other and in an order
that alternates from round to round:

* **sequential**: ``python -m stream --source CLIP --mcap OUT --pace asap --headless
  --quiet`` once per clip, one after the other (what a user would script without the
  batch);
* **batch --workers 1** and **batch --workers 2**: ``python -m stream batch CLIPS --out DIR
  --workers N --quiet`` into an empty folder (cluster start-up and the per-recording
  manifests included).

Reported: the median wall time of each over the rounds (and its spread), throughput in
frames per wall second, the speed-up of each batch over the sequential runs, and the
parallel efficiency ``speed-up / workers`` (2 workers against sequential, and against
``--workers 1``, which separates what Dask costs from what the second core gives); and the
CPU time of the whole process tree per frame (``RUSAGE_CHILDREN``: start-up, the cluster and
its workers included), which a machine loaded by other work inflates less than wall time.

Run::

    python benchmarks/bench_batch.py                   # 6 clips x 160 frames, 3 rounds, ~4 min
    python benchmarks/bench_batch.py --clips 4 --frames 80 --rounds 5

The 2-core machine is shared: compare the ratios within one run, and look at the load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.common import read_video  # noqa: E402

CACHE = Path(tempfile.gettempdir()) / "oralstream-bench-batch"
VARIANTS = ("sequential", "batch --workers 1", "batch --workers 2")


def make_clips(count: int, frames: int) -> list[Path]:
    """``count`` MJPG clips of ``frames`` frames each from the bundled recordings (cached)."""
    folder = CACHE / f"{count}x{frames}"
    clips = [folder / f"clip{i:02d}.avi" for i in range(count)]
    if all(c.is_file() for c in clips):
        return clips
    folder.mkdir(parents=True, exist_ok=True)
    sources = sorted((REPO / "recordings").glob("*.avi"))
    for i, clip in enumerate(clips):
        base = read_video(sources[i % len(sources)])
        cycle = base + base[-2:0:-1]  # forward and back, without repeating the ends
        start = (i // len(sources)) * 7
        first = base[0]
        writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (first.shape[1], first.shape[0]))
        for k in range(frames):
            writer.write(cycle[(start + k) % len(cycle)])
        writer.release()
    return clips


def _run(command: list[str]) -> None:
    completed = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    if completed.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({completed.returncode}):\n{completed.stderr[-2000:]}")


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_variant(variant: str, clips: Sequence[Path], work: Path) -> tuple[float, float]:
    """Wall and CPU seconds (the process tree's) of one variant over all clips, into a fresh folder."""
    out = work / variant.replace(" ", "_").replace("-", "")
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    started, cpu_started = time.perf_counter(), _children_cpu_s()
    if variant == "sequential":
        for clip in clips:
            _run([sys.executable, "-m", "stream", "--source", str(clip), "--mcap", str(out / f"{clip.stem}.mcap"),
                  "--pace", "asap", "--headless", "--quiet"])
    else:
        workers = variant.rsplit(" ", 1)[1]
        _run([sys.executable, "-m", "stream", "batch", *map(str, clips), "--out", str(out), "--workers", workers,
              "--quiet"])
    return time.perf_counter() - started, _children_cpu_s() - cpu_started


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=6, help="number of input clips")
    parser.add_argument("--frames", type=int, default=160, help="frames per clip (320x240)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of the three variants")
    parser.add_argument("--json", type=Path, default=None, help="where to save the figures "
                                                                "(default benchmarks/results/batch-<time>.json)")
    args = parser.parse_args(argv)
    clips = make_clips(args.clips, args.frames)
    total_frames = args.clips * args.frames
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    cpu: dict[str, list[float]] = {v: [] for v in VARIANTS}
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="oralstream-bench-batch-") as work:
        for round_index in range(args.rounds):
            order = VARIANTS if round_index % 2 == 0 else VARIANTS[::-1]
            for variant in order:
                seconds, cpu_seconds = run_variant(variant, clips, Path(work))
                times[variant].append(seconds)
                cpu[variant].append(cpu_seconds)
                print(f"round {round_index + 1}: {variant:<18} {seconds:7.2f} s  {total_frames / seconds:6.1f} fps  "
                      f"CPU {cpu_seconds:6.1f} s", flush=True)
    median = {v: statistics.median(t) for v, t in times.items()}
    print(f"\n{args.clips} clips x {args.frames} frames (320x240), {args.rounds} rounds, load "
          f"{load_start[0]:.1f} -> {os.getloadavg()[0]:.1f}, {os.cpu_count()} cpus")
    print(f"{'variant':<18} {'median s':>9} {'min-max s':>15} {'fps':>7} {'speed-up':>9} {'CPU ms/frame':>13}")
    for variant in VARIANTS:
        t = times[variant]
        print(f"{variant:<18} {median[variant]:9.2f} {min(t):7.2f}-{max(t):<7.2f} "
              f"{total_frames / median[variant]:7.1f} {median['sequential'] / median[variant]:8.2f}x "
              f"{1000 * statistics.median(cpu[variant]) / total_frames:13.1f}")
    speedup = median["sequential"] / median["batch --workers 2"]
    over_one = median["batch --workers 1"] / median["batch --workers 2"]
    print(f"parallel efficiency, 2 workers vs sequential: {speedup / 2:.2f} (speed-up {speedup:.2f}x); "
          f"vs batch --workers 1: {over_one / 2:.2f} (speed-up {over_one:.2f}x)")
    results = {"time": datetime.now().isoformat(timespec="seconds"), "clips": args.clips, "frames": args.frames,
               "rounds": args.rounds, "seconds": times, "cpu_seconds": cpu, "median_s": median,
               "load_avg": [load_start, os.getloadavg()],
               "efficiency_vs_sequential": speedup / 2, "efficiency_vs_one_worker": over_one / 2}
    path = args.json or REPO / "benchmarks" / "results" / f"batch-{datetime.now():%Y%m%d-%H%M%S}.json"
    path.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"saved {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
