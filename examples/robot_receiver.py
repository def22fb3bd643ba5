"""Reference receiver of oralstream's command link (``--command-out udp://HOST:PORT``).

Run it beside a run, in its own terminal::

    python examples/robot_receiver.py --listen udp://127.0.0.1:9870
    oralstream --source recordings/oral_elbow_pass.avi --command-out udp://127.0.0.1:9870

It prints one line per datagram, and acts the way a robot controller should:

* **watchdog**: more than :data:`WATCHDOG_S` (200 ms) without a datagram is a stop; it
  prints ``STOP (watchdog)`` once per silence (a heartbeat arrives at >= 10 Hz while the
  run is alive, so silence means the sender or the network is gone);
* **holds**: a heartbeat, a frame without a valid command and the final stop are holds:
  never move on them;
* **staleness**: a valid command whose ``age_ms`` (capture to send, measured on the sender's
  own clock, so no clock needs to be shared) is over :data:`MAX_AGE_MS` (150 ms, ``--max-age-ms``)
  is a hold too: it describes where the lumen was, and the tip has moved since;
* **sequence**: ``seq`` must increase by one; a gap (lost datagrams) or a datagram out of
  order is reported;
* **exit status**: 0 when it received the final stop (``final: true``), 3 when its own
  ``--timeout`` ended it without one, 130 on Ctrl-C, 2 on a bad ``--listen``.

It needs only the standard library (a robot controller need not install oralstream);
runnable as ``python examples/robot_receiver.py`` or ``python -m examples.robot_receiver``.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

#: Silence after which the receiver treats the link as dead and stops.
WATCHDOG_S = 0.2
#: A valid command older than this (its ``age_ms``) is a hold: 4.5 frames at 30 fps.
MAX_AGE_MS = 150.0
#: The datagram layout this receiver understands (``stream.sinks.command_sink.SCHEMA``).
SCHEMA = "oralstream.command/1"
EXIT_FINAL = 0
EXIT_BAD_ARGUMENT = 2
EXIT_NO_FINAL = 3
EXIT_INTERRUPTED = 130
_POLL_S = 0.02


def parse_listen(url: str) -> tuple[str, int]:
    """``(host, port)`` of ``udp://HOST:PORT`` (IPv6 as ``udp://[::1]:PORT``); ValueError otherwise."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "udp" or not parts.hostname or port is None:
        raise ValueError(f"--listen {url!r} is not udp://HOST:PORT; e.g. --listen udp://127.0.0.1:9870")
    return parts.hostname, port


def _number(value: Any) -> str:
    return "null" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:+.3f}"


def is_stale(datagram: dict[str, Any], max_age_ms: float = MAX_AGE_MS) -> bool:
    """True when ``datagram`` is a frame's command older than ``max_age_ms`` (a hold, whatever it says)."""
    age = datagram.get("age_ms")
    return isinstance(age, int | float) and not (age <= max_age_ms)  # NaN or inf is stale too


def describe(datagram: dict[str, Any], max_age_ms: float = MAX_AGE_MS) -> str:
    """One printed line for ``datagram``."""
    seq = datagram.get("seq")
    if datagram.get("final"):
        return f"seq {seq}: FINAL STOP (the run ended)"
    if datagram.get("heartbeat"):
        return f"seq {seq}: hold (heartbeat: alive, no guidance)"
    age = datagram.get("age_ms")
    age_text = "n/a" if age is None else f"{age:.1f} ms"
    if not datagram.get("valid"):
        return f"seq {seq}: frame {datagram.get('frame')}: hold (no valid measurement), age {age_text}"
    if is_stale(datagram, max_age_ms):
        return f"seq {seq}: frame {datagram.get('frame')}: hold (stale: age {age_text} > {max_age_ms:g} ms)"
    move = "advance" if datagram.get("advance") else "steer only"
    return (f"seq {seq}: frame {datagram.get('frame')}: steer ({_number(datagram.get('steer_x'))}, "
            f"{_number(datagram.get('steer_y'))}) {move}, confidence {_number(datagram.get('confidence'))}, "
            f"age {age_text}")


@dataclass
class Tally:
    """What the receiver saw."""

    datagrams: int = 0
    frames: int = 0
    heartbeats: int = 0
    gaps: int = 0
    lost: int = 0
    out_of_order: int = 0
    invalid: int = 0
    stale: int = 0
    watchdog_stops: int = 0
    final: bool = False


