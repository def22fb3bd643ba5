"""Errors raised by the navigation core."""

from __future__ import annotations


class NavError(Exception):
    """Base class of every error raised by :mod:`nav`."""


class NavConfigError(NavError, ValueError):
    """A navigation parameter is out of range; the message quotes it."""
