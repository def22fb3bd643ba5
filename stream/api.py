"""The Python API: embed the pipeline in a controller.

::

    from stream.api import load_config, run

    config = load_config(overrides={"sinks": {"mcap": "run.mcap", "headless": True}})
    for step in run("recordings/oral_elbow_pass.avi", config):
        if step.command is not None and step.command.advance:
            print(step.frame.index, step.command.steer_x, step.command.steer_y)

Each step is a :class:`~stream.pipeline.Step`: ``step.frame`` (with every stage's result),
``step.depth`` (:class:`sfs.depth.DepthResult`) and ``step.command``
(:class:`nav.command.NavCommand`).  :func:`run` and :class:`Pipeline` are the very code
path of ``oralstream run``: the same pacing, drop policy, sinks (``command_out`` too) and
shutdown, and the same output guard (:mod:`stream.outputs`): ``config.sinks.mcap`` and
``rrd`` are checked against the source and each other (a clash raises
:class:`~stream.errors.ConfigError` before anything is opened), written as ``X.part`` under
a lock (a second run on them raises :class:`~stream.errors.SinkError` naming its pid) and
renamed to ``X`` at the end.  A ``break``, an exception in the loop body or the generator
being garbage collected closes everything and finalizes the files (renamed to ``X``); an
error of the run itself removes ``X.part`` before the first frame and keeps it after; :class:`Pipeline` as a context
manager does the same at the end of its block and then holds the
:class:`~stream.pipeline.RunResult`.  From a thread other than the main one no signal
handler is installed; call :meth:`Pipeline.stop` to end a run from elsewhere.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

from stream.config import AppConfig, load_config
from stream.pipeline import Pipeline, RunResult, Step
from stream.stage import Sink, Source, Stage
from stream.stats import RunStats

__all__ = ["AppConfig", "Pipeline", "RunResult", "Step", "load_config", "run"]


def run(source: Source | str, config: AppConfig | None = None, *, stages: Sequence[Stage] | None = None,
        sinks: Sequence[Sink] | None = None, log: Callable[[str], None] | None = None,
        progress: Callable[[RunStats], None] | None = None) -> Iterator[Step]:
    """Yield a :class:`~stream.pipeline.Step` per processed frame of ``source``.

    Parameters
    ----------
    source : Source or str
        Anything ``--source`` accepts, or an opened :class:`~stream.stage.Source`.
    config : AppConfig or None
        Default: :func:`load_config` with no file (the project defaults: realtime pacing,
        no outputs but a viewer or a default .rrd; set ``sinks.headless`` for none).
    stages, sinks, log, progress
        As for :class:`~stream.pipeline.Pipeline`.

    Yields
    ------
    Step
        After every sink was handed the frame.

    Raises
    ------
    StreamError, SFSError, NavError
        From opening or running any part; everything opened is closed first.
    """
    options = {} if log is None else {"log": log}
    with Pipeline(load_config() if config is None else config, source=source, stages=stages, sinks=sinks,
                  progress=progress, **options) as pipeline:
        yield from pipeline
