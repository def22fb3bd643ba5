"""The Python API (stream.api): steps, closing on break, exception or collection, threads, the README example,
and the output guard it shares with the CLI (stream.outputs)."""

from __future__ import annotations

import gc
import hashlib
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from nav.command import NavCommand
from sfs.depth import DepthResult
from stream.api import Pipeline, Step, load_config, run
from stream.config import AppConfig, PipelineConfig, SinkConfig
from stream.errors import ConfigError, SinkError
from stream.mcap_schema import TOPIC_IMAGE, TOPIC_NAV
from stream.mcap_tools import inspect_mcap
from stream.outputs import PART_SUFFIX
from stream.pipeline import run_pipeline
from tests.reliability.helpers import nav_commands, topic_counts
from tests.stream.command_link import Listener, assert_ends_with_one_final_stop
from tests.stream.test_pipeline import ListSource, Sink, Stage

REPO = Path(__file__).resolve().parents[2]


def asap(**sinks: object) -> AppConfig:
    return AppConfig(pipeline=PipelineConfig(pace="asap"), sinks=SinkConfig(headless=True, **sinks))


def test_each_step_holds_the_frame_its_depth_and_its_command(make_clip) -> None:
    steps = list(run(str(make_clip(frames=5)), asap()))
    assert [step.frame.index for step in steps] == list(range(5))
    for step in steps:
        assert isinstance(step, Step)
        assert isinstance(step.depth, DepthResult) and step.depth is step.frame.depth
        assert isinstance(step.command, NavCommand) and step.command is step.frame.nav
        assert step.depth.depth.shape == step.frame.image.shape[:2]
        assert set(step.frame.timings_ns) == {"sfs", "nav"}


def test_the_api_and_the_cli_path_give_the_same_commands(make_clip, tmp_path: Path) -> None:
    clip = str(make_clip(frames=8))
    api_commands = [step.command for step in run(clip, asap())]
    mcap = tmp_path / "cli.mcap"
    run_pipeline(asap(mcap=str(mcap)), source=clip)
    assert [command.to_json_dict() for command in api_commands] == nav_commands(mcap)


def test_a_break_closes_everything_at_once_and_finalizes_the_files(make_clip, tmp_path: Path) -> None:
    mcap, listener = tmp_path / "run.mcap", Listener()
    try:
        for step in run(str(make_clip(frames=30)), asap(mcap=str(mcap), command_out=(listener.url,))):
            if step.frame.index == 6:
                break
        # No garbage collection needed: leaving the loop released the generator, which closed the run.
        info = inspect_mcap(mcap)
        assert info.complete and topic_counts(mcap)[TOPIC_IMAGE] == 7
        assert_ends_with_one_final_stop(listener.wait_for_final(timeout=2.0))
    finally:
        listener.close()


def test_an_exception_in_the_loop_body_closes_everything_and_propagates(tmp_path: Path) -> None:
    source, stage, sink = ListSource(50), Stage(), Sink()
    with pytest.raises(RuntimeError, match="controller failed"):
        for step in run(source, asap(), stages=[stage], sinks=[sink]):
            if step.frame.index == 4:
                raise RuntimeError("controller failed")
    assert source.closed and stage.closed and sink.closed and len(sink.frames) == 5


def test_an_abandoned_generator_is_closed_when_collected() -> None:
    source, sink = ListSource(50), Sink()
    steps = run(source, asap(), stages=[], sinks=[sink])
    next(steps)
    assert not sink.closed
    del steps
    gc.collect()
    assert source.closed and sink.closed


def test_the_context_manager_leaves_the_result_and_stop_ends_the_run(tmp_path: Path) -> None:
    mcap = tmp_path / "run.mcap"
    with Pipeline(asap(mcap=str(mcap)), source=ListSource(40), stages=[]) as pipeline:
        for step in pipeline:
            if step.frame.index == 9:
                pipeline.stop()
    result = pipeline.result
    assert result is not None and result.stop_reason == "stopped" and result.exit_code == 0
    assert result.stats["frames"] == 10 and result.stats["sinks"]["mcap"]["written"] == 10
    assert inspect_mcap(mcap).complete and topic_counts(mcap)[TOPIC_IMAGE] == 10
    with pytest.raises(RuntimeError, match="already run"):
        next(iter(pipeline))


def test_the_api_runs_in_a_worker_thread_without_touching_signal_handlers() -> None:
    before = signal.getsignal(signal.SIGINT)
    seen: list[int] = []
    errors: list[BaseException] = []
    pipelines: list[Pipeline] = []

    def work() -> None:
        try:
            pipeline = Pipeline(asap(), source=ListSource(10_000), stages=[], sinks=[])
            pipelines.append(pipeline)
            for step in pipeline:
                seen.append(step.frame.index)
                assert signal.getsignal(signal.SIGINT) is before
        except BaseException as error:  # handed to the test thread
            errors.append(error)

    worker = threading.Thread(target=work)
    worker.start()
    while not seen and worker.is_alive():
        worker.join(0.01)
    pipelines[0].stop()  # from the main thread
    worker.join(10.0)
    assert not worker.is_alive() and not errors
    assert pipelines[0].result.stop_reason == "stopped" and 1 <= len(seen) < 10_000
    assert signal.getsignal(signal.SIGINT) is before


def test_the_api_in_the_main_thread_stops_cleanly_on_sigint_and_restores_the_handler() -> None:
    before = signal.getsignal(signal.SIGINT)
    with Pipeline(asap(), source=ListSource(10_000), stages=[], sinks=[]) as pipeline:
        for step in pipeline:
            assert signal.getsignal(signal.SIGINT) is not before  # the pipeline's handler is installed
            if step.frame.index == 3:
                os.kill(os.getpid(), signal.SIGINT)
    assert pipeline.result.stop_reason == "SIGINT" and pipeline.result.stats["frames"] == 4
    assert signal.getsignal(signal.SIGINT) is before


