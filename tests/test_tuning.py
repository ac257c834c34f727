"""The pure side of `tune`: search spaces from config dataclasses, objectives, scoring."""

import math
from dataclasses import dataclass, field

import optuna
import pytest

from formation_drake.blocks import searchable
from formation_drake.errors import UserError
from formation_drake.tuning.search_space import (
    COMPLETE,
    FAIL,
    PRUNED,
    flat_values,
    knee_point,
    params_tree,
    pareto_front,
    parse_constraint,
    parse_objective,
    resolve_metric,
    score_trial,
    search_space,
)


@dataclass
class InnerConfig:
    """A nested config: one searched list, one plain number."""

    q_max: list[float] = field(
        default_factory=lambda: [2.0, 4.0], metadata=searchable(0.5, 8.0, log=True)
    )
    width: float = 0.3


@dataclass
class DemoConfig:
    """A block's config with every kind of field the extraction must walk."""

    loop_gains: list[float] = field(
        default_factory=lambda: [10.0, 10.0, 10.0], metadata=searchable(1.0, 100.0, log=True)
    )
    rate: float = 1000.0  # no range: never searched
    order: int = field(default=2, metadata=searchable(1, 4, integer=True))
    mode: str = field(default="a", metadata=searchable(choices=("a", "b")))
    inner: InnerConfig = field(default_factory=InnerConfig)


def test_declared_ranges_become_element_wise_and_dotted_parameters():
    space = search_space(DemoConfig)
    assert [p.path for p in space] == [
        "loop_gains[0]",
        "loop_gains[1]",
        "loop_gains[2]",
        "order",
        "mode",
        "inner.q_max[0]",
        "inner.q_max[1]",
    ]
    dist = {p.path: p.distribution() for p in space}
    assert dist["loop_gains[1]"] == optuna.distributions.FloatDistribution(1.0, 100.0, log=True)
    assert dist["order"] == optuna.distributions.IntDistribution(1, 4)
    assert dist["mode"] == optuna.distributions.CategoricalDistribution(["a", "b"])
    assert {p.path: p.default for p in space}["inner.q_max[1]"] == 4.0


def test_space_file_narrows_adds_and_removes():
    space = search_space(
        DemoConfig,
        {
            "loop_gains[0]": {"high": 20.0},  # narrowed; log scale and low kept
            "loop_gains[2]": False,  # left out
            "rate": [500, 2000],  # a range for a field that declares none
            "inner.q_max": {"low": 1.0, "high": 2.0, "log": False},  # every element
            "mode": False,
            "order": False,
        },
    )
    by = {p.path: p.range for p in space}
    assert set(by) == {
        "loop_gains[0]",
        "loop_gains[1]",
        "rate",
        "inner.q_max[0]",
        "inner.q_max[1]",
    }
    assert (by["loop_gains[0]"].low, by["loop_gains[0]"].high, by["loop_gains[0]"].log) == (
        1.0,
        20.0,
        True,
    )
    assert (by["rate"].low, by["rate"].high) == (500.0, 2000.0)
    assert not by["inner.q_max[1]"].log


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (
            {"loop_gains[0]": {"low": 5, "high": 2}},
            "--space: loop_gains[0]: low 5 must be below high 2",
        ),
        ({"rate": {"high": 3}}, "--space: rate: the parameter declares no search range; give low"),
        (
            {"rat": [1, 2]},
            "--space: rat: block 'demo' has no such parameter (did you mean 'rate'?)",
        ),
        (
            {"rate": {"low": 1, "hihg": 2}},
            "--space: rate.hihg: unknown key (did you mean 'high'?)",
        ),
        ({"inner.width": {"low": -1, "high": 1, "log": True}}, "a log range needs low > 0"),
    ],
)
def test_bad_space_entries_name_the_parameter(space, message):
    with pytest.raises(UserError) as e:
        search_space(DemoConfig, space, block="demo")
    assert message in str(e.value)
    assert "\n" not in str(e.value)


@dataclass
class Plain:
    """A config without any declared range."""

    k: float = 1.0


def test_nothing_to_search_asks_for_a_space_file():
    with pytest.raises(UserError, match=r"^--controller: block 'p' declares no search range"):
        search_space(Plain, None, block="p")


