"""Depth results for navigation tests: analytic deep regions, and rendered oral-elbow truth."""

from __future__ import annotations

import numpy as np

from nav.config import NavConfig
from nav.navigator import Navigator
from nav.quality import frame_quality
from sfs.config import CameraConfig
from sfs.depth import DepthResult, normalize_depth
from sfs.views import side_view, top_view

#: A narrow-field camera: every ray is within 2.5 deg of the axis, so ray distance and z-depth
#: differ by under 0.1 % and an analytic z-depth blob's centre is where the navigator ranks deepest.
NARROW_CAMERA = CameraConfig(hfov_deg=5.0)
#: A 30 fps stream's frame period, the media time between the frames :func:`navigate` hands on.
FRAME_NS = 33_333_333


def depth_result(depth: np.ndarray, valid_mask: np.ndarray, *, field_mask: np.ndarray | None = None,
                 brightness: np.ndarray | None = None) -> DepthResult:
    """Wrap a normalized depth map as the SFS stage would deliver it."""
    field = np.ones(depth.shape, dtype=bool) if field_mask is None else field_mask
    depth = np.where(valid_mask, depth, np.nan).astype(np.float32)
    # By default the light falls off with the square of the distance, as inside a tube lit from the
    # tip, the distance growing 10x over the depth range (a near wall at 5 mm, the lumen at 50 mm):
    # the deepest part reads near black (a uniform brightness is a covered lens, a lit deepest part
    # an over-exposed frame: both gated).
    falloff = np.where(valid_mask, 0.85 / (1.0 + 9.0 * np.nan_to_num(depth)) ** 2, 0.0).astype(np.float32)
    light = falloff if brightness is None else brightness.astype(np.float32)
    return DepthResult(depth=depth, brightness=light, field_mask=field, valid_mask=valid_mask.copy(),
                       highlight_mask=np.zeros(depth.shape, dtype=bool), side_view=side_view(depth),
                       top_view=top_view(depth, n_levels=10), model="truth")


def blob_depth(x0: float, y0: float, *, shape: tuple[int, int] = (120, 160), sigma: float = 0.25) -> np.ndarray:
    """Normalized depth of a round deep region centred at normalized (x0, y0)."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    r2 = (x - (w - 1) / 2 - x0 * w / 2) ** 2 + (y - (h - 1) / 2 - y0 * h / 2) ** 2
    depth = np.exp(-r2 / (2 * (sigma * h / 2) ** 2))
    return ((depth - depth.min()) / (depth.max() - depth.min())).astype(np.float32)


def blob_result(x0: float, y0: float, **kwargs) -> DepthResult:
    depth = blob_depth(x0, y0, **kwargs)
    return depth_result(depth, np.ones(depth.shape, dtype=bool))


def truth_result(rendering) -> DepthResult:
    """The renderer's true z-depth, normalized like the SFS output; escaped rays are blank."""
    valid = np.isfinite(rendering.depth) & rendering.field_mask
    depth = normalize_depth(rendering.depth, valid)
    return depth_result(depth, valid, field_mask=rendering.field_mask,
                        brightness=np.clip(rendering.radiance, 0.0, 1.0))


def blank_result(shape: tuple[int, int] = (120, 160)) -> DepthResult:
    """A frame where nothing came back (lens covered)."""
    return depth_result(np.full(shape, np.nan, np.float32), np.zeros(shape, dtype=bool))


def result_quality(result: DepthResult, config: NavConfig | None = None):
    """The navigator's frame-quality gates on ``result``'s working-size images (the default NavConfig's)."""
    return frame_quality(result.work_brightness, result.work_field_mask, result.work_valid_mask,
                         config=NavConfig() if config is None else config, clipped_mask=result.work_clipped_mask)


def navigate(results: list[DepthResult], config: NavConfig | None = None, *, hfov_deg: float,
             frame_ns: int = FRAME_NS) -> list:
    """A fresh navigator's commands over ``results`` (a camera of ``hfov_deg``), one frame every ``frame_ns``."""
    navigator = Navigator(NavConfig() if config is None else config, camera=CameraConfig(hfov_deg=hfov_deg))
    return [navigator.update(r, frame=k, timestamp_ns=k * frame_ns) for k, r in enumerate(results)]


def assert_gain_stretch_is_overexposure(sound: DepthResult, bright: DepthResult, old: NavConfig, *,
                                        hfov_deg: float) -> None:
    """10 frames of ``sound``, 8 of ``bright`` (a gain), 12 of ``sound`` again through the default navigator.

    The gain frames are over-exposure, never valid, never advancing; it is released on the second frame back
    (one frame alone does not release), after which the commands read as the frames before the gain did.
    Under ``old`` (the rule under test switched off) the gain frames pass the gates: the rule is what decides.
    """
    commands = navigate([sound] * 10 + [bright] * 8 + [sound] * 12, hfov_deg=hfov_deg)
    assert all(c.reason == "overexposed" and not c.valid and not c.advance for c in commands[10:18])
    assert commands[18].reason == "overexposed"
    assert [c.reason for c in commands[19:29]] == [c.reason for c in commands[:10]]
    before = navigate([sound] * 10 + [bright] * 8, old, hfov_deg=hfov_deg)
    assert all(c.reason != "overexposed" for c in before[10:18])
