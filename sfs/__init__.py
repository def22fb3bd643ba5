"""Shape from Shading core: image in, relative depth out (pure, no I/O).

Start with :class:`sfs.depth.DepthEstimator` (or :func:`sfs.depth.estimate_depth`).
"""

from __future__ import annotations

from sfs.config import CameraConfig, PreprocessConfig, SFSConfig
from sfs.depth import MODELS, DepthEstimator, DepthResult, ModelContext, estimate_depth, normalize_depth
from sfs.errors import ImageFormatError, SFSConfigError, SFSError
from sfs.preprocess import Preprocessed
from sfs.views import SideView, TopView, side_view, top_view

__all__ = [
    "MODELS",
    "CameraConfig",
    "DepthEstimator",
    "DepthResult",
    "ImageFormatError",
    "ModelContext",
    "PreprocessConfig",
    "Preprocessed",
    "SFSConfig",
    "SFSConfigError",
    "SFSError",
    "SideView",
    "TopView",
    "estimate_depth",
    "normalize_depth",
    "side_view",
    "top_view",
]
