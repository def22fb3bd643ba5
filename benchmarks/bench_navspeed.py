"""Navigator.update per frame: this tree against a git revision's ``nav``, side by side in one process.

The revision's ``nav`` package is unpacked into a temporary folder and imported under its own
name before this tree's (its modules keep their own references), so both navigators read the
same :class:`sfs.depth.DepthResult` frames, alternated frame by frame, on the same machine load.
Each call gets a fresh result object built from the estimator's working-size arrays, so a
navigator that reads the input-size attributes pays their lazy resize, as it does in a stream.
The frames are spread over the rendered tuning family's first clip (benchmarks/bench_nav.py),
resized to the input size.  Medians over frames and rounds, ms per frame.  OpenCV runs on one
thread, as ``stream.pipeline`` sets it while a pipeline is open (``--threads 0``: OpenCV's default,
which on a loaded 2-core machine costs the small calls of navigation their thread hand-overs).
``--isolate`` runs each navigator in a forked process of its own, still alternated frame by frame:
in one process the two share a heap, and one's frees decide where the other's next allocations
fault in fresh pages (a pipeline runs one navigator).

    nice -n 10 .venv/bin/python benchmarks/bench_navspeed.py --baseline 3d4d257 --cache /tmp/nav3cache
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import import_revision  # noqa: E402


def import_revision_nav(revision: str, folder: Path) -> tuple:
    """The revision's ``nav.navigator.Navigator`` and ``nav.config.NavConfig``, imported apart from this tree's."""
    return import_revision(revision, "nav", folder, [("nav.navigator", "Navigator"), ("nav.config", "NavConfig")])


def _serve(connection, navigator_class, config_class, camera, results, fresh) -> None:
    """A forked worker: a fresh navigator per round, one timed update per request (frame index), until None."""
    navigator = None
    while (k := connection.recv()) is not None:
        if k == 0:
            navigator = navigator_class(config_class(), camera=camera)
        depth = fresh(results[k])
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        navigator.update(depth, frame=k, timestamp_ns=k * 33_333_333)
        connection.send(((time.perf_counter_ns() - start) / 1e6, (time.thread_time_ns() - start_cpu) / 1e6))


def _run_isolated(rounds: int, results: list, fresh, classes: dict, camera, times: dict, cpu: dict) -> None:
    """``--isolate``: each navigator in a forked process of its own, the frames alternated between them."""
    import multiprocessing

    context = multiprocessing.get_context("fork")
    workers = {}
    for name, (navigator_class, config_class) in classes.items():
        parent, child = context.Pipe()
        process = context.Process(target=_serve, args=(child, navigator_class, config_class, camera, results, fresh))
        process.start()
        workers[name] = (parent, process)
    try:
        for _ in range(rounds):
            for k in range(len(results)):
                for name, (connection, _) in workers.items():
                    connection.send(k)
                    wall, thread_cpu = connection.recv()
                    times[name].append(wall)
                    cpu[name].append(thread_cpu)
    finally:
        for connection, process in workers.values():
            connection.send(None)
            process.join()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="3d4d257", help="git revision whose nav to compare with")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT of the input frames")
    parser.add_argument("--frames", type=int, default=30, help="frames of the clip")
    parser.add_argument("--rounds", type=int, default=5, help="passes over the frames")
    parser.add_argument("--cache", type=Path, default=None, help="bench_nav's render cache")
    parser.add_argument("--threads", type=int, default=1,
                        help="cv2.setNumThreads while navigating (1: the pipeline's; 0: OpenCV's default)")
    parser.add_argument("--isolate", action="store_true",
                        help="each navigator in its own forked process (still alternated frame by frame), so that "
                             "one's allocations do not shape the other's heap")
    args = parser.parse_args(argv)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        OldNavigator, OldConfig = import_revision_nav(args.baseline, Path(tmp))
        from benchmarks.bench_nav import RANGES, family_clip, sample_family
        from nav.config import NavConfig
        from nav.navigator import Navigator
        from sfs.config import CameraConfig, SFSConfig
        from sfs.depth import DepthEstimator, DepthResult

        family = sample_family(RANGES[0], RANGES[0].seeds[0])
        # Every few frames of the benchmark's 150-frame clip (cached renders), its gated stretches included.
        frames = family_clip(family, 150, 320, 240, args.cache)[::max(1, 150 // args.frames)][:args.frames]
        camera = CameraConfig(hfov_deg=family.hfov_deg)
        estimator = DepthEstimator(SFSConfig(camera=camera))
        images = [cv2.resize(f.image, (width, height), interpolation=cv2.INTER_LINEAR) for f in frames]
        results = [estimator(image) for image in images]

        def fresh(r: DepthResult) -> DepthResult:
            return DepthResult.at_working_size(
                work_depth=r.work_depth, work_brightness=r.work_brightness, work_field_mask=r.work_field_mask,
                work_highlight_mask=r.work_highlight_mask, work_side_view=r.work_side_view, n_levels=r.n_levels,
                model=r.model, input_shape=r.input_shape, intrinsics=r.intrinsics,
                work_intrinsics=r.work_intrinsics, work_clipped_mask=r.work_clipped_mask)

        times: dict[str, list[float]] = {"old": [], "new": []}
        # The calling thread's CPU time too: with OpenCV on one thread all of navigation runs on it, and
        # it does not count the waits for a core that the wall time does on a shared machine.
        cpu: dict[str, list[float]] = {"old": [], "new": []}
        default_threads = cv2.getNumThreads()
        if args.threads > 0:
            cv2.setNumThreads(args.threads)
        if args.isolate:
            classes = {"old": (OldNavigator, OldConfig), "new": (Navigator, NavConfig)}
            _run_isolated(args.rounds, results, fresh, classes, camera, times, cpu)
        for _ in range(args.rounds if not args.isolate else 0):
            navigators = {"old": OldNavigator(OldConfig(), camera=camera), "new": Navigator(NavConfig(), camera=camera)}
            for k, r in enumerate(results):
                for name, navigator in navigators.items():
                    depth = fresh(r)
                    start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
                    navigator.update(depth, frame=k, timestamp_ns=k * 33_333_333)
                    times[name].append((time.perf_counter_ns() - start) / 1e6)
                    cpu[name].append((time.thread_time_ns() - start_cpu) / 1e6)
        threads = cv2.getNumThreads()
        cv2.setNumThreads(default_threads)
    old, new = (float(np.median(times[n])) for n in ("old", "new"))
    old_cpu, new_cpu = (float(np.median(cpu[n])) for n in ("old", "new"))
    print(f"Navigator.update, {width}x{height} input (SFS working size {results[0].work_shape[1]}x"
          f"{results[0].work_shape[0]}), {args.frames} frames x {args.rounds} rounds, alternated, OpenCV threads "
          f"{threads}{', each in its own process' if args.isolate else ''}, median ms/frame:")
    print(f"  {args.baseline:>12s} (old) {old:7.2f}   p90 {np.percentile(times['old'], 90):7.2f}   "
          f"thread CPU {old_cpu:7.2f}")
    print(f"  {'this tree':>12s} (new) {new:7.2f}   p90 {np.percentile(times['new'], 90):7.2f}   "
          f"thread CPU {new_cpu:7.2f}   old/new {old / new:.2f}x, CPU {old_cpu / new_cpu:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
