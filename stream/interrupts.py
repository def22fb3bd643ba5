"""A record of the Ctrl-C's the ``oralstream`` process saw, for those Python could not raise.

CPython runs a Python-level signal handler at the main thread's next check, which may fall inside a
``__del__``, a weakref callback or a garbage collection.  A ``KeyboardInterrupt`` raised there is
"ignored" (printed as an unraisable exception) and the Ctrl-C is lost: a run so interrupted while it
started went on to the end of its clip and exited 0
(``tests/reliability/test_file_safety.py::test_sigint_during_the_imports_is_one_line``, about one
run in fifty on a loaded machine).  :func:`install` replaces Python's default SIGINT handler with one
that counts each Ctrl-C before it raises; :func:`take` tells the start-up's checkpoints (after the
imports, and when the pipeline installs its own stop handlers) that a Ctrl-C came
whether or not its exception got through.

Imports nothing but :mod:`signal`: :mod:`stream.__main__` installs it before the slow imports.  Not
installed for the Python API (an embedding program's signals are its own): there :func:`take` is 0.
"""

from __future__ import annotations

import signal
import threading

_seen = 0


def _handler(signum: int, frame: object) -> None:
    global _seen
    _seen += 1
    signal.default_int_handler(signum, frame)  # raises KeyboardInterrupt


def install() -> None:
    """Count every Ctrl-C from now on (main thread only; only over Python's own default handler)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is \
            signal.default_int_handler:
        signal.signal(signal.SIGINT, _handler)


def take() -> int:
    """The Ctrl-C's counted since the last call (0 when :func:`install` was never called)."""
    global _seen
    seen, _seen = _seen, 0
    return seen
