"""``oralstream record``: store a source's raw input frames losslessly, for bit-exact replay.

A session recorded from a live endoscope (or any source) becomes an MCAP file holding
only ``/camera/image``: each frame as a PNG ``foxglove.CompressedImage`` (lossless,
uint16 gray kept as is), with ``log_time = publish_time = frame.timestamp_ns``.
Replaying it with ``--source rec.mcap`` gives the pipeline the very same pixels and
timestamps, so a run on the recording reproduces the run on the live input.

Recording is a pipeline run with no processing stages and one sink: the pipeline
loop already owns capture, drops (a live camera keeps the newest frame when the disk
or the encoder falls behind, and every drop is counted), ``--max-frames`` and
SIGINT/SIGTERM, on which the sink is closed and the file finalized.  The sink encodes
on the loop's thread, so a file source is recorded without a single drop.  Topics,
encodings and chunking (one chunk per second of media time, so a crash loses at most
that) are the MCAP sink's: :class:`stream.sinks.mcap_sink.FrameWriter` and
:func:`stream.mcap_schema.encode_image`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

from stream.config import AppConfig, load_config
from stream.errors import SinkError
from stream.frame import Frame
from stream.mcap_schema import TOPIC_IMAGE, encode_image
from stream.outputs import check_outputs, reserved_outputs
from stream.pipeline import RunResult, run_pipeline
from stream.sinks.mcap_sink import FrameWriter
from stream.sources import open_source


class RawRecordingSink:
    """Sink ``"record"``: each frame's input image as a PNG on ``/camera/image``.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file to create (truncated if it exists).

    Raises
    ------
    SinkError
        ``path`` is a directory, its folder is missing, or it cannot be created.
    """

    name = "record"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise SinkError(f"--out {str(self.path)!r} is a directory; pass a file name such as rec.mcap")
        try:
            self._file = self.path.open("wb")
        except OSError as exc:
            raise SinkError(f"cannot create {str(self.path)!r} ({exc.strerror}); pass --out a path in an existing, "
                            "writable folder") from None
        self._writer: FrameWriter | None = FrameWriter(self._file)
        self.frames = 0

    def write(self, frame: Frame) -> None:
        """Encode and write ``frame.image`` at ``frame.timestamp_ns``."""
        if self._writer is None:
            raise SinkError(f"recording {str(self.path)!r} is already closed; no frame can be added")
        message = encode_image(frame.image, timestamp_ns=frame.timestamp_ns, image_format="png")
        try:
            self._writer.write_messages(frame.timestamp_ns, {TOPIC_IMAGE: message}, sequence=frame.index)
        except OSError as exc:
            raise SinkError(f"writing {str(self.path)!r} failed ({exc}); the chunks already on disk can be "
                            f"rescued with `oralstream recover {self.path} --out fixed.mcap`") from None
        self.frames += 1

    def close(self) -> None:
        """Write the summary and footer and close the file; idempotent."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            try:
                writer.finish()
            finally:
                self._file.close()  # flushes the last buffered bytes: a full disk fails here too
        except OSError as exc:
            rescue = (f" (the chunks already written can be rescued with `oralstream recover {self.path} --out "
                      "fixed.mcap`)") if self.path.is_file() else ""
            raise SinkError(f"writing {str(self.path)!r} failed at its end ({exc.strerror or exc}); free space "
                            f"or pass another --out{rescue}") from None


def record(source: str, out: str | Path, config: AppConfig, *,
           log: Callable[[str], None] = lambda line: print(line, file=sys.stderr), force: bool = False) -> RunResult:
    """Record the raw frames of ``source`` into ``out``.

    Parameters
    ----------
    source : str
        Anything ``--source`` accepts (camera, video, images, another recording).
    out : str or Path
        The ``.mcap`` file to write; must not be ``source`` itself.
    config : AppConfig
        ``source`` (capture format) and ``pipeline.max_frames`` are used; files are
        read as fast as possible.
    log : callable
        Receives one-line warnings.
    force : bool
        Replace an existing ``out`` that is not an MCAP file (refused otherwise, untouched).

    Returns
    -------
    RunResult
        ``stats["frames"]`` frames were written; ``stop_reason`` tells why it stopped.
    """
    planned = check_outputs(inputs={"--source": source}, outputs={"--out": out}, examples={"--out": "rec.mcap"},
                            formats={"--out": "mcap"}, force=force)
    run_config = dataclasses.replace(config, pipeline=dataclasses.replace(config.pipeline, pace="asap"))
    # Recorded under a temporary name, renamed when finalized: a failed start keeps a previous file as it was.
    with reserved_outputs(planned) as reserved:
        opened = open_source(source, run_config.source, log=log)
        try:
            sink = RawRecordingSink(reserved.part("--out"))
        except SinkError:
            opened.close()
            raise
        try:
            return run_pipeline(run_config, source=opened, stages=[], sinks=[sink], log=log)
        finally:
            reserved.keep_on_error = sink.frames > 0  # frames on disk are worth `oralstream recover`


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream record``."""
    parser = subparsers.add_parser(
        "record", help="store a source's raw frames losslessly in an MCAP file for bit-exact replay",
        description="Record the input frames of --source (PNG in foxglove.CompressedImage on /camera/image, with "
                    "their timestamps) so that `oralstream --source OUT.mcap` replays the same pixels. "
                    "Ctrl-C stops and finalizes the file.")
    parser.add_argument("--source", required=True, help="camera (v4l2:N, /dev/videoN), video, image folder or .mcap")
    parser.add_argument("--out", required=True, help="the .mcap file to write")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --out even if it is not an MCAP file")
    parser.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    parser.add_argument("--width", type=int, default=None, help="requested camera width")
    parser.add_argument("--height", type=int, default=None, help="requested camera height")
    parser.add_argument("--fps", type=float, default=None, help="requested camera frame rate")
    return parser


def run(args: argparse.Namespace) -> int:
    """Record, print a one-line summary, and exit 0 (130 / 143 when stopped by a signal)."""
    source = {key: value for key, value in (("width", args.width), ("height", args.height), ("fps", args.fps))
              if value is not None}
    config = load_config(overrides={"source": source, "pipeline": {"max_frames": args.max_frames}})
    result = record(args.source, args.out, config, force=args.force)
    print(f"recorded {result.stats['frames']} frames ({result.stats['dropped']} dropped) from {args.source} to "
          f"{args.out} ({result.stop_reason})")
    return result.exit_code
