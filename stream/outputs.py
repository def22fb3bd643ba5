"""Output safety: no output is ever an input or another output, and no output is ever left half-replaced.

Every command that writes files goes through this module: ``run`` and the Python API
(:class:`stream.pipeline.Pipeline` guards the files of its default sinks), ``record``,
``depth``, ``recover``, ``regress --bless`` and ``batch``:

1. :func:`check_outputs` compares every output with every input and every other output
   as the *same file*, before anything is opened: by device and inode for files that
   exist (so a symlink or a hard link is caught too), by resolved real path for files
   that do not exist yet.  A clash, an empty path, a name over the file system's limit
   or an output that is a directory, pipe or socket is a :class:`~stream.errors.ConfigError`
   (one line, exit 2).
2. :class:`OutputSet` writes each file under a temporary name in the same folder,
   ``X.part``, and renames it to ``X`` only once it is complete (after ``fsync``).  A run
   that fails to start removes its ``X.part`` and leaves the previous ``X`` untouched; a
   run that is killed leaves ``X.part`` (``oralstream recover`` rescues an ``.mcap``).
3. ``X.part`` is held with an advisory lock (``fcntl.flock``) for the whole run, so a
   second run on the same output fails at once, naming the pid that holds it.

An existing ``X`` *of the output's own format* (``formats``: an MCAP, a Rerun .rrd, a JSON
file) is replaced without ``--force``: it is replaced only by a complete new file, at the
very end, so the old one is never lost to a run that fails; and outputs are results that a
rerun (a script, ``regress --bless``) is expected to refresh.  An existing, non-empty file of
any other content (a video, notes, a typo's victim) is refused unless ``force`` is set: one
line, exit 2, the file untouched.  A leftover
``X.part`` from a killed run is *not* replaced: it may be the only copy of that run's
frames, so the new run stops and says how to rescue or delete it.

Character devices (``/dev/null``, ``/dev/full``) are written directly: there is no file
to protect and no folder to rename in.
"""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import os
import re
import stat
from collections.abc import Callable, Collection, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from stream.errors import ConfigError, SinkError
from stream.paths import check_path

#: Suffix of the temporary name an output is written under until it is complete.
PART_SUFFIX = ".part"
#: The temporary suffix when ``X.part`` is an input of the same command (rescuing a killed run's file).
ALTERNATE_PART_SUFFIX = ".new.part"
#: The last bytes of a finished MCAP file (its closing magic).
MCAP_MAGIC = b"\x89MCAP0\r\n"


def mcap_is_finalized(path: Path) -> bool:
    """True when ``path`` ends with MCAP's closing magic (its writer finished it)."""
    try:
        with path.open("rb") as file:
            file.seek(-len(MCAP_MAGIC), os.SEEK_END)
            return file.read() == MCAP_MAGIC
    except OSError:
        return False


#: What an existing file must start with to be replaced without ``--force``, by output format:
#: (leading bytes, or a tuple of the accepted ones; what the message calls it).  A JSON file's
#: first non-blank byte is ``{``.  A figure may replace any image or figure file matplotlib
#: writes (PNG, JPEG, TIFF, WebP, PDF, PostScript, SVG), whatever its name says.
FORMATS: dict[str, tuple[bytes | tuple[bytes, ...], str]] = {
    "mcap": (MCAP_MAGIC, "an MCAP file"),
    "rrd": (b"RRF", "a Rerun .rrd file"),
    "json": (b"{", "a JSON object"),
    "golden": (b"{", "an oralstream regress golden (JSON lines)"),
    "truth": (b"{", "an oralstream truth file (JSON lines)"),
    "avi": (b"RIFF", "an AVI video"),
    "npy": (b"\x93NUMPY", "a NumPy .npy file"),
    "summary": (b"recording,", "an oralstream batch summary.csv"),
    "figure": ((b"\x89PNG", b"\xff\xd8\xff", b"II*\x00", b"MM\x00*", b"RIFF", b"%PDF", b"%!PS", b"<?xml", b"<svg"),
               "an image or figure"),
}


def numbered_sibling(path: str | os.PathLike[str], number: int) -> Path:
    """``run.rrd``'s numbered sibling ``run.001.rrd`` (``number`` >= 1), e.g. a later .rrd segment."""
    given = Path(path)
    return given.with_name(f"{given.stem}.{number:03d}{given.suffix}")


