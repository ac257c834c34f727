"""Wall time and real-time factor of one run against the number of robots N.

    python -m analysis.bench_simulation [--quick] [--duration 30] [--profile] [--out FILE]

For N = 3 (triangle_curve), 30 (wedge_30), 300 (grid_300) and 1000 (wedge_1000): 30 s
simulated at 1 kHz control (fsmc, each scenario's integrator: RK2 at 1 ms for N <= 30,
the fused RK2 plant for N = 300 and 1000; no Meshcat), timed as `simulate`
reports it (initialization, allocation and integration; `RunResult.wall_time`), plus
the diagram build and the whole call (logs and metrics). Prints a table, fits how the
wall time grows with N (wall = a + b N: a is the cost per control tick that does not
depend on N, b the cost per robot; and the log-log slope), and writes JSON atomically to
analysis/results/simulation_benchmark.json. `--quick` runs N = 3 and 30 for 5 s.
`--profile` also runs cProfile on N = 3 and 300 (not timed) and stores the top
functions by own time.
"""

from __future__ import annotations

import argparse
import cProfile
import datetime as dt
import io
import json
import os
import platform
import pstats
import subprocess
import time
from pathlib import Path

import numpy as np

SCENARIOS = {3: "triangle_curve", 30: "wedge_30", 300: "grid_300", 1000: "wedge_1000"}
# Wall-time targets for 30 s simulated (docs/performance.md).
TARGETS_S = {3: 1.5, 300: 6.0, 1000: 16.0}
RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "simulation_benchmark.json"


def machine_info() -> dict:
    """Where and when a benchmark ran: CPU, cores, versions, date, git commit."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, check=True
            ).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return ""

    from importlib.metadata import PackageNotFoundError, version

    try:
        drake = version("drake")
    except PackageNotFoundError:
        drake = "unknown"
    return {
        "date_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "drake": drake,
        "git_commit": git("rev-parse", "--short", "HEAD"),
        # Other work may sit uncommitted in the tree the benchmark imported.
        "git_dirty_files": len(git("status", "--porcelain", "--untracked-files=no").splitlines()),
        # Other processes on the machine slow a benchmark down; this says how busy it was.
        "load_average_1_5_15min": [round(v, 2) for v in os.getloadavg()],
    }


def add_machine_options(ap: argparse.ArgumentParser, default_out: Path) -> None:
    """The --out and --max-wait options every benchmark here shares."""
    ap.add_argument("--out", type=Path, default=default_out)
    ap.add_argument(
        "--max-wait",
        type=float,
        default=0.0,
        help="first wait up to this many seconds for a quiet machine (load < 0.5)",
    )


def wait_for_quiet(max_wait: float, threshold: float = 0.5) -> float:
    """Wait (at most `max_wait` s) until the 1-minute load average is below `threshold`."""
    t0 = time.perf_counter()
    while os.getloadavg()[0] >= threshold and time.perf_counter() - t0 < max_wait:
        time.sleep(5.0)
    return time.perf_counter() - t0


def time_run(n: int, duration: float) -> dict:
    """One timed run of the N-robot scenario."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(SCENARIOS[n])
    s.simulation.duration = duration
    t0 = time.perf_counter()
    built = build_diagram(s)
    t1 = time.perf_counter()
    c1 = time.process_time()
    result = simulate(built)
    c2 = time.process_time()
    t2 = time.perf_counter()
    ticks = round(duration * s.controller.rate_hz)
    return {
        "scenario": s.name,
        "num_robots": n,
        "duration_s": duration,
        "build_s": t1 - t0,
        "simulate_s": result.wall_time,
        "total_s": t2 - t0,
        # CPU time of the simulate call (logs and metrics included): on a machine shared
        # with other jobs it estimates what the wall time would be on a quiet one.
        "simulate_cpu_s": c2 - c1,
        "realtime_factor": result.realtime_factor,
        "us_per_control_tick": result.wall_time / ticks * 1e6,
        "init_time_s": result.tracking_start,
        "mean_ave_x_m": result.metrics.get("mean", {}).get("ave_x"),
    }


def fit_growth(rows: list[dict], key: str = "simulate_s") -> dict:
    """wall = a + b N (least squares) and the log-log slope of wall against N."""
    n = np.array([r["num_robots"] for r in rows], dtype=float)
    w = np.array([r[key] for r in rows])
    d = rows[0]["duration_s"]
    if len(rows) < 2:
        return {}
    b, a = np.polyfit(n, w, 1)
    slope = np.polyfit(np.log(n), np.log(w), 1)[0]
    ticks = d * 1000.0
    return {
        "fixed_s": float(a),
        "per_robot_s": float(b),
        "fixed_us_per_tick": float(a / ticks * 1e6),
        "per_robot_us_per_tick": float(b / ticks * 1e6),
        "loglog_slope": float(slope),
        "ratio_to_smallest": {int(r["num_robots"]): r[key] / w[0] for r in rows},
    }


