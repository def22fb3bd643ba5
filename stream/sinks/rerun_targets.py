"""Where the Rerun data goes: :func:`choose_targets`, the one place that decides, and the viewer URLs.

Apart from :mod:`stream.sinks` (which re-exports these names) so that the Rerun sink and its
child import it without importing the package that imports them: no import cycle.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from stream.errors import ConfigError

if TYPE_CHECKING:  # the Rerun child imports this package: stream.config would import sfs
    from stream.config import SinkConfig

#: Rerun's default ports for the gRPC log server and the web viewer.
GRPC_PORT = 9876
WEB_VIEWER_PORT = 9090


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
