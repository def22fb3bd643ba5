"""Open any frame source from what the user gave to ``--source``.

The kind of source is decided here and nowhere else:

====================================================  ==========================================
``--source``                                          source
====================================================  ==========================================
``v4l2:N``, ``/dev/videoN``, ``/dev/v4l/by-id/...``   live camera (:class:`V4L2Source`)
``recording.mcap``                                    replay of ``/camera/image`` (``McapSource``)
a directory                                           its images, natural order (:class:`ImageSequenceSource`)
``image.png`` (``.jpg``, ``.bmp``, ``.tif``)          one frame (:class:`ImageSequenceSource`)
``video.mp4`` (``.avi``, ``.mkv``, ``.mov``, ...)     video file (:class:`VideoFileSource`)
====================================================  ==========================================

Every source reads its first frame when it is opened, so a bad source fails here,
before the pipeline starts, with one line saying what was given, what is wrong and
what to do.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from pathlib import Path

from stream.config import SourceConfig
from stream.errors import NoFramesError, SourceError, SourceNotFoundError
from stream.paths import utf8_path
from stream.sources.images import DEFAULT_IMAGE_FPS, IMAGE_SUFFIXES, ImageSequenceSource, list_images
from stream.sources.v4l2 import V4L2Source
from stream.sources.video import VideoFileSource
from stream.stage import Source

__all__ = ["VIDEO_SUFFIXES", "ImageSequenceSource", "V4L2Source", "VideoFileSource", "open_source"]

#: File name endings (lower case) opened as video files with OpenCV.
VIDEO_SUFFIXES = frozenset({".mp4", ".m4v", ".avi", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".ts", ".wmv",
                            ".flv", ".3gp", ".ogv", ".mjpeg", ".mjpg"})

_V4L2_INDEX = re.compile(r"v4l2:(\d+)")
_LOG = logging.getLogger(__name__)


def open_source(uri: str, config: SourceConfig, *,
                log: Callable[[str], None] = _LOG.warning) -> Source:
    """Open the frame source named by ``uri``.

    Parameters
    ----------
    uri : str
        A video or image file, a folder of images, a ``.mcap`` recording, a V4L2
        device path, or ``v4l2:N`` for ``/dev/videoN``.
    config : SourceConfig
        Requested camera format, image-folder rate and stall handling.
    log : callable
        Receives one-line warnings from the source (the CLI prints them to stderr).

    Returns
    -------
    Source
        Opened, with its first frame already read.

    Raises
    ------
    SourceNotFoundError
        The path or device does not exist.
    NoFramesError
        The source opened but not a single frame could be read.
    SourceError
        Anything else that makes the source unusable (not a video, unknown kind, ...).
    """
    if uri.startswith("v4l2:"):
        match = _V4L2_INDEX.fullmatch(uri)
        if match is None:
            raise SourceError(f"camera source {uri!r} is malformed; write v4l2:N for /dev/videoN, e.g. v4l2:0")
        device_path = Path(f"/dev/video{match.group(1)}")
        if not device_path.exists():
            raise SourceNotFoundError(f"camera {uri!r} does not exist ({device_path} is missing); list cameras "
                                      "with 'ls /dev/video*' or 'v4l2-ctl --list-devices'")
        return V4L2Source(int(match.group(1)), uri=uri, config=config, log=log)
    # Checked before the first stat: a name too long for the file system, or bytes that are not
    # UTF-8, would otherwise crash the stat (a traceback) or OpenCV (a segfault).
    utf8_path(uri, flag="--source")
    path = Path(uri)
    if uri == "-" or uri.startswith(("/dev/stdin", "/dev/fd/", "/proc/self/fd/")) or path.is_fifo() \
            or path.is_socket():
        raise SourceError(f"source {uri!r} is stdin or a pipe, which is not supported (OpenCV needs a file it can "
                          "seek): pass a video "
                          "file, an image, a folder of images, a .mcap recording, or a camera such as v4l2:0")
    if uri.startswith("/dev/"):
        if not path.exists():
            raise SourceNotFoundError(f"camera {uri!r} does not exist; list cameras with 'ls /dev/video*' or "
                                      "'v4l2-ctl --list-devices'")
        return V4L2Source(uri, uri=uri, config=config, log=log)
    if not path.exists():
        raise SourceNotFoundError(f"source {uri!r} does not exist; pass a video, an image, a folder of images, "
                                  "a .mcap recording, or a camera such as v4l2:0")
    image_fps = config.fps or DEFAULT_IMAGE_FPS
    if path.is_dir():
        images = list_images(path)
        if not images:
            raise NoFramesError(f"folder {uri!r} contains no images ({', '.join(sorted(IMAGE_SUFFIXES))}); "
                              "pass a folder of frames, or a video file")
        return ImageSequenceSource(images, uri=uri, fps=image_fps, log=log)
    suffix = path.suffix.lower()
    if suffix == ".part":  # an output's temporary name (stream.outputs): the kind is the name before it
        suffix = Path(path.stem).suffix.lower()
    if suffix == ".mcap":
        # Imported here: only a replay needs the mcap reader.
        from stream.sources.mcap_source import McapSource

        return McapSource(uri, config)
    if suffix in IMAGE_SUFFIXES:
        return ImageSequenceSource([path], uri=uri, fps=image_fps, log=log)
    if suffix in VIDEO_SUFFIXES:
        return VideoFileSource(path, uri=uri, config=config, log=log)
    raise SourceError(f"source {uri!r} is not a known kind (suffix {suffix or 'none'!r}); pass a video "
                      f"({', '.join(sorted(VIDEO_SUFFIXES))}), an image, a folder of images, a .mcap recording, "
                      "or a camera such as v4l2:0")