def sibling_number(base: str | os.PathLike[str], path: str | os.PathLike[str]) -> int | None:
    """The number of ``path`` if it is a numbered sibling of ``base`` (:func:`numbered_sibling`), else None.

    Both are compared by real path (symlinks resolved), so a link to a sibling counts.
    """
    real_base, real = Path(os.path.realpath(base)), Path(os.path.realpath(path))
    if real.parent != real_base.parent:
        return None
    match = re.fullmatch(rf"{re.escape(real_base.stem)}\.(\d{{3}}){re.escape(real_base.suffix)}", real.name)
    return int(match.group(1)) if match else None


def check_numbered_siblings(base_flag: str, base: str | os.PathLike[str],
                            others: Mapping[str, str | os.PathLike[str] | None], *, what: str) -> None:
    """No input or other output of a command takes a name ``base``'s numbered siblings may take.

    Raises
    ------
    ConfigError
        One of ``others`` is named like one of them (``run.002.rrd`` beside ``--rrd run.rrd``).
    """
    for flag, path in others.items():
        if path is None or not os.fspath(path) or flag == base_flag:
            continue
        number = sibling_number(base, path)
        if number is not None:
            raise ConfigError(f"{flag} {os.fspath(path)!r} has the name of {what} {number} of {base_flag} "
                              f"{os.fspath(base)!r}, which this run may write; pass another path for one of them")


def is_foreign(path: Path, form: str) -> bool:
    """True when ``path`` is a non-empty regular file that does not start as a ``form`` file does."""
    magic, _ = FORMATS[form]
    try:
        with path.open("rb") as file:
            head = file.read(4096)
    except OSError:
        return False  # unreadable: the writability checks report it
    if form in ("json", "golden"):
        head = head.lstrip()
    return bool(head) and not head.startswith(magic)


