"""Per-frame relative depth: preprocessing, a shading model, normalization, views.

:class:`DepthEstimator` holds its configuration and one piece of state, the last circular
field stop it fitted (pixel-ray grids are cached per size and pinhole by
:func:`sfs.camera.ray_cosine`; the integrators cache their own frequency grids), so one
instance serves a whole stream.  The field stop is a property of the optics: each frame is
checked against the kept circle (:meth:`sfs.preprocess.FieldStop.holds`, a few percent of a
fit's cost) and re-fitted only when it disagrees, so a change of scope, of zoom or of image
size is picked up on the first frame that shows it.  While the check holds, the kept mask is
used even where a fresh fit of that frame would land a pixel off or fail (a lumen over part
of the rim): ``tests/sfs/test_depth.py`` bounds the difference to fitting every frame.  It runs at the working size
``SFSConfig.working_size`` picks (by default at most :data:`sfs.config.WORK_WIDTH` px wide)
with that size's own pinhole, and its :class:`DepthResult` carries the results at the
working size; the input-size arrays existing consumers read (``depth``, ``brightness``,
the masks and views) are resized from them on first access.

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

from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from sfs.albedo import model_near_light_smooth
from sfs.camera import ray_cosine
from sfs.config import SFSConfig
from sfs.cues import depth_inverse_sqrt
from sfs.errors import SFSConfigError
from sfs.flatfield import divide_falloff
from sfs.model import ModelContext, ModelFunction
from sfs.nearlight import model_near_light
from sfs.preprocess import (
    CLIP_LEVEL,
    FieldStop,
    Preprocessed,
    clipped_mask,
    fit_field_stop,
    gray_levels,
    preprocess,
    resize_gray_levels,
)
from sfs.stats import percentiles
from sfs.views import SideView, TopView, resize_side_view, side_view, top_view

__all__ = ["MODELS", "DepthEstimator", "DepthResult", "ModelContext", "ModelFunction", "estimate_depth",
           "normalize_depth"]

#: Percentiles of the valid raw depth mapped to 0 and 1.
NORMALIZE_PERCENTILES = (1.0, 99.0)
#: The percentiles are taken on every 2nd pixel of every 2nd row (a quarter of the cost,
#: the same value to well under a contour level).
_NORMALIZE_STRIDE = 2


Pinhole = tuple[float, float, float, float]


class DepthResult:
    """Relative depth of one frame and what it was computed from.

    The estimator's results are held at the working size (``work_*``, with their own pinhole
    ``work_intrinsics``); the input-size attributes every consumer read before the working
    size was carried (``depth``, ``brightness``, ``field_mask``, ``valid_mask``,
    ``highlight_mask``, ``side_view``, ``top_view``) are computed from them on first access
    and kept: depth and brightness by linear resize (NaN spreads by one working pixel at the
    edge of the estimate, and ``valid_mask`` follows the resized depth), the masks by nearest
    pixel, the side view by :func:`sfs.views.resize_side_view`, the top view from the resized
    depth.  When the working size is the input size they are the ``work_*`` arrays themselves.

    Built by keyword at one size, ``DepthResult(depth=..., brightness=..., field_mask=...,
    valid_mask=..., highlight_mask=..., side_view=..., top_view=..., model=...)`` (tests,
    ground-truth depth), the working size is that size; :meth:`at_working_size` is what the
    estimator builds.  Read-only: attributes cannot be reassigned.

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
    work_depth, work_brightness : ndarray, shape (h, w), float32
        The same at the working size, as the model computed them.
    work_field_mask, work_valid_mask, work_highlight_mask : ndarray, shape (h, w), bool
        The same at the working size; ``work_valid_mask`` is ``~isnan(work_depth)``.
    work_side_view, work_top_view : SideView, TopView
        The views of ``work_depth``.
    input_shape, work_shape : (H, W), (h, w)
        The two sizes.
    intrinsics, work_intrinsics : tuple (fx, fy, cx, cy) or None
        Pinholes of the input and of the working image (each axis scaled by its own
        factor, :meth:`sfs.camera.CameraConfig.working_pinhole`); None when unknown (a
        result built by keyword).
    work_clipped_mask : ndarray, shape (h, w), bool, or None
        Pixels with a colour channel clipped (:func:`sfs.preprocess.clipped_mask`), sampled to
        the working size; None when unknown (a result built by keyword without ``clipped_mask``).
    work_recorded_brightness : ndarray, shape (h, w), float32, or None
        With ``CameraConfig.flat_field``: the preprocessed linear brightness as recorded, before the
        falloff was divided out of ``work_brightness`` (what the navigator's exposure and covered-lens
        gates read: statements about the sensor's signal).  None without a flat field, when
        ``work_brightness`` is the recorded brightness.
    """

    __slots__ = ("_cache", "input_shape", "intrinsics", "model", "n_levels", "work_brightness", "work_clipped_mask",
                 "work_depth", "work_field_mask", "work_highlight_mask", "work_intrinsics", "work_recorded_brightness",
                 "work_side_view")

    def __init__(self, *, depth: np.ndarray, brightness: np.ndarray, field_mask: np.ndarray,
                 valid_mask: np.ndarray, highlight_mask: np.ndarray, side_view: SideView, top_view: TopView,
                 model: str, clipped_mask: np.ndarray | None = None) -> None:
        self._set(work_depth=depth, work_brightness=brightness, work_field_mask=field_mask,
                  work_highlight_mask=highlight_mask, work_side_view=side_view, model=model,
                  work_clipped_mask=clipped_mask, work_recorded_brightness=None,
                  n_levels=top_view.n_levels, input_shape=tuple(depth.shape[:2]), intrinsics=None,
                  work_intrinsics=None, _cache={"work_valid_mask": valid_mask, "work_top_view": top_view})

    @classmethod
    def at_working_size(cls, *, work_depth: np.ndarray, work_brightness: np.ndarray, work_field_mask: np.ndarray,
                        work_highlight_mask: np.ndarray, work_side_view: SideView, n_levels: int, model: str,
                        input_shape: tuple[int, int], intrinsics: Pinhole | None = None,
                        work_intrinsics: Pinhole | None = None,
                        work_clipped_mask: np.ndarray | None = None,
                        work_recorded_brightness: np.ndarray | None = None) -> DepthResult:
        """The estimator's result: everything at the working size, the input size resized on demand."""
        result = cls.__new__(cls)
        result._set(work_depth=work_depth, work_brightness=work_brightness, work_field_mask=work_field_mask,
                    work_highlight_mask=work_highlight_mask, work_side_view=work_side_view, model=model,
                    work_clipped_mask=work_clipped_mask, work_recorded_brightness=work_recorded_brightness,
                    n_levels=n_levels, input_shape=tuple(input_shape), intrinsics=intrinsics,
                    work_intrinsics=work_intrinsics, _cache={})
        return result

    def _set(self, **values: Any) -> None:
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"DepthResult is read-only; cannot set {name!r}")

    def __repr__(self) -> str:
        return f"DepthResult(model={self.model!r}, input_shape={self.input_shape}, work_shape={self.work_shape})"

    @property
    def work_shape(self) -> tuple[int, int]:
        return tuple(self.work_depth.shape[:2])

    @property
    def resized(self) -> bool:
        """True when the working size differs from the input size."""
        return self.work_shape != self.input_shape

    def _cached(self, name: str, compute: Any) -> Any:
        # Two threads (navigation, a sink) may both compute a missing entry; they store equal values.
        cache = self._cache
        if name not in cache:
            cache[name] = compute()
        return cache[name]

    def _input_size(self) -> tuple[int, int]:
        return self.input_shape[1], self.input_shape[0]

    @property
    def work_valid_mask(self) -> np.ndarray:
        return self._cached("work_valid_mask", lambda: ~np.isnan(self.work_depth))

    @property
    def work_top_view(self) -> TopView:
        return self._cached("work_top_view", lambda: top_view(self.work_depth, n_levels=self.n_levels))

    @property
    def depth(self) -> np.ndarray:
        if not self.resized:
            return self.work_depth
        return self._cached("depth", lambda: cv2.resize(self.work_depth, self._input_size(),
                                                        interpolation=cv2.INTER_LINEAR))

    @property
    def brightness(self) -> np.ndarray:
        if not self.resized:
            return self.work_brightness
        return self._cached("brightness", lambda: cv2.resize(self.work_brightness, self._input_size(),
                                                             interpolation=cv2.INTER_LINEAR))

    def _masks(self) -> tuple[np.ndarray, np.ndarray]:
        def compute() -> tuple[np.ndarray, np.ndarray]:
            # Both masks in one nearest-neighbour resize: bit 0 the field, bit 1 the highlights.
            packed = self.work_field_mask.view(np.uint8) | (self.work_highlight_mask.view(np.uint8) << 1)
            masks = cv2.resize(packed, self._input_size(), interpolation=cv2.INTER_NEAREST)
            return (masks & 1).view(bool), (masks >> 1).view(bool)

        return self._cached("masks", compute)

    @property
    def field_mask(self) -> np.ndarray:
        return self._masks()[0] if self.resized else self.work_field_mask

    @property
    def highlight_mask(self) -> np.ndarray:
        return self._masks()[1] if self.resized else self.work_highlight_mask

    @property
    def valid_mask(self) -> np.ndarray:
        if not self.resized:
            return self.work_valid_mask
        return self._cached("valid_mask", lambda: ~np.isnan(self.depth))

    @property
    def side_view(self) -> SideView:
        if not self.resized:
            return self.work_side_view
        height, width = self.input_shape
        return self._cached("side_view", lambda: resize_side_view(self.work_side_view, height=height, width=width))

    @property
    def top_view(self) -> TopView:
        if not self.resized:
            return self.work_top_view
        return self._cached("top_view", lambda: top_view(self.depth, n_levels=self.n_levels))


