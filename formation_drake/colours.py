"""The colour language of every picture: figures, pages, the Meshcat replay and movies.

One meaning per colour, written down once (docs/visualization.md, "Colours"):

* robots: a qualitative palette of QUALITATIVE_ROBOTS vivid hues (f1 red, f2 green,
  f3 blue, ...) up to that many robots; beyond it, a sequential colour map
  (ROBOT_COLORMAP, dark = f1, light = fN) whose colour bar the figures draw, so that
  colours never wrap round (f1 and f300 are never both red);
* controllers: a different, darker qualitative palette (Dark2), so a controller's curve
  is never read as a robot;
* obstacles and their margins: one neutral grey (OBSTACLE), the disc filled, the margin
  ring dashed;
* bounds, bands and reference lines: greys with dashes (BOUND, BAND), the virtual
  leader black dashed, initialization paths grey dotted;
* the worst safety violation: magenta (WORST_CASE), a hue no robot palette uses;
* a highlighted mark (the selected trial of a study, a chosen point): black with a white
  edge (HIGHLIGHT, HIGHLIGHT_EDGE), which no robot, controller or colour map uses.

Colours are (r, g, b) tuples in [0, 1]; `hex_colour` gives the page's CSS form.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence

# Hues of the qualitative robot palette, in robot order; no magenta (worst case) and no
# grey (obstacles). Vivid (saturation, value below) so that a robot's hue survives
# Meshcat's shading and can be found in a screenshot.
ROBOT_HUES = (0.0, 0.33, 0.61, 0.08, 0.75, 0.5, 0.15)
QUALITATIVE_ROBOTS = len(ROBOT_HUES)
ROBOT_SATURATION = 0.9
ROBOT_VALUE = 0.95
# Beyond QUALITATIVE_ROBOTS robots: the robot index along this matplotlib colour map
# (sequential, perceptually uniform, no wrap), between these two ends of it.
ROBOT_COLORMAP = "viridis"
COLORMAP_RANGE = (0.0, 0.9)
# Controllers of a comparison: matplotlib's Dark2 without its grey.
CONTROLLER_PALETTE = (
    (0.106, 0.620, 0.467),
    (0.851, 0.373, 0.008),
    (0.459, 0.439, 0.702),
    (0.906, 0.161, 0.541),
    (0.400, 0.651, 0.118),
    (0.902, 0.671, 0.008),
    (0.651, 0.463, 0.114),
)
# A single curve that is neither a robot nor a controller (a gain law, rule strengths).
CURVE = (0.17, 0.36, 0.54)
# Neutral marks.
OBSTACLE = (0.42, 0.42, 0.42)  # obstacle disc and its margin ring
BOUND = (0.35, 0.35, 0.35)  # q_min / q_max, disturbance bound: dashed greys
BAND = (0.55, 0.55, 0.55)  # settling bands, spreads: dotted or shaded grey
LEADER = (0.0, 0.0, 0.0)  # the virtual leader, black dashed
INIT_PATH = (0.3, 0.3, 0.3)  # allocated initialization paths, dotted
OUTLINE = (0.5, 0.5, 0.5)  # the formation's outline
WORST_CASE = (0.9, 0.0, 0.9)  # the worst safety violation
# A highlighted mark (a selected trial, a chosen point): black filled, white edged, so it
# stands out on the robots' palette, the controllers' and viridis (which ends in dark
# purple, not black).
HIGHLIGHT = (0.0, 0.0, 0.0)
HIGHLIGHT_EDGE = (1.0, 1.0, 1.0)
# Line styles of the neutral marks (matplotlib).
BOUND_STYLE = "--"
BAND_STYLE = ":"
MARGIN_STYLE = "--"


def uses_colormap(n: int) -> bool:
    """True when N robots are coloured along ROBOT_COLORMAP (more than the palette has)."""
    return n > QUALITATIVE_ROBOTS


def robot_colour(i: int, n: int) -> tuple[float, float, float]:
    """Colour of robot i (0-based) of n: the palette's i-th hue, or its place on the map.

    Args:
        i: the robot's index.
        n: the number of robots.
    """
    if not uses_colormap(n):
        h = ROBOT_HUES[i % QUALITATIVE_ROBOTS]
        return colorsys.hsv_to_rgb(h, ROBOT_SATURATION, ROBOT_VALUE)
    from matplotlib import colormaps

    lo, hi = COLORMAP_RANGE
    r, g, b, _ = colormaps[ROBOT_COLORMAP](lo + (hi - lo) * i / max(n - 1, 1))
    return (float(r), float(g), float(b))


def robot_colours(n: int) -> list[tuple[float, float, float]]:
    """`robot_colour(i, n)` for i = 0..n-1 (the colour map evaluated once for all)."""
    if not uses_colormap(n):
        return [robot_colour(i, n) for i in range(n)]
    import numpy as np
    from matplotlib import colormaps

    lo, hi = COLORMAP_RANGE
    rgba = colormaps[ROBOT_COLORMAP](lo + (hi - lo) * np.arange(n) / max(n - 1, 1))
    return [(float(r), float(g), float(b)) for r, g, b, _ in rgba]


def robot_colormap(n: int):
    """The matplotlib colour map of N robots' colours (for a colour bar), or None when
    they come from the qualitative palette."""
    if not uses_colormap(n):
        return None
    from matplotlib.colors import ListedColormap

    return ListedColormap(robot_colours(n), name="robots")


def controller_colour(k: int) -> tuple[float, float, float]:
    """Colour of the k-th controller (0-based) of a comparison."""
    return CONTROLLER_PALETTE[k % len(CONTROLLER_PALETTE)]


def controller_colours(labels: Sequence[str]) -> dict[str, tuple[float, float, float]]:
    """label -> colour, in the order given."""
    return {c: controller_colour(k) for k, c in enumerate(labels)}


def pale(colour: Sequence[float], amount: float) -> tuple[float, float, float]:
    """`colour` mixed with `amount` (0..1) of white."""
    r, g, b = colour[:3]
    return (r + amount * (1 - r), g + amount * (1 - g), b + amount * (1 - b))


def dark(colour: Sequence[float]) -> tuple[float, float, float]:
    """A dark, muted shade of `colour` (same hue, saturation 0.6, value 0.5): slots."""
    h, _, _ = colorsys.rgb_to_hsv(*colour[:3])
    return colorsys.hsv_to_rgb(h, 0.6, 0.5)


def hex_colour(colour: Sequence[float]) -> str:
    """`#rrggbb` of an (r, g, b) colour in [0, 1]."""
    return "#" + "".join(f"{round(255 * max(0.0, min(1.0, c))):02x}" for c in colour[:3])
