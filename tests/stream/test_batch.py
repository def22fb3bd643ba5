"""``oralstream batch`` (stream/batch.py) on a real Dask LocalCluster of 2 worker processes.

The clips are short renders of the project's physical model (``tests.conftest.endoscope_frame``)
plus one bundled recording read in place (it has a truth and a golden beside it).  Outputs are
compared byte for byte, per topic, with what a sequential ``oralstream --source X --mcap Y
--pace asap`` writes.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from stream import batch as batch_module
from stream.batch import (
    COLUMNS,
    MANIFEST_SUFFIX,
    SUMMARY_NAME,
    THREAD_ENV,
    Job,
    expand_inputs,
    output_names,
    run_batch,
    run_job,
)
from stream.cli import main
from stream.config import load_config
from stream.errors import ConfigError
from stream.mcap_tools import inspect_mcap
from stream.outputs import check_outputs, locked_folder, reserve_outputs
from tests.conftest import endoscope_frame
from tests.reliability.helpers import listening_sockets

REPO = Path(__file__).resolve().parents[2]
RECORDING = REPO / "recordings" / "oral_elbow_pass.mcap"
HAS_DASK = importlib.util.find_spec("distributed") is not None
needs_dask = pytest.mark.skipif(not HAS_DASK, reason="Dask distributed is not installed: pip install -e '.[cluster]'")


def _write_clip(path: Path, frames: int, *, offset: int = 0, size: tuple[int, int] = (160, 120)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, size)
    assert writer.isOpened()
    for index in range(frames):
        writer.write(endoscope_frame(index + offset, size))
    writer.release()
    return path


def _topic_digests(path: Path) -> dict[str, str]:
    digests: dict[str, Any] = {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            digests.setdefault(channel.topic, hashlib.sha256()).update(message.data)
    return {topic: digest.hexdigest() for topic, digest in digests.items()}


def _published(out: Path) -> list[Path]:
    return [p for p in out.glob("*.mcap") if not p.name.startswith(".")]


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / SUMMARY_NAME).open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def clips(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Four short inputs: two clips of the same stem in two folders, a longer one, a bundled recording."""
    root = tmp_path_factory.mktemp("inputs")
    return [_write_clip(root / "a" / "clip.avi", 8), _write_clip(root / "b" / "clip.avi", 8, offset=5),
            _write_clip(root / "c" / "longer.avi", 16), RECORDING]


@pytest.fixture(scope="module")
def scheduler() -> Any:
    """The address of the batch's own LocalCluster of 2 worker processes, shared by the tests (``--scheduler``)."""
    if not HAS_DASK:
        pytest.skip("Dask distributed is not installed: pip install -e '.[cluster]'")
    from stream.batch import _client

    with _client(workers=2, scheduler=None) as client:
        yield client.scheduler.address


