"""`report.figure_file.save_figure`: the image of savefig's tight crop, in one draw."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mimage  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation_drake.report.figure_file import save_figure  # noqa: E402


def _busy_figure(layout: str | None = None):
    """What the run figures hold: an equal-aspect axes with a legend outside it (the
    tight box is wider than the figure), a log axis with mathtext labels, a suptitle.
    ``layout``: a layout engine, or "tight_layout" for one `fig.tight_layout()` call (as
    the comparison figures do)."""
    engine = None if layout == "tight_layout" else layout
    fig, (a, b) = plt.subplots(1, 2, figsize=(7, 3.5), layout=engine)
    t = np.linspace(0.0, 30.0, 3000)
    for k in range(3):
        a.plot(np.cos(t / 5 + k), np.sin(t / 7) + k, label=f"f{k + 1}")
    a.set_aspect("equal")
    a.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), title="robot")
    b.semilogy(t, 1e-3 + np.exp(-t / 4), label="$|e_v|$")
    b.set_xlabel("time t [s]")
    b.set_ylabel(r"$\bar e$ [m/s]")
    fig.suptitle("a title above the axes that reaches past them on both sides " * 2)
    if layout == "tight_layout":
        fig.tight_layout()
    return fig


def _pixels(path: Path) -> np.ndarray:
    return mimage.imread(path)


@pytest.mark.parametrize("layout", [None, "tight_layout", "constrained"])
def test_the_image_is_savefigs_tight_crop_pixel_for_pixel(tmp_path: Path, layout) -> None:
    fig = _busy_figure(layout)  # made at 100 dpi, written at 130: measured at 130
    fig.savefig(tmp_path / "tight.png", dpi=130, bbox_inches="tight")
    plt.close(fig)
    fig = _busy_figure(layout)
    save_figure(fig, tmp_path / "once.png", dpi=130, close=True)
    tight, once = _pixels(tmp_path / "tight.png"), _pixels(tmp_path / "once.png")
    # The crop reaches past the figure's own 7 x 3.5 in (the title and the legend).
    assert tight.shape[1] > 7 * 130
    assert once.shape == tight.shape
    assert np.array_equal(once, tight)
    assert not plt.get_fignums()


def test_a_measured_figure_is_drawn_once_and_a_constrained_one_twice(
    tmp_path: Path, monkeypatch
) -> None:
    from matplotlib.figure import Figure

    draws = []
    real = Figure.draw

    def counted(self, renderer):
        draws.append(type(renderer).__name__)
        return real(self, renderer)

    monkeypatch.setattr(Figure, "draw", counted)
    save_figure(_busy_figure(), tmp_path / "a.png", dpi=100, close=True)
    assert len(draws) == 1
    draws.clear()
    save_figure(_busy_figure("tight_layout"), tmp_path / "t.png", dpi=100, close=True)
    assert len(draws) == 1
    draws.clear()
    save_figure(_busy_figure("constrained"), tmp_path / "b.png", dpi=100, close=True)
    assert len(draws) == 2


def test_a_failed_save_leaves_no_file_and_closes_the_figure(tmp_path: Path, monkeypatch) -> None:
    fig = _busy_figure()

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(OSError, match="No space left on device"):
        save_figure(fig, tmp_path / "x.png", dpi=100, close=True)
    assert list(tmp_path.iterdir()) == []
    assert not plt.get_fignums()
