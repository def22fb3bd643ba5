"""Paths given on the command line, checked before any library sees them.

Two things crash deep inside a library instead of failing in one line: a path longer
than the file system allows (``OSError: File name too long`` from the first ``stat``),
and a path whose bytes are not UTF-8, which OpenCV's ``VideoCapture`` and ``imread``
receive mangled (a segfault under ``LC_ALL=C``).  :func:`check_path` catches the first,
:func:`utf8_path` the second.

A third never returns: a file read in full that is not a file.  ``open()`` of a FIFO blocks
until a writer comes, and the stop signals do not end it (the CLI's handlers only ask the
run to stop, and Python retries the interrupted call); ``/dev/zero`` or ``/dev/urandom``
read to the end fills the memory.  :func:`open_input` and :func:`read_input` open without
blocking and refuse anything but a regular file, and a file over a size limit, in one line.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import BinaryIO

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


_KINDS = ((stat.S_ISFIFO, "a pipe (FIFO)"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"))


def open_input(path: str | os.PathLike[str], *, what: str, fix: str, limit: int | None = None,
               error: type[Exception] = ConfigError) -> BinaryIO:
    """``path`` opened for reading, as a binary file, once it is known to be a regular file.

    The open does not block (``O_NONBLOCK``: a FIFO with no writer opens at once), and the
    descriptor's own ``fstat`` decides, so a link, a FIFO made after a check or a device is
    judged as what is actually opened.  Symlinks are followed.

    Parameters
    ----------
    what, fix : str
        The input's name in the error (``"config file"``; empty: the error starts at "is ...", for a
        caller that names the path itself) and what to do instead.
    limit : int, optional
        Largest size in bytes the caller reads (the file's size by ``fstat``).
    error : exception class
        What to raise for a file that is not a regular file or is over ``limit``.

    Raises
    ------
    FileNotFoundError, IsADirectoryError, PermissionError, OSError
        As ``open`` raises them (a directory as ``IsADirectoryError``), for the caller's own message.
    error
        ``path`` is a pipe, a socket or a device, or over ``limit`` bytes.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), os.fspath(path))
        subject = f"{what} {os.fspath(path)!r} " if what else ""
        kind = next((name for test, name in _KINDS if test(info.st_mode)), None)
        if kind is not None:
            raise error(f"{subject}is {kind}, not a regular file; {fix}")
        if limit is not None and info.st_size > limit:
            raise error(f"{subject}is {info.st_size} bytes, over the limit of {limit} bytes for {what or 'it'}; "
                        f"{fix}")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_input(path: str | os.PathLike[str], *, what: str, fix: str, limit: int,
               error: type[Exception] = ConfigError) -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_input`), at most ``limit`` of them.

    A file that grows past ``limit`` while it is read is refused like one that was over it.
    """
    with open_input(path, what=what, fix=fix, limit=limit, error=error) as file:
        data = file.read(limit + 1)
    if len(data) > limit:
        subject = f"{what} {os.fspath(path)!r} " if what else ""
        raise error(f"{subject}grew over the limit of {limit} bytes for {what or 'it'} while it was read; {fix}")
    return data