@pytest.fixture(scope="module")
def first_batch(clips: list[Path], scheduler: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    out = tmp_path_factory.mktemp("batch")
    return out, run_batch([str(p) for p in clips], out=out, config=load_config(), scheduler=scheduler)


@needs_dask
def test_outputs_match_a_sequential_cli_run_topic_by_topic(first_batch: tuple[Path, Any], clips: list[Path],
                                                            tmp_path: Path) -> None:
    out, result = first_batch
    assert result.exit_code == 0
    assert [row["status"] for row in result.rows] == ["ok"] * 4
    names = [row["name"] for row in result.rows]
    assert len(set(names)) == 4, "inputs of the same stem must not share an output"
    for clip, row in zip(clips, result.rows, strict=True):
        reference = tmp_path / f"{row['name']}.mcap"
        assert main(["--source", str(clip), "--mcap", str(reference), "--pace", "asap", "--headless",
                     "--quiet"]) == 0
        got, expected = _topic_digests(out / f"{row['name']}.mcap"), _topic_digests(reference)
        for topic in ("/camera/image", "/sfs/depth", "/nav/command"):
            assert got[topic] == expected[topic], f"{clip.name}: {topic} differs from the CLI's"
        with reference.open("rb") as f:
            commands = sum(1 for _ in make_reader(f).iter_messages(topics=["/nav/command"]))
        assert row["frames"] == commands > 0


@needs_dask
def test_summary_has_a_row_per_input_with_accuracy_where_truth_exists(first_batch: tuple[Path, Any]) -> None:
    out, _ = first_batch
    rows = _rows(out)
    assert list(rows[0]) == list(COLUMNS)
    assert [row["status"] for row in rows] == ["ok"] * 4
    assert [int(row["frames"]) for row in rows] == [8, 8, 16, 40]
    recorded = rows[3]
    # The bundled recording has a truth (accuracy) and a golden of this very file (regress over the batch).
    assert recorded["golden"] == "match" and recorded["floors"] == "kept"
    assert 0.0 <= float(recorded["lumen_error_median_deg"]) < 15.0
    assert float(recorded["depth_r"]) > 0.9 and float(recorded["blind_advance"]) == 0.0
    for row in rows[:3]:  # no truth, no golden: empty cells, not zeros
        assert row["lumen_error_median_deg"] == row["depth_r"] == row["golden"] == row["floors"] == ""
        assert 0.0 <= float(row["valid"]) <= 1.0 and float(row["fps"]) > 0.0
    assert not list(out.glob(".*")), "temporary files were left behind"


@needs_dask
def test_second_call_skips_everything_and_rewrites_nothing(first_batch: tuple[Path, Any], clips: list[Path],
                                                           scheduler: str) -> None:
    out, first = first_batch
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != SUMMARY_NAME}
    again = run_batch([str(p) for p in clips], out=out, config=load_config(), scheduler=scheduler)
    assert [row["status"] for row in again.rows] == ["skipped"] * 4
    assert again.exit_code == 0
    assert [row["frames"] for row in again.rows] == [row["frames"] for row in first.rows]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != SUMMARY_NAME} == stamps
    assert [row["status"] for row in _rows(out)] == ["skipped"] * 4


@needs_dask
def test_a_changed_config_or_input_reruns(clips: list[Path], scheduler: str, tmp_path: Path) -> None:
    inputs = [str(tmp_path / "clip.avi"), str(clips[2])]
    shutil.copy(clips[0], inputs[0])
    out = tmp_path / "out"
    assert [r["status"] for r in run_batch(inputs, out=out, config=load_config(), scheduler=scheduler).rows] == \
        ["ok", "ok"]
    changed = load_config(overrides={"nav": {"measurement_noise": 0.2}})
    assert [r["status"] for r in run_batch(inputs, out=out, config=changed, scheduler=scheduler).rows] == \
        ["ok", "ok"]
    assert [r["status"] for r in run_batch(inputs, out=out, config=changed, scheduler=scheduler).rows] == \
        ["skipped", "skipped"]
    _write_clip(Path(inputs[0]), 8, offset=3)  # same name, new content
    assert [r["status"] for r in run_batch(inputs, out=out, config=changed, scheduler=scheduler).rows] == \
        ["ok", "skipped"]