def test_the_readme_example_runs_as_written(tmp_path: Path) -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    match = re.search(r"<!-- api-example -->\n```python\n(.*?)```", readme, re.S)
    assert match is not None, "README.md lost its API example"
    code = match.group(1)
    assert len(code.strip().splitlines()) <= 10
    (tmp_path / "recordings").symlink_to(REPO / "recordings")
    (tmp_path / "example.py").write_text(code, encoding="utf-8")
    result = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True,
                            timeout=120, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == [f"frame {k}" for k in range(20)]
    assert all("depth (240, 320)" in line for line in lines)
    assert inspect_mcap(tmp_path / "api.mcap").complete and topic_counts(tmp_path / "api.mcap")[TOPIC_NAV] == 20


def test_load_config_is_the_clis_loader() -> None:
    assert load_config(overrides={"pipeline": {"no_drop": True}}).pipeline.no_drop is True


# -- the output guard, at the pipeline's depth: the API is as safe as `oralstream run` ----------------------------

#: A previous run's MCAP (its leading magic: only a file of the output's own format is replaced without force).
PREVIOUS = b"\x89MCAP0\r\na previous run's output, to be replaced only by a complete file\n"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def part_of(path: Path) -> Path:
    return path.with_name(path.name + PART_SUFFIX)


@pytest.mark.parametrize("clash", ["the source", "a symlink to the source", "a hard link of the source", "the rrd"])
def test_an_output_that_is_an_input_or_another_output_is_refused_before_anything_is_opened(
        clash: str, make_clip, tmp_path: Path) -> None:
    clip = make_clip(frames=5)
    before = sha256(clip)
    mcap = {"the source": clip, "the rrd": tmp_path / "both.out"}.get(clash, tmp_path / "alias.mcap")
    if clash == "a symlink to the source":
        mcap.symlink_to(clip)
    elif clash == "a hard link of the source":
        os.link(clip, mcap)
    config = asap(mcap=str(mcap), rrd=str(mcap) if clash == "the rrd" else None)
    with pytest.raises(ConfigError, match=r"is the same file as (--source|--mcap) '.*'; pass a different output"):
        next(run(str(clip), config))
    assert sha256(clip) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [clip.name] + ([mcap.name] if mcap.exists() and mcap != clip else [])), "something was opened"


def test_a_break_leaves_the_complete_file_under_its_name_and_the_previous_one_until_then(make_clip,
                                                                                         tmp_path: Path) -> None:
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(PREVIOUS)
    for step in run(str(make_clip(frames=30)), asap(mcap=str(mcap))):
        # While the run writes, the frames go to X.part and the previous X is intact.
        assert mcap.read_bytes() == PREVIOUS and part_of(mcap).is_file()
        if step.frame.index == 4:
            break
    assert not part_of(mcap).exists()
    assert inspect_mcap(mcap).complete and topic_counts(mcap)[TOPIC_IMAGE] == 5


def test_an_exception_in_the_loop_body_is_the_caller_stopping_the_files_are_complete(tmp_path: Path) -> None:
    # The pipeline sees the caller leave its loop (as on a break), finishes every file, then the error propagates.
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(PREVIOUS)
    with pytest.raises(RuntimeError, match="controller failed"):
        for step in run(ListSource(50), asap(mcap=str(mcap)), stages=[]):
            if step.frame.index == 2:
                raise RuntimeError("controller failed")
    assert not part_of(mcap).exists()
    assert inspect_mcap(mcap).complete and topic_counts(mcap)[TOPIC_IMAGE] == 3


def _fail_at(index: int):
    def action(frame) -> None:
        if frame.index == index:
            raise RuntimeError(f"stage failed at frame {index}")
    return action


@pytest.mark.parametrize(("fail_at", "kept"), [(0, False), (3, True)], ids=["before any frame", "after frames"])
def test_an_error_of_the_run_keeps_the_part_once_it_holds_frames_and_never_touches_the_previous_file(
        fail_at: int, kept: bool, tmp_path: Path) -> None:
    # The CLI's rule (stream.outputs.OutputSet.settle): nothing written -> removed; frames written -> X.part to rescue.
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(PREVIOUS)
    with pytest.raises(RuntimeError, match="stage failed"):
        for _ in run(ListSource(50), asap(mcap=str(mcap)), stages=[Stage(action=_fail_at(fail_at))]):
            pass
    assert mcap.read_bytes() == PREVIOUS
    assert part_of(mcap).exists() is kept
    if kept:
        assert topic_counts(part_of(mcap))[TOPIC_IMAGE] == fail_at


def test_a_second_pipeline_on_the_same_output_is_refused_naming_the_holder(tmp_path: Path) -> None:
    mcap = tmp_path / "run.mcap"
    first = Pipeline(asap(mcap=str(mcap)), source=ListSource(20), stages=[]).open()
    try:
        second = Pipeline(asap(mcap=str(mcap)), source=ListSource(20), stages=[])
        with pytest.raises(SinkError, match=rf"is being written by another run \(pid {os.getpid()}\)"):
            second.open()
        assert not mcap.exists() and part_of(mcap).is_file()  # the second run removed nothing of the first's
    finally:
        for _ in first:
            pass
    assert inspect_mcap(mcap).complete and topic_counts(mcap)[TOPIC_IMAGE] == 20
