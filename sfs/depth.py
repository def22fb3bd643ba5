"""Per-frame relative depth: preprocessing, a shading model, normalization, views.

:class:`DepthEstimator` holds only its configuration and caches (pixel-ray grids per
image size; the integrators cache their own frequency grids), so one instance serves a
whole stream.  It runs at the working size ``SFSConfig.working_size`` picks (by default
at most :data:`sfs.config.WORK_WIDTH` px wide) and returns everything at the input size.

Models are looked up in :data:`MODELS`, a dict from ``SFSConfig.model`` name to a
function ``(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> depth``
returning an unnormalized depth at the working size, larger = farther, any values where
``pre.valid_mask`` is False.  To add a model, write such a function and add one line to
:data:`MODELS` (and its name to ``sfs.config.MODELS``); the near-light model of
:mod:`sfs.nearlight` is registered that way.  A name in ``sfs.config.MODELS`` without a
registry entry makes :class:`DepthEstimator` raise :class:`~sfs.errors.SFSConfigError`.

Normalization to [0, 1]: the 1st and 99th percentiles of the valid raw depth map to 0
and 1, values beyond are clipped.  Min/max would let a handful of pixels (integration
spikes at the field's edge, a missed highlight's crater) squeeze every other depth into
a few contour levels of the top view.  Measured, the choice barely moves the accuracy:
Pearson r against ground truth changes by at most 0.006 between min/max and 1..99 % on
the 10 SimCol frames and 12 rendered elbow frames, for both models.  A frame whose
valid depths are all equal (a flat wall seen head on) has no relative depth: it
normalizes to 0 (nearest).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from sfs.albedo import model_near_light_smooth
from sfs.config import SFSConfig
from sfs.cues import depth_inverse_sqrt, ray_cosine
from sfs.errors import SFSConfigError
from sfs.nearlight import model_near_light
from sfs.nearlight_solver import depth_near_light_converged
from sfs.paper import depth_paper
from sfs.preprocess import Preprocessed, preprocess, to_gray
from sfs.views import SideView, TopView, resize_side_view, side_view, top_view

#: Percentiles of the valid raw depth mapped to 0 and 1.
NORMALIZE_PERCENTILES = (1.0, 99.0)
#: The percentiles are taken on every 2nd pixel of every 2nd row (a quarter of the cost,
#: the same value to well under a contour level).
_NORMALIZE_STRIDE = 2


@dataclass(frozen=True, slots=True)
class DepthResult:
    """Relative depth of one frame and what it was computed from.

    Attributes
    ----------
    depth : ndarray, shape (H, W), float32
        Relative distance from the camera at the input size, normalized to [0, 1]
        (0 nearest, 1 farthest: the paper's "deep" end); NaN where there is no estimate.
    brightness : ndarray, shape (H, W), float32
        The preprocessed linear brightness the model used (highlights replaced).
    field_mask, valid_mask, highlight_mask : ndarray, shape (H, W), bool
        See :class:`sfs.preprocess.Preprocessed`; ``valid_mask`` is exactly
        ``~isnan(depth)``.
    side_view : SideView
        The contour map's left view (per row) and the view along y (per column).
    top_view : TopView
        The contour map's levels.
    model : str
        The ``SFSConfig.model`` that produced it.
    """

    depth: np.ndarray
    brightness: np.ndarray
    field_mask: np.ndarray
    valid_mask: np.ndarray
    highlight_mask: np.ndarray
    side_view: SideView
    top_view: TopView
    model: str


@dataclass(frozen=True, slots=True)
class ModelContext:
    """What a model gets besides the preprocessed frame, all at the working size.

    Attributes
    ----------
    fx, fy, cx, cy : float
        Pinhole intrinsics in working-size pixels.
    ray_cosine : ndarray, shape (h, w), float32
        Cosine of each pixel ray's angle to the optical axis (cached per size).

    There is no previous-frame prior: seeding the near-light iteration from the last
    frame was measured to lower its accuracy on a moving tip (see :mod:`sfs.nearlight`),
    so every model starts from the current image alone.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    ray_cosine: np.ndarray


ModelFunction = Callable[[Preprocessed, SFSConfig, ModelContext], np.ndarray]


def _model_paper(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    return depth_paper(pre.brightness, pre.valid_mask, max_slant_deg=config.max_slant_deg,
                       integrator=config.integrator)


def _model_inverse_sqrt(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    return depth_inverse_sqrt(pre.brightness, context.ray_cosine)


def _model_near_light_exact(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    # The converged solve of the near-light irradiance equation: ~200-500 ms a frame, so
    # for single images (`oralstream depth`) and offline study, not for video.
    return depth_near_light_converged(pre.brightness, pre.valid_mask, fx=context.fx, fy=context.fy,
                                      cx=context.cx, cy=context.cy,
                                      min_brightness=max(config.preprocess.dark_threshold, 1e-3))


#: The model registry (see the module docstring).
MODELS: dict[str, ModelFunction] = {
    "paper": _model_paper,
    "inverse-sqrt": _model_inverse_sqrt,
    "near-light": model_near_light,
    "near-light-smooth": model_near_light_smooth,
    "near-light-exact": _model_near_light_exact,
}


def normalize_depth(raw: np.ndarray, valid_mask: np.ndarray) -> np.ndarray:
    """Map a raw depth to [0, 1] by its robust range (see the module docstring).

    Parameters
    ----------
    raw : ndarray, shape (H, W), float
        Unnormalized depth, larger = farther.
    valid_mask : ndarray, shape (H, W), bool
        Pixels with an estimate; non-finite raw values count as without.

    Returns
    -------
    depth : ndarray, shape (H, W), float32
        In [0, 1], NaN outside ``valid_mask``.
    """
    valid = valid_mask & np.isfinite(raw)
    depth = np.full(raw.shape, np.nan, np.float32)
    sample = raw[::_NORMALIZE_STRIDE, ::_NORMALIZE_STRIDE][valid[::_NORMALIZE_STRIDE, ::_NORMALIZE_STRIDE]]
    if sample.size == 0:
        sample = raw[valid]
    if sample.size == 0:
        return depth
    near, far = np.percentile(sample, NORMALIZE_PERCENTILES)
    span = far - near
    if not span > 0.0:
        depth[valid] = 0.0
        return depth
    depth = raw.astype(np.float32)  # a copy: the caller's raw depth is left alone
    depth -= np.float32(near)
    depth *= np.float32(1.0 / span)
    np.clip(depth, 0.0, 1.0, out=depth)
    depth[~valid] = np.nan
    return depth


class DepthEstimator:
    """Estimate relative depth frame by frame with one configuration.

    Parameters
    ----------
    config : SFSConfig
        Model, integrator, preprocessing, camera and working size.

    Raises
    ------
    SFSConfigError
        When ``config`` is not an :class:`SFSConfig` or names a model this build lacks.
    """

    def __init__(self, config: SFSConfig) -> None:
        if not isinstance(config, SFSConfig):
            raise SFSConfigError(f"config must be an SFSConfig, got {type(config).__name__}")
        if config.model not in MODELS:
            raise SFSConfigError(f"model {config.model!r} is not available in this build; "
                                 f"use one of {', '.join(sorted(MODELS))}")
        self.config = config
        self._model = MODELS[config.model]
        self._ray_cosines: dict[tuple[tuple[int, int], tuple[float, float, float, float]], np.ndarray] = {}

    def _pinhole(self, input_shape: tuple[int, int], work_shape: tuple[int, int]) -> tuple[float, float, float, float]:
        (in_h, in_w), (work_h, work_w) = input_shape, work_shape
        fx, _, cx, _ = self.config.camera.pinhole(work_h, work_w, scale=work_w / in_w)
        _, fy, _, cy = self.config.camera.pinhole(work_h, work_w, scale=work_h / in_h)
        return fx, fy, cx, cy

    def _ray_cosine(self, shape: tuple[int, int], pinhole: tuple[float, float, float, float]) -> np.ndarray:
        key = (shape, pinhole)
        if key not in self._ray_cosines:
            fx, fy, cx, cy = pinhole
            self._ray_cosines[key] = ray_cosine(shape, fx=fx, fy=fy, cx=cx, cy=cy)
        return self._ray_cosines[key]

    def __call__(self, image: np.ndarray) -> DepthResult:
        """Estimate the depth of one frame.

        Parameters
        ----------
        image : ndarray
            (H, W) uint8/uint16 gray, (H, W, 3) BGR or (H, W, 4) BGRA (see
            :func:`sfs.preprocess.to_gray`).

        Returns
        -------
        DepthResult
            At the input size.

        Raises
        ------
        ImageFormatError
            For an unusable image.
        """
        config = self.config
        # Only the input's size is needed to pick the working size; to_gray / preprocess check
        # the image itself (converting it here too would repeat the float image's checks).
        shape = image.shape[:2] if isinstance(image, np.ndarray) and image.ndim in (2, 3) else None
        work_size = None if shape is None else config.working_size(*shape)
        if work_size is None or work_size == (shape[1], shape[0]):
            pre = preprocess(image, config.preprocess, config.camera)
            input_shape = pre.gray.shape
        else:
            gray = to_gray(image)
            input_shape = gray.shape
            pre = preprocess(cv2.resize(gray, work_size, interpolation=cv2.INTER_AREA), config.preprocess,
                             config.camera)
        work_shape = pre.gray.shape
        pinhole = self._pinhole(input_shape, work_shape)
        context = ModelContext(*pinhole, ray_cosine=self._ray_cosine(work_shape, pinhole))
        depth = normalize_depth(self._model(pre, config, context), pre.valid_mask)
        brightness, field, highlights = pre.brightness, pre.field_mask, pre.highlight_mask
        side = side_view(depth)
        if work_shape != input_shape:
            size = (input_shape[1], input_shape[0])
            side = resize_side_view(side, height=input_shape[0], width=input_shape[1])
            # Linear resize spreads NaN by one working pixel at the edge of the estimate;
            # valid_mask follows the resized depth so the two always agree.
            depth = cv2.resize(depth, size, interpolation=cv2.INTER_LINEAR)
            brightness = cv2.resize(brightness, size, interpolation=cv2.INTER_LINEAR)
            # Both masks in one nearest-neighbour resize: bit 0 the field, bit 1 the highlights.
            masks = cv2.resize(field.view(np.uint8) | (highlights.view(np.uint8) << 1), size,
                               interpolation=cv2.INTER_NEAREST)
            field, highlights = (masks & 1).view(bool), (masks >> 1).view(bool)
        valid = ~np.isnan(depth)
        return DepthResult(depth=depth, brightness=brightness, field_mask=field, valid_mask=valid,
                           highlight_mask=highlights, side_view=side,
                           top_view=top_view(depth, n_levels=config.n_levels), model=config.model)


def estimate_depth(image: np.ndarray, config: SFSConfig | None = None) -> DepthResult:
    """Estimate the depth of one image (a one-off :class:`DepthEstimator` call).

    Parameters
    ----------
    image : ndarray
        See :meth:`DepthEstimator.__call__`.
    config : SFSConfig or None
        Defaults to ``SFSConfig()``.

    Returns
    -------
    DepthResult
    """
    return DepthEstimator(SFSConfig() if config is None else config)(image)
