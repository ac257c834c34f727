"""`compare --tune-budget`: every controller tuned alike, then compared on held-out seeds."""

import json

import optuna

from formation_drake.batch import read_table
from formation_drake.cli.compare import main as compare_main

TUNE_SETS = [
    "--set",
    "allocation.enabled=false",
    "--set",
    "initial.poses=[]",
    "--set",
    "randomization.start_jitter=[0.05,0.05,0.02]",
]


def test_tune_budget_tunes_every_controller_alike_then_compares_on_held_out_seeds(tmp_path):
    out = tmp_path / "ab"
    argv = ["triangle_line", "--controllers", "fsmc", "smc", "--tune-budget", "2"]
    argv += ["--tune-seeds", "1", "--seeds", "2", "--duration", "1", "--workers", "0"]
    argv += ["--no-progress", "--out", str(out), *TUNE_SETS]
    argv += ["--allow-failures"]  # 1 s runs cannot settle: verdict failures, not the point
    assert compare_main(argv) == 0
    info = json.loads((out / "compare.json").read_text())
    assert set(info["tuned"]) == {"fsmc", "smc"}
    for name in ("fsmc", "smc"):
        storage = f"sqlite:///{out / f'tune-{name}' / 'study.db'}"
        (summary,) = optuna.get_all_study_summaries(storage)
        study = optuna.load_study(study_name=summary.study_name, storage=storage)
        ran = [t for t in study.trials if not t.user_attrs.get("invalid")]
        assert len(ran) == 2  # the same budget for both
        trained = {r["seed"] for r in read_table(out / f"tune-{name}" / "runs.csv")}
        assert trained == {1000}  # the same training seed, never a compared one
    md = (out / "comparison.md").read_text()
    assert "- tuned fsmc (trial " in md and "- tuned smc (trial " in md
    assert {r["seed"] for r in read_table(out / "runs.csv")} == {0, 1}


def test_tune_budget_seeds_must_not_overlap(tmp_path, capsys):
    argv = ["triangle_line", "--controllers", "fsmc", "smc", "--tune-budget", "2"]
    argv += ["--tune-first-seed", "1", "--tune-seeds", "2", "--seeds", "2", *TUNE_SETS]
    assert compare_main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --tune-first-seed: the training seeds 1..2 overlap the compared")
    assert not (tmp_path / "x").exists()
