"""Tests of `compare`: the comparison table on hand-made rows, its files, the CLI end to end."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from formation_drake.batch.overrides import comparison_overrides, parse_sets
from formation_drake.cli.compare import main
from formation_drake.errors import UserError
from formation_drake.report.comparison import (
    comparison_markdown,
    comparison_rows,
    failures,
    results_by_controller,
    row_of,
    velocity_error_peaks,
    write_comparison,
)
from formation_drake.stats import read_table_csv, read_table_json

# --------------------------------------------------------------- hand-made batch rows

# Per seed: Ave_x of robots f1, f2 [m] and the run's mean f.
A_X = [[0.001, 0.003], [0.002, 0.002], [0.003, 0.0005]]
B_X = [[0.002, 0.010], [0.004, 0.012], [0.009, 0.014]]


def batch_row(controller: str, seed: int, per_robot: list[float], status: str = "ok") -> dict:
    """A row as `batch.run_one` writes it (flat: mean.<m>, per_robot.<m>.<i>)."""
    row = {
        "run_id": f"{controller}{seed}",
        "scenario": "hand",
        "controller": controller,
        "seed": seed,
        "duration": 3.0,
        "status": status,
        "error": "",
        "wall_time": 1.0,
        "init_time": 0.0,
    }
    if status != "ok":
        row["error"] = "DivergenceError: simulation diverged at t = 1.0000 s, robot 0"
        return row
    for i, v in enumerate(per_robot):
        row[f"per_robot.ave_x.{i}"] = v
    row["mean.ave_x"] = float(np.mean(per_robot))
    row["formation.min_distance"] = 1.0
    return row


def hand_rows() -> list[dict]:
    rows = [batch_row("B", k, v) for k, v in enumerate(B_X)]  # out of order on purpose
    rows += [batch_row("A", k, v) for k, v in reversed(list(enumerate(A_X)))]
    rows.append(batch_row("A", 7, [], status="failed"))
    rows.append(batch_row("other", 0, [0.5, 0.5]))  # not one of the compared controllers
    return rows


def test_rows_grouped_by_controller_in_seed_order_failed_left_out():
    results = results_by_controller(hand_rows(), ["A", "B"])
    assert list(results) == ["A", "B"]
    assert [r["per_robot"]["ave_x"] for r in results["A"]] == A_X
    assert [r["mean"]["ave_x"] for r in results["B"]] == pytest.approx([0.006, 0.008, 0.0115])
    assert failures(hand_rows()) == [
        "A seed 7: diverged: DivergenceError: simulation diverged at t = 1.0000 s, robot 0"
    ]


def test_table_means_stds_and_welch_p_against_hand_values():
    results = results_by_controller(hand_rows(), ["A", "B"])
    rows = comparison_rows(results, metrics=["ave_x"], test="welch")
    assert [r["point"] for r in rows] == ["f1", "f2", "f"]
    f1 = row_of(rows, "ave_x", "f1")
    # A: 1, 2, 3 mm -> mean 2 mm, std 1 mm. B: 2, 4, 9 mm -> mean 5 mm,
    # std = sqrt((9 + 1 + 16)/2) mm = sqrt(13) mm.
    assert f1["A.mean"] == pytest.approx(0.002, rel=1e-12)
    assert f1["A.std"] == pytest.approx(0.001, rel=1e-12)
    assert f1["B.mean"] == pytest.approx(0.005, rel=1e-12)
    assert f1["B.std"] == pytest.approx(math.sqrt(13) * 1e-3, rel=1e-12)
    assert (f1["A.n"], f1["B.n"]) == (3, 3)
    # Welch, B against the reference A: se^2 = (1 + 13)/3 mm^2, t = 3/sqrt(14/3),
    # dof = (14/3)^2 / ((1/3)^2/2 + (13/3)^2/2) = 392/170.
    t = 3.0 / math.sqrt(14.0 / 3.0)
    dof = 392.0 / 170.0
    assert f1["B.t"] == pytest.approx(t, rel=1e-9)
    assert f1["B.t"] == pytest.approx(1.388730, abs=1e-6)
    assert f1["B.dof"] == pytest.approx(dof, rel=1e-9)
    assert f1["B.p"] == pytest.approx(2 * sps.t.sf(t, dof), rel=1e-9)
    assert "A.p" not in f1 and f1["reference"] == "A"
    # f2: A 3, 2, 0.5 mm (mean 11/6 mm, var 19/12 mm^2); B 10, 12, 14 mm (mean 12, var 4):
    # t = (12 - 11/6) / sqrt((19/12 + 4)/3) = 7.4524...
    f2 = row_of(rows, "ave_x", "f2")
    t2 = (12.0 - 11.0 / 6.0) / math.sqrt((19.0 / 12.0 + 4.0) / 3.0)
    assert f2["A.mean"] == pytest.approx(11.0 / 6.0 * 1e-3, rel=1e-12)
    assert f2["B.t"] == pytest.approx(t2, rel=1e-9)
    ref = sps.ttest_ind([10e-3, 12e-3, 14e-3], [3e-3, 2e-3, 0.5e-3], equal_var=False)
    assert f2["B.p"] == pytest.approx(ref.pvalue, rel=1e-9)
    assert f2["B.p"] < 0.05
    # f: each run's mean over robots (A: 2, 2, 1.75 mm; B: 6, 8, 11.5 mm).
    f = row_of(rows, "ave_x", "f")
    assert f["A.mean"] == pytest.approx(5.75e-3 / 3, rel=1e-12)
    ref = sps.ttest_ind([6e-3, 8e-3, 11.5e-3], [2e-3, 2e-3, 1.75e-3], equal_var=False)
    assert f["B.p"] == pytest.approx(ref.pvalue, rel=1e-9)


def test_paired_table_against_hand_values_and_markdown(unpadded):
    rows = comparison_rows(results_by_controller(hand_rows(), ["A", "B"]), metrics=["ave_x"])
    md = unpadded(
        comparison_markdown(
            rows, ["A", "B"], "hand", settings=["seeds: 0..2"], failed=failures(hand_rows())
        )
    )
    lines = md.splitlines()
    assert lines[0] == "# hand"
    assert "- seeds: 0..2" in lines
    assert "| Target | Unit | Detection point | A | B |" in lines
    assert "| Ave_x | 10^-3 m | f1 | 2.00 ± 1.0 | 5.00 ± 3.6 |" in lines
    assert "|  |  | f (robot mean) | 1.92 ± 0.14 | 8.50 ± 2.8 |" in lines
    # f: per seed A = 2, 2, 1.75 mm and B = 6, 8, 11.5 mm -> d = 4, 6, 9.75 mm.
    f = row_of(rows, "ave_x", "f")
    d = np.array([4.0, 6.0, 9.75]) * 1e-3
    half = sps.t.ppf(0.975, 2) * d.std(ddof=1) / math.sqrt(3)
    assert f["B.diff"] == pytest.approx(d.mean(), rel=1e-12)
    assert (f["B.ci_low"], f["B.ci_high"]) == pytest.approx((d.mean() - half, d.mean() + half))
    t = d.mean() / (d.std(ddof=1) / math.sqrt(3))
    assert f["B.t"] == pytest.approx(t) and f["B.dof"] == 2
    assert f["B.p"] == pytest.approx(2 * sps.t.sf(t, 2))
    assert f["B.p_wilcoxon"] == pytest.approx(0.25)  # 3 positive differences: 2/2^3
    assert f["B.ratio"] == pytest.approx(25.5 / 5.75)
    assert f["B.p_holm"] == f["B.p"]  # a family of one test
    assert math.isnan(row_of(rows, "ave_x", "f1")["B.p_holm"])  # per robot: not in it
    row = next(line for line in lines if line.startswith("| Ave_x | 10^-3 m | B | "))
    assert row.startswith(
        f"| Ave_x | 10^-3 m | B | {d.mean() * 1e3:.2f} [{(d.mean() - half) * 1e3:.3f}, "
    )
    assert (
        "- A seed 7: diverged: DivergenceError: simulation diverged at t = 1.0000 s, robot 0"
    ) in lines
    assert "Paired comparison against A" in md and "Holm" in md


def fake_logs(scale: float) -> dict[str, np.ndarray]:
    """Logs of 2 robots for 2 s with a velocity error that decays like exp(-t)."""
    t = np.arange(0.0, 2.0, 0.01)
    ref = np.zeros((len(t), 2, 5))
    ref[..., 3] = 1.0
    state = np.zeros_like(ref)
    state[..., 3] = 1.0 - scale * np.exp(-t)[:, None]
    state[..., 4] = 0.5 * scale * np.exp(-t)[:, None]
    tc = np.arange(0.0, 2.0, 0.001)
    torque = np.sign(np.sin(2 * np.pi * 50 * tc))[:, None] * np.ones((1, 4)) * scale
    return {"t": t, "state": state, "reference": ref, "t_control": tc, "torque": torque}


def test_velocity_error_peaks_are_the_max_of_the_mean_curves():
    ev, ew = velocity_error_peaks(fake_logs(0.4), tracking_start=0.5)
    assert ev == pytest.approx(0.4 * math.exp(-0.5))
    assert ew == pytest.approx(0.2 * math.exp(-0.5))


def test_write_comparison_files_round_trip(tmp_path):
    results = results_by_controller(hand_rows(), ["A", "B"])
    for runs in results.values():  # add the metrics the figures draw
        for run in runs:
            for name in ("ave_v", "tv_torque", "hf_share"):
                run["per_robot"][name] = [0.1, 0.2]
                run["mean"][name] = 0.15
    files = write_comparison(
        tmp_path,
        results,
        ["A", "B"],
        {"A": fake_logs(0.2), "B": fake_logs(0.4)},
        0.0,
        "hand",
        prefix="x_",
    )
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        f"x_{n}"
        for n in (
            "comparison.md",
            "comparison.csv",
            "comparison.json",
            "velocity_errors.png",
            "position_indices.png",
            "velocity_indices.png",
            "chattering.png",
        )
    )
    assert (tmp_path / "x_comparison.md").read_text() == files.markdown
    for back in (
        read_table_csv(tmp_path / "x_comparison.csv"),
        read_table_json(tmp_path / "x_comparison.json"),
    ):
        assert len(back) == len(files.rows)
        for got, want in zip(back, files.rows, strict=True):
            for k, v in want.items():
                if isinstance(v, float) and math.isnan(v):
                    assert math.isnan(got[k])
                else:
                    assert got[k] == v, k
    json.loads((tmp_path / "x_comparison.json").read_text())  # strict JSON


# ---------------------------------------------------------------------- the CLI itself

# A tiny paired comparison: no allocation phase (tracking from t = 0), robots starting
# near their slots, 1.5 s, in this process.
TINY = [
    "triangle_curve",
    "--controllers",
    "fsmc",
    "fagntsmc",
    "--seeds",
    "2",
    "--duration",
    "1.5",
    "--workers",
    "0",
    "--no-progress",
    "--set",
    "allocation.enabled=false",
    "--set",
    "initial.poses=[]",
]
OUTPUTS = (
    "runs.csv",
    "compare.json",
    "comparison.md",
    "comparison.csv",
    "comparison.json",
    "velocity_errors.png",
    "position_indices.png",
    "velocity_indices.png",
    "chattering.png",
)


@pytest.mark.slow
def test_cli_end_to_end_files_and_identical_numbers_on_rerun(tmp_path, capsys, unpadded):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*TINY, "--out", str(a)]) == 0
    printed = unpadded(capsys.readouterr().out)
    assert "| Target | Unit | Detection point | fsmc | fagntsmc |" in printed
    assert "| p (paired t) | p (Wilcoxon) | p (Holm) | pairs |" in printed
    for name in OUTPUTS:
        assert (a / name).is_file(), name
    logs = list((a / "runs").glob("*/log.npz"))
    assert len([p for p in logs if not p.parent.is_symlink()]) == 4  # runs/<run id>/
    # Beside each, its readable name, which the page links.
    named = sorted(p.parent.name for p in logs if p.parent.is_symlink())
    assert named == ["fagntsmc-seed0", "fagntsmc-seed1", "fsmc-seed0", "fsmc-seed1"]
    page = (a / "index.html").read_text()
    assert all(f'href="runs/{name}/"' in page for name in named)
    # The comparison's page links only files that exist in its folder.
    page = (a / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"#]+)"', page)
    assert "velocity_errors.png" in refs and "comparison.csv" in refs
    for ref in refs:
        assert not ref.startswith(("http:", "https:")) and (a / ref).exists(), ref
    settings = json.loads((a / "compare.json").read_text())
    assert settings["seeds"] == [0, 1]
    # Only --set: what the seeds change is the scenario's randomization section.
    assert settings["overrides"] == [["allocation.enabled", "false"], ["initial.poses", "[]"]]
    assert main([*TINY, "--out", str(b)]) == 0  # fresh runs, same seeds
    for name in ("comparison.md", "comparison.csv", "comparison.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    rows = read_table_csv(a / "comparison.csv")
    ave_x = next(r for r in rows if r["metric"] == "ave_x" and r["point"] == "f")
    assert ave_x["fsmc.n"] == 2 and ave_x["fagntsmc.n"] == 2
    assert 0 < ave_x["fsmc.mean"] < 0.5 and ave_x["fsmc.std"] > 0  # seeds differ
    assert 0 <= ave_x["fagntsmc.p"] <= ave_x["fagntsmc.p_holm"] <= 1
    assert ave_x["fagntsmc.n_pairs"] == 2 and ave_x["fagntsmc.ci_low"] < ave_x["fagntsmc.diff"]
    capsys.readouterr()
    # The same --out again: nothing left to run, same table.
    assert main([*TINY, "--out", str(a)]) == 0
    assert "4 already done" in capsys.readouterr().err
    assert (a / "comparison.csv").read_bytes() == (b / "comparison.csv").read_bytes()


@pytest.mark.parametrize(
    "extra, message",
    [
        (
            ["--controllers", "fsmc", "pid"],
            "error: --controllers: controller block 'pid': unknown name; known: fsmc, smc, "
            "smc_sat, fagntsmc, policy; or give path/to/file.py[:factory] or "
            "package.module:factory",
        ),
        (
            ["--controllers", "fsmc", "--seeds", "2"],
            "error: --controllers: need at least two to compare, got 1",
        ),
        (["--controllers", "fsmc", "fsmc"], "error: --controllers: 'fsmc' given twice"),
        (
            ["--controllers", "fsmc", "smc", "--seeds", "0"],
            "error: --seeds: must be at least 1, got 0",
        ),
        (
            ["--controllers", "fsmc", "smc", "--seeds", "two"],
            "error: argument --seeds: invalid int value: 'two' (see --help)",
        ),
        (
            ["--controllers", "fsmc", "smc", "--duration", "-1"],
            "error: --duration: must be a positive number of seconds, got -1.0",
        ),
        (
            ["--controllers", "fsmc", "smc", "--set", "controller.rate=5"],
            "error: --set: controller.rate: unknown scenario field (did you mean "
            "'controller.rate_hz'?)",
        ),
        (
            ["--controllers", "fsmc", "smc", "--set", "simulation.seed=3"],
            "error: --set: simulation.seed: the seeds are set by --seeds/--first-seed",
        ),
        (
            ["--controllers", "fsmc", "smc", "--set", "robot.mass=-1"],
            "error: robot.mass: must be positive, got -1.0",
        ),
        (
            ["--controllers", "fsmc", "smc", "--set", "randomization.enabled=false"],
            "error: --set: randomization.enabled: every seed of a study applies the "
            "randomization; set its factors (randomization.start_jitter, ...) instead",
        ),
        (
            ["--controllers", "fsmc", "smc", "--set", "initial.jitter=[0.1, 0.1, 0]"],
            "error: --set: initial.jitter: moved to randomization.start_jitter (applied to "
            "seeded runs; docs/comparison.md)",
        ),
        (
            [
                "--controllers",
                "fsmc",
                "smc",
                "--seeds",
                "3",
                "--set",
                "randomization.start_jitter=[0, 0, 0]",
                "--set",
                "randomization.disturbance_phase=false",
            ],
            "error: --seeds: the 3 seeds would be 3 identical runs: "
            "randomization.start_jitter is [0, 0, 0], randomization.disturbance_phase is "
            "false, environment.sensor_noise is all 0; set a randomization field "
            "(docs/comparison.md) or pass --allow-identical-seeds",
        ),
        (
            [
                "--controllers",
                "fsmc",
                "smc",
                "--set",
                "randomization.start_jitter=[0, 0, 0]",
                "--set",
                "disturbance.scale=0",
            ],
            "error: --seeds: the 5 seeds would be 5 identical runs: "
            "randomization.start_jitter is [0, 0, 0], disturbance.scale is 0, "
            "environment.sensor_noise is all 0; set a randomization field "
            "(docs/comparison.md) or pass --allow-identical-seeds",
        ),
    ],
)
def test_bad_input_one_line_exit_2(extra, message, capsys, tmp_path):
    rc = main(["triangle_curve", *extra, "--out", str(tmp_path / "o"), "--workers", "0"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.rstrip("\n").splitlines()[-1] == message
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_unknown_scenario_exit_2(capsys):
    assert main(["no_such_scenario", "--controllers", "fsmc", "smc"]) == 2
    assert capsys.readouterr().err.startswith("error: scenario: unknown scenario 'no_such")


def test_duration_shorter_than_initialization_is_explained(tmp_path, capsys):
    rc = main(
        [
            "triangle_line",
            "--controllers",
            "fsmc",
            "smc",
            "--seeds",
            "1",
            "--duration",
            "0.2",
            "--workers",
            "0",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 2
    assert (
        capsys.readouterr()
        .err.splitlines()[-1]
        .startswith(
            "error: --duration: 0.2 s ends before the tracking phase starts (initialization takes "
        )
    )


@pytest.mark.slow
def test_python_m_compare_unknown_controller_real_process():
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "formation_drake.compare",
            "triangle_curve",
            "--controllers",
            "fsmc",
            "lqr",
        ],
        capture_output=True,
        text=True,
        cwd=root,
        timeout=120,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 2
    assert proc.stderr == (
        "error: --controllers: controller block 'lqr': unknown name; known: fsmc, smc, "
        "smc_sat, fagntsmc, policy; or give path/to/file.py[:factory] or "
        "package.module:factory\n"
    )


def test_help_states_the_defaults_that_the_code_applies(capsys):
    # The pairing defaults and the --actual-environment settings that --help prints are
    # the values a seeded run and comparison_overrides actually use.
    import yaml

    from formation_drake.batch.overrides import ACTUAL_ENVIRONMENT
    from formation_drake.scenario import RandomizationConfig

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out

    def shown(key: str):
        found = re.search(rf"^\s+{re.escape(key)}=(\[[^\]]*\]|\S+)", text, re.MULTILINE)
        assert found, f"--help does not state {key}"
        return yaml.safe_load(found.group(1))

    r = RandomizationConfig()
    assert shown("randomization.start_jitter") == r.start_jitter == [0.2, 0.2, 0.1]
    assert shown("randomization.disturbance_phase") is r.disturbance_phase is True
    assert shown("randomization.sensor_noise") is r.sensor_noise is True
    for key, value in ACTUAL_ENVIRONMENT:
        assert shown(key) == yaml.safe_load(value), key
    assert shown("environment.torque_limit") == 30
    # triangle_line sets none of them itself, so all of them apply.
    assert comparison_overrides("triangle_line", actual_environment=True) == ACTUAL_ENVIRONMENT


def test_parse_sets_and_overrides_order():
    sets = parse_sets(["disturbance.scale=2", "randomization.start_jitter=[0.1, 0.1, 0]"])
    assert sets == [("disturbance.scale", "2"), ("randomization.start_jitter", "[0.1, 0.1, 0]")]
    overrides = comparison_overrides("triangle_line", sets, actual_environment=True)
    assert overrides[-2:] == tuple(sets) and overrides[0][0] == "environment.sensor_noise"
    with pytest.raises(UserError, match="expected KEY=VALUE"):
        parse_sets(["disturbance.scale"])


def test_reproduce_verdict_rules():
    from analysis.reproduce import Contrast, claim_verdict

    better = Contrast(1.0, 0.1, 10.0, 1.0, 0.001)  # FSMC lower, significant, 10x
    weak = Contrast(1.0, 0.1, 1.2, 0.3, 0.3)  # FSMC lower, not significant
    worse = Contrast(1.0, 0.1, 0.5, 0.1, 0.01)  # F lower, significant
    assert better.outcome == "fsmc*" and weak.outcome == "fsmc" and worse.outcome == "other*"
    v = claim_verdict([("line", better), ("curve", better)], True, 9.4)
    assert v.startswith("**reproduced** (line: FSMC lower, p = 0.0010*;")
    assert "F/FSMC = 10x, 10x (paper 9.4x)" in v and "absent" not in v
    v = claim_verdict([("line", better), ("curve", worse)], True, 9.4)
    assert v.startswith("**partly**")
    v = claim_verdict([("line", weak), ("curve", worse)], True, 170.0)
    assert v.startswith("**partly**")
    v = claim_verdict([("line", worse), ("curve", worse)], True, 170.0)
    assert v.startswith("**not reproduced**") and "order-of-magnitude gap is absent" in v
    # Where the paper marks no significance, any significant difference contradicts it.
    assert claim_verdict([("line", weak), ("curve", weak)], False, 1.1).startswith(
        "**reproduced**"
    )
    assert claim_verdict([("line", weak), ("curve", better)], False, 1.1).startswith(
        "**not reproduced**"
    )
