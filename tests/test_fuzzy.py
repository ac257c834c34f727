"""Fuzzy switching gain q(t) (Eq. (16), Fig. 6): inference against scikit-fuzzy, the
lookup table against exact inference, invariants, validation messages, YAML, the verb."""

import copy
import dataclasses

import numpy as np
import pytest
import skfuzzy
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from skfuzzy import control as ctrl

from formation_drake.cli.fuzzy import load_fuzzy_config_file, main
from formation_drake.errors import UserError
from formation_drake.laws.fuzzy_rules import (
    FuzzyChannel,
    FuzzyGainConfig,
    FuzzyGainSchedule,
    FuzzyRule,
    FuzzyRuleBase,
    MembershipFunction,
    build_gain_table,
    default_rule_base,
    disturbance_bounds,
    gain_from_output,
    mamdani_infer,
    membership,
    normalise_inputs,
    rule_strengths,
    switching_gain,
    table_gain,
    two_input_rule_base,
    validate_config,
)
from formation_drake.report.fuzzy_surfaces import plot_gain_history, plot_rule_base

# Our inference is skfuzzy.control's algorithm (same sampled output universe, same
# alpha-cut refinement, same piecewise-linear centroid), so only rounding separates them.
SKFUZZY_TOL = 1e-12
# Lookup table vs exact inference, as a fraction of the output range. Measured sup on
# dense grids: 9.3e-6 with 2001 points for 1 input; 6.8e-3 with 201 x 201 for 2 inputs
# (median 8e-6; the worst cells straddle the kinks of min(mu_abs_s, mu_s_sdot) near
# abs_s = 0.05, where the gain is steepest).
TABLE_TOL_1D = 1.5e-5
TABLE_TOL_2D = 8e-3
# skfuzzy samples the input membership functions; with every breakpoint on this grid
# the linear interpolation it applies is exact for triangles and trapezoids.
SK_INPUT_POINTS = 2001
# skfuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated by numpy 2.
SKFUZZY_WARNINGS = pytest.mark.filterwarnings("ignore::DeprecationWarning:skfuzzy.*")


_TABLES: dict[int, object] = {}


def _table(rb: FuzzyRuleBase):
    """build_gain_table, memoised per number of inputs for the shipped bases (0.6 s for 2)."""
    assert rb == (default_rule_base() if len(rb.inputs) == 1 else two_input_rule_base())
    if len(rb.inputs) not in _TABLES:
        _TABLES[len(rb.inputs)] = build_gain_table(rb)
    return _TABLES[len(rb.inputs)]


def _sk_mf(mf: MembershipFunction, x: np.ndarray) -> np.ndarray:
    if mf.shape == "tri":
        return skfuzzy.trimf(x, mf.params)
    if mf.shape == "trap":
        return skfuzzy.trapmf(x, mf.params)
    return skfuzzy.gaussmf(x, mf.params[0], mf.params[1])


def _sk_simulation(rb: FuzzyRuleBase):
    """The same rule base built independently in skfuzzy.control."""
    antecedents = []
    for var in rb.inputs:
        a = ctrl.Antecedent(np.linspace(*var.universe, SK_INPUT_POINTS), var.name)
        for t in var.terms:
            a[t.name] = _sk_mf(t, a.universe)
        antecedents.append(a)
    c = ctrl.Consequent(
        np.linspace(*rb.output.universe, rb.resolution),
        rb.output.name,
        defuzzify_method="centroid",
    )
    for t in rb.output.terms:
        c[t.name] = _sk_mf(t, c.universe)
    rules = []
    for rule in rb.rules:
        ante = antecedents[0][rule.when[0]]
        for i in range(1, len(rule.when)):
            ante = ante & antecedents[i][rule.when[i]]
        rules.append(ctrl.Rule(ante, c[rule.then]))
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), cache=False)


