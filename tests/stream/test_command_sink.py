"""The command link on loopback with real sockets: one datagram per frame, holds, bad URLs, absent receivers."""

from __future__ import annotations

import dataclasses
import json
import math
import time
import typing
from pathlib import Path

import numpy as np
import pytest

from nav.command import NavCommand
from stream.cli import EXIT_ERROR, main
from stream.config import AppConfig, PipelineConfig, SinkConfig, load_config
from stream.errors import ConfigError
from stream.frame import Frame
from stream.mcap_schema import TOPIC_NAV
from stream.pipeline import run_pipeline
from stream.sinks.command_sink import MAX_DATAGRAM_BYTES, SCHEMA, CommandSink, encode, resolve
from tests.reliability.helpers import RecordingSink, nav_commands, topic_counts
from tests.stream.command_link import Listener, assert_ends_with_one_final_stop, free_udp_url

EXTRA_KEYS = {"schema", "seq", "sent_unix_ns", "age_ms", "final", "heartbeat"}
NAV_TYPES = typing.get_type_hints(NavCommand)


@pytest.fixture
def listener() -> typing.Iterator[Listener]:
    receiver = Listener()
    yield receiver
    receiver.close()


def link_config(*urls: str, pace: str = "asap", **sinks: typing.Any) -> AppConfig:
    return AppConfig(pipeline=PipelineConfig(pace=pace), sinks=SinkConfig(headless=True, command_out=urls, **sinks))


def _matches(sent: typing.Any, value: typing.Any) -> bool:
    if isinstance(value, float):
        return sent is None if not math.isfinite(value) else math.isclose(sent, value, rel_tol=1e-6, abs_tol=1e-12)
    if isinstance(value, (tuple, list)):  # JSON has lists only (the outline's points are pairs)
        return isinstance(sent, list) and len(sent) == len(value) and all(map(_matches, sent, value))
    return sent == value


def test_one_datagram_per_frame_in_order_with_every_field_typed_and_nan_as_null(listener, make_clip,
                                                                                monkeypatch) -> None:
    recorder = RecordingSink()
    from stream import sinks as sinks_module

    monkeypatch.setattr(sinks_module, "open_sinks", lambda config, log, live, info=None: [recorder])
    result = run_pipeline(link_config(listener.url), source=str(make_clip(frames=12)))
    datagrams = listener.wait_for_final()
    assert_ends_with_one_final_stop(datagrams)
    frames = [d for d in datagrams if not d["heartbeat"] and not d["final"]]
    assert [d["frame"] for d in frames] == list(range(12)) == [f.index for f in recorder.frames]
    nulls = 0
    for datagram, frame in zip(frames, recorder.frames, strict=True):
        assert set(datagram) == EXTRA_KEYS | {field.name for field in dataclasses.fields(NavCommand)}
        assert datagram["schema"] == SCHEMA and isinstance(datagram["sent_unix_ns"], int)
        assert 0.0 <= datagram["age_ms"] < 60_000.0
        for name, value in frame.nav.to_json_dict().items():
            assert _matches(datagram[name], getattr(frame.nav, name)), name
            kind = NAV_TYPES[name]
            # A tuple field (the outline) is a JSON list; the others are their own type.
            expected = list if typing.get_origin(kind) in (tuple, list) else kind
            assert datagram[name] is None or isinstance(datagram[name], expected), name
            nulls += datagram[name] is None and value is None
    assert nulls > 0, "the clip should have NaN fields (e.g. innovation_nis at the filter's start)"
    assert all(size < MAX_DATAGRAM_BYTES for size in listener.sizes)
    # seq increases over the whole run, wall-clock stamps never go back.
    sent = [d["sent_unix_ns"] for d in datagrams]
    assert sent == sorted(sent)
    assert result.stats["sinks"][f"command {listener.url}"] == {"given": 12, "written": 12, "dropped": 0,
                                                                "errors": 0, "failure": None}