class Receiver:
    """The receiver's logic without the socket: feed it datagrams and clock ticks.

    Parameters
    ----------
    say : callable (str) -> None
        Where lines go.
    quiet : bool
        Print only the watchdog, sequence problems and the final stop, not every command.
    watchdog_s : float
        Silence after which it stops.
    max_age_ms : float
        A valid command older than this is a hold (:func:`is_stale`).
    """

    def __init__(self, say: Callable[[str], None], *, quiet: bool = False, watchdog_s: float = WATCHDOG_S,
                 max_age_ms: float = MAX_AGE_MS) -> None:
        self.tally = Tally()
        self.max_age_ms = max_age_ms
        self.last: dict[str, Any] | None = None
        self._say = say
        self._quiet = quiet
        self._watchdog_s = watchdog_s
        self._last_seq: int | None = None
        self._last_arrival: float | None = None
        self._stopped_by_watchdog = False

    def handle(self, payload: bytes, now: float) -> dict[str, Any] | None:
        """Take one datagram that arrived at ``now`` (monotonic s); returns it decoded, or None if unusable."""
        tally = self.tally
        tally.datagrams += 1
        if self._stopped_by_watchdog:
            self._say(f"link back after {now - (self._last_arrival or now):.3f} s of silence")
            self._stopped_by_watchdog = False
        self._last_arrival = now
        try:
            datagram = json.loads(payload)
            seq = datagram["seq"]
            if datagram.get("schema") != SCHEMA or not isinstance(seq, int):
                raise ValueError(f"schema {datagram.get('schema')!r}")
        except (ValueError, KeyError, TypeError) as error:
            tally.invalid += 1
            self._say(f"ignored a datagram that is not an oralstream command ({error})")
            return None
        if self._last_seq is not None:
            if seq <= self._last_seq:
                tally.out_of_order += 1
                self._say(f"seq {seq} after seq {self._last_seq}: out of order or repeated; ignored")
                return None
            if seq > self._last_seq + 1:
                tally.gaps += 1
                tally.lost += seq - self._last_seq - 1
                self._say(f"gap: seq {self._last_seq} -> {seq} ({seq - self._last_seq - 1} lost)")
        self._last_seq = seq
        self.last = datagram
        if datagram.get("heartbeat"):
            tally.heartbeats += 1
        elif not datagram.get("final"):
            tally.frames += 1
            if datagram.get("valid") and is_stale(datagram, self.max_age_ms):
                tally.stale += 1
        if datagram.get("final"):
            tally.final = True
        if not self._quiet or datagram.get("final"):
            self._say(describe(datagram, self.max_age_ms))
        return datagram

    def may_move(self, now: float) -> bool:
        """True when the last datagram is a fresh, valid frame command at ``now`` (monotonic s): the only
        kind a robot may act on.  Fresh: its ``age_ms`` plus the time since it arrived within ``max_age_ms``."""
        last = self.last
        if (last is None or self._stopped_by_watchdog or last.get("final") or last.get("heartbeat")
                or not last.get("valid") or self._last_arrival is None):
            return False
        waited_ms = 1e3 * (now - self._last_arrival)
        return not is_stale(last, self.max_age_ms - waited_ms)

    def tick(self, now: float) -> None:
        """Check the watchdog at ``now``; prints ``STOP (watchdog)`` once per silence."""
        if self._last_arrival is None or self._stopped_by_watchdog or self.tally.final:
            return
        if now - self._last_arrival > self._watchdog_s:
            self._stopped_by_watchdog = True
            self.tally.watchdog_stops += 1
            self._say(f"STOP (watchdog): no datagram for {1000 * self._watchdog_s:.0f} ms")

    def summary(self) -> str:
        """The closing line."""
        t = self.tally
        return (f"receiver: {t.datagrams} datagrams ({t.frames} frame commands, {t.heartbeats} heartbeats), "
                f"{t.gaps} gaps ({t.lost} lost), {t.out_of_order} out of order, {t.invalid} invalid, {t.stale} stale, "
                f"{t.watchdog_stops} watchdog stops, final stop {'received' if t.final else 'NOT received'}")


def listen(url: str, *, timeout_s: float | None = None, quiet: bool = False,
           say: Callable[[str], None] = print, ready: Callable[[], None] | None = None,
           max_age_ms: float = MAX_AGE_MS) -> int:
    """Receive on ``url`` until the final stop or ``timeout_s``; returns the exit status.

    ``ready`` is called once the socket is bound (tests start the sender then).
    """
    host, port = parse_listen(url)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    receiver = Receiver(say, quiet=quiet, max_age_ms=max_age_ms)
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.bind((host, port))
        sock.settimeout(_POLL_S)
        say(f"receiver: listening on {url} (watchdog {1000 * WATCHDOG_S:.0f} ms)")
        if ready is not None:
            ready()
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not receiver.tally.final:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                say(f"receiver: timeout after {timeout_s:g} s without a final stop")
                say(receiver.summary())
                return EXIT_NO_FINAL
            try:
                payload = sock.recv(65536)
            except TimeoutError:
                receiver.tick(time.monotonic())
                continue
            receiver.handle(payload, time.monotonic())
            receiver.tick(time.monotonic())
    say(receiver.summary())
    return EXIT_FINAL


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description="Receive and print oralstream's steering commands; exit 0 on "
                                                 "the final stop, 3 on --timeout without it.")
    parser.add_argument("--listen", default="udp://127.0.0.1:9870", metavar="URL",
                        help="udp://HOST:PORT to bind (default udp://127.0.0.1:9870)")
    parser.add_argument("--timeout", type=float, metavar="S", help="give up after S seconds (exit 3)")
    parser.add_argument("--quiet", action="store_true", help="print only the watchdog, gaps and the final stop")
    parser.add_argument("--max-age-ms", type=float, default=MAX_AGE_MS, metavar="MS",
                        help=f"a valid command older than MS is a hold (default {MAX_AGE_MS:g})")
    args = parser.parse_args(argv)
    if not (0 < args.max_age_ms < math.inf):
        print(f"robot_receiver: error: --max-age-ms {args.max_age_ms!r} must be a positive number of ms, "
              f"e.g. --max-age-ms {MAX_AGE_MS:g}", file=sys.stderr)
        return EXIT_BAD_ARGUMENT
    try:
        parse_listen(args.listen)
    except ValueError as error:
        print(f"robot_receiver: error: {error}", file=sys.stderr)
        return EXIT_BAD_ARGUMENT
    try:
        return listen(args.listen, timeout_s=args.timeout, quiet=args.quiet, max_age_ms=args.max_age_ms,
                      say=lambda line: print(line, flush=True))
    except OSError as error:
        print(f"robot_receiver: error: cannot listen on {args.listen} ({error.strerror}); pick a free port",
              file=sys.stderr)
        return EXIT_BAD_ARGUMENT
    except KeyboardInterrupt:
        print("robot_receiver: interrupted (no final stop)", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