def _sk_infer(rb: FuzzyRuleBase, X: np.ndarray) -> np.ndarray:
    sim = _sk_simulation(rb)
    out = []
    for x in X:
        for var, value in zip(rb.inputs, x, strict=True):
            sim.input[var.name] = value
        sim.compute()
        out.append(sim.output[rb.output.name])
    return np.array(out)


def _gauss_output_base() -> FuzzyRuleBase:
    """Gaussian output terms, an unused output term, two rules on one output term."""
    rb = default_rule_base()
    rb.output.terms = [
        MembershipFunction("VS", "gauss", [0.0, 0.12]),
        MembershipFunction("S", "gauss", [0.3, 0.1]),
        MembershipFunction("M", "tri", [0.2, 0.5, 0.8]),
        MembershipFunction("B", "trap", [0.5, 0.7, 0.8, 1.0]),
        MembershipFunction("VB", "gauss", [1.0, 0.15]),
        MembershipFunction("UNUSED", "tri", [0.4, 0.6, 0.8]),
    ]
    rb.rules[3] = FuzzyRule(["PB"], "VB")
    rb.resolution = 301
    return rb


@SKFUZZY_WARNINGS
@pytest.mark.parametrize(
    "rb",
    [default_rule_base(), _gauss_output_base()],
    ids=["default", "gauss_output"],
)
@pytest.mark.slow
def test_one_input_matches_skfuzzy(rb):
    rng = np.random.default_rng(3)
    X = np.concatenate([np.linspace(0.0, 1.0, 201), rng.uniform(0.0, 1.0, 100), [1.4]])[:, None]
    ours = mamdani_infer(rb, X)
    ref = _sk_infer(rb, X)
    span = rb.output.universe[1] - rb.output.universe[0]
    assert np.max(np.abs(ours - ref)) / span < SKFUZZY_TOL


@SKFUZZY_WARNINGS
@pytest.mark.slow
def test_two_input_matches_skfuzzy():
    rb = two_input_rule_base()
    rng = np.random.default_rng(4)
    a, p = np.meshgrid(np.linspace(0.0, 1.0, 11), np.linspace(-1.0, 1.0, 11))
    grid = np.stack([a.ravel(), p.ravel()], axis=1)
    X = np.concatenate([grid, np.stack([rng.uniform(0, 1, 60), rng.uniform(-1, 1, 60)], 1)])
    assert np.max(np.abs(mamdani_infer(rb, X) - _sk_infer(rb, X))) < SKFUZZY_TOL


def test_membership_matches_skfuzzy_shapes():
    x = np.linspace(-0.5, 1.5, 2001)
    for mf in [
        MembershipFunction("a", "tri", [0.0, 0.0, 0.4]),
        MembershipFunction("b", "tri", [0.1, 0.5, 0.5]),
        MembershipFunction("c", "tri", [0.1, 0.3, 0.9]),
        MembershipFunction("d", "trap", [0.0, 0.0, 0.2, 0.6]),
        MembershipFunction("e", "trap", [0.2, 0.4, 1.0, 1.0]),
        MembershipFunction("f", "gauss", [0.3, 0.2]),
    ]:
        np.testing.assert_allclose(membership(mf, x), _sk_mf(mf, x), atol=1e-15)


def test_rule_strengths_hand_values():
    rb = default_rule_base()
    w = rule_strengths(rb, np.array([[0.0], [0.1], [0.4], [2.0]]))
    assert w.shape == (4, 5)
    np.testing.assert_allclose(w[0], [1, 0, 0, 0, 0])
    np.testing.assert_allclose(w[1], [0.5, 0.5, 0, 0, 0])  # ZE falls, PS rises over 0.05..0.15
    np.testing.assert_allclose(w[2], [0, 0, 0.5, 0.5, 0])  # PM falls, PB rises over 0.3..0.5
    np.testing.assert_allclose(w[3], [0, 0, 0, 0, 1])  # clipped to the universe
    w2 = rule_strengths(two_input_rule_base(), np.array([[0.1, -0.25]]))
    # AND = min: (ZE 0.5, PS 0.5) x (N 0.5, Z 0.5) -> four rules at 0.5.
    assert np.count_nonzero(w2) == 4 and np.allclose(w2[w2 > 0], 0.5)


