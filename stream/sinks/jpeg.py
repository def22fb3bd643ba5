"""The camera image as JPEG, encoded once per frame for every sink that stores it.

Both sinks keep the input frame as JPEG at ``sinks.jpeg_quality``; encoding it costs ~1.2
ms of CPU per 640x480 frame and ~3.3 ms per 1280x720 one (OpenCV's libjpeg-turbo with
its defaults, already the fast ones: 4:2:0 chroma, no Huffman optimization, which would
cost 50 % more for 5 % fewer bytes), and two cores are shared by SFS and both writer
threads.  :func:`stream.sinks.open_sinks` gives both sinks one
:class:`JpegCache`; the first writer thread to reach a frame encodes it, the other
reuses the bytes.  A frame that carries its camera's own JPEG (``Frame.camera_jpeg``: an MJPG
video, a replayed recording) is stored as those bytes, not encoded again: no generation loss,
and no encoding cost.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

from stream.frame import Frame
from stream.mcap_schema import compress_image

#: Encodings kept: more than the frames both writer queues can hold, so a sink that lags
#: the other by a full queue still finds its frame.  Memory: ~100 kB each at 1280x720.
CAPACITY = 64


class JpegCache:
    """Thread-safe, bounded memo of each frame's JPEG.

    Parameters
    ----------
    quality : int
        JPEG quality, 1..100.
    use_camera_jpeg : bool
        Return a frame's own ``camera_jpeg`` where it has one (``SinkConfig.camera_jpeg ==
        "source"``); else encode every frame.
    capacity : int
        Frames whose encoding is kept (oldest forgotten first).
    """

    def __init__(self, *, quality: int, use_camera_jpeg: bool = True, capacity: int = CAPACITY) -> None:
        if not 1 <= quality <= 100:
            raise ValueError(f"JPEG quality must be in [1, 100], got {quality!r}")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        self.quality = quality
        self.use_camera_jpeg = use_camera_jpeg
        self._capacity = capacity
        self._encoded: OrderedDict[tuple[int, int], bytes] = OrderedDict()
        self._lock = threading.Lock()

    def jpeg(self, frame: Frame) -> bytes:
        """The JPEG file bytes of ``frame.image``; raises :class:`stream.mcap_schema.McapCodecError`."""
        if frame.camera_jpeg is not None and self.use_camera_jpeg:
            return frame.camera_jpeg
        key = (frame.index, id(frame.image))
        with self._lock:
            data = self._encoded.get(key)
        if data is not None:
            return data
        # Encoded outside the lock: two threads missing the same frame at once both encode
        # it (same bytes), which is cheaper than making one wait on the other.
        data = compress_image(frame.image, jpeg_quality=self.quality)
        with self._lock:
            self._encoded[key] = data
            while len(self._encoded) > self._capacity:
                self._encoded.popitem(last=False)
        return data
