"""A Ctrl-C whose KeyboardInterrupt Python ignores (raised inside a ``__del__``) still stops the run.

CPython runs the SIGINT handler at the main thread's next check; inside a ``__del__``, a weakref
callback or a garbage collection the exception it raises is "ignored" (an unraisable exception) and
the Ctrl-C is lost.  That is what made ``test_sigint_during_the_imports_is_one_line`` fail now and
then under load: the run went on to the end of its clip and exited 0.  Here the loss is made to
happen on purpose, with a ``__del__`` that sends the signal to its own process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import pytest

from stream import interrupts
from stream.pipeline import run_pipeline
from tests.reliability.helpers import REPO, child_env
from tests.stream.test_pipeline import ListSource, Sink, Stage, config


class _SendsCtrlC:
    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10_000):  # the handler runs at a check in this loop, inside __del__
            pass


def _lose_a_ctrl_c() -> list[BaseException]:
    """Send a Ctrl-C from inside a ``__del__``; the exceptions Python ignored there."""
    ignored: list[BaseException] = []
    previous_hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: ignored.append(unraisable.exc_value)
    try:
        _SendsCtrlC()  # dropped at once: __del__ runs here
    finally:
        sys.unraisablehook = previous_hook
    return ignored


@pytest.fixture
def installed() -> Iterator[None]:
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupts.install()
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupts.take()


def test_python_loses_a_ctrl_c_raised_inside_del() -> None:
    # The hazard itself, with Python's own handler: the KeyboardInterrupt is ignored, nothing escapes.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        ignored = _lose_a_ctrl_c()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert [type(e) for e in ignored] == [KeyboardInterrupt]
    assert interrupts.take() == 0  # not installed: nobody counted it


def test_the_installed_handler_counts_the_lost_ctrl_c(installed: None) -> None:
    ignored = _lose_a_ctrl_c()
    assert [type(e) for e in ignored] == [KeyboardInterrupt]  # still ignored by Python...
    assert interrupts.take() == 1  # ...but counted
    assert interrupts.take() == 0  # and taken once
    with pytest.raises(KeyboardInterrupt):  # a Ctrl-C outside __del__ raises as before
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10_000):
            pass
    assert interrupts.take() == 1


def test_install_leaves_another_handler_alone() -> None:
    def theirs(signum: int, frame: object) -> None:
        pass

    previous = signal.signal(signal.SIGINT, theirs)
    try:
        interrupts.install()
        assert signal.getsignal(signal.SIGINT) is theirs
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_lost_ctrl_c_before_the_run_stops_it_before_the_first_frame(installed: None) -> None:
    _lose_a_ctrl_c()
    source, stage, sink = ListSource(50), Stage(), Sink()
    result = run_pipeline(config(pace="asap"), source=source, stages=[stage], sinks=[sink])
    assert result.stop_reason == "SIGINT" and result.exit_code == 130
    assert len(sink.frames) <= 1 and source.closed and sink.closed
    # Taken by that run: the next one runs to the end.
    sink = Sink()
    result = run_pipeline(config(pace="asap"), source=ListSource(5), stages=[Stage()], sinks=[sink])
    assert result.stop_reason == "end" and len(sink.frames) == 5


def test_a_lost_ctrl_c_during_the_imports_ends_the_command_in_one_line(make_clip) -> None:
    # The window of test_sigint_during_the_imports_is_one_line, made certain: a Ctrl-C lost while
    # `oralstream` starts.  Before stream.interrupts the run played the whole clip (15 s) and exited 0.
    clip = make_clip(frames=300, size=(160, 120), fps=20.0, name="long.avi")
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.unraisablehook = lambda unraisable: None
        from stream import interrupts
        interrupts.install()  # as stream.__main__.entry does first

        class SendsCtrlC:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(10_000):
                    pass

        SendsCtrlC()
        sys.argv = ["oralstream", "--source", {str(clip)!r}, "--headless"]
        from stream.__main__ import entry
        sys.exit(entry())
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=child_env(), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip() == "oralstream: interrupted"


def test_entry_installs_the_counting_handler() -> None:
    script = ("import signal, sys\nfrom stream import __main__ as m, interrupts\n"
              "sys.argv = ['oralstream', '--version']\ntry:\n    m.entry()\nexcept SystemExit:\n    pass\n"
              "print(signal.getsignal(signal.SIGINT) is interrupts._handler)")
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=child_env(), capture_output=True,
                          text=True, timeout=60)
    assert done.stdout.strip().splitlines()[-1] == "True", done.stdout + done.stderr


def test_install_from_another_thread_changes_nothing() -> None:
    # Python sets handlers from the main thread only (signal.signal raises ValueError elsewhere).
    import threading

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    errors: list[BaseException] = []

    def install() -> None:
        try:
            interrupts.install()
        except BaseException as error:  # reported to the test's thread
            errors.append(error)

    try:
        thread = threading.Thread(target=install)
        thread.start()
        thread.join()
        assert errors == [] and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
