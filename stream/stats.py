"""Run statistics: frames, drops, throughput, latency, per-stage time percentiles and each sink's counts.

Memory stays bounded on runs of any length: each series (latency, each stage's time)
keeps a fixed-size uniform reservoir sample (Vitter's algorithm R) of
:data:`RESERVOIR_SIZE` values.  Up to that many frames the percentiles are exact;
beyond it they are those of a uniform random sample of the whole run (the seed is
fixed, so a run's numbers are reproducible).  Maxima are tracked exactly.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from sfs.stats import percentiles
from stream.errors import ConfigError

if TYPE_CHECKING:
    from stream.sinks.writer import WriterStats

#: Values kept per series; percentiles are exact for runs up to this many frames.
RESERVOIR_SIZE = 4096


class Reservoir:
    """A uniform random sample of a stream of values, of fixed size, plus the exact max.

    Parameters
    ----------
    size : int
        Values kept.
    seed : int
        Seed of the replacement choices.
    """

    def __init__(self, size: int = RESERVOIR_SIZE, *, seed: int = 0) -> None:
        if size < 1:
            raise ConfigError(f"reservoir size must be >= 1, got {size!r}")
        self._size = size
        self._values: list[float] = []
        self._seen = 0
        self._random = random.Random(seed)
        self.max = float("nan")

    def __len__(self) -> int:
        return len(self._values)

    @property
    def seen(self) -> int:
        """How many values were added in total."""
        return self._seen

    def add(self, value: float) -> None:
        """Offer one value to the sample."""
        self._seen += 1
        if not value <= self.max:
            self.max = float(value)
        if len(self._values) < self._size:
            self._values.append(float(value))
            return
        slot = self._random.randrange(self._seen)
        if slot < self._size:
            self._values[slot] = float(value)

    def percentiles(self, qs: tuple[float, ...]) -> list[float]:
        """Percentiles ``qs`` (0..100, linear interpolation) of the sample; NaN when empty.

        ``np.percentile``'s values (:func:`sfs.stats.percentiles`): its own call imports ``numpy.ma``
        on first use (``np.unique``), ~45 ms of CPU once per run in the command, at its end.
        """
        if not self._values:
            return [float("nan")] * len(qs)
        return [float(v) for v in percentiles(np.asarray(self._values, np.float64), qs)]


class RunStats:
    """Accumulates what the ``--stats-json`` report needs, frame by frame.

    Times are given in integer nanoseconds and reported in milliseconds.  ``fps`` is
    frames processed divided by the processing wall time: from the start of the first
    frame's processing to the end of the last one's.  Every processed frame is handed to
    every sink, so ``frames`` is also what each sink was given.
    """

    def __init__(self) -> None:
        self.frames = 0
        self.dropped = 0
        #: Frames whose timestamp did not increase, given the previous one's + 1 ns (see the pipeline).
        self.restamped = 0
        self._latency = Reservoir()
        self._stages: dict[str, Reservoir] = {}
        self._sinks: dict[str, WriterStats] = {}
        self._first_start_ns: int | None = None
        self._last_end_ns: int | None = None

    def add_frame(self, *, start_ns: int, end_ns: int, latency_ns: int, timings_ns: Mapping[str, int]) -> None:
        """Record one processed frame.

        Parameters
        ----------
        start_ns, end_ns : int
            Monotonic times when the loop began and finished the frame.
        latency_ns : int
            Capture (or release, for files) to result after the last stage.
        timings_ns : mapping of str to int
            Wall time of each stage on this frame (``Frame.timings_ns``).
        """
        if self._first_start_ns is None:
            self._first_start_ns = start_ns
        self._last_end_ns = end_ns
        self.frames += 1
        self._latency.add(latency_ns / 1e6)
        for name, duration_ns in timings_ns.items():
            stage = self._stages.get(name)
            if stage is None:  # not setdefault: its Reservoir (a random.Random seeded) took 8 us a call, twice a frame
                stage = self._stages[name] = Reservoir()
            stage.add(duration_ns / 1e6)

    def add_sink(self, name: str, counts: WriterStats) -> None:
        """Record what happened to the frames a sink was given, once it has closed.

        Parameters
        ----------
        name : str
            The sink's ``name`` (``"mcap"``, ``"rerun"``), its key in the report.
        counts : WriterStats
            The sink's ``stats()`` after ``close()``, so that a failure in finalizing counts.

        Raises
        ------
        ConfigError
            When a sink of that name was already recorded: the report has one entry per name.
        """
        if name in self._sinks:
            raise ConfigError(f"sink {name!r} is recorded twice; each sink of a run needs its own name")
        self._sinks[name] = counts

    @property
    def wall_s(self) -> float:
        """Processing wall time so far, in seconds (0 before the first frame)."""
        if self._first_start_ns is None or self._last_end_ns is None:
            return 0.0
        return (self._last_end_ns - self._first_start_ns) / 1e9

    @property
    def fps(self) -> float:
        """Frames processed per second of processing wall time (0 until measurable)."""
        wall = self.wall_s
        return self.frames / wall if wall > 0.0 else 0.0

    def to_json_dict(self) -> dict[str, Any]:
        """The ``--stats-json`` report.

        Returns
        -------
        dict
            ``{"frames", "dropped", "restamped", "fps", "latency_ms": {"p50", "p95", "p99", "max"},
            "stages_ms": {stage: {"p50", "p95", "max"}}, "sinks": {sink: {"given", "written",
            "dropped", "errors", "failure"}}}``; statistics of an empty series are ``None``
            (JSON has no NaN).  Top-level ``dropped`` counts frames the source delivered that
            were never processed, ``restamped`` those whose timestamp did not increase; a sink's
            ``given`` is ``frames``, its ``dropped`` the frames its full queue dropped, ``errors``
            the frames lost to errors and ``failure`` why its
            output stopped for good, or ``None`` (:class:`stream.sinks.writer.WriterStats`).
            For a file written in chunks, ``written`` may include frames of the chunk a fatal
            error lost, so ``given - written`` is a lower bound of the frames lost.
        """
        def finite(value: float) -> float | None:
            return value if np.isfinite(value) else None

        p50, p95, p99 = self._latency.percentiles((50.0, 95.0, 99.0))
        stages = {}
        for name, series in self._stages.items():
            s50, s95 = series.percentiles((50.0, 95.0))
            stages[name] = {"p50": finite(s50), "p95": finite(s95), "max": finite(series.max)}
        return {
            "frames": self.frames,
            "dropped": self.dropped,
            "restamped": self.restamped,
            "fps": self.fps,
            "latency_ms": {"p50": finite(p50), "p95": finite(p95), "p99": finite(p99),
                           "max": finite(self._latency.max)},
            "stages_ms": stages,
            "sinks": {name: {"given": self.frames, "written": counts.written, "dropped": counts.dropped_overflow,
                             "errors": counts.errors, "failure": counts.failure}
                      for name, counts in self._sinks.items()},
        }
