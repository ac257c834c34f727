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
    "history.png": "Objective of every trial (mean over the training seeds) and the best so "
    "far; failed and pruned trials are marked at the top.",
    "importances.png": "How much of the objective's variation each parameter explains "
    "(Optuna's PED-ANOVA importance over the complete trials).",
    "slices.png": "Objective against each parameter's value, one point per complete trial.",
    "pareto.png": "The first two objectives of every complete trial, the Pareto front and "
    "the selected trial (nearest the ideal point).",
}


def _save(fig, path: Path) -> None:
    from formation_drake.report.figure_file import save_figure

    save_figure(fig, path, dpi=110)


def _figure(*args, **kwargs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _auto_log(set_scale, values) -> None:
    """A log axis when the values are positive and span more than a factor of 30."""
    v = [x for x in values if x is not None and math.isfinite(x)]
    if v and min(v) > 0 and max(v) / min(v) > 30:
        set_scale("log")


def _objective_label(setup, k: int = 0) -> str:
    """``ave_c [m + m/s] (min)``: the unit of a single index, else "SI units"."""
    from formation_drake.metrics import DISPLAY

    o = setup.objectives[k]
    units = {f"mean.{d.name}": d.unit for d in DISPLAY}
    terms = o.expression.terms
    unit = units.get(terms[0][1], "SI units") if len(terms) == 1 else "SI units"
    return f"{o.text} [{unit}] ({'max' if o.maximize else 'min'})"


def history_figure(setup, study, path: Path) -> None:
    """Objective per trial, best so far, failed and pruned trials marked."""
    import optuna

    fig, ax = _figure(figsize=(7, 4))
    trials = study.get_trials(deepcopy=False)
    ok = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    xs = [t.number for t in ok]
    ys = [t.values[0] for t in ok]
    ax.plot(xs, ys, "o", color="tab:blue", label="complete trial")
    best, line = None, []
    sign = -1.0 if setup.objectives[0].maximize else 1.0
    for y in ys:
        best = y if best is None or sign * y < sign * best else best
        line.append(best)
    if xs:
        ax.step(xs, line, where="post", color="tab:red", label="best so far")
    top = max(ys) if ys else 1.0
    for state, marker, label in (
        (optuna.trial.TrialState.PRUNED, "v", "pruned (unsafe or constraint)"),
        (optuna.trial.TrialState.FAIL, "x", "failed (run failed or interrupted)"),
    ):
        # Combinations the block refused ran nothing: not marked.
        bad = [t.number for t in trials if t.state == state and not t.user_attrs.get("invalid")]
        if bad:
            ax.plot(bad, [top] * len(bad), marker, color="tab:gray", label=label)
    _auto_log(ax.set_yscale, ys)
    ax.set_xlabel("trial number [-]")
    ax.set_ylabel(_objective_label(setup))
    ax.set_title(f"{setup.name} on {Path(setup.scenario).stem}: optimization history")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)
    _close(fig)


def importance_figure(setup, study, path: Path) -> bool:
    """Parameter importances; False (no figure) with fewer than two complete trials."""
    import optuna

    ok = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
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
    fig, ax = _figure(figsize=(7, 0.5 + 0.4 * max(1, len(imp))))
    names = list(imp)[::-1]
    ax.barh(names, [imp[n] for n in names], color="tab:blue", label=setup.objectives[0].text)
    ax.set_xlabel("importance [share of 1]")
    ax.set_ylabel("parameter")
    ax.set_title("parameter importances")
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, path)
    _close(fig)
    return True


