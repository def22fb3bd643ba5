"""Paths given on the command line, checked before any library sees them.

Two things crash deep inside a library instead of failing in one line: a path longer
than the file system allows (``OSError: File name too long`` from the first ``stat``),
and a path whose bytes are not UTF-8, which OpenCV's ``VideoCapture`` and ``imread``
receive mangled (a segfault under ``LC_ALL=C``).  :func:`check_path` catches the first,
:func:`utf8_path` the second.
"""

from __future__ import annotations

import os
from pathlib import Path

from stream.errors import ConfigError

#: Longest file name (one path component) and path, in bytes (Linux's NAME_MAX and PATH_MAX).
NAME_MAX = 255
PATH_MAX = 4096


def check_path(path: str | os.PathLike[str], *, flag: str) -> Path:
    """``path`` as a Path, or a one-line error when it is empty or too long for the file system.

    Raises
    ------
    ConfigError
        ``path`` is empty, a name in it is over ``NAME_MAX`` bytes or the whole is over
        ``PATH_MAX - 1`` bytes.
    """
    text = os.fspath(path)
    if not text:
        raise ConfigError(f"{flag} is empty; pass a file path")
    raw = os.fsencode(text)
    if len(raw) >= PATH_MAX:
        raise ConfigError(f"{flag} is {len(raw)} bytes long, over the {PATH_MAX - 1}-byte path limit; pass a "
                          f"shorter path")
    longest = max(raw.split(b"/"), key=len)
    if len(longest) > NAME_MAX:
        raise ConfigError(f"{flag}: the name {os.fsdecode(longest[:24])!r}... is {len(longest)} bytes, over the "
                          f"{NAME_MAX}-byte limit of a file name; pass a shorter name")
    return Path(text)


def utf8_path(path: str | os.PathLike[str], *, flag: str) -> str:
    """``path`` as text OpenCV can take: its bytes decoded as UTF-8 (OpenCV encodes paths as UTF-8).

    A non-ASCII name typed under a non-UTF-8 locale (``LC_ALL=C``) arrives as undecodable
    bytes; decoding the bytes as UTF-8 gives the text that OpenCV encodes back to the name
    on disk.  Python's own file calls keep using ``path`` as given.

    Raises
    ------
    ConfigError
        The path is too long (:func:`check_path`) or its bytes are not valid UTF-8.
    """
    checked = check_path(path, flag=flag)
    try:
        return os.fsencode(checked).decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{flag} {os.fsencode(checked)!r} is not a valid UTF-8 path, which OpenCV cannot open; "
                          f"rename the file with a UTF-8 name") from None
