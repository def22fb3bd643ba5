"""Look inside a recorded MCAP file and rescue what a crash left behind.

``oralstream inspect rec.mcap`` lists the topics (schema name and encodings),
message counts, time span and frame rate per topic, and says whether the file is
complete.  ``oralstream recover broken.mcap --out fixed.mcap`` copies every intact
message (with its schema and channel) into a new, finalized file.

Both read the file front to back with :class:`mcap.stream_reader.StreamReader`, never
seeking to the summary, so they work on a file whose writer died: a recording is
chunked, a chunk reaches the disk whole, and everything up to the last whole record
is still readable.  The cut shows up as :class:`mcap.exceptions.EndOfFile`; the
reader below raises it on *any* short read, because the library's own stream only
raises it when a read returns nothing and would otherwise hand a half-read record to
the decoder.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Footer, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import Writer
from zstandard import ZstdError

from stream.errors import SinkError, SourceError, SourceNotFoundError, StreamError
from stream.outputs import check_outputs, reserved_outputs
from stream.paths import check_path, open_input

#: Bytes of the MCAP magic that opens and closes every file.
_MAGIC_SIZE = 8
#: What decompressing a damaged chunk raises: zstandard's ``ZstdError``, and lz4.frame's
#: bare ``RuntimeError`` ("LZ4F_decompress failed with code: ERROR_..."), which has no
#: class of its own: catch them only around reading an MCAP file, where nothing else raises it.
CHUNK_DECOMPRESSION_ERRORS = (ZstdError, RuntimeError)


class NotMcapError(StreamError, ValueError):
    """The file exists but is not an MCAP recording."""


class RecordingIsDirectoryError(SourceError, IsADirectoryError):
    """A directory was given where an MCAP file was expected."""


@dataclass(frozen=True, slots=True)
class TopicSummary:
    """What one topic of a recording holds.

    Attributes
    ----------
    topic : str
        Channel topic, e.g. ``/camera/image``.
    schema_name, schema_encoding : str
        Name and encoding of the channel's schema (empty when it has none).
    message_encoding : str
        Encoding of the messages (``protobuf``, ``json``, ...).
    message_count : int
        Intact messages on this topic.
    first_log_ns, last_log_ns : int or None
        Earliest and latest log time (ns); None without messages.
    metadata : tuple of (key, value)
        The channel's metadata, sorted by key (``/sfs/depth`` states its ``depth_levels``).
    """

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int
    first_log_ns: int | None
    last_log_ns: int | None
    metadata: tuple[tuple[str, str], ...] = ()

    @property
    def fps(self) -> float | None:
        """Mean message rate over the topic's time span (Hz); None with fewer than two messages."""
        if self.message_count < 2 or self.first_log_ns is None or self.last_log_ns is None:
            return None
        span_ns = self.last_log_ns - self.first_log_ns
        return (self.message_count - 1) * 1e9 / span_ns if span_ns > 0 else None


@dataclass(frozen=True, slots=True)
class McapInspection:
    """The result of reading a recording front to back.

    Attributes
    ----------
    path : str
        The file read.
    size_bytes : int
        Its size on disk.
    profile, library : str
        From the MCAP header.
    complete : bool
        True when the footer and the closing magic were read: the writer finished.
    has_summary : bool
        True when the footer points at a summary section (statistics, indexes).
    problem : str or None
        Why reading stopped early (truncated or damaged), None for a complete file.
    intact_bytes : int
        Offset just past the last record read whole; everything before it is usable.
    topics : tuple of TopicSummary
        One per channel, in channel-id order.
    """

    path: str
    size_bytes: int
    profile: str
    library: str
    complete: bool
    has_summary: bool
    problem: str | None
    intact_bytes: int
    topics: tuple[TopicSummary, ...]

    @property
    def message_count(self) -> int:
        """Intact messages on all topics."""
        return sum(t.message_count for t in self.topics)


class _StrictStream:
    """File wrapper whose short reads raise :class:`EndOfFile`; counts bytes consumed."""

    def __init__(self, file: BinaryIO) -> None:
        self._file = file
        self.position = 0

    def read(self, length: int) -> bytes:
        data = self._file.read(length)
        self.position += len(data)
        if len(data) < length:
            raise EndOfFile()
        return data