def _identity(path: Path, *, flag: str) -> tuple[object, ...] | None:
    """What makes ``path`` the same file as another: (device, inode) if it exists, else its real path."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return ("path", os.path.realpath(path))
    except NotADirectoryError:
        raise ConfigError(f"{flag} {str(path)!r}: a folder in the path is a file; pass a path in a folder") from None
    except OSError as error:
        if error.errno == errno.ENAMETOOLONG:
            raise ConfigError(f"{flag} {str(path)!r} is too long for the file system; pass a shorter path") from None
        raise ConfigError(f"{flag} {str(path)!r} cannot be examined ({error.strerror}); check the path and its "
                          f"permissions") from None
    return ("inode", info.st_dev, info.st_ino)


def _kind(path: Path) -> int | None:
    try:
        return os.stat(path).st_mode
    except OSError:
        return None


@dataclass(frozen=True, slots=True)
class PlannedOutput:
    """One checked output.

    Attributes
    ----------
    flag : str
        The option that named it, quoted in messages.
    path : Path
        The path as given.
    final : Path
        Where the finished file goes: ``path`` with symlinks resolved, so a symlinked
        output keeps its link and the file it points to is replaced.
    direct : bool
        A character device, written directly (no temporary name, no lock).
    part_suffix : str
        :data:`PART_SUFFIX`, or :data:`ALTERNATE_PART_SUFFIX` when ``X.part`` is itself an
        input (``oralstream recover X.part --out X``).
    """

    flag: str
    path: Path
    final: Path
    direct: bool
    part_suffix: str = PART_SUFFIX

    @property
    def part(self) -> Path:
        """The temporary name it is written under (``final`` itself when ``direct``)."""
        return self.final if self.direct else self.final.with_name(self.final.name + self.part_suffix)


def check_outputs(*, inputs: Mapping[str, str | os.PathLike[str] | None],
                  outputs: Mapping[str, str | os.PathLike[str] | None],
                  examples: Mapping[str, str] | None = None, formats: Mapping[str, str] | None = None,
                  force: bool = False) -> dict[str, PlannedOutput]:
    """Check that no output is an input or another output, before anything is opened.

    Parameters
    ----------
    inputs : mapping of flag -> path or None
        Files read by the command (``{"--source": ..., "--config": ...}``); None, a URL or
        a device name that does not exist on disk is skipped.
    outputs : mapping of flag -> path or None
        Files the command writes; None entries are skipped.
    examples : mapping of flag -> file name, optional
        A file name suggested when an output is a directory (``{"--mcap": "run.mcap"}``).
    formats : mapping of flag -> format, optional
        The format each output writes, a key of :data:`FORMATS` (``{"--mcap": "mcap"}``): an
        existing, non-empty file there that is not of that format is refused unless ``force``.
    force : bool
        Replace an existing file whatever it holds (``--force``).

    Returns
    -------
    dict of flag -> PlannedOutput
        The outputs given, in order.

    Raises
    ------
    ConfigError
        Two of them are the same file (by path, symlink or hard link), an output is a
        pipe or socket, an existing file of another format (without ``force``), or a path is
        empty or too long.
    SinkError
        An output is a directory, a read-only file, or its folder does not exist.
    """
    seen: dict[tuple[object, ...], str] = {}
    for flag, path in inputs.items():
        if path is None or not os.fspath(path):
            continue
        given = Path(os.fspath(path))
        try:
            info = os.stat(given)
        except (OSError, ValueError):
            continue  # not a file on disk (a camera, a URL) or missing: the source reports it
        seen.setdefault(("inode", info.st_dev, info.st_ino), f"{flag} {str(given)!r}")
    inputs_seen = set(seen)
    planned: dict[str, PlannedOutput] = {}
    for flag, path in outputs.items():
        if path is None:
            continue
        given = check_path(path, flag=flag)
        mode = _kind(given)
        if mode is not None and stat.S_ISDIR(mode):
            example = (examples or {}).get(flag, "out" + given.suffix)
            raise SinkError(f"{flag} {str(given)!r} is a directory; pass a file path such as "
                            f"{str(given / example)!r}")
        if mode is None and not given.parent.is_dir():
            raise SinkError(f"{flag} {str(given)!r}: folder {str(given.parent)!r} does not exist; create it or pass "
                            f"a path in an existing, writable folder")
        if mode is not None and not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):
            raise ConfigError(f"{flag} {str(given)!r} is not a regular file (a pipe or socket); outputs are files: "
                              f"pass a file path")
        if mode is not None and stat.S_ISREG(mode) and not os.access(given, os.W_OK):
            # The rename would replace it (the folder is writable): respect the user's protection.
            raise SinkError(f"{flag} {str(given)!r} exists and is read-only; remove it or pass another path")
        direct = mode is not None and stat.S_ISCHR(mode)
        output = PlannedOutput(flag=flag, path=given, final=Path(os.path.realpath(given)), direct=direct)
        if not direct and _identity(check_path(output.part, flag=flag), flag=flag) in inputs_seen:
            output = dataclasses.replace(output, part_suffix=ALTERNATE_PART_SUFFIX)
        if not direct:
            check_path(output.part, flag=flag)
            for key in (_identity(given, flag=flag), _identity(output.part, flag=flag)):
                if key in seen:
                    raise ConfigError(f"{flag} {str(given)!r} is the same file as {seen[key]}; pass a different "
                                      f"output path")
                seen[key] = f"{flag} {str(given)!r}"
        form = (formats or {}).get(flag)
        if form is not None and not force and mode is not None and stat.S_ISREG(mode) and is_foreign(given, form):
            raise ConfigError(f"{flag} {str(given)!r} exists and is not {FORMATS[form][1]}: writing there would "
                              f"destroy it; pass another path, or --force to replace it")
        planned[flag] = output
    return planned


def _lock_holder(fd: int) -> str:
    """The pid holding a flock on ``fd``'s file, from /proc/locks (Linux), or a generic phrase."""
    info = os.fstat(fd)
    wanted = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
    try:
        with open("/proc/locks", encoding="ascii") as locks:
            for line in locks:
                fields = line.split()
                if len(fields) > 5 and fields[1] == "FLOCK" and fields[5] == wanted:
                    return f"pid {fields[4]}"
    except OSError:
        pass
    return "another process"


@dataclass(slots=True)
class _Held:
    output: PlannedOutput
    fd: int | None = None
    state: str = "open"


