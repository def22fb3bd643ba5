"""Errors raised by the streaming layer.

Every error here is meant to reach the user as one line: what was given, what is
wrong, what to do.  Specific classes also inherit the matching builtin.
"""

from __future__ import annotations


class StreamError(Exception):
    """Base class of every error raised by :mod:`stream`."""


class ConfigError(StreamError, ValueError):
    """The TOML file or a command-line flag is malformed, unknown or out of range."""


class SourceError(StreamError, OSError):
    """A frame source cannot be opened or read."""


class SourceNotFoundError(SourceError, FileNotFoundError):
    """The path or device named by ``--source`` does not exist."""


class NoFramesError(SourceError):
    """The source opened but not a single frame could be read from it."""


class SinkError(StreamError, OSError):
    """A sink could not open or write its output."""


class StoppedBySignal(StreamError):
    """A stop signal ended a command before its work was whole; nothing partial was written.

    ``status`` is the exit status a shell expects after that signal (128 + its number).
    """

    def __init__(self, message: str, *, signal_name: str) -> None:
        import signal

        super().__init__(message)
        self.signal_name = signal_name
        self.status = 128 + signal.Signals[signal_name].value
