"""Messages between the pipeline's process and its children: a header, JSON fields, raw array buffers.

Used by the Rerun sink's logging child (:mod:`stream.sinks.rerun_child`) and the SFS worker
(:mod:`stream.sfs_worker`).  JSON and raw bytes rather than pickle: nothing read from a pipe
can run code.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from typing import IO, Any

import numpy as np

_HEADER = struct.Struct("<II")


def write_message(stream_out: IO[bytes], kind: str, fields: Mapping[str, Any]) -> None:
    """Write one message: a header, its ``fields`` as JSON, then each array or bytes field as is.

    Top-level ``fields`` that are numpy arrays or bytes travel as raw buffers (their memory
    is written to the pipe without a copy in the interpreter); everything else must be
    JSON (NaN included).  Raw bytes and JSON rather than pickle: nothing read from the
    pipe can run code.
    """
    meta: dict[str, Any] = {}
    buffers: list[tuple[str, str | None, tuple[int, ...]]] = []
    views: list[memoryview] = []
    for name, value in fields.items():
        if isinstance(value, np.ndarray):
            value = np.ascontiguousarray(value)
            buffers.append((name, value.dtype.str, value.shape))
            # As flat bytes: a view of the same memory, also for an empty array.
            views.append(memoryview(value.reshape(-1).view(np.uint8)))
        elif isinstance(value, bytes):
            buffers.append((name, None, ()))
            views.append(memoryview(value))
        else:
            meta[name] = value
    data = json.dumps({"kind": kind, "fields": meta, "buffers": buffers}).encode()
    stream_out.write(_HEADER.pack(len(data), len(views)) + struct.pack(f"<{len(views)}Q",
                                                                        *(view.nbytes for view in views)))
    stream_out.write(data)
    for view in views:
        stream_out.write(view)
    stream_out.flush()


def read_message(stream_in: IO[bytes]) -> tuple[str, dict[str, Any]] | None:
    """The next ``(kind, fields)`` of :func:`write_message`; None at the end of the stream.

    A message cut short (its writer died while writing it) is the end of the stream too.
    """
    head = _read_exactly(stream_in, _HEADER.size)
    if head is None:
        return None
    size, count = _HEADER.unpack(head)
    lengths = _read_exactly(stream_in, 8 * count)
    data = _read_exactly(stream_in, size) if lengths is not None else None
    if lengths is None or data is None:
        return None
    meta = json.loads(data)
    fields = meta["fields"]
    for (name, dtype, shape), length in zip(meta["buffers"], struct.unpack(f"<{count}Q", lengths), strict=True):
        buffer = _read_exactly(stream_in, length)
        if buffer is None:
            return None
        fields[name] = bytes(buffer) if dtype is None else np.frombuffer(buffer, np.dtype(dtype)).reshape(shape)
    return meta["kind"], fields


def _read_exactly(stream_in: IO[bytes], size: int) -> bytearray | None:
    buffer = bytearray(size)
    view = memoryview(buffer)
    filled = 0
    while filled < size:
        count = stream_in.readinto(view[filled:])
        if not count:
            return None
        filled += count
    return buffer
