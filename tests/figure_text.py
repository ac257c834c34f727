"""How big a figure's texts are where the page shows them, and whether they collide.

The reading rule of docs/visualization.md ("Text in figures"): every text of a figure is
at least MIN_TEXT_PX pixels high at the size its page shows the image. A text of
`fontsize` points in an image written at `dpi` dots per inch is fontsize / 72 * dpi
pixels high in the image; the page shows the image `displayed` px wide of its
`image_width` px, so on screen it is

    text px = fontsize / 72 * dpi * displayed / image_width.

`displayed_width` is the width the pages' style (report/page.py) gives an image at a
1280 px wide window: at most the page's content width, and the first figure of a page
also at most FIRST_FIGURE_MAX_HEIGHT px high. `capture_figures` records every figure a
piece of code writes (its texts, their font sizes and boxes, the dpi and the image size
of the write), so a test measures the figures the product writes, not copies of them.
Shared by the figure tests of the run, comparison, fuzzy, movie and tuning outputs.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field

from matplotlib.figure import Figure
from matplotlib.text import Text

from formation_drake.report.figure_file import figure_renderer
from formation_drake.report.page import FIRST_FIGURE_MAX_HEIGHT, PAGE_WIDTH

# The smallest readable text on screen [px].
MIN_TEXT_PX = 9.0
# What the pages' style gives an image at a 1280 px window (report/page.py _STYLE: the
# body at most PAGE_WIDTH px, an image at most 100 % of it less its 1-px border each
# side; the first figure at most FIRST_FIGURE_MAX_HEIGHT px high).
PAGE_CONTENT_WIDTH = float(PAGE_WIDTH - 2)
# matplotlib's mathtext draws a sub- or superscript at this fraction of the font size
# (matplotlib._mathtext.SHRINK_FACTOR).
SCRIPT_SHRINK = 0.7


@dataclass
class TextSize:
    """One text of a written figure."""

    text: str
    fontsize: float  # [pt]
    image_px: float  # its height in the image [px]
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 in the figure's pixels
    role: str  # "title", "tick" (of a 3-D axes: "tick3d") or "text"


@dataclass
class WrittenFigure:
    """A figure as it was written: its texts and the size of the image."""

    name: str  # the file name written (or "frame" for a movie frame)
    dpi: float
    width_px: float  # the written image's width [px]
    height_px: float
    texts: list[TextSize] = field(default_factory=list)
    colour_bars: int = 0  # how many colour bars it has

    def shown(self, displayed_width: float) -> list[tuple[str, float]]:
        """(text, height on screen [px]) of every text when the image is shown
        `displayed_width` px wide."""
        scale = displayed_width / self.width_px
        return [(t.text, t.image_px * scale) for t in self.texts]

    def too_small(self, displayed_width: float, least: float = MIN_TEXT_PX) -> list[str]:
        """The texts below `least` px on screen, each as 'text: px'."""
        return [
            f"{s!r}: {px:.1f} px" for s, px in self.shown(displayed_width) if px < least - 1e-6
        ]


def displayed_width(width_px: float, height_px: float, first: bool = False) -> float:
    """The width [px] the page shows an image of `width_px` x `height_px` at (see the
    module docstring): never wider than itself or the page, the first figure of a page
    also at most FIRST_FIGURE_MAX_HEIGHT px high."""
    shown = min(width_px, PAGE_CONTENT_WIDTH)
    if first:
        shown = min(shown, width_px * FIRST_FIGURE_MAX_HEIGHT / height_px)
    return shown


def script_factor(text: str) -> float:
    """The size of a text's smallest glyphs relative to its font size: mathtext draws
    sub- and superscripts (``$q_{min}$``) at SCRIPT_SHRINK of it, other text at 1."""
    maths = re.findall(r"(?<!\\)\$(.+?)(?<!\\)\$", text)
    return SCRIPT_SHRINK if any(re.search(r"[_^]", m) for m in maths) else 1.0


def _role(fig: Figure, t: Text) -> str:
    if t is getattr(fig, "_suptitle", None):
        return "title"
    for ax in fig.axes:
        if t in (ax.title, ax._left_title, ax._right_title):
            return "title"
        for axis in ax._axis_map.values():
            if t in axis.get_ticklabels() or t in axis.get_ticklabels(minor=True):
                # A 3-D axes' tick boxes are projected and meet at its corners: their
                # own role, measured for size but not for overlaps.
                return "tick3d" if ax.name == "3d" else "tick"
    return "text"


def figure_texts(fig: Figure, renderer=None) -> list[TextSize]:
    """Every visible, non-empty text of a drawn `fig`, with its size and box."""
    out = []
    renderer = renderer or figure_renderer(fig)
    ticks = set()
    for ax in fig.axes:
        for axis in ax._axis_map.values():
            # Only the tick labels the draw placed (inside the view limits).
            for tick in axis._update_ticks():
                for label in (tick.label1, tick.label2):
                    if label.get_visible() and label.get_text() and tick.get_visible():
                        ticks.add(label)
    seen = set()
    for t in fig.findobj(Text):
        if id(t) in seen or not t.get_visible() or not t.get_text().strip():
            continue
        seen.add(id(t))
        role = _role(fig, t)
        if role in ("tick", "tick3d") and t not in ticks:
            continue
        if t.figure is None:
            continue
        try:
            ext = t.get_window_extent(renderer)
        except (RuntimeError, ValueError):
            continue
        if ext.width <= 0 or ext.height <= 0:
            continue
        px = t.get_fontsize() * script_factor(t.get_text()) / 72.0 * fig.dpi
        out.append(TextSize(t.get_text(), t.get_fontsize(), px, tuple(ext.extents), role))
    return out


def overlaps(figure: WrittenFigure, role: str = "title", other: str = "tick") -> list[str]:
    """Pairs of texts of roles `role` and `other` whose boxes overlap."""
    a = [t for t in figure.texts if t.role == role]
    b = [t for t in figure.texts if t.role == other]
    hits = []
    for k, s in enumerate(a):
        for o in b[k + 1 :] if role == other else b:
            if (
                s.box[0] < o.box[2]
                and o.box[0] < s.box[2]
                and s.box[1] < o.box[3]
                and o.box[1] < s.box[3]
            ):
                hits.append(f"{s.text!r} over {o.text!r}")
    return hits


@contextlib.contextmanager
def capture_figures() -> Iterator[list[WrittenFigure]]:
    """Record every figure written (`Figure.savefig`) inside the block, after its draw.

    The image size is the figure's at the write's dpi, cropped as the write crops it
    (bbox_inches); a movie's frames (savefig to an RGBA buffer) are recorded too.
    """
    written: list[WrittenFigure] = []
    original = Figure.savefig

    def savefig(self: Figure, fname, *args, **kwargs):
        result = original(self, fname, *args, **kwargs)
        dpi = float(kwargs.get("dpi") or self.dpi)
        if dpi != self.dpi:  # measured at the dpi the image was written at
            self.set_dpi(dpi)
        renderer = figure_renderer(self)
        box = kwargs.get("bbox_inches")
        if box == "tight":
            box = self.get_tightbbox(renderer)
        if box is not None and hasattr(box, "width"):
            width, height = box.width * dpi, box.height * dpi
        else:
            width, height = self.get_figwidth() * dpi, self.get_figheight() * dpi
        name = "frame"
        if isinstance(fname, str | os.PathLike):
            # atomic_io writes ".<name>.<random><suffix>" beside the file, then renames.
            base = os.path.basename(os.fspath(fname))
            m = re.match(r"^\.?(.+?\.(?:png|gif|svg|pdf|jpg))", base)
            name = m.group(1) if m else base
        axes = [*self.axes, *(c for ax in self.axes for c in ax.child_axes)]
        bars = sum(hasattr(ax, "_colorbar") for ax in set(axes))
        texts = figure_texts(self, renderer)
        written.append(WrittenFigure(name, dpi, width, height, texts, bars))
        return result

    Figure.savefig = savefig
    try:
        yield written
    finally:
        Figure.savefig = original
