"""Depth maps and timestamps in, a steering command out.

:class:`Navigator` reads the lumen features of each depth map (:mod:`nav.features`),
smooths the lumen position with the gated, coasting Kalman filter (:mod:`nav.filter`)
and turns both into a :class:`~nav.command.NavCommand`.  Its state is the filter and the
hysteresis of its two confidence thresholds (:mod:`nav.hysteresis`); time comes from the
frame timestamps passed in, never from a clock.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Protocol

import numpy as np

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavConfigError, NavInputError
from nav.features import LumenFeatures, lumen_features
from nav.filter import SteeringFilter
from nav.hysteresis import Hysteresis
from nav.quality import FrameQuality, frame_quality
from sfs.camera import CameraConfig, ray_cosine
from sfs.views import SideView

#: Brightness (over ``saturation_level``) added to both sides of the gain step's ratios: about the
#: sensor's noise floor, under which a ratio of levels means nothing.
_LEVEL_FLOOR = 0.01
#: The share of the field above ``FrameQuality.upper`` (its 90th percentile).
_UPPER_SHARE = 0.1
#: The share of the field without an estimate from which a frame's median is no measured level (it is
#: darker than the SFS's dark threshold): a gain step measured from it holds ``gain_step_blank_hold_s``.
_BLANK_REFERENCE = 0.5


def _ratio(a: float, b: float) -> float:
    return (a + _LEVEL_FLOOR) / (b + _LEVEL_FLOOR)


@dataclasses.dataclass(frozen=True, slots=True)
class _GainStep:
    """A gain step in force (``NavConfig.gain_step``): the (median, p90) brightness of the frame before
    it, the highest of each since, when it began, and whether the last frame looked released."""

    before: tuple[float, float]
    highest: tuple[float, float]
    since_ns: int
    releasing: bool = False
    #: The highest colour-clipped share of the field since the step began (NaN: no colour information).
    clipped: float = math.nan
    #: Seen only by the frame's saturated share (``NavConfig.saturating_step``): over when that share is down.
    saturating: bool = False
    #: Measured from a mostly blank frame (``NavConfig.gain_step_blank_hold_s``): held only that long.
    blank_reference: bool = False

    def follow(self, levels: tuple[float, float], clipped: float, timestamp_ns: int,
               cfg: NavConfig, *, saturated: float = math.nan) -> _GainStep | None:
        """The step after a frame of these levels, clipped and saturated shares, or None once it is over."""
        if timestamp_ns - self.since_ns > round(cfg.exposure_max_hold_s * 1e9):
            return None  # up so long that it is the scene's own exposure
        if self.blank_reference and timestamp_ns - self.since_ns > round(cfg.gain_step_blank_hold_s * 1e9):
            return None  # a step from a black frame is a guess: the frame's own gates decide from here
        highest = (max(self.highest[0], levels[0]), max(self.highest[1], levels[1]))
        highest_clipped = max((v for v in (clipped, self.clipped) if math.isfinite(v)), default=math.nan)
        # The distribution is back near the one before the step, or has fallen by a step from its
        # highest (the gain went back while the view changed): the median and the p90 both.
        back = all(_ratio(v, b) <= math.sqrt(cfg.gain_step) for v, b in zip(levels, self.before, strict=True))
        fallen = all(_ratio(h, v) >= cfg.gain_step for v, h in zip(levels, highest, strict=True))
        # A step whose p90 was held by clipping (a tenth of the field colour-clipped: how it was seen to rise)
        # cannot show the p90 falling by a step; it is over when the clipping is gone and the median fell by
        # half a step (the torus renderer's gain x6, seeds 9209-9210: the clipped share 0.69-0.77 -> 0.00, the
        # median / 3.0-3.7, the p90 / 1.5-2.1, while the view moved, held 'overexposed' to the clip's end).
        unclipped = (math.isfinite(clipped) and clipped < _UPPER_SHARE <= highest_clipped
                     and _ratio(highest[0], levels[0]) >= math.sqrt(cfg.gain_step))
        # A step seen by its saturated share is judged by the frame's own state, not by the levels before it:
        # the gain going back un-saturates the field, and a view that moved on meanwhile has other levels.
        desaturated = self.saturating and not saturated >= cfg.saturating_step_fraction
        # Whatever the levels before it, a frame that shows nothing a gain over-exposes ends the step
        # (NavConfig.gain_step_release_upper): under a tenth of the field colour-clipped and its brightest tenth
        # well under saturation.  From a black reference the view swinging off the lumen onto a wall reads as a
        # step, and the levels never come back near black (fresh14 clip 10603: held 16 frames, 8 with the lumen
        # in view, clipped 0.00-0.03, p90 0.29-0.42).
        sound = levels[1] < cfg.gain_step_release_upper and clipped < _UPPER_SHARE  # False when NaN: no colour
        released = back or fallen or unclipped or desaturated or sound
        if released and self.releasing:
            return None
        # One frame is not enough: a swing onto a dark region (a black blade shadow) reads like the gain
        # going back for a frame (fresh5, clip 9702: frame 94 of its gain x6 stretch).
        return _GainStep(before=self.before, highest=highest, since_ns=self.since_ns, releasing=released,
                         clipped=highest_clipped, saturating=self.saturating, blank_reference=self.blank_reference)


class DepthLike(Protocol):
    """What the navigator reads of an :class:`sfs.depth.DepthResult`: its working-size arrays.

    The lumen point and the gates' statistics are in normalized image coordinates and field
    shares, which do not depend on the image size, so the navigator reads the arrays the
    estimator computed rather than their input-size resizes (built lazily on first access,
    several times the pixels at a 640x480 input).
    """

    work_depth: np.ndarray
    work_brightness: np.ndarray
    work_field_mask: np.ndarray
    work_valid_mask: np.ndarray
    work_side_view: SideView
    work_intrinsics: tuple[float, float, float, float] | None
    input_shape: tuple[int, int]
    #: Pixels with a colour channel clipped, or None (read with a default: optional).
    work_clipped_mask: np.ndarray | None
    #: The brightness as recorded when ``work_brightness`` had a calibrated falloff divided out, else None
    #: (read with a default: optional; the gates read it).
    work_recorded_brightness: np.ndarray | None


class Navigator:
    """Turn each frame's depth into a smoothed steering command.

    Parameters
    ----------
    config : NavConfig
    camera : CameraConfig
        The camera the depth was computed for (``SFSConfig.camera``; the same default): its
        pinhole turns z-depth into ray distance for the lumen score (:mod:`nav.features`) when
        the result carries no ``work_intrinsics`` (one built by keyword).
    """

    def __init__(self, config: NavConfig, *, camera: CameraConfig | None = None) -> None:
        if not isinstance(config, NavConfig):
            raise NavConfigError(f"config must be a NavConfig, got {type(config).__name__}")
        camera = CameraConfig() if camera is None else camera
        if not isinstance(camera, CameraConfig):
            raise NavConfigError(f"camera must be an sfs.config.CameraConfig, got {type(camera).__name__}")
        self.config = config
        self.camera = camera
        self._filter = SteeringFilter(config)
        # A gate interrupts the track without lowering its confidence: it resumes (nav.hysteresis).
        self._valid = Hysteresis(config.min_confidence, config.confidence_margin, resume=True,
                                 resume_frames=config.resume_frames)
        self._confident = Hysteresis(config.advance_confidence, config.confidence_margin, hard_floor=True)
        # Consecutive frames that passed the quality gates; a fresh navigator has nothing to distrust.
        self._ok_run = config.advance_settle_frames
        # The last frame was over-exposed (its gate's hysteresis).
        self._overexposed = False
        # (timestamp_ns, field median brightness) of the frames of the last brightening_window_s.
        self._levels: collections.deque[tuple[int, float]] = collections.deque()
        # The clipped share of the field of the last frame that had one.
        self._last_clipped = math.nan
        # An exposure jump in force: (the clipped share before it, the highest since, when it began).
        self._jump: tuple[float, float, int] | None = None
        # The quality of the last frame if it passed every gate and no gain step held: the gain step's reference
        # (its median and p90, its saturated share, whether it was mostly blank).
        self._reference: FrameQuality | None = None
        # A gain step in force (NavConfig.gain_step).
        self._step: _GainStep | None = None
        # The last command's steering point (NavConfig.steer_no_overshoot, steer_smoothing); None without one.
        self._steer: np.ndarray | None = None
        # The last frame's measurement, when the filter took one (NavConfig.switch_hold).
        self._last_measurement: np.ndarray | None = None
        # The raw lumen point and timestamp of the last valid frame, and the consecutive frames since that
        # found it again (NavConfig.rejoin).
        self._valid_point: tuple[float, float, int] | None = None
        self._rejoin_run = 0
        # The centroid of the last frame's chosen region, and the consecutive frames it was kept over a
        # higher-scoring rival (NavConfig.region_hold).
        self._held: tuple[float, float] | None = None
        self._held_run = 0
        # Ray cosines per working size and pinhole: a stream keeps one, so this is computed once.
        self._ray_cosines: dict[tuple, np.ndarray] = {}

    def _ray_cosine(self, depth: DepthLike) -> np.ndarray:
        shape = tuple(depth.work_depth.shape)
        # A result built by keyword has no pinhole: its working size is its input size, and the
        # navigator's camera gives the pinhole of that input resized to the working size.
        pinhole = (depth.work_intrinsics if depth.work_intrinsics is not None
                   else self.camera.working_pinhole(tuple(depth.input_shape), shape))
        key = (shape, tuple(pinhole))
        if key not in self._ray_cosines:
            fx, fy, cx, cy = pinhole
            self._ray_cosines[key] = ray_cosine(shape, fx=fx, fy=fy, cx=cx, cy=cy)
        return self._ray_cosines[key]

    def _brightening(self, level: float, timestamp_ns: int, *, record: bool) -> bool:
        """True when ``level`` is over ``advance_max_brightening`` times the lowest of the last
        ``brightening_window_s`` (NavConfig); with ``record``, keeps ``level`` for the frames to come.

        Only frames that passed the gates are kept: a dark, covered or over-exposed frame is no
        reference for what a sound exposure looks like (after a dark frame every lit one would
        look like a brightening, and over-exposed ones would lift the reference).
        """
        window_ns = round(self.config.brightening_window_s * 1e9)
        levels = self._levels
        while levels and timestamp_ns - levels[0][0] > window_ns:
            levels.popleft()
        lowest = min((value for _, value in levels), default=math.nan)
        brightening = math.isfinite(level) and math.isfinite(lowest) and \
            level > self.config.advance_max_brightening * lowest
        if record and math.isfinite(level) and window_ns > 0:
            levels.append((timestamp_ns, level))
        return brightening

    def _exposure_jump(self, clipped: float, timestamp_ns: int, *, reference: bool) -> bool:
        """True while an exposure jump holds (``NavConfig.exposure_jump``); with ``reference`` (the frame passed
        the quality gates), keeps ``clipped`` for the next frame, else leaves the next frame without a reference."""
        cfg = self.config
        if not math.isfinite(clipped):
            return self._jump is not None  # no colour information: the state stands
        # A covered lens or a dark frame clips nothing: every lit frame after one would read as a jump
        # (fresh10, clip 10203: a lens-covered stretch, clipped 0.00, then its ordinary frames, 0.62, held
        # 'overexposed' for exposure_max_hold_s).  As for the gain step, a frame that failed a gate is no reference.
        previous, self._last_clipped = self._last_clipped, clipped if reference else math.nan
        if self._jump is not None:
            before, highest, since = self._jump
            highest = max(highest, clipped)
            released = (clipped <= before + cfg.exposure_release or clipped <= highest - cfg.exposure_jump
                        or timestamp_ns - since > round(cfg.exposure_max_hold_s * 1e9))
            self._jump = None if released else (before, highest, since)
        if self._jump is None and math.isfinite(previous) and clipped - previous >= cfg.exposure_jump:
            self._jump = (previous, clipped, timestamp_ns)
        return self._jump is not None

    def _gain_step(self, quality: FrameQuality, timestamp_ns: int) -> bool:
        """True while a gain step holds (``NavConfig.gain_step``); keeps this frame as the next one's reference.

        ``quality`` carries the other gates' verdict: a step is looked for only on a frame they passed,
        against the previous frame if it passed them too.
        """
        cfg = self.config
        last, self._reference = self._reference, None
        reference = None if last is None else (last.level, last.upper)
        # Its median darker than the SFS's dark threshold: no measured level (NavConfig.gain_step_blank_hold_s).
        blank_reference = last is not None and last.blank >= _BLANK_REFERENCE
        reference_saturated = math.nan if last is None else last.saturated
        levels = (quality.level, quality.upper)
        if not all(math.isfinite(v) for v in levels):
            return self._step is not None
        if self._step is not None:
            self._step = self._step.follow(levels, quality.clipped, timestamp_ns, cfg, saturated=quality.saturated)
        if self._step is None and reference is not None and quality.ok:
            # A gain lifts the whole distribution by its factor up to the clip; a view that turns onto a
            # wall lifts only the part of it that changed.  A p90 at saturation, or with a tenth of the
            # field colour-clipped (the brightest tenth's grey held by its clipped red), rose as far as it could.
            clipped = quality.clipped >= _UPPER_SHARE  # False when NaN (no colour information)
            median_rise = _ratio(levels[0], reference[0])
            risen = median_rise >= cfg.gain_step and (
                levels[1] >= 1.0 or clipped or _ratio(levels[1], reference[1]) >= cfg.gain_step)
            # A scene that already clips: the gain saturates much of its field while its median is held by
            # the clip (NavConfig.saturating_step).
            saturating = (not risen and cfg.saturating_step and quality.saturated >= cfg.saturating_step_fraction
                          and median_rise >= cfg.saturating_step_ratio)
            # A dark scene that the gain lifts into the clip: a share of its field saturates at once that the frame
            # before did not, while the median, held where the red clipped, rises less than a step and the field
            # saturates less than ``saturating_step_fraction`` (NavConfig.saturation_rise_step).  Released as a
            # ``gain_step``'s: its saturated share may stay under ``saturating_step_fraction`` throughout.
            risen = risen or (cfg.saturation_rise_step and median_rise >= cfg.saturating_step_ratio
                              and quality.saturated - reference_saturated >= cfg.saturation_rise)  # NaN: False
            # A gain multiplies every pixel: where the median is held by the clip, the darkest tenth, far from it,
            # still rises by the gain, and the brightest tenth reaches the clip (NavConfig.floor_step).  Released as
            # a ``gain_step``'s.
            risen = risen or (cfg.floor_step and levels[1] >= 1.0 and median_rise >= cfg.saturating_step_ratio
                              and _ratio(quality.floor, last.floor) >= cfg.gain_step)  # NaN: False
            if (risen or saturating) and levels[0] - reference[0] >= cfg.gain_step_min_rise:
                self._step = _GainStep(before=reference, highest=levels, since_ns=timestamp_ns,
                                       clipped=quality.clipped, saturating=saturating,
                                       blank_reference=blank_reference)
        if self._step is None and quality.ok:
            self._reference = quality
        return self._step is not None

    def _track_recent(self, timestamp_ns: int) -> bool:
        """Whether the last valid frame is at most ``reset_gap_s`` old: the track ``rejoin`` finds again and
        ``region_hold_track`` holds its region for."""
        last = self._valid_point
        return last is not None and timestamp_ns - last[2] <= round(self.config.reset_gap_s * 1e9)

    def _rejoins(self, features: LumenFeatures, available: bool, timestamp_ns: int) -> bool:
        """Whether this frame finds a lost track again (``NavConfig.rejoin``): ``rejoin_frames`` consecutive frames
        with a measurement at ``min_confidence - confidence_margin`` or more, their raw point within
        ``rejoin_radius`` of the last valid frame's, that frame at most ``reset_gap_s`` old."""
        cfg = self.config
        last = self._valid_point
        found = (cfg.rejoin and available and last is not None and self._track_recent(timestamp_ns)
                 and features.confidence >= cfg.min_confidence - cfg.confidence_margin
                 and math.hypot(features.lumen_x - last[0], features.lumen_y - last[1]) <= cfg.rejoin_radius)
        self._rejoin_run = self._rejoin_run + 1 if found else 0
        return self._rejoin_run >= cfg.rejoin_frames

    def _output(self, step, measurement: np.ndarray | None, runner_up: tuple[float, float]) -> tuple[float, float]:
        """The steering point after the filter: its position, kept from passing the measurement
        (``NavConfig.steer_no_overshoot``), held on a switch between candidate regions (``switch_hold``) and
        damped within the measurement's noise (``steer_smoothing``).

        The filter's state is not changed: its prediction still feeds the region choice.
        """
        cfg = self.config
        position = step.position
        previous = self._steer
        took = measurement is not None and not step.coasting
        last, self._last_measurement = self._last_measurement, measurement if took else None
        if previous is None or step.reset or not np.all(np.isfinite(position)):
            self._steer = position.copy() if np.all(np.isfinite(position)) else None
            return float(position[0]), float(position[1])
        target = position
        if cfg.steer_no_overshoot and took:
            # The constant-velocity state carries a swing's velocity past its end: no further than the lumen seen.
            target = np.clip(position, np.minimum(previous, measurement), np.maximum(previous, measurement))
        if cfg.switch_hold > 0.0 and took and last is not None and \
                math.hypot(*(measurement - last)) > cfg.switch_hold and \
                math.hypot(runner_up[0] - last[0], runner_up[1] - last[1]) <= cfg.switch_hold:
            # The point leapt while the region chosen before is still where it was (now the runner-up): a
            # switch between candidates, followed only once it persists.
            target = previous
        if cfg.steer_smoothing > 0.0:
            u = math.hypot(*(target - previous)) / (cfg.steer_smoothing * cfg.measurement_noise)
            share = cfg.steer_smoothing_floor + (1.0 - cfg.steer_smoothing_floor) * -math.expm1(-0.5 * u * u)
            target = previous + share * (target - previous)
        self._steer = target
        return float(target[0]), float(target[1])

    def update(self, depth: DepthLike, *, frame: int, timestamp_ns: int) -> NavCommand:
        """Read one frame's depth and return its command.

        Parameters
        ----------
        depth : DepthResult or alike
            Read at the working size (:class:`DepthLike`): ``work_depth`` (h, w) normalized to
            [0, 1] with NaN where no estimate, ``work_valid_mask``, ``work_field_mask`` (bool,
            (h, w)), ``work_brightness`` (linear, (h, w)), ``work_side_view`` and the pinhole
            ``work_intrinsics``.
        frame : int
            Index of the frame (copied into the command).
        timestamp_ns : int
            The frame's media timestamp; must increase from call to call.

        Returns
        -------
        NavCommand
        """
        if not isinstance(frame, int | np.integer):
            raise NavInputError(f"frame must be an integer index, got {frame!r}")
        cfg = self.config
        clipped_mask = getattr(depth, "work_clipped_mask", None)
        # The gates judge the sensor's signal: the brightness as recorded, before a calibrated falloff was
        # divided out (sfs CameraConfig.flat_field); the lumen features below read the divided one.
        recorded = getattr(depth, "work_recorded_brightness", None)
        gate_brightness = depth.work_brightness if recorded is None else recorded
        quality = frame_quality(gate_brightness, depth.work_field_mask, depth.work_valid_mask, config=cfg,
                                clipped_mask=clipped_mask)
        passed = quality.ok  # the gates' own verdict, before the over-exposure hysteresis
        # Over-exposure holds until the darkest tenth is dark again (NavConfig.overexposed_release).
        if quality.ok and self._overexposed and quality.floor > cfg.overexposed_release:
            quality = dataclasses.replace(quality, reason="overexposed")
        self._overexposed = quality.reason == "overexposed"
        # A step in the clipped share is an exposure step the grey cannot show (NavConfig.exposure_jump);
        # it has its own release, so it does not arm the floor's hysteresis above (a scene whose lumen
        # is lit, like SimCol3D's, would never be let out of it).
        reference = passed or not cfg.exposure_jump_gated_reference
        if self._exposure_jump(quality.clipped, timestamp_ns, reference=reference) and quality.ok:
            quality = dataclasses.replace(quality, reason="overexposed")
            passed = False
        # A gain step the saturation and clipping rules miss: a dim scene lifted into the grey, its
        # lumen hidden by a black occluder (NavConfig.gain_step).
        if self._gain_step(quality, timestamp_ns) and quality.ok:
            quality = dataclasses.replace(quality, reason="overexposed")
            passed = False
        prior = self._filter.predicted_position(timestamp_ns)
        # A rival that outscored the held region region_hold_frames frames in a row takes over.
        held = self._held if self._held_run < cfg.region_hold_frames else None
        if cfg.region_hold_track and not self._track_recent(timestamp_ns):
            held = None
        features = lumen_features(depth.work_depth, depth.work_valid_mask, config=cfg,
                                  field_mask=depth.work_field_mask, brightness=depth.work_brightness,
                                  side=depth.work_side_view, ray_cosine=self._ray_cosine(depth), prior=prior,
                                  held=held)
        # A gated frame offers no measurement at all: its lumen point would be noise.
        available = quality.ok and features.valid
        self._held = (features.centroid_x, features.centroid_y) if available else None
        self._held_run = self._held_run + 1 if available and features.held_over else 0
        valid = self._valid.update(features.confidence, available=available,
                                   rejoin=self._rejoins(features, available, timestamp_ns))
        if valid:
            self._valid_point = (features.lumen_x, features.lumen_y, timestamp_ns)
        confident = self._confident.update(features.confidence, available=valid)
        # The filter takes every measurement the gates let through, whatever its confidence (which
        # decides ``valid`` and ``advance``): while a rival region (a blade's shadow) kept the
        # confidence under the hysteresis, the steering coasted on a stale point for up to
        # reset_gap_s (tuning-occluded, clip 102: 61 deg off for 28 frames, the raw point 10-17).
        measurement = features.lumen if available else None
        noise_scale = 1.0
        if cfg.confidence_noise_floor > 0.0 and features.confidence < cfg.confidence_noise_reference:
            # A point the navigator doubts moves the state less (NavConfig.confidence_noise_floor).
            noise_scale = cfg.confidence_noise_reference / max(features.confidence, cfg.confidence_noise_floor)
        step = self._filter.step(measurement, timestamp_ns=timestamp_ns, noise_scale=noise_scale)
        steer_x, steer_y = self._output(step, measurement, (features.runner_up_x, features.runner_up_y))
        ahead = math.hypot(steer_x, steer_y) <= cfg.advance_radius
        self._ok_run = self._ok_run + 1 if quality.ok else 0
        settled = self._ok_run >= cfg.advance_settle_frames
        # Walls one cannot see (saturated, no shading) are no place to move forward (NavConfig).
        readable = quality.saturated <= cfg.advance_max_saturated
        steady = not self._brightening(quality.level, timestamp_ns, record=passed)
        advance = valid and not step.coasting and ahead and confident and settled and readable and steady
        if not quality.ok:
            reason = quality.reason
        elif not features.valid:
            reason = "no_region"
        elif step.gated:
            reason = "gated"
        elif not valid:
            reason = "low_confidence"
        else:
            reason = "ok"
        return NavCommand(
            frame=int(frame), timestamp_ns=int(timestamp_ns), lumen_x=features.lumen_x, lumen_y=features.lumen_y,
            slope=features.slope, steer_x=steer_x, steer_y=steer_y, advance=advance,
            confidence=features.confidence, valid=valid, innovation_nis=step.nis, gated=step.gated,
            coasting=step.coasting, bend=features.bend, support=features.support, reason=reason,
            margin=features.margin, runner_up_x=features.runner_up_x, runner_up_y=features.runner_up_y,
            outline=features.outline, at_rim=features.at_rim,
        )
