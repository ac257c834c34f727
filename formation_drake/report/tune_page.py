"""The figures and the page of a `tune` study: history, importances, slices, Pareto front.

Drawn with matplotlib (Agg) from the study's trials, so that they need no browser and
no plotting extra: the optimization history (every trial, failed and pruned ones marked,
and the best so far), the parameter importances (Optuna's default evaluator, PED-ANOVA),
one slice per parameter (objective against the parameter's value) and, with two or more
objectives, the Pareto front of the first two with the selected trial marked.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

from formation_drake.report.page import Section, esc, facts_html, figures_html, links_html
from formation_drake.report.page import write_page as _write_page

CAPTIONS = {
    "history.png": "Objective of every trial (mean over the training seeds), the best so "
    "far and the selected trial (black star); failed and pruned trials are marked at the "
    "top.",
    "importances.png": "How much of the objective's variation each parameter explains "
    "(Optuna's PED-ANOVA importance over the complete trials).",
    "slices.png": "Objective against each parameter's value, one point per complete trial, "
    "coloured by trial number (colour bar); the black star is the selected trial.",
    "pareto.png": "The first two objectives of every complete trial, the Pareto front and "
    "the selected trial (black star: nearest the ideal point).",
}
# Figures' font sizes [pt] (matplotlib's default 10 for the rest): at the figures' dpi
# and the page's width every text is at least 9 px high (docs/tuning.md, "Outputs").
FONT_SIZE = 10.0
LEGEND_SIZE = 9.0
DPI = 110
# The colour map of the trial number in slices.png: not the robots' map (colours.py).
TRIAL_COLORMAP = "cividis"
# Importances from fewer complete trials than this many per parameter carry a caveat.
TRIALS_PER_PARAMETER = 5


def _save(fig, path: Path) -> None:
    from formation_drake.report.figure_file import save_figure

    save_figure(fig, path, dpi=DPI)


def _figure(*args, **kwargs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _selected_mark(ax, x: float, y: float, size: float = 14) -> None:
    """The selected trial: a black star with a white edge (colours.HIGHLIGHT), a colour
    no robot uses."""
    from formation_drake import colours

    ax.plot(
        [x],
        [y],
        "*",
        color=colours.HIGHLIGHT,
        markeredgecolor=colours.HIGHLIGHT_EDGE,
        markeredgewidth=0.8,
        markersize=size,
        label="selected",
        zorder=5,
    )


def _auto_log(axis, values) -> None:
    """A log axis (`_log_ticks`) when the values are positive and span more than a factor
    of 30."""
    v = [x for x in values if x is not None and math.isfinite(x)]
    if v and min(v) > 0 and max(v) / min(v) > 30:
        _log_ticks(axis, v)


def _objective_label(setup, k: int = 0) -> str:
    """``ave_c [m + m/s] (min)``: the unit of a single index, else "SI units"."""
    from formation_drake.evaluation.metrics import DISPLAY

    o = setup.objectives[k]
    units = {f"mean.{d.name}": d.unit for d in DISPLAY}
    terms = o.expression.terms
    unit = units.get(terms[0][1], "SI units") if len(terms) == 1 else "SI units"
    return f"{o.text} [{unit}] ({'max' if o.maximize else 'min'})"


def _evaluated(study) -> list:
    """The complete trials that ran (not a repeat of an earlier trial's parameters)."""
    from formation_drake.tuning.search_space import complete_trials

    return complete_trials(study)


def history_figure(setup, study, path: Path, best=None) -> None:
    """Objective per trial, best so far, the selection; failed and pruned trials marked."""
    import optuna

    from formation_drake import colours

    fig, ax = _figure(figsize=(7, 4))
    trials = study.get_trials(deepcopy=False)
    ok = _evaluated(study)
    xs = [t.number for t in ok]
    ys = [t.values[0] for t in ok]
    ax.plot(xs, ys, "o", color=colours.CURVE, label="complete trial")
    best_y, line = None, []
    sign = -1.0 if setup.objectives[0].maximize else 1.0
    for y in ys:
        best_y = y if best_y is None or sign * y < sign * best_y else best_y
        line.append(best_y)
    if xs:
        ax.step(xs, line, where="post", color=colours.BOUND, label="best so far")
    if best is not None:
        _selected_mark(ax, best.number, best.values[0])
    top = max(ys) if ys else 1.0
    for state, marker, label in (
        (optuna.trial.TrialState.PRUNED, "v", "pruned (unsafe or constraint)"),
        (optuna.trial.TrialState.FAIL, "x", "failed (run failed or interrupted)"),
    ):
        # Combinations the block refused and repeated parameter sets ran nothing.
        bad = [
            t.number
            for t in trials
            if t.state == state
            and not t.user_attrs.get("invalid")
            and t.user_attrs.get("duplicate_of") is None
        ]
        if bad:
            ax.plot(bad, [top] * len(bad), marker, color=colours.BAND, label=label)
    _auto_log(ax.yaxis, ys)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial number [-]")
    ax.set_ylabel(_objective_label(setup))
    ax.set_title(f"{setup.name} on {Path(setup.scenario).stem}: optimization history")
    ax.legend(loc="best", fontsize=LEGEND_SIZE)
    ax.grid(alpha=0.3)
    _save(fig, path)
    _close(fig)


def importance_counts(setup, study) -> tuple[int, int]:
    """(complete trials, searched parameters) behind the importances."""
    return len(_evaluated(study)), len(setup.parameters)


def importance_caveat(setup, study) -> str:
    """A warning when the importances rest on few trials for the parameters ("" if not)."""
    done, params = importance_counts(setup, study)
    if done >= TRIALS_PER_PARAMETER * params:
        return ""
    return (
        f"only {done} complete trial{'s' if done != 1 else ''} for {params} parameter"
        f"{'s' if params != 1 else ''} (fewer than {TRIALS_PER_PARAMETER} per parameter): "
        "the importances are mostly noise; run more trials before reading them"
    )


def importance_figure(setup, study, path: Path) -> bool:
    """Parameter importances; False (no figure) with fewer than two complete trials."""
    import optuna

    from formation_drake import colours

    ok = _evaluated(study)
    if len(ok) < 2 or len(setup.parameters) < 1:
        return False
    sign = -1.0 if setup.objectives[0].maximize else 1.0
    try:
        with warnings.catch_warnings():
            # PED-ANOVA notes that it ranks for low targets: the sign above sees to that.
            warnings.filterwarnings("ignore", message="PedAnovaImportanceEvaluator")
            imp = optuna.importance.get_param_importances(
                study,
                target=lambda t: sign * t.values[0],
                params=[p.path for p in setup.parameters],
            )
    except (RuntimeError, ValueError, ZeroDivisionError):
        return False
    done, params = importance_counts(setup, study)
    fig, ax = _figure(figsize=(7, 1.2 + 0.4 * max(1, len(imp))))
    names = list(imp)[::-1]
    ax.barh(names, [imp[n] for n in names], color=colours.CURVE)
    ax.set_xlabel(f"importance for {setup.objectives[0].text} [share of 1]")
    ax.set_ylabel("parameter")
    ax.set_title(f"parameter importances ({done} complete trials, {params} parameters)")
    _save(fig, path)
    _close(fig)
    return True


def slices_figure(setup, study, path: Path, best=None) -> bool:
    """One panel per parameter: the objective against its value (complete trials),
    coloured by trial number with a colour bar."""
    from matplotlib.colors import Normalize

    ok = _evaluated(study)
    if not ok:
        return False
    n = len(setup.parameters)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = _figure(
        rows,
        cols,
        figsize=(4.2 * cols + 1.0, 3.2 * rows + 0.6),
        squeeze=False,
        layout="constrained",
    )
    numbers = [t.number for t in ok]
    norm = Normalize(vmin=min(numbers), vmax=max(max(numbers), min(numbers) + 1))
    points = None
    for k, p in enumerate(setup.parameters):
        ax = axes[k // cols][k % cols]
        xs = [t.params[p.path] for t in ok]
        ys = [t.values[0] for t in ok]
        points = ax.scatter(xs, ys, c=numbers, cmap=TRIAL_COLORMAP, norm=norm, s=22)
        if best is not None:
            _selected_mark(ax, best.params[p.path], best.values[0])
        if p.range.log:
            _log_ticks(ax.xaxis, xs)
        _auto_log(ax.yaxis, ys)
        ax.set_xlabel(f"{p.path} [block units]")
        ax.set_ylabel(setup.objectives[0].text)
        ax.grid(alpha=0.3)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    bar = fig.colorbar(points, ax=axes.ravel().tolist(), shrink=min(1.0, 0.9 / rows + 0.1))
    from matplotlib.ticker import MaxNLocator

    bar.locator = MaxNLocator(integer=True)
    bar.update_ticks()
    bar.set_label("trial number [-]")
    fig.suptitle(
        f"{setup.name}: objective against each parameter (black star: selected)",
        fontsize=FONT_SIZE + 1,
    )
    _save(fig, path)
    _close(fig)
    return True


def _log_ticks(axis, values) -> None:
    """A log scale on `axis` with labelled ticks at 1, 2, 5 x 10^k when the values span
    at most two decades (at 10^k beyond) and unlabelled minor ticks, so that every panel
    has labels and none overlap."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    if axis is axis.axes.xaxis:
        axis.axes.set_xscale("log")
    else:
        axis.axes.set_yscale("log")
    v = [x for x in values if isinstance(x, int | float) and x > 0]
    decades = math.log10(max(v) / min(v)) if v else 0.0
    subs = (1.0, 2.0, 5.0) if decades <= 2 else (1.0,)
    axis.set_major_locator(LogLocator(base=10.0, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    axis.set_minor_formatter(NullFormatter())


def pareto_figure(setup, study, path: Path, best=None) -> bool:
    """The first two objectives of every complete trial and the Pareto front."""
    from formation_drake import colours
    from formation_drake.tuning.search_space import pareto_front

    ok = _evaluated(study)
    if len(setup.objectives) < 2 or not ok:
        return False
    pts = [t.values[:2] for t in ok]
    front = sorted(pareto_front(pts, [o.maximize for o in setup.objectives[:2]]))
    fig, ax = _figure(figsize=(6.5, 4.5))
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", color=colours.BAND, label="trial")
    fp = sorted((pts[i] for i in front), key=lambda p: p[0])
    ax.plot(
        [p[0] for p in fp],
        [p[1] for p in fp],
        "o-",
        color=colours.CURVE,
        label=f"Pareto front ({len(fp)} trial{'s' if len(fp) != 1 else ''})",
    )
    if best is not None:
        _selected_mark(ax, best.values[0], best.values[1], size=18)
    _auto_log(ax.xaxis, [p[0] for p in pts])
    _auto_log(ax.yaxis, [p[1] for p in pts])
    ax.set_xlabel(_objective_label(setup, 0))
    ax.set_ylabel(_objective_label(setup, 1))
    ax.set_title(f"{setup.name} on {Path(setup.scenario).stem}: Pareto front")
    ax.legend(loc="best", fontsize=LEGEND_SIZE)
    ax.grid(alpha=0.3)
    _save(fig, path)
    _close(fig)
    return True


def main_figure(setup) -> str:
    """The figure the page opens with: the Pareto front for two or more objectives,
    else the optimization history."""
    return "pareto.png" if len(setup.objectives) >= 2 else "history.png"


def write_tuning_figures(setup, study, out: Path, best) -> list[str]:
    """Every figure that the study has data for, the main one (`main_figure`) first;
    returns their file names."""
    names = []
    if study.get_trials(deepcopy=False):
        history_figure(setup, study, out / "history.png", best)
        names.append("history.png")
    if importance_figure(setup, study, out / "importances.png"):
        names.append("importances.png")
    if slices_figure(setup, study, out / "slices.png", best):
        names.append("slices.png")
    if pareto_figure(setup, study, out / "pareto.png", best):
        names.append("pareto.png")
    main = main_figure(setup)
    return sorted(names, key=lambda n: n != main)


def _cell(x: object) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return "n/a" if not math.isfinite(x) else f"{x:.6g}"
    return esc(x)


def _table(header: list[str], rows: list[list[object]]) -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


# Rows of the page's table of trials that are not complete (all of them: trials.csv).
MAX_REASON_ROWS = 40


def selection_text(setup, study, best) -> str:
    """One sentence on the selection: which trial, of how many, and whether it is the
    block's defaults."""
    from formation_drake.tuning.search_space import counted, is_default_selection, trial_counts

    counts = trial_counts(study)
    ran = sum(counted(t) for t in study.get_trials(deepcopy=False))
    tally = ", ".join(f"{v} {k.lower()}" for k, v in sorted(counts.items()))
    if best is None:
        return f"No trial completed ({tally}): nothing is selected; the reasons are below."
    text = f"Selected: trial {best.number}; {ran} trials ran ({tally})"
    if is_default_selection(setup, best):
        return (
            text + ": these are the block's defaults. No trial beat them on the training "
            "seeds, so tuning changed nothing."
        )
    return text + "."


def condition_warnings(setup, best) -> list[str]:
    """One line per stability condition the selection breaks (docs/tuning.md)."""
    from formation_drake.tuning.search_space import broken_conditions

    if best is None:
        return []
    return [
        f"The selection breaks a stability condition: {c.path} = {_cell(v)} does not "
        f"exceed the {c.channel} channel's disturbance bound {c.bound:.4g} {c.unit} "
        f'(docs/fuzzy_gain.md, "Why q_min and q_max"), so sliding is not guaranteed; '
        "only a --space range reaching below the bound, or a --set of it, puts it there."
        for c, v in broken_conditions(setup, best)
    ]


def reasons_html(study) -> str:
    """The trials that are not complete, with why: pruned, failed, refused, repeated."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        if t.state.name == "COMPLETE" and t.user_attrs.get("duplicate_of") is None:
            continue
        state = t.state.name
        if t.user_attrs.get("invalid"):
            state = "REFUSED (no run)"
        elif t.user_attrs.get("duplicate_of") is not None:
            state = f"REPEATED ({t.state.name.lower()}, no run)"
        elif t.user_attrs.get("interrupted"):
            state = "FAIL (interrupted)"
        rows.append([t.number, state, t.user_attrs.get("reason", "") or "n/a"])
    if not rows:
        return "<p>Every trial completed.</p>"
    shown = rows[:MAX_REASON_ROWS]
    more = len(rows) - len(shown)
    note = f"<p>{more} more in trials.csv.</p>" if more else ""
    left = ' style="text-align: left"'  # text columns read from the left
    body = "".join(
        f"<tr><td>{n}</td><td{left}>{esc(state)}</td><td{left}>{esc(why)}</td></tr>"
        for n, state, why in shown
    )
    head = f"<tr><th>trial</th><th{left}>state</th><th{left}>reason</th></tr>"
    return f"<table>{head}{body}</table>{note}"


def write_tuning_page(
    setup, study, out: Path, best, held, figures: list[str], best_spec: str = ""
) -> Path:
    """index.html of the study: the main figure first (the Pareto front for two or more
    objectives, else the history), the selection (and whether it is the defaults or
    breaks a stability condition), the selected parameters, the held-out table, the
    other figures (the trial counts behind the importances), why trials are not
    complete, the settings.

    `best_spec` is the selected block spec as written to best.yaml (the study renders it).
    """
    from formation_drake.tuning.search_space import trial_counts

    counts = trial_counts(study)
    seeds = setup.train_seeds
    facts = [
        ("scenario", setup.scenario),
        ("block", setup.name),
        ("objectives", ", ".join(o.text for o in setup.objectives)),
        ("constraints", ", ".join(c.text for c in setup.constraints) or "none"),
        ("stability conditions", "; ".join(c.text() for c in setup.conditions) or "none"),
        ("training seeds", f"{seeds[0]}..{seeds[-1]}"),
        ("held-out seeds", f"{setup.test_seeds[0]}..{setup.test_seeds[-1]}"),
        ("simulated time", f"{setup.duration:g} s" if setup.duration else "the scenario's"),
        ("overrides", ", ".join(f"{k}={v}" for k, v in setup.overrides) or "none"),
        ("trials", ", ".join(f"{v} {k.lower()}" for k, v in sorted(counts.items()))),
        ("command", setup.command),
    ]
    captions = dict(CAPTIONS)
    done, params = importance_counts(setup, study)
    caveat = importance_caveat(setup, study)
    captions["importances.png"] = (
        f"{CAPTIONS['importances.png']} From {done} complete trials over {params} "
        f"parameters." + (f" Caveat: {caveat}." if caveat else "")
    )
    main = main_figure(setup)
    first = [n for n in figures if n == main]
    rest = [n for n in figures if n != main]
    warnings_html = "".join(
        f'<div class="verdict"><p>{esc(w)}</p></div>' for w in condition_warnings(setup, best)
    )
    first_body = warnings_html
    if first:
        first_body += f'<div class="first">{figures_html(out, first, captions)}</div>'
    title_of = {"pareto.png": "Pareto front", "history.png": "Optimization history"}
    sections = [Section(title_of.get(main, "Result"), first_body, "result")]
    if best is not None:
        defaults = setup.default_values()
        rows = [
            [p.path, best.params[p.path], defaults.get(p.path), _range_text(p, setup.conditions)]
            for p in setup.parameters
        ]
        body = _table(["parameter", "selected", "default", "searched"], rows)
        body += f"<p>Selected trial {best.number}; block spec (best.yaml):</p>"
        body += f"<pre>{esc(best_spec)}</pre>"
        sections.append(Section("Selected parameters", body, "best"))
    if held is not None:
        header = ["seed"]
        for o in setup.objectives:
            header += [f"{o.text} tuned", f"{o.text} defaults"]
        rows = []
        for s, t, d in zip(held.seeds, held.tuned, held.default, strict=True):
            row: list[object] = [s]
            for k in range(len(setup.objectives)):
                row += [t[k], d[k]]
            rows.append(row)
        mean_row: list[object] = ["mean"]
        for k in range(len(setup.objectives)):
            mean_row += [held.mean("tuned", k), held.mean("default", k)]
        rows.append(mean_row)
        body = (
            "<p>The selected parameters and the block's defaults on the held-out seeds, "
            "which selection never saw: the reported numbers.</p>" + _table(header, rows)
        )
        sections.append(Section("Held-out seeds", body, "held-out"))
    if rest:
        sections.append(Section("More figures", figures_html(out, rest, captions), "figures"))
    sections.append(Section("Trials that did not complete", reasons_html(study), "reasons"))
    sections.append(Section("Study", facts_html(facts), "study"))
    links = ["best.yaml", "trials.csv", "tune.json", "runs.csv", "study.db"]
    sections.append(Section("Files", links_html(out, links), "files"))
    title = f"tune {Path(setup.scenario).stem}: {setup.name}"
    return _write_page(out, title, sections, subtitle=selection_text(setup, study, best))


def _range_text(p, conditions=()) -> str:
    r = p.range
    if r.choices:
        return "choices " + ", ".join(map(str, r.choices))
    scale = "log" if r.log else "linear"
    kind = "integer" if r.integer else "float"
    text = f"[{r.low:g}, {r.high:g}] {scale} {kind}"
    for c in conditions:
        if c.path != p.path:
            continue
        if r.low == math.nextafter(c.bound, math.inf):
            text = f"({c.bound:.4g}, {r.high:g}] {scale} {kind}"
        side = "above" if r.low > c.bound else "reaching below"
        text += f"; {side} the {c.channel} disturbance bound {c.bound:.4g} {c.unit}"
    return text
