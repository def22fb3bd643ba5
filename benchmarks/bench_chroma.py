"""Per-frame cost of the chroma map (``DepthResult.work_chroma``) and of the grey gate, side by side.

One 640x480 rendered elbow frame; in one process, alternating call by call: ``DepthEstimator``
with the chroma map and with it stubbed out (``chroma_map`` returning None, the estimator before
it), ``chroma_map`` alone, and ``Navigator.update`` with the gate off (``grey_penalty`` 0, the
default) and on (bench_nav's split-A setting).  Medians over rounds, ms per frame.

    nice -n 5 .venv/bin/python benchmarks/bench_chroma.py [--rounds 60]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sfs.depth
from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.preprocess import chroma_map
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


def _ms(call) -> float:
    start = time.perf_counter()
    call()
    return 1e3 * (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=60)
    args = parser.parse_args(argv)
    image = render_elbow(ElbowScene(), EndoscopeCamera(width=640, height=480), TipPose(s_mm=20.0, yaw_deg=15.0),
                         seed=1).image
    estimator = DepthEstimator(SFSConfig())
    work_size = SFSConfig().working_size(*image.shape[:2])
    result = estimator(image)
    configs = {"gate off": NavConfig(), "gate on": NavConfig(grey_penalty=0.5, grey_chroma=1.0, grey_lit_level=0.04)}
    times: dict[str, list[float]] = {k: [] for k in ("estimator with chroma", "estimator without chroma",
                                                     "chroma_map alone", *(f"navigator {c}" for c in configs))}
    real_chroma_map = sfs.depth.chroma_map
    for _ in range(args.rounds):
        times["estimator with chroma"].append(_ms(lambda: estimator(image)))
        sfs.depth.chroma_map = lambda *a: None
        try:
            times["estimator without chroma"].append(_ms(lambda: estimator(image)))
        finally:
            sfs.depth.chroma_map = real_chroma_map
        times["chroma_map alone"].append(_ms(lambda: chroma_map(image, work_size)))
        for name, config in configs.items():
            times[f"navigator {name}"].append(_ms(lambda c=config: Navigator(c).update(result, frame=0,
                                                                                       timestamp_ns=0)))
    print(f"640x480 frame, working size {work_size[0]}x{work_size[1]}, {args.rounds} alternating rounds, median ms:")
    for name, values in times.items():
        print(f"  {name:28s} {np.median(values):7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
