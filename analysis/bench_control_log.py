"""What the control-signal log costs, and what its period does to the chattering metrics.

    python -m analysis.bench_control_log [--sizes 3 300] [--duration 10] [--out FILE]

For each N (triangle_curve, grid_300) and each `simulation.control_log_period` in
PERIODS, one fsmc run: the CPU time of `simulate` (integration, log collection and
metrics) and the two chattering metrics of the paper's Table 2 / Fig. 10 (mean over the
robots): the torque total variation per second (tv_torque) and the share of torque energy
above the chattering cut-off (hf_share). Writes JSON atomically to
analysis/results/control_log_benchmark.json.

The speed-loop torques switch at the 1 kHz control rate (sgn(s)); a log sampled slower
sees an aliased torque, so both metrics change with the period: the table shows by how
much, and the cost of keeping the control rate.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet

SCENARIOS = {3: "triangle_curve", 300: "grid_300"}
PERIODS = (0.001, 0.002, 0.005, 0.01)
DEFAULT_OUT = Path(__file__).parent / "results" / "control_log_benchmark.json"


def run_one(n: int, duration: float, period: float) -> dict:
    """One run of the N-robot scenario with control_log_period = `period`."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(SCENARIOS[n])
    s.simulation.duration = duration
    s.simulation.control_log_period = period
    built = build_diagram(s)
    c0 = time.process_time()
    w0 = time.perf_counter()
    r = simulate(built)
    mean = r.metrics.get("mean", {})
    return {
        "num_robots": n,
        "scenario": s.name,
        "duration_s": duration,
        "control_log_period_s": period,
        "simulate_cpu_s": time.process_time() - c0,
        "simulate_wall_s": time.perf_counter() - w0,
        "tv_torque": mean.get("tv_torque"),
        "hf_share": mean.get("hf_share"),
        "ave_x": mean.get("ave_x"),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_control_log`."""
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(prog="python -m analysis.bench_control_log", description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 300], choices=sorted(SCENARIOS))
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    machine = machine_info()
    rows = []
    print(f"{'N':>4} {'period s':>9} {'CPU s':>7} {'wall s':>7} {'tv_torque':>10} {'hf_share':>9}")
    for n in args.sizes:
        for period in PERIODS:
            r = run_one(n, args.duration, period)
            rows.append(r)
            print(
                f"{n:4d} {period:9.3f} {r['simulate_cpu_s']:7.2f} {r['simulate_wall_s']:7.2f} "
                f"{r['tv_torque']:10.4g} {r['hf_share']:9.4f}",
                flush=True,
            )
    write_json(
        args.out,
        {
            "machine": machine,
            "load_average_after": [round(v, 2) for v in os.getloadavg()],
            "controller": "fsmc",
            "results": rows,
        },
    )
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
