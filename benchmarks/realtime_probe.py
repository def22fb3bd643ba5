"""Child side of ``bench_realtime.py``: run ``python -m stream`` with its arguments and record, per frame,
where the capture-to-command latency went.

``python benchmarks/realtime_probe.py OUT.json [stream arguments]``: the CLI runs unchanged but for wrappers
around ``RunStats.add_frame`` (the loop's start, end and latency of each frame) and around the SFS and
navigation stages' ``process``: each call's wall time, the calling thread's CPU time
(``time.thread_time_ns``) and its time waiting for a CPU on the run queue (``/proc/thread-self/schedstat``,
field 2).  Wall - CPU - run queue is the time the stage's thread slept: these stages do no I/O, so that is
waiting for the interpreter lock.  Also each sink ``write``'s wall time and every garbage collection
(generation, duration, thread).

``BENCH_REALTIME_VARIANT`` selects an experiment (the tree's own code otherwise):

* ``nowork``: the writer threads take the frames and do nothing with them;
* ``swiX``: the switch interval is X ms for the whole process (e.g. ``swi0.5``).

(Round 8's ``nogate`` and ``noswi`` switched off a scheduling change that was reverted at integration:
they went with it, so no variant here silently measures the tree's own code under another name.)
"""

from __future__ import annotations

import gc
import json
import os
import sys
import threading
import time
from typing import Any


def _schedstat() -> int:
    """Nanoseconds the calling thread has waited on a run queue."""
    with open("/proc/thread-self/schedstat") as stat:
        return int(stat.read().split()[1])


def install(variant: str) -> dict[str, list[Any]]:
    """Wrap the pipeline's pieces; returns the lists they fill."""
    import stream.nav_stage
    import stream.sfs_stage
    import stream.sinks.mcap_sink
    import stream.sinks.rerun_sink
    import stream.sinks.writer
    import stream.stats

    record: dict[str, list[Any]] = {"frames": [], "stages": [], "sink_writes": [], "gc": []}
    add_frame = stream.stats.RunStats.add_frame

    def recording_add_frame(self: Any, *, start_ns: int, end_ns: int, latency_ns: int, timings_ns: Any) -> None:
        record["frames"].append((start_ns, end_ns, latency_ns))
        add_frame(self, start_ns=start_ns, end_ns=end_ns, latency_ns=latency_ns, timings_ns=timings_ns)

    stream.stats.RunStats.add_frame = recording_add_frame  # type: ignore[method-assign]

    def wrap_stage(cls: Any, name: str) -> None:
        process = cls.process

        def timed(self: Any, frame: Any) -> Any:
            wall, cpu, queued = time.perf_counter_ns(), time.thread_time_ns(), _schedstat()
            try:
                return process(self, frame)
            finally:
                record["stages"].append((name, frame.index, frame.capture_ns, _schedstat() - queued,
                                         time.thread_time_ns() - cpu, time.perf_counter_ns() - wall))

        cls.process = timed

    wrap_stage(stream.sfs_stage.SFSStage, "sfs")
    wrap_stage(stream.nav_stage.NavStage, "nav")

    def wrap_sink(cls: Any, name: str) -> None:
        write = cls.write

        def timed(self: Any, frame: Any) -> None:
            began = time.perf_counter_ns()
            try:
                write(self, frame)
            finally:
                record["sink_writes"].append((name, frame.index, time.perf_counter_ns() - began))

        cls.write = timed

    wrap_sink(stream.sinks.mcap_sink.McapSink, "mcap")
    wrap_sink(stream.sinks.rerun_sink.RerunSink, "rerun")
    started = [0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[0] = time.perf_counter_ns()
        else:
            record["gc"].append((info["generation"], time.perf_counter_ns() - started[0],
                                 threading.current_thread().name))

    gc.callbacks.append(on_gc)
    writer = stream.sinks.writer
    if variant == "nowork":
        def count_only(self: Any, frame: Any, arrival_ns: int) -> None:
            with self._lock:
                self._written += 1

        writer.BackgroundWriter._write_one = count_only  # type: ignore[method-assign]
    elif variant.startswith("swi"):
        sys.setswitchinterval(float(variant[3:]) / 1e3)
    elif variant != "base":
        raise SystemExit(f"realtime_probe: unknown variant {variant!r}")
    return record


def main() -> int:
    out = sys.argv[1]
    sys.argv = ["oralstream", *sys.argv[2:]]
    record = install(os.environ.get("BENCH_REALTIME_VARIANT", "base"))
    from stream.__main__ import entry

    try:
        return entry()
    finally:
        with open(out, "w") as file:
            json.dump(record, file)


if __name__ == "__main__":
    sys.exit(main())