def slices_figure(setup, study, path: Path, best=None) -> bool:
    """One panel per parameter: the objective against its value (complete trials)."""
    ok = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if not ok:
        return False
    n = len(setup.parameters)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = _figure(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for k, p in enumerate(setup.parameters):
        ax = axes[k // cols][k % cols]
        xs = [t.params[p.path] for t in ok]
        ys = [t.values[0] for t in ok]
        ax.scatter(xs, ys, c=[t.number for t in ok], cmap="viridis", s=18, label="trial")
        if best is not None:
            ax.plot([best.params[p.path]], [best.values[0]], "r*", markersize=12, label="selected")
        if p.range.log:
            from matplotlib.ticker import NullFormatter

            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # labelled minor ticks overlap
        _auto_log(ax.set_yscale, ys)
        ax.set_xlabel(f"{p.path} [block units]")
        ax.set_ylabel(setup.objectives[0].text)
        ax.legend(loc="best", fontsize=7)
        ax.grid(alpha=0.3)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    fig.suptitle(f"{setup.name}: objective against each parameter (colour: trial number)")
    fig.tight_layout()
    _save(fig, path)
    _close(fig)
    return True


def pareto_figure(setup, study, path: Path, best=None) -> bool:
    """The first two objectives of every complete trial and the Pareto front."""
    from formation_drake.tuning import pareto_front

    ok = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if len(setup.objectives) < 2 or not ok:
        return False
    pts = [t.values[:2] for t in ok]
    front = sorted(pareto_front(pts, [o.maximize for o in setup.objectives[:2]]))
    fig, ax = _figure(figsize=(6.5, 4.5))
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", color="tab:gray", label="trial")
    fp = sorted((pts[i] for i in front), key=lambda p: p[0])
    if best is not None:
        ax.plot([best.values[0]], [best.values[1]], "r*", markersize=16, label="selected")
    ax.plot(
        [p[0] for p in fp],
        [p[1] for p in fp],
        "o-",
        color="tab:blue",
        label=f"Pareto front ({len(fp)} trial{'s' if len(fp) != 1 else ''})",
    )
    _auto_log(ax.set_xscale, [p[0] for p in pts])
    _auto_log(ax.set_yscale, [p[1] for p in pts])
    ax.set_xlabel(_objective_label(setup, 0))
    ax.set_ylabel(_objective_label(setup, 1))
    ax.set_title(f"{setup.name} on {Path(setup.scenario).stem}: Pareto front")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)
    _close(fig)
    return True


def write_tuning_figures(setup, study, out: Path, best) -> list[str]:
    """Every figure that the study has data for; returns their file names."""
    names = []
    if study.get_trials(deepcopy=False):
        history_figure(setup, study, out / "history.png")
        names.append("history.png")
    if importance_figure(setup, study, out / "importances.png"):
        names.append("importances.png")
    if slices_figure(setup, study, out / "slices.png", best):
        names.append("slices.png")
    if pareto_figure(setup, study, out / "pareto.png", best):
        names.append("pareto.png")
    return names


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


def write_tuning_page(
    setup, study, out: Path, best, held, figures: list[str], best_spec: str = ""
) -> Path:
    """index.html of the study: settings, selected parameters, held-out table, figures.

    `best_spec` is the selected block spec as written to best.yaml (the study renders it).
    """
    counts: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        key = "REFUSED" if t.user_attrs.get("invalid") else t.state.name
        counts[key] = counts.get(key, 0) + 1
    seeds = setup.train_seeds
    facts = [
        ("scenario", setup.scenario),
        ("block", setup.name),
        ("objectives", ", ".join(o.text for o in setup.objectives)),
        ("constraints", ", ".join(c.text for c in setup.constraints) or "none"),
        ("training seeds", f"{seeds[0]}..{seeds[-1]}"),
        ("held-out seeds", f"{setup.test_seeds[0]}..{setup.test_seeds[-1]}"),
        ("simulated time", f"{setup.duration:g} s" if setup.duration else "the scenario's"),
        ("overrides", ", ".join(f"{k}={v}" for k, v in setup.overrides) or "none"),
        ("trials", ", ".join(f"{v} {k.lower()}" for k, v in sorted(counts.items()))),
        ("command", setup.command),
    ]
    sections = [Section("Study", facts_html(facts), "study")]
    if best is not None:
        defaults = setup.default_values()
        rows = [
            [p.path, best.params[p.path], defaults.get(p.path), _range_text(p)]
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
    if figures:
        sections.append(Section("Figures", figures_html(out, figures, CAPTIONS), "figures"))
    links = ["best.yaml", "trials.csv", "tune.json", "runs.csv", "study.db"]
    sections.append(Section("Files", links_html(out, links), "files"))
    title = f"tune {Path(setup.scenario).stem}: {setup.name}"
    return _write_page(out, title, sections)


def _range_text(p) -> str:
    r = p.range
    if r.choices:
        return "choices " + ", ".join(map(str, r.choices))
    scale = "log" if r.log else "linear"
    kind = "integer" if r.integer else "float"
    return f"[{r.low:g}, {r.high:g}] {scale} {kind}"
