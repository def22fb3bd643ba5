"""Child side of ``bench_realtime.py``: run ``python -m stream`` with its arguments and record, per frame,
where the capture-to-command latency went.

``python benchmarks/realtime_probe.py OUT.json [stream arguments]``: the CLI runs unchanged but for wrappers
around ``RunStats.add_frame`` (the loop's start, end and latency of each frame) and around the SFS and
navigation stages' ``process``: each call's wall time, the calling thread's CPU time
(``time.thread_time_ns``) and its time waiting for a CPU on the run queue (``/proc/thread-self/schedstat``,
field 2).  Wall - CPU - run queue is the time the stage's thread slept: these stages do no I/O, so that is
waiting for the interpreter lock.  Also each sink ``write``'s wall time and every garbage collection
(generation, duration, thread).

``BENCH_REALTIME_VARIANT`` selects an experiment (the tree's own code otherwise); several join with ``+``
(``idle+childidle``):

* ``nowork``: the writer threads take the frames and do nothing with them;
* ``swiX``: the switch interval is X ms for the whole process (e.g. ``swi0.5``);
* ``gcfreeze``: ``gc.collect()`` and ``gc.freeze()`` when the first frame is recorded;
* ``idle``: the writer threads run at ``SCHED_IDLE`` instead of :data:`stream.sinks.writer.WRITER_NICENESS`;
* ``childidle``: the Rerun child runs at ``SCHED_IDLE`` instead of ``CHILD_NICE``;
* ``worker``: the command runs with ``--sfs-worker always`` (the SFS stage in its worker process, which realtime
  pace otherwise runs in the loop's own thread), to measure the worker path at realtime beside the default;
* ``sliceX``: the loop's thread asks the scheduler for an X ms slice (``sched_setattr``, Linux 6.12+'s EEVDF
  custom slice; the default read 1.4 ms on the 2-core machine).

Also, per frame, the CPU the process's other threads (by name: the reader, the writers) and its child processes
(the Rerun child) used from the start of SFS to the end of navigation (read from ``/proc`` before and after, ~0.3
ms a frame of the probe's own), and how late each frame of a file played like a camera was released after its
media time.  Sink ``write`` calls and garbage collections are recorded with the monotonic time they ended, so a wait
can be placed in the run (``bench_realtime.py`` prints the largest wait on each sink and the largest pause).

(Round 8's ``nogate`` and ``noswi`` switched off a scheduling change that was reverted at integration:
they went with it, so no variant here silently measures the tree's own code under another name.)
"""

from __future__ import annotations

import ctypes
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


def _others_cpu() -> dict[str, int]:
    """CPU ns so far of each other thread of this process (by thread name) and of its child processes."""
    loop = threading.get_native_id()
    names = {thread.native_id: thread.name.split(" ")[0] for thread in threading.enumerate()}
    cpu: dict[str, int] = {}
    for task in os.listdir("/proc/self/task"):
        try:
            if int(task) != loop:
                with open(f"/proc/self/task/{task}/schedstat") as stat:
                    name = names.get(int(task), "other")
                    cpu[name] = cpu.get(name, 0) + int(stat.read().split()[0])
            with open(f"/proc/self/task/{task}/children") as children:
                for pid in children.read().split():
                    with open(f"/proc/{pid}/stat") as stat:
                        fields = stat.read().rsplit(")", 1)[1].split()
                    cpu["children"] = cpu.get("children", 0) + (int(fields[11]) + int(fields[12])) * 10_000_000
        except OSError:  # a thread or child that just ended
            continue
    return cpu


