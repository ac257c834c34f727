"""The pure geometry of the replay's map: the formation outline and the trail pieces."""

from __future__ import annotations

import numpy as np
import pytest

from formation_drake.laws.formation_shapes import formation_slots, outline_edges
from formation_drake.systems.formation_visualizer import (
    MAX_TRAIL_PIECES,
    MIN_PIECE_FRAMES,
    add_time_readout,
    trail_pieces,
)


def _cycle(edges):
    return {frozenset(e) for e in edges}


def test_outline_is_the_convex_hull_in_order():
    # A unit square with its centre: the centre is inside, the hull is the 4 sides.
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]])
    edges = outline_edges(square)
    assert _cycle(edges) == _cycle([(0, 1), (1, 2), (2, 3), (3, 0)])
    assert all(b == edges[(k + 1) % 4][0] for k, (_, b) in enumerate(edges))  # a closed walk
    # The paper's triangle: its three sides; a midpoint on a side is not a corner.
    tri = formation_slots("triangle", 3, 1.0)
    assert _cycle(outline_edges(tri)) == _cycle([(0, 1), (1, 2), (2, 0)])
    on_side = np.vstack([tri, (tri[0] + tri[1]) / 2])
    assert _cycle(outline_edges(on_side)) == _cycle([(0, 1), (1, 2), (2, 0)])
    # A rigid motion of the formation gives the same edges.
    c, s = np.cos(0.7), np.sin(0.7)
    moved = square @ np.array([[c, s], [-s, c]]) + [3.0, -2.0]
    assert _cycle(outline_edges(moved)) == _cycle(edges)


def test_outline_of_a_line_is_a_chain_and_of_one_robot_nothing():
    line = np.array([[0.0, 2.0], [0.0, -1.0], [0.0, 0.5], [0.0, 3.5]])
    assert outline_edges(line) == [(1, 2), (2, 0), (0, 3)]
    assert outline_edges(np.zeros((1, 2))) == []


@pytest.mark.parametrize(("frames", "robots"), [(176, 3), (751, 30), (751, 1000), (2, 1)])
def test_trail_pieces_cover_the_trail_without_gaps(frames: int, robots: int):
    pieces = trail_pieces(frames, robots)
    assert pieces[0][0] == 0 and pieces[-1][1] == frames - 1
    assert all(a1 == b0 for (_, b0), (a1, _) in zip(pieces, pieces[1:], strict=False))
    assert len(pieces) * robots <= max(MAX_TRAIL_PIECES, robots)
    if frames > MIN_PIECE_FRAMES:
        assert all(b - a >= MIN_PIECE_FRAMES for a, b in pieces[:-1])
    assert trail_pieces(1, robots) == []


def test_time_readout_goes_before_the_closing_body_tag():
    html = add_time_readout("<html><body><canvas></canvas></body></html>")
    assert html.index('id="formation-time"') < html.index("</body>")
    assert html.endswith("</body></html>") and "http" not in html
