"""Writing a matplotlib figure to its image file: atomically, and drawn once.

`Figure.savefig(bbox_inches="tight")` draws the whole figure, data lines included, once
to find where its texts end and a second time to write the image. `save_figure` finds
the same box with `Figure.get_tightbbox` (text extents and tick layout, nothing
rasterised) and hands it to savefig, which then draws once: the image is the one the
tight save writes, pixel for pixel (tests/test_figure_file.py), for 15-20 % less CPU
per run figure (docs/performance.md, "What else a run costs").

Every figure of the package is written here: the run's (report/figures.py,
report/fuzzy_surfaces.py), a comparison's and a tuning study's.
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib import rcParams
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine
from matplotlib.transforms import Bbox

from formation_drake.atomic_io import atomic_path


def figure_renderer(fig: Figure):
    """The Agg renderer that will draw ``fig`` (a bare Figure gets an Agg canvas), for
    measuring its texts before it is drawn."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    return canvas.get_renderer()


def tight_box(fig: Figure) -> Bbox:
    """The box [in] that savefig's ``bbox_inches="tight"`` crops ``fig`` to at its
    current dpi: every artist's extent, padded by ``savefig.pad_inches``."""
    box = fig.get_tightbbox(figure_renderer(fig))
    return box.padded(rcParams["savefig.pad_inches"])


def save_figure(
    fig: Figure,
    path: str | os.PathLike,
    dpi: float | None = None,
    tight: bool = True,
    close: bool = False,
) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix) in one draw, atomically.

    Args:
        fig: the figure; its dpi is set to ``dpi``.
        path: the file; a temporary beside it is renamed over it once written, so a
            failure leaves no half-written image.
        dpi: dots per inch of the image (default: the figure's).
        tight: crop to the figure's texts as ``bbox_inches="tight"`` does. The box
            is measured with the Agg renderer of PNG images; another format (PDF, SVG:
            other text metrics), or a figure with a layout engine (constrained layout
            places the axes only when drawn), is saved with ``bbox_inches="tight"``
            (two draws); a figure laid out once by ``fig.tight_layout()`` is measured.
        close: close the figure in pyplot afterwards, also when saving failed (a
            figure made by ``pyplot.subplots`` stays registered until closed).

    Returns:
        The path written.
    """
    path = Path(path)
    try:
        if dpi is not None:
            fig.set_dpi(dpi)
        box = None
        if tight:
            if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
                # What fig.tight_layout() leaves behind: the axes are placed and nothing
                # runs at draw time, but savefig would still draw once more for it.
                fig.set_layout_engine(None)
            measured = fig.get_layout_engine() is None and path.suffix.lower() == ".png"
            box = tight_box(fig) if measured else "tight"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=fig.dpi, bbox_inches=box, format=path.suffix[1:] or "png")
    finally:
        if close:
            import matplotlib.pyplot as plt

            plt.close(fig)
    return path
