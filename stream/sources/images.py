"""Still images as a source: a folder of frames, or a single image.

Frames are delivered in natural order of their file names (``frame2.png`` before
``frame10.png``).  Image files carry no time, so frame ``k`` of the folder gets
``timestamp_ns = k / fps`` with ``fps`` from ``SourceConfig.fps`` or 30; a file that
cannot be decoded is skipped with a warning and leaves a gap in time.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from stream.errors import NoFramesError
from stream.frame import Frame

#: File name endings (lower case) read as images.
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"})
#: Frame rate assumed for image files when ``SourceConfig.fps`` is not given.
DEFAULT_IMAGE_FPS = 30.0


def to_frame_image(image: object) -> np.ndarray | None:
    """Bring a decoded image to the layouts a :class:`~stream.frame.Frame` holds.

    Parameters
    ----------
    image : object
        What a decoder returned: ideally an ndarray of shape (H, W), (H, W, 1),
        (H, W, 3) BGR or (H, W, 4) BGRA, dtype uint8 or uint16.

    Returns
    -------
    ndarray, shape (H, W, 3) uint8 BGR or (H, W) uint8/uint16, or None
        ``None`` when ``image`` is not a usable picture (empty, wrong rank, float,
        ``None``), so the caller can say which file or device gave it.  Alpha is
        dropped; 16-bit colour is scaled to 8 bits (only gray keeps 16 bits).
    """
    if not isinstance(image, np.ndarray) or image.size == 0 or image.dtype not in (np.uint8, np.uint16):
        return None
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    elif not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        return None
    if image.ndim == 3 and image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    return image


def list_images(folder: Path) -> list[Path]:
    """Image files directly inside ``folder``, in natural order of their names."""
    def natural_key(path: Path) -> list[int | str]:
        return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]

    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                  key=natural_key)


class ImageSequenceSource:
    """Frames from a list of image files (a folder's contents, or one image).

    The first decodable image is read in the constructor, so a source that cannot
    give a single frame fails before the pipeline starts.

    Parameters
    ----------
    paths : sequence of Path
        Image files in playback order; must not be empty.
    uri : str
        What the user passed to ``--source``.
    fps : float
        Rate that turns a file's position into its timestamp.
    log : callable
        Receives one-line warnings (an undecodable file is skipped).

    Raises
    ------
    NoFramesError
        When no file in ``paths`` decodes to an image.
    """

    live = False

    def __init__(self, paths: Sequence[Path], *, uri: str, fps: float, log: Callable[[str], None]) -> None:
        self.uri = uri
        self.fps = fps
        self._paths = list(paths)
        self._log = log
        self._position = 0
        self._delivered = 0
        self._pending = self._next()
        if self._pending is None:
            if len(self._paths) == 1:
                raise NoFramesError(f"image {uri!r} could not be decoded (corrupt, or not a PNG/JPEG/BMP/TIFF "
                                    "image of 8 or 16 bits); pass a readable image")
            raise NoFramesError(f"none of the {len(self._paths)} images in {uri!r} could be decoded; "
                                "pass a folder of readable 8- or 16-bit PNG/JPEG/BMP/TIFF frames")

    def _next(self) -> Frame | None:
        while self._position < len(self._paths):
            path = self._paths[self._position]
            position = self._position
            self._position += 1
            image = to_frame_image(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
            if image is None:
                self._log(f"skipping {str(path)!r}: not a decodable 8- or 16-bit image")
                continue
            frame = Frame(index=self._delivered, timestamp_ns=round(position * 1e9 / self.fps), image=image,
                          source=self.uri, capture_ns=time.monotonic_ns())
            self._delivered += 1
            return frame
        return None

    def read(self) -> Frame | None:
        """Return the next image as a frame, or ``None`` after the last one."""
        if self._pending is not None:
            frame, self._pending = self._pending, None
            return frame
        return self._next()

    def close(self) -> None:
        """Nothing is held open between reads; present for the Source protocol."""
        self._position = len(self._paths)
        self._pending = None
