"""The Rerun sink's CPU per frame and chunks per frame, this tree against a git revision, side by side.

Each measurement is one process that builds synthetic frames (``tests.stream.test_mcap_sink.make_frames``:
depth, views, a command every other frame), opens a :class:`stream.sinks.rerun_sink.RerunSink` to an
.rrd, writes the frames and closes it.  Its CPU is the process's own (the writer thread: camera
JPEG, payload, pipe) plus the logging child's (reaped at ``close``, so ``os.times()`` counts it).
Each variant runs with ``--frames`` and with ``--short`` frames; the difference over the frame
difference is the per-frame cost net of start-up (importing rerun, the first chunk, the flush).
The long run's CPU over its frames, start-up included, is printed too: what a run of that
many frames pays (the pipeline's ratio clip has 300).
The baseline is the revision's ``stream``/``sfs``/``nav``/``tests`` unpacked from git into a
temporary folder.  Variants alternate, ``--rounds`` times; medians and ranges are printed.  The
chunk count is read back from each .rrd of the long runs, and each gets ``rerun rrd verify``
(footers checked).

    nice -n 10 .venv/bin/python benchmarks/bench_rerun.py --baseline ed344fc
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).parent / "rerun"

WORKER = """
import json, os, sys, time
root, frames, height, width, rrd = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
shared = sys.argv[6] == "shared"
sys.path.insert(0, root)
from stream.config import AppConfig
from stream.sinks import RerunTargets
from stream.sinks.jpeg import JpegCache
from stream.sinks.rerun_sink import RerunSink
from tests.stream.test_mcap_sink import make_frames
batch = make_frames(frames, height=height, width=width)
jpeg = JpegCache(quality=AppConfig().sinks.jpeg_quality, capacity=len(batch))
if shared:
    # As in a run with both sinks: the MCAP sink's thread has encoded the camera JPEG already.
    for frame in batch:
        jpeg.jpeg(frame)
before, wall = os.times(), time.monotonic()
sink = RerunSink(RerunTargets(rrd=rrd), config=AppConfig(), log=lambda line: None, jpeg=jpeg)
for frame in batch:
    sink.write(frame)
sink.close()
after = os.times()
cpu = (after.user + after.system - before.user - before.system
       + after.children_user + after.children_system - before.children_user - before.children_system)
print(json.dumps({"cpu_s": cpu, "wall_s": time.monotonic() - wall, "written": sink.stats().written}))
"""


def measure(root: Path, frames: int, size: tuple[int, int], rrd: Path, *, shared: bool) -> dict:
    """One worker process on the tree at ``root``; its figures (``shared``: the camera JPEG is encoded already)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    done = subprocess.run([sys.executable, "-c", WORKER, str(root), str(frames), str(size[1]), str(size[0]),
                           str(rrd), "shared" if shared else "own"], cwd=root, env=env, capture_output=True,
                          text=True, timeout=600, check=False)
    if done.returncode != 0:
        raise SystemExit(f"bench_rerun: the worker on {root} failed:\n{done.stderr}")
    figures = json.loads(done.stdout.splitlines()[-1])
    if figures["written"] != frames:
        raise SystemExit(f"bench_rerun: {root} wrote {figures['written']} of {frames} frames")
    return figures


def chunks_in(rrd: Path) -> int:
    """Chunks in ``rrd`` (static and temporal, every entity)."""
    from rerun.chunk import RrdReader

    return sum(1 for _ in RrdReader(rrd).stream())


def verify(rrd: Path) -> str:
    """``rerun rrd verify`` with its default checks (footers included): ``"ok"`` or its first error line."""
    done = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120,
                          check=False)
    if done.returncode == 0:
        return "ok"
    return "FAIL: " + next((line for line in done.stderr.splitlines() if line.strip()), f"exit {done.returncode}")


def _print_cpu(cpu: dict, modes, variants) -> None:
    """One line per mode and variant (median and range, ms a frame), then this tree / baseline."""
    for mode in modes:
        medians = []
        for name in variants:
            values = cpu[name, mode]
            medians.append(float(np.median(values)))
            print(f"  {mode:<25} {name:<18} CPU {medians[-1]:6.2f} ms/frame "
                  f"(range {min(values):.2f}-{max(values):.2f})")
        print(f"  {mode:<25} ratio this tree / baseline: {medians[1] / medians[0]:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="ed344fc", help="git revision to compare with (default ed344fc)")
    parser.add_argument("--frames", type=int, default=300, help="frames of the long run (default 300)")
    parser.add_argument("--short", type=int, default=60, help="frames of the short run (default 60)")
    parser.add_argument("--size", default="640x480", help="frame size WxH (default 640x480)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))
    folder = Path(tempfile.mkdtemp(prefix="oralstream-bench-rerun-"))
    try:
        base = folder / "baseline"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline, "stream", "sfs", "nav", "tests"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        variants = {f"baseline {args.baseline}": base, "this tree": REPO}
        modes = {"own JPEG": False, "JPEG shared (both sinks)": True}
        per_frame: dict[tuple[str, str], list[float]] = {(v, m): [] for v in variants for m in modes}
        whole: dict[tuple[str, str], list[float]] = {(v, m): [] for v in variants for m in modes}
        chunks: dict[str, list[float]] = {name: [] for name in variants}
        checks: dict[str, str] = {}
        for _round in range(args.rounds):
            for mode, shared in modes.items():
                for name, root in variants.items():
                    long_rrd, short_rrd = folder / "long.rrd", folder / "short.rrd"
                    long = measure(root, args.frames, size, long_rrd, shared=shared)
                    short = measure(root, args.short, size, short_rrd, shared=shared)
                    per_frame[name, mode].append((long["cpu_s"] - short["cpu_s"]) / (args.frames - args.short) * 1e3)
                    whole[name, mode].append(long["cpu_s"] / args.frames * 1e3)
                    if not shared:
                        chunks[name].append(chunks_in(long_rrd) / args.frames)
                        checks[name] = verify(long_rrd)
                    long_rrd.unlink()
        print(f"bench_rerun: {size[0]}x{size[1]}, {args.frames} - {args.short} frames, {args.rounds} rounds "
              f"alternated; CPU = sink process + logging child, per frame, net of start-up")
        for name in variants:
            print(f"  {name}: chunks {np.median(chunks[name]):.3f} per frame; rrd verify: {checks[name]}")
        _print_cpu(per_frame, modes, variants)
        print(f"  start-up included ({args.frames}-frame run's CPU / {args.frames}):")
        _print_cpu(whole, modes, variants)
        return 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
