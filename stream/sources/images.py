"""Still images as a source: a folder of frames, or a single image.

Frames are delivered in natural order of their file names (``frame2.png`` before
``frame10.png``).  Image files carry no time, so frame ``k`` of the folder gets
``timestamp_ns = k / fps`` with ``fps`` from ``SourceConfig.fps`` or 30; a file that
cannot be decoded is skipped with a warning naming it and leaves a gap in time.

Before an image is decoded, the width and height in its header (PNG, JPEG, BMP, TIFF)
are checked against :data:`MAX_IMAGE_PIXELS`: a 74-byte file can claim 100000 x 100000
pixels, and a real 30000 x 30000 frame needs tens of GB on its way through the pipeline.
Inside a folder such a file is skipped with a warning like an undecodable one (one bad
frame should not end a long sequence); a single image is refused in one line.
"""

from __future__ import annotations

import re
import struct
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from stream.errors import NoFramesError
from stream.frame import Frame
from stream.paths import open_input

#: File name endings (lower case) read as images.
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"})
#: Frame rate assumed for image files when ``SourceConfig.fps`` is not given.
DEFAULT_IMAGE_FPS = 30.0
#: Largest image (width x height) decoded: 64 MP, 8 times a 4K frame.
MAX_IMAGE_PIXELS = 64_000_000
#: Largest image file read, in bytes: the pixel limit uncompressed at 16-bit RGBA is 512 MB.
MAX_IMAGE_FILE_BYTES = 1 << 30
# Bytes read to find the size in a header (a JPEG's SOF marker follows its EXIF and tables).
_HEADER_BYTES = 1 << 18
_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


class ImageDecodeError(NoFramesError):
    """An image file cannot be decoded, or its header claims more than :data:`MAX_IMAGE_PIXELS`."""


def header_size(header: bytes) -> tuple[int, int] | None:
    """(width, height) from the header of a PNG, JPEG, BMP or TIFF file; None for another or a short one."""
    try:
        if header.startswith(b"\x89PNG\r\n\x1a\n"):
            return struct.unpack(">II", header[16:24])
        if header.startswith(b"BM"):
            width, height = struct.unpack("<ii", header[18:26])
            return abs(width), abs(height)
        if header.startswith(b"\xff\xd8"):
            return _jpeg_size(header)
        if header[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff_size(header)
    except struct.error:
        return None
    return None


def _jpeg_size(header: bytes) -> tuple[int, int] | None:
    position = 2
    while position + 9 <= len(header):
        if header[position] != 0xFF:
            return None
        marker = header[position + 1]
        if marker == 0xFF:  # fill byte
            position += 1
            continue
        (length,) = struct.unpack(">H", header[position + 2:position + 4])
        if marker in _JPEG_SOF:
            height, width = struct.unpack(">HH", header[position + 5:position + 9])
            return width, height
        position += 2 + length
    return None


def _tiff_size(header: bytes) -> tuple[int, int] | None:
    order = "<" if header[:2] == b"II" else ">"
    (offset,) = struct.unpack(order + "I", header[4:8])
    (count,) = struct.unpack(order + "H", header[offset:offset + 2])
    size: dict[int, int] = {}
    for entry in range(count):
        start = offset + 2 + 12 * entry
        tag, kind = struct.unpack(order + "HH", header[start:start + 4])
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT (3) or LONG (4)
            code = "H" if kind == 3 else "I"
            size[tag] = struct.unpack(order + code, header[start + 8:start + 8 + struct.calcsize(code)])[0]
    if 256 in size and 257 in size:
        return size[256], size[257]
    return None


def read_image_file(path: Path) -> np.ndarray:
    """Decode an image file as OpenCV delivers it (8- or 16-bit, gray, BGR or BGRA).

    The file is read as bytes and decoded in memory, so the path never reaches OpenCV
    (whatever its encoding), and the header's size is checked before decoding.

    Raises
    ------
    ImageDecodeError
        The file cannot be read or decoded, or its header claims more than
        :data:`MAX_IMAGE_PIXELS` pixels.
    """
    try:
        with open_input(path, what="", fix="pass an image file", limit=MAX_IMAGE_FILE_BYTES,
                        error=ImageDecodeError) as file:
            data = np.fromfile(file, dtype=np.uint8)
    except ImageDecodeError:
        raise
    except FileNotFoundError:
        # Listed when the folder was read, gone now: removed (or renamed) while the run went on.
        raise ImageDecodeError("is gone (removed or renamed after the folder was listed); leave a folder's "
                               "images in place while it is read") from None
    except OSError as error:
        raise ImageDecodeError(f"cannot be read ({error.strerror}); check its permissions") from None
    size = header_size(data[:_HEADER_BYTES].tobytes())
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise ImageDecodeError(f"its header says {size[0]} x {size[1]} pixels, over the limit of "
                               f"{MAX_IMAGE_PIXELS / 1e6:g} MP; pass a smaller image")
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error:
        # OpenCV's own size limit (OPENCV_IO_MAX_IMAGE_PIXELS) for formats whose header is not parsed here.
        image = None
    if image is None:
        raise ImageDecodeError("not a readable image; pass a PNG, JPEG, BMP or TIFF file of 8 or 16 bits")
    return image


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
            try:
                image = to_frame_image(read_image_file(path))
            except ImageDecodeError as error:
                if len(self._paths) == 1:
                    raise ImageDecodeError(f"image {self.uri!r}: {error}") from None
                self._log(f"skipping {str(path)!r}: {error}")
                continue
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
