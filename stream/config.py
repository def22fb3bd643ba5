"""The one configuration object of a run, loaded from TOML and overridden by flags.

Every stage has its own typed dataclass; :class:`AppConfig` gathers them, one TOML
table per stage::

    [source]    width = 640  height = 480  fps = 30
    [pipeline]  pace = "asap"  max_frames = 100
    [sfs]       model = "near-light"  integrator = "dct"  work_size = "auto"  (or "full", [320, 240])
    [sfs.preprocess]  highlight_window_f = 0.125
    [sfs.camera]      hfov_deg = 90  gamma = 2.2
    [nav]       gate_chi2 = 13.8
    [sinks]     mcap = "run.mcap"  rrd = "run.rrd"  command_out = ["udp://127.0.0.1:9870"]

Unknown keys, wrong types and out-of-range values are rejected before the first frame
with a :class:`stream.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from nav.config import NavConfig
from sfs.config import SFSConfig
from stream.errors import ConfigError
from stream.paths import check_path, read_input

PACES = ("realtime", "asap")
#: Largest capture width or height a camera is asked for (8K is 7680).
MAX_CAPTURE_SIDE = 16384
#: Longest stall timeout or reopen back-off, in seconds.
MAX_WAIT_S = 3600.0
#: Most frames buffered between the reader and the loop.
MAX_QUEUE_SIZE = 1024
#: Deepest nesting of arrays and tables in a config file; ours is 3 deep.  Python's
#: TOML parser recurses once per level, so 100,000 levels would be a RecursionError.
MAX_TOML_DEPTH = 32
#: Largest config file read, in bytes: the README's full example is under 4 KiB.
MAX_CONFIG_BYTES = 1 << 20
#: Frame rates a source may have, in frames per second (``SourceConfig.fps``, a video container's own):
#: at most 1000 (no endoscope is faster), and at least one frame in 1000 s (a time-lapse): below that
#: a frame's timestamp in integer nanoseconds overflows (``--fps 1e-300``: inf at frame 1, a traceback)
#: or leaves the 64-bit range of an MCAP log time within a few frames (``1e-9``: 31 years a frame).
FPS_RANGE = (1e-3, 1000.0)
# An address written as four dotted numbers, which must then be a valid IPv4 address.
_DOTTED = re.compile(r"[\d.]+")


@dataclass(frozen=True, slots=True)
class SourceConfig:
    """How to open the frame source.

    Attributes
    ----------
    width, height, fps : int, int, float or None
        Requested capture format for live cameras (ignored for files); ``fps`` within
        :data:`FPS_RANGE`, also the rate of an image folder and the fallback of a video without one.
    stall_timeout_s : float
        A live camera that delivers no new frame for this long is reopened.
    reopen_backoff_s : float
        First delay between reopen attempts; doubles up to 8x.
    """

    width: int | None = None
    height: int | None = None
    fps: float | None = None
    stall_timeout_s: float = 2.0
    reopen_backoff_s: float = 0.25

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or not 0 < value <= MAX_CAPTURE_SIDE):
                raise ConfigError(f"source.{name} must be an integer in [1, {MAX_CAPTURE_SIDE}], got {value!r}")
        if self.fps is not None and not (FPS_RANGE[0] <= self.fps <= FPS_RANGE[1]):
            raise ConfigError(f"source.fps must be in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}] frames per second, got "
                              f"{self.fps!r}")
        if not 0.0 < self.stall_timeout_s <= MAX_WAIT_S:
            raise ConfigError(f"source.stall_timeout_s must be in (0, {MAX_WAIT_S:g}] seconds, got "
                              f"{self.stall_timeout_s!r}")
        if not 0.0 < self.reopen_backoff_s <= MAX_WAIT_S:
            raise ConfigError(f"source.reopen_backoff_s must be in (0, {MAX_WAIT_S:g}] seconds, got "
                              f"{self.reopen_backoff_s!r}")


#: ``PipelineConfig.sfs_worker``: when the SFS stage runs in its worker process.
SFS_WORKER_MODES = ("asap", "always", "never")


@dataclass(frozen=True, slots=True)
class PipelineConfig:
    """Pacing and bounds of the pipeline loop.

    Attributes
    ----------
    pace : str
        ``"realtime"`` plays a file at its frame rate; ``"asap"`` runs as fast as possible.
        Live cameras always run in real time.
    max_frames : int or None
        Stop after this many processed frames.
    queue_size : int
        Frames buffered between the capture thread and the loop when no frame may be
        dropped (the reader blocks when it is full); a source played live keeps only the newest.
    no_drop : bool
        With ``pace = "realtime"`` on a file: keep every frame, letting latency grow when
        processing falls behind.  By default such a file plays like a live camera: frames
        are released at their media time and, when the loop is still busy, the newest one
        wins and the others are counted as dropped.  ``"asap"`` never drops either way.
    sfs_worker : str
        Where the default SFS stage runs: ``"asap"`` (the default) in a worker process
        (:mod:`stream.sfs_worker`) at pace ``"asap"`` and in the pipeline's own process at
        ``"realtime"``; ``"always"`` in the worker; ``"never"`` in the pipeline's process.  The
        worker computes one frame's depth while the previous frame goes through navigation and
        the sinks, which raises throughput when frames wait (asap) and a core is free (1.14-1.43x
        on the shared 2-core machine at load 2-4, 0.84-0.97x at load 5-8, for ~1-3 ms of CPU a
        640x480 frame more: docs/performance.md, round 6), but only adds the hand-over to each
        frame's latency when none waits (a camera being kept up with).  The results are the same.
    read_after_command : bool
        With a file played like a camera (``pace = "realtime"`` without ``no_drop``): the capture
        thread decodes the next frame once the loop has sent the current frame's command and handed
        it to the sinks, instead of at once when it released the current one, so the decode (its
        CPU, and the interpreter lock for its Python part) stays out of that frame's capture to
        command path; it starts at the latest a margin before the next frame is due
        (:data:`stream.pipeline.READ_MARGIN_MS`, longer when reads are slow), so a slow frame does not
        make the next one late.  True by default
        (docs/performance.md, round 16); a camera's frames come when the camera delivers them, and
        ``"asap"`` or ``no_drop`` read ahead as before.  The frames and results are the same.
    """

    pace: str = "realtime"
    max_frames: int | None = None
    queue_size: int = 4
    no_drop: bool = False
    sfs_worker: str = "asap"
    read_after_command: bool = True

    def __post_init__(self) -> None:
        if self.pace not in PACES:
            raise ConfigError(f"pipeline.pace must be one of {', '.join(PACES)}; got {self.pace!r}")
        if self.max_frames is not None and (not isinstance(self.max_frames, int) or self.max_frames <= 0):
            raise ConfigError(f"pipeline.max_frames must be a positive integer, got {self.max_frames!r}")
        if not isinstance(self.queue_size, int) or not 1 <= self.queue_size <= MAX_QUEUE_SIZE:
            raise ConfigError(f"pipeline.queue_size must be an integer in [1, {MAX_QUEUE_SIZE}], got "
                              f"{self.queue_size!r}")
        if self.sfs_worker not in SFS_WORKER_MODES:
            raise ConfigError(f"pipeline.sfs_worker must be one of {', '.join(SFS_WORKER_MODES)}; got "
                              f"{self.sfs_worker!r}")

    @property
    def uses_sfs_worker(self) -> bool:
        """Whether the default SFS stage runs in the worker process (see ``sfs_worker``)."""
        return self.sfs_worker == "always" or (self.sfs_worker == "asap" and self.pace == "asap")


#: ``SinkConfig.camera_jpeg``: store the camera's own JPEG where there is one, or always encode.
CAMERA_JPEG_MODES = ("source", "encode")


#: The segment lengths ``SinkConfig.rrd_segment_minutes`` accepts besides 0: from 0.6 ms of media
#: (a length in integer nanoseconds that does not round to 0, "one file") to 1e8 minutes, whose
#: nanoseconds fit in 64 bits (1e308 overflowed the sink's conversion to nanoseconds: a traceback).
RRD_SEGMENT_MINUTES_RANGE = (1e-5, 1e8)


@dataclass(frozen=True, slots=True)
class SinkConfig:
    """Where results go.

    Attributes
    ----------
    mcap : str or None
        Path of the MCAP file to write.
    rrd : str or None
        Path of a Rerun .rrd file to save.
    connect : str or None
        URL of a running Rerun viewer to stream to.
    serve : bool
        Serve a Rerun web viewer (bound to ``bind``).
    bind : str
        Address the web viewer binds; loopback unless the user says otherwise.
    headless : bool
        No viewer at all (Rerun logs only to ``rrd`` / ``connect`` if given).
    jpeg_quality : int
        Quality of the camera image stored as JPEG, where it is encoded (see ``camera_jpeg``).
    camera_jpeg : str
        ``"source"`` (default): a frame that arrives as a JPEG (an MJPG video or camera, a replayed
        recording) is stored as those very bytes, with no second generation of loss and no
        encoding time; other frames are encoded at ``jpeg_quality``.  ``"encode"``: every frame is
        encoded at ``jpeg_quality``, e.g. to store less than a camera's large JPEGs take.
    command_out : tuple of str
        Where each frame's steering command is sent as it is computed, e.g.
        ``("udp://127.0.0.1:9870",)`` (:mod:`stream.sinks.command_sink`); checked and
        resolved before the first frame.
    rrd_segment_minutes : float
        Minutes of media each .rrd file holds before the next one starts (``run.001.rrd``, ...;
        one recording, one timeline); 0 keeps one file; otherwise within
        :data:`RRD_SEGMENT_MINUTES_RANGE`.  Each file's footer index is held in
        memory until the file closes, so segments keep a long run's memory flat.
    force : bool
        Replace an existing ``mcap`` / ``rrd`` (and the CLI's ``--stats-json``) file even when it
        is not of that format; without it such a file is refused before anything opens
        (:func:`stream.outputs.check_outputs`).  A file of the output's own format is replaced
        either way, by a complete new one at the end of the run.
    """

    mcap: str | None = None
    rrd: str | None = None
    connect: str | None = None
    serve: bool = False
    bind: str = "127.0.0.1"
    headless: bool = False
    jpeg_quality: int = 90
    camera_jpeg: str = "source"
    command_out: tuple[str, ...] = ()
    rrd_segment_minutes: float = 10.0
    force: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"sinks.jpeg_quality must be in [1, 100], got {self.jpeg_quality!r}")
        if self.camera_jpeg not in CAMERA_JPEG_MODES:
            raise ConfigError(f"sinks.camera_jpeg must be one of {', '.join(map(repr, CAMERA_JPEG_MODES))}, got "
                              f"{self.camera_jpeg!r}")
        repeated = sorted({url for url in self.command_out if self.command_out.count(url) > 1})
        if repeated:
            raise ConfigError(f"sinks.command_out names {repeated[0]!r} twice; give each destination once")
        minutes = self.rrd_segment_minutes
        if not (minutes == 0 or RRD_SEGMENT_MINUTES_RANGE[0] <= minutes <= RRD_SEGMENT_MINUTES_RANGE[1]):
            raise ConfigError(f"sinks.rrd_segment_minutes must be 0 (one .rrd file) or in "
                              f"[{RRD_SEGMENT_MINUTES_RANGE[0]:g}, {RRD_SEGMENT_MINUTES_RANGE[1]:g}] minutes, got "
                              f"{minutes!r}")
        if self.connect is not None:
            _check_url(self.connect)
        if _DOTTED.fullmatch(self.bind):
            try:
                ipaddress.ip_address(self.bind)
            except ValueError:
                raise ConfigError(f"--bind {self.bind!r} is not an IP address; pass one such as 127.0.0.1 (this "
                                  f"machine only) or 0.0.0.0 (every network)") from None


def _check_url(url: str) -> None:
    """Fail in one line on a ``--connect`` URL that has no host or a port outside 1..65535."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as error:
        raise ConfigError(f"--connect {url!r} is not a valid URL ({error}); pass one such as "
                          f"rerun+http://127.0.0.1:9876/proxy") from None
    if not parts.scheme or not parts.hostname or (port is not None and not 1 <= port <= 65535):
        raise ConfigError(f"--connect {url!r} needs a scheme, a host and a port in 1..65535; pass one such as "
                          f"rerun+http://127.0.0.1:9876/proxy")


@dataclass(frozen=True, slots=True)
class AppConfig:
    """All configuration of one run; one attribute (one TOML table) per stage."""

    source: SourceConfig = field(default_factory=SourceConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    sfs: SFSConfig = field(default_factory=SFSConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    sinks: SinkConfig = field(default_factory=SinkConfig)


def _coerce(value: Any, annotation: Any, key: str) -> Any:
    """Check ``value`` against a field's type and convert TOML lists to tuples."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(annotation)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(value, option, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: unexpected value {value!r}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], key) for v in value)
        if len(args) != len(value):
            raise ConfigError(f"{key} must have {len(args)} elements, got {value!r}")
        return tuple(_coerce(v, a, key) for v, a in zip(value, args, strict=True))
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise ConfigError(f"[{key}] must be a table, got {value!r}")
        return build_dataclass(annotation, value, prefix=key)
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported setting type {annotation!r}")


def build_dataclass(cls: type, values: dict[str, Any], *, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a (TOML) mapping, rejecting unknown keys.

    Nested dataclass fields take nested tables.  Validation errors raised by the
    dataclass itself (any ``ValueError``) are re-raised as :class:`ConfigError`.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        where = f"[{prefix}]" if prefix else "the top level"
        raise ConfigError(
            f"unknown key {unknown[0]!r} in {where}; known keys: {', '.join(sorted(names))}"
        )
    kwargs = {
        name: _coerce(value, hints[name], f"{prefix}.{name}" if prefix else name)
        for name, value in values.items()
    }
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:
        message = str(exc)
        first = message.split(" ", 1)[0]
        parent, _, last = prefix.rpartition(".")
        if prefix and first in names:
            # "highlight_k must be ..." of [sfs.preprocess] becomes "sfs.preprocess.highlight_k must be ...",
            # the key as the user wrote it.
            raise ConfigError(f"{prefix}.{message}") from exc
        if prefix and (first == last or first.startswith(f"{last}.")):
            # A table that names itself ("flat_field.coefficients must ...") gets its parents' keys in front.
            raise ConfigError(f"{parent}.{message}" if parent else message) from exc
        raise ConfigError(f"{prefix or cls.__name__}: {message}") from exc


def load_config(path: str | Path | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> AppConfig:
    """Load ``path`` (TOML) if given, then apply ``overrides`` ({table: {key: value}}).

    ``overrides`` use the same nesting as the file, e.g. ``{"sfs": {"model": "paper"}}``
    or ``{"sfs": {"camera": {"gamma": 2.2}}}``; they win over the file.
    """
    data: dict[str, Any] = {}
    if path is not None:
        p = check_path(path, flag="--config")
        try:
            # utf-8-sig: a byte-order mark, as some Windows editors write, is not a TOML statement.
            text = read_input(p, what="config file", fix="pass a .toml file", limit=MAX_CONFIG_BYTES
                              ).decode("utf-8-sig")
        except FileNotFoundError:
            raise ConfigError(f"config file {str(p)!r} does not exist; pass an existing .toml file") from None
        except IsADirectoryError:
            raise ConfigError(f"config file {str(p)!r} is a directory; pass a .toml file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {str(p)!r} cannot be read ({exc}); pass a readable UTF-8 .toml file") \
                from None
        depth = _nesting_depth(text)
        if depth > MAX_TOML_DEPTH:
            raise ConfigError(f"config file {str(p)!r} nests arrays or tables {depth} deep, over the limit of "
                              f"{MAX_TOML_DEPTH}; pass a settings file like the one in the README")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
        except RecursionError:  # nesting the count above missed (it skips strings roughly)
            raise ConfigError(f"config file {str(p)!r} nests too deep to read; pass a settings file like the one "
                              f"in the README") from None
    if overrides:
        data = _merge(data, overrides)
    return build_dataclass(AppConfig, data)


def _nesting_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in ``text`` outside strings and comments (an upper bound).

    Brackets inside strings are skipped roughly (quotes toggle a string state), so the
    count can only err high for odd strings; any real settings file is far below the limit.
    """
    depth = deepest = 0
    quote: str | None = None
    comment = False
    for character in text:
        if comment:
            comment = character != "\n"
        elif quote is not None:
            if character == quote or character == "\n":
                quote = None
        elif character in "\"'":
            quote = character
        elif character == "#":
            comment = True
        elif character in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif character in "]}":
            depth = max(0, depth - 1)
    return deepest


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged
