"""Tuning as a user meets it: short-form ranges, compare --space, repeated parameter sets,
a duration shorter than initialization, stability conditions, the tune page and its
figures (docs/tuning.md)."""

import json
import math
import re
from pathlib import Path

import optuna
import pytest

from formation_drake.blocks import block, block_info
from formation_drake.cli import tune
from formation_drake.cli.compare import main as compare_main
from formation_drake.errors import UserError
from formation_drake.tuning import optuna_study as tuner
from formation_drake.tuning.search_space import declared_space

ROOT = Path(__file__).resolve().parents[1]
KANAYAMA = str(ROOT / "examples" / "kanayama.py")
# The paper's 3-robot line without the allocation phase: runs that track from t = 0.
SETS = [
    "--set",
    "allocation.enabled=false",
    "--set",
    "initial.poses=[]",
    "--set",
    "randomization.start_jitter=[0.05,0.05,0.02]",
]
# The paper's robot (docs/fuzzy_gain.md): m_e = 20 + 2 * 0.1 / 0.1^2 = 40 kg, so the
# linear bound is 2 / (0.1 * 40) = 0.5 m/s^2; I_e = 0.162 + 2 * 0.1 * 0.135^2 / 0.1^2 =
# 0.5265 kg m^2, so the angular bound is (0.135 / 0.1) * 2 / 0.5265 rad/s^2.
LINEAR_BOUND = 2.0 / (0.1 * 40.0)
ANGULAR_BOUND = 1.35 * 2.0 / 0.5265


def _error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _setup(controller, *extra, space=None):
    argv = ["triangle_line", "--controller", controller, "--workers", "0", *SETS, *extra]
    if space is not None:
        argv += ["--space", str(space)]
    return tune.prepare(tune.build_parser().parse_args(argv))


def _param(setup, path):
    (p,) = [p for p in setup.parameters if p.path == path]
    return p


# ------------------------------------------------------------------ short-form ranges


def test_a_short_form_block_declares_ranges_as_tuples():
    @block("speed_loops", params={"kp": (2.0, 0.1, 10.0), "ki": (5, 0.5, 50, "log"), "kd": 1.0})
    def demo(ctx):
        raise NotImplementedError

    info = block_info(demo)
    assert info.params == {"kp": 2.0, "ki": 5.0, "kd": 1.0}  # the defaults, as before
    space = {p.path: p for p in declared_space(info.config)}
    assert set(space) == {"kp", "ki"}  # kd gives a default only: not searched
    assert (space["kp"].range.low, space["kp"].range.high, space["kp"].range.log) == (
        0.1,
        10.0,
        False,
    )
    assert (space["ki"].range.low, space["ki"].range.high, space["ki"].range.log) == (
        0.5,
        50.0,
        True,
    )
    assert space["kp"].default == 2.0 and space["ki"].default == 5.0


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ((2.0, 5.0, 1.0), "block parameter 'kp': SearchRange: low 5.0 must be below high 1.0"),
        ((2.0, 0.1), "block parameter 'kp': expected a number or (default, low, high[, 'log'])"),
        ((2.0, 0.1, 1.0, "cubic"), "block parameter 'kp': expected a number or (default"),
        ((2.0, 0.0, 1.0, "log"), "block parameter 'kp': SearchRange: a log range needs low > 0"),
        ("2.0", "block parameter 'kp': expected a number or (default, low, high[, 'log'])"),
    ],
)
def test_a_bad_short_form_range_names_the_parameter(value, message):
    with pytest.raises(ValueError) as e:
        block("controller", params={"kp": value})(lambda ctx: None)
    assert str(e.value).startswith(message)


def _pi_with_ranges(tmp_path) -> Path:
    """examples/pi_speed_loops.py with its gains declared as short-form ranges."""
    text = (ROOT / "examples" / "pi_speed_loops.py").read_text()
    old = 'params={"kp_v": 40.0, "ki_v": 200.0, "kp_w": 4.0, "ki_w": 20.0}'
    assert old in text
    new = 'params={"kp_v": (40.0, 4.0, 400.0, "log"), "ki_v": 200.0, "kp_w": 4.0, "ki_w": 20.0}'
    path = tmp_path / "pi_ranges.py"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.slow
