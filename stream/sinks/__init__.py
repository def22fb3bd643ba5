"""The sinks at the end of the pipeline, built from the ``[sinks]`` configuration.

:func:`open_sinks` checks every output path before the first frame, so a typo fails
in one line instead of after a long run.  Each sink encodes and writes on its own
background thread (:mod:`stream.sinks.writer`; the Rerun sink's hands the frames to its
child process, :mod:`stream.sinks.rerun_child`) behind a bounded queue: for a file or a
replay a full queue makes the pipeline wait, for a live source it drops the frame and
counts it.  A failing sink reports once through ``log`` and stops while the others go on.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from stream.errors import SinkError
from stream.sinks.rerun_targets import (
    GRPC_PORT,
    WEB_VIEWER_PORT,
    RerunTargets,
    choose_targets,
    grpc_url,
    is_loopback,
    web_viewer_url,
)

if TYPE_CHECKING:
    # Not imported at run time: the Rerun child's spool (stream.sinks.rerun_spool) starts only once this
    # package is imported, so it imports nothing heavy (stream.stage would import numpy), and stream.config
    # imports sfs.
    from stream.config import AppConfig
    from stream.stage import Sink

__all__ = ["GRPC_PORT", "WEB_VIEWER_PORT", "RerunTargets", "check_output_path", "choose_targets", "grpc_url",
           "is_loopback", "open_sinks", "web_viewer_url"]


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


def open_sinks(config: AppConfig, *, log: Callable[[str], None], live: bool = False,
               info: Callable[[str], None] | None = None) -> list[Sink]:
    """Build the sinks ``config.sinks`` asks for, after checking all their paths.

    ``live`` is the source's: sinks of a live source drop (and count) frames their queue
    has no room for; otherwise ``write`` waits, and no frame is lost.  Returns ``[]``
    when nothing is asked for and ``--headless`` rules out a viewer.  ``info`` receives the
    notices that are no problem (where the Rerun data goes; ``log`` when None).  Sinks built before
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

        jpeg = JpegCache(quality=settings.jpeg_quality, use_camera_jpeg=settings.camera_jpeg == "source")
        if settings.mcap:
            from stream.sinks.mcap_sink import McapSink

            sinks.append(McapSink(settings.mcap, log=log, jpeg_quality=settings.jpeg_quality, drop_when_full=live,
                                  jpeg=jpeg))
        if targets is not None:
            from stream.sinks.rerun_sink import RerunSink

            sinks.append(RerunSink(targets, config=config, log=log, drop_when_full=live, jpeg=jpeg,
                                   info=log if info is None else info))
    except SinkError:
        for sink in sinks:
            sink.close()
        raise
    return sinks