@pytest.mark.parametrize("rb", [default_rule_base(), two_input_rule_base()], ids=["1in", "2in"])
def test_table_agrees_with_exact_inference(rb):
    table = _table(rb)
    rng = np.random.default_rng(5)
    X = np.stack([rng.uniform(*v.universe, 20000) for v in rb.inputs], axis=1)
    err = np.max(np.abs(table_gain(table, X) - mamdani_infer(rb, X)))
    assert err < (TABLE_TOL_1D if len(rb.inputs) == 1 else TABLE_TOL_2D)
    # The table is exact on its own grid points.
    grid = np.stack([a[::7] for a in table.axes], axis=1) if len(rb.inputs) == 2 else None
    if grid is not None:
        np.testing.assert_allclose(table_gain(table, grid), mamdani_infer(rb, grid), atol=1e-12)


@pytest.mark.parametrize("rb", [default_rule_base(), two_input_rule_base()], ids=["1in", "2in"])
def test_schedule_equals_normalise_infer_map(rb):
    cfg = FuzzyGainConfig(rule_base=rb)
    table = _table(rb)
    rng = np.random.default_rng(6)
    tol = TABLE_TOL_1D if len(rb.inputs) == 1 else TABLE_TOL_2D
    for ch in (cfg.linear, cfg.angular):
        s = rng.normal(0.0, ch.s_scale, 600)
        sdot = rng.normal(0.0, ch.sdot_scale, 600)
        sd = sdot if len(rb.inputs) == 2 else None
        exact = gain_from_output(ch, mamdani_infer(rb, normalise_inputs(rb, ch, s, sd)), (0, 1))
        fast = FuzzyGainSchedule(ch, table)(s, sd)
        slow = switching_gain(ch, table, s, sd)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
        assert np.max(np.abs(fast - exact)) < tol * (ch.q_max - ch.q_min)


def test_gain_invariants_default():
    cfg = FuzzyGainConfig()
    table = _table(cfg.rule_base)
    for ch in (cfg.linear, cfg.angular):
        sched = FuzzyGainSchedule(ch, table)
        s = np.linspace(-3 * ch.s_scale, 3 * ch.s_scale, 6001)
        q = sched(s)
        assert np.all((q >= ch.q_min) & (q <= ch.q_max))
        np.testing.assert_allclose(q, sched(-s), atol=0)  # depends on |s| only
        qa = sched(np.linspace(0.0, 2.0 * ch.s_scale, 4001))
        assert np.all(np.diff(qa) >= -1e-12)  # monotone non-decreasing in |s|
        # The end sets are half-triangles: centroids 1/12 and 11/12 of the range.
        span = ch.q_max - ch.q_min
        assert sched(np.array([0.0]))[0] == pytest.approx(ch.q_min + span / 12, abs=1e-9)
        assert sched(np.array([10.0]))[0] == pytest.approx(ch.q_max - span / 12, abs=1e-9)
        # The exact inference is monotone too, not only its table.
        y = mamdani_infer(cfg.rule_base, np.linspace(0, 1, 5001)[:, None])
        assert np.all(np.diff(y) >= -1e-12)


def test_gain_invariants_two_input():
    cfg = FuzzyGainConfig(rule_base=two_input_rule_base())
    table = _table(cfg.rule_base)
    ch = cfg.linear
    sched = FuzzyGainSchedule(ch, table)
    rng = np.random.default_rng(7)
    s = rng.normal(0, 2 * ch.s_scale, 5000)
    q = sched(s, rng.normal(0, 3 * ch.sdot_scale, 5000))
    assert np.all((q >= ch.q_min) & (q <= ch.q_max))
    big = np.array([ch.s_scale, ch.s_scale])
    leaving, approaching = sched(big, np.array([ch.sdot_scale, -ch.sdot_scale]))
    assert leaving == pytest.approx(q.max(), abs=1e-9)  # leaving with large |s|: the largest
    assert approaching < leaving
    small = np.array([0.1 * ch.s_scale] * 2)
    fast_in, out = sched(small, np.array([-10 * ch.sdot_scale, 10 * ch.sdot_scale]))
    assert fast_in < out


