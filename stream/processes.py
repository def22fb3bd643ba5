"""The environment of oralstream's child processes (the SFS worker, the Rerun child) and of the CLI's own.

Two settings of the C libraries under NumPy, both CPU and never results:

- **OpenBLAS at one thread** (``OPENBLAS_NUM_THREADS=1``).  NumPy's OpenBLAS starts a thread per
  core at import, and those threads spin for ~50 ms of CPU each before they sleep.  Nothing in the
  pipeline hands OpenBLAS a call large enough to split across threads (no thread of it ran again
  after start-up in a ``perf`` profile of a 1210-frame run), so one thread gives the same floats;
  the spin was ~0.15 s of CPU a run, in the children while the first frames were computed.
- **glibc's malloc keeps what it frees** (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``,
  ``MALLOC_TOP_PAD_``).  Per 640x480 frame the pipeline allocates and frees a few MB of arrays of
  0.1-1 MB each; by default many of them are fresh ``mmap`` pages, zeroed by the kernel on first
  touch (page faults were ~4 % of the run's CPU).  Above the threshold (32 MiB) blocks are still
  mapped and unmapped as before; the heap keeps up to 256 MiB of free memory instead of handing
  it back at once, so the resident size stays near its peak (it was flat over a soak before, and
  is flat after).

A setting the user made in the environment is left alone.  Measured in ``docs/performance.md``
(round 8).
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Mapping
from pathlib import Path

#: Environment of every child process unless the parent's environment sets the name already.
CHILD_DEFAULTS: Mapping[str, str] = {
    "OPENBLAS_NUM_THREADS": "1",
    "MALLOC_MMAP_THRESHOLD_": str(32 << 20),
    "MALLOC_TRIM_THRESHOLD_": str(256 << 20),
    "MALLOC_TOP_PAD_": str(16 << 20),
}
#: glibc ``mallopt`` parameters of the same settings (malloc.h), for a process already running.
_MALLOPT = {"MALLOC_TRIM_THRESHOLD_": -1, "MALLOC_TOP_PAD_": -2, "MALLOC_MMAP_THRESHOLD_": -3}


def child_environment() -> dict[str, str]:
    """This process's environment for a child: :data:`CHILD_DEFAULTS` where unset, and the folder
    holding ``stream`` first on ``PYTHONPATH``."""
    import stream

    env = dict(CHILD_DEFAULTS) | dict(os.environ)
    root = str(Path(stream.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(part for part in (root, env.get("PYTHONPATH")) if part)
    return env


def tune_cli_process() -> None:
    """The same settings for the ``oralstream`` command's own process; call before NumPy is imported.

    OpenBLAS reads its variable when NumPy loads it; malloc's are set with ``mallopt`` (glibc only;
    elsewhere nothing changes).  Not done for the Python API: an embedding program's process is its own.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", CHILD_DEFAULTS["OPENBLAS_NUM_THREADS"])
    _tune_malloc()


def tune_forked_child() -> None:
    """malloc's settings of :data:`CHILD_DEFAULTS` in a child forked from a running process (the SFS
    worker, :mod:`stream.sfs_worker`), which has its parent's: a spawned child reads them from its
    environment.  (OpenBLAS is loaded already; the worker is forked only from a process of one thread.)"""
    _tune_malloc()


def _tune_malloc() -> None:
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):
        return
    for name, parameter in _MALLOPT.items():
        if name not in os.environ:
            mallopt(parameter, int(CHILD_DEFAULTS[name]))
