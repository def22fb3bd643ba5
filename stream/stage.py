"""The three roles in the pipeline: a source, stages, and sinks.

Each is a small object with explicit setup (its constructor), one per-frame call and
``close()``.  The pipeline loop (``stream.pipeline``) owns pacing, drops, timing and
shutdown; these objects never read a clock for data, never sleep, never spawn threads
of their own except where noted (a sink may encode on a writer thread).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from stream.frame import Frame


@runtime_checkable
class Source(Protocol):
    """Delivers frames in order.

    Attributes
    ----------
    uri : str
        What the user passed to ``--source``.
    live : bool
        True for a camera: it cannot be paused, so the pipeline drops stale frames.
    fps : float or None
        Nominal frame rate, used to pace realtime playback of files.
    """

    uri: str
    live: bool
    fps: float | None

    def read(self) -> Frame | None:
        """Return the next frame, or ``None`` at the end of the stream.

        Raises :class:`stream.errors.NoFramesError` when the very first read fails.
        """
        ...

    def close(self) -> None: ...


@runtime_checkable
class Stage(Protocol):
    """Turns a frame into a frame with one more result attached."""

    name: str

    def process(self, frame: Frame) -> Frame: ...

    def close(self) -> None: ...


@runtime_checkable
class OverlappedStage(Stage, Protocol):
    """A stage that computes elsewhere (another process), so the loop can keep frames in flight.

    As the first stage, the loop hands it up to ``depth`` frames with ``submit`` (the next one
    while it finishes the previous one with the later stages and the sinks) and takes them back,
    in the order they went in, with ``collect``: the frame with its result and the stage's own
    compute time in ns.  ``process`` does both for one frame.
    """

    depth: int

    def submit(self, frame: Frame) -> None: ...

    def collect(self) -> tuple[Frame, int]: ...


@runtime_checkable
class Sink(Protocol):
    """Consumes processed frames at the end of the pipeline.

    ``write`` must not raise for a transient logging problem (report it and go on);
    it raises :class:`stream.errors.SinkError` only when its output is lost for good.
    ``close`` flushes and finalizes the output so it is readable; it is idempotent.
    """

    name: str

    def write(self, frame: Frame) -> None: ...

    def close(self) -> None: ...
