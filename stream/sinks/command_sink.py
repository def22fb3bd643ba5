"""The command link: each frame's steering command sent to a robot controller as it is computed.

``--command-out udp://HOST:PORT`` sends one JSON datagram per processed frame;
``--command-out zmq+tcp://HOST:PORT`` publishes the same messages on a ZeroMQ PUB endpoint
bound here, for any number of subscribers (optional: ``pip install pyzmq``).  A datagram
is :meth:`nav.command.NavCommand.to_json_dict` (every field; NaN as ``null``) plus:

==================  ==========================================================================
``schema``          :data:`SCHEMA`, so a receiver can refuse a layout it does not know
``seq``             integer, strictly increasing over the run: frames, heartbeats, the final stop
``sent_unix_ns``    wall clock at the send, integer ns
``age_ms``          capture (a file's frame: its release) to send, ms; ``null`` for a
                    heartbeat and the final stop, which no frame produced
``final``           true on the last datagram of the run only
``heartbeat``       true on a hold sent because no frame datagram went out for
                    :data:`HEARTBEAT_S`
==================  ==========================================================================

A frame without a command (no navigation stage), a heartbeat and the final stop are
*holds*: ``valid`` and ``advance`` false, ``steer_x``/``steer_y`` and every other number
``null``, every other flag false.

Safety semantics (the README states them as a contract):

* ``write`` sends at once from the pipeline loop on a non-blocking socket: no queue, so
  a command is as young as it can be, and a slow, absent or unreachable receiver never
  delays nor stops the run.  Send errors (``EAGAIN``, ``ECONNREFUSED``, ``ENETUNREACH``,
  ...) are counted and the first is reported once; none is raised.
* A heartbeat thread sends a hold whenever no datagram went out for :data:`HEARTBEAT_S`
  (20 Hz while nothing is processed: start-up, a camera stall, a reopen backoff).
* ``close`` sends the final stop (``final: true``) once; the pipeline closes the link
  last, on every exit path.
"""

from __future__ import annotations

import dataclasses
import errno
import ipaddress
import json
import math
import socket
import threading
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from nav.command import NavCommand
from stream.errors import ConfigError
from stream.frame import Frame
from stream.sinks.writer import WriterStats

#: Value of every datagram's ``schema`` key; bumped when a field changes meaning or goes away.
SCHEMA = "oralstream.command/1"
#: A hold goes out whenever no datagram was sent for this long (>= 10 Hz with a 2x margin).
HEARTBEAT_S = 0.05
#: Datagrams stay below a typical Ethernet MTU payload, so none is fragmented.
MAX_DATAGRAM_BYTES = 1400
#: How long ``close`` waits for the heartbeat thread before sending the final stop itself.
_JOIN_S = 1.0
#: Schemes ``--command-out`` understands: UDP datagrams to one receiver, or a ZeroMQ PUB
#: endpoint bound here for any number of subscribers (``pip install pyzmq``).
SCHEMES = ("udp", "zmq+tcp")
#: Messages a ZeroMQ subscriber may fall behind by before the newest are dropped for it.
ZMQ_HIGH_WATER_MARK = 100
#: How long closing the ZeroMQ endpoint waits to deliver what is queued (the final stop).
ZMQ_LINGER_MS = 500


