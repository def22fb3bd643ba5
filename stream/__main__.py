"""``python -m stream`` and the ``oralstream`` console script.

:func:`entry` imports the command inside a ``try``: a Ctrl-C during the second or so of
imports (OpenCV, NumPy) ends with one line and status 130, not a traceback.
"""

from __future__ import annotations

import os
import sys

#: Exit status after Ctrl-C (128 + SIGINT), as :mod:`stream.cli` uses.
_EXIT_INTERRUPTED = 130


def entry() -> int:
    """Run ``oralstream`` with ``sys.argv``; return its exit status."""
    try:
        from stream.cli import main
    except KeyboardInterrupt:
        sys.stderr.write("oralstream: interrupted\n")
        sys.stderr.flush()
        os._exit(_EXIT_INTERRUPTED)  # nothing is open yet; skip the half-imported modules' exit handlers
    return main()


if __name__ == "__main__":
    sys.exit(entry())