class _RecordScan:
    """Iterate over the intact records of an MCAP file, then report how reading ended.

    After :meth:`records` is exhausted, ``complete``, ``problem``, ``footer`` and
    ``intact_bytes`` describe the end of the file.  Chunks are expanded into the
    schemas, channels and messages they hold; a chunk cut by the end of the data is
    dropped whole (its CRC and length cannot be checked), and so is a chunk whose
    compressed data or CRC is corrupt (reading stops there: what follows cannot be trusted
    to be aligned on records).
    """

    def __init__(self, path: Path, file: BinaryIO) -> None:
        self._path = path
        self._stream = _StrictStream(file)
        self.complete = False
        self.problem: str | None = None
        self.footer: Footer | None = None
        self.intact_bytes = 0

    def records(self) -> Iterator[McapRecord]:
        reader = StreamReader(self._stream, validate_crcs=True)
        try:
            for record in reader.records:
                self.intact_bytes = self._stream.position
                if isinstance(record, Footer):
                    self.footer = record
                yield record
        except InvalidMagic:
            if self._stream.position <= _MAGIC_SIZE:
                raise NotMcapError(f"{str(self._path)!r} is not an MCAP file (bad magic bytes); "
                                   "pass a recording written by oralstream --mcap or oralstream record") from None
            self.problem = "the closing magic bytes are wrong"
            return
        except EndOfFile:
            if self._stream.position <= _MAGIC_SIZE:
                raise NotMcapError(f"{str(self._path)!r} is too short to be an MCAP file "
                                   f"({self._stream.position} bytes); pass a recording") from None
            where = "after the footer" if self.footer is not None else "inside a record or before the footer"
            self.problem = f"truncated: the data ends {where} at byte {self._stream.position}"
            return
        except (CRCValidationError, RecordLengthLimitExceeded, *CHUNK_DECOMPRESSION_ERRORS) as exc:
            self.problem = f"damaged after byte {self.intact_bytes}: {exc}"
            return
        # StreamReader stops right after the footer's closing magic.
        self.intact_bytes = self._stream.position
        self.complete = True


def _open_recording(path: str | Path) -> tuple[Path, BinaryIO]:
    """Open ``path`` for reading with one-line errors for the usual mistakes."""
    p = check_path(path, flag="RECORDING")
    if p.is_dir():
        raise RecordingIsDirectoryError(f"{str(p)!r} is a directory; pass an .mcap file")
    try:
        return p, open_input(p, what="recording", fix="pass an .mcap file", error=SourceError)
    except FileNotFoundError:
        raise SourceNotFoundError(f"{str(p)!r} does not exist; pass the path of an .mcap recording") from None
    except SourceError:
        raise
    except OSError as exc:
        raise SourceError(f"{str(p)!r} cannot be read ({exc.strerror}); check its permissions") from None


def inspect_mcap(path: str | Path) -> McapInspection:
    """Read ``path`` front to back and summarize it, tolerating a cut or damaged end.

    Raises
    ------
    SourceNotFoundError, RecordingIsDirectoryError, SourceError
        ``path`` is missing, a directory, or unreadable.
    NotMcapError
        The file does not start with the MCAP magic.
    """
    p, file = _open_recording(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    header = Header(profile="", library="")
    with file:
        scan = _RecordScan(p, file)
        for record in scan.records():
            if isinstance(record, Header):
                header = record
            elif isinstance(record, Schema):
                schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Message):
                cid = record.channel_id
                counts[cid] = counts.get(cid, 0) + 1
                first[cid] = min(first.get(cid, record.log_time), record.log_time)
                last[cid] = max(last.get(cid, record.log_time), record.log_time)
    topics = []
    for cid in sorted(channels):
        channel = channels[cid]
        schema = schemas.get(channel.schema_id)
        topics.append(TopicSummary(
            topic=channel.topic,
            schema_name=schema.name if schema else "",
            schema_encoding=schema.encoding if schema else "",
            message_encoding=channel.message_encoding,
            message_count=counts.get(cid, 0),
            first_log_ns=first.get(cid),
            last_log_ns=last.get(cid),
            metadata=tuple(sorted(channel.metadata.items())),
        ))
    return McapInspection(
        path=str(p),
        size_bytes=p.stat().st_size,
        profile=header.profile,
        library=header.library,
        complete=scan.complete,
        has_summary=scan.footer is not None and scan.footer.summary_start != 0,
        problem=scan.problem,
        intact_bytes=scan.intact_bytes,
        topics=tuple(topics),
    )


def _topics(count: int) -> str:
    return f"{count} topic" if count == 1 else f"{count} topics"


def format_inspection(info: McapInspection) -> str:
    """The text ``oralstream inspect`` prints: a status line, then one row per topic."""
    if info.complete:
        status = "complete (footer and summary)" if info.has_summary else "complete (footer, no summary section)"
    else:
        status = (f"INCOMPLETE, {info.problem}; {info.intact_bytes} bytes intact (rescue the intact messages with "
                  f"`oralstream recover {info.path} --out fixed.mcap`)")
    lines = [
        f"{info.path}: {info.size_bytes} bytes, {status}",
        f"header: profile {info.profile!r}, library {info.library!r}",
    ]
    starts = [t.first_log_ns for t in info.topics if t.first_log_ns is not None]
    ends = [t.last_log_ns for t in info.topics if t.last_log_ns is not None]
    if starts:
        lines.append(f"messages: {info.message_count} on {_topics(len(info.topics))}, log time {min(starts)} .. "
                     f"{max(ends)} ns ({(max(ends) - min(starts)) * 1e-9:.3f} s)")
    else:
        lines.append(f"messages: 0 on {_topics(len(info.topics))}")
    rows = [("topic", "schema", "encoding", "messages", "fps")]
    for t in info.topics:
        encoding = f"{t.schema_encoding or '-'}/{t.message_encoding}"
        rows.append((t.topic, t.schema_name or "-", encoding, str(t.message_count),
                     "-" if t.fps is None else f"{t.fps:.2f}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        lines.append("  " + "  ".join(cell.ljust(w) if i < 3 else cell.rjust(w)
                                      for i, (cell, w) in enumerate(zip(row, widths, strict=True))))
    lines += [f"  {t.topic} metadata: " + ", ".join(f"{key}={value!r}" for key, value in t.metadata)
              for t in info.topics if t.metadata]
    return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class RecoveryResult:
    """What :func:`recover_mcap` copied.

    Attributes
    ----------
    messages : int
        Messages written to the new file.
    metadata, attachments : int
        Metadata and attachment records copied.
    source : McapInspection
        The damaged file as read (topics, where it ended).
    """

    messages: int
    metadata: int
    attachments: int
    source: McapInspection


