"""CPU time of 30 s runs at large N, both plant modes, against the numpy floor.

    python -m analysis.bench_scale [--sizes 300 1000] [--duration 30] [--out FILE]

For each N (300: grid_300, 1000: wedge_1000): the Drake diagram simulated with the
continuous plant under ``runge_kutta2`` and with the fused plant (``fused_rk2``), and the
plain-numpy loop of the same laws (`analysis.numpy_floor.simulate_numpy`), one after the
other in this process, each timed in CPU time (`time.process_time`: the machine is
shared, so wall time says more about the neighbours than about the code), with the load
average before and after each. Prints a Markdown table (the rows of
analysis/results/BENCHMARKS.md) and writes JSON atomically to
analysis/results/scale_benchmark.json. The simulations' CPU includes the allocation,
the logs and the metrics, as `simulate` runs them; the floor's includes the allocation.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "scale_benchmark.json"
SCENARIOS = {300: "grid_300", 1000: "wedge_1000"}
MODES = ("runge_kutta2", "fused_rk2")
# CPU-time targets for 30 s simulated, and of Drake / numpy at N = 300.
TARGETS_S = {300: 6.0, 1000: 16.0}
RATIO_TARGET_300 = 1.0


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def measure(n: int, duration: float, modes: tuple[str, ...] = MODES) -> dict:
    """CPU seconds of each mode and of the numpy floor for the N-robot scenario."""
    from analysis.numpy_floor import simulate_numpy
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate

    row: dict = {"num_robots": n, "scenario": SCENARIOS[n], "duration_s": duration}
    states = {}
    for mode in modes:
        s = load_scenario(SCENARIOS[n])
        s.simulation.duration = duration
        s.simulation.integrator = mode
        built = build_diagram(s)
        load0 = _load()
        c0 = time.process_time()
        result = simulate(built)
        cpu = time.process_time() - c0
        row[mode] = {
            "cpu_s": cpu,
            "wall_s": result.wall_time,
            "us_per_tick_cpu": cpu / round(duration * s.controller.rate_hz) * 1e6,
            "load_before": load0,
            "load_after": _load(),
        }
        states[mode] = result.logs["state"]
    load0 = _load()
    c0 = time.process_time()
    simulate_numpy(
        built.scenario,
        built.slots,
        built.targets,
        built.initial_state,
        built.disturbance_phases,
        duration,
    )
    row["numpy_floor"] = {
        "cpu_s": time.process_time() - c0,
        "load_before": load0,
        "load_after": _load(),
    }
    for mode in modes:
        row[mode]["over_numpy_floor"] = row[mode]["cpu_s"] / row["numpy_floor"]["cpu_s"]
    if len(states) == 2:
        a, b = states.values()
        row["max_state_difference_between_modes"] = float(np.abs(a - b).max())
    return row


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_scale`."""
    from analysis.bench_simulation import machine_info
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(
        prog="python -m analysis.bench_scale",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[300, 1000], choices=SCENARIOS)
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    machine = machine_info()
    rows = []
    print(
        "| N | mode | CPU s | us/tick | numpy floor CPU s | Drake / floor | target s "
        "| load (1, 5, 15 min) before -> after |\n" + "| --- " * 8 + "|"
    )
    for n in args.sizes:
        r = measure(n, args.duration, tuple(args.modes))
        rows.append(r)
        for mode in args.modes:
            m = r[mode]
            print(
                f"| {n} | {mode} | {m['cpu_s']:.2f} | {m['us_per_tick_cpu']:.0f} | "
                f"{r['numpy_floor']['cpu_s']:.2f} | {m['over_numpy_floor']:.2f} | "
                f"<= {TARGETS_S[n]:g} | {m['load_before']} -> {m['load_after']} |",
                flush=True,
            )
        if "max_state_difference_between_modes" in r:
            print(
                f"N = {n}: largest state difference between the modes "
                f"{r['max_state_difference_between_modes']:.2e}",
                flush=True,
            )
    write_json(
        args.out,
        {
            "machine": machine,
            "control_rate_hz": 1000.0,
            "targets_cpu_s": TARGETS_S,
            "ratio_target_300": RATIO_TARGET_300,
            "results": rows,
        },
    )
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
