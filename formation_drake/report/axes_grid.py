"""A grid of fixed-size axes, laid out in one measuring pass.

Constrained layout measures every axes of a figure twice per draw, and savefig draws a
figure with a layout engine twice (once to lay it out); for fuzzy_gain.png that was
half of its CPU. `place_axes_grid` gives each axes a fixed size in inches, measures once
what sticks out of it (tick labels, axis labels, titles, legends and annotations:
`axes_overhang`) and sizes the figure around them, so the figure is drawn once when it
is written. An axes keeps its size in pixels, so its ticks, and with them the measured
extents, are those of the draw (docs/performance.md, "What else a run costs").
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from formation_drake.report.figure_file import figure_renderer

# Room between the outermost text of a figure and its edge [in] (savefig's pad_inches).
EDGE_PAD = 0.1


def axes_overhang(ax, renderer) -> np.ndarray:
    """How far the texts of ``ax`` reach out of its box: (left, bottom, right, top) [in],
    0 where they stay inside.

    Measured as constrained layout measures an axes: both axes (tick labels, axis
    labels, offset texts), the titles, legends and annotations; not the artists clipped
    to the axes (the data).
    """
    bb = ax.get_tightbbox(renderer)
    box = ax.get_window_extent(renderer)
    out = [box.x0 - bb.x0, box.y0 - bb.y0, bb.x1 - box.x1, bb.y1 - box.y1]
    return np.maximum(out, 0.0) / ax.get_figure().dpi


def place_axes_grid(
    fig: Figure,
    axes: np.ndarray,
    size: tuple[float, float],
    gap: tuple[float, float] = (0.25, 0.25),
    top: float = 0.0,
    right: float = 0.0,
) -> dict[str, float]:
    """Place a (rows, columns) grid of axes, each ``size`` = (width, height) [in], and
    size the figure to hold them and everything that sticks out of them.

    Neighbouring columns are as far apart as the texts of both reach out plus ``gap[0]``
    (rows likewise, ``gap[1]``); EDGE_PAD is kept at the figure's edges.

    Args:
        fig: the figure; its size is set.
        axes: 2-D array (rows, columns) of the axes.
        size: every axes' box [in].
        gap: clear space between the texts of neighbouring columns, rows [in].
        top: room above the grid (a suptitle) [in].
        right: room right of the grid (a figure legend) [in].

    Returns:
        Where the grid's texts end, in inches from the figure's left and bottom edges:
        "right" and "top", and the figure's "width" and "height".
    """
    axes = np.asarray(axes, dtype=object)
    axes = axes.reshape(axes.shape[0], -1)
    w, h = size
    W0, H0 = fig.get_size_inches()
    renderer = figure_renderer(fig)
    over = np.zeros(axes.shape + (4,))
    for idx, ax in np.ndenumerate(axes):
        # Measured at the size it will have: the place does not change the extents.
        ax.set_position([0.0, 0.0, w / W0, h / H0])
        over[idx] = axes_overhang(ax, renderer)
    left, bottom = over[..., 0].max(axis=0), over[..., 1].max(axis=1)
    rgt, up = over[..., 2].max(axis=0), over[..., 3].max(axis=1)
    xs = [EDGE_PAD + left[0]]
    for c in range(1, axes.shape[1]):
        xs.append(xs[-1] + w + rgt[c - 1] + gap[0] + left[c])
    tops = [EDGE_PAD + top + up[0]]  # each row's box top, from the figure's top edge
    for r in range(1, axes.shape[0]):
        tops.append(tops[-1] + h + bottom[r - 1] + gap[1] + up[r])
    grid_right = xs[-1] + w + rgt[-1]
    W = grid_right + right + EDGE_PAD
    H = tops[-1] + h + bottom[-1] + EDGE_PAD
    fig.set_size_inches(W, H)
    for (r, c), ax in np.ndenumerate(axes):
        ax.set_position([xs[c] / W, (H - tops[r] - h) / H, w / W, h / H])
    return {"right": grid_right, "top": H - EDGE_PAD - top, "width": W, "height": H}