def test_params_tree_keeps_the_other_elements_at_their_defaults():
    defaults = {"loop_gains": [10.0, 10.0, 10.0], "inner": {"q_max": [2.0, 4.0], "width": 0.3}}
    values = {"loop_gains[1]": 5.0, "inner.q_max[0]": 1.5, "order": 3}
    tree = params_tree(values, defaults)
    assert tree == {"loop_gains": [10.0, 5.0, 10.0], "inner": {"q_max": [1.5, 4.0]}, "order": 3}
    assert defaults["loop_gains"] == [10.0, 10.0, 10.0]  # not modified
    assert flat_values(tree)["inner.q_max[1]"] == 4.0


def test_metrics_resolve_by_group_bare_name_and_display_name():
    assert resolve_metric("ave_c", "--objective") == "mean.ave_c"
    assert resolve_metric("mean.ave_c", "--objective") == "mean.ave_c"
    assert resolve_metric("torque_total_variation", "--objective") == "mean.tv_torque"
    assert resolve_metric("violation", "--constraint") == "safety.violation"
    with pytest.raises(UserError, match=r"^--objective: unknown metric 'ave_q' \(did you mean"):
        resolve_metric("ave_q", "--objective")


def test_weighted_sums_and_directions():
    o = parse_objective("ave_c + 1e-4*tv_torque - 2*formation.min_distance")
    assert o.expression.terms == (
        (1.0, "mean.ave_c"),
        (1e-4, "mean.tv_torque"),
        (-2.0, "formation.min_distance"),
    )
    row = {"mean.ave_c": 0.5, "mean.tv_torque": 1000.0, "formation.min_distance": 0.1}
    assert o.expression.evaluate(row) == pytest.approx(0.5 + 0.1 - 0.2)
    assert parse_objective("max:formation.min_distance").direction == "maximize"
    assert math.isnan(o.expression.evaluate({"mean.ave_c": 1.0}))


def test_constraints_parse_and_hold():
    c = parse_constraint("torque_total_variation<=3000")
    assert (c.op, c.bound) == ("<=", 3000.0)
    assert c.holds({"mean.tv_torque": 2999.0}) and not c.holds({"mean.tv_torque": 3001.0})
    assert parse_constraint("safety.violation==0").holds({"safety.violation": 0})
    for bad in ("tv_torque<<3", "tv_torque", "<= 3", "tv_torque<=abc"):
        with pytest.raises(UserError, match=r"^--constraint: cannot parse"):
            parse_constraint(bad)


def _row(seed, status="ok", **metrics):
    return {"seed": seed, "status": status, "error": "" if status == "ok" else "boom", **metrics}


def test_a_failed_run_fails_the_trial_and_an_unsafe_one_prunes_it():
    obj = [parse_objective("ave_c")]
    ok = score_trial([_row(1, **{"mean.ave_c": 1.0}), _row(2, **{"mean.ave_c": 3.0})], obj)
    assert (ok.state, ok.values) == (COMPLETE, [2.0])
    failed = score_trial([_row(1, **{"mean.ave_c": 1.0}), _row(2, status="failed")], obj)
    assert failed.state == FAIL and "seed 2: boom" in failed.reason
    unsafe = score_trial([_row(1, **{"mean.ave_c": 1.0, "safety.violation": 1})], obj)
    assert unsafe.state == PRUNED and "safety violation" in unsafe.reason
    con = [parse_constraint("ave_c<=1.5")]
    broken = score_trial(
        [_row(1, **{"mean.ave_c": 1.0}), _row(2, **{"mean.ave_c": 3.0})], obj, con
    )
    assert broken.state == PRUNED and "seed 2: ave_c<=1.5 does not hold" in broken.reason
    missing = score_trial([_row(1)], obj)
    assert missing.state == FAIL and "mean.ave_c is missing" in missing.reason


def test_pareto_front_and_knee():
    pts = [[1.0, 9.0], [2.0, 2.0], [9.0, 1.0], [5.0, 5.0], [2.0, 3.0]]
    assert pareto_front(pts, [False, False]) == [0, 1, 2]
    assert knee_point(pts, [False, False]) == 1
    assert pareto_front([[1.0, 1.0], [2.0, 2.0]], [True, True]) == [1]


def test_unsafe_runs_may_be_allowed():
    obj = [parse_objective("ave_c")]
    rows = [_row(1, **{"mean.ave_c": 1.0, "safety.violation": 1})]
    allowed = score_trial(rows, obj, prune_unsafe=False)
    assert allowed.state == COMPLETE and allowed.reason.endswith(
        "violation (docs/safety.md) (allowed)"
    )
