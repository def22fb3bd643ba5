"""Hysteresis: a threshold with a dead band, on synthetic confidence sequences."""

from __future__ import annotations

import itertools

import numpy as np

from nav.hysteresis import Hysteresis


def _flips(decisions: list[bool]) -> int:
    return sum(a != b for a, b in itertools.pairwise(decisions))


def test_switches_on_at_threshold_plus_margin_and_off_below_threshold_minus_margin():
    latch = Hysteresis(0.2, 0.1)
    assert not latch.on
    assert [latch.update(v) for v in (0.299, 0.301, 0.11, 0.101, 0.099, 0.299, 0.301)] == [
        False, True, True, True, False, False, True]


def test_a_hard_floor_switches_off_below_the_threshold_itself():
    latch = Hysteresis(0.4, 0.1, hard_floor=True)
    assert [latch.update(v) for v in (0.45, 0.5, 0.41, 0.4, 0.399, 0.45, 0.5)] == [
        False, True, True, True, False, False, True]


def test_no_measurement_switches_off_at_once():
    latch = Hysteresis(0.2, 0.1)
    latch.update(0.9)
    assert not latch.update(0.9, available=False)


def test_zero_margin_is_the_plain_threshold():
    values = np.random.default_rng(0).uniform(0.0, 1.0, 200)
    latch = Hysteresis(0.4, 0.0)
    assert [latch.update(float(v)) for v in values] == [bool(v >= 0.4) for v in values]


def test_noise_about_the_threshold_flips_far_less():
    # Confidence 0.2 + Gaussian noise of sd 0.05 (seed 1), the spread of a low-evidence stretch:
    # a plain threshold flips on about half the frames (measured 169 of 300); a band of +-0.1
    # (two sd) leaves only the excursions beyond two sd (measured 9), under a tenth.
    values = 0.2 + np.random.default_rng(1).normal(0.0, 0.05, 300)
    flips = {}
    for margin in (0.0, 0.1):
        latch = Hysteresis(0.2, margin)
        flips[margin] = _flips([latch.update(float(v)) for v in values])
    assert flips[0.0] > 100
    assert flips[0.1] < flips[0.0] / 10


def test_resume_brings_an_interrupted_decision_back_at_the_lower_threshold():
    latch = Hysteresis(0.2, 0.1, resume=True)
    # On at 0.35, held at 0.25 (inside the band), then three frames without a measurement.
    decisions = [latch.update(0.35), latch.update(0.25)]
    decisions += [latch.update(0.25, available=False) for _ in range(3)]
    # Back at 0.25: on again, without reaching 0.3 first; then off below 0.1 as always.
    decisions += [latch.update(0.25), latch.update(0.12), latch.update(0.09), latch.update(0.25)]
    assert decisions == [True, True, False, False, False, True, True, False, False]


def test_resume_does_not_switch_on_what_was_off():
    latch = Hysteresis(0.2, 0.1, resume=True)
    decisions = [latch.update(0.25), latch.update(0.25, available=False), latch.update(0.25), latch.update(0.31)]
    assert decisions == [False, False, False, True]
    # Without resume an interruption needs the upper threshold again.
    plain = Hysteresis(0.2, 0.1)
    assert [plain.update(0.35), plain.update(0.25, available=False), plain.update(0.25)] == [True, False, False]


def test_resume_frames_bring_back_a_track_that_dipped_just_before_the_interruption():
    # On, one frame at 0.01 (below the lower threshold) just before three frames without a measurement,
    # then 0.25 (inside the band): with resume_frames 0 it needs 0.3 again; with 2 it resumes.
    values = [(0.35, True), (0.01, True)] + [(0.0, False)] * 3 + [(0.25, True)] * 3
    for frames, expected in ((0, [True, False, False, False, False, False, False, False]),
                             (2, [True, False, False, False, False, True, True, True])):
        latch = Hysteresis(0.2, 0.1, resume=True, resume_frames=frames)
        assert [latch.update(v, available=a) for v, a in values] == expected


def test_resume_frames_hold_the_lower_threshold_for_the_first_frames_after():
    # A cover lifting over a frame or two: 0.05 (below 0.1), then 0.15.  With resume_frames 2 the
    # lower threshold still applies on the second and third frames after; not on the fourth.
    for after, expected in (([0.05, 0.15], [False, True]), ([0.05, 0.05, 0.15], [False, False, True]),
                            ([0.05, 0.05, 0.05, 0.15], [False, False, False, False])):
        latch = Hysteresis(0.2, 0.1, resume=True, resume_frames=2)
        latch.update(0.35)
        latch.update(0.0, available=False)
        assert [latch.update(v) for v in after] == expected


def test_resume_frames_do_not_reach_back_further():
    # Off for 3 frames before the interruption: beyond resume_frames 2, nothing to resume.
    latch = Hysteresis(0.2, 0.1, resume=True, resume_frames=2)
    decisions = [latch.update(v) for v in (0.35, 0.05, 0.05, 0.05)]
    decisions += [latch.update(0.0, available=False), latch.update(0.25)]
    assert decisions == [True, False, False, False, False, False]


def test_rejoin_asks_for_the_lower_threshold_on_that_frame_only():
    # Off, inside the band (0.1..0.3): on only on the frame the caller says the track is found again.
    latch = Hysteresis(0.2, 0.1)
    assert [latch.update(v, rejoin=r) for v, r in ((0.15, False), (0.15, True), (0.15, False), (0.05, False),
                                                   (0.15, False), (0.09, True))] == [
        False, True, True, False, False, False]
