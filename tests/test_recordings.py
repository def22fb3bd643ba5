"""Golden regression over recordings/ (what CI runs), and the recorded-stream round trips.

Each ``recordings/<clip>.mcap`` is replayed through the whole pipeline (as fast as
possible, default configuration) and its per-frame figures are compared with
``<clip>.golden.jsonl`` within the tolerances of :data:`stream.regress.FIELDS`.
After a deliberate change of the SFS or navigation output, re-bless with
``oralstream regress --bless`` (or regenerate everything with
``python scripts/make_recordings.py``) and review the diff of the goldens.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from nav.config import NavConfig
from stream.cli import main
from stream.config import SourceConfig, load_config
from stream.mcap_tools import inspect_mcap, recover_mcap
from stream.pipeline import run_pipeline
from stream.record import record
from stream.regress import (
    FIELDS,
    FiguresSink,
    check,
    compare_figures,
    golden_path,
    read_golden,
    regress_config,
    run_recording,
)
from stream.sources.mcap_source import McapSource

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
CLIPS = sorted(p.stem for p in RECORDINGS.glob("*.mcap"))
#: The README's sample clip.
SAMPLE = "oral_elbow_pass"
#: The clip with saliva highlights and a blank stretch.
SALIVA = "oral_elbow_saliva_blank"
DEPTH_FIELDS = {name for name in FIELDS if name.startswith("depth_")}
NAV_FIELDS = {"lumen_x", "lumen_y", "slope", "steer_x", "steer_y", "confidence", "innovation_nis", "valid",
              "advance", "gated", "coasting"}


def _mcap(clip: str) -> Path:
    return RECORDINGS / f"{clip}.mcap"


def test_recordings_exist() -> None:
    assert {SAMPLE, SALIVA} <= set(CLIPS), "recordings/ is incomplete: run `python scripts/make_recordings.py`"
    for clip in CLIPS:
        for suffix in (".avi", ".truth.jsonl", ".golden.jsonl"):
            assert (RECORDINGS / f"{clip}{suffix}").is_file(), f"{clip}{suffix} is missing"


@pytest.mark.parametrize("clip", CLIPS)
def test_replay_matches_golden(clip: str) -> None:
    comparison = check(_mcap(clip), regress_config())
    assert comparison.ok, comparison.report()


@pytest.mark.parametrize("clip", CLIPS)
def test_truth_and_golden_cover_every_recorded_frame(clip: str) -> None:
    lines = (RECORDINGS / f"{clip}.truth.jsonl").read_text().splitlines()
    header, truth = json.loads(lines[0]), [json.loads(line) for line in lines[1:]]
    _, golden = read_golden(golden_path(_mcap(clip)))
    with _mcap(clip).open("rb") as f:
        log_times = [message.log_time for _, _, message in make_reader(f).iter_messages(topics=["/camera/image"])]
    assert header["frames"] == len(truth) == len(golden) == len(log_times)
    assert [t["timestamp_ns"] for t in truth] == [g["timestamp_ns"] for g in golden] == log_times


def test_avi_holds_the_recorded_frames_within_jpeg_error() -> None:
    """The README's sample .avi shows the same frames as the lossless recording."""
    source = McapSource(str(_mcap(SAMPLE)), SourceConfig())
    video = cv2.VideoCapture(str(RECORDINGS / f"{SAMPLE}.avi"))
    try:
        count = 0
        while (frame := source.read()) is not None:
            ok, image = video.read()
            assert ok, f"the .avi ends before frame {frame.index}"
            if frame.image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            # MJPG of smooth, lightly noisy frames: a mean error of a grey level or so.
            assert np.abs(image.astype(np.int16) - frame.image).mean() < 2.0
            count += 1
        assert count > 0 and not video.read()[0]
    finally:
        source.close()
        video.release()


def test_navigation_change_fails_on_navigation_fields_only() -> None:
    config = regress_config(load_config(overrides={"nav": {"measurement_noise": 0.2}}))
    comparison = check(_mcap(SAMPLE), config)
    assert not comparison.ok
    first = comparison.mismatches[0]
    assert first.field in NAV_FIELDS
    # The first frame initializes the filter on the measurement itself: no change there.
    assert first.frame >= 1
    report = comparison.report()
    assert f"first divergence: frame {first.frame}, {first.field}" in report
    assert f"nav.measurement_noise: {NavConfig().measurement_noise} -> 0.2" in report
    # Depth is computed before navigation and must not move.
    assert not {m.field.split("[")[0] for m in comparison.mismatches} & DEPTH_FIELDS


def test_saliva_threshold_change_fails_on_depth() -> None:
    config = regress_config(load_config(overrides={"sfs": {"preprocess": {"highlight_k": 1.5}}}))
    comparison = check(_mcap(SALIVA), config)
    assert not comparison.ok
    first = comparison.mismatches[0]
    assert first.field.split("[")[0] in DEPTH_FIELDS
    assert f"first divergence: frame {first.frame}, {first.field}: expected" in comparison.report()
    assert "sfs.preprocess.highlight_k: 3.0 -> 1.5" in comparison.report()


def test_recording_then_replaying_reproduces_the_direct_run(tmp_path: Path) -> None:
    clip = str(RECORDINGS / f"{SAMPLE}.avi")
    config = regress_config()
    direct = FiguresSink()
    run_pipeline(config, source=clip, sinks=[direct])
    recorded = tmp_path / "recorded.mcap"
    record(clip, recorded, load_config())
    replayed = run_recording(recorded, config)
    # The replayed pixels are bit-identical (tests/stream/test_record.py), but the SFS core
    # is not bit-reproducible run to run (cv2.magnitude's float32 result depends on the
    # arrays' memory alignment, ~1 ulp), so the figures are held to the golden tolerances.
    comparison = compare_figures(direct.figures, replayed, recording="recorded")
    assert comparison.ok, comparison.report()


def test_truncated_recording_is_reported_and_recovered_prefix_replays_like_the_golden(tmp_path: Path) -> None:
    source = _mcap(SAMPLE)
    with source.open("rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 2, "the sample clip must span more than one chunk (one second)"
    first_end = chunks[0].chunk_start_offset + chunks[0].chunk_length
    cut_at = first_end + chunks[1].chunk_length // 2  # a crash while the second chunk was being written
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(source.read_bytes()[:cut_at])

    info = inspect_mcap(cut)
    assert not info.complete and "truncated" in info.problem
    fixed = tmp_path / "fixed.mcap"
    result = recover_mcap(cut, fixed)
    with source.open("rb") as f:
        first_chunk = [m.log_time for _, _, m in make_reader(f).iter_messages()
                       if m.log_time <= chunks[0].message_end_time]
    assert result.messages == len(first_chunk) > 0

    _, golden = read_golden(golden_path(source))
    replayed = run_recording(fixed, regress_config())
    assert [f["timestamp_ns"] for f in replayed] == first_chunk
    comparison = compare_figures(golden[: len(replayed)], replayed, recording="recovered")
    assert comparison.ok, comparison.report()


def test_readme_sample_command_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`oralstream --source recordings/oral_elbow_pass.avi` (here without a viewer, as fast as possible)."""
    stats = tmp_path / "stats.json"
    code = main(["--source", str(RECORDINGS / f"{SAMPLE}.avi"), "--pace", "asap", "--headless", "--quiet",
                 "--stats-json", str(stats)])
    assert code == 0, capsys.readouterr().err
    assert json.loads(stats.read_text())["frames"] == len(read_golden(golden_path(_mcap(SAMPLE)))[1])