def test_defaults_exceed_disturbance_bounds():
    lin, ang = disturbance_bounds(20.0, 0.162, 0.1, 0.1, 0.135)
    assert lin == pytest.approx(0.5)
    assert ang == pytest.approx(1.35 * 2 / 0.5265)
    cfg = FuzzyGainConfig()
    assert cfg.linear.q_min > lin and cfg.angular.q_min > ang
    validate_config(cfg, disturbance_bounds=(lin, ang))
    validate_config(FuzzyGainConfig(rule_base=two_input_rule_base()))
    cfg.angular.q_min = 5.0
    with pytest.raises(
        UserError, match=r"^controller\.params\.fuzzy\.angular\.q_min: 5 does not exceed"
    ):
        validate_config(cfg, disturbance_bounds=(lin, ang))


def _mutated(path: str, value):
    cfg = FuzzyGainConfig()
    obj = cfg
    parts = path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if p.isdigit() else getattr(obj, p)
    last = parts[-1]
    if last.isdigit():
        obj[int(last)] = value
    else:
        setattr(obj, last, value)
    return cfg


P = "controller.params.fuzzy."
RB = P + "rule_base."


@pytest.mark.parametrize(
    "path, value, message",
    [
        (
            "rule_base.rules[2].when[0]",
            "PX",
            RB + "rules[2].when[0]: unknown term 'PX' of input 'abs_s' "
            "(terms: ZE, PS, PM, PB, PVB)",
        ),
        (
            "rule_base.rules[1].then",
            "HUGE",
            RB + "rules[1].then: unknown term 'HUGE' of output 'gain' (terms: VS, S, M, B, VB)",
        ),
        (
            "rule_base.rules[0].when",
            ["ZE", "Z"],
            RB + "rules[0].when: 2 antecedent(s) for 1 input(s) (abs_s)",
        ),
        (
            "rule_base.inputs[0].universe",
            [1.0, 0.0],
            RB + "inputs[0].universe: must be increasing [lo, hi], got [1, 0]",
        ),
        (
            "rule_base.output.universe",
            [0.0, 1.0, 2.0],
            RB + "output.universe: must be [lo, hi], got 3 values",
        ),
        (
            "rule_base.inputs[0].terms[1].params",
            [0.05, 0.15],
            RB + "inputs[0].terms[1].params: shape 'tri' takes 3 parameters, got 2",
        ),
        (
            "rule_base.inputs[0].terms[1].params",
            [0.3, 0.15, 0.05],
            RB + "inputs[0].terms[1].params: must be non-decreasing for shape 'tri', "
            "got [0.3, 0.15, 0.05]",
        ),
        (
            "rule_base.output.terms[0].shape",
            "bell",
            RB + "output.terms[0].shape: unknown shape 'bell' (known: tri, trap, gauss)",
        ),
        (
            "rule_base.output.terms[2].params",
            [0.25, float("nan"), 0.75],
            RB + "output.terms[2].params[1]: must be a finite number, got nan",
        ),
        (
            "rule_base.output.terms[1].name",
            "VS",
            RB + "output.terms[1].name: duplicate term 'VS'",
        ),
        ("rule_base.resolution", 2, RB + "resolution: must be an integer >= 3, got 2"),
        (
            "rule_base.output.terms[4].params",
            [1.5, 2.0, 2.0],
            RB + "output.terms[4]: 'VB' is zero on every point of the sampled output "
            "universe (resolution 201)",
        ),
        (
            "rule_base.inputs[0].name",
            "s",
            RB + "inputs[0].name: input 1 must be named 'abs_s', got 's'",
        ),
        ("linear.q_min", 4.0, P + "linear.q_min: 4 exceeds q_max 3"),
        ("angular.s_scale", 0.0, P + "angular.s_scale: must be positive, got 0"),
        ("linear.sdot_scale", -1.0, P + "linear.sdot_scale: must be positive, got -1"),
        ("linear.q_max", float("inf"), P + "linear.q_max: must be a finite number, got inf"),
        ("rule_base.rules", [], RB + "rules: at least one rule is needed"),
    ],
)
def test_validation_messages(path, value, message):
    with pytest.raises(UserError) as info:
        validate_config(_mutated(path, value))
    assert str(info.value) == message