def test_compare_tunes_a_short_form_block_and_reads_each_items_space(tmp_path):
    pi = _pi_with_ranges(tmp_path)
    space = tmp_path / "space.yaml"
    space.write_text("fsmc:\n  loop_gains[1]: {low: 5, high: 20}\n")  # pi: not named
    out = tmp_path / "ab"
    argv = ["triangle_line", "--controllers", "fsmc", str(pi), "--tune-budget", "1"]
    argv += ["--tune-seeds", "1", "--seeds", "1", "--duration", "1", "--workers", "0"]
    argv += ["--space", str(space), "--no-progress", "--out", str(out), *SETS]
    # One-second runs fail their verdict (exit 3); the studies are what is checked here.
    assert compare_main([*argv, "--allow-failures"]) == 0
    info = json.loads((out / "compare.json").read_text())
    assert set(info["tuned"]) == {"fsmc", "pi"}
    assert list(info["tuned"]["pi"]["params"]) == ["kp_v"]  # the declared range only
    studies = {}
    for label in ("fsmc", "pi"):
        storage = f"sqlite:///{out / f'tune-{label}' / 'study.db'}"
        (summary,) = optuna.get_all_study_summaries(storage)
        studies[label] = optuna.load_study(study_name=summary.study_name, storage=storage)
    kp_v = studies["pi"].trials[0].distributions["kp_v"]
    assert (kp_v.low, kp_v.high, kp_v.log) == (4.0, 400.0, True)
    c2 = studies["fsmc"].trials[0].distributions["loop_gains[1]"]  # from the file
    assert (c2.low, c2.high) == (5.0, 20.0)
    assert studies["fsmc"].trials[0].distributions["loop_gains[0]"].low == 1.0  # declared


def _compare_argv(tmp_path, *controllers, extra=()):
    argv = ["triangle_line", "--controllers", *controllers, "--tune-budget", "1"]
    argv += ["--tune-seeds", "1", "--seeds", "1", "--duration", "1", "--workers", "0"]
    return [*argv, "--no-progress", "--out", str(tmp_path / "ab"), *SETS, *extra]


_PLAIN_BLOCK = '''
"""A block whose parameter declares no search range."""
from formation_drake.blocks import block

@block("controller", name="plain", params={"gain": 1.0})
def plain(ctx):
    raise NotImplementedError
'''


def test_compare_names_only_options_it_has(tmp_path, capsys):
    # examples/pi_speed_loops.py: a short-form block that declares no range.
    pi = str(ROOT / "examples" / "pi_speed_loops.py")
    assert compare_main(_compare_argv(tmp_path, "fsmc", pi)) == 2
    line = _error_line(capsys)
    assert line.startswith("error: --controllers: block 'pi' declares no search range")
    assert "params={'kp_v': (default, low, high)}" in line
    assert "--space FILE.yaml under its label 'pi'" in line
    assert not re.search(r"--controller\b(?!s)", line)  # compare has --controllers only
    assert not (tmp_path / "ab").exists()


def test_compare_space_keys_are_labels(tmp_path, capsys):
    space = tmp_path / "space.yaml"
    space.write_text("fsmcc:\n  loop_gains: {low: 2, high: 50}\n")
    argv = _compare_argv(tmp_path, "fsmc", "smc", extra=["--space", str(space)])
    assert compare_main(argv) == 2
    assert _error_line(capsys) == (
        f"error: --space {space}: fsmcc: not a label of --controllers (did you mean "
        "'fsmc'?) (labels: fsmc, smc); the file maps each label to its space"
    )
    space.write_text("smc:\n  constant_gainn: [1, 5]\n")
    assert compare_main(argv) == 2
    assert _error_line(capsys).startswith(
        f"error: --space {space}: smc: constant_gainn: block 'smc' has no such parameter "
        "(did you mean 'constant_gain[1]'?)"
    )
    i = argv.index("--tune-budget")
    no_budget = argv[:i] + argv[i + 2 :]
    assert compare_main(no_budget) == 2
    assert _error_line(capsys) == (
        "error: --space: searches the studies of --tune-budget; give --tune-budget T"
    )
    assert not (tmp_path / "ab").exists()


# --------------------------------------------------------------- repeated parameters


def _evaluator(objective, calls):
    """A stand-in for the batch of runs: one ok row per spec with `objective(spec)`."""

    def evaluate(specs):
        calls.append(len(specs))
        rows = []
        for s in specs:
            values = objective(s)
            row = {"run_id": s.run_id, "seed": s.seed, "status": "ok", "safety.violation": 0}
            row.update(values)
            rows.append(row)
        return rows

    return evaluate


def test_a_repeated_parameter_set_reuses_its_result_without_a_run_or_budget(tmp_path, monkeypatch):
    space = tmp_path / "space.yaml"
    # Three values of k_x (the default 3.0 among them), nothing else searched.
    others = ("k_y", "k_theta", "kp_v", "ki_v", "kp_w", "ki_w")
    space.write_text(
        "k_x: {choices: [1.0, 2.0, 3.0]}\n" + "".join(f"{k}: false\n" for k in others)
    )
    setup = _setup(KANAYAMA, space=space)
    study, _ = tuner.open_study(setup, f"sqlite:///{tmp_path / 'study.db'}", 0, 6)
    calls = []
    evaluate = _evaluator(lambda s: {"mean.ave_c": float(s.controller.params["k_x"])}, calls)
    monkeypatch.setattr(tuner, "MAX_REPEATED", 15, raising=False)
    ran = tuner.optimize(setup, study, 6, evaluate, progress=False)
    # Only three distinct sets exist: each runs once, then the sampler only repeats.
    assert ran == 3 and len(calls) == 3
    trials = study.get_trials(deepcopy=False)
    assert sum(tuner.counted(t) for t in trials) == 3
    repeats = [t for t in trials if t.user_attrs.get("duplicate_of") is not None]
    # MAX_REPEATED in a row, then the study ended.
    assert all(t.user_attrs.get("duplicate_of") is not None for t in trials[-15:])
    assert len(trials) == 3 + len(repeats)
    by_number = {t.number: t for t in trials}
    for t in repeats:
        earlier = by_number[t.user_attrs["duplicate_of"]]
        assert t.params == earlier.params and t.values == earlier.values
        assert earlier.user_attrs.get("duplicate_of") is None
    rows = tuner.trial_rows(setup, study)
    assert [r["duplicate_of"] for r in rows if r["duplicate_of"] is not None] == [
        t.user_attrs["duplicate_of"] for t in repeats
    ]
    assert tuner.trial_counts(study) == {"COMPLETE": 3, "REPEATED": len(repeats)}
    # Each evaluated set once in the selection's pool.
    assert sorted(t.params["k_x"] for t in tuner.complete_trials(study)) == [1.0, 2.0, 3.0]
    assert tuner.select_best(setup, study).params["k_x"] == 1.0


# ------------------------------------------------------- duration and initialization


def test_initialization_time_is_the_runs_tracking_start():
    from formation_drake import builder, simulate
    from formation_drake.batch.run_spec import RunSpec, prepare_scenario
    from formation_drake.blocks import BlockSpec

    for seed in (1, 2):
        s = prepare_scenario(RunSpec("triangle_line", (), seed, BlockSpec("fsmc"), 0.002))
        init = tune.initialization_time(s)
        assert init > 2.0  # the allocation phase of the paper's line (about 5.3 s)
        assert init == simulate.simulate(builder.build_diagram(s)).tracking_start


