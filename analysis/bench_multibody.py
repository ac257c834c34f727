"""Wall and CPU time of the multibody plant against the paper's simple plant.

    python -m analysis.bench_multibody [--duration 30] [--profile] [--out FILE]

triangle_curve (N = 3), fsmc, no Meshcat, `duration` simulated seconds, once on the simple
plant (`wheeled`, RK2 at 1 ms) and on the multibody plant (`multibody`: discrete
MultibodyPlant at its `time_step`, by default 1 ms, and at 2 ms). Timed as `simulate`
reports it (`RunResult.wall_time`), plus the CPU time of the call, which on a machine
shared with other jobs estimates the wall time of a quiet one. Target (docs/multibody.md, "Speed"):
the multibody run within 4x the simple plant's wall time. `--profile` runs cProfile (CPU time)
on the multibody run and stores the top functions by own time: the share of
``AdvanceTo`` is Drake's C++ (the MultibodyPlant's contact solve and the framework), the
rest is the Python systems. Writes JSON atomically to
analysis/results/multibody_benchmark.json.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from analysis.bench_simulation import (
    add_machine_options,
    machine_info,
    profile_simulation,
    wait_for_quiet,
)

RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "multibody_benchmark.json"
TARGET_RATIO = 4.0
# (label, plant name, plant.params)
VARIANTS = (
    ("simple plant (wheeled)", "wheeled", {}),
    ("multibody, 1 ms", "multibody", {}),
    ("multibody, 2 ms", "multibody", {"time_step": 0.002}),
)


def _built(plant: str, params: dict, duration: float):
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario

    s = load_scenario("triangle_curve")
    s.simulation.duration = duration
    s.plant.name = plant
    s.plant.params = dict(params)
    return build_diagram(s, plant=plant)


def time_run(plant: str, params: dict, duration: float) -> dict:
    """One timed run of triangle_curve on `plant` with `params`."""
    from formation_drake.simulate import simulate

    t0 = time.perf_counter()
    built = _built(plant, params, duration)
    t1 = time.perf_counter()
    c1 = time.process_time()
    result = simulate(built)
    c2 = time.process_time()
    return {
        "plant": plant,
        "params": params,
        "duration_s": duration,
        "build_s": t1 - t0,
        "simulate_s": result.wall_time,
        "simulate_cpu_s": c2 - c1,
        "realtime_factor": result.realtime_factor,
        "mean_ave_x_m": result.metrics.get("mean", {}).get("ave_x"),
    }


def profile_run(plant: str, params: dict, duration: float, top: int = 15) -> list[dict]:
    """cProfile (CPU time) of one run: the `top` functions by own time."""
    return profile_simulation(_built(plant, params, duration), top)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_multibody`."""
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(
        prog="python -m analysis.bench_multibody",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--profile", action="store_true", help="also cProfile the multibody run")
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    machine = machine_info()
    rows = []
    print(
        f"{'variant':<24} {'build s':>8} {'simulate s':>11} {'CPU s':>7} "
        f"{'x wall':>7} {'x CPU':>6}"
    )
    for label, plant, params in VARIANTS:
        r = time_run(plant, params, args.duration)
        r["variant"] = label
        base = rows[0] if rows else r
        r["wall_ratio"] = r["simulate_s"] / base["simulate_s"]
        r["cpu_ratio"] = r["simulate_cpu_s"] / base["simulate_cpu_s"]
        r["meets_target"] = r["wall_ratio"] <= TARGET_RATIO
        rows.append(r)
        print(
            f"{label:<24} {r['build_s']:8.2f} {r['simulate_s']:11.2f} "
            f"{r['simulate_cpu_s']:7.2f} {r['wall_ratio']:7.2f} {r['cpu_ratio']:6.2f}",
            flush=True,
        )
    out = {
        "machine": machine,
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "scenario": "triangle_curve",
        "controller": "fsmc",
        "target_wall_ratio": TARGET_RATIO,
        "results": rows,
    }
    if args.profile:
        duration = min(args.duration, 10.0)
        top = profile_run("multibody", {}, duration)
        out["profile"] = {"duration_s": duration, "top": top}
        print(f"\ncProfile, multibody, {duration:g} s simulated (own CPU time):")
        for t in top:
            print(
                f"  {t['share_of_total'] * 100:5.1f}%  {t['tottime_s']:7.2f} s  "
                f"{t['calls']:9d}  {t['function']}"
            )
    write_json(args.out, out)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
