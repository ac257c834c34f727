"""The safety filter's figure of a run: its smallest barrier value and when it acted.

Drawn for a run with a safety filter (docs/safety.md "What a run says"): on top the
smallest barrier value over the robots against time (below zero: a barrier violated),
under it the share of robots whose torques the filter changed and the largest change
|u - u_nom| over the robots. Built on `matplotlib.figure.Figure` and written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from formation_drake.report.figure_file import save_figure

FIGURE_NAME = "safety_filter.png"


def plot_safety_filter(
    t: np.ndarray,
    nominal: np.ndarray,
    filtered: np.ndarray,
    path: str | Path,
    min_barrier: np.ndarray | None = None,
    intervened: np.ndarray | None = None,
    title: str = "",
    tracking_start: float | None = None,
) -> Path:
    """safety_filter.png: the smallest barrier value and the filter's action over time.

    Args:
        t: (T,) control-log times [s].
        nominal, filtered: (T, 2N) the filter's input u_nom and output u [N m].
        path: the PNG to write.
        min_barrier: (T, N) each robot's smallest barrier value (None: the filter logs
            none; the top panel says so).
        intervened: (T, N) 1 where the filter changed the robot's torque (None: from
            u != u_nom).
        title: the figure's title.
        tracking_start: a dashed line where tracking starts [s].
    """
    t = np.asarray(t, dtype=float)
    n = np.asarray(nominal).shape[1] // 2
    u_nom = np.asarray(nominal, dtype=float).reshape(len(t), n, 2)
    u = np.asarray(filtered, dtype=float).reshape(len(t), n, 2)
    change = np.linalg.norm(u - u_nom, axis=2)
    acted = np.asarray(intervened) > 0.5 if intervened is not None else np.any(u != u_nom, axis=2)
    fig = Figure(figsize=(9, 5.5), dpi=110)
    top, bottom = fig.subplots(2, 1, sharex=True)
    if min_barrier is not None and len(t):
        # inf (a robot with nothing near) is no point; a sample with none at all a gap.
        h = np.asarray(min_barrier, dtype=float)
        h = np.where(np.isfinite(h), h, np.inf).min(axis=1)
        h[~np.isfinite(h)] = np.nan
        top.plot(t, h, color="#1f4e79", lw=1.2, label="smallest barrier value h over robots")
        top.axhline(0.0, color="#b03a2e", lw=1.0, ls="--", label="h = 0 (boundary)")
        top.legend(fontsize=8, loc="upper right")
    else:
        top.text(
            0.5,
            0.5,
            "the filter logs no barrier value",
            ha="center",
            va="center",
            transform=top.transAxes,
            color="#555555",
        )
    top.set_ylabel("h [m$^2$]")
    share = acted.mean(axis=1) if len(t) else np.zeros(0)
    bottom.fill_between(
        t,
        share,
        step="post",
        color="#c98a84",
        alpha=0.6,
        label="share of robots the filter acted on",
    )
    bottom.set_ylabel("share of robots")
    bottom.set_ylim(0.0, 1.05)
    right = bottom.twinx()
    right.plot(
        t,
        change.max(axis=1) if len(t) else t,
        color="#333333",
        lw=0.9,
        label="largest |u - u_nom| over robots",
    )
    right.set_ylabel("|u - u_nom| [N m]")
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        if tracking_start is not None and len(t) and t[0] <= tracking_start <= t[-1]:
            ax.axvline(tracking_start, color="#888888", lw=0.8, ls=":")
        ax.grid(True, alpha=0.3)
    handles = bottom.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    bottom.legend(handles=handles, fontsize=8, loc="upper right")
    if title:
        top.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
