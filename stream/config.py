"""The one configuration object of a run, loaded from TOML and overridden by flags.

Every stage has its own typed dataclass; :class:`AppConfig` gathers them, one TOML
table per stage::

    [source]    width = 640  height = 480  fps = 30
    [pipeline]  pace = "asap"  max_frames = 100
    [sfs]       model = "near-light"  integrator = "dct"  work_size = "auto"  (or "full", [320, 240])
    [sfs.preprocess]  highlight_window = 15
    [sfs.camera]      hfov_deg = 90  gamma = 2.2
    [nav]       gate_chi2 = 13.8
    [sinks]     mcap = "run.mcap"  rrd = "run.rrd"

Unknown keys, wrong types and out-of-range values are rejected before the first frame
with a :class:`stream.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nav.config import NavConfig
from sfs.config import SFSConfig
from stream.errors import ConfigError

PACES = ("realtime", "asap")


@dataclass(frozen=True, slots=True)
class SourceConfig:
    """How to open the frame source.

    Attributes
    ----------
    width, height, fps : int, int, float or None
        Requested capture format for live cameras (ignored for files).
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
            if value is not None and (not isinstance(value, int) or value <= 0):
                raise ConfigError(f"source.{name} must be a positive integer, got {value!r}")
        if self.fps is not None and not (0.0 < self.fps <= 1000.0):
            raise ConfigError(f"source.fps must be in (0, 1000], got {self.fps!r}")
        if not self.stall_timeout_s > 0.0:
            raise ConfigError(f"source.stall_timeout_s must be > 0, got {self.stall_timeout_s!r}")
        if not self.reopen_backoff_s > 0.0:
            raise ConfigError(f"source.reopen_backoff_s must be > 0, got {self.reopen_backoff_s!r}")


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
        Frames buffered between the capture thread and the loop (files never drop, so
        the reader blocks when it is full; live sources keep only the newest).
    """

    pace: str = "realtime"
    max_frames: int | None = None
    queue_size: int = 4

    def __post_init__(self) -> None:
        if self.pace not in PACES:
            raise ConfigError(f"pipeline.pace must be one of {', '.join(PACES)}; got {self.pace!r}")
        if self.max_frames is not None and (not isinstance(self.max_frames, int) or self.max_frames <= 0):
            raise ConfigError(f"pipeline.max_frames must be a positive integer, got {self.max_frames!r}")
        if not isinstance(self.queue_size, int) or self.queue_size < 1:
            raise ConfigError(f"pipeline.queue_size must be an integer >= 1, got {self.queue_size!r}")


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
        Quality of the camera image stored as JPEG.
    rrd_segment_minutes : float
        Minutes of media each .rrd file holds before the next one starts (``run.001.rrd``, ...;
        one recording, one timeline); 0 keeps one file.  Each file's footer index is held in
        memory until the file closes, so segments keep a long run's memory flat.
    """

    mcap: str | None = None
    rrd: str | None = None
    connect: str | None = None
    serve: bool = False
    bind: str = "127.0.0.1"
    headless: bool = False
    jpeg_quality: int = 90
    rrd_segment_minutes: float = 10.0

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"sinks.jpeg_quality must be in [1, 100], got {self.jpeg_quality!r}")
        if not (math.isfinite(self.rrd_segment_minutes) and self.rrd_segment_minutes >= 0):
            raise ConfigError(f"sinks.rrd_segment_minutes must be >= 0 (0: one .rrd file), got "
                              f"{self.rrd_segment_minutes!r}")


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
        raise ConfigError(f"{prefix or cls.__name__}: {exc}") from exc


def load_config(path: str | Path | None = None, overrides: dict[str, dict[str, Any]] | None = None) -> AppConfig:
    """Load ``path`` (TOML) if given, then apply ``overrides`` ({table: {key: value}}).

    ``overrides`` use the same nesting as the file, e.g. ``{"sfs": {"model": "paper"}}``
    or ``{"sfs": {"camera": {"gamma": 2.2}}}``; they win over the file.
    """
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(f"config file {str(p)!r} does not exist; pass an existing .toml file") from None
        except IsADirectoryError:
            raise ConfigError(f"config file {str(p)!r} is a directory; pass a .toml file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {str(p)!r} cannot be read ({exc}); pass a readable UTF-8 .toml file") \
                from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
    if overrides:
        data = _merge(data, overrides)
    return build_dataclass(AppConfig, data)


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged
