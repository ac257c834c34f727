"""`tune` end to end, in this process: bad input, resume, interrupt, held-out seeds."""

import json
from pathlib import Path

import optuna
import pytest

from formation_drake.batch import read_table
from formation_drake.cli import tune
from formation_drake.tuning import optuna_study as tuner

ROOT = Path(__file__).resolve().parents[1]
KANAYAMA = str(ROOT / "examples" / "kanayama.py")
# The paper's 3-robot line without the allocation phase, robots near their slots with a
# small seeded jitter: 1 s runs that track from t = 0.
SETS = [
    "--set",
    "allocation.enabled=false",
    "--set",
    "initial.poses=[]",
    "--set",
    "randomization.start_jitter=[0.05,0.05,0.02]",
    "--set",
    "randomization.disturbance_phase=false",
]


@pytest.fixture
def space(tmp_path):
    path = tmp_path / "space.yaml"
    path.write_text("k_x: {low: 1.0, high: 6.0}\nk_theta: {low: 4.0, high: 16.0, log: true}\n")
    return path


def _argv(out, space, *extra, trials="2"):
    return [
        "triangle_line",
        "--controller",
        KANAYAMA,
        "--space",
        str(space),
        "--trials",
        trials,
        "--seeds",
        "2",
        "--test-seeds",
        "1",
        "--duration",
        "1",
        "--workers",
        "0",
        "--no-progress",
        "--allow-failures",  # 1 s runs cannot settle: verdict failures, not the point here
        "--out",
        str(out),
        *SETS,
        *extra,
    ]


