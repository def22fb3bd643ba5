"""Replay ``/camera/image`` of an MCAP recording as a frame source (``--source run.mcap``).

Frames come in log-time order with ``timestamp_ns`` = the recorded log time, so a replay
feeds the pipeline the same images at the same media times as the original run.  JPEG
and lossless PNG images (``CompressedImage.format``) are both decoded.

:func:`recorded_depths` reads a run's ``/sfs/depth`` back at the size it was stored (SFS's
working size), for comparing a replay with what the recording holds.

Only finished files are replayed: they carry the index this reader seeks with.  A file
whose writer died is rejected before the first frame with the command that rescues it
(``oralstream recover``).
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.reader import DecodedMessageTuple, make_reader
from mcap.stream_reader import CRCValidationError
from mcap_protobuf.decoder import DecoderFactory

from stream.config import SourceConfig
from stream.errors import NoFramesError, SourceError, SourceNotFoundError
from stream.frame import Frame
from stream.mcap_schema import TOPIC_DEPTH, TOPIC_IMAGE, McapCodecError, decode_depth, decode_image, depth_levels
from stream.mcap_tools import CHUNK_DECOMPRESSION_ERRORS


class McapSource:
    """Frames of a recorded ``/camera/image`` topic.

    Parameters
    ----------
    uri : str
        Path of the ``.mcap`` file.
    config : SourceConfig
        Accepted for the common source signature; a recording has its own size and rate.

    Raises
    ------
    SourceNotFoundError
        The file does not exist.
    SourceError
        It is a directory, not an MCAP file, or unfinished/damaged.
    NoFramesError
        It has no ``/camera/image`` topic, or no message on it.
    """

    live = False

    def __init__(self, uri: str, config: SourceConfig) -> None:
        self.uri = uri
        path = Path(uri)
        if not path.exists():
            raise SourceNotFoundError(f"MCAP recording {uri!r} does not exist; pass the path of a .mcap file")
        if path.is_dir():
            raise SourceError(f"MCAP recording {uri!r} is a directory; pass the path of a .mcap file")
        self._file = open(path, "rb")  # closed by close()
        try:
            self.fps = self._open_reader()
        except BaseException:
            self._file.close()
            raise
        self._index = 0
        self._messages: Iterator[DecodedMessageTuple] = self._reader.iter_decoded_messages(
            topics=[TOPIC_IMAGE], log_time_order=True)

    def _open_reader(self) -> float | None:
        """Check the file and its image topic; return the mean frame rate (Hz)."""
        try:
            # Damage inside an lz4 chunk often decompresses without error (literals are
            # copied as they are); the chunk's CRC (~0.3 ms per 640x480 frame) catches it.
            self._reader = make_reader(self._file, validate_crcs=True, decoder_factories=[DecoderFactory()])
        except (InvalidMagic, EndOfFile, struct.error) as exc:
            raise SourceError(f"{self.uri!r} is not an MCAP file ({exc}); pass a .mcap recording written by "
                              f"oralstream (--mcap or `oralstream record`)") from exc
        try:
            summary = self._reader.get_summary()
        except (McapError, struct.error) as exc:
            # A crashed writer leaves no footer: the bytes read as one are garbage, which
            # the library reports as one of these.
            raise SourceError(f"{self.uri!r} is not a complete MCAP recording ({exc}); if a run crashed, rescue it "
                              f"with `oralstream recover {self.uri} --out fixed.mcap` and replay fixed.mcap") from exc
        if summary is None or summary.statistics is None:
            raise SourceError(f"{self.uri!r} has no summary section, so it cannot be replayed in order; rewrite it "
                              f"with `oralstream recover {self.uri} --out fixed.mcap`")
        channel_ids = [cid for cid, channel in summary.channels.items() if channel.topic == TOPIC_IMAGE]
        if not channel_ids:
            topics = sorted({channel.topic for channel in summary.channels.values()})
            raise NoFramesError(f"{self.uri!r} has no {TOPIC_IMAGE} topic (topics: {', '.join(topics) or 'none'}); "
                                f"replay a file recorded with --mcap or `oralstream record`")
        statistics = summary.statistics
        count = sum(statistics.channel_message_counts.get(cid, 0) for cid in channel_ids)
        if count == 0:
            raise NoFramesError(f"{self.uri!r} has a {TOPIC_IMAGE} topic but no message on it; nothing to replay")
        # Every topic of an oralstream recording shares the frames' timestamps, so the
        # file's time span is the image topic's.
        span_ns = statistics.message_end_time - statistics.message_start_time
        return (count - 1) * 1e9 / span_ns if count > 1 and span_ns > 0 else None

    def read(self) -> Frame | None:
        """Return the next recorded frame, or None after the last one."""
        try:
            record = next(self._messages, None)
            if record is None:
                if self._index == 0:
                    raise NoFramesError(f"{self.uri!r}: no {TOPIC_IMAGE} message could be read")
                return None
            message = record.decoded_message
            image = decode_image(message)
        except (McapError, McapCodecError, struct.error, CRCValidationError, *CHUNK_DECOMPRESSION_ERRORS) as exc:
            error = NoFramesError if self._index == 0 else SourceError
            raise error(f"{self.uri!r}: image {self._index} of {TOPIC_IMAGE} cannot be read ({exc}); the file is "
                        f"damaged, try `oralstream recover {self.uri} --out fixed.mcap`") from exc
        # A recorded JPEG is stored again as it is: replaying a recording loses nothing more.
        frame = Frame(index=self._index, timestamp_ns=record.message.log_time, image=image, source=self.uri,
                      capture_ns=time.monotonic_ns(),
                      camera_jpeg=bytes(message.data) if message.format == "jpeg" else None)
        self._index += 1
        return frame

    def close(self) -> None:
        """Close the file; idempotent."""
        self._file.close()


def recorded_depths(uri: str) -> Iterator[tuple[int, np.ndarray]]:
    """``(log_time_ns, depth)`` of every ``/sfs/depth`` message of a finished recording, in log-time order.

    Parameters
    ----------
    uri : str
        Path of a ``.mcap`` written by ``--mcap``.

    Yields
    ------
    log_time_ns : int
    depth : ndarray, shape (h, w), float32
        Normalized depth at the stored size, NaN where there is no estimate
        (:func:`stream.mcap_schema.decode_depth`: older recordings' ``32FC1`` too).

    Raises
    ------
    SourceError
        The file is not a complete MCAP recording, or a depth message cannot be read.
    """
    source = McapSource(uri, SourceConfig())
    try:
        for record in source._reader.iter_decoded_messages(topics=[TOPIC_DEPTH], log_time_order=True):
            try:
                depth = decode_depth(record.decoded_message, levels=depth_levels(record.channel.metadata))
            except McapCodecError as exc:
                raise SourceError(f"{uri!r}: a {TOPIC_DEPTH} message cannot be read ({exc}); replay it with a "
                                  "matching oralstream version") from exc
            yield record.message.log_time, depth
    finally:
        source.close()
