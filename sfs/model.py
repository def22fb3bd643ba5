"""What a shading model receives: the contract between :class:`sfs.depth.DepthEstimator` and the models.

Kept apart from :mod:`sfs.depth` so that the model modules (:mod:`sfs.nearlight`,
:mod:`sfs.albedo`, ...) and the estimator that registers them import it without importing
each other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sfs.config import SFSConfig
    from sfs.preprocess import Preprocessed


@dataclass(frozen=True, slots=True)
class ModelContext:
    """What a model gets besides the preprocessed frame, all at the working size.

    Attributes
    ----------
    fx, fy, cx, cy : float
        Pinhole intrinsics in working-size pixels.
    ray_cosine : ndarray, shape (h, w), float32
        Cosine of each pixel ray's angle to the optical axis (cached per size, read-only).

    There is no previous-frame prior: seeding the near-light iteration from the last
    frame was measured to lower its accuracy on a moving tip (see :mod:`sfs.nearlight`),
    so every model starts from the current image alone.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    ray_cosine: np.ndarray


#: ``(pre, config, context) -> raw depth`` at the working size, larger = farther.
ModelFunction = Callable[["Preprocessed", "SFSConfig", ModelContext], np.ndarray]
