"""``python -m stream`` and the ``oralstream`` console script.

:func:`entry` imports the command inside a ``try``: a Ctrl-C during the second or so of
imports (OpenCV, NumPy) ends with one line and status 130, not a traceback.  Before any
import it opens /dev/null on a standard descriptor the process was started without.
"""

from __future__ import annotations

import os
import sys

#: Exit status after Ctrl-C (128 + SIGINT), as :mod:`stream.cli` uses.
_EXIT_INTERRUPTED = 130


def open_standard_descriptors() -> None:
    """Open /dev/null on any of descriptors 0-2 the process was started without (``oralstream ... >&- 2>&-``).

    Otherwise the first files opened take those numbers, by the imports or the run: the MCAP or
    the SFS worker's shared memory would become "stdout" or "stderr", every library's log line
    (FFmpeg's, Rerun's) would be written into it, and ``sys.stdout`` / ``sys.stderr`` are None.
    """
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: ``fd`` itself
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            os.set_inheritable(fd, True)  # as a standard descriptor is: the worker processes get it too
    if sys.stdout is None:
        sys.stdout = open(1, "w", encoding="utf-8", errors="backslashreplace", closefd=False)
    if sys.stderr is None:
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False)


def _interrupted() -> None:
    sys.stderr.write("oralstream: interrupted\n")
    sys.stderr.flush()
    os._exit(_EXIT_INTERRUPTED)  # nothing is open yet; skip the half-imported modules' exit handlers


def entry() -> int:
    """Run ``oralstream`` with ``sys.argv``; return its exit status."""
    from stream import interrupts

    interrupts.install()  # a Ctrl-C whose KeyboardInterrupt the imports swallow is still seen
    open_standard_descriptors()
    from stream.processes import tune_cli_process

    tune_cli_process()  # before NumPy loads OpenBLAS
    from stream.sinks.rerun_start import prestart_for

    prestart_for(sys.argv[1:])  # a run with a Rerun target: its child imports while this process does
    try:
        from stream.cli import main
    except KeyboardInterrupt:
        _interrupted()
    if interrupts.take():  # raised inside a __del__ or a collection during the imports, and ignored there
        _interrupted()
    return main()


if __name__ == "__main__":
    sys.exit(entry())
