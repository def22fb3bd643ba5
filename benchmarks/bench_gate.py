"""Per-frame cost of the near-black gate (``NavConfig.lit_penalty``): Navigator.update with it off and on.

One 640x480 rendered elbow frame through ``DepthEstimator`` once; in one process, alternating call by
call, ``Navigator.update`` on that result with the gate off (the default) and on (bench_nav's split-A
setting, ``lit_penalty`` 0.5, ``lit_level`` 0.04).  Medians over rounds, ms per frame.

    nice -n 5 .venv/bin/python benchmarks/bench_gate.py [--rounds 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nav.config import NavConfig
from nav.navigator import Navigator
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=200)
    args = parser.parse_args(argv)
    image = render_elbow(ElbowScene(), EndoscopeCamera(width=640, height=480), TipPose(s_mm=20.0, yaw_deg=15.0),
                         seed=1).image
    result = DepthEstimator(SFSConfig())(image)
    configs = {"gate off": NavConfig(lit_penalty=0.0), "gate on": NavConfig(lit_penalty=0.5, lit_level=0.04)}
    times: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(args.rounds):
        for name, config in configs.items():
            navigator = Navigator(config)
            start = time.perf_counter()
            navigator.update(result, frame=0, timestamp_ns=0)
            times[name].append(1e3 * (time.perf_counter() - start))
    print(f"640x480 frame, working size {result.work_shape[1]}x{result.work_shape[0]}, {args.rounds} alternating "
          "rounds, Navigator.update median ms:")
    for name, values in times.items():
        print(f"  {name:10s} {np.median(values):7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
