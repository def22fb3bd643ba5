"""Depth maps and timestamps in, a steering command out.

:class:`Navigator` reads the lumen features of each depth map (:mod:`nav.features`),
smooths the lumen position with the gated, coasting Kalman filter (:mod:`nav.filter`)
and turns both into a :class:`~nav.command.NavCommand`.  Its state is the filter and the
hysteresis of its two confidence thresholds (:mod:`nav.hysteresis`); time comes from the
frame timestamps passed in, never from a clock.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from nav.command import NavCommand
from nav.config import NavConfig
from nav.errors import NavConfigError, NavInputError
from nav.features import lumen_features
from nav.filter import SteeringFilter
from nav.hysteresis import Hysteresis
from nav.quality import frame_quality
from sfs.camera import CameraConfig, ray_cosine
from sfs.views import SideView


class DepthLike(Protocol):
    """What the navigator reads of an :class:`sfs.depth.DepthResult`."""

    depth: np.ndarray
    brightness: np.ndarray
    field_mask: np.ndarray
    valid_mask: np.ndarray
    side_view: SideView


class Navigator:
    """Turn each frame's depth into a smoothed steering command.

    Parameters
    ----------
    config : NavConfig
    camera : CameraConfig
        The camera the depth was computed for (``SFSConfig.camera``; the same default): its
        pinhole turns z-depth into ray distance for the lumen score (:mod:`nav.features`).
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
        self._valid = Hysteresis(config.min_confidence, config.confidence_margin)
        self._confident = Hysteresis(config.advance_confidence, config.confidence_margin, hard_floor=True)
        # Consecutive frames that passed the quality gates; a fresh navigator has nothing to distrust.
        self._ok_run = config.advance_settle_frames
        # Ray cosines per image size: a stream keeps one size, so this is computed once.
        self._ray_cosines: dict[tuple[int, int], np.ndarray] = {}

    def _ray_cosine(self, shape: tuple[int, int]) -> np.ndarray:
        if shape not in self._ray_cosines:
            fx, fy, cx, cy = self.camera.pinhole(*shape)
            self._ray_cosines[shape] = ray_cosine(shape, fx=fx, fy=fy, cx=cx, cy=cy)
        return self._ray_cosines[shape]

    def update(self, depth: DepthLike, *, frame: int, timestamp_ns: int) -> NavCommand:
        """Read one frame's depth and return its command.

        Parameters
        ----------
        depth : DepthResult or alike
            ``depth`` (H, W) normalized to [0, 1] with NaN where no estimate,
            ``valid_mask``, ``field_mask`` (bool, (H, W)), ``brightness`` (linear, (H, W))
            and ``side_view``.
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
        quality = frame_quality(depth.brightness, depth.field_mask, depth.valid_mask, config=cfg)
        prior = self._filter.predicted_position(timestamp_ns)
        features = lumen_features(depth.depth, depth.valid_mask, config=cfg, field_mask=depth.field_mask,
                                  brightness=depth.brightness, side=depth.side_view,
                                  ray_cosine=self._ray_cosine(depth.depth.shape), prior=prior)
        # A gated frame offers no measurement at all: its lumen point would be noise.
        available = quality.ok and features.valid
        valid = self._valid.update(features.confidence, available=available)
        confident = self._confident.update(features.confidence, available=valid)
        step = self._filter.step(features.lumen if valid else None, timestamp_ns=timestamp_ns)
        steer_x, steer_y = (float(v) for v in step.position)
        ahead = math.hypot(steer_x, steer_y) <= cfg.advance_radius
        self._ok_run = self._ok_run + 1 if quality.ok else 0
        settled = self._ok_run >= cfg.advance_settle_frames
        advance = valid and not step.coasting and ahead and confident and settled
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
