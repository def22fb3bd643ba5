"""The SFS stage per frame: this tree against a git revision's ``sfs``, side by side in one process.

The revision's ``sfs`` package is unpacked into a temporary folder and imported under its own
name before this tree's (its modules keep their own references, as in bench_navspeed.py), and
the two :class:`sfs.depth.DepthEstimator` (default configuration, one each, kept across frames
as a stream keeps it) estimate the same frames, alternated frame by frame (which goes first
alternates too), on the same machine load, OpenCV at one thread as in the pipeline.  Timed is
the CPU time of this thread around each call (``time.thread_time_ns``), medians over frames
and rounds, microseconds.  Every working-size array the result carries (depth, brightness, the
masks, the clipped mask, the side view's six profiles) is also compared bit for bit, and
mismatches are counted.

Frames: bench_perf's 30 distinct 640x480 renders (through a JPEG at quality 90, as the ratio
clip holds them) and every frame of the three recordings (recordings/*.avi).

    nice -n 5 .venv/bin/python benchmarks/bench_sfsspeed.py --baseline 2a636b9 --rounds 5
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

from benchmarks.common import import_revision, read_video  # noqa: E402

_SIDE = ("profile_y", "lower_y", "upper_y", "profile_x", "lower_x", "upper_x")
_ARRAYS = ("work_depth", "work_brightness", "work_field_mask", "work_highlight_mask", "work_valid_mask",
           "work_clipped_mask")


def import_revision_sfs(revision: str, folder: Path) -> tuple:
    """The revision's ``sfs.depth.DepthEstimator`` and ``sfs.config.SFSConfig``, imported apart from this tree's."""
    return import_revision(revision, "sfs", folder, [("sfs.depth", "DepthEstimator"), ("sfs.config", "SFSConfig")])


def bench_frames(limit: int | None) -> list[np.ndarray]:
    """The 30 distinct ratio-clip renders through JPEG q90, then the recordings' frames."""
    from benchmarks.bench_perf import CACHE, DISTINCT, HIGHLIGHTS, distinct_clip

    distinct_clip((640, 480), 1)  # renders and caches the images
    with np.load(CACHE / f"distinct_640x480_h{HIGHLIGHTS}_{DISTINCT}.npz") as cached:
        renders = list(cached["images"])
    frames = [cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_COLOR)
              for image in renders]
    for clip in sorted((ROOT / "recordings").glob("*.avi")):
        frames += read_video(clip)
    return frames[:limit] if limit else frames


def same(old: object, new: object) -> bool:
    """Whether two results carry the same working-size arrays, bit for bit (NaN equal to NaN)."""
    for name in _ARRAYS:
        a, b = getattr(old, name), getattr(new, name)
        if (a is None) != (b is None) or (a is not None and (a.dtype != b.dtype or a.shape != b.shape
                                                              or a.tobytes() != b.tobytes())):
            return False
    return all(getattr(old.work_side_view, name).tobytes() == getattr(new.work_side_view, name).tobytes()
               for name in _SIDE)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="2a636b9", help="git revision whose sfs to compare with")
    parser.add_argument("--rounds", type=int, default=3, help="passes over the frames")
    parser.add_argument("--frames", type=int, default=None, help="use only the first N frames")
    args = parser.parse_args(argv)
    if "OPENCV_FOR_THREADS_NUM" not in __import__("os").environ:
        cv2.setNumThreads(1)  # as the pipeline runs it
    with tempfile.TemporaryDirectory(prefix="bench-sfsspeed-") as tmp:
        OldEstimator, OldConfig = import_revision_sfs(args.baseline, Path(tmp))
        from sfs.config import SFSConfig
        from sfs.depth import DepthEstimator

        frames = bench_frames(args.frames)
        estimators = {"old": OldEstimator(OldConfig()), "new": DepthEstimator(SFSConfig())}
        times: dict[str, list[float]] = {"old": [], "new": []}
        by_size: dict[tuple[str, tuple[int, ...]], list[float]] = {}
        mismatches = 0
        for round_ in range(args.rounds):
            for index, image in enumerate(frames):
                order = ("old", "new") if (index + round_) % 2 == 0 else ("new", "old")
                results = {}
                for name in order:
                    began = time.thread_time_ns()
                    results[name] = estimators[name](image)
                    times[name].append((time.thread_time_ns() - began) / 1e3)
                    by_size.setdefault((name, image.shape[:2]), []).append(times[name][-1])
                mismatches += not same(results["old"], results["new"])
    old, new = (float(np.median(times[name])) for name in ("old", "new"))
    print(f"SFS stage (DepthEstimator, default config), {len(frames)} frames x {args.rounds} rounds, "
          f"CPU us per frame (median, IQR):")
    for name, label in (("old", f"{args.baseline} (old)"), ("new", "this tree (new)")):
        q1, q3 = np.percentile(times[name], (25, 75))
        print(f"  {label:>22s} {np.median(times[name]):8.1f}   IQR {q3 - q1:6.1f}")
    for shape in sorted({shape for _, shape in by_size}):
        o, n = (float(np.median(by_size[(name, shape)])) for name in ("old", "new"))
        print(f"  {shape[1]}x{shape[0]} frames ({len(by_size[('new', shape)]) // args.rounds}): old {o:8.1f}, "
              f"new {n:8.1f}, old / new {o / n:.2f}x")
    print(f"  all frames: old / new {old / new:.2f}x; results not bit for bit equal: {mismatches} of "
          f"{len(frames) * args.rounds}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
