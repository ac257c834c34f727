"""What the cbf safety filter costs a simulation: wall time with / without it against N.

    python -m analysis.bench_safety_filter_sim [--sizes 100 300 1000] [--duration 5]
        [--repeats 2] [--out analysis/results/safety_filter_sim_benchmark.json]

For N = 100, 300 and 1000: grid_300 with N robots (a block of robots 1 m apart, 3 m
behind their slots, on a gentle curve), simulated without a filter and with
``safety_filter: cbf`` (its defaults),
fsmc at 1 kHz, each scenario's fused RK2 plant, no Meshcat. The two are alternated
`repeats` times in this one process (so that the machine's load hits both alike) and
the median wall time of each is taken (`RunResult.wall_time`: initialization,
allocation and integration; and the CPU time of the simulate call, steadier on a shared
machine); the ratio with / without is the figure of merit
(docs/safety.md "Cost"; targets <= 1.3 at N = 100, <= 1.5 at 300, <= 2.0 at 1000). The
kernel's own mean time per tick (`CbfSafetyFilter.time_per_tick`) and the number of
barrier rows per robot say where the time goes. The compiled kernel is compiled once by
a short warm-up run before anything is timed. Prints a table and writes JSON
atomically.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet
from formation_drake.atomic_io import write_json

# grid_300 at every N: its 1 m spacing leaves the filter's default distances free (the
# 0.5 m of wedge_1000 is less than the 0.5 m + 2 x 0.1 m the filter keeps between the
# points ahead of the axles: there it would push the formation apart at every tick).
SCENARIOS = {100: ("grid_300", 100), 300: ("grid_300", None), 1000: ("grid_300", 1000)}
TARGETS = {100: 1.3, 300: 1.5, 1000: 2.0}
DEFAULT_OUT = Path(__file__).parent / "results" / "safety_filter_sim_benchmark.json"


def scenario(n: int, duration: float, with_filter: bool):
    """The N-robot scenario for `duration` s, with or without the cbf filter."""
    from formation_drake.blocks import BlockSpec
    from formation_drake.scenario import apply_block_spec, load_scenario

    name, robots = SCENARIOS[n]
    s = load_scenario(name)
    if robots is not None:
        s.formation.num_robots = robots
    s.simulation.duration = duration
    if with_filter:
        apply_block_spec(s, "safety_filter", BlockSpec("cbf"))
    return s


def time_one(n: int, duration: float, with_filter: bool) -> dict:
    """One timed simulation; the filter's numbers when it is on."""
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    built = build_diagram(scenario(n, duration, with_filter))
    c0 = time.process_time()
    result = simulate(built)
    cpu = time.process_time() - c0
    # CPU time of the simulate call (logs and metrics included): on a machine shared with
    # other jobs it is steadier than the wall time.
    out = {"wall_s": result.wall_time, "cpu_s": cpu, "num_robots": built.num_robots}
    if with_filter:
        system = built.systems["cbf_safety_filter"]
        sf = result.metrics["safety_filter"]
        out["kernel_us_per_tick"] = system.time_per_tick() * 1e6
        out["ticks"] = system.ticks
        out["intervened_share"] = sf["intervened_share"]
        rows = result.logs.get("safety_constraints")
        out["mean_rows_per_robot"] = float(np.mean(rows)) if rows is not None else None
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the sizes, print the table, write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=sorted(SCENARIOS))
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=2)
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    waited = wait_for_quiet(args.max_wait)
    time_one(100, 0.01, True)  # compile the kernel before anything is timed
    rows = []
    for n in args.sizes:
        runs = {False: [], True: []}
        for _ in range(args.repeats):
            for with_filter in (False, True):
                runs[with_filter].append(time_one(n, args.duration, with_filter))
        plain = statistics.median(r["wall_s"] for r in runs[False])
        filtered = statistics.median(r["wall_s"] for r in runs[True])
        plain_cpu = statistics.median(r["cpu_s"] for r in runs[False])
        filtered_cpu = statistics.median(r["cpu_s"] for r in runs[True])
        last = runs[True][-1]
        row = {
            "num_robots": n,
            "scenario": SCENARIOS[n][0],
            "duration_s": args.duration,
            "without_s": plain,
            "with_s": filtered,
            "ratio": filtered / plain,
            "without_cpu_s": plain_cpu,
            "with_cpu_s": filtered_cpu,
            "cpu_ratio": filtered_cpu / plain_cpu,
            "target_ratio": TARGETS.get(n),
            "kernel_us_per_tick": statistics.median(r["kernel_us_per_tick"] for r in runs[True]),
            "mean_rows_per_robot": last["mean_rows_per_robot"],
            "intervened_share": last["intervened_share"],
            "all_without_s": [r["wall_s"] for r in runs[False]],
            "all_with_s": [r["wall_s"] for r in runs[True]],
        }
        rows.append(row)
        print(
            f"N = {n:5d}: without {plain:7.2f} s, with cbf {filtered:7.2f} s, ratio "
            f"{row['ratio']:.2f} (CPU time {row['cpu_ratio']:.2f}; target <= "
            f"{TARGETS.get(n, float('nan')):g}); kernel "
            f"{row['kernel_us_per_tick']:.0f} us/tick, {row['mean_rows_per_robot']:.1f} "
            f"rows/robot, acted in {100 * row['intervened_share']:.1f} % of samples",
            flush=True,
        )
    info = machine_info()
    info["waited_for_quiet_s"] = waited
    write_json(args.out, {"machine": info, "rows": rows})
    print(f"machine: {info['cpu']}, {info['cores']} cores, load {info['load_average_1_5_15min']}")
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