@dataclass(frozen=True, slots=True)
class Destination:
    """Where a command link sends, resolved.

    Attributes
    ----------
    url : str
        As the user gave it.
    scheme : str
        ``"udp"`` or ``"zmq+tcp"``.
    host : str
        The host part (a name or an address).
    address : tuple
        The resolved socket address (``(ip, port)`` or ``(ip, port, flow, scope)``).
    family : int
        ``socket.AF_INET`` or ``socket.AF_INET6``.
    """

    url: str
    scheme: str
    host: str
    address: tuple[Any, ...]
    family: int

    @property
    def loopback(self) -> bool:
        """True when what is sent (or bound) stays on this machine.

        A UDP datagram to the unspecified address (``0.0.0.0``, ``::``) goes to this machine: the
        kernel connects such a socket to the loopback address (its peer reads ``127.0.0.1``).  A
        ZeroMQ endpoint bound to it listens on every interface instead, so it is not loopback.
        """
        ip = ipaddress.ip_address(self.address[0].split("%")[0])
        # An IPv4 address written as IPv6 (::ffff:127.0.0.1) is judged as the IPv4 one it is.
        ip = getattr(ip, "ipv4_mapped", None) or ip
        return ip.is_loopback or (self.scheme == "udp" and ip.is_unspecified)

    def describe(self) -> str:
        """One line: where the datagrams go and whether they leave this machine."""
        ip, port = self.address[0], self.address[1]
        if self.scheme == "udp":
            reach = "loopback: this machine only" if self.loopback else \
                "NOT loopback: the commands leave this machine, unauthenticated and unencrypted"
            return f"command link: sending each steering command to {self.url} ({ip} port {port}; {reach})"
        reach = "loopback only: subscribers on this machine" if self.loopback else \
            "NOT loopback: any machine that reaches it may subscribe, unauthenticated and unencrypted"
        return f"command link: publishing each steering command on {self.url} (ZeroMQ PUB bound to {ip} port {port}; " \
               f"{reach})"


def parse_url(url: str, *, flag: str = "--command-out") -> tuple[str, str, int]:
    """``(scheme, host, port)`` of ``udp://HOST:PORT`` or ``zmq+tcp://HOST:PORT`` (IPv6 as ``[::1]``).

    Raises
    ------
    ConfigError
        Not of that form, another scheme, or a port outside 1..65535.
    """
    example = f"e.g. {flag} udp://127.0.0.1:9870"
    try:
        parts = urlsplit(url)
    except ValueError as exc:  # an unclosed IPv6 bracket: 'udp://[::1'
        raise ConfigError(f"{flag} {url!r} is not a URL ({exc}); {example} (IPv6: udp://[::1]:9870)") from None
    if parts.scheme not in SCHEMES:
        scheme = f"scheme {parts.scheme!r}" if parts.scheme else "no scheme"
        raise ConfigError(f"{flag} {url!r} has {scheme}; write udp://HOST:PORT (or zmq+tcp://HOST:PORT), {example}")
    try:
        port = parts.port
    except ValueError:
        port = 0
    if not parts.hostname or not port or parts.path not in ("", "/") or parts.query or parts.fragment \
            or parts.username or parts.password:
        raise ConfigError(f"{flag} {url!r} is not {parts.scheme}://HOST:PORT with a port in 1..65535; {example} "
                          "(IPv6: udp://[::1]:9870)")
    return parts.scheme, parts.hostname, port


def resolve(url: str, *, flag: str = "--command-out") -> Destination:
    """Check ``url`` and resolve its host now, so a typo fails before the first frame.

    Raises
    ------
    ConfigError
        Malformed, unknown scheme, or a host that does not resolve.
    """
    scheme, host, port = parse_url(url, flag=flag)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as error:
        reason = error.strerror if isinstance(error, socket.gaierror) else str(error)
        raise ConfigError(f"{flag} {url!r}: host {host!r} does not resolve ({reason}); pass an IP address "
                          "or a resolvable host name") from None
    family, _, _, _, address = infos[0]
    return Destination(url=url, scheme=scheme, host=host, address=tuple(address), family=family)


class _UdpTransport:
    """A non-blocking UDP socket connected to the destination."""

    def __init__(self, destination: Destination) -> None:
        try:
            self._socket = socket.socket(destination.family, socket.SOCK_DGRAM)  # no IPv6 here: EAFNOSUPPORT
        except OSError as error:
            raise ConfigError(f"--command-out {destination.url!r}: cannot send to {destination.address[0]} "
                              f"({error.strerror}); check the address and the network") from None
        self._socket.setblocking(False)
        try:
            # A connected UDP socket hears the receiver's "port unreachable" as ECONNREFUSED
            # on a later send, which is then counted.
            self._socket.connect(destination.address)
        except OSError as error:
            self._socket.close()
            raise ConfigError(f"--command-out {destination.url!r}: cannot send to {destination.address[0]} "
                              f"({error.strerror}); check the address and the network") from None

    def send(self, payload: bytes) -> None:
        """Send one datagram; raises OSError (``BlockingIOError`` when the buffer is full)."""
        self._socket.send(payload)

    def close(self) -> None:
        self._socket.close()


