"""Video files (mp4, avi, mkv, mov, ...) decoded by OpenCV.

Timestamps come from the container: ``CAP_PROP_POS_MSEC`` read after each frame is
decoded.  Some containers report 0 or jump backwards (streams without presentation
times, broken muxers); such a value is replaced by the previous timestamp plus one
frame period (``1 / fps``), so timestamps always increase and a file with no usable
times at all gets exactly ``index / fps``.  ``fps`` comes from ``CAP_PROP_FPS``; when
the container gives none, ``SourceConfig.fps`` or 30 is used, with a warning.

A file is opened only when its first bytes name a video container (``stream.sources.containers``):
FFmpeg takes some random bytes for a raw stream and decodes a frame from them.  A truncated file
delivers the whole frames before the cut and then ends normally, with a warning naming the frame it
stopped at and why it is known to be cut (the container's own size or packet structure, decoding
stopping before the count the container lists, or the last MJPG frame's JPEG without its end).  The
frame the cut goes through is not delivered: FFmpeg decodes a cut packet anyway, concealing the
missing part; so frames are read one ahead, and when the file is known to be cut the last frame
decoded is dropped, unless its JPEG is known whole (fill bytes after its EOI allowed).

An MJPG video also hands each frame's own JPEG file to the sinks (``Frame.camera_jpeg``), so
they store it instead of encoding the image again (~1.2 ms of CPU per 640x480 frame): a
second capture of the same file in OpenCV's raw mode (``CAP_PROP_FORMAT = -1``: packets,
demuxed, not decoded) is read in step with the decoding one.  The image is still FFmpeg's
decoding (``cv2.imdecode`` of the same bytes differs by up to 26 grey levels in the chroma's
upsampling), so the depth is unchanged.  The bytes are passed on only when they are a
complete JPEG file with its own Huffman tables (an MJPG without them, "AVI1" style, is not
a file a viewer decodes) and the first packet decodes to the first image, and only while the two captures are at the
same media time (a packet the decoder skips would put them out of step); otherwise, from
then on, and for every other codec, the sinks encode as before.  A video over
``MAX_IMAGE_PIXELS`` a frame is refused before its first frame is decoded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from stream.config import FPS_RANGE, SourceConfig
from stream.errors import NoFramesError, SourceError
from stream.frame import Frame
from stream.paths import open_input, utf8_path
from stream.sources.containers import KNOWN_CONTAINERS, sniff
from stream.sources.images import DEFAULT_IMAGE_FPS, MAX_IMAGE_PIXELS

#: A JPEG file starts with SOI and ends with EOI; DHT holds its Huffman tables.
_SOI, _EOI, _DHT = b"\xff\xd8", b"\xff\xd9", b"\xff\xc4"
#: A whole JPEG packet ends with EOI, give or take padding: EOI is looked for in its last this many bytes.
_EOI_SLACK = 16
#: The first packet, decoded by OpenCV, is the first decoded image when their mean absolute
#: difference is at most this many grey levels (two JPEG decoders differ by ~0.7).
_SAME_PICTURE_LEVELS = 4.0


def is_jpeg_file(data: bytes) -> bool:
    """Whether ``data`` is a whole JPEG file that any viewer decodes: SOI to EOI, with its own Huffman tables.

    Motion JPEG may leave the tables out (the decoder then assumes the standard ones); such a
    frame is not a file to store as is.
    """
    return data[:2] == _SOI and data[-2:] == _EOI and _DHT in data


def has_jpeg_end(data: bytes) -> bool:
    """Whether ``data`` is a JPEG that reached its end (EOI), give or take fill bytes after it.

    A writer may pad a frame (zeros, 0xFF fill, a few bytes of alignment); a packet that the end
    of the file cut has no EOI at all near its end.
    """
    return data[:2] == _SOI and (_EOI in data[-_EOI_SLACK:] or data.rstrip(b"\x00\xff").endswith(_EOI))


class VideoFileSource:
    """Frames of a video file, in decoding order.

    The file is opened and its first frame decoded in the constructor, so a file that
    is empty, not a video, or holds no decodable frame fails before the pipeline starts.

    Parameters
    ----------
    path : Path
        An existing file.
    uri : str
        What the user passed to ``--source``.
    config : SourceConfig
        ``fps`` is the fallback rate when the container has none.
    log : callable
        Receives one-line warnings.

    Raises
    ------
    SourceError
        The file is empty or OpenCV cannot open it as a video.
    NoFramesError
        The file opened but not a single frame decoded.
    """

    live = False

    def __init__(self, path: Path, *, uri: str, config: SourceConfig, log: Callable[[str], None]) -> None:
        self.uri = uri
        try:
            # A device (a link to /dev/zero named .avi) is refused before it is read or stat'ed as empty.
            with open_input(path, what="video file", fix="pass a video file", error=SourceError):
                pass
            if path.stat().st_size == 0:
                raise SourceError(f"video file {uri!r} is empty (0 bytes); pass a complete recording")
            container = sniff(path)
        except SourceError:
            raise
        except OSError as exc:
            raise SourceError(f"video file {uri!r} cannot be read ({exc.strerror or exc}); check its permissions, "
                              "or pass a readable copy") from None
        if container.name is None:
            raise SourceError(f"video file {uri!r} cannot be opened as a video: its first bytes name no video "
                              f"container ({', '.join(KNOWN_CONTAINERS)}), so it is corrupt or another kind of "
                              "file; check it with ffprobe, or pass the original recording")
        # OpenCV takes the name as UTF-8; under a non-UTF-8 locale str(path) holds undecoded bytes.
        self._capture = cv2.VideoCapture(utf8_path(path, flag="--source"))
        if not self._capture.isOpened():
            if container.cut:
                raise SourceError(f"video file {uri!r} cannot be opened as a video: it is cut short "
                                  f"({container.cut}) and FFmpeg finds no playable stream in what is left; "
                                  "pass the complete recording")
            raise SourceError(f"video file {uri!r} cannot be opened as a video (not a video, corrupt, or a codec "
                              "this OpenCV build lacks); check it with ffprobe, or convert it with "
                              "'ffmpeg -i IN -c:v mjpeg OUT.avi'")
        width, height = (int(self._capture.get(prop)) for prop in (cv2.CAP_PROP_FRAME_WIDTH,
                                                                    cv2.CAP_PROP_FRAME_HEIGHT))
        if width * height > MAX_IMAGE_PIXELS:
            self._capture.release()
            raise SourceError(f"video file {uri!r} has {width} x {height} pixels a frame, over the limit of "
                              f"{MAX_IMAGE_PIXELS / 1e6:g} MP; scale it down, e.g. 'ffmpeg -i IN -vf scale=1280:-2 "
                              "OUT.mp4'")
        self._log = log
        # The container's frame count, to tell a file whose frames stop decoding from one that ended.
        self._frame_count = int(max(0.0, self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0.0))
        container_fps = self._capture.get(cv2.CAP_PROP_FPS)
        if FPS_RANGE[0] <= container_fps <= FPS_RANGE[1]:  # (NaN compares false)
            self.fps = float(container_fps)
        else:
            self.fps = config.fps or DEFAULT_IMAGE_FPS
            log(f"video file {uri!r} reports no valid frame rate ({container_fps!r}); assuming {self.fps:g} fps")
        self._period_ns = 1e9 / self.fps
        self._packets = self._open_packets(path)
        self._index = 0
        self._last_timestamp_ns: int | None = None
        # Why the last decoded frame may come from a packet cut by the end of the file (see _next).
        self._cut = container.cut
        # Whether the last frame decoded is known whole (its JPEG packet ends with EOI); a frame
        # without its EOI is dropped only when it is the last one.
        self._last_frame_whole = False
        # Whether the packets are JPEG files the sinks may store (see _camera_jpeg).
        self._jpeg_files = True
        self._pending: Frame | None = None
        self._after = self._next()
        self._advance()
        if self._pending is None:
            self.close()
            cut = f" (cut short: {self._cut})" if self._cut else ""
            raise NoFramesError(f"video file {uri!r} opened but no whole frame could be decoded from it{cut}; "
                                "the file is truncated before its first frame or uses an unsupported codec: "
                                "pass the complete recording")

    def _open_packets(self, path: Path) -> cv2.VideoCapture | None:
        """The raw-mode capture of an MJPG file (see the module docstring), or None for any other codec."""
        if int(self._capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little") != b"MJPG":
            return None
        packets = cv2.VideoCapture(utf8_path(path, flag="--source"), cv2.CAP_FFMPEG)
        if not (packets.isOpened() and packets.set(cv2.CAP_PROP_FORMAT, -1)):
            packets.release()
            return None
        return packets

    def _camera_jpeg(self, image: np.ndarray, packet: np.ndarray, data: bytes) -> bytes | None:
        """``image``'s packet as a JPEG file, or None (and from then on) where it is not one."""
        usable = self._jpeg_files and is_jpeg_file(data)
        if usable and self._index == 0:
            # Once, that the packets are this video's frames.
            decoded = cv2.imdecode(packet, cv2.IMREAD_UNCHANGED)
            usable = (decoded is not None and decoded.shape == image.shape
                      and float(cv2.absdiff(decoded, image).mean()) <= _SAME_PICTURE_LEVELS)
        self._jpeg_files = usable
        return data if usable else None

    def _timestamp_ns(self) -> int:
        container_ns = self._capture.get(cv2.CAP_PROP_POS_MSEC) * 1e6
        previous = self._last_timestamp_ns
        if previous is None:
            valid = math.isfinite(container_ns) and container_ns >= 0.0
            fallback = 0
        else:
            valid = math.isfinite(container_ns) and container_ns > previous
            fallback = round(previous + self._period_ns)
        return round(container_ns) if valid else fallback

    def _next(self) -> Frame | None:
        """Decode the next frame; at the end, note in ``_cut`` whether the file was cut short."""
        ok, image = self._capture.read()
        if not ok or image is None or image.size == 0:
            # (_last_frame_whole stays as the last frame left it.)
            if self._index and self._frame_count - self._index > 1 and not self._cut:
                # One frame of slack: containers round their count.
                self._cut = f"the next frame, {self._index}, did not decode"
            return None
        camera_jpeg = None
        self._last_frame_whole = False
        if self._packets is not None:
            ok, packet = self._packets.read()
            data = packet.tobytes() if ok and packet is not None else b""
            # In step: the decoder skips a packet it cannot decode, and the two would drift apart.
            if self._packets.get(cv2.CAP_PROP_POS_MSEC) != self._capture.get(cv2.CAP_PROP_POS_MSEC):
                self._packets.release()
                self._packets = None
            else:
                # A JPEG without its end is the packet the end of the file cut through, if it is the last.
                self._last_frame_whole = has_jpeg_end(data)
                camera_jpeg = self._camera_jpeg(image, packet, data)
        timestamp_ns = self._timestamp_ns()
        frame = Frame(index=self._index, timestamp_ns=timestamp_ns, image=image, source=self.uri,
                      capture_ns=time.monotonic_ns(), camera_jpeg=camera_jpeg)
        self._index += 1
        self._last_timestamp_ns = timestamp_ns
        return frame

    def read(self) -> Frame | None:
        """Return the next decoded frame, or ``None`` at the end of the file (or at a cut)."""
        frame = self._pending
        if frame is not None:
            self._advance()
        return frame

    def _advance(self) -> None:
        """One frame on: ``_pending`` is delivered once ``_after`` decoded, or the file ended whole."""
        self._pending = self._after
        self._after = self._next() if self._pending is not None else None
        if self._pending is None or self._after is not None:
            return
        if self._packets is not None and not self._last_frame_whole:
            self._cut = self._cut or f"frame {self._index - 1}'s JPEG has no end (EOI)"
        if not self._cut:
            return
        if not self._last_frame_whole:
            # The file was cut and this is the last frame decoded: the cut may go through its packet,
            # which FFmpeg decodes anyway with the missing part concealed.
            self._pending = None
        delivered = self._index - (not self._last_frame_whole)
        if delivered:
            listed = f" of the {self._frame_count} its container lists" if self._frame_count else ""
            self._log(f"video file {self.uri!r} stopped decoding at frame {delivered}{listed} (cut short: "
                      f"{self._cut}): truncated or corrupt from there; the frames before it are processed")

    def close(self) -> None:
        """Release the decoder; later reads return ``None``."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        if self._packets is not None:
            self._packets.release()
            self._packets = None
        self._pending = self._after = None
