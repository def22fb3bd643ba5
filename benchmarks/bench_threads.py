"""Where the pipeline's CPU goes: every thread's CPU per frame, this tree against a git revision, alternated.

The method of docs/performance.md ("Where the CPU goes"): ``python -m stream --source CLIP --pace asap
--headless --mcap X --rrd Y`` (both sinks) on bench_perf's 300-frame ratio clip, with the
``/proc/<pid>/task/*/stat`` ticks of every thread of the command and of its children (the SFS worker,
the Rerun child) read at frames 100 and 300 (so start-up is left out), and over the whole run (start-up
included, what the ratio run pays).  Threads are named by their Python name in the command's
process, by process and native name in the children.  A tick is 10 ms: over 200 frames the
resolution is 0.05 ms a frame.

Usage::

    nice -n 5 .venv/bin/python benchmarks/bench_threads.py --baseline main --rounds 6

Each round runs this tree and the revision (unpacked from git, its ``stream``, ``sfs`` and ``nav``),
in turn, the order swapped every round; medians.  The command runs in a small wrapper
(``--probe``) that counts frames and reads the ticks; it adds a sampling thread (``sampler``,
~0.2 ms a frame) to both sides alike.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
#: Frames between the two readings of the steady-state figure.
FIRST, LAST = 100, 300


def _children(pid: int) -> list[int]:
    found = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as listing:
                found += [int(child) for child in listing.read().split()]
    except OSError:
        pass
    return found


def _ticks(python_names: dict[int, str]) -> dict[tuple[int, int], tuple[str, int]]:
    """``{(pid, tid): (name, user + system ticks)}`` of this process and all its descendants."""
    pids, frontier = [os.getpid()], [os.getpid()]
    while frontier:
        for child in _children(frontier.pop()):
            pids.append(child)
            frontier.append(child)
    found = {}
    for pid in pids:
        try:
            tasks = os.listdir(f"/proc/{pid}/task")
            command = open(f"/proc/{pid}/cmdline", "rb").read()
        except OSError:
            continue
        try:  # the SFS worker forked from the command names itself (it has the command's command line)
            own_name = open(f"/proc/{pid}/comm").read().strip()
        except OSError:
            continue
        who = "sfs worker" if b"sfs_worker" in command or own_name == "oralstream-sfs" else \
            "rerun child" if b"rerun" in command else "child"
        for task in tasks:
            try:
                stat = open(f"/proc/{pid}/task/{task}/stat").read()
                comm = open(f"/proc/{pid}/task/{task}/comm").read().strip()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            if pid == os.getpid():
                name = python_names.get(int(task), comm)
                name = "mcap writer" if name.startswith("oralstream-mcap") else \
                    "rerun writer" if name.startswith("oralstream-rerun") else name
            else:
                name = who if comm in ("python", "python3", "oralstream-sfs") else f"{who}: {comm}"
            found[(pid, int(task))] = (name, int(fields[11]) + int(fields[12]))
    return found


def _per_frame(after: dict, before: dict, frames: int) -> dict[str, float]:
    totals: dict[str, float] = defaultdict(float)
    for key, (name, ticks) in after.items():
        totals[name] += (ticks - before.get(key, (name, 0))[1]) * TICK_S * 1e3 / frames
    totals["all"] = sum(totals.values())
    return dict(totals)


def probe(argv: list[str]) -> int:
    """Run the command (``argv`` are its arguments) in this process and print the two tables as ``name ms`` lines."""
    try:  # this tree's entry() sets OpenBLAS before NumPy loads (stream.processes); do it before stream.stats
        from stream.processes import tune_cli_process
        tune_cli_process()
    except ImportError:
        pass
    names: dict[int, str] = {}
    # The last reading of every thread seen: the reader thread and the children end before the run does.
    seen: dict[tuple[int, int], tuple[str, int]] = {}
    lock = threading.Lock()
    stop = threading.Event()

    def sample() -> dict[tuple[int, int], tuple[str, int]]:
        with lock:
            names.update({thread.native_id: thread.name for thread in threading.enumerate() if thread.native_id})
            for key, (name, ticks) in _ticks(names).items():
                # A process that has exited but not been waited for has no command line: keep its name.
                seen[key] = (seen[key][0] if key in seen and name.startswith("child") else name, ticks)
            return dict(seen)

    def keep_sampling() -> None:
        while not stop.is_set():
            sample()
            time.sleep(0.1)

    # Started at the first frame, not before the command: a second thread while the stages are built would make
    # the command spawn its SFS worker instead of forking it (stream.sfs_worker.can_fork).  Ticks add up, so
    # nothing before it is lost; no thread or child ends before the first frame.
    sampler = threading.Thread(target=keep_sampling, name="sampler", daemon=True)
    import stream.stats
    from stream.__main__ import entry

    marks: dict[Any, Any] = {}
    add_frame = stream.stats.RunStats.add_frame

    def counted(self, **fields):
        if sampler.ident is None:
            sampler.start()
        add_frame(self, **fields)
        marks["frames"] = self.frames
        if self.frames in (FIRST, LAST):
            marks[self.frames] = sample()

    stream.stats.RunStats.add_frame = counted
    sys.argv = ["oralstream", *argv]
    status = entry()
    stop.set()
    if sampler.ident is not None:
        sampler.join()
    whole = sample()
    frames = marks["frames"]
    for label, table in (("steady", _per_frame(marks[LAST], marks[FIRST], LAST - FIRST)),
                         ("whole", _per_frame(whole, {}, frames))):
        for name, value in table.items():
            print(f"{label}\t{name}\t{value:.4f}")
    return status


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="main", help="git revision to compare with (default main)")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--clip", help="video to run (default: bench_perf's 300-frame ratio clip)")
    parser.add_argument("--probe", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.probe is not None:
        return probe(args.probe)  # with the tree under test first on PYTHONPATH, not this file's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_perf import RATIO_SIZE, distinct_clip, unpack_revision
    from benchmarks.common import REPO_ROOT

    clip = args.clip or str(distinct_clip(RATIO_SIZE, LAST))
    results: dict[str, dict[str, dict[str, list[float]]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-threads-") as folder:
        (Path(folder) / "base").mkdir()
        roots = {"this tree": REPO_ROOT, args.baseline: unpack_revision(args.baseline, Path(folder) / "base")}
        for tree in roots:
            results[tree] = {"steady": defaultdict(list), "whole": defaultdict(list)}
        for round_ in range(args.rounds):
            for tree in (list(roots) if round_ % 2 else list(roots)[::-1]):
                out = subprocess.run(
                    [sys.executable, str(Path(__file__).resolve()), "--probe", "--source", clip, "--pace", "asap",
                     "--headless", "--quiet", "--mcap", f"{folder}/run.mcap", "--rrd", f"{folder}/run.rrd"],
                    env=dict(os.environ, PYTHONPATH=str(roots[tree])), cwd=roots[tree], capture_output=True,
                    text=True, check=True).stdout
                for line in out.splitlines():
                    label, name, value = line.split("\t")
                    results[tree][label][name].append(float(value))
    trees = list(results)
    names = sorted({name for tree in trees for label in results[tree] for name in results[tree][label]},
                   key=lambda name: (name == "all", -statistics.median(results[trees[0]]["steady"].get(name, [0.0]))))

    def cell(tree: str, label: str, name: str) -> str:
        values = results[tree][label].get(name)
        return f"{statistics.median(values):6.2f}" if values else "     -"

    print(f"bench_threads: {clip}, both sinks, asap; {args.rounds} rounds alternated, medians; load "
          f"{os.getloadavg()[0]:.1f}; ms of CPU a frame (frames {FIRST + 1}-{LAST} | the whole run, start-up included)")
    print(f"{'thread':32s}" + "".join(f"  {tree:>17s}" for tree in trees))
    for name in names:
        if all(statistics.median(values) == 0.0 for tree in trees for label in results[tree]
               for values in [results[tree][label].get(name, [0.0])]):
            continue  # below a tick (Rerun's idle native threads)
        print(f"{name:32s}" + "".join(f"  {cell(tree, 'steady', name)} | {cell(tree, 'whole', name)}"
                                      for tree in trees))
    return 0


if __name__ == "__main__":
    sys.exit(main())
