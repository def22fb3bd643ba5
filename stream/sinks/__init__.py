"""The sinks at the end of the pipeline, built from the ``[sinks]`` configuration.

:func:`open_sinks` checks every output path before the first frame, so a typo fails
in one line instead of after a long run.  Each sink encodes and writes on its own
background thread (:mod:`stream.sinks.writer`; the Rerun sink's hands the frames to its
child process, :mod:`stream.sinks.rerun_child`) behind a bounded queue: for a file or a
replay a full queue makes the pipeline wait, for a live source it drops the frame and
counts it.  A failing sink reports once through ``log`` and stops while the others go on.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from urllib.parse import quote

from stream.config import AppConfig, SinkConfig
from stream.errors import ConfigError, SinkError
from stream.stage import Sink

#: Rerun's default ports for the gRPC log server and the web viewer.
GRPC_PORT = 9876
WEB_VIEWER_PORT = 9090

# Rerun reads RUST_LOG when it is first imported (by stream.sinks.rerun_child, in the Rerun
# sink's child process, which inherits this environment): keep its notice, once per .rrd,
# that a file without a footer seeks slower off stderr (the sink leaves the footer out on
# purpose), and nothing else.
os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")


@dataclass(frozen=True, slots=True)
class RerunTargets:
    """Where the Rerun data goes; any combination of the first four.

    Attributes
    ----------
    rrd : str or None
        Save to this .rrd file.
    connect : str or None
        Stream to a running viewer at this URL.
    serve_bind : str or None
        Host a web viewer and its gRPC server on this address.
    spawn : bool
        Start the desktop viewer.
    rrd_is_default : bool
        ``rrd`` was chosen because no display exists and nothing else was asked for.
    """

    rrd: str | None = None
    connect: str | None = None
    serve_bind: str | None = None
    spawn: bool = False
    rrd_is_default: bool = False


def choose_targets(sinks: SinkConfig, *, environ: Mapping[str, str], now: datetime,
                   cwd: Path) -> RerunTargets | None:
    """Decide where Rerun data goes; None means no Rerun sink at all.

    ``--rrd``, ``--connect`` and ``--serve`` are honoured together.  With none of them a
    desktop viewer is spawned when a display exists (``$DISPLAY`` or
    ``$WAYLAND_DISPLAY``); without a display, spawning would block ~11 s and then drop
    everything, so the data is saved to ``oralstream-YYYYmmdd-HHMMSS.rrd`` in ``cwd``.
    ``--headless`` spawns and serves nothing.
    """
    if sinks.headless and sinks.serve:
        raise ConfigError("--serve starts a web viewer and --headless asks for no viewer; drop one of them")
    if sinks.rrd or sinks.connect or sinks.serve:
        return RerunTargets(rrd=sinks.rrd, connect=sinks.connect, serve_bind=sinks.bind if sinks.serve else None)
    if sinks.headless:
        return None
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return RerunTargets(spawn=True)
    return RerunTargets(rrd=str(cwd / f"oralstream-{now:%Y%m%d-%H%M%S}.rrd"), rrd_is_default=True)


def is_loopback(address: str) -> bool:
    """True when ``address`` (an IP or ``localhost``) is reachable from this machine only."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def grpc_url(bind: str) -> str:
    """URL of the Rerun gRPC log server bound to ``bind``."""
    host = f"[{bind}]" if ":" in bind else bind
    return f"rerun+http://{host}:{GRPC_PORT}/proxy"


def web_viewer_url(bind: str) -> str:
    """URL a browser opens to see the served viewer bound to ``bind``."""
    host = f"[{bind}]" if ":" in bind else bind
    return f"http://{host}:{WEB_VIEWER_PORT}/?url={quote(grpc_url(bind), safe='')}"


def check_output_path(path: str | Path, *, flag: str, suffix: str) -> Path:
    """Fail now, in one line, if ``path`` cannot be created or overwritten as a file.

    Parameters
    ----------
    path : str or Path
        Where the sink will write.
    flag : str
        The option that named it (``"--mcap"``), quoted in the message.
    suffix : str
        The file's usual extension (``".mcap"``), used in the suggested fix.

    Raises
    ------
    SinkError
        ``path`` is a directory, its folder does not exist or is not writable, or the
        file exists and is read-only.
    """
    target = Path(path)
    folder = target.parent
    if target.is_dir():
        raise SinkError(f"{flag} {str(target)!r} is a directory; pass a file path such as "
                        f"{str(target / ('run' + suffix))!r}")
    if not folder.is_dir():
        raise SinkError(f"{flag} {str(target)!r}: folder {str(folder)!r} does not exist; create it or pass a path "
                        f"in an existing folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise SinkError(f"{flag} {str(target)!r}: folder {str(folder)!r} is not writable; pass a path in a "
                        f"writable folder")
    if target.exists() and not os.access(target, os.W_OK):
        raise SinkError(f"{flag} {str(target)!r} exists and is read-only; remove it or pass another path")
    return target


def open_sinks(config: AppConfig, *, log: Callable[[str], None], live: bool = False) -> list[Sink]:
    """Build the sinks ``config.sinks`` asks for, after checking all their paths.

    ``live`` is the source's: sinks of a live source drop (and count) frames their queue
    has no room for; otherwise ``write`` waits, and no frame is lost.  Returns ``[]``
    when nothing is asked for and ``--headless`` rules out a viewer.  Sinks built before
    a failing one are closed before the error propagates.
    """
    settings = config.sinks
    if settings.mcap:
        check_output_path(settings.mcap, flag="--mcap", suffix=".mcap")
    targets = choose_targets(settings, environ=os.environ, now=datetime.now(), cwd=Path.cwd())
    if targets is not None and targets.rrd:
        check_output_path(targets.rrd, flag="--rrd", suffix=".rrd")

    sinks: list[Sink] = []
    try:
        # Imported here: each pulls a heavy library (the JPEG cache the protobuf schemas, the
        # MCAP sink mcap; the Rerun sink starts its child process, ~1 s to import rerun) that
        # a run without sinks never needs.
        from stream.sinks.jpeg import JpegCache

        jpeg = JpegCache(quality=settings.jpeg_quality)
        if settings.mcap:
            from stream.sinks.mcap_sink import McapSink

            sinks.append(McapSink(settings.mcap, log=log, jpeg_quality=settings.jpeg_quality, drop_when_full=live,
                                  jpeg=jpeg))
        if targets is not None:
            from stream.sinks.rerun_sink import RerunSink

            sinks.append(RerunSink(targets, config=config, log=log, drop_when_full=live, jpeg=jpeg))
    except SinkError:
        for sink in sinks:
            sink.close()
        raise
    return sinks