def test_validation_uncovered_input():
    cfg = FuzzyGainConfig()
    del cfg.rule_base.rules[4]  # nothing fires where only PVB is active (abs_s >= 0.75)
    with pytest.raises(UserError) as info:
        validate_config(cfg)
    assert str(info.value) == (
        "controller.params.fuzzy.rule_base.rules: no rule fires at abs_s = 0.75 "
        "(the rules must cover the inputs' universes)"
    )


def test_validation_gauss_sigma_and_prefix():
    cfg = FuzzyGainConfig()
    cfg.rule_base.output.terms[0] = MembershipFunction("VS", "gauss", [0.0, 0.0])
    with pytest.raises(UserError) as info:
        validate_config(cfg, prefix="")
    assert str(info.value) == "rule_base.output.terms[0].params[1]: sigma must be positive, got 0"


YAML = """
rule_base:
  rules:
  - {when: [ZE], then: VS}
  - {when: [PS], then: VS}
  - {when: [PM], then: M}
  - {when: [PB], then: VB}
  - {when: [PVB], then: VB}
  table_size: 501
linear: {q_min: 0.7, q_max: 2.5}
"""


def test_yaml_load_overrides_and_keeps_defaults():
    cfg = yaml_load_typed(schema=FuzzyGainConfig, data=YAML)
    assert cfg.linear == FuzzyChannel(s_scale=0.2, sdot_scale=5.0, q_min=0.7, q_max=2.5)
    assert cfg.angular == FuzzyGainConfig().angular  # the angular defaults survive
    assert cfg.rule_base.rules[1] == FuzzyRule(["PS"], "VS")
    assert cfg.rule_base.inputs == default_rule_base().inputs
    assert build_gain_table(cfg.rule_base).values.shape == (501,)
    validate_config(cfg)


def test_yaml_unknown_key_names_it():
    with pytest.raises(RuntimeError, match="q_mn"):
        yaml_load_typed(schema=FuzzyGainConfig, data="linear: {q_mn: 0.7}\n")


def test_yaml_round_trip_two_input():
    cfg = FuzzyGainConfig(rule_base=two_input_rule_base())
    back = yaml_load_typed(schema=FuzzyGainConfig, data=yaml_dump_typed(cfg))
    assert back == cfg


