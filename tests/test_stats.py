"""Tests of the A/B statistics and the Table-2-style comparison tables."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy import stats as sps

from formation_drake.stats import (
    MetricSpec,
    comparison_table,
    describe,
    detectable_difference,
    holm,
    paired,
    read_table_csv,
    read_table_json,
    seeds_needed,
    table_markdown,
    welch,
    write_table_csv,
    write_table_json,
)


def test_welch_against_hand_computation():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0, 10.0]
    # mean_a = 2.5, var_a = 5/3; mean_b = 6, var_b = 10.
    # se^2 = (5/3)/4 + 10/5 = 29/12;  t = (2.5 - 6)/sqrt(29/12) = -2.25144...
    # dof = (29/12)^2 / (((5/12)^2)/3 + 2^2/4) = (841/144)/(457/432) = 2523/457 = 5.5208
    t = -3.5 / math.sqrt(29.0 / 12.0)
    dof = 2523.0 / 457.0
    r = welch(a, b)
    assert r.t == pytest.approx(t, rel=1e-12)
    assert r.t == pytest.approx(-2.25144, abs=1e-5)
    assert r.dof == pytest.approx(dof, rel=1e-12)
    assert r.dof == pytest.approx(5.520788, abs=1e-6)
    assert r.p == pytest.approx(2.0 * sps.t.sf(abs(t), dof), rel=1e-10)
    assert (r.mean_a, r.mean_b, r.n_a, r.n_b) == (2.5, 6.0, 4, 5)
    assert r.std_a == pytest.approx(math.sqrt(5.0 / 3.0))
    assert r.std_b == pytest.approx(math.sqrt(10.0))
    assert r.note == ""


def test_welch_textbook_example_sleep_data():
    # Student's sleep data (Cushny & Peebles), R: t.test(extra ~ group, data = sleep)
    # -> Welch Two Sample t-test: t = -1.8608, df = 17.776, p-value = 0.07939.
    g1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
    g2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]
    r = welch(g1, g2)
    assert r.t == pytest.approx(-1.8608, abs=5e-5)
    assert r.dof == pytest.approx(17.776, abs=5e-4)
    assert r.p == pytest.approx(0.07939, abs=5e-6)


@pytest.mark.parametrize(
    "a, b, t, p, note",
    [
        ([1.0], [1.0, 2.0], math.nan, math.nan, "n = 1, 2: a t-test needs at least 2 values"),
        ([], [], math.nan, math.nan, "n = 0, 0: a t-test needs at least 2 values"),
        ([2.0, 2.0, 2.0], [2.0, 2.0], 0.0, 1.0, "both samples constant and equal: p = 1"),
        ([3.0, 3.0], [2.0, 2.0, 2.0], math.inf, 0.0, "both samples constant and different"),
        ([1.0, 1.0], [2.0, 2.0], -math.inf, 0.0, "both samples constant and different"),
    ],
)
def test_welch_degenerate_samples(a, b, t, p, note):
    r = welch(a, b)
    assert r.t == t or (math.isnan(t) and math.isnan(r.t))
    assert r.p == p or (math.isnan(p) and math.isnan(r.p))
    assert note in r.note


def test_welch_drops_non_finite_values_and_tolerates_one_constant_sample():
    r = welch([1.0, 2.0, math.nan, None, 3.0], [5.0, 5.0, 5.0, math.inf])
    assert (r.n_a, r.n_b) == (3, 3)
    assert "dropped 2 + 1 non-finite values" in r.note
    # var_b = 0: se^2 = 1/3, t = (2 - 5)/sqrt(1/3), dof = (1/3)^2 / ((1/3)^2/2) = 2.
    assert r.t == pytest.approx(-3.0 * math.sqrt(3.0))
    assert r.dof == pytest.approx(2.0)
    assert r.std_b == 0.0


def test_describe():
    mean, std, n = describe([1.0, 2.0, None, 4.0])
    assert (mean, n) == (pytest.approx(7.0 / 3.0), 3)
    assert std == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert math.isnan(describe([5.0])[1]) and describe([])[2] == 0


SPECS = [
    MetricSpec("ave_x", "Ave_x", "m", 1e3, "10^-3 m"),
    MetricSpec("ave_c", "Ave_c", "m/rad", 1e4, "10^-4 m/rad"),
    MetricSpec("absent", "Absent", "m"),
]


def _run(per_robot_x, mean_x, mean_c=None):
    run = {
        "per_robot": {"ave_x": [v * 1e-3 for v in per_robot_x]},
        "mean": {"ave_x": mean_x * 1e-3},
    }
    if mean_c is not None:
        run["mean"]["ave_c"] = mean_c * 1e-4
    return run


RESULTS = {
    # The "mean" entries differ from the mean of per_robot on purpose (3.6, not 3.5): the
    # f row must use the runs' "mean" entries.
    "fsmc": [_run([1, 3], 2.0, 17.0), _run([2, 5], 3.5, 18.0), _run([3, 4], 3.6, 19.0)],
    "smc": [
        _run([2, 6], 4.0, 90.0),
        _run([4, 6], 5.0, 99.0),
        _run([6, 6], 6.0, 108.0),
        {"per_robot": {}, "mean": {}},  # a run without these metrics: skipped
    ],
}


def test_comparison_table_rows_welch():
    rows = comparison_table(RESULTS, SPECS, test="welch")
    assert [(r["metric"], r["point"]) for r in rows] == [
        ("ave_x", "f1"),
        ("ave_x", "f2"),
        ("ave_x", "f"),
        ("ave_c", "f"),
    ]
    f1, f2, f, c = rows
    assert f1["reference"] == "fsmc" and f1["paper_unit"] == "10^-3 m" and f1["scale"] == 1e3
    # f1: fsmc [1, 2, 3] e-3 -> mean 2e-3, std 1e-3; smc [2, 4, 6] e-3 -> 4e-3, 2e-3.
    assert f1["fsmc.mean"] == pytest.approx(2e-3) and f1["fsmc.std"] == pytest.approx(1e-3)
    assert f1["smc.mean"] == pytest.approx(4e-3) and f1["smc.std"] == pytest.approx(2e-3)
    assert (f1["fsmc.n"], f1["smc.n"]) == (3, 3)
    # Welch smc vs fsmc: se^2 = (4/3 + 1/3) e-6, t = 2/sqrt(5/3), dof = (25/9)/(17/18) = 50/17.
    t1, dof1 = 2.0 / math.sqrt(5.0 / 3.0), 50.0 / 17.0
    assert f1["smc.t"] == pytest.approx(t1) and f1["smc.dof"] == pytest.approx(dof1)
    assert f1["smc.p"] == pytest.approx(2 * sps.t.sf(t1, dof1))
    assert "fsmc.p" not in f1
    # f2: fsmc [3, 5, 4] -> 4 +- 1; smc [6, 6, 6] -> 6 +- 0: t = 2/sqrt(1/3), dof = 2.
    assert f2["smc.std"] == 0.0
    assert f2["smc.t"] == pytest.approx(2.0 * math.sqrt(3.0)) and f2["smc.dof"] == pytest.approx(2)
    # f from the "mean" entries: fsmc [2.0, 3.5, 3.6] e-3, smc [4, 5, 6] e-3.
    assert f["fsmc.mean"] == pytest.approx(9.1e-3 / 3)
    assert f["fsmc.std"] == pytest.approx(np.std([2.0e-3, 3.5e-3, 3.6e-3], ddof=1))
    ref = sps.ttest_ind([4, 5, 6], [2.0, 3.5, 3.6], equal_var=False)
    assert f["smc.p"] == pytest.approx(ref.pvalue)
    # ave_c has only "mean" entries: one f row.
    assert c["fsmc.mean"] == pytest.approx(18e-4) and c["smc.mean"] == pytest.approx(99e-4)
    assert c["smc.p"] < 0.05


def test_comparison_table_reference_and_missing_controller_data():
    rows = comparison_table(RESULTS, SPECS[:1], reference="smc", test="welch")
    assert rows[0]["reference"] == "smc" and "fsmc.p" in rows[0] and "smc.p" not in rows[0]
    one_sided = {"a": RESULTS["fsmc"], "b": [{"per_robot": {}, "mean": {}}]}
    row = comparison_table(one_sided, SPECS[:1])[0]
    assert row["b.n"] == 0 and math.isnan(row["b.mean"]) and math.isnan(row["b.p"])
    with pytest.raises(ValueError, match="'nope'"):
        comparison_table(RESULTS, SPECS, reference="nope")
    with pytest.raises(ValueError, match="unknown test 'student'"):
        comparison_table(RESULTS, SPECS, test="student")


def test_table_markdown_layout(unpadded):
    rows = comparison_table(RESULTS, SPECS)
    text = unpadded(table_markdown(rows, ["fsmc", "smc"]))
    lines = text.splitlines()
    assert lines[0] == "| Target | Unit | Detection point | fsmc | smc |"
    assert lines[1] == "|---|---|---|---|---|"
    assert lines[2] == "| Ave_x | 10^-3 m | f1 | 2.00 ± 1.0 | 4.00 ± 2.0 |"
    assert lines[3] == "|  |  | f2 | 4.00 ± 1.0 | 6.00 ± 0 |"
    assert lines[4] == "|  |  | f (robot mean) | 3.03 ± 0.90 | 5.00 ± 1.0 |"
    assert lines[5] == "| Ave_c | 10^-4 m/rad | f (robot mean) | 18.0 ± 1.0 | 99.0 ± 9.0 |"
    assert lines[7].startswith("Mean ± sample standard deviation (ddof = 1) over seeds")
    assert "(runs: fsmc 3, smc 3)" in lines[7]
    head = lines.index(
        "| Target | Unit | Controller | Difference - fsmc (95 % CI) | Ratio to fsmc "
        "| p (paired t) | p (Wilcoxon) | p (Holm) | pairs | Detectable (80 %) | Seeds for 10 % |"
    )
    # ave_x at f: differences [2, 1.5, 2.4] e-3; ave_c: [73, 81, 89] e-4, both vs fsmc.
    x, c = rows[2], rows[3]
    d = np.array([2.0, 1.5, 2.4])
    ci = sps.ttest_rel([4.0, 5.0, 6.0], [2.0, 3.5, 3.6]).confidence_interval()
    assert x["smc.diff"] == pytest.approx(d.mean() * 1e-3)
    ratio = 5.0 / (9.1 / 3)
    p_t = sps.ttest_rel([4.0, 5.0, 6.0], [2.0, 3.5, 3.6]).pvalue
    holm_x = min(1.0, 2 * p_t) if p_t < c["smc.p"] else max(2 * c["smc.p"], p_t)
    assert x["smc.p_holm"] == pytest.approx(holm_x)
    assert lines[head + 2].startswith(
        f"| Ave_x | 10^-3 m | smc | {d.mean():.2f} [{ci.low:.3f}, {ci.high:.2f}] | "
        f"{ratio:.2f} | {p_t:.3f} | 0.25 | "
    )
    assert lines[head + 3].startswith("| Ave_c | 10^-4 m/rad | smc | 81.0 [")
    assert lines[head + 3].split(" | ")[7].endswith("*")  # Holm p < 0.05 is starred
    assert "family of the 2 tests in this table (2 indices x 1 controller at f)" in text
    assert "2/2^n, 0.25 for n = 3" in text
    si = unpadded(table_markdown(rows, ["fsmc", "smc"], si=True)).splitlines()
    assert "2.00 ± 1.0 (2.000e-03 m)" in si[2]


def test_paired_against_scipy_on_the_sleep_data():
    # Student's sleep data as pairs; R: t.test(g2, g1, paired = TRUE): t = 4.0621, df = 9,
    # p-value = 0.002833, 95 % CI [0.7001142, 2.4598858], mean difference 1.58.
    g1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
    g2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]
    r = paired(g2, g1)
    assert r.n == 10 and r.dof == 9
    assert r.diff == pytest.approx(1.58)
    assert r.t == pytest.approx(4.0621, abs=5e-5)
    assert r.p == pytest.approx(0.002833, abs=5e-7)
    assert (r.ci_low, r.ci_high) == pytest.approx((0.7001142, 2.4598858), abs=5e-7)
    assert r.ratio == pytest.approx(np.mean(g2) / np.mean(g1))
    assert r.sd_diff == pytest.approx(np.std(np.subtract(g2, g1), ddof=1))
    assert r.p_wilcoxon == pytest.approx(sps.wilcoxon(np.subtract(g2, g1)).pvalue)
    # Pairing matters: Welch on the same data is far less sure (p = 0.079).
    assert welch(g2, g1).p > 20 * r.p


def test_paired_wilcoxon_exact_and_degenerate_cases():
    # Five positive differences: the exact two-sided Wilcoxon p is 2/2^5 = 0.0625.
    r = paired([2.0, 3.0, 4.5, 5.0, 9.0], [1.0, 1.0, 1.0, 1.0, 1.0])
    assert r.p_wilcoxon == pytest.approx(0.0625)
    same = paired([1.0, 2.0], [1.0, 2.0])
    assert (same.p, same.p_wilcoxon, same.diff, same.t) == (1.0, 1.0, 0.0, 0.0)
    shift = paired([2.0, 3.0, 4.0], [1.0, 2.0, 3.0])
    assert (shift.p, shift.t, shift.ci_low, shift.ci_high) == (0.0, math.inf, 1.0, 1.0)
    one = paired([1.0, math.nan], [2.0, 3.0])
    assert one.n == 1 and math.isnan(one.p) and "dropped 1 pairs" in one.note
    with pytest.raises(ValueError, match="differ in length"):
        paired([1.0], [1.0, 2.0])


def test_holm_against_hand_values():
    # Sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 -> max(0.06, 0.04).
    adjusted = holm([0.01, 0.04, math.nan, 0.03, 0.005])
    assert adjusted[:2] == pytest.approx([0.03, 0.06])
    assert math.isnan(adjusted[2])
    assert adjusted[3:] == pytest.approx([0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([]) == []


def test_seeds_needed_against_known_sample_sizes():
    # One-sample / paired t-test, two-sided 0.05, 80 % power (Cohen; G*Power): d = 1 -> 10,
    # d = 0.5 -> 34; two independent samples d = 0.5 -> 64 per group.
    assert seeds_needed(1.0, 1.0) == 10
    assert seeds_needed(0.5, 1.0) == 34
    assert seeds_needed(-0.5, 1.0) == 34
    assert seeds_needed(0.5, 1.0, paired_design=False) == 64
    assert seeds_needed(1e-4, 1.0) == math.inf  # beyond MAX_SEEDS
    assert seeds_needed(1.0, 0.0) == 2 and math.isnan(seeds_needed(math.nan, 1.0))
    mde = detectable_difference(10, 1.0)
    assert mde == pytest.approx(0.9993, abs=0.02)  # d = 1 needs 10 seeds, so ~1 at n = 10
    assert seeds_needed(mde * 1.0001, 1.0) == 10


def test_paired_table_pairs_by_seed_not_by_position():
    a = [{"seed": s, "mean": {"ave_x": v}} for s, v in [(0, 1.0), (1, 2.0), (2, 4.0)]]
    # b lacks seed 1 and lists its runs in another order.
    b = [{"seed": s, "mean": {"ave_x": v}} for s, v in [(2, 5.0), (0, 1.5)]]
    row = comparison_table({"a": a, "b": b}, SPECS[:1])[0]
    assert row["b.n_pairs"] == 2
    assert row["b.diff"] == pytest.approx(((1.5 - 1.0) + (5.0 - 4.0)) / 2)
    assert row["b.ratio"] == pytest.approx((1.5 + 5.0) / (1.0 + 4.0))
    assert row["a.n"] == 3 and row["b.n"] == 2


def _equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], float):
            assert (math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k], k
        else:
            assert a[k] == b[k], k


def _degenerate_results():
    return {
        "fsmc": [_run([1, 1], 1.0), _run([1, 1], 1.0)],
        "smc": [_run([2, 1], 1.0)],
        "fagntsmc": [_run([3, 1], 2.0), _run([3, 1], 2.0)],
    }


@pytest.mark.parametrize("results", [RESULTS, _degenerate_results()], ids=["plain", "degenerate"])
def test_csv_and_json_round_trip(tmp_path, results):
    rows = comparison_table(results, SPECS)
    write_table_csv(rows, tmp_path / "t.csv")
    write_table_json(rows, tmp_path / "sub" / "t.json")
    from_csv = read_table_csv(tmp_path / "t.csv")
    from_json = read_table_json(tmp_path / "sub" / "t.json")
    assert len(from_csv) == len(from_json) == len(rows)
    for row, c, j in zip(rows, from_csv, from_json, strict=True):
        _equal(row, c)
        # Strict JSON has no inf: it is stored as null (NaN); p = 0 keeps the information.
        _equal({k: (math.nan if v in (math.inf, -math.inf) else v) for k, v in row.items()}, j)
    # Strict JSON, and no temporary files left behind.
    assert "NaN" not in (tmp_path / "sub" / "t.json").read_text()
    assert sorted(os.listdir(tmp_path)) == ["sub", "t.csv"]
    assert os.listdir(tmp_path / "sub") == ["t.json"]


def test_degenerate_table_never_crashes(unpadded):
    paired_rows = comparison_table(_degenerate_results(), SPECS)
    assert paired_rows[0]["fagntsmc.p"] == 0.0 and math.isnan(paired_rows[0]["smc.p"])
    table_markdown(paired_rows, ["fsmc", "smc", "fagntsmc"])
    rows = comparison_table(_degenerate_results(), SPECS, test="welch")
    f1 = rows[0]
    # smc has one seed: no std, no test; fagntsmc vs fsmc constant and different: p = 0.
    assert math.isnan(f1["smc.std"]) and math.isnan(f1["smc.p"])
    assert f1["fagntsmc.p"] == 0.0 and f1["fagntsmc.t"] == math.inf
    f2 = rows[1]
    assert f2["fagntsmc.p"] == 1.0  # constant and equal
    text = unpadded(table_markdown(rows, ["fsmc", "smc", "fagntsmc"]))
    assert "| f1 | 1.00 ± 0 | 2.00 | 3.00 ± 0 |" in text
    assert (
        unpadded(table_markdown([], ["fsmc"])).splitlines()[0]
        == "| Target | Unit | Detection point | fsmc |"
    )