class _ZmqTransport:
    """A ZeroMQ PUB socket bound to the destination: each message goes to every subscriber.

    ZeroMQ queues at most :data:`ZMQ_HIGH_WATER_MARK` messages per subscriber and then drops
    (PUB never blocks); the send is non-blocking all the same.  Only this class imports ``zmq``.
    """

    def __init__(self, destination: Destination) -> None:
        try:
            import zmq
        except ImportError:
            raise ConfigError(f"--command-out {destination.url!r} needs ZeroMQ: pip install pyzmq (or "
                              "'oralstream[zmq]'), or use udp://HOST:PORT") from None
        self._zmq = zmq
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.PUB)
        self._socket.setsockopt(zmq.SNDHWM, ZMQ_HIGH_WATER_MARK)
        self._socket.setsockopt(zmq.LINGER, ZMQ_LINGER_MS)
        ip = destination.address[0]
        if destination.family == socket.AF_INET6:
            self._socket.setsockopt(zmq.IPV6, 1)
            ip = f"[{ip}]"
        try:
            self._socket.bind(f"tcp://{ip}:{destination.address[1]}")
        except zmq.ZMQError as error:
            self.close()
            raise ConfigError(f"--command-out {destination.url!r}: cannot bind the ZeroMQ endpoint ({error}); "
                              "pick a free port on an address of this machine") from None

    def send(self, payload: bytes) -> None:
        """Publish one message without waiting; a ZeroMQ error is raised as OSError."""
        try:
            self._socket.send(payload, self._zmq.NOBLOCK)
        except self._zmq.ZMQError as error:
            raise OSError(error.errno, str(error)) from None

    def close(self) -> None:
        self._socket.close()  # waits up to ZMQ_LINGER_MS to deliver the final stop
        self._context.term()


def _hold_template() -> dict[str, Any]:
    """Every ``NavCommand`` field as a hold: flags false, sequences (an outline) empty, everything else ``null``.

    Built from the dataclass, so fields added to ``NavCommand`` appear in holds too.
    """
    def hold_value(kind: Any) -> Any:
        if kind is bool:
            return False
        return [] if typing.get_origin(kind) in (tuple, list) else None

    hints = typing.get_type_hints(NavCommand)
    return {field.name: hold_value(hints[field.name]) for field in dataclasses.fields(NavCommand)}


