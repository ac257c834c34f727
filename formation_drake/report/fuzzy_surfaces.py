"""Figures of the fuzzy switching gain q(t) (Eq. (16), Fig. 6 of the paper).

`plot_rule_base` draws the membership functions and the control surface of a rule base,
like the membership-function and surface viewers of MATLAB's Fuzzy Logic Toolbox;
`plot_gain_history` draws the scheduled gains of a run beside the sliding variables and
which rules fired most. Figures are built on `matplotlib.figure.Figure` (Agg canvas, no
pyplot state, no global backend switch) and written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from formation_drake import colours
from formation_drake.laws.fuzzy_rules import (
    FuzzyChannel,
    FuzzyGainConfig,
    FuzzyRuleBase,
    gain_from_output,
    mamdani_infer,
    membership,
    normalise_inputs,
    rule_strengths,
)
from formation_drake.report.axes_grid import EDGE_PAD, place_axes_grid
from formation_drake.report.figure_file import figure_renderer, save_figure

# (label, unit of s, unit of q, unit of s s') per channel.
_CHANNELS = {
    "linear": ("v", "m/s", "m/s$^2$", "m$^2$/s$^3$"),
    "angular": ("w", "rad/s", "rad/s$^2$", "rad$^2$/s$^3$"),
}
# Above this many robots the histories are drawn as median and 5-95 % band.
_MAX_LINES = 8
# Firing strengths are averaged over at most this many (time, robot) samples.
_MAX_SAMPLES = 200_000
# Each axes of plot_gain_history [in] (what constrained layout gave them at 12 x 10 in),
# and the clear space between one axes' texts and the next one's [in].
_GAIN_AXES = (5.07, 2.375)
_GAIN_GAP = 0.25


def _rule_label(rb: FuzzyRuleBase, r: int) -> str:
    rule = rb.rules[r]
    return f"R{r + 1}: {' & '.join(rule.when)} → {rule.then}"


def _plot_terms(ax, var, xlabel: str, rb: FuzzyRuleBase | None = None, index: int = 0) -> None:
    lo, hi = var.universe
    x = np.linspace(lo, hi, 801)
    for term in var.terms:
        label = term.name
        if rb is not None and len(rb.inputs) == 1:
            thens = [r.then for r in rb.rules if r.when[index] == term.name]
            if thens:
                label = f"{term.name} → {', '.join(thens)}"
        ax.plot(x, membership(term, x), label=label)
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("membership degree [-]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9, loc="best")


def _gain_curve(ax, rb: FuzzyRuleBase, ch: FuzzyChannel, key: str, bound: float | None) -> None:
    sym, s_unit, q_unit, _ = _CHANNELS[key]
    lo, hi = rb.inputs[0].universe
    s = np.linspace(0.0, 1.25 * hi * ch.s_scale, 601)
    x = normalise_inputs(rb, ch, s)
    q = gain_from_output(ch, mamdani_infer(rb, x), tuple(rb.output.universe))
    ax.plot(s, q, color=colours.CURVE, lw=2, label=f"$q_{sym}(|s_{sym}|)$")
    # Bounds are greys told apart by their dashes (colours.py), never a hue.
    ax.axhline(ch.q_min, color=colours.BOUND, ls="--", lw=1, label=f"$q_{{min}}$ = {ch.q_min:g}")
    ax.axhline(ch.q_max, color=colours.BOUND, ls=(0, (6, 2, 1, 2)), lw=1,
               label=f"$q_{{max}}$ = {ch.q_max:g}")  # fmt: skip
    if bound is not None:
        ax.axhline(bound, color="k", ls=":", lw=1, label=f"disturbance bound {bound:.3g}")
    ax.axvline(
        hi * ch.s_scale,
        color=colours.BAND,
        ls=(0, (1, 1.5)),
        lw=1.2,
        label=f"s_scale = {ch.s_scale:g}",
    )
    ax.set_xlabel(f"$|s_{sym}|$ [{s_unit}]")
    ax.set_ylabel(f"$q_{sym}$ [{q_unit}]")
    ax.set_title(f"{key} channel (s$_{sym}$ = {sym}$_c$ - {sym})", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9, loc="lower right")


def _gain_surface(fig, spec, rb: FuzzyRuleBase, ch: FuzzyChannel, key: str) -> None:
    sym, s_unit, q_unit, p_unit = _CHANNELS[key]
    (lo1, hi1), (lo2, hi2) = rb.inputs[0].universe, rb.inputs[1].universe
    n = 61
    a = np.linspace(lo1, hi1, n) * ch.s_scale
    p = np.linspace(lo2, hi2, n) * ch.s_scale * ch.sdot_scale
    A, P = np.meshgrid(a, p, indexing="ij")
    x = np.stack([A.ravel() / ch.s_scale, P.ravel() / (ch.s_scale * ch.sdot_scale)], axis=1)
    x = np.clip(x, [lo1, lo2], [hi1, hi2])
    y = mamdani_infer(rb, x)
    Q = gain_from_output(ch, y, tuple(rb.output.universe)).reshape(A.shape)
    ax = fig.add_subplot(spec, projection="3d")
    surf = ax.plot_surface(A, P, Q, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel(f"$|s_{sym}|$ [{s_unit}]", fontsize=10)
    ax.set_ylabel(f"$s_{sym}\\,\\dot s_{sym}$ [{p_unit}]", fontsize=10)
    ax.set_zlabel(f"$q_{sym}$ [{q_unit}]", fontsize=10)
    ax.set_title(f"{key} channel: $q_{sym}$ surface", fontsize=10)
    ax.tick_params(labelsize=8)
    # Few ticks on the floor's two axes, so that their labels do not meet at the corner.
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(4))
    cb = fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.12)
    cb.set_label(f"$q_{sym}$ [{q_unit}]", fontsize=10)


def _rule_matrix(ax, rb: FuzzyRuleBase) -> None:
    rows = [t.name for t in rb.inputs[0].terms]
    cols = [t.name for t in rb.inputs[1].terms]
    out = {t.name: k for k, t in enumerate(rb.output.terms)}
    M = np.full((len(rows), len(cols)), np.nan)
    text: dict[tuple[int, int], list[str]] = {}
    for rule in rb.rules:
        i, j = rows.index(rule.when[0]), cols.index(rule.when[1])
        M[i, j] = out[rule.then] if np.isnan(M[i, j]) else max(M[i, j], out[rule.then])
        text.setdefault((i, j), []).append(rule.then)
    im = ax.imshow(M, cmap="viridis", vmin=0, vmax=max(len(out) - 1, 1), aspect="auto")
    for (i, j), names in text.items():
        ax.text(j, i, ",".join(names), ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel(f"{rb.inputs[1].name} term [-]")
    ax.set_ylabel(f"{rb.inputs[0].name} term [-]")
    ax.set_title("rules: output term", fontsize=9)
    cb = ax.figure.colorbar(im, ax=ax, shrink=0.8)
    cb.set_label("output term index [-]", fontsize=8)


def plot_rule_base(
    config: FuzzyGainConfig,
    path: str | os.PathLike,
    disturbance_bounds: tuple[float, float] | None = None,
) -> Path:
    """Membership functions and control surface of the rule base (Eq. (16), Fig. 6).

    1 input: the terms of abs_s and of the output, and q_v(|s_v|), q_w(|s_w|) in
    physical units; 2 inputs: the terms of both inputs and of the output, the rule
    matrix, and the surfaces q_v(|s_v|, s_v s_v'), q_w(|s_w|, s_w s_w').

    Args:
        config: the fuzzy gain configuration.
        path: the image file to write (atomically).
        disturbance_bounds: optional (linear, angular) bounds drawn beside q_min.

    Returns:
        The path written.
    """
    rb = config.rule_base
    bounds = disturbance_bounds or (None, None)
    two = len(rb.inputs) == 2
    fig = Figure(figsize=(12, 8.5) if two else (11, 8), dpi=110, layout="constrained")
    fig.suptitle("Fuzzy switching gain q(t) of the speed loops (Eq. (16), Fig. 6)")
    if not two:
        axs = fig.subplots(2, 2)
        _plot_terms(axs[0, 0], rb.inputs[0], "abs_s = |s| / s_scale [-]", rb)
        axs[0, 0].set_title("input abs_s (label: term → output term of its rules)", fontsize=9)
        _plot_terms(
            axs[0, 1], rb.output, f"{rb.output.name} y [-] (q = q_min + (q_max - q_min) y)"
        )
        axs[0, 1].set_title(f"output {rb.output.name}", fontsize=9)
        _gain_curve(axs[1, 0], rb, config.linear, "linear", bounds[0])
        _gain_curve(axs[1, 1], rb, config.angular, "angular", bounds[1])
    else:
        top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.25])
        axs = top.subplots(1, 4)
        _plot_terms(axs[0], rb.inputs[0], "abs_s = |s| / s_scale [-]")
        _plot_terms(axs[1], rb.inputs[1], "s_sdot = s s' / (s_scale sdot_scale) [-]")
        _plot_terms(axs[2], rb.output, f"{rb.output.name} y [-]")
        for ax, var in zip(axs[:3], [*rb.inputs, rb.output], strict=True):
            ax.set_title(f"{'output' if var is rb.output else 'input'} {var.name}", fontsize=9)
        _rule_matrix(axs[3], rb)
        _gain_surface(bottom, 121, rb, config.linear, "linear")
        _gain_surface(bottom, 122, rb, config.angular, "angular")
    return save_figure(fig, path, tight=False)


def _history(
    ax, t: np.ndarray, Y: np.ndarray, labels: list[str], ylabel: str, colors=None
) -> None:
    if Y.shape[1] <= _MAX_LINES:
        for k in range(Y.shape[1]):
            ax.plot(
                t, Y[:, k], lw=0.9, label=labels[k], color=None if colors is None else colors[k]
            )
    else:
        lo, med, hi = np.percentile(Y, [5, 50, 95], axis=1)
        ax.fill_between(
            t, lo, hi, color=colours.BAND, alpha=0.4, label=f"5-95 % of {Y.shape[1]} robots"
        )
        ax.plot(t, med, color="k", lw=1, label="median")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def _gain_bounds(ax, ch: FuzzyChannel) -> None:
    """q_min and q_max as dashed lines, labelled at their right end (q_max above its
    line, q_min below it), with room for the labels: no legend box over the lines."""
    span = max(ch.q_max - ch.q_min, 1e-9)
    for value, name, where, dy in ((ch.q_max, "max", "bottom", 2), (ch.q_min, "min", "top", -2)):
        ax.axhline(value, color=colours.BOUND, ls="--", lw=1)
        ax.annotate(
            f"$q_{{{name}}}$ = {value:g}",
            xy=(1.0, value),
            xycoords=("axes fraction", "data"),
            xytext=(-4, dy),
            textcoords="offset points",
            ha="right",
            va=where,
            fontsize=11,
            color=colours.BOUND,
        )
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, ch.q_min - 0.12 * span), max(hi, ch.q_max + 0.12 * span))


def _mean_strengths(
    rb: FuzzyRuleBase, ch: FuzzyChannel, t: np.ndarray, S: np.ndarray
) -> tuple[np.ndarray, int]:
    """Mean firing strength per rule over the run, and the number of samples used."""
    sdot = None
    if len(rb.inputs) == 2:
        sdot = np.gradient(S, t, axis=0) if S.shape[0] >= 2 else np.zeros_like(S)
        sdot = sdot.ravel()
    s = S.ravel()
    stride = max(1, s.size // _MAX_SAMPLES)
    x = normalise_inputs(rb, ch, s[::stride], None if sdot is None else sdot[::stride])
    return rule_strengths(rb, x).mean(axis=0), x.shape[0]


def plot_gain_history(
    t: np.ndarray,
    s_v: np.ndarray,
    q_v: np.ndarray,
    s_w: np.ndarray,
    q_w: np.ndarray,
    config: FuzzyGainConfig,
    path: str | os.PathLike,
    robot_labels: list[str] | None = None,
    robot_colors: list | None = None,
) -> Path:
    """Scheduled gains q(t) beside the sliding variables, and which rules fired most.

    Args:
        t: sample times, shape (T,) [s].
        s_v, q_v: linear sliding variable [m/s] and its gain [m/s^2], shape (T, N).
        s_w, q_w: angular sliding variable [rad/s] and its gain [rad/s^2], shape (T, N).
        config: the fuzzy configuration the run used (for the rule firing strengths;
            s' for a 2-input base is the numerical derivative of s).
        path: the image file to write (atomically).
        robot_labels: legend names of the N robots (default f1..fN, the paper's
            detection points).
        robot_colors: a matplotlib colour per robot (`run` passes the colours of the
            trajectory figure and the replay, so f1 has one colour everywhere).

    Returns:
        The path written.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    arrays = [np.asarray(a, dtype=float).reshape(t.size, -1) for a in (s_v, q_v, s_w, q_w)]
    s_v, q_v, s_w, q_w = arrays
    n = s_v.shape[1]
    labels = robot_labels or [f"f{k + 1}" for k in range(n)]
    rb = config.rule_base
    fig = Figure(figsize=(12, 10), dpi=110)
    title = fig.suptitle("Fuzzy switching gains over the run (Eq. (16), Fig. 6)", va="top")
    axs = fig.subplots(3, 2)
    _history(axs[0, 0], t, s_v, labels, "$s_v = v_c - v$ [m/s]", robot_colors)
    axs[0, 0].set_title("linear sliding variable", fontsize=9)
    _history(axs[0, 1], t, q_v, labels, "$q_v$ [m/s$^2$]", robot_colors)
    axs[0, 1].set_title("linear switching gain", fontsize=9)
    _history(axs[1, 0], t, s_w, labels, r"$s_w = \omega_c - \omega$ [rad/s]", robot_colors)
    axs[1, 0].set_title("angular sliding variable", fontsize=9)
    _history(axs[1, 1], t, q_w, labels, r"$q_w$ [rad/s$^2$]", robot_colors)
    axs[1, 1].set_title("angular switching gain", fontsize=9)
    for ax, ch in ((axs[0, 1], config.linear), (axs[1, 1], config.angular)):
        _gain_bounds(ax, ch)
    # One legend of the robots for the four histories, beside them (none over the data).
    handles, names = axs[0, 0].get_legend_handles_labels()
    legend = fig.legend(
        handles,
        names,
        loc="upper left",
        borderaxespad=0.0,
        fontsize=8,
        title="robot",
        title_fontsize=8,
    )
    names = [_rule_label(rb, r) for r in range(len(rb.rules))]
    pos = np.arange(len(names))
    for ax, ch, S, key in (
        (axs[2, 0], config.linear, s_v, "linear"),
        (axs[2, 1], config.angular, s_w, "angular"),
    ):
        w, count = _mean_strengths(rb, ch, t, S)
        ax.bar(pos, w, color=colours.CURVE, label=f"{key} channel, mean over {count} samples")
        ax.set_xticks(pos, names, rotation=60, ha="right", fontsize=8)
        ax.set_xlabel("rule [-]")
        ax.set_ylabel("mean firing strength [-]")
        ax.set_title(f"{key} channel: which rules fired", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    # Fixed-size axes in one measuring pass (report/axes_grid.py), the title above them
    # and the robots' legend right of them: the figure is drawn once, when written.
    renderer = figure_renderer(fig)
    legend_width = legend.get_window_extent(renderer).width / fig.dpi
    title_height = title.get_window_extent(renderer).height / fig.dpi
    grid = place_axes_grid(
        fig,
        axs,
        _GAIN_AXES,
        gap=(_GAIN_GAP, _GAIN_GAP),
        top=title_height + _GAIN_GAP,
        right=legend_width + _GAIN_GAP,
    )
    width, height = grid["width"], grid["height"]
    title.set_y(1.0 - EDGE_PAD / height)
    legend.set_bbox_to_anchor(
        ((grid["right"] + _GAIN_GAP) / width, grid["top"] / height), transform=fig.transFigure
    )
    return save_figure(fig, path, tight=False)
