"""The colour language (formation_drake.colours): one meaning per colour."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from formation_drake import colours


def _hue(c) -> float:
    return colorsys.rgb_to_hsv(*c)[0]


def _sat(c) -> float:
    return colorsys.rgb_to_hsv(*c)[1]


def test_small_formations_get_distinct_vivid_hues_f1_red_f2_green_f3_blue() -> None:
    cs = colours.robot_colours(3)
    assert [round(_hue(c), 2) for c in cs] == [0.0, 0.33, 0.61]
    n = colours.QUALITATIVE_ROBOTS
    hues = sorted(_hue(c) for c in colours.robot_colours(n))
    gaps = np.diff([*hues, hues[0] + 1.0])
    assert gaps.min() > 0.06  # no two robots of one palette share a hue
    # Never magenta (the worst case) and never grey (obstacles).
    assert all(abs(_hue(c) - _hue(colours.WORST_CASE)) > 0.05 for c in colours.robot_colours(n))
    assert all(_sat(c) > 0.8 for c in colours.robot_colours(n))


@pytest.mark.parametrize("n", [8, 30, 300, 1000])
def test_large_formations_follow_a_colour_map_that_does_not_wrap(n: int) -> None:
    assert colours.uses_colormap(n) and colours.robot_colormap(n) is not None
    cs = np.array(colours.robot_colours(n))
    # f1 and fN are far apart (a hue wheel would make them both red) ...
    assert np.abs(cs[0] - cs[-1]).max() > 0.5
    # ... and the map is sequential: its lightness rises with the robot's index.
    light = cs @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(light) > -1e-9)
    assert colours.robot_colormap(3) is None


def test_controllers_obstacles_and_bounds_do_not_borrow_robot_colours() -> None:
    robots = {colours.hex_colour(c) for c in colours.robot_colours(colours.QUALITATIVE_ROBOTS)}
    ctrl = {colours.hex_colour(colours.controller_colour(k)) for k in range(7)}
    assert len(ctrl) == 7 and not robots & ctrl
    assert colours.controller_colours(["fsmc", "smc"]) == {
        "fsmc": colours.CONTROLLER_PALETTE[0],
        "smc": colours.CONTROLLER_PALETTE[1],
    }
    for neutral in (colours.OBSTACLE, colours.BOUND, colours.BAND, colours.OUTLINE):
        assert _sat(neutral) == 0.0  # greys
    assert colours.hex_colour((1.0, 0.5, 0.0)) == "#ff8000"
    assert colours.pale((0.0, 0.0, 0.0), 0.5) == (0.5, 0.5, 0.5)