def install(variant: str) -> dict[str, list[Any]]:
    """Wrap the pipeline's pieces; returns the lists they fill."""
    import stream.nav_stage
    import stream.sfs_stage
    import stream.sinks.mcap_sink
    import stream.sinks.rerun_sink
    import stream.sinks.writer
    import stream.stats

    record: dict[str, list[Any]] = {"frames": [], "stages": [], "sink_writes": [], "gc": [], "others": [],
                                    "late": []}
    import stream.pipeline

    release = stream.pipeline._MediaClock.release

    def recording_release(self: Any, frame: Any) -> Any:
        released = release(self, frame)
        if released is not None:
            first_release_ns, first_timestamp_ns = self._origin
            record["late"].append(released.capture_ns - (first_release_ns + frame.timestamp_ns - first_timestamp_ns))
        return released

    stream.pipeline._MediaClock.release = recording_release  # type: ignore[method-assign]
    add_frame = stream.stats.RunStats.add_frame

    def recording_add_frame(self: Any, *, start_ns: int, end_ns: int, latency_ns: int, timings_ns: Any) -> None:
        record["frames"].append((start_ns, end_ns, latency_ns))
        add_frame(self, start_ns=start_ns, end_ns=end_ns, latency_ns=latency_ns, timings_ns=timings_ns)

    stream.stats.RunStats.add_frame = recording_add_frame  # type: ignore[method-assign]

    def wrap_stage(cls: Any, name: str) -> None:
        process = cls.process

        def timed(self: Any, frame: Any) -> Any:
            if name == "sfs":
                others[:] = [_others_cpu()]
            wall, cpu, queued = time.perf_counter_ns(), time.thread_time_ns(), _schedstat()
            try:
                return process(self, frame)
            finally:
                if name == "nav" and others:
                    after = _others_cpu()
                    # A thread that ended in between (absent after) counts 0, not minus its CPU before.
                    record["others"].append((frame.index, {key: after[key] - value
                                                           for key, value in others[0].items() if key in after}))
                record["stages"].append((name, frame.index, frame.capture_ns, _schedstat() - queued,
                                         time.thread_time_ns() - cpu, time.perf_counter_ns() - wall))

        cls.process = timed

    others: list[dict[str, int]] = []  # the other threads' and children's CPU when this frame's SFS began
    wrap_stage(stream.sfs_stage.SFSStage, "sfs")
    wrap_stage(stream.nav_stage.NavStage, "nav")

    def wrap_sink(cls: Any, name: str) -> None:
        write = cls.write

        def timed(self: Any, frame: Any) -> None:
            began = time.perf_counter_ns()
            try:
                write(self, frame)
            finally:
                record["sink_writes"].append((name, frame.index, time.perf_counter_ns() - began, time.monotonic_ns()))

        cls.write = timed

    wrap_sink(stream.sinks.mcap_sink.McapSink, "mcap")
    wrap_sink(stream.sinks.rerun_sink.RerunSink, "rerun")
    started = [0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[0] = time.perf_counter_ns()
        else:
            record["gc"].append((info["generation"], time.perf_counter_ns() - started[0],
                                 threading.current_thread().name, time.monotonic_ns()))

    gc.callbacks.append(on_gc)
    for part in variant.split("+"):
        _apply(part, stream.stats.RunStats)
    return record


def _apply(part: str, run_stats: Any) -> None:
    """Switch on one experiment of ``BENCH_REALTIME_VARIANT`` (see the module docstring)."""
    import stream.sinks.rerun_sink
    import stream.sinks.writer

    writer = stream.sinks.writer
    if part == "nowork":
        def count_only(self: Any, frame: Any, arrival_ns: int) -> None:
            with self._lock:
                self._written += 1

        writer.BackgroundWriter._write_one = count_only  # type: ignore[method-assign]
    elif part.startswith("swi"):
        sys.setswitchinterval(float(part[3:]) / 1e3)
    elif part == "gcfreeze":
        add_frame = run_stats.add_frame

        def freezing_add_frame(self: Any, **fields: Any) -> None:
            if self.frames == 0:
                gc.collect()
                gc.freeze()
            add_frame(self, **fields)

        run_stats.add_frame = freezing_add_frame
    elif part == "idle":
        writer._lower_priority = lambda: os.sched_setscheduler(threading.get_native_id(), os.SCHED_IDLE,
                                                                 os.sched_param(0))
    elif part == "childidle":
        import stream.sinks.rerun_start

        start_child = stream.sinks.rerun_start.start_child

        def idle_child() -> Any:
            """The Rerun child at ``SCHED_IDLE`` from its spawn (its threads inherit it)."""
            process = start_child()
            os.sched_setscheduler(process.pid, os.SCHED_IDLE, os.sched_param(0))
            return process

        stream.sinks.rerun_start.start_child = idle_child  # type: ignore[assignment]
        stream.sinks.rerun_sink.start_child = idle_child  # type: ignore[attr-defined]
    elif part == "worker":
        sys.argv += ["--sfs-worker", "always"]
    elif part.startswith("slice"):
        _set_slice(threading.get_native_id(), int(float(part[5:]) * 1e6))
    elif part != "base":
        raise SystemExit(f"realtime_probe: unknown variant {part!r}")


class _SchedAttr(ctypes.Structure):
    """``struct sched_attr`` (its first version, 48 bytes) of ``sched_setattr(2)``."""

    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32),
                ("sched_runtime", ctypes.c_uint64), ("sched_deadline", ctypes.c_uint64),
                ("sched_period", ctypes.c_uint64)]


#: ``SYS_sched_setattr`` on x86-64.
_SYS_SCHED_SETATTR = 314


def _set_slice(thread_id: int, slice_ns: int) -> None:
    """Ask for a ``slice_ns`` scheduler slice for ``thread_id`` (SCHED_OTHER, its niceness kept)."""
    attr = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.SCHED_OTHER,
                      sched_nice=os.getpriority(os.PRIO_PROCESS, thread_id), sched_runtime=slice_ns)
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(_SYS_SCHED_SETATTR, thread_id, ctypes.byref(attr), 0) != 0:
        raise OSError(ctypes.get_errno(), f"sched_setattr of a {slice_ns} ns slice")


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