@pytest.mark.parametrize("verb", ["tune", "compare"])
def test_a_duration_shorter_than_initialization_is_refused_before_any_trial(
    tmp_path, capsys, monkeypatch, verb
):
    def no_runs(*args, **kwargs):
        raise AssertionError("a run started")

    monkeypatch.setattr(tuner, "run_many", no_runs)
    out = tmp_path / "study"
    if verb == "tune":
        argv = ["triangle_line", "--controller", "fsmc", "--duration", "2", "--trials", "2"]
        argv += ["--seeds", "1", "--test-seeds", "1", "--workers", "0", "--out", str(out)]
        assert tune.main(argv) == 2
    else:
        argv = ["triangle_line", "--controllers", "fsmc", "smc", "--tune-budget", "2"]
        argv += ["--tune-seeds", "1", "--seeds", "1", "--duration", "2", "--workers", "0"]
        argv += ["--out", str(out)]
        assert compare_main(argv) == 2
    line = _error_line(capsys)
    assert re.fullmatch(
        r"error: --duration: 2 s ends before the tracking phase starts \(initialization "
        r"takes 5\.\d{3} s on seed \d+\); no metric to score a trial by",
        line,
    ), line
    assert not out.exists()


# -------------------------------------------------------------- stability conditions


def test_built_in_ranges_start_above_the_disturbance_bound():
    setup = _setup("fsmc")
    for path, bound in (
        ("fuzzy.linear.q_min", LINEAR_BOUND),
        ("fuzzy.angular.q_min", ANGULAR_BOUND),
    ):
        low = _param(setup, path).range.low
        assert low > bound and math.isclose(low, bound, rel_tol=1e-12), (path, low)
    # Ranges without a condition keep their declared low.
    assert _param(setup, "fuzzy.angular.q_max").range.low == 0.5
    conditions = {c.path: c for c in setup.conditions}
    assert math.isclose(conditions["fuzzy.angular.q_min"].bound, ANGULAR_BOUND, rel_tol=1e-12)
    smc = _setup("smc")
    assert _param(smc, "constant_gain[0]").range.low > LINEAR_BOUND
    assert _param(smc, "constant_gain[1]").range.low > ANGULAR_BOUND
    fag = _setup("fagntsmc")
    assert _param(fag, "fagntsmc.angular.K_min").range.low > ANGULAR_BOUND
    assert _param(fag, "fagntsmc.angular.K_max").range.low == 0.5
    # Twice the disturbance: twice the bound.
    double = _setup("fsmc", "--set", "disturbance.scale=2")
    assert math.isclose(
        _param(double, "fuzzy.linear.q_min").range.low, 2 * LINEAR_BOUND, rel_tol=1e-12
    )


def test_a_space_file_may_widen_a_range_below_the_bound(tmp_path):
    space = tmp_path / "space.yaml"
    space.write_text("fuzzy.linear.q_min: {low: 0.1, high: 0.4}\nfuzzy.angular.q_min: {high: 9}\n")
    setup = _setup("fsmc", space=space)
    assert _param(setup, "fuzzy.linear.q_min").range.low == 0.1  # given: kept
    assert _param(setup, "fuzzy.angular.q_min").range.low > ANGULAR_BOUND  # only high given


def test_a_value_set_below_the_bound_is_a_broken_condition():
    sets = ["--set", "controller.params.fuzzy.linear.q_min=0.3"]
    setup = _setup("fsmc", *sets, "--set", "controller.params.fuzzy.linear.q_max=3")
    assert "fuzzy.linear.q_min" not in {p.path for p in setup.parameters}  # fixed by --set

    class Selected:  # a selection at the defaults of the searched parameters
        number, params = 0, setup.default_values()

    ((condition, value),) = tuner.broken_conditions(setup, Selected())
    assert (condition.path, value) == ("fuzzy.linear.q_min", 0.3)
    assert math.isclose(condition.bound, LINEAR_BOUND, rel_tol=1e-12)


