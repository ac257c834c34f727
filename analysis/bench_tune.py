"""Tuning throughput: trials per hour at N = 3 on a LocalCluster of 1 and of 2 workers.

    python -m analysis.bench_tune [--trials 6] [--seeds 3] [--duration 12]
                                  [--controller fsmc] [--workers 1 2] [--out FILE]

Each trial of `formation_drake.cli.tune` runs its training seeds as one Dask batch, so a
trial takes about the longest of its seeds' runs when there are as many workers as
seeds. The study is the paper's 3-robot curve (triangle_curve: allocation phase, then
tracking), fsmc's declared search space, the default objective (mean.ave_c), K training
seeds of ``--duration`` simulated seconds. For each worker count a fresh study runs in
a temporary folder with the sampler seed 0, so both counts evaluate the same first
trials; the clock runs from the first trial's ask to the last trial's tell (the cluster
is started, and its workers warmed by one run each, before), and separately around the
cluster's start-up. Writes JSON atomically to analysis/results/tune_benchmark.json with
the machine's load before and after.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from analysis.bench_simulation import machine_info
from formation_drake.atomic_io import write_json

RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "tune_benchmark.json"


def measure(args: argparse.Namespace, workers: int) -> dict:
    """One study of `args.trials` trials on a fresh LocalCluster of `workers` workers."""
    from formation_drake.batch import _Cluster as Cluster
    from formation_drake.batch import run_many
    from formation_drake.cli import tune
    from formation_drake.tuning import optuna_study as tuner

    with tempfile.TemporaryDirectory(prefix="bench-tune-") as tmp:
        out = Path(tmp)
        argv = [
            "triangle_curve",
            "--controller",
            args.controller,
            "--trials",
            str(args.trials),
            "--seeds",
            str(args.seeds),
            "--duration",
            repr(args.duration),
            "--workers",
            str(workers),
            "--no-progress",
        ]
        setup = tune.prepare(tune.build_parser().parse_args(argv), "bench")
        t0 = time.perf_counter()
        cluster = Cluster(None, workers, None)
        startup = time.perf_counter() - t0
        try:
            warm = [
                tuner.trial_run_spec(setup, setup.default_values(), 10_000 + k)
                for k in range(workers)
            ]
            t0 = time.perf_counter()
            run_many(warm, out / "warm.csv", client=cluster.client, progress=False)
            warmup = time.perf_counter() - t0
            study, _ = tuner.open_study(setup, f"sqlite:///{out / 'study.db'}", 0, args.trials)
            evaluate = tuner.batch_evaluator(out, workers, cluster.client)
            cpu0, t0 = os.times(), time.perf_counter()
            tuner.optimize(setup, study, args.trials, evaluate, progress=False)
            wall = time.perf_counter() - t0
            cpu1 = os.times()
        finally:
            cluster.close()
        states = [t.state.name for t in study.trials]
    return {
        "workers": workers,
        "cluster_startup_s": startup,
        "warmup_s": warmup,
        "trials": args.trials,
        "wall_s": wall,
        "s_per_trial": wall / args.trials,
        "trials_per_hour": 3600.0 * args.trials / wall,
        "runs_per_hour": 3600.0 * args.trials * args.seeds / wall,
        "this_process_cpu_s": (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system),
        "states": {s: states.count(s) for s in sorted(set(states))},
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_tune`."""
    p = argparse.ArgumentParser(prog="python -m analysis.bench_tune", description=__doc__)
    p.add_argument("--trials", type=int, default=6)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--duration", type=float, default=12.0)
    p.add_argument("--controller", default="fsmc")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = p.parse_args(argv)
    result: dict = {
        "machine": machine_info(),
        "scenario": "triangle_curve",
        "num_robots": 3,
        "controller": args.controller,
        "seeds_per_trial": args.seeds,
        "duration_s": args.duration,
        "measurements": [],
    }
    for workers in args.workers:
        m = measure(args, workers)
        result["measurements"].append(m)
        print(
            f"{workers} worker(s): {m['trials']} trials in {m['wall_s']:.1f} s = "
            f"{m['trials_per_hour']:.0f} trials/h ({m['runs_per_hour']:.0f} runs/h; "
            f"load after {m['load_average_after'][0]})"
        )
    write_json(args.out, result)
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