def test_a_frame_without_a_command_is_sent_as_a_hold(listener) -> None:
    link = CommandSink(listener.url, log=lambda line: None)
    frame = Frame(index=7, timestamp_ns=123, image=np.zeros((8, 8), np.uint8), source="x",
                  capture_ns=time.monotonic_ns())
    link.write(frame)
    link.close()
    link.close()  # idempotent: one final stop only
    datagrams = listener.wait_for_final()
    hold = next(d for d in datagrams if d["frame"] == 7)
    assert hold["valid"] is False and hold["advance"] is False and hold["steer_x"] is None
    assert hold["timestamp_ns"] == 123 and hold["heartbeat"] is False and hold["age_ms"] >= 0.0
    assert_ends_with_one_final_stop(datagrams)


class _WideNav:
    """A command with the most a datagram must carry: every field, and a 32-point outline of long floats."""

    def to_json_dict(self) -> dict[str, typing.Any]:
        base = {name: -0.123456789123 if kind is float else (True if kind is bool else -123456789)
                for name, kind in NAV_TYPES.items()}
        angles = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
        outline = [(-0.123456789 + 0.1 * np.cos(a), -0.98765432 + 0.1 * np.sin(a)) for a in angles]
        return {**base, "reason": "low_confidence", "margin": float("nan"), "runner_up_x": -0.5555555555,
                "runner_up_y": -0.4444444444, "outline": outline, "at_rim": np.bool_(True)}


def test_a_datagram_with_a_32_point_outline_stays_under_1400_bytes_and_valid_json(listener) -> None:
    link = CommandSink(listener.url, log=lambda line: None)
    frame = Frame(index=1, timestamp_ns=1, image=np.zeros((8, 8), np.uint8), source="x", capture_ns=1,
                  nav=typing.cast(NavCommand, _WideNav()))
    link.write(frame)
    link.close()
    datagrams = listener.wait_for_final()
    sent = next(d for d in datagrams if d["frame"] == -123456789)
    assert len(sent["outline"]) == 32 and sent["margin"] is None and sent["at_rim"] is True
    assert max(listener.sizes) < MAX_DATAGRAM_BYTES
    assert len(encode({"x": [float("inf"), np.float32(np.nan)]})) == len(b'{"x":[null,null]}')