@needs_dask
def test_rrd_is_published_with_the_mcap(clips: list[Path], scheduler: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = run_batch([str(clips[0])], out=out, config=load_config(), rrd=True, scheduler=scheduler)
    assert [row["status"] for row in result.rows] == ["ok"]
    name = result.rows[0]["name"]
    manifest = json.loads((out / f"{name}{MANIFEST_SUFFIX}").read_text())
    assert set(manifest["outputs"]) == {"mcap", "rrd"}
    assert (out / f"{name}.rrd").stat().st_size == manifest["outputs"]["rrd"]["bytes"] > 0
    assert not list(out.glob(".*"))
    # Without --rrd the configuration differs, so it runs again.
    assert run_batch([str(clips[0])], out=out, config=load_config(), scheduler=scheduler).rows[0]["status"] == "ok"


def _cli_error(source: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    assert main(["--source", str(source), "--mcap", str(tmp_path / "ref.mcap"), "--pace", "asap", "--headless",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("oralstream: error: ")
    return err[0].removeprefix("oralstream: error: ")


@needs_dask
def test_a_corrupt_input_fails_alone_with_the_clis_reason(clips: list[Path], scheduler: str, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    corrupt = inputs / "corrupt.avi"
    # Fixed bytes, not os.urandom: FFmpeg decodes the odd random 4 KiB as a one-frame video (one such file is kept
    # for the next round: a CI run of 6f63c97 drew one), so a fresh draw made this test fail now and then.
    corrupt.write_bytes(np.random.default_rng(20261217).bytes(4096))
    empty = inputs / "empty.mp4"
    empty.write_bytes(b"")
    shutil.copy(clips[0], inputs / "good.avi")
    out = tmp_path / "out"
    code = main(["batch", str(inputs), "--out", str(out), "--scheduler", scheduler])
    printed = capsys.readouterr()
    assert code == 1
    rows = {Path(row["recording"]).name: row for row in _rows(out)}
    assert rows["good.avi"]["status"] == "ok"
    for name in ("corrupt.avi", "empty.mp4"):
        assert rows[name]["status"] == "failed"
        assert rows[name]["reason"] == _cli_error(inputs / name, tmp_path, capsys)
        assert rows[name]["reason"] in printed.out  # the table printed at the end
        stem = Path(name).stem
        assert not (out / f"{stem}.mcap").exists() and not (out / f"{stem}{MANIFEST_SUFFIX}").exists()
    assert not list(out.glob(".*")), "a failed run left temporary files"


@needs_dask
@pytest.mark.parametrize("kill", [
    "SIGKILL to the group",
    # ~20 s each on a loaded box: the signal paths of the batch, under -m slow.
    pytest.param("SIGTERM to the batch", marks=pytest.mark.slow),
    pytest.param("SIGINT to the group", marks=pytest.mark.slow),
])
def test_a_killed_batch_resumes_without_redoing_finished_recordings(kill: str, scheduler: str,
                                                                   tmp_path: Path) -> None:
    inputs = [_write_clip(tmp_path / "in" / "first.avi", 4)]
    inputs += [_write_clip(tmp_path / "in" / f"long{i}.avi", 60, offset=i) for i in range(3)]
    out = tmp_path / "out"
    command = [sys.executable, "-m", "stream", "batch", *map(str, inputs), "--out", str(out), "--workers", "2",
               "--quiet"]
    process = subprocess.Popen(command, cwd=REPO, start_new_session=True, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120.0
        while not list(out.glob(f"*{MANIFEST_SUFFIX}")):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no recording finished within 120 s"
            time.sleep(0.02)
        if kill == "SIGKILL to the group":
            os.killpg(process.pid, signal.SIGKILL)  # the batch and its workers, as a node failure would
        elif kill == "SIGTERM to the batch":
            process.send_signal(signal.SIGTERM)  # the batch alone (a service manager): it stops its cluster
        else:
            os.killpg(process.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the workers too
        _, stderr = process.communicate(timeout=60.0)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    if kill != "SIGKILL to the group":
        assert process.returncode == (143 if kill.startswith("SIGTERM") else 130)
        assert b"Traceback" not in stderr, stderr.decode()[-2000:]
    done = {p.name.removesuffix(MANIFEST_SUFFIX) for p in out.glob(f"*{MANIFEST_SUFFIX}")}
    # Whichever finished first (a loaded worker may start late); the queued ones were never started.
    assert 1 <= len(done) < 4, f"the kill came too late to test a resume: {done}"
    # Nothing that looks done is half-written: every published (not hidden) .mcap is a complete file.
    for published in _published(out):
        assert inspect_mcap(published).complete, f"{published.name} was published incomplete"
    stamps = {name: (out / f"{name}{MANIFEST_SUFFIX}").stat().st_mtime_ns for name in done}

    resumed = run_batch([str(p) for p in inputs], out=out, config=load_config(), scheduler=scheduler)
    status = {row["name"]: row["status"] for row in resumed.rows}
    assert {name for name, s in status.items() if s == "skipped"} == done
    assert {name for name, s in status.items() if s == "ok"} == {p.stem for p in inputs} - done
    assert {name: (out / f"{name}{MANIFEST_SUFFIX}").stat().st_mtime_ns for name in done} == stamps
    assert not list(out.glob(".*")), "the resume left the killed run's temporary files"
    assert sorted(p.stem for p in _published(out)) == sorted(p.stem for p in inputs)
    for published in _published(out):
        assert inspect_mcap(published).complete


def test_stems_that_clash_get_stable_distinct_names(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a" / "x.avi", tmp_path / "b" / "x.avi", tmp_path / "y.avi"
    names = output_names([a, b, c])
    assert names[2] == "y" and names[0] != names[1] and all(n.startswith("x-") for n in names[:2])
    assert output_names([b, c, a]) == [names[1], "y", names[0]], "a name must not depend on the other inputs' order"


def test_inputs_expand_folders_and_globs_once_each(tmp_path: Path) -> None:
    for name in ("b.avi", "a.mcap", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    found = expand_inputs([str(tmp_path), str(tmp_path / "*.avi"), str(tmp_path / "a.mcap")])
    assert found == [tmp_path / "a.mcap", tmp_path / "b.avi"]


@pytest.mark.parametrize(("arguments", "message"), [
    (["{tmp}/missing.avi"], "does not exist"),
    (["{tmp}/*.mkv"], "matches no recording or video"),
    (["{tmp}/empty_folder"], "holds no recording or video"),
    (["{tmp}/in", "--out", "{tmp}/in"], "is inside --out"),
    (["{tmp}/in/x.avi", "--out", "{tmp}/in/x.avi"], "is not a folder"),
    (["{tmp}/in", "--workers", "0"], "--workers must be >= 1"),
])
def test_bad_arguments_fail_in_one_line_before_any_work(arguments: list[str], message: str, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty_folder").mkdir()
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "x.avi").write_bytes(b"x")
    argv = [a.format(tmp=tmp_path) for a in arguments]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert main(["batch", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "out").exists() and sorted(p.name for p in (tmp_path / "in").iterdir()) == ["x.avi"]
    assert (tmp_path / "in" / "x.avi").read_bytes() == b"x"


def test_workers_and_scheduler_together_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.avi").write_bytes(b"x")
    assert main(["batch", str(tmp_path / "x.avi"), "--out", str(tmp_path / "out"), "--workers", "2",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_without_dask_the_batch_says_which_extra_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "x.avi").write_bytes(b"x")
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ConfigError, match=r"pip install -e \"\.\[cluster\]\""):
        run_batch([str(tmp_path / "x.avi")], out=tmp_path / "out", config=load_config())
    assert not (tmp_path / "out").exists()


@needs_dask
def test_an_unreachable_scheduler_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "x.avi").write_bytes(b"x")
    monkeypatch.setattr("stream.batch.SCHEDULER_TIMEOUT_S", 1.0)
    assert main(["batch", str(tmp_path / "x.avi"), "--out", str(tmp_path / "out"), "--scheduler",
                 "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Dask scheduler answered" in err[0], err


@needs_dask
def test_manifest_is_json_with_the_hashes(first_batch: tuple[Path, Any]) -> None:
    out, result = first_batch
    manifest = json.loads((out / f"{result.rows[3]['name']}{MANIFEST_SUFFIX}").read_text())
    assert manifest["input_sha256"] == hashlib.sha256(RECORDING.read_bytes()).hexdigest()
    assert manifest["outputs"]["mcap"]["bytes"] == (out / manifest["outputs"]["mcap"]["file"]).stat().st_size


def _job(source: Path, out: Path) -> Job:
    return Job(source=str(source), name=source.stem, out=str(out), config=load_config(), rrd=False,
               config_hash="settings", code="code")


def test_a_killed_batchs_part_is_taken_over_and_a_live_runs_part_fails_the_recording_alone(tmp_path: Path) -> None:
    # run_job in this process (no cluster needed): the worker's side of the output guard.
    out = tmp_path / "out"
    out.mkdir()
    killed, live = _write_clip(tmp_path / "in" / "killed.avi", 4), _write_clip(tmp_path / "in" / "live.avi", 4)
    (out / "killed.mcap.part").write_bytes(b"frames of a batch that was killed")
    row = run_job(_job(killed, out)).row
    assert row["status"] == "ok" and row["frames"] == 4
    assert inspect_mcap(out / "killed.mcap").complete and not list(out.glob("*.part"))
    held = reserve_outputs(check_outputs(inputs={}, outputs={"--mcap": out / "live.mcap"}))
    try:
        row = run_job(_job(live, out)).row
    finally:
        held.discard("--mcap")
    assert row["status"] == "failed"
    assert f"'{out / 'live.mcap'}' is being written by another run (pid {os.getpid()})" in row["reason"]
    assert not (out / "live.mcap").exists() and not (out / f"live{MANIFEST_SUFFIX}").exists()


@needs_dask
def test_a_second_batch_on_the_same_folder_exits_2_naming_the_holder(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    clip, out = _write_clip(tmp_path / "in" / "clip.avi", 4), tmp_path / "out"
    out.mkdir()
    before = hashlib.sha256(clip.read_bytes()).hexdigest()
    with locked_folder(out, flag="--out"):  # what the first batch holds for its whole run
        assert main(["batch", str(clip), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"is being written by another run (pid {os.getpid()})" in err[0], err
    assert list(out.iterdir()) == [] and hashlib.sha256(clip.read_bytes()).hexdigest() == before


@needs_dask
@pytest.mark.parametrize("link", ["symlink", "hard link"])
def test_an_output_that_is_an_input_is_refused_before_any_work(link: str, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    recording, out = tmp_path / "in" / "rec.mcap", tmp_path / "out"
    recording.parent.mkdir()
    recording.write_bytes(b"the only copy of a recording")  # the guard refuses before reading any input
    out.mkdir()
    if link == "symlink":
        (out / "rec.mcap").symlink_to(recording)
    else:
        os.link(recording, out / "rec.mcap")
    assert main(["batch", str(recording), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out rec.mcap" in err[0] and "is the same file as batch input 1" in err[0], err
    assert recording.read_bytes() == b"the only copy of a recording"
    assert sorted(p.name for p in out.iterdir()) == ["rec.mcap"]


def test_golden_column_names_the_divergence_and_the_settings_changed() -> None:
    from stream.batch import _golden_column
    from stream.regress import golden_path, read_golden

    _, figures = read_golden(golden_path(RECORDING))
    assert _golden_column(RECORDING, figures, load_config()) == "match"
    figures[3] = {**figures[3], "steer_x": figures[3]["steer_x"] + 0.1}
    changed = load_config(overrides={"nav": {"measurement_noise": 0.2}})
    column = _golden_column(RECORDING, figures, changed)
    assert column.startswith("MISMATCH: frame 3, steer_x: expected")
    assert column.endswith("settings changed since the golden: nav.measurement_noise: 0.07 -> 0.2")
    # A golden of another file of the clip (the .mcap's, beside the .avi) is not compared.
    assert _golden_column(RECORDING.with_suffix(".avi"), figures, load_config()) == ""


@needs_dask
def test_local_workers_are_single_threaded_after_a_task_and_listen_on_loopback(scheduler: str,
                                                                              tmp_path: Path) -> None:
    import distributed

    from stream.batch import Job, code_digest, config_hash, run_job

    config = load_config()

    def job(position: int) -> Job:
        source = tmp_path / f"bad{position}.avi"
        source.write_bytes(b"not a video")
        return Job(source=str(source), name=source.stem, out=str(tmp_path), config=config, rrd=False,
                   config_hash=config_hash(config, rrd=False), code=code_digest())

    with distributed.Client(scheduler) as client:
        # One task per worker, so that each has run one; each its own recording (two runs of one would
        # be two writers of one output, which the output guard refuses).
        outcomes = client.gather([client.submit(run_job, job(position), pure=False, workers=[address])
                                  for position, address in enumerate(client.scheduler_info()["workers"])])
        assert [o.row["status"] for o in outcomes] == ["failed"] * 2
        assert "cannot be opened as a video" in outcomes[0].row["reason"]
        assert list(client.run(cv2.getNumThreads).values()) == [1, 1]
        for name, value in THREAD_ENV.items():
            assert list(client.run(os.getenv, name).values()) == [value, value]
        assert [w["nthreads"] for w in client.scheduler_info()["workers"].values()] == [1, 1]
        # A Dask scheduler runs what it is sent: the local cluster must listen on loopback only.
        listening = listening_sockets(os.getpid())
        assert listening and all(address.startswith("127.0.0.1:") for address in listening), listening


def _sha(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@needs_dask
@pytest.mark.parametrize(("name", "content"), [("clip.mcap", b"the user's notes, named like an output\n"),
                                               ("clip.rrd", b"notes\n"), ("clip.done.json", b"not json, notes\n"),
                                               ("summary.csv", b"my,own,table\n1,2,3\n")])
def test_a_file_of_another_kind_named_like_an_output_is_refused_and_untouched(
        name: str, content: bytes, clips: list[Path], scheduler: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_bytes(content)
    before = _sha(out)
    assert main(["batch", str(clips[0]), "--out", str(out), "--scheduler", scheduler, "--rrd", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {name}" in err[0] and "--force" in err[0], err
    assert _sha(out) == before
    # --force replaces it with the batch's own output.
    assert main(["batch", str(clips[0]), "--out", str(out), "--scheduler", scheduler, "--rrd", "--quiet",
                 "--force"]) == 0
    assert (out / name).read_bytes() != content
    assert sorted(p.name for p in out.iterdir()) == ["clip.done.json", "clip.mcap", "clip.rrd", "summary.csv"]
    assert (out / "summary.csv").read_text(encoding="utf-8").startswith("recording,name,")


@needs_dask
def test_one_recordings_rrd_segment_name_being_anothers_rrd_is_refused(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # clip.avi's second .rrd segment would be clip.001.rrd, which is clip.001.avi's .rrd.
    inputs = [_write_clip(tmp_path / "in" / name, 4) for name in ("clip.avi", "clip.001.avi")]
    out = tmp_path / "out"
    assert main(["batch", *map(str, inputs), "--out", str(out), "--workers", "1", "--rrd", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "clip.001.rrd" in err[0] and "segment 1 of --out clip.rrd" in err[0], err
    assert list(out.iterdir()) == []
    # Without .rrd files, or with one .rrd each, nothing clashes.
    assert main(["batch", *map(str, inputs), "--out", str(out), "--workers", "1", "--quiet"]) == 0


@pytest.mark.parametrize("kind", ["fifo", "broken link"])
def test_an_input_that_is_there_but_not_a_file_is_named_as_such(kind: str, tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to(tmp_path / "gone.avi")
    # It exists, so "does not exist" would send the user looking for a typo.
    with pytest.raises(ConfigError, match=r"'.*clip\.avi' is not a regular file \(a pipe, socket, device or broken "
                                          r"link\)"):
        expand_inputs([str(path)])
    with pytest.raises(ConfigError, match="does not exist"):
        expand_inputs([str(tmp_path / "typo.avi")])


def test_a_huge_worker_count_is_refused_before_any_process_starts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # main: `--workers 1000000` went on to a LocalCluster of a million processes (only the guard below
    # keeps this test from starting them on main).
    def no_cluster(**kwargs: Any) -> Any:
        raise AssertionError(f"a cluster was started with {kwargs}")

    monkeypatch.setattr(batch_module, "_client", no_cluster)
    (tmp_path / "in").mkdir()
    shutil.copy(REPO / "recordings" / "oral_elbow_pass.avi", tmp_path / "in" / "clip.avi")
    assert main(["batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--workers", "1000000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers 1000000 is over 4 single-threaded processes per core" in err[0], err
    assert not (tmp_path / "out").exists()


@needs_dask
@pytest.mark.parametrize(("address", "message"), [
    ("tcp://[::1", "is not HOST:PORT"),  # main: Dask's ValueError traceback, exit 1
    ("127.0.0.1", "is not HOST:PORT (missing port number"),  # the same
    ("udp://127.0.0.1:8786", "'udp' is not a Dask transport"),  # the same
    ("tcp://127.0.0.1:99999", "port 99999 is not in 1..65535"),  # main: 10 s, then "no Dask scheduler answered"
    ("tcp://999.1.1.1:1", "host '999.1.1.1' does not resolve"),  # the same
])
def test_a_malformed_scheduler_address_is_one_line_before_any_work(address: str, message: str, tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "x.avi").write_bytes(b"x")
    assert main(["batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--scheduler {address!r}" in err[0] and message in err[0], err
    assert not (tmp_path / "out").exists()