def _error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--objective", "ave_q"], "error: --objective: unknown metric 'ave_q' (did you mean"),
        (
            ["--constraint", "tv_torque<<3000"],
            "error: --constraint: cannot parse 'tv_torque<<3000'",
        ),
        (["--trials", "0"], "error: --trials: the budget must be at least 1 trial, got 0"),
        (
            ["--first-seed", "0", "--test-seeds", "2"],
            "error: --test-seeds: the held-out seeds 0..1 overlap the training seeds 0..1",
        ),
        (
            ["--storage", "postgresql://nobody@127.0.0.1:1/study"],
            "error: --storage: cannot open 'postgresql://nobody@127.0.0.1:1/study'",
        ),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_study_file(tmp_path, space, capsys, extra, message):
    out = tmp_path / "study"
    assert tune.main(_argv(out, space, *extra)) == 2
    assert _error_line(capsys).startswith(message)
    assert not (out / "study.db").exists()


def test_a_range_with_low_above_high_and_a_block_without_ranges(tmp_path, space, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("k_x: {low: 5, high: 2}\n")
    out = tmp_path / "study"
    argv = _argv(out, space)
    argv[argv.index("--space") + 1] = str(bad)
    assert tune.main(argv) == 2
    assert _error_line(capsys) == f"error: --space {bad}: k_x: low 5 must be below high 2"
    block = tmp_path / "plain.py"
    block.write_text(_PLAIN_BLOCK, encoding="utf-8")
    argv = _argv(out, space)
    i = argv.index("--space")
    del argv[i : i + 2]
    argv[argv.index("--controller") + 1] = str(block)
    assert tune.main(argv) == 2
    line = _error_line(capsys)
    assert line.startswith("error: --controller: block 'plain' declares no search range")
    assert "--space FILE.yaml" in line
    assert not (out / "study.db").exists()


_PLAIN_BLOCK = '''
"""A block whose parameter declares no search range."""
from formation_drake.blocks import block

@block("controller", name="plain", params={"gain": 1.0})
def plain(ctx):
    raise NotImplementedError
'''


def test_an_unreachable_scheduler_is_one_line_and_no_study_file(
    tmp_path, space, capsys, monkeypatch
):
    import distributed

    def refuse(address, timeout=None):
        raise OSError(f"Timed out trying to connect to {address} after {timeout}")

    monkeypatch.setattr(distributed, "Client", refuse)
    out = tmp_path / "study"
    argv = _argv(out, space, "--scheduler", "tcp://127.0.0.1:1")
    argv.remove("--workers")
    argv.remove("0")
    assert tune.main(argv) == 2
    assert _error_line(capsys).startswith(
        "error: --scheduler: cannot connect to 'tcp://127.0.0.1:1'"
    )
    assert not (out / "study.db").exists()


def _study(out):
    storage = f"sqlite:///{out / 'study.db'}"
    (summary,) = optuna.get_all_study_summaries(storage)
    return optuna.load_study(study_name=summary.study_name, storage=storage)


def test_resume_interrupt_and_held_out_seeds(tmp_path, space, capsys, monkeypatch):
    out = tmp_path / "study"
    assert tune.main(_argv(out, space, trials="2")) == 0
    study = _study(out)
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert study.trials[0].user_attrs["default"]  # trial 0 is the block's defaults
    seeds = sorted(r["seed"] for r in read_table(out / "runs.csv"))
    # 2 trials x 2 training seeds, then seed 0 for the selection and the defaults (one
    # run when the defaults are selected).
    assert seeds[-4:] == [1000, 1000, 1001, 1001] and set(seeds[:-4]) == {0}

    # Ctrl-C during the fourth trial's runs: the third is kept, the fourth is marked.
    real = tuner.run_many
    calls = []

    def interrupt_on_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tuner, "run_many", interrupt_on_second)
    assert tune.main(_argv(out, space, trials="5")) == 130
    study = _study(out)
    states = [t.state.name for t in study.trials]
    assert states == ["COMPLETE", "COMPLETE", "COMPLETE", "FAIL"]
    assert study.trials[3].user_attrs["interrupted"]
    interrupted = dict(study.trials[3].params)

    # The same command resumes: the interrupted trial's params run again, first.
    monkeypatch.setattr(tuner, "run_many", real)
    capsys.readouterr()
    assert tune.main(_argv(out, space, trials="5")) == 0
    assert "study resumed" in capsys.readouterr().err
    study = _study(out)
    assert [t.state.name for t in study.trials].count("COMPLETE") == 5
    assert study.trials[4].params == interrupted
    assert study.trials[4].user_attrs["repeats"] == 3

    # Selection never saw the held-out seed: no trial ran it, the held-out runs only it.
    info = json.loads((out / "tune.json").read_text())
    rows = {r["run_id"]: r for r in read_table(out / "runs.csv")}
    trained = {rows[rid]["seed"] for t in study.trials for rid in t.user_attrs.get("run_ids", [])}
    assert trained == {1000, 1001}
    held = info["held_out"]
    assert {rows[rid]["seed"] for rid in held["tuned_run_ids"]} == {0}
    assert held["seeds"] == [0] and held["tuned_mean"][0] == held["tuned"][0][0]
    best = info["best"]
    assert best["training"]["mean.ave_c"] == min(t.values[0] for t in study.trials if t.values)
    # The reported number is that run's metric, as run --seed 0 would compute it.
    (rid,) = held["tuned_run_ids"]
    assert rows[rid]["mean.ave_c"] == held["tuned"][0][0]
    for name in ("best.yaml", "trials.csv", "index.html", "history.png", "slices.png"):
        assert (out / name).is_file(), name
    assert "kanayama_tuned" in (out / "best.yaml").read_text()

    # run --controller best.yaml repeats held-out seed 0 to the last digit.
    from formation_drake.cli import run

    argv = ["triangle_line", "--controller", str(out / "best.yaml"), "--seed", "0"]
    argv += ["--duration", "1", "--no-meshcat", "--no-wait", "--out", str(tmp_path / "run")]
    argv += [*SETS, "--allow-failures"]  # 1 s may not settle: the verdict is not the point
    assert run.main(argv) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["mean"]["ave_c"] == held["tuned"][0][0]


def test_the_storage_given_by_url_resumes_the_same_study(tmp_path, space, capsys):
    out = tmp_path / "study"
    assert tune.main(_argv(out, space, trials="1")) == 0
    capsys.readouterr()
    argv = _argv(out, space, "--storage", f"sqlite:///{out / 'study.db'}", trials="1")
    assert tune.main(argv) == 0  # same settings, given storage: resumes, nothing to do
    assert "study resumed" in capsys.readouterr().err


def test_a_combination_the_block_refuses_is_pruned_without_runs(tmp_path):
    argv = ["triangle_line", "--controller", "fsmc", "--workers", "0", *SETS]
    setup = tune.prepare(tune.build_parser().parse_args(argv))
    values = setup.default_values()
    assert tuner.invalid_reason(setup, values) is None
    values["fuzzy.linear.q_min"], values["fuzzy.linear.q_max"] = 5.0, 1.0
    assert "fuzzy.linear.q_min" in tuner.invalid_reason(setup, values)


def test_a_missing_block_spec_file_is_one_line(capsys, tmp_path):
    argv = ["triangle_line", "--controller", str(tmp_path / "best.yaml"), *SETS]
    assert tune.main(argv) == 2
    assert _error_line(capsys).startswith("error: --controller: no such block spec file")


def test_a_trial_left_running_by_a_killed_process_is_failed_and_queued_again(tmp_path, space):
    argv = ["triangle_line", "--controller", KANAYAMA, "--space", str(space), *SETS]
    setup = tune.prepare(tune.build_parser().parse_args(argv))
    url = f"sqlite:///{tmp_path / 'study.db'}"
    study, resumed = tuner.open_study(setup, url, 0, 3)
    assert not resumed
    distributions = {p.path: p.distribution() for p in setup.parameters}
    study.ask(distributions)  # trial 0, the defaults: never told (the process died)
    study, resumed = tuner.open_study(setup, url, 0, 3)
    assert resumed and tuner.recover_interrupted(study) == 1
    stale = study.trials[0]
    assert stale.state.name == "FAIL" and stale.user_attrs["interrupted"]
    assert not tuner.counted(stale)
    again = study.ask(distributions)  # the queued repeat comes first
    assert again.params == stale.params and again.user_attrs["repeats"] == 0
