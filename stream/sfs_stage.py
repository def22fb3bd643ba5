"""The SFS stage: relative depth for every frame.

A thin wrapper of :class:`sfs.depth.DepthEstimator`.  Each frame is estimated from its
own image: reusing the previous frame's depth as the starting guess was measured to
lower the near-light model's accuracy on a moving tip (see :mod:`sfs.nearlight`), so the
stage keeps no depth between frames; the estimator keeps only the field stop it fitted,
checked against every frame (:mod:`sfs.depth`), and a change of image size needs no reset.
"""

from __future__ import annotations

from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.errors import ImageFormatError
from stream.errors import SourceError
from stream.frame import Frame


def source_error(frame: Frame, error: ImageFormatError) -> SourceError:
    """The error a frame the SFS core cannot read raises: it names the input and the fix."""
    # The core's own fix when it names one ("...; pass a finite image in [0, 1]"), else the general one.
    fix = "" if "; pass " in str(error) else "; pass 8- or 16-bit gray or colour images of at least 8x8 pixels"
    return SourceError(f"{frame.source!r} frame {frame.index}: {error}{fix}")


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

    def process(self, frame: Frame) -> Frame:
        """Return ``frame.with_(depth=...)``."""
        try:
            result = self._estimator(frame.image)
        except ImageFormatError as error:
            raise source_error(frame, error) from error
        return frame.with_(depth=result)

    def close(self) -> None:
        """Nothing to release: the estimator holds only configuration and caches."""
