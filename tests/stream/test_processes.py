"""The child processes' environment (stream.processes): OpenBLAS at one thread, malloc keeping what it frees."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import stream
from stream.processes import CHILD_DEFAULTS, child_environment


def test_child_environment_sets_the_defaults_and_puts_stream_first(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in CHILD_DEFAULTS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    env = child_environment()
    assert {name: env[name] for name in CHILD_DEFAULTS} == dict(CHILD_DEFAULTS)
    assert env["PYTHONPATH"].split(os.pathsep) == [str(Path(stream.__file__).resolve().parents[1]), "/elsewhere"]


def test_a_setting_of_the_user_is_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "1000")
    env = child_environment()
    assert env["OPENBLAS_NUM_THREADS"] == "4" and env["MALLOC_TRIM_THRESHOLD_"] == "1000"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_the_sfs_worker_runs_without_openblas_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    # NumPy's OpenBLAS starts one thread per core beyond the first at import (and they spin before
    # they sleep); with the child's environment the worker has its main thread only (3 threads
    # on the 2-core machine before).
    from sfs.config import SFSConfig
    from stream.sfs_worker import SFSWorkerStage

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    stage = SFSWorkerStage(SFSConfig())
    try:
        assert stage.ready(timeout=60)
        assert len(os.listdir(f"/proc/{stage._child.pid}/task")) == 1
    finally:
        stage.close()


def test_the_cli_process_sets_openblas_before_numpy_loads() -> None:
    code = ("import os, sys; from stream.__main__ import entry; import stream.processes as p; "
            "p.tune_cli_process(); import numpy; print(os.environ['OPENBLAS_NUM_THREADS'], "
            "len(os.listdir('/proc/self/task')))")
    env = {name: value for name, value in os.environ.items() if name != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["1", "1"]
