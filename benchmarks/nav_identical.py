"""Every field of every NavCommand of this tree's navigator against a git revision's, bit for bit.

The revision's ``nav`` is imported apart from this tree's (:func:`benchmarks.common.import_revision`);
both navigators read the same :class:`sfs.depth.DepthResult` frames of bench_nav's rendered clips
(tuning, tuning-occluded, reporting, fresh5 by default) at each input size, each clip from a fresh
navigator.  Floats are compared by their IEEE bits (NaN equal to NaN).  Exit status 1 on any
difference.  A check for changes that must not move a command (performance rounds), not a test:
it renders and estimates depth for every frame (a few minutes).

    nice -n 5 .venv/bin/python benchmarks/nav_identical.py --baseline main --cache /tmp/navcache
"""

from __future__ import annotations

import argparse
import dataclasses
import struct
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import import_revision  # noqa: E402


def _bits(value: object) -> object:
    if isinstance(value, float | np.floating):
        return struct.pack("<d", float(value))
    if isinstance(value, tuple | list):
        return tuple(_bits(v) for v in value)
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="main", help="git revision whose nav to compare with")
    parser.add_argument("--families", default="tuning,tuning-occluded,reporting,fresh5")
    parser.add_argument("--sizes", default="640x480,320x240,800x600", help="input sizes WIDTHxHEIGHT")
    parser.add_argument("--frames", type=int, default=150, help="frames per clip")
    parser.add_argument("--cache", type=Path, default=None, help="bench_nav's render cache")
    parser.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (the pipeline's 1)")
    args = parser.parse_args(argv)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        OldNavigator, OldConfig = import_revision(args.baseline, "nav", Path(tmp),
                                                  [("nav.navigator", "Navigator"), ("nav.config", "NavConfig")])
        from benchmarks.bench_nav import RANGES, family_clip, sample_family
        from nav.config import NavConfig
        from nav.navigator import Navigator
        from sfs.config import CameraConfig, SFSConfig
        from sfs.depth import DepthEstimator

        ranges = {r.name: r for r in RANGES}
        n_commands, n_different = 0, 0
        for name in args.families.split(","):
            family = sample_family(ranges[name], ranges[name].seeds[0])
            frames = family_clip(family, args.frames, 320, 240, args.cache)
            camera = CameraConfig(hfov_deg=family.hfov_deg)
            estimator = DepthEstimator(SFSConfig(camera=camera))
            for size in args.sizes.split(","):
                width, height = (int(v) for v in size.lower().split("x"))
                old, new = OldNavigator(OldConfig(), camera=camera), Navigator(NavConfig(), camera=camera)
                different = 0
                for k, frame in enumerate(frames):
                    depth = estimator(cv2.resize(frame.image, (width, height), interpolation=cv2.INTER_LINEAR))
                    a = old.update(depth, frame=k, timestamp_ns=k * 33_333_333)
                    b = new.update(depth, frame=k, timestamp_ns=k * 33_333_333)
                    fields = [f.name for f in dataclasses.fields(a)
                              if _bits(getattr(a, f.name)) != _bits(getattr(b, f.name))]
                    if fields:
                        different += 1
                        if different <= 3:
                            print(f"  {name} {size} frame {k}: {', '.join(fields)} differ")
                n_commands += len(frames)
                n_different += different
                print(f"{name:16s} {size:8s} {len(frames)} commands, {different} different", flush=True)
    print(f"all: {n_commands} commands, {n_different} different from {args.baseline}")
    return 1 if n_different else 0


if __name__ == "__main__":
    raise SystemExit(main())