def test_a_bound_above_the_whole_range_is_one_line(tmp_path, capsys, monkeypatch):
    def no_runs(*args, **kwargs):
        raise AssertionError("a run started")

    monkeypatch.setattr(tuner, "run_many", no_runs)
    # Twenty times the disturbance: the angular bound 102.6 rad/s^2 exceeds q_min's 50.
    argv = ["triangle_line", "--controller", "fsmc", "--set", "disturbance.scale=20", *SETS]
    argv += ["--trials", "1", "--seeds", "1", "--test-seeds", "1", "--duration", "1"]
    assert tune.main([*argv, "--workers", "0", "--out", str(tmp_path / "study")]) == 2
    assert _error_line(capsys) == (
        "error: --space: fuzzy.angular.q_min: the scenario's angular disturbance bound "
        "102.6 rad/s^2, which this parameter must exceed, is not below the searched high "
        "50; give a range with --space (docs/tuning.md)"
    )


# ------------------------------------------------------------------------- the page


def _fsmc_study(tmp_path, objective, trials, *objectives, space_text=None):
    space = None
    if space_text is not None:
        space = tmp_path / "space.yaml"
        space.write_text(space_text)
    extra = [a for o in objectives for a in ("--objective", o)]
    setup = _setup("fsmc", *extra, space=space)
    study, _ = tuner.open_study(setup, f"sqlite:///{tmp_path / 'study.db'}", 0, trials)
    tuner.optimize(setup, study, trials, _evaluator(objective, []), progress=False)
    best = tuner.select_best(setup, study)
    out = tmp_path / "out"
    out.mkdir()
    tuner.write_outputs(setup, study, out, best, None)
    return setup, study, best, out


def _q_min(spec):
    return float(spec.controller.params["fuzzy"]["linear"]["q_min"])


def test_the_page_opens_with_its_figure_and_warns_of_a_broken_condition(tmp_path):
    # The whole q_min range lies below the linear bound: any selection breaks it.
    setup, study, best, out = _fsmc_study(
        tmp_path,
        lambda s: {"mean.ave_c": _q_min(s)},
        3,
        space_text="fuzzy.linear.q_min: {low: 0.1, high: 0.4}\n",
    )
    html = (out / "index.html").read_text()
    assert html.index('<img src="history.png"') < html.index("<table")
    assert best.params["fuzzy.linear.q_min"] < LINEAR_BOUND
    assert "The selection breaks a stability condition: fuzzy.linear.q_min = " in html
    assert "disturbance bound 0.5 m/s^2" in html
    info = json.loads((out / "tune.json").read_text())
    (broken,) = info["best"]["broken_conditions"]
    assert broken["value"] == best.params["fuzzy.linear.q_min"]
    # The importances: their trial counts and, with 3 trials over 16 parameters, a caveat.
    assert "From 3 complete trials over 16 parameters. Caveat: only 3 complete trials" in html


def test_the_page_names_a_default_selection_and_shows_pruning_reasons(tmp_path):
    defaults = None

    def objective(spec):
        is_default = spec.controller.params == defaults
        unsafe = _q_min(spec) > 2.0
        return {
            "mean.ave_c": 0.0 if is_default else 1.0,
            "mean.tv_torque": 0.0 if is_default else 1.0,
            "safety.violation": 1 if unsafe and not is_default else 0,
        }

    setup = _setup("fsmc", "--objective", "ave_c", "--objective", "tv_torque")
    defaults = tuner.trial_run_spec(setup, setup.default_values(), 1000).controller.params
    study, _ = tuner.open_study(setup, f"sqlite:///{tmp_path / 'study.db'}", 0, 6)
    tuner.optimize(setup, study, 6, _evaluator(objective, []), progress=False)
    best = tuner.select_best(setup, study)
    out = tmp_path / "out"
    out.mkdir()
    tuner.write_outputs(setup, study, out, best, None)
    html = (out / "index.html").read_text()
    assert best.number == 0 and best.params == setup.default_values()
    lead = re.search(r'<p class="lead">(.*?)</p>', html).group(1)
    assert "these are the block&#x27;s defaults" in lead
    # Two objectives: the Pareto front is the first figure, before any table.
    assert html.index("<img") == html.index('<img src="pareto.png"')
    assert html.index('<img src="pareto.png"') < html.index("<table")
    pruned = [
        t for t in study.trials if t.state.name == "PRUNED" and "invalid" not in t.user_attrs
    ]
    assert pruned, "the objective prunes trials with q_min above 2"
    section = html[html.index('id="reasons"') :]
    for t in pruned:
        assert f'<tr><td>{t.number}</td><td style="text-align: left">PRUNED</td>' in section
        assert "seed 1000: safety violation (docs/safety.md)" in section


