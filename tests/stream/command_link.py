"""Test helpers of the command link: a real UDP listener on loopback that keeps every datagram."""

from __future__ import annotations

import json
import socket
import threading
import time
from typing import Any


def _no_nan(text: str) -> float:
    raise AssertionError(f"datagram holds {text}, which is not JSON")


class Listener:
    """A UDP socket bound to an ephemeral loopback port, collecting datagrams on a thread.

    Attributes
    ----------
    url : str
        ``udp://127.0.0.1:PORT`` to pass to ``--command-out``.
    datagrams : list of dict
        Decoded strictly (NaN or Infinity fail the test), in arrival order.
    arrivals : list of float
        ``time.monotonic()`` at each arrival.
    sizes : list of int
        Bytes of each datagram.
    """

    def __init__(self) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(("127.0.0.1", 0))
        self._socket.settimeout(0.05)
        self.url = f"udp://127.0.0.1:{self._socket.getsockname()[1]}"
        self.datagrams: list[dict[str, Any]] = []
        self.arrivals: list[float] = []
        self.sizes: list[int] = []
        self._closed = threading.Event()
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while not self._closed.is_set():
            try:
                payload = self._socket.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._changed:
                self.arrivals.append(time.monotonic())
                self.sizes.append(len(payload))
                self.datagrams.append(json.loads(payload, parse_constant=_no_nan))
                self._changed.notify_all()

    def wait_for_final(self, timeout: float = 10.0) -> list[dict[str, Any]]:
        """Wait for a datagram with ``final: true``; returns all datagrams so far."""
        with self._changed:
            assert self._changed.wait_for(lambda: any(d["final"] for d in self.datagrams), timeout), \
                f"no final stop within {timeout:g} s; got {len(self.datagrams)} datagrams"
            return list(self.datagrams)

    def close(self) -> None:
        self._closed.set()
        self._thread.join(5.0)
        self._socket.close()


def free_udp_url() -> str:
    """A loopback URL that nothing listens on (the port was just free)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    return f"udp://127.0.0.1:{port}"


def assert_ends_with_one_final_stop(datagrams: list[dict[str, Any]]) -> None:
    """The safety contract: seq strictly increasing from 0, the last datagram a stop, the only final one."""
    seqs = [d["seq"] for d in datagrams]
    assert seqs == list(range(len(seqs))), "seq must increase by one from 0 (no loss on loopback)"
    last = datagrams[-1]
    assert last["final"] is True and last["advance"] is False and last["valid"] is False
    assert last["steer_x"] is None and last["steer_y"] is None and last["heartbeat"] is False
    assert sum(d["final"] for d in datagrams) == 1
