"""A realtime run's MCAP: every processed frame with its latency (the scheduling experiments of round 8 were
reverted at integration; see docs/performance.md)."""

from __future__ import annotations

import pytest

from stream.pipeline import run_pipeline
from tests.stream.test_mcap_sink import make_frames, read_by_topic
from tests.stream.test_pipeline import ListSource, Stage, config


class FramesSource(ListSource):
    """:func:`make_frames`' frames (depth and commands) as a file at ``fps``."""

    def __init__(self, count: int, *, fps: float) -> None:
        super().__init__(count, fps=fps)
        self._frames = make_frames(count)

    def read(self):
        frame = super().read()
        return None if frame is None else self._frames[frame.index].with_(
            timestamp_ns=frame.timestamp_ns, capture_ns=0)


@pytest.mark.parametrize("no_drop", [False, True])
def test_a_realtime_run_writes_every_processed_frame_with_its_latency_to_the_mcap(tmp_path, no_drop: bool) -> None:
    from stream.mcap_schema import TOPIC_IMAGE, TOPIC_LATENCY
    from stream.sinks.mcap_sink import McapSink

    frames, logs = 20, []
    path = tmp_path / "run.mcap"
    result = run_pipeline(config(pace="realtime", no_drop=no_drop), source=FramesSource(frames, fps=100.0),
                          stages=[Stage()], sinks=[McapSink(path, log=logs.append)])
    topics = read_by_topic(path.read_bytes())
    latency = [decoded for _, _, decoded in topics[TOPIC_LATENCY]]
    assert len(topics[TOPIC_IMAGE]) == len(latency) == result.stats["frames"] == frames - result.stats["dropped"]
    if no_drop:
        assert [entry["frame"] for entry in latency] == list(range(frames))
    assert all(entry["latency_ms"] is not None and entry["latency_ms"] >= 0.0 and "work" in entry["stages_ms"]
               for entry in latency)
    assert not logs