@dataclass(slots=True)
class OutputSet:
    """The reserved outputs of one command: locked ``X.part`` files to be committed or discarded.

    Use :func:`reserved_outputs`; write each output to :meth:`part` and call
    :meth:`commit` once it is complete.
    """

    held: dict[str, _Held] = field(default_factory=dict)
    #: Set once the outputs hold frames: an error after that keeps them as ``X.part`` to rescue.
    keep_on_error: bool = False
    #: flag -> test that its ``X.part`` is complete: committed even on ``KeyboardInterrupt``.
    complete_when_interrupted: dict[str, Callable[[Path], bool]] = field(default_factory=dict)

    def part(self, flag: str) -> Path:
        """Where the output of ``flag`` is written until it is committed."""
        return self.held[flag].output.part

    def commit(self, flag: str) -> None:
        """Make the output of ``flag`` durable (fsync) and rename it to its final name."""
        held = self.held[flag]
        output = held.output
        if held.state != "open" or output.direct:
            held.state = "done"
            return
        try:
            with open(output.part, "rb") as written:
                os.fsync(written.fileno())
            os.replace(output.part, output.final)
            folder = os.open(output.final.parent, os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
        except OSError as error:
            raise SinkError(f"{flag} {str(output.path)!r}: the finished file cannot be put in place "
                            f"({error.strerror}); it is left as {str(output.part)!r}") from None
        finally:
            self._release(held, "done")

    def keep_part(self, flag: str) -> None:
        """Leave the output of ``flag`` under its temporary name (it may be incomplete)."""
        self._release(self.held[flag], "kept")

    def discard(self, flag: str) -> None:
        """Remove the output of ``flag`` (nothing valid was written); its previous file stays as it was."""
        held = self.held[flag]
        if held.state == "open" and not held.output.direct and held.fd is not None:
            try:
                if os.stat(held.output.part).st_ino == os.fstat(held.fd).st_ino:
                    os.unlink(held.output.part)
            except OSError:
                pass  # already gone: nothing to remove
        self._release(held, "discarded")

    def pending(self) -> list[str]:
        """Flags whose output is neither committed, kept nor discarded."""
        return [flag for flag, held in self.held.items() if held.state == "open"]

    def user_paths(self, text: str) -> str:
        """``text`` with every temporary name replaced by the path the user gave (for messages)."""
        for held in self.held.values():
            if not held.output.direct:
                text = text.replace(str(held.output.part), str(held.output.path))
        return text

    def settle(self, error: BaseException | None, flags: Collection[str] | None = None) -> None:
        """End every pending output (of ``flags``, default all) by the rule of how the command ended.

        ``error`` None (a normal end): commit.  ``KeyboardInterrupt`` (a second Ctrl-C, which
        may cut a file short): commit what :attr:`complete_when_interrupted` finds complete,
        else keep it as ``.part``.  Any other error: keep it as ``.part`` when
        :attr:`keep_on_error` says the outputs hold frames, else discard it (the previous file
        stays).  Either error: an output still empty is discarded (nothing to keep).
        """
        for flag in self.pending():
            if flags is not None and flag not in flags:
                continue
            if error is None:
                self.commit(flag)
                continue
            complete = self.complete_when_interrupted.get(flag)
            if _is_empty(self.part(flag)):
                self.discard(flag)
            elif isinstance(error, KeyboardInterrupt) and complete is not None and complete(self.part(flag)):
                self.commit(flag)
            elif isinstance(error, KeyboardInterrupt) or self.keep_on_error:
                self.keep_part(flag)
            else:
                self.discard(flag)

    @staticmethod
    def _release(held: _Held, state: str) -> None:
        if held.fd is not None:
            os.close(held.fd)
            held.fd = None
        if held.state == "open":
            held.state = state


def _reserve(output: PlannedOutput, *, take_over_leftover: bool = False) -> int:
    """Create (or take over an empty) ``output.part`` and lock it; return the locked descriptor.

    With ``take_over_leftover`` a killed run's non-empty ``X.part`` is emptied and taken over
    (once locked, so never one that a live run is writing).
    """
    for _ in range(3):
        try:
            fd = os.open(output.part, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
            created = True
        except FileExistsError:
            fd = os.open(output.part, os.O_WRONLY | os.O_CLOEXEC)
            created = False
        except OSError as error:
            raise SinkError(f"{output.flag} {str(output.path)!r}: folder {str(output.final.parent)!r} is not writable "
                            f"({error.strerror}); pass a path in a writable folder") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(fd)
            os.close(fd)
            raise SinkError(f"{output.flag} {str(output.path)!r} is being written by another run ({holder}); wait "
                            f"for it to end or pass another path") from None
        try:
            same = os.stat(output.part).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the previous holder removed it between our open and our lock: try again
            os.close(fd)
            continue
        if not created and os.fstat(fd).st_size > 0 and take_over_leftover:
            os.ftruncate(fd, 0)
        elif not created and os.fstat(fd).st_size > 0:
            os.close(fd)
            raise SinkError(f"{output.flag} {str(output.path)!r}: {str(output.part)!r} is left from an interrupted "
                            f"run and may hold its only copy; rescue it (oralstream recover FILE.part --out FILE "
                            f"for an .mcap) or delete it, then run again")
        return fd
    raise SinkError(f"{output.flag} {str(output.path)!r}: another run keeps replacing {str(output.part)!r}; wait "
                    f"for it to end or pass another path")


def _is_empty(path: Path) -> bool:
    try:
        return os.stat(path).st_size == 0
    except OSError:
        return False


def reserve_outputs(planned: Mapping[str, PlannedOutput], *, take_over_leftovers: bool = False) -> OutputSet:
    """Reserve and lock every output of ``planned`` (``X.part``); on a failure release those already taken.

    ``take_over_leftovers`` replaces a killed run's ``X.part`` instead of refusing it: for
    outputs that are regenerated from inputs that are still there (``oralstream batch``),
    where it is not the only copy of anything.

    The caller ends each with :meth:`OutputSet.settle` (or commit / keep_part / discard);
    :func:`reserved_outputs` does that on leaving its block.

    Raises
    ------
    SinkError
        A folder is not writable, another run holds an output (naming its pid), or a
        killed run's ``X.part`` is in the way.
    """
    outputs = OutputSet()
    try:
        for flag, output in planned.items():
            outputs.held[flag] = _Held(output=output, fd=None if output.direct else
                                       _reserve(output, take_over_leftover=take_over_leftovers))
    except BaseException:
        for flag in outputs.pending():
            outputs.discard(flag)
        raise
    return outputs


@contextmanager
def reserved_outputs(planned: Mapping[str, PlannedOutput], *,
                     take_over_leftovers: bool = False) -> Iterator[OutputSet]:
    """Reserve and lock every output (:func:`reserve_outputs`); on leaving, settle each by how the block ended.

    Leaving normally commits what is still open; leaving with an exception applies
    :meth:`OutputSet.settle`'s rule: a failed start leaves the previous files untouched,
    outputs that hold frames stay under their ``.part`` name to rescue.
    """
    outputs = reserve_outputs(planned, take_over_leftovers=take_over_leftovers)
    try:
        yield outputs
    except BaseException as error:
        outputs.settle(error)
        raise
    outputs.settle(None)


def write_text_output(path: str | os.PathLike[str], text: str, *, flag: str, take_over_leftover: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` through ``path.part``, locked, renamed when complete.

    A reader sees the old file or the new one, never a part of either; ``flag`` names the
    output in messages; ``take_over_leftover`` as for :func:`reserve_outputs`.
    """
    planned = check_outputs(inputs={}, outputs={flag: path})
    with reserved_outputs(planned, take_over_leftovers=take_over_leftover) as reserved:
        reserved.part(flag).write_text(text, encoding="utf-8")


@contextmanager
def locked_folder(folder: str | os.PathLike[str], *, flag: str) -> Iterator[None]:
    """Hold an advisory lock (``fcntl.flock``) on ``folder`` itself while the block runs.

    For a command that owns a whole output folder (``oralstream batch --out DIR``): a second
    one on the same folder stops at once, naming the pid that holds it.

    Raises
    ------
    SinkError
        Another process holds the folder, or it cannot be opened.
    """
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as error:
        raise SinkError(f"{flag} {str(folder)!r} cannot be opened as a folder ({error.strerror}); pass a writable "
                        f"folder") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SinkError(f"{flag} {str(folder)!r} is being written by another run ({_lock_holder(fd)}); wait "
                            f"for it to end or pass another folder") from None
        yield
    finally:
        os.close(fd)
