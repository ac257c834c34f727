"""Helpers shared by the test files: a verb in a subprocess, a short scenario.

The markers of the slow groups are declared in pyproject.toml (`slow`, `dask`, `browser`,
`multibody`); `python -m pytest -m "not slow"` is the quick inner loop, and a plain
`python -m pytest` runs everything.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from formation_drake.scenario import Scenario, load_scenario

REPO = Path(__file__).resolve().parents[1]
# The groups of pyproject.toml's markers that are slow as a whole.
SLOW_GROUPS = ("dask", "browser", "multibody")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test of a slow group is slow: `-m "not slow"` leaves out every group at once."""
    for item in items:
        if any(item.get_closest_marker(group) for group in SLOW_GROUPS):
            item.add_marker(pytest.mark.slow)


def verb_env(**extra: str) -> dict[str, str]:
    """The environment of a verb's subprocess: unbuffered, our deprecations are errors."""
    return dict(
        os.environ,
        PYTHONUNBUFFERED="1",
        PYTHONWARNINGS="error::DeprecationWarning:formation_drake",
        **extra,
    )


def _run_verb(
    verb: str,
    *args: str,
    env: dict[str, str] | None = None,
    cwd: Path = REPO,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """`python -m formation_drake.<verb> ARGS` as a script runs it: no terminal on stdin."""
    return subprocess.run(
        [sys.executable, "-m", f"formation_drake.{verb}", *args],
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or verb_env(),
    )


@pytest.fixture(scope="session")
def run_verb() -> Callable[..., subprocess.CompletedProcess]:
    """`run_verb("run", "triangle_line", "--out", d)`: a verb in a subprocess, its output."""
    return _run_verb


def _short_scenario(
    name: str = "triangle_line",
    *,
    duration: float | None = None,
    allocation: bool = True,
    on_slots: bool = False,
) -> Scenario:
    """A shipped scenario, shortened: `duration` [s]; `allocation=False` tracks from t = 0
    (robot i takes slot i); `on_slots` also starts each robot near its slot."""
    s = load_scenario(name)
    if duration is not None:
        s.simulation.duration = duration
    if not allocation or on_slots:
        s.allocation.enabled = False
    if on_slots:
        s.initial.poses = []
    return s


@pytest.fixture(scope="session")
def short_scenario() -> Callable[..., Scenario]:
    """`short_scenario("triangle_curve", duration=1.0, allocation=False)`."""
    return _short_scenario


def _drawn_png(path: Path, min_width: int = 300, min_height: int = 200) -> None:
    """Assert that `path` is a PNG with a drawing on it: large enough, not blank, in colour.

    A figure that failed half-way is often a valid but empty canvas; this checks what the
    reader would see: at least 2 % of the pixels differ from the background (the corner
    pixel) and the image holds more than a handful of colours (lines, fills, text).
    """
    import numpy as np
    from matplotlib import image

    assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    rgb = image.imread(path)[..., :3]
    height, width = rgb.shape[:2]
    assert width >= min_width and height >= min_height, (path, rgb.shape)
    drawn = np.abs(rgb - rgb[0, 0]).max(axis=-1) > 0.05
    assert drawn.mean() > 0.02, f"{path}: only {drawn.mean():.1%} of the pixels are drawn"
    colours = np.unique((rgb[drawn] * 15).round().astype(int), axis=0)
    assert len(colours) >= 8, f"{path}: {len(colours)} colours"


@pytest.fixture(scope="session")
def assert_drawn_png() -> Callable[..., None]:
    """`assert_drawn_png(path)`: the PNG holds a drawing, not an empty canvas."""
    return _drawn_png


def _row_cells(line: str) -> list[str]:
    """The cells of one pipe-table row, stripped; an escaped ``\\|`` stays in its cell."""
    cells, cur, i = [], "", 0
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    while i < len(body):
        if body[i] == "\\" and i + 1 < len(body):
            cur += body[i : i + 2]
            i += 2
            continue
        if body[i] == "|":
            cells.append(cur.strip())
            cur = ""
        else:
            cur += body[i]
        i += 1
    if cur.strip():
        cells.append(cur.strip())
    return cells


def _unpadded(text: str) -> str:
    """Markdown with every pipe-table line written compactly: ``| a | b |``, rules
    ``|---|---:|``, so a test can compare a row with one literal string whatever the
    column widths (text_tables.markdown_table pads them to line up)."""
    out = []
    for line in text.split("\n"):
        if not line.startswith("|"):
            out.append(line)
        elif set(line) <= set("|-: "):
            out.append(
                "|"
                + "".join(("---:" if c.endswith(":") else "---") + "|" for c in _row_cells(line))
            )
        else:
            out.append("| " + " | ".join(_row_cells(line)) + " |")
    return "\n".join(out)


@pytest.fixture(scope="session")
def unpadded() -> Callable[[str], str]:
    """`unpadded(markdown)`: its tables' rows as ``| a | b |`` without the padding."""
    return _unpadded
