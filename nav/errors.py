"""Errors raised by the navigation core."""

from __future__ import annotations


class NavError(Exception):
    """Base class of every error raised by :mod:`nav`."""


class NavConfigError(NavError, ValueError):
    """A navigation parameter is out of range; the message quotes it."""


class NavInputError(NavError, ValueError):
    """A depth map, mask or timestamp given to the navigator is unusable; the message quotes it."""


class NavTimestampError(NavInputError):
    """Frame timestamps do not increase, so the filter's ``dt`` would be zero or negative."""
