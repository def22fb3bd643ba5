"""Typed, validated configuration of the navigation stage."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from nav.errors import NavConfigError

#: Upper bounds of the unbounded settings: ten half image sizes of noise, an hour of gap, ...
_CEILINGS = {"depth_offset": 1e3, "bend_slope": 1e3, "process_noise": 1e6, "initial_velocity_std": 1e3,
             "measurement_noise": 10.0, "gate_chi2": 1e6, "max_gated": 1e6, "reset_gap_s": 3600.0,
             "advance_radius": 10.0, "advance_settle_frames": 1e6, "blur_sharpness": 1.0,
             "process_noise_max": 1e6, "nis_window": 1000, "advance_max_brightening": 1e6, "lit_level": 1e3,
             "brightening_window_s": 3600.0, "exposure_max_hold_s": 3600.0, "gain_step": 1e6,
             "gain_step_blank_hold_s": 3600.0,
             "saturating_step_ratio": 1e6,
             "resume_frames": 1e6, "rejoin_frames": 1e6, "rejoin_radius": 10.0,
             "steer_smoothing": 1e3, "switch_hold": 10.0,
             "region_hold_radius": 10.0, "region_hold_frames": 1e6}


@dataclass(frozen=True, slots=True)
class NavConfig:
    """Parameters of the lumen features and the steering Kalman filter.

    Attributes
    ----------
    deep_fraction : float
        The smallest level of the candidate lumen regions: the components of the top
        ``deep_fraction`` of the field's lumen score, and of 2 and 4 times it (blank pixels score
        highest; see :mod:`nav.features`, :mod:`nav.regions`).  0.05 measured best on rendered
        elbows (benchmarks/bench_nav.py).
    depth_offset : float
        The normalized depth ``d`` is z-depth up to an unknown scale and offset; the lumen
        score takes the ray distance as ``(d + depth_offset) / cos(alpha)``, so this is the
        assumed nearest z in units of the depth range.  Larger values lean the lumen toward
        the periphery: at the rim of a 90 deg field a wall outranks a lumen that is deeper by
        less than ``depth_offset * (sqrt(2) - 1)``.  On the rendered elbow
        (benchmarks/bench_nav.py, paper model) the p90 steering error with the lumen in
        view is 14.1 / 12.6 / 11.5 deg for 0.5 / 1 / 2; 1 keeps a centred lumen safely
        ahead of the rim.
    darkness_weight : float
        Weight of the darkness rank against the ray-distance rank in the lumen score (0:
        depth alone, 1: brightness alone); the lumen is dark as well as deep, while a wall
        at grazing incidence reads deep but is lit.  0.5 measured best when chosen; re-measured in
        round 5 (docs/accuracy.md, Navigation), brightness alone (1.0) scores as well or better on
        the rendered tuning families and the torus tuning seeds and slightly worse on patient 1
        (hit 0.80 against 0.81), so 0.5 was kept for the real frames.
    min_support : float
        A frame where less than this fraction of the field has a usable depth estimate gives no
        measurement (blank, saturated or occluded frame).
    saturation_level : float
        Linear brightness (0..1) at or above which a pixel is saturated: its shading, and so its
        depth, says nothing, and it does not support the estimate.
    bend_slope : float
        Side-view slope (normalized depth per normalized image height) below which, in absolute
        value, no bend is read.
    process_noise : float
        Spectral density of the white-acceleration process noise (normalized image
        units^2 / s^3) while the lumen moves as the filter expects: the floor of the
        innovation-adaptive process noise (:mod:`nav.filter`).  100, chosen on the rendered tuning
        families (benchmarks/bench_nav.py; 150 frames a clip, steering median / p90 deg, excess
        jitter deg/frame, lag frames).  With a constant noise 0.3 gives 9.3 / 33.1, 1.58, 4; 3 gives
        9.0 / 14.4, 1.07, 3; 30 gives 8.9 / 10.6, 0.51, 1 (an earlier lumen point).  With the adaptive
        noise (``process_noise_max`` 3000, ``coast_velocity_decay_s`` 0.1) and the current lumen point,
        a floor of 10 / 30 / 100 gives 7.1 / 11.6, 0.75 / 7.0 / 11.7, 0.57 / 7.0 / 11.4, 0.54 on the
        tuning family and 7.9 / 46.8, 0.90 / 7.7 / 46.7, 0.90 / 7.7 / 46.1, 0.76 on tuning-occluded,
        against 7.3 / 13.1, 0.87 and 8.0 / 50.3, 1.19 for a constant 30 (tuning raw lumen point
        6.9 / 11.3, 0.48): a lower floor smooths the steady stretches but lags into each swing.
    process_noise_max : float
        Ceiling of the adaptive process noise.  A measurement beyond the chi-square gate under the
        current noise is tested again under this one: within the gate there, it is a swing, followed
        at once with this noise; beyond it, an outlier, gated.  Equal to ``process_noise``: a
        constant noise.  3000 on the tuning family (floor 30, the earlier lumen point): 300 gives
        7.2 / 13.3, 0.89 (a 50-degree swing in 3 frames is still gated on its first frame), 3000 and
        30000 7.1 / 12.3, 0.62.
    nis_window : int
        The process noise is raised when the NIS of the last ``nis_window`` measurements sums above
        its chi-square 95 % quantile (``2 nis_window`` degrees of freedom), by their mean over its
        expectation 2 (at least doubled), and halved toward ``process_noise`` after each measurement
        within it.  3 (1 gives the same figures on the tuning family within 0.02 deg/frame).
    coast_velocity_decay_s : float
        While coasting (no usable measurement), the filtered velocity relaxes to zero with this time
        constant and the position moves by its integral: a coast extrapolated along the last velocity
        drifted off during stretches the gates reject (the tuning family's blur-gated frames, 6 deg
        in 11 frames).  0.1 s (tuning family, floor 30, ceiling 3000, the earlier lumen point): 0.05 /
        0.1 / 0.2 / none give 7.1 / 12.3, 0.62 / 7.1 / 12.3, 0.62 / 7.0 / 12.3, 0.62 / 7.2 / 12.3, 0.65.
    gated_prediction : str
        What a step whose measurement the chi-square gate rejected predicts.  ``"extrapolate"``: the
        constant-velocity prediction the gate was tested against.  ``"coast"``: a coast from the
        previous state (the velocity relaxing with ``coast_velocity_decay_s``, as without a
        measurement).  ``"hold"``: a coast from the previous state with its velocity set to zero.
        A noisy lumen point that jumps and comes back (fresh5: low-confidence frames behind a black
        instrument) was followed on the jump, then gated on the way back, and the extrapolation of
        the jump's velocity carried the command out of the image (normalized x, y of 2-3) for 2-3
        frames.
    max_rollback : int
        1: a measurement the gate rejects is tested again against the state before the last
        accepted measurement, predicted over both frames; within the gate there, the last one was the
        outlier (a point that leapt for a frame and came back), and the filter takes it back and this
        one instead (:mod:`nav.filter`).  0: no roll-back.  fresh5's low-confidence frames behind a
        black instrument: a one-frame jump was followed and the way back gated, leaving the command on
        the jump for a frame more than the raw point.
    initial_velocity_std : float
        Standard deviation of the lumen's image velocity when the filter starts (normalized
        units / s).
    measurement_noise : float
        Standard deviation of a lumen measurement (normalized units), whatever its confidence
        (see :mod:`nav.filter`).
    gate_chi2 : float
        Mahalanobis gate on the innovation (chi-square, 2 degrees of freedom; 13.8 passes 99.9 %
        of consistent measurements).
    max_gated : int
        After this many consecutive gated measurements the filter re-initializes on the
        measurement (re-acquire instead of locking out forever).
    reset_gap_s : float
        When no measurement has been accepted for longer than this (a gap between frames or a
        long coast), the filter forgets its state.
    min_confidence : float
        Below this confidence the command is not ``valid`` (nor advances), with the hysteresis of
        ``confidence_margin``; the steering filter still takes the measurement (:mod:`nav.filter`).
    advance_radius : float
        Forward motion is allowed only while the smoothed steering point lies within this
        normalized radius of the image centre (the lumen is ahead).
    advance_confidence : float
        ... and the frame's confidence is at least this, with the hysteresis of
        ``confidence_margin``.
    confidence_margin : float
        Dead band of ``min_confidence`` and ``advance_confidence`` (:mod:`nav.hysteresis`):
        ``valid`` (``advance``'s confidence condition) switches on once the confidence reaches
        the threshold + margin and off once it falls below the threshold - margin (for
        ``advance``, below ``advance_confidence`` itself: forward motion never runs on less); a frame
        without a measurement (blank, saturated, nothing usable) switches both off on that
        frame.  0 is a plain threshold.  0.1 measured on the rendered elbow (benchmarks/bench_nav.py,
        150 frames): ``valid`` flips over the video (near-light / paper / inverse-sqrt) 12 / 12 / 14
        with a plain threshold, 6 / 8 / 9 with 0.05, 4 / 4 / 5 with 0.1, where the two loss
        stretches alone account for 4; ``valid`` and ``advance`` still drop on the first frame of
        every over-exposed and lens-covered stretch, ``advance`` on the first frame out of view;
        near-light in-view p90 error 13.0 -> 12.4 deg, jitter p90 1.0 -> 0.6 deg.  The price:
        acquiring the lumen needs confidence 0.3, and advancing starts at 0.5 and goes on down to 0.3.
    covered_contrast : float
        Frame-quality gate (:mod:`nav.quality`): a frame whose low-passed field brightness has a
        contrast ``(p90 - p10) / (p90 + p10)`` below this is a covered lens.  Rendered tube frames:
        0.68-0.96 (tuning family), a lens on lit tissue 0.03-0.05.
    overexposed_fraction : float
        Gate: more than this fraction of the field at or above ``saturation_level`` is over-exposure.
        Tuning family: ordinary frames near a wall up to 0.48, gain x6 0.60-0.63.
    overexposed_floor : float
        Gate: the darkest tenth of the field brighter than this (relative to ``saturation_level``)
        is over-exposure too (:mod:`nav.quality`): the lumen, lit with the inverse-square falloff of
        its distance, is near black at a sound exposure.  Tuning family (3 clips, 158 frames with the
        lumen in view) 0.002-0.090 and real laryngoscopy sequences 1-2 0.004-0.088, gain x6
        0.24-0.44; 0.15 is about their geometric midpoint.
    overexposed_min_saturated : float
        The ``overexposed_floor`` rule also needs at least this fraction of the field at or above
        ``saturation_level``: over-exposure clips.  A scene lit so that its lumen is not black (an
        ambient term, a short or wide tube) lifts the darkest tenth without clipping anything:
        the 10 SimCol3D frames (another renderer's colon, ``benchmarks/bench_nav_simcol.py``) read
        a floor of 0.25-0.26 with 0 % saturated and were all gated ``overexposed`` without it.
        The tuning families' gain x6 frames saturate 0.32-0.74; 0.05.
    overexposed_min_level : float
        The ``overexposed_floor`` rule also needs the field's median brightness (over ``saturation_level``) at
        or above this: a gain lifts the whole field, while a light guide far from the lens lifts the darkest
        tenth of an ordinary frame without lifting its median.  The fresh6 family (light guide 5.3-5.8 mm off
        the lens) has ordinary frames with a floor of 0.15-0.34, 5-44 % saturated and a median of 0.3-0.9; 68 of
        its 284 in-view frames were gated ``overexposed`` (59 with a median under 0.75) and the steering
        coasted, then had no ray for 39 frames (p90 39.9 deg against the raw point's 23.0,
        ``benchmarks/bench_nav.py --fresh6``).  Gain x6 frames read a median of 0.98-1.02 (tuning,
        tuning-occluded and fresh6 families, those with a floor above 0.1) and 0.70-0.87 for the dim scene of
        ``tests/nav/test_quality.py``; 0.6 keeps all of those gated (chosen on the seen fresh6 and tuning
        families).  0 restores the rule without it.  The hold (``overexposed_release``) does not read it: a gain
        easing off lowers the median first (the dim scene at gain x4: median 0.47, floor 0.12).
    overexposed_release : float
        Once a frame failed the ``overexposed`` gate, the following frames stay ``overexposed``
        until the darkest tenth of the field (the gate's floor, over ``saturation_level``) reads at
        most this: a hysteresis, as for the confidence, so that a gain that eases off slowly is
        not let through at the first frame just under ``overexposed_floor``.  Tuning family and
        real laryngoscopy sequences 1-2 read at most 0.090 at a sound exposure; 0.1.
    advance_max_saturated : float
        ``advance`` also needs at most this fraction of the field at or above ``saturation_level``
        (the same fraction as the ``overexposed`` gate's, which makes a frame invalid only beyond
        ``overexposed_fraction``).  A saturated pixel carries no shading, so no depth: where a
        fifth of the field is unreadable the walls nearest the tip cannot be judged, whether
        the gain is too high or the tip is close to a wall, and neither is a place to move
        forward, though the lumen point may still steer.  Chosen on the rendered tuning family
        only (3 clips, 390 ordinary frames, benchmarks/bench_nav.py): ordinary frames saturate
        median 0.10, p90 0.32; of the 31 that advanced, 29 saturate below 0.2 (max 0.28), so the
        ceiling costs 2 of them; real laryngoscopy sequences 1-2 saturate 0.00.
    advance_max_brightening : float
        ``advance`` also needs the field's median brightness (over ``saturation_level``) at most
        this many times its lowest over the previous ``brightening_window_s``: a sudden
        brightening is a gain change or a fast approach to a wall (the inverse-square falloff),
        neither a time to move forward.  Chosen on the tuning families (tuning and
        tuning-occluded, 6 clips): the 10 ordinary frames that advanced read at most 1.49, the gain
        x6 frames at least 2.01; 1.75 is about their geometric midpoint.  A gain that stays high
        longer than the window is judged by the saturation rules alone.
    brightening_window_s : float
        The window of ``advance_max_brightening``, in seconds of media time (15 frames at 30 fps).
    exposure_jump : float
        Gate: a frame whose share of the field with a colour channel clipped
        (``FrameQuality.clipped``) is at least this much above the previous frame's is
        over-exposed (a gain or exposure step), and so are the frames after it until the share
        falls back (``exposure_release``).  The grey the other gates read misses it: tissue is
        red, its red channel clips first, and a red 255 over green and blue at half is a grey of
        0.6, so a gain x6 frame can hold no grey pixel at full scale.  An absolute share cannot
        tell it either: SimCol3D's colon (another renderer) clips red over 0.42-0.48 of every
        ordinary frame, and the rendered tuning families' frames near a wall up to 0.58.  From one
        frame to the next, ordinary frames rise by at most 0.36 on the tuning families (tuning and
        tuning-occluded: 2 of their 900 ordinary frames reach 0.3) and 0.13 on the torus renderer's
        clips 9001-9006 (benchmarks/bench_nav_torus.py, the tuning seeds); the first gain x6 frame
        by 0.44-0.76 and 0.35-0.91; 0.4, above every ordinary frame's rise: at 0.3 a wall that
        clipped 0.36 more in one frame was held over-exposed while the tip stayed near it, and the
        tuning family's steering went from 7.0 / 11.4 to 7.6 / 13.0 deg (median / p90).  The price:
        the torus clip 9006's gain step (0.35) is missed.  A gain that ramps over several frames is
        left to the other gates.
    exposure_release : float
        The jump's over-exposure ends at the first frame whose clipped share is within this of the
        share before the jump, or has fallen from the highest since by ``exposure_jump`` (the gain
        went back while the view changed).
    exposure_jump_gated_reference : bool
        The jump is measured against the previous frame only if that frame passed the frame-quality gates
        (True; a frame after a gated one has no reference, as for ``gain_step``).  A covered lens or a dark
        frame clips nothing, so with False (the rule before round 10) every lit frame after one read as a jump
        whenever its scene clips ``exposure_jump`` or more of the field: fresh10's clip 10203 (a bright scene,
        ordinary frames clipping 0.32-0.66) went from its lens-covered stretch (clipped 0.00) to 0.62 and was
        held ``overexposed`` for ``exposure_max_hold_s`` (frames 55-145, over its over-exposed stretch):
        valid again after 91 frames (49 with the lumen in view), 51 in-view frames without a command.
        Measured beside False in the same runs, all sets seen (``benchmarks/bench_nav.py --fresh10 --fresh9 --fresh8
        --fresh6 --families tuning tuning-occluded``, ``bench_nav_torus.py --report4 --report5 --report6``, the
        real patients 1-2; docs/accuracy.md, round 10): fresh10 steering 9.1 / 22.2 deg, 1.14 deg/frame, no ray 51
        -> 9.1 / 22.1, 1.08, no ray 2, clip 10203 valid again after its covered / over-exposed stretches 91 / 44
        -> 0 / 1 frames; every other set, gates and real hit rates identical.
    exposure_max_hold_s : float
        ... or after this long (seconds of media time): a clipped share that stays up is the
        scene's own (a red-saturated camera, like SimCol3D's), judged by the other gates from then on.
    gain_step : float
        Gate: a frame whose field median brightness (``FrameQuality.level``) is at least this many
        times the previous frame's (that frame having passed every gate), rising by at least
        ``gain_step_min_rise``, and whose 90th percentile (``upper``) rose by this factor too or as
        far as it could (at ``saturation_level``, or with a tenth of the field colour-clipped: the
        brightest tenth's grey is held where its red clipped) is over-exposed (a gain step), and so
        are the frames after it until the median and the p90 both fall by this factor from their
        highest since (the gain went back) or come within ``sqrt(gain_step)`` of the frame before,
        on two frames in a row (one swing onto a black shadow reads like the gain going back), or
        after ``exposure_max_hold_s``.  Ratios are of the levels plus 0.01.  A gain multiplies every
        pixel, so the whole distribution rises by its factor; turning the view onto a wall lifts the
        part that changed (the median) while the brightest tenth stays.  The saturation and clipping
        rules missed a dim scene lifted into the grey whose darkest tenth is a black occluder
        (fresh5, ``benchmarks/bench_nav.py``: its gain x6 frames saturate 0.02-0.07 and clip
        0.09-0.24 more than before) and the torus clip 9105's step (clipped share +0.21).  Chosen on
        the tuning families, fresh5 and the torus seeds 9001-9006 and 9101-9108 (all seen): ordinary
        frames whose median rose by 0.1 or more rose at most x2.94 with their p90 counted as risen
        (tuning-occluded clip 102, frame 131; x6.72 for a torus frame whose p90 rose x1.15), the
        first gain x6 frames that no other rule gates x4.58-5.17 (fresh5 at both the median and the
        p90, torus 9105 x4.88 with 0.21 clipped); 3.5 is between them.
    gain_step_min_rise : float
        ... with the median rising by at least this (over ``saturation_level``): ratios of levels
        near black mean nothing (fresh5's ordinary frames, a weak light, rise up to x5.8 with the
        median at 0.05: +0.048).  0.1, about the geometric midpoint of that 0.048 and the gain x6
        frames' 0.132-0.22.
    gain_step_blank_hold_s : float
        The longest a gain step measured from a mostly blank reference holds (s): a frame with half its field or
        more without an estimate (darker than the SFS's dark threshold), which passed the gates.  From a black
        frame the ratios cannot tell a gain from the view swinging off the black lumen onto a wall, and the
        release (the levels back within ``sqrt(gain_step)`` of that black frame) never comes in an ordinary
        scene: fresh11's clip 10305, frame 58 (the view down the lumen: median 0.01, p90 0.07, 0.61 blank) was
        the reference, the next ordinary frame (median 0.14, p90 0.51) read as a step x7.5, and ``overexposed``
        held over 80 ordinary frames until ``exposure_max_hold_s`` (valid again 46 frames after its
        over-exposed stretch).  Refusing such a frame as the reference (round 11's first rule) lost the gain
        steps that come out of one: fresh5's clip 9701 (reference median 0.00, 0.64 blank) and fresh12's had
        their gain x6 frames gated only that way (over-exposed not valid 1.00 -> 0.89 and 1.00 -> 0.83); those
        frames read as a sound exposure (saturated 0.04-0.07, colour-clipped 0.20-0.24), as 10305's ordinary
        frame 89 after its black frame 88 does, so no test of the frame tells the two apart.  The step is kept,
        for a short time: after it the frame's own gates decide.  0.5 s: longer than the gain x6 stretches that
        follow a blank reference on the seen sets (8-9 frames, 0.27-0.3 s), shorter than the 1.1 s between
        10305's blank frame and its over-exposed stretch; 15 ordinary frames at most are held at 30 fps.
        ``exposure_max_hold_s`` (or more) is the rule before round 11.
    gain_step_release_upper : float
        A gain step (``gain_step``, ``saturating_step``) is also over, on two frames in a row, at a frame that
        shows nothing a gain over-exposes: under a tenth of its field colour-clipped and its 90th percentile of
        brightness (``FrameQuality.upper``) under this.  Whatever the levels before the step were, such a frame's
        shading is whole: tissue's red clips first, and a red-clipped pixel over green and blue at half is a grey
        of 0.6.  The releases by the levels fail where the step was read off a change of view: fresh14's clip
        10603 looked down its black lumen (frame 114, 0.62 of the field blank), swung onto the wall (median 0.00
        -> 0.11, p90 0.08 -> 0.42: a step) and back onto the lumen; ``overexposed`` held 16 frames (the whole
        ``gain_step_blank_hold_s``), 8 of them with the lumen in view (123-130, clipped 0.00-0.01, p90 0.29-0.32),
        while the command coasted 51-55 deg off and the raw point was 12-20 deg off.  The same held fresh11's clip
        10305 (frames 59-74, 12 in view), fresh9's 10103 (122-149, a reference that was not blank: 3 in view) and
        fresh14's 10605 (41-69, 12 in view).  On the seen sets (bench_nav's tuning, tuning-occluded, fresh5-fresh12,
        fresh14; bench_nav_torus's 9401-9810, 10901-10910) every gain x6 frame clips a tenth of its field or more or
        has a p90 of 0.70 or more (fresh5's 9701, the dimmest after a blank reference: clipped 0.12-0.24, p90
        0.73-0.89; the torus renderer's: p90 0.30-0.47, clipped 0.25-0.93), or is one frame of a stretch whose
        neighbours do (fresh5's 9702 frame 94 and 9703 frame 101: the view onto the black lumen); the frames that
        released the wrongly held steps read p90 0.31-0.47 (0.56-0.59 for fresh9's 10103, whose p90 falls on to
        0.40, and for 10605's covered frames).  0.6; 0 turns the release off (the rule before round 13).
        docs/accuracy.md, round 13: fresh14 13.3 / 34.1 -> 13.1 / 24.0 deg (median / p90), fresh9 11.1 / 31.9 ->
        10.9 / 25.5, fresh11's p90 16.8 -> 16.5, every other seen set, the gates and the real frames unchanged.
        The price: a gain on a scene dim enough that it clips nothing after it is measured from its third frame on
        (a step from a near-black frame at 0.07 of the light to 0.42: ``tests/nav/test_saturating_step.py``);
        ``advance`` stays off for ``brightening_window_s`` after it (``advance_max_brightening``).
    saturating_step : bool
        Gate: a frame that saturates at least ``saturating_step_fraction`` of its field and whose median rose at
        least ``saturating_step_ratio`` times over the gain step's reference (by at least ``gain_step_min_rise``)
        is a gain step too, and so are the frames after it until the saturated share is under
        ``saturating_step_fraction`` again on two frames in a row (or the other releases of ``gain_step``).
        A gain on a bright scene that already clips saturates much of its field, while its median cannot rise
        by the gain: the median's grey is held where the red clipped (fresh11's clips 10303 and 10305, gain x6:
        saturated 0.48 and 0.44, under ``overexposed_fraction``; the median x2.82 and x3.27, under
        ``gain_step``; the clipped share +0.15 and +0.27, under ``exposure_jump``: they passed as ``ok``).  The
        release reads the frame's own state, not the levels before the step: the gain going back
        un-saturates the field wherever the view moved meanwhile.  True; False is the rule before round 11.
    saturating_step_ratio : float
        The median's rise of ``saturating_step`` (ratios of levels plus 0.01).  On the seen sets (bench_nav's
        tuning, tuning-occluded, fresh6, fresh8-fresh11; bench_nav_torus's 9401-9710) the ordinary frames that
        saturate ``saturating_step_fraction`` or more rose at most x1.58 with the lumen in view (fresh11 clip
        10301, frame 90) and x2.8 out of view (clip 10304, frame 72: the view turning onto a near wall, the one
        ordinary frame the rule gates); the first gain x6 frames the rule is for x2.82 and x3.27.  2.5.
    saturating_step_fraction : float
        The saturated share of ``saturating_step``.  Ordinary frames whose median rose ``saturating_step_ratio``
        times or more (by ``gain_step_min_rise`` at least) saturate at most 0.23 with the lumen in view (fresh9
        clip 10101, frame 78) on the same sets, 0.41 out of view (the frame above); the gain x6 frames 0.44 and
        0.48.  0.35.
    saturation_rise_step : bool
        Gate: a frame whose saturated share (at or above ``saturation_level``) is at least ``saturation_rise`` above
        the gain step's reference's (the frame before, having passed every gate) and whose median rose at least
        ``saturating_step_ratio`` times (by ``gain_step_min_rise`` at least) is a gain step too, released as a
        ``gain_step``'s (by the levels, or by a frame that shows nothing a gain over-exposes).  A gain multiplies
        every pixel: the share of the field between 1/gain of saturation and saturation clips at once, while a view
        turning onto a wall brings its bright part into view over frames.  A dark scene lifted into the clip is
        what the other rules miss: fresh16's clip 10806 (``benchmarks/bench_nav.py``), gain x6 from frame 93: the
        median 0.11 -> 0.33 (x2.84, under ``gain_step``), saturated 0.00 -> 0.32 (under
        ``saturating_step_fraction`` and ``overexposed_fraction``), the clipped share +0.38 (under
        ``exposure_jump``), the median under ``overexposed_min_level``: its 9 gain x6 frames passed as ``ok``.
        True; False is the rule before round 15.
    saturation_rise : float
        The saturated share's rise of ``saturation_rise_step``.  On the seen sets (bench_nav's tuning,
        tuning-occluded, fresh9, fresh11, fresh12, fresh14, fresh15, fresh16, frame against frame before, both
        passing the frame's gates), of the frames whose median rose ``saturating_step_ratio`` times or more (by
        ``gain_step_min_rise``) and that no other rule gates, the ordinary ones saturate at most 0.23 more than the
        frame before (fresh9 clip 10101, frame 78; then 0.17, fresh16 10801 frame 17) and fresh16's 10806 frame 93
        (gain x6) 0.32; 0.28, about midway.  Chosen with fresh16 seen (round 15's held-out set, run once before):
        the margin is thin, and fresh12's 10404 (gain x6 from frame 93: +0.20, x3.08) stays missed at its first frame.
    floor_step : bool
        Gate: a frame whose darkest tenth (``FrameQuality.floor``) rose at least ``gain_step`` times over the gain
        step's reference (the frame before, having passed every gate), whose median rose at least
        ``saturating_step_ratio`` times (by ``gain_step_min_rise`` at least) and whose 90th percentile is at
        saturation is a gain step too, released as a ``gain_step``'s.  A gain multiplies every pixel: the whole
        distribution rises by its factor up to the clip.  Where the median is held by the clip (its grey held where
        the red clipped), the darkest tenth, far from the clip, still rises by the gain, and the brightest tenth
        reaches the clip; a view turning onto a wall lifts the quantiles by different factors.  fresh12's clip
        10404 (``benchmarks/bench_nav.py``, gain x6 from frame 93) is what it is for: the median 0.112 -> 0.365
        (x3.08, under ``gain_step``), saturated 0.07 -> 0.27 (+0.20, under ``saturation_rise``; under
        ``saturating_step_fraction``), colour-clipped +0.21 (under ``exposure_jump``), the darkest tenth 0.032 ->
        0.186 (over ``overexposed_floor`` but the median under ``overexposed_min_level``): its 9 gain x6 frames
        passed as ``ok``; its darkest tenth rose x4.64 (ratios of levels plus 0.01).  On the seen sets (bench_nav's
        tuning, tuning-occluded, fresh9, fresh11, fresh12, fresh14, fresh15, fresh16, frame against frame before,
        both passing the frame's gates), of the frames whose median rose ``saturating_step_ratio`` times or more (by
        ``gain_step_min_rise``) with the 90th percentile at saturation, the ordinary ones' darkest tenth rose at most
        x3.40 (fresh11 clip 10304, frame 72, out of view; gated by ``saturating_step`` already), the first gain x6
        frames x3.15-4.64; ``gain_step`` (3.5) is between them and no ordinary frame of those sets is newly gated.
        The 90th percentile counted as risen only at saturation, not by a tenth of the field colour-clipped as for
        ``gain_step``: with that, two ordinary frames turning out of view from a near-black floor (fresh16 clip
        10803 frame 133, x4.89; 10807 frame 114, x3.85) would be gated.  Chosen on 10404 itself (seen).  True;
        False is the rule before round 16.
    resume_frames : int
        ``valid``'s resume after gated frames (:mod:`nav.hysteresis`): a track that was valid on any
        of the this many frames before a gated stretch, not only on the last, comes back at
        ``min_confidence - confidence_margin`` on any of the first ``resume_frames + 1`` frames
        after it.  The edges of a covered or over-exposed stretch read low confidences without
        failing a gate.  5 (1/6 s at 30 fps), chosen on the seen data (``benchmarks/bench_nav.py``
        fresh5 and tuning-occluded, ``bench_nav_torus.py`` 9001-9006 and 9101-9108): 0 / 3 / 5 / 10
        give fresh5's covered stretches valid again after 28/48/19, 28/48/0, 3/48/0, 3/0/0 frames and
        its valid frames a steering error of 11.1 / 11.5 / 11.8 / 15.4 deg (median), torus 9006's
        gain x6 stretch never / 1 / 1 / 1; tuning-occluded and the torus reporting seeds are the same
        for all four.  ``advance`` has no resume (``advance_settle_frames``).
    rejoin : bool
        ``valid`` comes back at ``min_confidence - confidence_margin`` (not + margin) once ``rejoin_frames``
        consecutive frames with a measurement read at least that confidence with their raw lumen point within
        ``rejoin_radius`` of the point of the last valid frame, if that frame is at most ``reset_gap_s`` old
        (the track the filter still holds).  A lumen the track lost to a low confidence, found again where it
        was, is the same lumen: fresh12 clip 10404 lost it on the first frame of its gain x6 stretch (the
        frames pass every gate, confidence 0.05-0.11) and found it again 0.04-0.06 from its last valid point
        on the first frame after, its raw point 0.6-7 deg off, but the confidence (0.12-0.27) stayed under
        the entry (0.3) for 17 frames.  On the seen sets (bench_nav tuning, tuning-occluded, fresh5-fresh12;
        bench_nav_torus 9401-9810, 7691 in-view frames with a measurement), replayed offline
        (docs/accuracy.md, round 12) the rule makes 18 of them valid, their raw point 4.4 deg off (median),
        17 of 18 under 10 deg; a re-entry on any stable point instead (3 frames within 0.1, wherever the
        track was) made 156 valid at 23.7 deg.  True; False is the hysteresis before round 12.
    rejoin_frames : int
        The consecutive frames of ``rejoin``.  1 / 2 / 3 (radius 0.1): 31 / 18 / 0 frames made valid, 77 /
        94 / - % of them under 10 deg; 3 leaves 10404 at 17 frames.  2.
    rejoin_radius : float
        The distance (normalized image units) of ``rejoin``: about the measurement's noise
        (``measurement_noise`` 0.07).  0.1 / 0.15 / 0.2 (2 frames): 18 / 19 / 28 frames made valid, 94 / 89 /
        93 % under 10 deg.  0.1.
    advance_settle_frames : int
        After a frame that failed a quality gate, ``advance`` needs this many consecutive frames
        that passed them, the current one included (a gate can miss a frame at a stretch's edge; a
        robot should not move on the first good-looking frame after a cover or a glare).
    dark_fraction : float
        Gate: more than this fraction of the field blank (no estimate) is a dark frame.
    blur_sharpness : float
        Gate: the blurriest direction's sharpness over the sharpest's below this is motion blur
        (real laryngoscopy frames 0.92-0.95 sharp, 0.55-0.75 with a 21-31 px blur at 512 px).
    blur_agreement : float
        ... and at least this share of the field's tiles with fine detail blurriest along the same
        direction as the whole frame (:mod:`nav.quality`): a motion smear is one direction over the
        frame, oriented texture is not.  0.8, between the rendered tuning family's frames that read
        below ``blur_sharpness`` without any blur (0.17-0.71) and motion-blurred frames: the
        tests' 15 and 31 px blurs of textured renderings 1.0, real laryngoscopy sequences 1-2
        blurred by 21-31 px at 512 px (horizontal, vertical, diagonal) 0.89-1.0.
    lit_penalty : float
        A near-black gate on the lumen score: a usable grid sample at or above ``lit_level`` times
        the field's median usable brightness (:func:`nav.features.lit_samples`) has its lumen score
        multiplied by ``1 - lit_penalty`` before the regions are found.  The airway is near black;
        the laryngoscope's blade, instruments and the folds' shadows are dark but lit, and the ranks
        of darkness alone rank them next to it (patient 2: the raw point on a tool in 75 of 311
        frames).  0.5 by default (the lead's choice in round 6, before the held-out fresh6 family
        and torus seeds 9201-9210 were run): on real laryngoscopy, the reference for "where is the
        airway", it lifts the hit rate in both splits and holds patient 1; on the rendered
        tuning-occluded family it costs, the renderer's occluders being as black as the lumen
        while real blades and tools are lit (``bench_nav.py --variant lit_penalty=0``; patient 2 by
        sequence, split A chose
        0.5 / 0.04 on sequences 5-6 and reported on 7-8: hit 0.72 -> 0.98, median angle 7.3 -> 6.6
        deg, trivial cue 0.68 / 12.9, peer 0.44 / 27.0; split B chose 1.0 / 0.02 on 7-8 and reported
        on 5-6: 0.71 -> 1.00, 10.0 -> 8.1, trivial 0.84 / 11.3, peer 0.62 / 25.7, but 1.0 / 0.02 takes
        patient 1 from 0.81 / 8.8 to 0.61 / 17.6, 0.5 / 0.04 to 0.82 / 8.5; rendered steering median /
        p90 / excess jitter with 0.5 / 0.04: tuning 7.0 / 11.4 / 0.55 -> 6.3 / 10.2 / 0.73,
        tuning-occluded 8.3 / 19.7 / 0.84 -> 7.7 / 27.8 / 1.50, frames on an occluder 56 -> 89).  A
        chroma rule (lit and ``(max - min) / max`` of the colour channels below 0.42, chosen on 5-6:
        0.91 / 8.0) reported 0.65 / 12.1 on 7-8 and cost 1.5 ms a 640x480 frame: not kept.
    lit_level : float
        The gate's level, a share of the field's median usable brightness (linear).  Patient 2,
        sequences 5-6 (label maps, linear brightness): glottal space median 0.006, the blade and
        tools 0.13, mucosa 0.25.
    dark_blend : float
        The lumen point is moved this share of the way toward the centroid of the field's darkest tenth,
        counting only its samples inside the chosen region's widest part (the component of the lowest
        level, :data:`nav.regions.LEVELS`, that holds the region, among the choice's candidates: the rim
        bands taken out); unchanged when none lies there, and for a region at the rim, whose point is on
        the rim.  The cores' score-weighted point jumps by degrees from frame to frame where the true
        lumen moves smoothly (round 7's per-frame trace, fresh7 and torus 9301-9310: 55-80 % of the
        steering's excess jitter follows jumps of the raw point, the filter catching up on them most of
        the rest; even a non-causal median of three frames left 1.3 deg/frame on 9301-9310); the darkest
        tenth, a tenth of the field, is nearly as steady as the trivial cue, and restricted to the region
        it is not the instrument or the shadow beside it.  0.6, chosen on the seen sets
        (``benchmarks/bench_nav.py`` tuning, tuning-occluded, fresh5-7, ``bench_nav_torus.py``
        9001-9310, all tuning data; 0.8 steadies a little more and moves the median further): steering
        median / p90 deg, excess jitter deg/frame, 0 -> 0.6: tuning 6.3 / 10.2, 0.73 -> 7.9 / 11.5, 0.46;
        fresh7 11.2 / 20.0, 1.24 -> 13.3 / 18.0, 1.04; torus 9301-9310 18.6 / 35.9, 1.82 -> 17.6 / 32.3, 1.36
        (all sets: docs/accuracy.md, round 7).  Held out, run once after the choice: fresh8 32.7 / 40.9,
        4.33 -> 31.6 / 38.9, 3.61; torus 9401-9410 20.8 / 37.4, 2.00 -> 18.9 / 35.3, 1.57 (both still behind
        the trivial cue).  Real frames, 0 -> 0.6: patient 2 hit / median angle 0.98 / 6.7 ->
        0.97 / 5.6 deg (sequence 7 0.96 / 5.8 -> 0.95 / 4.6, 8 1.00 / 8.1 -> 1.00 / 6.8); patient 1 0.82 /
        8.5 -> 0.81 / 7.3.  The whole field's darkest tenth instead, weighted by ``0.6 exp(-d^2 / 0.32)``
        of its distance d from the point, steadied the rendered sets as much but took patient 2's
        sequence 8 from 8.1 to 12.1 deg (its darkest tenth on the blade and tools).  0: the region's
        point alone (as before round 7).
    ray_distance_power : float
        The lumen score ranks the distance ``(d + depth_offset) / cos(alpha)^p``, p this power
        (:mod:`nav.features`): 1 is the ray distance of a correct z-depth, 0 the z-depth itself.  The SFS
        models neither a beam nor vignetting; a falloff ``cos(alpha)^k`` it does not model inflates its z
        by ``cos(alpha)^(-k/2)`` toward the periphery (its falloff cue is ``z ~ 1 / sqrt(E)``), and the
        ray distance of that z is ``cos(alpha)^(k/2 - 1)`` times the true one: ``p = 1 - k/2``.  The
        camera's k is not known (a fit of it per frame, from the field's brightness percentiles over
        the ray's angle, did not separate the rendered clips, k 4.5-8 by construction on the torus, from
        the real frames: both read 0-2), so p is chosen on the seen sets: 0.75, a falloff of cos^0.5
        left over.  Round 8's per-frame trace (main, raw point against the trivial cue): the point lies
        outward of the truth (median radius +0.19 on torus 9401-9410, +0.25 on fresh8; the trivial cue
        +0.08, +0.15), and the top tenth of z alone lies closer to the truth than that of ray distance
        on every torus clip.  Steering median / p90 deg, excess jitter deg/frame, 1 -> 0.75 (all seen,
        tuned on): torus 9001-9006 16.7 / 25.7, 1.50 -> 15.1 / 25.6, 1.31; 9401-9410 18.9 / 35.3, 1.57 ->
        17.9 / 34.7, 1.51; tuning-occluded 8.3 / 24.8, 1.19 -> 8.1 / 22.1, 0.96; fresh8 unchanged
        (docs/accuracy.md, round 8).  0 goes further on the renders (9401-9410 16.9 / 33.0) but takes
        real patient 1's sequence 4, whose glottis is a sliver at the edge of a frame without a field
        stop, from a hit rate of 0.59 to 0.34; 0.75 gives 0.61 there (patient 1 0.81 -> 0.82, patient 2
        0.97 -> 0.97).  1: the ray distance as before round 8.
    depth_point : float
        The lumen point is the centroid of the deepest ``depth_point`` share of the SFS's z-depth inside
        the chosen region's widest part (the part ``dark_blend`` uses), where the two gates below pass;
        the dark blend is then ``depth_blend``.  Not for a region at the rim.  The score's cores,
        blended toward the darkest tenth, are drawn outward by a beam and vignetting the SFS does not
        model; its z much less (round 8's trace: the top tenth of z lies nearer the truth on every torus
        clip).  0.2, on the seen sets (round 8b, docs/accuracy.md): steering median / p90 deg, excess
        jitter deg/frame, 0 (nav8r) -> 0.2: fresh8 31.6 / 38.8, 3.61 -> 20.2 / 34.5, 5.53; torus
        9001-9006 15.1 / 25.6, 1.31 -> 10.0 / 20.2, 1.31; 9101-9108 24.3 / 37.8 -> 14.2 / 29.2; 9201-9210
        16.2 / 34.3 -> 11.7 / 23.1; 9301-9310 16.0 / 31.1 -> 11.3 / 24.6; 9401-9410 17.9 / 34.7, 1.51 ->
        11.4 / 29.7, 1.35; but fresh6 12.2 / 19.0 -> 14.8 / 24.8, fresh7 13.3 / 18.0 -> 15.1 / 25.4,
        tuning 7.9 / 11.4 -> 8.2 / 12.5 (bench_nav's renderer, the light guide 1.5-5.8 mm off the lens:
        the z is skewed there and no per-frame cue found separates it).  Real frames: hit rates
        unchanged to the frame (patient 1 79 of 96, patient 2 302 of 311), the median angle 6.9 -> 8.2 and
        5.7 -> 6.9 deg (the frames whose z passes the gates lose the dark blend).  0: off (nav8r).
    depth_roughness : float
        The z-deepest point is used only where the z map is smooth: its fine-scale roughness over the
        field (:func:`nav.features.z_roughness`: the spread of z less its Gaussian blur of sigma 1.5 grid
        samples, over the spread of z) at most this.  A Lambertian wall's shading gives a smooth z; the
        real mucosa's vessels, texture and specular edges give the SFS steps whose maxima lie on the
        edges.  Measured per frame (the z point against nav8r's placement): every real frame where the z
        point loses the hit reads 0.43 or more (patient 1 from 0.555, patient 2 from 0.43); the rendered
        seen sets' 90th percentiles are 0.16-0.33 (fresh8 below 0.35 on every frame); 0.4 keeps both
        patients' hits to the frame (without the gate patient 1 0.82 -> 0.73, patient 2 0.97 -> 0.89) and
        passes 99-100 % of the torus and fresh8 frames, 32-38 % of the real ones.
    depth_agreement : float
        ... and only where at least this share of the deepest fifth lies inside the region the score chose
        (its mask, not the widest part): the two cues agree on where the far end is.  0.5, on the seen
        sets: 0 -> 0.5, tuning 9.2 / 12.8 -> 8.2 / 12.5, tuning-occluded 10.3 / 24.7 -> 9.1 / 18.6, fresh6
        16.9 / 24.7 -> 14.8 / 24.8, fresh7 17.7 / 26.6 -> 15.1 / 25.4, fresh8 20.6 / 32.2 -> 20.2 / 34.5,
        torus 9401-9410 11.4 / 27.7 -> 11.4 / 29.7 (precomputed-SFS replay of the benchmarks' scoring).
    depth_blend : float
        The dark blend (``dark_blend``) applied to the z-deepest point.  0.3, chosen by the lead at
        integration on the seen sets of round 8b (docs/accuracy.md; the real frames weighed first): it
        keeps the real frames' median angle near nav8r's (patient 1 6.9 -> 7.0, patient 2 5.7 -> 6.3,
        against 8.2 and 6.9 at 0), halves the cost on bench_nav's renderer (fresh6 12.2 / 19.0 -> 13.6 /
        20.9 against 14.8 / 24.8 at 0; fresh7 13.3 / 18.0 -> 14.8 / 22.3 against 15.1 / 25.4) and the
        excess jitter's rise on fresh8 (3.61 -> 4.61 against 5.53), and keeps most of the torus gain,
        each set's median and p90 still under the trivial cue's (9401-9410 17.9 / 34.7 -> 13.2 / 30.3,
        trivial 16.7 / 33.0; 11.4 / 29.7 at 0).  0: no blend, the outward pull the z point avoids.
    steer_no_overshoot : bool
        The steering command never passes the measurement: on a frame whose measurement the filter took,
        each axis of the command stays between the previous command and the measured lumen point (the
        filter's own state is kept, and its prediction still feeds the region choice).  The
        constant-velocity filter carries the velocity of a swing past its end, where the lumen did not go:
        round 9's per-frame trace (docs/accuracy.md, "Round 9: jitter") has the steering's excess jitter
        after swings at 2-31 % of the total on the seen sets.  Steering median / p90 deg, excess jitter
        deg/frame, False -> True (``switch_hold`` 0; all seen, tuned and reported on the same sets): tuning
        8.1 / 12.3, 0.35 -> 8.1 / 12.4, 0.25; tuning-occluded 8.8 / 17.9, 0.98 -> 8.8 / 18.7, 0.88 (the p90
        back to 17.9 with ``switch_hold``); fresh8 23.0 / 34.3, 4.61 -> 22.9 / 34.3, 4.50; fresh9 11.6 / 31.9,
        2.22 -> 11.6 / 31.9, 2.13; torus 9401-9410 13.2 / 30.3, 1.29 -> 13.2 / 30.2, 1.21; 9501-9510 12.5 /
        20.9, 0.93 -> 12.5 / 20.4, 0.87; the lag per clip unchanged on every clip.  False: the filter's
        position (before round 9).
    steer_smoothing : float
        A speed-adaptive output stage after ``steer_no_overshoot``: the command moves the share
        ``a = f + (1 - f) (1 - exp(-u^2 / 2))`` of the way to its target, u the step over
        ``steer_smoothing * measurement_noise`` and f ``steer_smoothing_floor``: a step within the
        measurement's noise is mostly noise and damped, a step far beyond it (a swing) followed at once.
        0: off (the default).  Measured twice and not kept.  Round 9: 0.5 with the floor 0.3 lowered the
        excess jitter (tuning 0.25 -> 0.19, fresh9 1.68 -> 1.61) but added a frame of lag on torus clip 9504 and
        took fresh8's median from 22.9 to 23.5 deg.  Round 12 (docs/accuracy.md, "Round 12: the steering's excess
        jitter"; all seen sets, ``--variant steer_smoothing=0.5``): excess jitter lower on every set (tuning 0.38 ->
        0.24, fresh12 2.70 -> 2.51, torus 9801-9810 0.62 -> 0.56; still above the trivial cue's everywhere), what it
        damps being the steady wobble (pairs under 1 deg/frame, 0.10-0.19 deg/frame on every set), not the raw point's
        leaps between regions that make most of the excess; but fresh6's median 12.7 -> 12.9 deg (over the trivial
        cue's 12.8), fresh10's 9.1 -> 9.3, a frame more lag on 4 of 50 torus clips, and the recordings' steering
        error up (pass 1.11 / 2.29 -> 1.28 / 2.68 deg, approach 6.53 / 7.34 -> 6.60 / 7.75, saliva 6.24 / 6.78 ->
        6.36 / 7.27): a regression of rows issue #13 keeps, for a jitter target it does not reach.
    steer_smoothing_floor : float
        The least share ``f`` of ``steer_smoothing``'s step (0..1).
    switch_hold : float
        The command holds (stays where it was) for a frame whose lumen point leapt by more than this
        (normalized image units) from the last frame's while this frame's runner-up region lies within it of
        the last frame's point: the region chosen before is still there, where it was, and the choice
        switched between two candidates (a swing moves the whole view, the old region with it).  A switch
        that persists is followed on the next frame; one that flips back (round 9's trace: 41 of fresh9's 107
        switches and 38-41 of the torus sets' 116-130 flip back within 3 frames) is never followed.  The
        filter takes the measurement as before (its state and prediction, and so the region choice, are
        unchanged).  0.1, about 1.5 ``measurement_noise`` (0.07-0.1 give the same figures on every seen set
        but tuning-occluded, 0.14 adds a frame of lag on a fresh8 clip); chosen and reported on the same
        seen sets (the tuning family and torus 9401-9410 do not tell the values apart).  With
        ``steer_no_overshoot``, steering median / p90 deg, excess jitter deg/frame, 0 -> 0.1: fresh9 11.6 /
        31.9, 2.13 -> 11.6 / 28.4, 1.68; tuning-occluded 8.8 / 18.7, 0.88 -> 8.8 / 17.9, 0.88; torus
        9401-9410 13.2 / 30.2, 1.21 -> 13.2 / 30.0, 1.18; fresh8 4.50 -> 4.54; tuning and torus 9501-9510
        unchanged; the lag per clip unchanged on every clip.  0: off.
    confidence_noise_floor : float
        A measurement whose confidence ``c`` is under ``confidence_noise_reference`` (``c_ref``) is weighed in the
        filter's update as if its noise were ``c_ref / max(c, confidence_noise_floor)`` times
        ``measurement_noise`` (:mod:`nav.filter`); the gate, the swing test and the roll-back still test it under
        ``measurement_noise``, so what they reject they still reject.  The steering's excess jitter is mostly
        leaps of the raw point between rival regions that persist for frames (docs/accuracy.md, round 13:
        69-96 % of the steering's excess in pairs over 5 deg on fresh9, fresh12 and tuning-occluded does not come
        back half way within 3 frames), many of them at confidences of 0.01-0.2; a doubted leap is now followed a
        share of the way, and a confident point (the real swing, the way back) at once.  0.03, chosen on the seen sets
        fresh9, fresh12, fresh14, tuning and tuning-occluded (an offline replay of the benchmark's scoring,
        steering excess jitter deg/frame, reference 0.2): 0 (off) 1.78 / 2.43 / 1.52 / 0.36 / 0.90, 0.01 1.65 / 2.35
        / 1.45 / 0.36 / 0.92, 0.03 1.68 / 2.26 / 1.45 / 0.36 / 0.92, 0.06 1.75 / 2.26 / 1.45 / 0.36 / 0.92.  0: off.
    confidence_noise_reference : float
        See ``confidence_noise_floor``: the confidence from which a measurement is weighed as ``measurement_noise``
        says.  0.5, chosen on the same sets (steering median deg, excess jitter deg/frame, lag frames per clip):
        0.2 (``min_confidence``) gives fresh9 10.9, 1.68, fresh12 10.7, 2.26, fresh14 13.3, 1.45, tuning 7.1,
        0.36, tuning-occluded 8.9, 0.92; 0.3 11.0, 1.59 / 10.7, 2.30 / 13.3, 1.42 / 7.1, 0.36 / 9.0, 0.92; 0.5
        10.8, 1.46 / 10.7, 2.02 / 13.4, 1.38 / 7.2, 0.35 / 9.0, 0.87, a frame more lag on 3 of fresh12's 6 clips;
        0.7 10.8, 1.43 / 10.5, 1.96 / 13.3, 1.27 / 7.3, 0.35 / 8.9, 0.81; 1.0 11.0, 1.41 / 10.4, 1.93 / 13.4, 1.23
        / 7.5, 0.36 / 9.0, 0.77, a frame more on tuning-occluded's and fresh14's clips: the higher, the less
        jitter and the later into a low-confidence swing (tuning's median 7.1 -> 7.5 at 1.0).  In the benchmarks
        beside 0 (docs/accuracy.md, round 13; 18 seen sets, 13 of them not tuned on): the excess jitter lower on 16
        (fresh12 2.43 -> 2.02, fresh14 1.52 -> 1.38, torus 10901-10910 0.88 -> 0.84), higher on fresh11 (1.17 ->
        1.28, clip 10305's lag 1 -> 10 frames); a frame more lag on 10 of 114 clips; still over the trivial cue's
        on every set.
    confirm_doubted : bool
        A doubted measurement (weighed down by ``confidence_noise_floor``) that the next, confident one confirms is
        taken again at full weight (:mod:`nav.filter`): when the confident measurement fails the gate against the
        state the doubted one moved only a share of the way, the filter re-runs the doubted one in full from the
        state before it (with the swing test) and tests the confident one there; within the gate, both are taken.
        A swing whose first frame is doubted (the region at the start of a swing scores low) otherwise left the state
        behind it and gated the confident frame after it: fresh11 clip 10305 (docs/accuracy.md, round 15), frame
        147 at confidence 0.06 moved the state 0.05 of the half image toward the lumen's new place (0.5 on main, without
        the noise floor), frame 148 at 0.66 was gated 48 deg off the lumen, and the clip's lag read 2 frames against
        main's 1.  True, chosen on the seen sets (an offline replay of bench_nav's scoring: tuning, tuning-occluded,
        fresh9, fresh12, fresh14, fresh15 unchanged to 0.1 deg / 0.01 deg/frame; fresh11 excess jitter 1.21 ->
        1.16, clip 10305 lag 2 -> 1).  False: round 14's behaviour.
    region_hold : bool
        The region chosen on the last frame with a measurement is kept over a higher-scoring rival whose centroid
        lies farther than ``region_hold_radius`` from it, unless the rival's score is more than
        ``1 / (1 - region_hold_margin)`` times the kept region's (a clear win) or it has won
        ``region_hold_frames`` frames in a row (a persistent one) (:func:`nav.regions.find_regions`'s ``held``).
        The steering's excess jitter is a few leaps of the raw point between rival dark regions at low
        confidence (docs/accuracy.md, round 12: fresh12 clip 10405 frames 137-149, 20-36 deg a frame); a
        stronger continuity prior (the filter's prediction) holds them too but sticks on a wrong region.  The
        margin reported is between the two, whichever is kept.  On the seen sets (docs/accuracy.md, round 12,
        nav13c), True beside False, steering excess jitter deg/frame: fresh12 2.70 -> 2.43, fresh10 1.08 -> 1.02,
        torus 9401-9410 1.14 -> 1.09, fresh7 1.21 -> 1.18, the rest within 0.02 (fresh9, fresh11 +0.01); raw
        point fresh9 3.41 -> 3.05; the gates' lines unchanged; a lag frame more on fresh10 10201 and torus 9410.
        False is integ12's choice.
    region_hold_margin : float
        See ``region_hold`` (0..1).  Measured with the hold on every frame (``region_hold_track`` False): 0.3
        (frames 3) sticks on fresh12 10405's wrong region (steering p90 32.0
        -> 39.1, lag 10 frames, as a continuity gain of 1-2 did); 0.1 gives up fresh12's gain (steering jitter
        2.70 -> 2.76); 0.15.
    region_hold_radius : float
        The distance (normalized image units) from the last frame's region centroid within which a region
        is the one held: about 3 ``measurement_noise``, under the leaps (0.5-1.0).  0.2, not tuned.
    region_hold_frames : int
        See ``region_hold``.  At margin 0.3, 2 keeps fresh12 10405's 10 frames of lag; at 0.15, 1 gives up most
        of fresh12's gain (steering jitter 2.65, 3: 2.43) and makes torus 9410 valid again after 53 frames, 2
        is as 3 there (never; both with the hold on every frame).  3 (a tenth of a second at 30 fps).
    region_hold_track : bool
        ``region_hold`` acts only while the track lasts: the last valid frame at most ``reset_gap_s`` old (the
        notion of ``rejoin``).  A region held once the track is lost keeps the choice on whatever the first frame
        after a cover found, and the confidence may never come back: torus 9410, valid again 52 frames after its
        covered stretch without the hold, never with the hold on every frame.  True (False: on every frame).
    silhouette_pull : float
        The lumen point moves this share of the way toward the silhouette point (:mod:`nav.features`): the
        centroid of the ``silhouette_share`` of the chosen region's widest part's boundary with the steepest
        step of the blurred log brightness, at least 3 grid samples inside the field's rim.  In a bend the
        farthest centreline point the camera sees lies just past the inner wall's occluding contour, where the
        dark far region meets the bright, near inner wall; the region's deepest and darkest parts lie beyond it
        on the far outer wall, which a beam and vignetting the SFS does not model darken further (round 9's
        trace, docs/accuracy.md: on torus 9401-9410, 9501-9510 and fresh8 the raw point errs more across the
        radius than along it, and every tube frame looked at shows the truth on the region's edge with the
        bright wall).  A straight view has no one-sided step: the steep share spreads around the region and
        its centroid stays near the region's.  Not for a region at the rim, nor where the z map is rough
        (``silhouette_roughness``).  0.3, chosen on torus 9401-9410, fresh6 and tuning (0.4 gains more on the
        torus but loses on tuning and fresh6), steering median / p90 deg, 0 -> 0.3 (precomputed-SFS replay
        of the benchmarks, all seen): torus 9401-9410 13.2 / 30.3 -> 11.6 / 30.8, fresh6 13.6 / 20.9 -> 12.8 /
        21.1, tuning 8.1 / 12.3 -> 8.0 / 11.5; on the others, 9501-9510 12.5 / 20.9 -> 10.4 / 19.6, fresh8
        23.0 / 34.3 -> 20.0 / 30.1, fresh9 11.6 / 31.9 -> 10.6 / 32.1, tuning-occluded 8.8 / 17.9 -> 9.0 /
        20.1.  Real frames (hit / median angle): patient 1 0.82 / 7.0 -> 0.82 / 6.8, patient 2 0.97 / 6.3 ->
        0.97 / 6.1.  0: off (round 8's point).
    silhouette_share : float
        The share of the boundary (its steepest steps) whose centroid is the silhouette point.  0.2; 0.1 does
        as well on the renders (fresh6 12.4 / 19.9, tuning-occluded 8.6 / 19.2) but patient 1's median angle
        reads 7.4 against 6.8.
    silhouette_roughness : float
        The pull applies only where the z map's fine-scale roughness (:func:`nav.features.z_roughness`) is at
        most this, as for the z-deepest point (``depth_roughness``): on real mucosa vessels and specular edges
        make steep brightness steps that are no occluding contour.  0.4; without the gate (100) patient 1's
        median angle reads 7.8 and patient 2's 6.7 (the rendered sets pass it on every frame measured).
    silhouette_outward : float
        A pull with a shift pointing toward the image centre (the cosine of its angle with the lumen point's
        own direction from the centre below this) applies only to a non-convex region (``silhouette_solidity``).
        A lumen seen end-on off the axis is a convex hole, its truth at its middle; the wall between it and
        the image centre is the nearer the beam's axis, so the hole's steepest boundary fifth is its
        centre-facing arc without any occluding contour, and the pull drags the right point toward the centre
        (the bundled pass clip, frames 19-39: the raw point within 0.01-0.05 of the truth, the pull's shifts
        all within 38 deg of straight at the centre, the region's solidity 0.958-0.981).  A bend's inner wall
        silhouette cuts into the dark region (torus 9401-9410: median solidity 0.73, 0.63 for the frames
        whose shift points at the centre, and those gain the most from the pull).  0: outward or sideways
        shifts always pull; -1: every shift pulls (round 9's nav9m pull).  Measured with
        ``silhouette_solidity`` 0.95, steering median / p90 deg, nav9m's pull (this -1) -> 0 -> 0.95 (all
        seen): recordings (``stream.regress.run_recording`` scored by ``stream.truth.score``) pass 3.33 /
        5.32 -> 1.11 / 2.29 (pull off: 1.11 / 2.29), approach 6.53 / 7.34 -> 6.53 / 7.34, saliva_blank 6.24 /
        6.78 -> 6.24 / 6.78; ``bench_nav.py --families tuning tuning-occluded --no-real --no-legacy`` tuning
        8.0 / 11.8 -> 7.1 / 11.6 (jitter 0.31 -> 0.38), tuning-occluded 8.9 / 20.0 -> 8.9 / 20.0;
        ``bench_nav_torus.py --no-tuning --report4`` 11.5 / 30.4 -> 11.5 / 30.4; ``bench_nav.py --real-only
        --patients 1`` hit / median angle 0.82 / 6.8 -> 0.82 / 6.8; ``--fresh6 --fresh8``, torus ``--report5``
        unchanged (12.7 / 21.1, 20.0 / 29.1, 10.3 / 19.5); ``--fresh9`` loses, 10.6 / 31.1 -> 11.1 / 31.7 (the
        pull off: 11.6 / 31.9).  Without the solidity escape (this 0,
        ``silhouette_solidity`` 0: outward pulls only) the torus loses most of the pull's gain (12.7 / 30.9,
        tuning 7.7 / 12.2); this -0.7 with no escape restores pass as well (torus 11.5 / 30.6) but sits on
        the edge of pass's cosines (-0.8: pass 1.12 / 2.43) and refuses the torus frames that gain most.
    silhouette_solidity : float
        A region whose area over its convex hull's is at most this is not convex: a pull toward the image
        centre applies to it (``silhouette_outward``).  0.95, chosen on the seen sets above (a sampled disc
        or ellipse reads about 0.98; the recordings' regions 0.92-0.98, pass's 0.958-0.981: a thin margin,
        0.9 leaves more); 0.9: torus 9401-9410 11.6 / 30.4, tuning 7.1 / 12.0, tuning-occluded 8.9 / 20.0,
        the recordings as with 0.95; 0.97 (offline replay of the torus and pass frames) pulls on some of
        pass's frames again.  1: every region (no gate).
    rim_opening : bool
        An opening cut by the frame's edge is judged as the opening, not as the sliver the edge leaves of it
        (:mod:`nav.regions`): a candidate with at least ``regions.BAND_RIM`` (0.2) of its outline on the frame's edge
        (the field's rim where it runs along the image border, ``regions.EDGE_RUN``: all of it without a field stop,
        none of a round stop inside the frame), convex (``rim_opening_solidity``), not mostly blank
        (``regions.OPENING_MAX_BLANK``) and near black against its own border (``rim_opening_contrast``), counts as
        compact (1, hence no rim penalty), as large as the disc on its chord along the edge if that is larger than what
        is in view, and is not taken out as a rim band. Not at a round field stop: the renders' blade shadows along the
        stop are as black against their border as an opening (tuning-occluded, seen: with the rule at every rim,
        steering p90 20.0 -> 54.0). Physics: the airway is far, so near black by the inverse-square falloff, and its
        edge is a step from the lit wall around it; a dark patch on a near wall (pigment, a fold's shade, gauze) is only
        somewhat darker than its surround; the part of the opening beyond the rim is unseen, so its visible shape says
        nothing of its compactness, but it is at least as wide as the stretch of the rim it crosses.  Made for patient 1
        sequence 4's glottis slivers along the bottom edge (docs/accuracy.md, round 11, kind A: taken out as rim bands,
        or losing on compactness and area to a compact dark patch at the top edge).  False: round 12's choice.
    rim_opening_contrast : float
        The least ratio of the border's median brightness to the candidate's own (linear brightness) for
        ``rim_opening``.  Patient 1 sequence 4 (the tuning half, docs/accuracy.md round 13): the glottis
        slivers read 4.7-5.1, the compact dark patches at the top edge that beat them 1.5-3.3.  3.0.
    rim_opening_ring : int
        The border's width for ``rim_opening_contrast``, in grid samples (at most 160 across: 4 is 2.5 % of
        the width), wide enough to reach the lit wall past the opening's blurred edge.
    rim_opening_solidity : float
        The least solidity (:func:`nav.regions.hull_solidity`, area over convex hull's) of a ``rim_opening``
        candidate: an opening is convex and so is the frame, hence what the frame shows of it; a black corner
        outside a round field stop, or a shadow following the rim's arc, is concave.  Patient 1 sequence 4 (the
        tuning half): the glottis slivers 0.64-0.92; the two candidates the rule wrongly took (0008, 0068, on
        neither airway nor tool) 0.57 and 0.51, the other non-airway ones 0.63-0.66 (on frames it did not change).
        0.6: sequence 4 0.80 -> 0.84 (no gate: those two frames lost).  Candidates mostly blank are refused
        before (``regions.OPENING_MAX_BLANK``).
    rim_shadow_blank : bool
        A top-level dark component on a round field stop's rim (at least ``regions.BAND_RIM`` of its outline, none
        of it on the frame's edge), more than ``regions.OPENING_MAX_BLANK`` of its samples blank (no light came back)
        and hugging the rim (``rim_shadow_hug``) is a blade's shadow, taken out of the candidates like a rim band
        even when it is too short and thick for ``regions.BAND_COMPACT`` / ``regions.BAND_HUG``.  Physics: an airway
        in view sends some light back from its walls, so it is dim, not blank; a near-black multiplicative shadow
        (a blade in front of the light) leaves nothing.  Made for fresh15's clip 10701 (docs/accuracy.md round 14,
        nav14s: shadow darkness 0.005, compactness 0.75, hug 0.53).  False: round 13's choice.
    rim_shadow_hug : float
        The hug (mean distance to the rim over ``sqrt(area / pi)``, see ``regions.BAND_HUG``) under which a blank
        rim component is a shadow (``rim_shadow_blank``): a band of length L over thickness t reads
        ``0.5 sqrt(pi t / L)`` (10701's shadow, L about 3 t: 0.53), a half disc cut by the rim 0.6.  0.6.
    rim_shadow_border : float
        For ``rim_shadow_blank``: the component's ring (the field samples within ``regions.SHADOW_RING`` outside it)
        must be black too, its median linear brightness under this times the field's median.  A lumen fades into
        its blackness (the walls leading into it dim but lit); a near-black shadow covers its deepest part and the
        ring round it.  Measured per frame on the seen sets (``/work/scratch/nav14s/diag.py``, docs/accuracy.md
        round 14, nav14s): 10701's shadow components 0.00-0.01, blank lumens at the rim (fresh14 10602, 10603,
        fresh15 10704) 0.02-0.21.  0.015: a thin margin.
    agreement_linearity : bool
        The agreement of the lumen's direction with the side view's (the confidence's third factor,
        :func:`nav.features._agreement`) counts the side view's claim only as far as its depth profiles are a
        ramp: the claim's strength is multiplied by the share of the profiles' variance their least-squares
        line explains (R^2, the two axes weighted by their slopes).  Physics: a tube seen obliquely, or a bend
        ahead, deepens steadily across the view, so its profile is a line; a dark patch the shape-from-shading
        reads as deep (a blade's shadow, an occluder, a lumen at the rim) makes a bump, and the line through
        it points wherever the bump lies.  fresh16 clip 10802 after its covered stretch: the lumen at the rim
        by an instrument, its raw point 1-15 deg off, the side view pulled toward the blade's shadow on the
        other side (cosine about -1, R^2 0.03-0.29 over x, 0.01-0.06 over y), agreement 0.04-0.32 and
        confidence 0.00-0.09 on 29 frames.  Over 6900 seen frames (bench_nav fresh12, fresh14-fresh16, tuning,
        tuning-occluded; torus 11001-11110), replayed offline with the confidence of the default navigator:
        the confidence's AUC for a raw point under 10 deg 0.636 -> 0.659 (under 20 deg 0.710 -> 0.729), no
        family lower.  In the benches (docs/accuracy.md, round 16): 10802 valid again 29 -> 2 frames after the
        cover; the AUC higher on every seen set (torus 11101-11110 0.713 -> 0.783); fresh12's over-exposed frames
        not valid 1.00 -> 0.83 (clip 10404's gain x6, which no gate catches, now valid on points 3-8 deg off); of
        the valid frames, those 20 deg off or more 0.061 -> 0.071 and 0.185 -> 0.191 on torus 10901-11010, equal
        or fewer elsewhere.  False: the claim at full strength (round 15).
    """

    deep_fraction: float = 0.05
    depth_offset: float = 1.0
    darkness_weight: float = 0.5
    min_support: float = 0.05
    saturation_level: float = 0.98
    bend_slope: float = 0.05
    process_noise: float = 100.0
    process_noise_max: float = 3000.0
    nis_window: int = 3
    coast_velocity_decay_s: float = 0.1
    gated_prediction: str = "hold"
    max_rollback: int = 1
    initial_velocity_std: float = 0.5
    measurement_noise: float = 0.07
    gate_chi2: float = 13.8
    max_gated: int = 5
    reset_gap_s: float = 1.0
    min_confidence: float = 0.2
    advance_radius: float = 0.5
    advance_confidence: float = 0.4
    confidence_margin: float = 0.1
    covered_contrast: float = 0.12
    overexposed_fraction: float = 0.5
    overexposed_floor: float = 0.15
    overexposed_min_saturated: float = 0.05
    overexposed_min_level: float = 0.6
    overexposed_release: float = 0.1
    advance_max_saturated: float = 0.2
    advance_max_brightening: float = 1.75
    brightening_window_s: float = 0.5
    exposure_jump: float = 0.4
    exposure_release: float = 0.1
    exposure_jump_gated_reference: bool = True
    exposure_max_hold_s: float = 3.0
    gain_step: float = 3.5
    gain_step_min_rise: float = 0.1
    gain_step_blank_hold_s: float = 0.5
    gain_step_release_upper: float = 0.6
    saturating_step: bool = True
    saturating_step_ratio: float = 2.5
    saturating_step_fraction: float = 0.35
    saturation_rise_step: bool = True
    saturation_rise: float = 0.28
    floor_step: bool = True
    resume_frames: int = 5
    rejoin: bool = True
    rejoin_frames: int = 2
    rejoin_radius: float = 0.1
    advance_settle_frames: int = 3
    dark_fraction: float = 0.9
    blur_sharpness: float = 0.7
    blur_agreement: float = 0.8
    lit_penalty: float = 0.5
    lit_level: float = 0.04
    dark_blend: float = 0.6
    ray_distance_power: float = 0.75
    depth_point: float = 0.2
    depth_roughness: float = 0.4
    depth_agreement: float = 0.5
    depth_blend: float = 0.3
    steer_no_overshoot: bool = True
    steer_smoothing: float = 0.0
    steer_smoothing_floor: float = 0.3
    switch_hold: float = 0.1
    confidence_noise_floor: float = 0.03
    confidence_noise_reference: float = 0.5
    confirm_doubted: bool = True
    region_hold: bool = True
    region_hold_margin: float = 0.15
    region_hold_radius: float = 0.2
    region_hold_frames: int = 3
    region_hold_track: bool = True
    silhouette_pull: float = 0.3
    silhouette_share: float = 0.2
    silhouette_roughness: float = 0.4
    silhouette_outward: float = 0.0
    silhouette_solidity: float = 0.95
    rim_opening: bool = True
    rim_opening_contrast: float = 3.0
    rim_opening_ring: int = 4
    rim_opening_solidity: float = 0.6
    rim_shadow_blank: bool = True
    rim_shadow_hug: float = 0.6
    rim_shadow_border: float = 0.015
    agreement_linearity: bool = True

    def __post_init__(self) -> None:
        # An infinite noise or threshold passes every range below and poisons the filter (NaN steering).
        for setting in dataclasses.fields(self):
            value = getattr(self, setting.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise NavConfigError(f"{setting.name} must be a finite number, got {value!r}")
        # Finite but absurd values overflow the filter's squares and products (1e308 ** 2 is inf):
        # each bound is far beyond any meaningful setting (positions are in half image sizes).
        for name, ceiling in _CEILINGS.items():
            value = getattr(self, name)
            if isinstance(value, int | float) and value > ceiling:
                raise NavConfigError(f"{name} must be <= {ceiling:g}, got {value!r}")
        checks = [
            (0.0 < self.deep_fraction < 1.0, "deep_fraction must be in (0, 1)", self.deep_fraction),
            (self.depth_offset >= 0.0, "depth_offset must be >= 0", self.depth_offset),
            (0.0 <= self.darkness_weight <= 1.0, "darkness_weight must be in [0, 1]", self.darkness_weight),
            (0.0 < self.min_support <= 1.0, "min_support must be in (0, 1]", self.min_support),
            (0.0 < self.saturation_level <= 1.0, "saturation_level must be in (0, 1]", self.saturation_level),
            (self.bend_slope >= 0.0, "bend_slope must be >= 0", self.bend_slope),
            (self.process_noise > 0.0, "process_noise must be > 0", self.process_noise),
            (self.process_noise_max >= self.process_noise, "process_noise_max must be >= process_noise",
             self.process_noise_max),
            (isinstance(self.nis_window, int) and self.nis_window >= 1, "nis_window must be an integer >= 1",
             self.nis_window),
            (self.gated_prediction in ("extrapolate", "coast", "hold"),
             "gated_prediction must be 'extrapolate', 'coast' or 'hold'", self.gated_prediction),
            (self.max_rollback in (0, 1), "max_rollback must be 0 or 1", self.max_rollback),
            (self.coast_velocity_decay_s > 0.0, "coast_velocity_decay_s must be > 0", self.coast_velocity_decay_s),
            (self.initial_velocity_std > 0.0, "initial_velocity_std must be > 0", self.initial_velocity_std),
            (self.measurement_noise > 0.0, "measurement_noise must be > 0", self.measurement_noise),
            (self.gate_chi2 > 0.0, "gate_chi2 must be > 0", self.gate_chi2),
            (isinstance(self.max_gated, int) and self.max_gated >= 1, "max_gated must be an integer >= 1",
             self.max_gated),
            (self.reset_gap_s > 0.0, "reset_gap_s must be > 0", self.reset_gap_s),
            (0.0 <= self.min_confidence <= 1.0, "min_confidence must be in [0, 1]", self.min_confidence),
            (self.advance_radius > 0.0, "advance_radius must be > 0", self.advance_radius),
            (0.0 <= self.advance_confidence <= 1.0, "advance_confidence must be in [0, 1]",
             self.advance_confidence),
            (0.0 <= self.confidence_margin < 0.5, "confidence_margin must be in [0, 0.5)", self.confidence_margin),
            (0.0 <= self.covered_contrast < 1.0, "covered_contrast must be in [0, 1)", self.covered_contrast),
            (0.0 < self.overexposed_fraction <= 1.0, "overexposed_fraction must be in (0, 1]",
             self.overexposed_fraction),
            (0.0 < self.overexposed_floor <= 1.0, "overexposed_floor must be in (0, 1]", self.overexposed_floor),
            (0.0 < self.overexposed_release <= self.overexposed_floor,
             "overexposed_release must be in (0, overexposed_floor]", self.overexposed_release),
            (0.0 <= self.advance_max_saturated <= 1.0, "advance_max_saturated must be in [0, 1]",
             self.advance_max_saturated),
            (self.overexposed_min_level >= 0.0, "overexposed_min_level must be >= 0", self.overexposed_min_level),
            (0.0 <= self.overexposed_min_saturated <= 1.0, "overexposed_min_saturated must be in [0, 1]",
             self.overexposed_min_saturated),
            (self.advance_max_brightening >= 1.0, "advance_max_brightening must be >= 1",
             self.advance_max_brightening),
            (self.brightening_window_s >= 0.0, "brightening_window_s must be >= 0 (0: no brightening rule)",
             self.brightening_window_s),
            (0.0 < self.exposure_jump <= 1.0, "exposure_jump must be in (0, 1]", self.exposure_jump),
            (0.0 <= self.exposure_release < self.exposure_jump, "exposure_release must be in [0, exposure_jump)",
             self.exposure_release),
            (self.exposure_max_hold_s > 0.0, "exposure_max_hold_s must be > 0", self.exposure_max_hold_s),
            (self.gain_step > 1.0, "gain_step must be > 1", self.gain_step),
            (0.0 <= self.gain_step_min_rise <= 1.0, "gain_step_min_rise must be in [0, 1]", self.gain_step_min_rise),
            (self.gain_step_blank_hold_s > 0.0, "gain_step_blank_hold_s must be > 0", self.gain_step_blank_hold_s),
            (0.0 <= self.gain_step_release_upper <= 1.0, "gain_step_release_upper must be in [0, 1] (0: off)",
             self.gain_step_release_upper),
            (isinstance(self.saturating_step, bool), "saturating_step must be True or False", self.saturating_step),
            (self.saturating_step_ratio > 1.0, "saturating_step_ratio must be > 1", self.saturating_step_ratio),
            (0.0 < self.saturating_step_fraction <= 1.0, "saturating_step_fraction must be in (0, 1]",
             self.saturating_step_fraction),
            (isinstance(self.saturation_rise_step, bool), "saturation_rise_step must be True or False",
             self.saturation_rise_step),
            (0.0 < self.saturation_rise <= 1.0, "saturation_rise must be in (0, 1]", self.saturation_rise),
            (isinstance(self.floor_step, bool), "floor_step must be True or False", self.floor_step),
            (isinstance(self.resume_frames, int) and self.resume_frames >= 0, "resume_frames must be an integer >= 0",
             self.resume_frames),
            (isinstance(self.rejoin, bool), "rejoin must be True or False", self.rejoin),
            (isinstance(self.rejoin_frames, int) and self.rejoin_frames >= 1, "rejoin_frames must be an integer >= 1",
             self.rejoin_frames),
            (self.rejoin_radius >= 0.0, "rejoin_radius must be >= 0", self.rejoin_radius),
            (isinstance(self.advance_settle_frames, int) and self.advance_settle_frames >= 0,
             "advance_settle_frames must be an integer >= 0", self.advance_settle_frames),
            (0.0 < self.dark_fraction <= 1.0, "dark_fraction must be in (0, 1]", self.dark_fraction),
            (self.blur_sharpness >= 0.0, "blur_sharpness must be >= 0", self.blur_sharpness),
            (0.0 <= self.blur_agreement <= 1.0, "blur_agreement must be in [0, 1]", self.blur_agreement),
            (0.0 <= self.lit_penalty <= 1.0, "lit_penalty must be in [0, 1]", self.lit_penalty),
            (self.lit_level >= 0.0, "lit_level must be >= 0", self.lit_level),
            (0.0 <= self.dark_blend <= 1.0, "dark_blend must be in [0, 1]", self.dark_blend),
            (0.0 <= self.ray_distance_power <= 1.0, "ray_distance_power must be in [0, 1]",
             self.ray_distance_power),
            (0.0 <= self.depth_point <= 1.0, "depth_point must be in [0, 1]", self.depth_point),
            (self.depth_roughness >= 0.0, "depth_roughness must be >= 0", self.depth_roughness),
            (0.0 <= self.depth_agreement <= 1.0, "depth_agreement must be in [0, 1]", self.depth_agreement),
            (0.0 <= self.depth_blend <= 1.0, "depth_blend must be in [0, 1]", self.depth_blend),
            (self.rim_opening_contrast >= 1.0, "rim_opening_contrast must be >= 1", self.rim_opening_contrast),
            (1 <= self.rim_opening_ring <= 64, "rim_opening_ring must be in [1, 64]", self.rim_opening_ring),
            (0.0 <= self.rim_opening_solidity <= 1.0, "rim_opening_solidity must be in [0, 1]",
             self.rim_opening_solidity),
            (self.rim_shadow_hug >= 0.0, "rim_shadow_hug must be >= 0", self.rim_shadow_hug),
            (self.rim_shadow_border >= 0.0, "rim_shadow_border must be >= 0", self.rim_shadow_border),
            (isinstance(self.exposure_jump_gated_reference, bool),
             "exposure_jump_gated_reference must be True or False", self.exposure_jump_gated_reference),
            (isinstance(self.steer_no_overshoot, bool), "steer_no_overshoot must be True or False",
             self.steer_no_overshoot),
            (self.steer_smoothing >= 0.0, "steer_smoothing must be >= 0 (0: off)", self.steer_smoothing),
            (0.0 <= self.steer_smoothing_floor <= 1.0, "steer_smoothing_floor must be in [0, 1]",
             self.steer_smoothing_floor),
            (self.switch_hold >= 0.0, "switch_hold must be >= 0 (0: off)", self.switch_hold),
            (0.0 <= self.confidence_noise_floor <= 1.0, "confidence_noise_floor must be in [0, 1]",
             self.confidence_noise_floor),
            (0.0 < self.confidence_noise_reference <= 1.0, "confidence_noise_reference must be in (0, 1]",
             self.confidence_noise_reference),
            (self.confidence_noise_floor <= self.confidence_noise_reference,
             "confidence_noise_floor must be <= confidence_noise_reference", self.confidence_noise_floor),
            (isinstance(self.region_hold, bool), "region_hold must be True or False", self.region_hold),
            (isinstance(self.confirm_doubted, bool), "confirm_doubted must be True or False", self.confirm_doubted),
            (0.0 <= self.region_hold_margin < 1.0, "region_hold_margin must be in [0, 1)", self.region_hold_margin),
            (self.region_hold_radius >= 0.0, "region_hold_radius must be >= 0", self.region_hold_radius),
            (isinstance(self.region_hold_frames, int) and self.region_hold_frames >= 1,
             "region_hold_frames must be an integer >= 1", self.region_hold_frames),
            (0.0 <= self.silhouette_pull <= 1.0, "silhouette_pull must be in [0, 1]", self.silhouette_pull),
            (0.0 < self.silhouette_share <= 1.0, "silhouette_share must be in (0, 1]", self.silhouette_share),
            (self.silhouette_roughness >= 0.0, "silhouette_roughness must be >= 0", self.silhouette_roughness),
            (-1.0 <= self.silhouette_outward <= 1.0, "silhouette_outward must be in [-1, 1]",
             self.silhouette_outward),
            (0.0 <= self.silhouette_solidity <= 1.0, "silhouette_solidity must be in [0, 1]",
             self.silhouette_solidity),
        ]
        for ok, message, value in checks:
            if not ok:
                raise NavConfigError(f"{message}, got {value!r}")
        for name, threshold, consequence in (("min_confidence", self.min_confidence, "no frame is ever valid"),
                                             ("advance_confidence", self.advance_confidence, "the tip never advances")):
            if threshold + self.confidence_margin > 1.0:
                raise NavConfigError(
                    f"{name} + confidence_margin must be <= 1, else {consequence}; got {name}={threshold!r}, "
                    f"confidence_margin={self.confidence_margin!r}: lower either"
                )