# ---------------------------------------------------------------------- the figures


def _page_widths():
    """The page's content width and the first figure's height limit [px] (its CSS)."""
    from formation_drake.report.page import _STYLE

    width = int(re.search(r"body \{[^}]*max-width: (\d+)px", _STYLE).group(1))
    first = int(re.search(r"div\.first img \{[^}]*max-height: (\d+)px", _STYLE).group(1))
    return width, first


def test_tuning_figures_read_at_page_width(tmp_path, monkeypatch):
    import matplotlib.colors
    import matplotlib.image
    import matplotlib.text

    from formation_drake import colours
    from formation_drake.report import tune_page as report

    saved = {}
    real = report._save

    def keep(fig, path):
        real(fig, path)
        texts = [
            (t.get_text(), t.get_fontsize())
            for t in fig.findobj(matplotlib.text.Text)
            if t.get_visible() and t.get_text().strip()
        ]
        renderer = fig.canvas.get_renderer()
        saved[Path(path).name] = (fig, texts, renderer)

    monkeypatch.setattr(report, "_save", keep)
    setup, study, best, out = _fsmc_study(
        tmp_path,
        lambda s: {"mean.ave_c": _q_min(s), "mean.tv_torque": 1.0 / _q_min(s)},
        4,
        "ave_c",
        "tv_torque",
    )
    assert {"history.png", "slices.png", "pareto.png", "importances.png"} <= set(saved)
    width, first_height = _page_widths()
    # The page's first figure is the one under its height limit.
    main = re.search(r'<img src="([^"]+)"', (out / "index.html").read_text()).group(1)
    for name, (fig, texts, _) in saved.items():
        h, w = matplotlib.image.imread(out / name).shape[:2]
        shown = min(w, width, w * first_height / h if name == main else w)
        for text, size in texts:
            px = size / 72 * fig.dpi * shown / w
            assert px >= 9.0, (name, text, size, round(px, 1))

    # slices.png: a colour bar for the trial number, the title clear of every tick label.
    fig, _, renderer = saved["slices.png"]
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(bars) == 1 and "trial number" in bars[0].get_ylabel()
    title = fig._suptitle.get_window_extent(renderer)
    for ax in fig.axes:
        if ax.get_visible():  # the axes as drawn: its ticks, their labels, its labels
            assert not title.overlaps(ax.get_tightbbox(renderer)), ax.get_xlabel()

    # 'selected' is drawn in a colour far from every robot's (and the worst case's).
    robot = [colours.robot_colour(i, n) for n in (3, 7, 30) for i in range(n)]
    for name in ("history.png", "slices.png", "pareto.png"):
        fig = saved[name][0]
        marks = [
            line for ax in fig.axes for line in ax.get_lines() if line.get_label() == "selected"
        ]
        assert marks, name
        for line in marks:
            rgb = matplotlib.colors.to_rgb(line.get_color())
            for c in [*robot, colours.WORST_CASE]:
                assert math.dist(rgb, c) > 0.3, (name, rgb, c)


def test_the_nothing_to_search_message_names_the_short_form(tmp_path, capsys):
    plain = tmp_path / "plain.py"
    plain.write_text(_PLAIN_BLOCK)
    with pytest.raises(UserError) as e:
        _setup(str(plain))
    assert str(e.value) == (
        "--controller: block 'plain' declares no search range for any of its parameters "
        "(gain); declare them (params={'gain': (default, low, high)} in its @block, or "
        "searchable(low, high) in its config) or give ranges with --space FILE.yaml "
        "(docs/tuning.md)"
    )
