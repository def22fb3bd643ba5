"""Starting the Rerun logging child, and starting it before the command's own imports.

The child (``python -m stream.sinks.rerun_spool``) takes ~0.4 s of CPU to import Rerun's native
module and pyarrow.  Started by :class:`stream.sinks.rerun_sink.RerunSink` when the sinks are
built, that import ran beside the first frames: the first 30 frames of bench_perf's ratio clip
took 1.2-1.9x as long each as the later ones (both sinks, asap, load ~6), against 1.0-1.4x with
the MCAP sink alone.  The command's own start-up is one thread (its imports, ~0.45 s of CPU, and
the stages), so the command line's ``oralstream [run] ... --rrd PATH`` (or ``--connect``,
``--serve``) starts the child first (:func:`prestart_for`, from :func:`stream.__main__.entry`),
before anything heavy is imported: it imports on the other core while the command does, and
the sink takes it over (:func:`take_prestarted`) instead of starting one.  It is the same
process as the sink would have started (:func:`start_child`): same command, environment,
process group, priority and pipe; the sink sends it the targets as before, and what the
child does does not change.

A child started and never taken (a settings error before the sinks are built, ``--rrd`` given to
a run that then fails to open its source) is killed when the command exits.  This module imports
nothing heavy: it runs before NumPy is loaded.
"""

from __future__ import annotations

import atexit
import fcntl
import os
import subprocess
import sys
from collections.abc import Sequence

from stream.processes import child_environment

__all__ = ["CHILD_NICE", "PIPE_BYTES", "prestart_for", "start_child", "take_prestarted"]

#: How much lower the Rerun child's scheduling priority is than the pipeline's (nice steps).
CHILD_NICE = 10
#: Bytes the pipe to the child holds (Linux's default maximum for a pipe): about two frames'
#: payloads at 640x480, so the writer thread runs ahead of the child by about a frame
#: instead of waiting on every write.
PIPE_BYTES = 1 << 20
#: The child's entry point: it spools the pipe, then imports :mod:`stream.sinks.rerun_child`.
CHILD_MODULE = "stream.sinks.rerun_spool"
#: Flags of ``oralstream run`` that name a Rerun target: with one, the run has a Rerun sink.
_TARGET_FLAGS = ("--rrd", "--connect", "--serve")

_prestarted: list[subprocess.Popen[bytes]] = []


def start_child() -> subprocess.Popen[bytes]:
    """Start the Rerun logging child: its stdin and stdout are pipes, it waits for the ``open`` message."""
    # Below the pipeline's priority: the child only logs for later inspection, while the
    # steering command is due every frame.  While it imports Rerun (~0.8 s of CPU) it took a
    # core from the first frames; at 60 % of this machine's asap rate the p99 latency was
    # 33.0 ms at equal priority and 22.5 ms with the child 10 lower (medians of 4 alternated
    # 10 s runs, 42 fps, period 23.8 ms).  A machine with a core to spare sees no difference.
    # The child lowers itself once its spool thread reads the pipe (stream.sinks.rerun_spool), and
    # that thread keeps this priority: lowered from the spawn on, the interpreter's own start-up
    # took so long on a busy machine that the pipe and the sink's queue filled and the loop waited
    # on them (70-200 ms at the 22nd frame of the ratio clip in 5 of 7 runs, load ~6).
    try:
        nice = [str(min(19, os.getpriority(os.PRIO_PROCESS, 0) + CHILD_NICE))]
    except OSError:
        nice = []  # not readable here (a sandbox): the child runs at the pipeline's priority
    # Its own process group: a Ctrl-C at the terminal signals this process only, which
    # closes the pipe when the run has stopped.  SIGINT and SIGTERM are ignored from the
    # exec on (a disposition exec keeps, which Python honours): while the child imports,
    # before it could ignore them itself, a stray signal must not end it either.
    process = subprocess.Popen(["/bin/sh", "-c", 'trap "" INT TERM; exec "$0" -m "$@"', sys.executable,
                                CHILD_MODULE, *nice], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               env=child_environment(), process_group=0)
    assert process.stdin is not None
    try:
        fcntl.fcntl(process.stdin.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except OSError:
        pass  # a lower pipe-max-size: the writer thread then waits on the child more often
    return process


def wants_rerun(argv: Sequence[str]) -> bool:
    """Whether the command line ``argv`` (without the program) is a run that names a Rerun target.

    Only the command line is read (the settings file is read later, by the command): a run whose
    Rerun target comes from its settings file, or the default .rrd of a machine without a display,
    starts its child when the sinks are built, as before.
    """
    if not argv or not (argv[0] == "run" or argv[0].startswith("-")):
        return False  # another subcommand, or none
    if any(argument in ("-h", "--help", "--version") for argument in argv):
        return False
    return any(argument == flag or argument.startswith(flag + "=") for argument in argv for flag in _TARGET_FLAGS)


def prestart_for(argv: Sequence[str]) -> None:
    """Start the child now when ``argv`` is a run with a Rerun target (:func:`wants_rerun`); the sink takes it."""
    if _prestarted or not wants_rerun(argv):
        return
    try:
        process = start_child()
    except OSError:
        return  # the sink will try again, and report why it cannot
    _prestarted.append(process)
    atexit.register(_discard)


def take_prestarted() -> subprocess.Popen[bytes] | None:
    """The child :func:`prestart_for` started, once; None when there is none (or it was taken)."""
    return _prestarted.pop() if _prestarted else None


def _discard() -> None:
    """Kill a child that was started early and never taken, and reap it."""
    while _prestarted:
        process = _prestarted.pop()
        process.kill()
        process.wait()
        for pipe in (process.stdin, process.stdout):
            if pipe is not None:
                pipe.close()