def recover_mcap(path: str | Path, out: str | Path, *, force: bool = False) -> RecoveryResult:
    """Copy every intact message of ``path`` (with its schema and channel) into a finalized ``out``.

    Messages keep their log time, publish time, sequence and bytes; schemas and
    channels are re-registered in the order first seen.  A chunk cut by the end of
    the data is lost whole; messages of every earlier chunk are kept.

    Raises
    ------
    SourceNotFoundError, RecordingIsDirectoryError, SourceError, NotMcapError
        As for :func:`inspect_mcap`.
    ConfigError
        ``out`` is the input file (by path, symlink or hard link), a directory or a pipe, or an
        existing file that is not an MCAP file (unless ``force``).
    SinkError
        ``out`` cannot be written.
    """
    info = inspect_mcap(path)
    p = Path(path)
    planned = check_outputs(inputs={"RECORDING": p}, outputs={"--out": out}, examples={"--out": "fixed.mcap"},
                            formats={"--out": "mcap"}, force=force)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    messages = metadata = attachments = 0
    _, file = _open_recording(p)
    # Written under a temporary name and renamed when finalized: a failure keeps a previous --out as it was.
    with file, reserved_outputs(planned) as reserved:
        try:
            out_file = reserved.part("--out").open("wb")
        except OSError as exc:
            raise SinkError(f"cannot write {str(out)!r} ({exc.strerror}); check the folder exists and is writable") \
                from None
        try:
            with out_file:
                writer = Writer(out_file)
                writer.start(profile=info.profile, library=info.library)
                scan = _RecordScan(p, file)
                for record in scan.records():
                    if isinstance(record, Schema) and record.id not in schema_ids:
                        schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    elif isinstance(record, Channel) and record.id not in channel_ids:
                        channel_ids[record.id] = writer.register_channel(
                            topic=record.topic, message_encoding=record.message_encoding,
                            schema_id=schema_ids.get(record.schema_id, 0), metadata=dict(record.metadata))
                    elif isinstance(record, Message):
                        writer.add_message(channel_ids[record.channel_id], log_time=record.log_time, data=record.data,
                                           publish_time=record.publish_time, sequence=record.sequence)
                        messages += 1
                    elif isinstance(record, Metadata):
                        writer.add_metadata(record.name, dict(record.metadata))
                        metadata += 1
                    elif isinstance(record, Attachment):
                        writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                              record.data)
                        attachments += 1
                writer.finish()
        except OSError as exc:  # the writes, or the flush when the file closes (a full disk, /dev/full)
            raise SinkError(f"writing {str(out)!r} failed ({exc.strerror or exc}); free space or pass another "
                            f"--out (the recording {str(path)!r} is unchanged)") from None
    return RecoveryResult(messages=messages, metadata=metadata, attachments=attachments, source=info)


def add_inspect_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream inspect``."""
    parser = subparsers.add_parser("inspect", help="summarize an MCAP recording and say whether it is complete",
                                   description="List topics, schemas, message counts, time span and frame rate of "
                                               "an MCAP file; a cut-off file is read up to the cut.")
    parser.add_argument("recording", help="the .mcap file")
    return parser


def run_inspect(args: argparse.Namespace) -> int:
    """Print the inspection of ``args.recording``; exit 0 when complete, 1 when truncated or damaged."""
    info = inspect_mcap(args.recording)
    print(format_inspection(info))
    return 0 if info.complete else 1


def add_recover_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream recover``."""
    parser = subparsers.add_parser("recover", help="copy the intact messages of a cut-off MCAP into a new file",
                                   description="Copy every complete message (and its schema and channel) before "
                                               "the cut into a new, finalized MCAP file.")
    parser.add_argument("recording", help="the damaged .mcap file")
    parser.add_argument("--out", required=True, help="where to write the recovered .mcap")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --out even if it is not an MCAP file")
    return parser


def run_recover(args: argparse.Namespace) -> int:
    """Recover ``args.recording`` into ``args.out`` and print how many messages were kept."""
    result = recover_mcap(args.recording, args.out, force=args.force)
    state = "complete" if result.source.complete else result.source.problem
    print(f"{args.recording}: {state}")
    print(f"kept {result.messages} messages on {_topics(len(result.source.topics))}, {result.metadata} metadata, "
          f"{result.attachments} attachments -> {args.out}")
    return 0
