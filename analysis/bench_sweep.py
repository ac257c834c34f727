"""Sweep throughput: 100 short runs serially vs on a 2-worker LocalCluster.

    python -m analysis.bench_sweep [--runs 100] [--duration 1] [--workers 2] [--out FILE]

Each run is the paper's 3-robot line (triangle_line) without the allocation phase (so
every run has a tracking phase and its metrics), robots near their slots with a seeded
jitter, simulated for 1 s at 1 kHz; run k has seed k. The same 100 specs are executed by
`formation_drake.batch.run_many`

* serially in this process (``workers=0``), after one warm-up run;
* on a LocalCluster of 2 single-threaded worker processes on 127.0.0.1, timed three
  ways: from nothing (cluster start-up, worker imports and the runs: what a user of
  `sweep` waits), with the cluster already up (worker imports and runs), and with warm
  workers (one warm-up run per worker first: the steady state of a long sweep);
* then in `--rounds` alternating chunks (serial, warm cluster, serial, ...), so that the
  two modes see the same background load on a shared machine.

Prints the speed-ups against the ideal 2x and writes JSON atomically to
analysis/results/sweep_benchmark.json. Each mode writes its own table in a temporary
folder; the rows of the serial and the warm cluster table are checked to be equal.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from formation_drake.batch import RunSpec, row_to_metrics, run_many

RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "sweep_benchmark.json"
BASE = (
    ("allocation.enabled", "false"),
    ("initial.poses", "[]"),
    ("randomization.start_jitter", "[0.05, 0.05, 0.02]"),
    ("randomization.disturbance_phase", "false"),
)


def specs_for(runs: int, duration: float, first_seed: int = 0) -> list[RunSpec]:
    """`runs` specs of the short benchmark run, seeds first_seed, first_seed + 1, ..."""
    return [
        RunSpec("triangle_line", BASE, seed=first_seed + k, duration=duration) for k in range(runs)
    ]


def _timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_sweep`."""
    from distributed import Client, LocalCluster

    from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(
        prog="python -m analysis.bench_sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="interleaved serial/cluster rounds after the three timed modes",
    )
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    machine = machine_info()
    specs = specs_for(args.runs, args.duration)
    warm = specs_for(args.workers, args.duration, first_seed=10_000)
    w = args.workers
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_many(warm[:1], tmp / "warm_serial.csv", workers=0, progress=False)
        c0 = time.process_time()
        serial_s, serial_rows = _timed(
            lambda: run_many(specs, tmp / "serial.csv", workers=0, progress=False)
        )
        serial_cpu_s = time.process_time() - c0
        print(
            f"serial, in-process: {serial_s:.2f} s ({serial_s / args.runs * 1e3:.0f} ms/run)",
            flush=True,
        )
        cold_s, _ = _timed(lambda: run_many(specs, tmp / "cold.csv", workers=w, progress=False))
        print(f"{w} workers from nothing (start-up included): {cold_s:.2f} s", flush=True)

        t0 = time.perf_counter()
        cluster = LocalCluster(
            n_workers=w,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
        startup_s = time.perf_counter() - t0
        try:
            up_s, _ = _timed(
                lambda: run_many(specs, tmp / "up.csv", client=client, progress=False)
            )
            print(
                f"{w} workers, cluster up ({startup_s:.2f} s start-up not counted): {up_s:.2f} s",
                flush=True,
            )
            # One warm-up run per worker (imports, fuzzy table), then the timed sweep.
            run_many(warm, tmp / "warm.csv", client=client, progress=False)
            cpu0 = sum(client.run(time.process_time).values())
            warm_s, warm_rows = _timed(
                lambda: run_many(specs, tmp / "warm_cluster.csv", client=client, progress=False)
            )
            warm_worker_cpu_s = sum(client.run(time.process_time).values()) - cpu0
            print(f"{w} workers, warm: {warm_s:.2f} s", flush=True)
            # Serial and warm cluster in alternation, a chunk at a time: both modes then
            # see nearly the same background load, whatever else runs on the machine.
            rounds = []
            chunk = max(args.runs // args.rounds, 1)
            for r in range(args.rounds):
                part = specs_for(chunk, args.duration, first_seed=20_000 + r * chunk)
                load = os.getloadavg()[0]
                ts, _ = _timed(
                    lambda part=part, r=r: run_many(
                        part, tmp / f"round{r}_serial.csv", workers=0, progress=False
                    )
                )
                tc, _ = _timed(
                    lambda part=part, r=r: run_many(
                        part, tmp / f"round{r}_cluster.csv", client=client, progress=False
                    )
                )
                rounds.append(
                    {
                        "runs": chunk,
                        "serial_s": ts,
                        "cluster_s": tc,
                        "speedup": ts / tc,
                        "load_average_1min": round(load, 2),
                    }
                )
                print(
                    f"round {r}: {chunk} runs serial {ts:.2f} s, {w} warm workers {tc:.2f} s: "
                    f"{ts / tc:.2f}x (load {load:.2f})",
                    flush=True,
                )
        finally:
            client.close()
            cluster.close()
    for a, b in zip(serial_rows, warm_rows, strict=True):
        np.testing.assert_equal(row_to_metrics(a), row_to_metrics(b))
    failed = sum(r["status"] != "ok" for r in serial_rows)
    ideal = float(w)
    result = {
        "runs": args.runs,
        "duration_s": args.duration,
        "workers": w,
        "failed_runs": failed,
        "serial_s": serial_s,
        "serial_ms_per_run": serial_s / args.runs * 1e3,
        "serial_cpu_s": serial_cpu_s,
        # CPU the workers spent on the warm sweep: above serial_cpu_s is Dask's overhead.
        "warm_workers_cpu_s": warm_worker_cpu_s,
        "cluster_startup_s": startup_s,
        "cluster_from_nothing_s": cold_s,
        "cluster_up_s": up_s,
        "cluster_warm_s": warm_s,
        "speedup_from_nothing": serial_s / cold_s,
        "speedup_cluster_up": serial_s / up_s,
        "speedup_warm": serial_s / warm_s,
        "ideal_speedup": ideal,
        # Target: within 1.2x of the ideal, i.e. a speed-up of at least ideal / 1.2.
        "target_speedup": ideal / 1.2,
        "rows_equal_serial": True,
        "interleaved_rounds": rounds,
        "interleaved_speedup": sum(x["serial_s"] for x in rounds)
        / sum(x["cluster_s"] for x in rounds),
        "interleaved_median_round_speedup": float(np.median([x["speedup"] for x in rounds])),
    }
    print(
        f"speed-up vs serial (ideal {ideal:g}x, target >= {ideal / 1.2:.2f}x): "
        f"from nothing {result['speedup_from_nothing']:.2f}x, cluster up "
        f"{result['speedup_cluster_up']:.2f}x, warm {result['speedup_warm']:.2f}x"
    )
    print(f"CPU: serial {serial_cpu_s:.2f} s, warm workers together {warm_worker_cpu_s:.2f} s")
    print(
        f"interleaved rounds: {result['interleaved_speedup']:.2f}x overall, median round "
        f"{result['interleaved_median_round_speedup']:.2f}x"
    )
    write_json(
        args.out,
        {
            "machine": machine,
            "load_average_after": [round(v, 2) for v in os.getloadavg()],
            **result,
        },
    )
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
