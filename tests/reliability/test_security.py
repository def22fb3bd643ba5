"""Security: no network listener unless asked, loopback by default when asked, no shell or eval, strict config.

Listeners are read from ``/proc/net/{tcp,tcp6,udp,udp6}`` and matched to the sockets the
``oralstream`` process (and any process it started) holds open, while it runs.
"""

from __future__ import annotations

import ast
import signal
import time
from pathlib import Path

import pytest

from stream.config import load_config
from stream.errors import ConfigError
from stream.sinks import GRPC_PORT, WEB_VIEWER_PORT
from tests.reliability.helpers import REPO, Child, listening_sockets

PACKAGES = ("stream", "sfs", "nav")


@pytest.fixture
def clip(make_clip) -> Path:
    return make_clip(frames=200, size=(160, 120), fps=20.0)


def test_a_run_with_file_outputs_listens_on_nothing(clip: Path, tmp_path: Path) -> None:
    child = Child(["--source", str(clip), "--headless", "--mcap", str(tmp_path / "run.mcap"),
                   "--rrd", str(tmp_path / "run.rrd")])
    try:
        child.wait_for_frames(1)
        seen = set()
        for _ in range(10):  # over half a second of the run, sinks writing
            seen |= listening_sockets(child.process.pid)
            time.sleep(0.05)
        assert child.process.poll() is None, "the run ended before the sockets were looked at"
    finally:
        child.signal(signal.SIGTERM)
        child.wait(timeout=10.0)
    assert seen == set()


def _wait_for_listeners(child: Child, count: int, timeout: float) -> set[str]:
    deadline = time.monotonic() + timeout
    found: set[str] = set()
    while time.monotonic() < deadline and len(found) < count:
        found = listening_sockets(child.process.pid)
        time.sleep(0.1)
    return found


def test_serve_binds_loopback_by_default_and_says_so(clip: Path) -> None:
    child = Child(["--source", str(clip), "--serve"])
    try:
        try:
            child.wait_for_frames(1, timeout=30.0)
        except AssertionError:
            if "cannot serve the Rerun viewer" in child.stderr:
                pytest.skip(f"the viewer ports {GRPC_PORT}/{WEB_VIEWER_PORT} are in use on this machine")
            raise
        listeners = _wait_for_listeners(child, 2, timeout=20.0)
    finally:
        child.signal(signal.SIGTERM)
        child.wait(timeout=15.0)
    assert {f"127.0.0.1:{GRPC_PORT}", f"127.0.0.1:{WEB_VIEWER_PORT}"} <= listeners
    assert all(address.startswith("127.0.0.1:") for address in listeners), listeners
    assert "127.0.0.1" in child.stderr and "loopback only" in child.stderr


def _calls(tree: ast.AST) -> list[ast.Call]:
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)]


def _name(call: ast.Call) -> str:
    return ast.unparse(call.func)


def test_no_shell_eval_or_pickle_on_anything() -> None:
    forbidden = {"eval", "exec", "compile", "os.system", "os.popen", "pickle.load", "pickle.loads",
                 "__import__", "subprocess.getoutput", "subprocess.getstatusoutput"}
    found = []
    files = sorted(path for package in PACKAGES for path in (REPO / package).rglob("*.py"))
    assert len(files) > 20  # the scan really saw the packages
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for call in _calls(tree):
            name = _name(call)
            shell = any(keyword.arg == "shell" and not (isinstance(keyword.value, ast.Constant)
                                                        and keyword.value.value is False)
                        for keyword in call.keywords)
            if name in forbidden or shell:
                found.append(f"{path.relative_to(REPO)}:{call.lineno}: {ast.unparse(call)}")
    assert found == []


@pytest.mark.parametrize("table", ["", "source", "pipeline", "sfs", "sfs.preprocess", "sfs.camera", "nav", "sinks"])
def test_config_rejects_an_unknown_key_in_every_table(table: str, tmp_path: Path) -> None:
    path = tmp_path / "settings.toml"
    path.write_text((f"[{table}]\n" if table else "") + "listen_on = '0.0.0.0'\n")
    with pytest.raises(ConfigError, match="unknown key 'listen_on'"):
        load_config(path)
