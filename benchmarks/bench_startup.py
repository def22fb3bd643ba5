"""Time to the first processed frame with both sinks, against a bare ``import numpy, cv2``, side by side.

Each run launches ``python -m stream --source CLIP --pace asap --headless --mcap ... --rrd ...
--max-frames 5`` and times, from the launch, the first progress line (``oralstream: 1 frames``,
printed once the first frame has been through every stage).  The same for this tree and for a
git revision (its ``stream``/``sfs``/``nav`` unpacked into a temporary folder), and for
``python -c "import numpy, cv2"``; alternated, ``--rounds`` times; medians and ranges.

    nice -n 10 .venv/bin/python benchmarks/bench_startup.py --baseline ed344fc
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CLIP = REPO / "recordings" / "oral_elbow_pass.avi"


def first_frame_s(root: Path, clip: Path, out: Path) -> float:
    """Seconds from launching the command on the tree at ``root`` to its first progress line."""
    command = [sys.executable, "-m", "stream", "--source", str(clip), "--pace", "asap", "--headless", "--max-frames",
               "5", "--mcap", str(out / "run.mcap"), "--rrd", str(out / "run.rrd")]
    began = time.monotonic()
    child = subprocess.Popen(command, cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert child.stderr is not None
    seen = None
    for line in child.stderr:
        if seen is None and line.startswith("oralstream: 1 frames"):
            seen = time.monotonic() - began
    if child.wait() != 0 or seen is None:
        raise SystemExit(f"bench_startup: the command on {root} failed (exit {child.returncode})")
    return seen


def bare_import_s() -> float:
    began = time.monotonic()
    subprocess.run([sys.executable, "-c", "import numpy, cv2"], check=True)
    return time.monotonic() - began


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="ed344fc", help="git revision to compare with (default ed344fc)")
    parser.add_argument("--clip", type=Path, default=DEFAULT_CLIP, help="source clip (default: a bundled recording)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="oralstream-bench-startup-"))
    try:
        base = folder / "baseline"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline, "stream", "sfs", "nav"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        times: dict[str, list[float]] = {"import numpy, cv2": [], f"baseline {args.baseline}": [], "this tree": []}
        for _round in range(args.rounds):
            times["import numpy, cv2"].append(bare_import_s())
            times[f"baseline {args.baseline}"].append(first_frame_s(base, args.clip, folder))
            times["this tree"].append(first_frame_s(REPO, args.clip, folder))
        bare = float(np.median(times["import numpy, cv2"]))
        print(f"bench_startup: first processed frame with --mcap and --rrd, {args.clip.name}, {args.rounds} rounds "
              f"alternated")
        for name, values in times.items():
            median = float(np.median(values))
            print(f"  {name:<22} {median:6.2f} s (range {min(values):.2f}-{max(values):.2f}); "
                  f"{median / bare:5.1f}x the bare import")
        return 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