def _model_paper(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    # Imported on use: the paper model's integrators import scipy.fft, which the default
    # model does not need at start-up.
    from sfs.paper import depth_paper

    return depth_paper(pre.brightness, pre.valid_mask, max_slant_deg=config.max_slant_deg,
                       integrator=config.integrator)


def _model_inverse_sqrt(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    return depth_inverse_sqrt(pre.brightness, context.ray_cosine)


def _model_near_light_exact(pre: Preprocessed, config: SFSConfig, context: ModelContext) -> np.ndarray:
    # The converged solve of the near-light irradiance equation: for single images
    # (`oralstream depth`) and offline study, not for video (cost: README, Accuracy).  Imported
    # on use: it needs scipy.sparse, which no other model does.
    from sfs.nearlight_solver import depth_near_light_converged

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
    sample = raw[::_NORMALIZE_STRIDE, ::_NORMALIZE_STRIDE][valid[::_NORMALIZE_STRIDE, ::_NORMALIZE_STRIDE]]
    if sample.size == 0:
        sample = raw[valid]
    if sample.size == 0:
        return np.full(raw.shape, np.nan, np.float32)
    near, far = percentiles(sample, NORMALIZE_PERCENTILES)
    span = far - near
    if not span > 0.0:
        depth = np.full(raw.shape, np.nan, np.float32)
        depth[valid] = 0.0
        return depth
    depth = raw.astype(np.float32)  # a copy: the caller's raw depth is left alone
    depth -= np.float32(near)
    depth *= np.float32(1.0 / span)
    # np.clip's values at a third of its cost: the valid pixels are finite, the others become NaN below.
    cv2.max(depth, 0.0, dst=depth)
    cv2.min(depth, 1.0, dst=depth)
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
        #: The last field stop fitted (see the module docstring); None before the first frame.
        self._field_stop: FieldStop | None = None
        #: ``CameraConfig.flat_field``'s F per pixel, for the last working size and pinhole.
        self._falloff: tuple[tuple[Any, ...], np.ndarray] | None = None

    @property
    def field_stop(self) -> FieldStop | None:
        """The field stop kept for the next frame (None before the first, or without ``field_stop``): the
        estimator's one state.  A new object whenever it was fitted anew; two estimators of one config
        keeping equal stops give the next frame the same depth."""
        return self._field_stop

    def _field_mask(self, gray: np.ndarray) -> np.ndarray | None:
        """The field stop's mask for this working-size frame: the kept one while it holds, else a new fit.

        A new fit that finds no circle does not replace a kept circle the frame is dark outside of
        (:meth:`sfs.preprocess.FieldStop.dark_beyond`): the stop is the optics', and a dark frame
        whose rim is too dim to fit (a weak beam, a lumen over the rim) is no evidence it changed;
        dropping it made the whole frame the field on fresh5's dark clips.
        """
        config = self.config.preprocess
        if not config.field_stop:
            return None
        stop = self._field_stop
        if stop is None or not stop.holds(gray):
            fitted = fit_field_stop(gray, threshold=config.field_stop_threshold)
            if fitted.circle is not None or stop is None or not stop.dark_beyond(gray):
                stop = fitted
            self._field_stop = stop
        return stop.mask

    def _flattened(self, pre: Preprocessed, context: ModelContext) -> Preprocessed:
        """``pre`` with its brightness divided by the camera's falloff (or ``pre`` without a flat field).

        The masks were made on the recorded frame (blank and saturated are statements about the
        sensor's signal) and are kept.  The model and the navigator's lumen features read the divided
        brightness; the recorded one travels as ``DepthResult.work_recorded_brightness`` for the
        navigator's gates (a covered lens: tissue pressed on the lens is lit by no beam or vignetting
        falloff; over-exposure: the sensor's clipping), so they read what they read without a
        calibration (docs/accuracy.md, Round 16).
        """
        flat_field = self.config.camera.flat_field
        if flat_field is None:
            return pre
        key = (pre.brightness.shape, context.fx, context.fy, context.cx, context.cy)
        if self._falloff is None or self._falloff[0] != key:
            self._falloff = (key, flat_field.image(context.ray_cosine))
        saturated = pre.brightness >= np.float32(CLIP_LEVEL)
        return replace(pre, brightness=divide_falloff(pre.brightness, self._falloff[1], pre.valid_mask, saturated))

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
            At the working size, the input-size attributes on demand.

        Raises
        ------
        ImageFormatError
            For an unusable image.
        """
        config = self.config
        levels, scale = gray_levels(image)  # to_gray's checks and colour conversion
        input_shape = levels.shape
        work_size = config.working_size(*input_shape)
        # to_gray's grey resized with INTER_AREA, bit for bit (sfs.resize).
        gray = resize_gray_levels(levels, scale, work_size)
        clipped = clipped_mask(image, work_size)
        work_shape = gray.shape
        pinhole = config.camera.working_pinhole(input_shape, work_shape)
        fx, fy, cx, cy = pinhole
        pre = preprocess(gray, config.preprocess, config.camera, fx=fx, field_mask=self._field_mask(gray))
        context = ModelContext(fx, fy, cx, cy, ray_cosine=ray_cosine(work_shape, fx=fx, fy=fy, cx=cx, cy=cy))
        flat = self._flattened(pre, context)
        depth = normalize_depth(self._model(flat, config, context), pre.valid_mask)
        return DepthResult.at_working_size(
            work_depth=depth, work_brightness=flat.brightness, work_field_mask=pre.field_mask,
            work_highlight_mask=pre.highlight_mask, work_side_view=side_view(depth), n_levels=config.n_levels,
            model=config.model, input_shape=input_shape, intrinsics=config.camera.pinhole(*input_shape),
            work_intrinsics=pinhole, work_clipped_mask=clipped,
            work_recorded_brightness=None if flat is pre else pre.brightness)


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
