"""Golden regression over recordings/ (what CI runs), and the recorded-stream round trips.

Each ``recordings/<clip>.mcap`` is replayed through the whole pipeline (as fast as
possible, default configuration) and its per-frame figures are compared with
``<clip>.golden.jsonl`` within the tolerances of :data:`stream.regress.FIELDS`.
After a deliberate change of the SFS or navigation output, re-bless with
``oralstream regress --bless`` (or regenerate everything with
``python scripts/make_recordings.py``) and review the diff of the goldens.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from nav.config import NavConfig
from stream.cli import main
from stream.config import SourceConfig, load_config
from stream.frame import Frame
from stream.mcap_tools import inspect_mcap, recover_mcap
from stream.pipeline import run_pipeline
from stream.record import record
from stream.regress import (
    FIELDS,
    FiguresSink,
    check,
    check_accuracy,
    check_with_figures,
    compare_figures,
    golden_path,
    read_golden,
    regress_config,
    run_recording,
)
from stream.sources.mcap_source import McapSource
from stream.truth import floors_path, read_floors, truth_path

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
REPO = RECORDINGS.parent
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
def test_replay_matches_golden_and_keeps_its_accuracy_floors(clip: str) -> None:
    comparison, figures = check_with_figures(_mcap(clip), regress_config())
    assert comparison.ok, comparison.report()
    accuracy = check_accuracy(_mcap(clip), figures, read_floors(floors_path(RECORDINGS)))
    assert accuracy is not None, f"{clip} has no truth file"
    assert accuracy.ok, accuracy.report()
    # Every metric the clip can measure has a floor (a floor removed by hand would hide a drop).
    measurable = {name for name, value in accuracy.accuracy.as_dict().items() if value == value}
    assert measurable <= set(accuracy.floor), f"{clip}: no floor for {sorted(measurable - set(accuracy.floor))}"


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


class _MirroredSteering:
    """A stage after navigation that mirrors the steering point through the centre (a sign error): a
    deliberately worse navigator."""

    name = "mirror"

    def process(self, frame: Frame) -> Frame:
        nav = frame.nav
        return frame.with_(nav=dataclasses.replace(nav, steer_x=-nav.steer_x, steer_y=-nav.steer_y))

    def close(self) -> None:
        """Nothing to release."""


def test_regress_fails_on_worse_navigation_even_after_bless(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    for suffix in (".mcap", ".golden.jsonl", ".truth.jsonl"):
        shutil.copy(RECORDINGS / f"{SAMPLE}{suffix}", tmp_path)
    floors = tmp_path / "accuracy.toml"
    shutil.copy(floors_path(RECORDINGS), floors)
    folder = str(tmp_path)
    assert main(["regress", "--recordings", folder]) == 0, capsys.readouterr().out  # the current navigator passes
    assert f"{SAMPLE}.mcap: OK" in capsys.readouterr().out

    import stream.pipeline

    real_stages = stream.pipeline.default_stages
    monkeypatch.setattr(stream.pipeline, "default_stages",
                        lambda config, **kw: [*real_stages(config, **kw), _MirroredSteering()])
    assert main(["regress", "--recordings", folder]) == 1
    out = capsys.readouterr().out
    assert "ACCURACY BELOW FLOOR: lumen_error_median_deg" in out and "MISMATCH" in out

    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert main(["regress", "--bless", "--recordings", folder]) == 1  # blessing accepts outputs, not worse accuracy
    assert "nothing blessed" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before

    assert main(["regress", "--bless", "--accept-lower-accuracy", "--recordings", folder]) == 0
    assert "lowered: lumen_error_median_deg" in capsys.readouterr().out
    assert read_floors(floors).recordings[f"{SAMPLE}.mcap"]["lumen_error_median_deg"] > \
        read_floors(floors_path(RECORDINGS)).recordings[f"{SAMPLE}.mcap"]["lumen_error_median_deg"] + 10.0
    assert main(["regress", "--recordings", folder]) == 0  # the lowered floor is the new standard


def test_accept_lower_accuracy_needs_bless(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["regress", "--accept-lower-accuracy", "--recordings", str(RECORDINGS)]) == 2
    assert "pass it with --bless" in capsys.readouterr().err


def test_every_recording_with_truth_has_floors() -> None:
    floors = read_floors(floors_path(RECORDINGS))
    assert {f"{clip}.mcap" for clip in CLIPS if truth_path(_mcap(clip)).is_file()} == set(floors.recordings)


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


def _make_recordings(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(REPO / "scripts" / "make_recordings.py"), *args], cwd=REPO,
                          capture_output=True, text=True, timeout=600)


def test_make_recordings_regenerates_the_truth_byte_for_byte_through_the_guard(tmp_path: Path) -> None:
    # The script is seeded: its truth equals the committed one; written under .part and renamed,
    # nothing else is left in the folder.
    done = _make_recordings("--out", str(tmp_path), "--clips", "oral_elbow_pass", "--truth-only")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["oral_elbow_pass.truth.jsonl"]
    assert (tmp_path / "oral_elbow_pass.truth.jsonl").read_bytes() == \
        (RECORDINGS / "oral_elbow_pass.truth.jsonl").read_bytes()


@pytest.mark.parametrize("name", ["oral_elbow_pass.avi", "oral_elbow_pass.mcap", "oral_elbow_pass.truth.jsonl"])
def test_make_recordings_refuses_a_file_of_another_kind_at_a_clips_name(name: str, tmp_path: Path) -> None:
    # --out pointed at a folder of one's own: a note named like a clip's file is not replaced.
    (tmp_path / name).write_text("my notes\n")
    done = _make_recordings("--out", str(tmp_path), "--clips", "oral_elbow_pass")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("make_recordings: error: ") and "--force" in lines[0], lines
    assert name in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    assert (tmp_path / name).read_text() == "my notes\n"
