"""Colours every output shares, so one thing looks the same in the viewer and in the figures.

No imports beyond the standard library: the Rerun child and the matplotlib figure both use it.
"""

from __future__ import annotations

#: Pixels without a depth estimate (outside the field stop, blanked, saliva): the top view's
#: class 0 in Rerun, the background of the ``--figure`` panels.  A neutral mid grey, apart
#: from every colour of the jet ramp the levels use and from the black contour lines.
NO_ESTIMATE_RGB: tuple[int, int, int] = (96, 96, 96)


def rgb_unit(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """``rgb`` (0-255) as matplotlib's 0-1 floats."""
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0)