def profile_run(n: int, duration: float, top: int = 15) -> list[dict]:
    """cProfile of one run: the `top` functions by own (tottime) CPU time."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario

    s = load_scenario(SCENARIOS[n])
    s.simulation.duration = duration
    return profile_simulation(build_diagram(s), top)


def profile_simulation(built: object, top: int = 15) -> list[dict]:
    """cProfile (CPU time) of `simulate(built)`: the `top` functions by own time."""
    from formation_drake.simulate import simulate

    # CPU time, not wall time: the shares then hold on a machine busy with other work.
    prof = cProfile.Profile(time.process_time)
    prof.enable()
    simulate(built)
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    total = sum(v[2] for v in stats.stats.values())
    rows = []
    for (file, line, name), (_cc, calls, tottime, cumtime, _) in sorted(
        stats.stats.items(), key=lambda kv: -kv[1][2]
    )[:top]:
        where = f"{Path(file).name}:{line}" if line else file
        rows.append(
            {
                "function": f"{where}({name})",
                "calls": calls,
                "tottime_s": tottime,
                "cumtime_s": cumtime,
                "share_of_total": tottime / total if total else float("nan"),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_simulation`."""
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(
        prog="python -m analysis.bench_simulation",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--quick", action="store_true", help="N = 3 and 30 for 5 s only")
    ap.add_argument("--sizes", type=int, nargs="+", choices=sorted(SCENARIOS))
    ap.add_argument("--duration", type=float, help="simulated seconds (default 30)")
    ap.add_argument("--profile", action="store_true", help="also cProfile N = 3 and 300")
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    machine = machine_info()
    sizes = args.sizes or ([3, 30] if args.quick else sorted(SCENARIOS))
    duration = args.duration or (5.0 if args.quick else 30.0)
    rows = []
    print(
        f"{'N':>5} {'scenario':<15} {'build s':>8} {'simulate s':>11} {'CPU s':>7} "
        f"{'total s':>8} {'RTF':>6} {'us/tick':>8} {'target s':>9}"
    )
    for n in sizes:
        r = time_run(n, duration)
        target = TARGETS_S.get(n) if duration == 30.0 else None
        r["target_s"] = target
        r["meets_target"] = None if target is None else r["simulate_s"] < target
        rows.append(r)
        print(
            f"{n:5d} {r['scenario']:<15} {r['build_s']:8.2f} {r['simulate_s']:11.2f} "
            f"{r['simulate_cpu_s']:7.2f} {r['total_s']:8.2f} {r['realtime_factor']:6.2f} "
            f"{r['us_per_control_tick']:8.0f} "
            f"{'' if target is None else f'< {target:g}':>9}",
            flush=True,
        )
    growth = fit_growth(rows)
    growth_cpu = fit_growth(rows, "simulate_cpu_s")
    if growth:
        print(
            f"wall = {growth['fixed_s']:.2f} s + {growth['per_robot_s'] * 1e3:.2f} ms x N "
            f"({growth['fixed_us_per_tick']:.0f} us per tick + "
            f"{growth['per_robot_us_per_tick']:.3f} us per robot per tick); "
            f"log-log slope {growth['loglog_slope']:.2f}"
        )
        print(
            f"CPU  = {growth_cpu['fixed_s']:.2f} s + {growth_cpu['per_robot_s'] * 1e3:.2f} ms x N"
            f" ({growth_cpu['fixed_us_per_tick']:.0f} us per tick + "
            f"{growth_cpu['per_robot_us_per_tick']:.3f} us per robot per tick)"
        )
    out = {
        "machine": machine,
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "control_rate_hz": 1000.0,
        "integrator": "each scenario's: runge_kutta2 at 1 ms (N <= 30), fused_rk2 (N >= 300)",
        "controller": "fsmc",
        "results": rows,
        "growth": growth,
        "growth_cpu": growth_cpu,
    }
    if args.profile:
        out["profile"] = {}
        for n in (3, 300):
            top = profile_run(n, min(duration, 10.0))
            out["profile"][str(n)] = {"duration_s": min(duration, 10.0), "top": top}
            print(f"\ncProfile, N = {n}, {min(duration, 10.0):g} s simulated (own time):")
            for t in top:
                print(
                    f"  {t['share_of_total'] * 100:5.1f}%  {t['tottime_s']:7.2f} s  "
                    f"{t['calls']:9d}  {t['function']}"
                )
    if args.out.is_file():  # keep the numpy_floor section of `analysis.numpy_floor`
        old = json.loads(args.out.read_text())
        if "numpy_floor" in old:
            out["numpy_floor"] = old["numpy_floor"]
    write_json(args.out, out)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
