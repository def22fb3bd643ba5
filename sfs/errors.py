"""Errors raised by the SFS core.

Each specific error also inherits the matching builtin, so callers that catch
``ValueError`` keep working (the PyAV convention).
"""

from __future__ import annotations


class SFSError(Exception):
    """Base class of every error raised by :mod:`sfs`."""


class SFSConfigError(SFSError, ValueError):
    """A configuration value is out of range or inconsistent; the message quotes it."""


class ImageFormatError(SFSError, ValueError):
    """An input array has a shape or dtype the SFS core cannot use."""
