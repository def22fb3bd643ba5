"""The paper's combined figure (Figs. 1-5): image, 3-D contour map, its left and top views.

The only module that imports matplotlib.  It draws on a ``matplotlib.figure.Figure``
with the Agg canvas directly, never through ``pyplot``, so it changes no global backend
and leaks no figure between calls.

Convention of the plots, as in the paper's figures: the plotted height is
``z = 1 - depth``, so the deep end (the lumen, depth 1) is at the bottom of the 3-D map
and of the left view and is blue ("The blue color means small z and deep distance").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure

from sfs.depth import DepthResult
from sfs.preprocess import to_gray
from stream.palette import NO_ESTIMATE_RGB, rgb_unit

#: The 3-D surface is drawn on at most this many samples along the longer side.
SURFACE_SAMPLES = 60
_COLORMAP = "jet"


def write_depth_figure(path: str | Path, image: np.ndarray, result: DepthResult, *, title: str | None = None,
                       dpi: int = 110, file_format: str | None = None) -> None:
    """Write the combined figure of one depth result as a PNG.

    Parameters
    ----------
    path : str or Path
        Output file; the format follows its extension (png recommended).
    image : ndarray, shape (H, W) or (H, W, 3|4)
        The input image, shown in grayscale as panel (a).
    result : DepthResult
        From :class:`sfs.depth.DepthEstimator` on ``image``.
    title : str or None
        Figure title (e.g. the image's file name).
    dpi : int
        Resolution of the written file.
    file_format : str or None
        Image format (``"png"``); None takes it from the extension of ``path``.
    """
    depth = result.depth
    height_map = 1.0 - depth
    rows, cols = depth.shape
    figure = Figure(figsize=(12, 9.5), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    if title:
        figure.suptitle(f"{title} - model {result.model}")
    axes = figure.subplot_mosaic([["a", "b"], ["c", "d"]], per_subplot_kw={"b": {"projection": "3d"}})

    axes["a"].imshow(to_gray(image), cmap="gray", vmin=0.0, vmax=1.0)
    axes["a"].set_title("(a) grayscale image")
    if result.highlight_mask.any():
        axes["a"].contour(result.highlight_mask, levels=[0.5], colors="magenta", linewidths=0.6)
    axes["a"].set_xlabel("x (pixels)")
    axes["a"].set_ylabel("y (pixels)")

    step = max(1, int(np.ceil(max(rows, cols) / SURFACE_SAMPLES)))
    ys, xs = np.mgrid[0:rows:step, 0:cols:step]
    surface = np.ma.masked_invalid(height_map[::step, ::step])
    surface_axes = axes["b"]
    surface_axes.plot_surface(xs, ys, surface, cmap=_COLORMAP, vmin=0.0, vmax=1.0, rstride=1, cstride=1,
                              linewidth=0, antialiased=False)
    surface_axes.contour(xs, ys, surface.filled(np.nan), levels=result.top_view.n_levels, cmap=_COLORMAP,
                         offset=0.0, linewidths=0.8)
    surface_axes.set_zlim(0.0, 1.0)
    # Image convention: y grows downward, as in the other panels.
    surface_axes.set_ylim(rows, 0)
    surface_axes.set_xlabel("x")
    surface_axes.set_ylabel("y")
    surface_axes.set_zlabel("z = 1 - depth")
    surface_axes.view_init(elev=35, azim=-60)
    surface_axes.set_title("(b) 3-D contour map")

    side = result.side_view
    row_index = np.arange(rows)
    left_axes = axes["c"]
    left_axes.fill_between(row_index, 1.0 - side.upper_y, 1.0 - side.lower_y, color="tab:blue", alpha=0.25,
                           label="envelope (min..max per row)")
    left_axes.plot(row_index, 1.0 - side.profile_y, color="tab:blue", label="median per row")
    left_axes.set_xlim(0, rows - 1)
    left_axes.set_ylim(0.0, 1.0)
    left_axes.set_xlabel("y (image row, pixels)")
    left_axes.set_ylabel("z = 1 - depth")
    left_axes.set_title("(c) left view of the 3-D contour map")
    left_axes.legend(loc="best", fontsize="small")
    left_axes.grid(alpha=0.3)

    n_levels = result.top_view.n_levels
    levels = np.ma.masked_less(result.top_view.levels, 0)
    # Level 0 is nearest; draw it red and the deepest level blue, matching the z colours.
    bounds = np.arange(n_levels + 1) - 0.5
    top = axes["d"].imshow(n_levels - 1 - levels, cmap=colormaps[_COLORMAP].resampled(n_levels),
                           norm=BoundaryNorm(bounds, n_levels), interpolation="nearest")
    # Masked (no estimate) pixels show the background: the colour every output gives them.
    axes["d"].set_facecolor(rgb_unit(NO_ESTIMATE_RGB))
    colorbar = figure.colorbar(top, ax=axes["d"], ticks=[0, n_levels - 1], shrink=0.85)
    colorbar.ax.set_yticklabels(["deep", "near"])
    axes["d"].set_title(f"(d) top view: {n_levels} contour levels (grey: no estimate)")
    axes["d"].contour(result.top_view.levels, levels=np.arange(n_levels - 1) + 0.5, colors="black",
                      linewidths=0.5)
    axes["d"].set_xlabel("x (pixels)")
    axes["d"].set_ylabel("y (pixels)")

    figure.savefig(Path(path), dpi=dpi, format=file_format)
