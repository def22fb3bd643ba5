"""The SFS stage: relative depth for every frame.

A thin wrapper of :class:`sfs.depth.DepthEstimator` that adds temporal reuse: the
previous frame's :class:`~sfs.depth.DepthResult` is passed as ``prior``, so models that
refine an initial guess start from the last answer.  The prior is dropped when the
image size changes (a camera reopened at another resolution).
"""

from __future__ import annotations

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator, DepthResult
from sfs.errors import ImageFormatError
from stream.errors import SourceError
from stream.frame import Frame


class SFSStage:
    """Adds ``depth`` to each frame (stage name ``"sfs"``).

    Parameters
    ----------
    config : SFSConfig
        Passed to :class:`~sfs.depth.DepthEstimator`, which validates it.
    """

    name = "sfs"

    def __init__(self, config: SFSConfig) -> None:
        self._estimator = DepthEstimator(config)
        self._previous: DepthResult | None = None

    def process(self, frame: Frame) -> Frame:
        """Return ``frame.with_(depth=...)``, using the previous frame's depth as prior."""
        prior = self._previous
        if prior is not None and prior.depth.shape != frame.image.shape[:2]:
            prior = None
        try:
            result = self._estimator(frame.image, prior=prior)
        except ImageFormatError as error:
            # Name the input and the fix: the SFS core only knows it got a bad array.
            raise SourceError(f"{frame.source!r} frame {frame.index}: {error}; pass 8- or 16-bit gray or colour "
                              "images of at least 8x8 pixels") from error
        self._previous = result
        return frame.with_(depth=result)

    def close(self) -> None:
        """Forget the prior; the estimator holds no resources."""
        self._previous = None
