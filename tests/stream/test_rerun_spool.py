"""The Rerun child's spool (stream.sinks.rerun_spool): every byte in order, the end only after them, a bound."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from stream.sinks.rerun_sink import read_message, write_message
from stream.sinks.rerun_spool import Spool
from stream.sinks.rerun_start import PIPE_BYTES


def _pipe_writer(payloads: list[dict], *, close: bool = True) -> tuple[int, threading.Thread]:
    read_end, write_end = os.pipe()

    def write() -> None:
        with os.fdopen(write_end, "wb") as out:
            for k, fields in enumerate(payloads):
                write_message(out, "frame", fields | {"index": k})
            if not close:
                time.sleep(60)

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return read_end, thread


def test_messages_come_out_in_order_and_whole_then_the_end() -> None:
    # 40 messages of 100 kB arrays (beyond the test pipe's 64 KiB, so each spans reads): each one reads
    # back equal to what was written, in order; then the end of input, once.
    rng = np.random.default_rng(3)
    payloads = [{"depth": rng.integers(0, 4096, (180, 240)).astype(np.uint16), "jpeg": rng.bytes(5000)}
                for _ in range(40)]
    read_end, writer = _pipe_writer(payloads)
    with os.fdopen(read_end, "rb") as source:
        spool = Spool(source)
        got = []
        while (message := read_message(spool)) is not None:
            got.append(message[1])
        assert read_message(spool) is None
    writer.join(timeout=10)
    assert [g["index"] for g in got] == list(range(40))
    for g, p in zip(got, payloads, strict=True):
        assert np.array_equal(g["depth"], p["depth"]) and g["jpeg"] == p["jpeg"]


def test_it_reads_ahead_of_the_logger_while_the_logger_is_busy() -> None:
    # Nobody reads from the spool (the child importing Rerun): it still drains the pipe, so the
    # writer finishes 2 MB, 30x what the pipe alone holds, without waiting.
    payloads = [{"depth": np.zeros((180, 240), np.uint16)} for _ in range(24)]
    read_end, writer = _pipe_writer(payloads)
    with os.fdopen(read_end, "rb") as source:
        spool = Spool(source)
        writer.join(timeout=10)
        assert not writer.is_alive()
        # The last bytes may still be in the pipe when the writer returns: the spool takes them in.
        deadline = time.monotonic() + 10.0
        while spool.held < 24 * 180 * 240 * 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert spool.held >= 24 * 180 * 240 * 2


def test_at_its_limit_it_stops_reading_and_goes_on_once_read() -> None:
    # A 200 kB limit: the spool holds at most about that (plus one read), the writer waits for the
    # logger; reading everything out then lets it finish.
    payloads = [{"depth": np.ones((180, 240), np.uint16)} for _ in range(12)]
    read_end, writer = _pipe_writer(payloads)
    with os.fdopen(read_end, "rb") as source:
        spool = Spool(source, limit=200_000)
        time.sleep(0.5)
        assert writer.is_alive() and spool.held <= 200_000 + (1 << 16)
        count = 0
        while read_message(spool) is not None:
            count += 1
    writer.join(timeout=10)
    assert count == 12


def test_a_limit_below_one_byte_is_refused() -> None:
    read_end, write_end = os.pipe()
    os.close(write_end)
    with os.fdopen(read_end, "rb") as source, pytest.raises(ValueError, match="limit"):
        Spool(source, limit=0)


def test_importing_the_spool_imports_nothing_heavy() -> None:
    # The child runs `python -m stream.sinks.rerun_spool`: the spool thread starts only after the
    # `stream.sinks` package and the module are imported, so neither may import numpy (before, the
    # package did, through stream.stage, and the pipe filled while it loaded).
    code = ("import sys, stream.sinks.rerun_spool; "
            "print(sorted(m for m in ('numpy', 'cv2', 'rerun') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"


def test_a_full_pipe_is_drained_in_one_read() -> None:
    # The sink sets its pipe to PIPE_BYTES; one read of the spool takes all of it, so the thread
    # needs the interpreter lock once per full pipe, not 16 times (64 KiB reads).

    read_end, write_end = os.pipe()
    try:
        if fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, PIPE_BYTES) < PIPE_BYTES:
            pytest.skip("this system's pipes cannot hold PIPE_BYTES")
    except OSError:
        os.close(read_end)
        os.close(write_end)
        pytest.skip("this system's pipe-max-size is below PIPE_BYTES")
    assert os.write(write_end, bytes(PIPE_BYTES)) == PIPE_BYTES
    with os.fdopen(read_end, "rb") as source:
        spool = Spool(source)
        deadline = time.monotonic() + 10.0
        while spool.held < PIPE_BYTES and time.monotonic() < deadline:
            time.sleep(0.01)
        assert spool.held == PIPE_BYTES
        assert len(spool._chunks) == 1
    os.close(write_end)