@pytest.mark.parametrize(("url", "message"), [
    ("udp://127.0.0.1", "not udp://HOST:PORT"),
    ("udp://127.0.0.1:0", "not udp://HOST:PORT"),
    ("udp://127.0.0.1:65536", "not udp://HOST:PORT"),
    ("udp://127.0.0.1:port", "not udp://HOST:PORT"),
    ("udp://:9870", "not udp://HOST:PORT"),
    ("udp://127.0.0.1:9870/robot", "not udp://HOST:PORT"),
    ("udp://[::1", "is not a URL"),
    ("udp://[::1:9870", "is not a URL"),
    ("tcp://127.0.0.1:9870", "has scheme 'tcp'"),
    ("127.0.0.1:9870", "has no scheme"),
    ("robot", "has no scheme"),
    ("udp://no-such-host.invalid:9870", "does not resolve"),
])
def test_a_bad_url_is_one_config_error_before_anything_opens(url: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as caught:
        resolve(url)
    assert repr(url) in str(caught.value) and "\n" not in str(caught.value)


def test_good_urls_resolve_ipv4_ipv6_and_names() -> None:
    assert resolve("udp://127.0.0.1:9870").address == ("127.0.0.1", 9870)
    assert resolve("udp://[::1]:9870").address[:2] == ("::1", 9870)
    assert resolve("udp://localhost:65535").loopback
    assert not resolve("udp://192.0.2.7:9870").loopback  # TEST-NET-1: never routed, fine to resolve
    # An IPv4 address in IPv6 form is the IPv4 one (main called ::ffff:127.0.0.1 "NOT loopback").
    assert resolve("udp://[::ffff:127.0.0.1]:9870").loopback
    assert not resolve("udp://[::ffff:192.0.2.7]:9870").loopback


def test_udp_to_the_unspecified_address_is_labelled_as_this_machine_and_arrives_there(listener, make_clip) -> None:
    # The kernel connects a UDP socket aimed at 0.0.0.0 to 127.0.0.1: the datagrams reach a
    # loopback listener, so the line must not say they leave the machine.  Before, it said
    # "NOT loopback".  A ZeroMQ endpoint bound to 0.0.0.0 listens on every interface: not loopback.
    port = int(listener.url.rsplit(":", 1)[1])
    url = f"udp://0.0.0.0:{port}"
    assert resolve(url).loopback and not resolve("zmq+tcp://0.0.0.0:9870").loopback
    logs: list[str] = []
    run_pipeline(link_config(url), source=str(make_clip(frames=3)), log=logs.append)
    where = [line for line in logs if line.startswith("command link: sending")]
    assert len(where) == 1 and "loopback: this machine only" in where[0], where
    frames = [d["frame"] for d in listener.wait_for_final() if not d["heartbeat"] and not d["final"]]
    assert frames == [0, 1, 2]


def test_the_cli_rejects_a_bad_url_with_exit_2_in_one_line_before_reading_the_source(tmp_path, capsys) -> None:
    # The source does not even exist: the command link is checked first, so its error is the one shown.
    status = main(["--source", str(tmp_path / "missing.avi"), "--headless", "--command-out", "udp://robot"])
    err = capsys.readouterr().err
    assert status == EXIT_ERROR
    assert err.count("\n") == 1 and err.startswith("oralstream: error: --command-out 'udp://robot'")


@pytest.mark.parametrize(("url", "why"), [("udp://255.255.255.255:9870", "Permission denied"),
                                          ("udp://[fe80::1]:9870", "")])  # EINVAL, or no IPv6 at all
def test_an_address_the_socket_cannot_send_to_is_one_line_and_exit_2(url: str, why: str, tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    # A broadcast address (the socket has no SO_BROADCAST) and a link-local IPv6 address without its
    # interface (%eth0): the connect fails.  Before, the clean-up named a missing attribute: a traceback.
    status = main(["--source", str(tmp_path / "missing.avi"), "--headless", "--command-out", url])
    err = capsys.readouterr().err
    assert status == EXIT_ERROR
    assert err.count("\n") == 1 and err.startswith(f"oralstream: error: --command-out {url!r}: cannot send to"), err
    assert why in err and "check the address" in err


def test_the_same_destination_twice_is_rejected() -> None:
    with pytest.raises(ConfigError, match="twice"):
        load_config(overrides={"sinks": {"command_out": ["udp://127.0.0.1:9870", "udp://127.0.0.1:9870"]}})


def test_the_run_says_once_where_it_sends_and_whether_that_leaves_the_machine(listener, make_clip) -> None:
    logs: list[str] = []
    run_pipeline(link_config(listener.url, "udp://192.0.2.7:9870"), source=str(make_clip(frames=3)),
                 log=logs.append)
    where = [line for line in logs if line.startswith("command link: sending")]
    assert len(where) == 2
    assert listener.url in where[0] and "loopback: this machine only" in where[0]
    assert "192.0.2.7" in where[1] and "NOT loopback" in where[1]


def test_an_absent_receiver_changes_neither_the_frame_count_nor_the_files(make_clip, tmp_path: Path) -> None:
    clip = make_clip(frames=15)
    without, with_link = tmp_path / "without.mcap", tmp_path / "with.mcap"
    logs: list[str] = []
    plain = run_pipeline(link_config(mcap=str(without)), source=str(clip))
    absent = free_udp_url()
    linked = run_pipeline(link_config(absent, mcap=str(with_link)), source=str(clip), log=logs.append)
    assert plain.stats["frames"] == linked.stats["frames"] == 15 and linked.exit_code == 0
    assert topic_counts(without) == topic_counts(with_link)
    assert nav_commands(without) == nav_commands(with_link)
    assert topic_counts(with_link)[TOPIC_NAV] == 15
    counts = linked.stats["sinks"][f"command {absent}"]
    # Loopback answers "port unreachable": every other send reports ECONNREFUSED, counted, never raised.
    assert counts["errors"] >= 1 and counts["failure"] is None
    refused = [line for line in logs if "send failed" in line]
    assert len(refused) == 1 and "ECONNREFUSED" in refused[0]
    assert json.dumps(linked.stats)  # the counts are in --stats-json as they are


def test_command_out_comes_from_the_toml_file_or_repeated_flags(tmp_path: Path) -> None:
    from stream.cli import build_overrides, build_parser

    settings = tmp_path / "robot.toml"
    settings.write_text('[sinks]\ncommand_out = ["udp://127.0.0.1:9870", "udp://[::1]:9871"]\n', encoding="utf-8")
    assert load_config(settings).sinks.command_out == ("udp://127.0.0.1:9870", "udp://[::1]:9871")
    args = build_parser(["run"]).parse_args(["run", "--source", "x.avi", "--command-out", "udp://127.0.0.1:1",
                                             "--command-out", "udp://127.0.0.1:2", "--no-drop"])
    overrides = build_overrides(args)
    assert overrides["sinks"]["command_out"] == ("udp://127.0.0.1:1", "udp://127.0.0.1:2")
    assert overrides["pipeline"]["no_drop"] is True
    config = load_config(settings, overrides=overrides)  # flags win over the file
    assert config.sinks.command_out == ("udp://127.0.0.1:1", "udp://127.0.0.1:2") and config.pipeline.no_drop
    plain = build_overrides(build_parser(["run"]).parse_args(["run", "--source", "x.avi"]))
    assert "command_out" not in plain.get("sinks", {}) and "no_drop" not in plain.get("pipeline", {})


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_a_zeromq_endpoint_publishes_every_command_and_the_final_stop_to_several_subscribers() -> None:
    zmq = pytest.importorskip("zmq")
    url = f"zmq+tcp://127.0.0.1:{_free_tcp_port()}"
    logs: list[str] = []
    link = CommandSink(url, log=logs.append)
    context = zmq.Context()
    subscribers = []
    try:
        for _ in range(2):
            subscriber = context.socket(zmq.SUB)
            subscriber.setsockopt(zmq.SUBSCRIBE, b"")
            subscriber.setsockopt(zmq.RCVTIMEO, 5000)
            subscriber.connect(url.replace("zmq+", ""))
            subscribers.append(subscriber)
        for subscriber in subscribers:
            # A subscriber hears nothing sent before it joined: wait until a heartbeat arrives.
            assert json.loads(subscriber.recv())["heartbeat"] is True
        for index in range(5):
            link.write(Frame(index=index, timestamp_ns=index, image=np.zeros((8, 8), np.uint8), source="x",
                             capture_ns=time.monotonic_ns()))
        link.close()
        for subscriber in subscribers:
            received = []
            while not received or not received[-1]["final"]:
                received.append(json.loads(subscriber.recv()))
            seqs = [d["seq"] for d in received]
            assert seqs == sorted(set(seqs))
            assert [d["frame"] for d in received if not d["heartbeat"] and not d["final"]] == list(range(5))
            assert received[-1]["valid"] is False and received[-1]["advance"] is False
    finally:
        for subscriber in subscribers:
            subscriber.close(linger=0)
        context.term()
    assert "publishing" in logs[0] and "loopback only" in logs[0]


def test_a_zeromq_endpoint_that_cannot_bind_is_one_config_error() -> None:
    pytest.importorskip("zmq")
    with pytest.raises(ConfigError, match="cannot bind the ZeroMQ endpoint"):
        CommandSink("zmq+tcp://192.0.2.7:9870", log=lambda line: None)  # not an address of this machine
    with pytest.raises(ConfigError, match="not zmq\\+tcp://HOST:PORT"):
        resolve("zmq+tcp://127.0.0.1")