class CommandSink:
    """Sink that sends every frame's command as one JSON datagram (see the module docstring).

    The socket is opened and the heartbeat started in the constructor, so holds go out
    while the rest of the run opens (a camera may take seconds).

    Parameters
    ----------
    url : str
        ``udp://HOST:PORT``, or ``zmq+tcp://HOST:PORT`` for a ZeroMQ PUB endpoint bound here.
    log : callable (str) -> None
        Receives where it sends (once) and the first send error.
    heartbeat_s : float
        Silence after which a heartbeat hold is sent.

    Raises
    ------
    ConfigError
        A malformed URL, an unknown scheme or a host that does not resolve.
    """

    def __init__(self, url: str, *, log: Callable[[str], None], heartbeat_s: float = HEARTBEAT_S) -> None:
        if not heartbeat_s > 0.0:
            raise ConfigError(f"heartbeat_s must be > 0 seconds, got {heartbeat_s!r}")
        self.destination = resolve(url)
        self.name = f"command {url}"
        self._log = log
        self._heartbeat_s = heartbeat_s
        self._hold = _hold_template()
        # Guards seq, the counts and the send itself, so seq order is send order.
        self._lock = threading.Lock()
        self._seq = 0
        self._last_send = time.monotonic()
        self._written = 0
        self._errors = 0
        self._heartbeats = 0
        self._reported_error = False
        self._final_sent = False
        self._closing = threading.Event()
        transports = {"udp": _UdpTransport, "zmq+tcp": _ZmqTransport}
        self._transport = transports[self.destination.scheme](self.destination)
        log(self.destination.describe())
        self._thread = threading.Thread(target=self._beat, name=f"oralstream-{self.name}", daemon=True)
        self._thread.start()

    # -- datagrams -------------------------------------------------------------------------------------

    def _send(self, body: dict[str, Any], *, capture_ns: int | None, final: bool = False,
              heartbeat: bool = False) -> bool:
        """Number, stamp and send one datagram; False if it was not sent (after the final stop, or an error)."""
        with self._lock:
            if self._final_sent:
                return False
            now_ns = time.monotonic_ns()
            datagram = {"schema": SCHEMA, **body, "seq": self._seq, "sent_unix_ns": time.time_ns(),
                        "age_ms": None if capture_ns is None else (now_ns - capture_ns) / 1e6,
                        "final": final, "heartbeat": heartbeat}
            self._seq += 1
            self._last_send = now_ns / 1e9
            try:
                self._transport.send(encode(datagram))
            except OSError as error:
                self._errors += 1
                report, self._reported_error = not self._reported_error, True
                problem = f"{errno.errorcode.get(error.errno or 0, 'error')}: {error.strerror}"
            else:
                return True
            finally:
                # Set once the send was attempted, so an interrupt before it cannot skip the final stop.
                self._final_sent = final
        if report:
            self._log(f"{self.name}: send failed ({problem}); the run goes on, later failures are only counted")
        return False

    def write(self, frame: Frame) -> None:
        """Send ``frame``'s command (a hold when it has none); never blocks, never raises for the receiver."""
        body = self._hold if frame.nav is None else frame.nav.to_json_dict()
        if frame.nav is None:
            body = {**body, "frame": frame.index, "timestamp_ns": frame.timestamp_ns}
        if self._send(body, capture_ns=frame.capture_ns or None):
            with self._lock:
                self._written += 1

    def _beat(self) -> None:
        """Heartbeat thread: a hold whenever no datagram went out for ``heartbeat_s``."""
        wait_s = 0.0
        while not self._closing.wait(wait_s):
            with self._lock:
                silent_s = time.monotonic() - self._last_send
            if silent_s >= self._heartbeat_s:
                if self._send(self._hold, capture_ns=None, heartbeat=True):
                    with self._lock:
                        self._heartbeats += 1
                silent_s = 0.0
            wait_s = max(0.0, self._heartbeat_s - silent_s)

    # -- Sink protocol ---------------------------------------------------------------------------------

    def stats(self) -> WriterStats:
        """``written``: frame datagrams sent; ``errors``: datagrams of any kind the OS refused."""
        with self._lock:
            return WriterStats(written=self._written, dropped_overflow=0, errors=self._errors, failure=None)

    @property
    def heartbeats(self) -> int:
        """Heartbeat holds sent so far."""
        with self._lock:
            return self._heartbeats

    def close(self) -> None:
        """Stop the heartbeat and send the final stop, once; idempotent."""
        if self._closing.is_set():
            return
        self._closing.set()
        try:
            self._thread.join(_JOIN_S)
        finally:
            # Even when a second Ctrl-C interrupts the join, the final stop goes out.
            self._send(self._hold, capture_ns=None, final=True)
            self._transport.close()


def encode(datagram: dict[str, Any]) -> bytes:
    """Compact JSON bytes of ``datagram``.

    Floats keep 7 significant digits (a steering command needs no more, and a 32-point
    outline then fits in :data:`MAX_DATAGRAM_BYTES`); a non-finite one is sent as ``null``,
    numpy scalars as their Python value.
    """
    return json.dumps(_plain(datagram), separators=(",", ":"), allow_nan=False, default=_scalar).encode()


def _plain(value: Any) -> Any:
    if isinstance(value, float):
        return float(f"{value:.7g}") if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    return value


def _scalar(value: Any) -> Any:
    """``json`` fallback: a numpy scalar becomes its Python value (then made finite), anything else its text."""
    item = getattr(value, "item", None)
    return _plain(item()) if callable(item) else str(value)


def open_command_links(urls: Sequence[str], *, log: Callable[[str], None]) -> list[CommandSink]:
    """A :class:`CommandSink` per URL; those opened before a bad one are closed (final stop) first."""
    links: list[CommandSink] = []
    try:
        for url in urls:
            links.append(CommandSink(url, log=log))
    except ConfigError:
        for link in links:
            link.close()
        raise
    return links