def test_load_file_errors_name_the_field(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(YAML)
    assert load_fuzzy_config_file(good).linear.q_min == 0.7
    cases = {
        "linear: {q_mn: 1}\n": "linear: unknown field 'q_mn' (known: s_scale, sdot_scale, "
        "q_min, q_max)",
        "rule_base: {resolution: 2.5}\n": "rule_base.resolution: expected int, got 2.5",
        "rule_base:\n  rules:\n  - {when: [ZE, Z], then: VS}\n": "rule_base.rules[0].when: "
        "2 antecedent(s) for 1 input(s) (abs_s)",
        "linear: [1\n": "not valid YAML",
    }
    for text, message in cases.items():
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(UserError) as info:
            load_fuzzy_config_file(bad)
        assert str(info.value).startswith(f"{bad}: ")
        assert message in str(info.value)


@pytest.mark.slow
def test_verb_writes_figure_and_prints_path(tmp_path, capsys, assert_drawn_png):
    assert main(["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.strip()
    assert out == str(tmp_path / "fuzzy_rule_base.png")
    assert_drawn_png(out)
    rule_file = tmp_path / "rules.yaml"
    rule_file.write_text(YAML)
    assert main(["--rule-base", str(rule_file), "--out", str(tmp_path / "sub")]) == 0
    assert (tmp_path / "sub" / "fuzzy_rule_base.png").is_file()
    assert not list(tmp_path.glob("**/*.tmp"))  # atomic writes leave no temporaries


def test_verb_user_errors_exit_2(tmp_path, capsys):
    assert main(["--rule-base", str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --rule-base: no such file")
    bad = tmp_path / "bad.yaml"
    bad.write_text("rule_base:\n  rules:\n  - {when: [PX], then: VS}\n")
    assert main(["--rule-base", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "rule_base.rules[0].when[0]: unknown term 'PX' of input 'abs_s'" in err
    assert err.count("\n") == 1


def test_verb_dump_yaml_is_a_valid_rule_base_file(tmp_path, capsys):
    assert main(["--example", "two_input", "--dump-yaml"]) == 0
    f = tmp_path / "two.yaml"
    f.write_text(capsys.readouterr().out)
    assert load_fuzzy_config_file(f) == FuzzyGainConfig(rule_base=two_input_rule_base())


@pytest.mark.slow
def test_verb_as_a_module_prints_the_rule_base_as_data(tmp_path, run_verb):
    # `python -m formation_drake.fuzzy` is the verb itself: its YAML is the example rule base.
    r = run_verb("fuzzy", "--example", "two_input", "--dump-yaml")
    assert r.returncode == 0, r.stderr
    f = tmp_path / "two.yaml"
    f.write_text(r.stdout)
    assert load_fuzzy_config_file(f) == FuzzyGainConfig(rule_base=two_input_rule_base())


@pytest.mark.slow
def test_plot_rule_base_two_input(tmp_path, assert_drawn_png):
    cfg = FuzzyGainConfig(rule_base=two_input_rule_base())
    path = plot_rule_base(cfg, tmp_path / "two.png")
    assert_drawn_png(path)


@pytest.mark.parametrize("n", [3, 20])
@pytest.mark.slow
def test_plot_gain_history(tmp_path, n, assert_drawn_png):
    cfg = FuzzyGainConfig(rule_base=two_input_rule_base() if n == 3 else default_rule_base())
    t = np.linspace(0.0, 2.0, 401)
    s_v = 0.3 * np.exp(-3 * t)[:, None] * np.linspace(0.5, 1.5, n)[None, :]
    s_w = 0.8 * np.exp(-5 * t)[:, None] * np.cos(np.arange(n))[None, :]
    table = _table(cfg.rule_base)
    sd_v, sd_w = np.gradient(s_v, t, axis=0), np.gradient(s_w, t, axis=0)
    q_v = np.stack([switching_gain(cfg.linear, table, s_v[k], sd_v[k]) for k in range(t.size)])
    q_w = np.stack([switching_gain(cfg.angular, table, s_w[k], sd_w[k]) for k in range(t.size)])
    path = plot_gain_history(t, s_v, q_v, s_w, q_w, cfg, tmp_path / "hist.png")
    assert_drawn_png(path)


def test_config_is_plain_data():
    # Only YAML-loadable field types: no tuples, no numpy, no Optional.
    def walk(obj):
        for f in dataclasses.fields(obj):
            assert (
                f.type in (str, float, int, bool)
                or dataclasses.is_dataclass(f.type)
                or (getattr(f.type, "__origin__", None) is list)
            ), f"{type(obj).__name__}.{f.name}: {f.type}"
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value)
            elif isinstance(value, list):
                for v in value:
                    if dataclasses.is_dataclass(v):
                        walk(v)

    walk(FuzzyGainConfig())
    assert copy.deepcopy(FuzzyGainConfig()) == FuzzyGainConfig()
