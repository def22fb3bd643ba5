"""The navigation stage: adds each frame's steering command (:mod:`nav`) to the frame."""

from __future__ import annotations

from nav.config import NavConfig
from nav.errors import NavInputError
from nav.navigator import Navigator
from sfs.config import CameraConfig
from stream.frame import Frame


class NavStage:
    """Stage ``"nav"``: ``frame.with_(nav=Navigator.update(frame.depth, ...))``.

    Parameters
    ----------
    config : NavConfig
        Passed to the :class:`~nav.navigator.Navigator`, whose filter and confidence hysteresis
        are this stage's only state; ``dt`` comes from ``frame.timestamp_ns``.
    camera : CameraConfig, optional
        The SFS stage's camera (``AppConfig.sfs.camera``), so the navigator ranks by ray
        distance with the same intrinsics; default ``CameraConfig()``, the SFS default.
    """

    name = "nav"

    def __init__(self, config: NavConfig, *, camera: CameraConfig | None = None) -> None:
        self._navigator = Navigator(config, camera=camera)

    def process(self, frame: Frame) -> Frame:
        """Return ``frame`` with its :class:`~nav.command.NavCommand` attached.

        Raises
        ------
        NavInputError
            When the frame carries no depth: the SFS stage must run before this one.
        NavTimestampError
            When timestamps do not increase.
        """
        if frame.depth is None:
            raise NavInputError(
                f"frame {frame.index} of {frame.source!r} has no depth; the SFS stage must run before the "
                "nav stage (put 'sfs' first in the pipeline)"
            )
        command = self._navigator.update(frame.depth, frame=frame.index, timestamp_ns=frame.timestamp_ns)
        return frame.with_(nav=command)

    def close(self) -> None:
        """Nothing to release: the stage holds only the navigator's state."""
