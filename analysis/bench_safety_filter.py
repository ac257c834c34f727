"""Cost of one tick of the `cbf` safety filter's kernel against the plant's, at N up to 1000.

    python -m analysis.bench_safety_filter [--sizes 10 100 300 1000] [--simulate 1.0]
        [--out analysis/results/safety_filter_benchmark.json] [--no-markdown]

For each N and two formations at the spacing of the shipped scenarios (a grid 1 m
apart, as grid_300, and a wedge 0.5 m apart, as wedge_1000: about 8 and 6 neighbours
inside the default sensing radius of 1.5 m) among 12 obstacles (radius 0.2 m), every
robot moving at about 1 m/s, it times (best of 15 repeats, CPU time, in this process):

* `filter_torques` with the nominal torques of a formation cruising (small torques: the
  QPs of robots near an obstacle move, the rest keep u_nom), and "pushed" (every robot
  driven forward at 16 N m: most robots' QPs move);
* the plant's kernels of one tick at the same N: the fused RK2 step
  (`fused_rk2_state` + `fused_rk2_hold`, `simulation.integrator: fused_rk2`) and the two
  derivative evaluations of Drake's RK2 (`plant_derivatives_step` x 2);
* with ``--simulate S`` (default 1 s; 0 = off), the whole simulation's marginal CPU per
  tick (`simulate` of S and 3 S simulated seconds, each the better of two, fused_rk2,
  the difference over 2 S seconds of ticks: the allocation and the set-up cancel) of
  grid_300 (N <= 300, the grid cut to N robots) or wedge_1000, to put the kernel
  against the whole tick.

Prints a Markdown table, writes JSON atomically (default
analysis/results/safety_filter_benchmark.json) and appends a dated section to
analysis/results/BENCHMARKS.md (unless --no-markdown). The estimate "(sim + filter) /
sim" counts the kernel alone; the filter block's Drake callback adds its own cost.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"
DEFAULT_OUT = RESULTS / "safety_filter_benchmark.json"
BENCHMARKS_MD = RESULTS / "BENCHMARKS.md"
SIZES = (10, 100, 300, 1000)
SHAPES = {"grid": 1.0, "wedge": 0.5}  # spacing [m] of grid_300 and wedge_1000
# Targets of the whole simulation with the filter / without it (docs/safety.md).
RATIO_TARGETS = {100: 1.3, 300: 1.5, 1000: 2.0}
NUM_OBSTACLES = 12


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def time_call(fn: Callable[[], object], budget: float = 0.03, repeats: int = 15) -> float:
    """Best-of-`repeats` mean CPU time of one call [us], each repeat about `budget` s."""
    fn()
    t0 = time.process_time()
    fn()
    once = max(time.process_time() - t0, 1e-6)
    number = max(3, int(budget / once))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        best = min(best, (time.process_time() - t0) / number)
    return best * 1e6


def formation_instance(shape: str, n: int, rng: np.random.Generator) -> dict:
    """Robots on their slots cruising at ~1 m/s, obstacles in the formation's gaps."""
    from formation_drake.laws.formation_shapes import formation_slots

    slots = formation_slots(shape, n, SHAPES[shape])
    state = np.zeros((n, 5))
    state[:, :2] = slots + rng.normal(0.0, 0.02, (n, 2))
    state[:, 2] = rng.normal(0.0, 0.05, n)
    state[:, 3] = 1.0 + rng.normal(0.0, 0.05, n)
    state[:, 4] = rng.normal(0.0, 0.05, n)
    lo, hi = slots.min(axis=0), slots.max(axis=0)
    obstacles = []
    while len(obstacles) < NUM_OBSTACLES:  # in the gaps: at least 0.8 m from every slot
        c = rng.uniform(lo - 1.0, hi + 1.0)
        if np.min(np.linalg.norm(slots - c, axis=1)) >= 0.8:
            obstacles.append([c[0], c[1], 0.2])
    return {"state": state.reshape(-1), "obstacles": np.array(obstacles)}


def filter_params() -> np.ndarray:
    """The paper's robot, the filter's suggested defaults, no torque limit."""
    from formation_drake.kernels import safety_filter as sf
    from formation_drake.laws.plant import RobotParams, plant_coefficients

    c = plant_coefficients(RobotParams())
    values = dict(
        a_v=c.a_v, f_v=c.f_v, a_w=c.a_w, f_w=c.f_w, com_offset=0.0,
        footprint_radius=RobotParams().footprint_radius, torque_limit=0.0, **sf.DEFAULTS,
    )  # fmt: skip
    return np.array([values[name] for name in sf.PARAMS])


def kernel_timings(n: int, shape: str, rng: np.random.Generator) -> dict:
    """µs per tick of the filter (cruising, pushed) and of the plant kernels at N."""
    import dataclasses

    from formation_drake.kernels import plant as k_plant
    from formation_drake.kernels import safety_filter as sf
    from formation_drake.laws.plant import RobotParams, plant_coefficients

    inst = formation_instance(shape, n, rng)
    state, obstacles = inst["state"], inst["obstacles"]
    params = filter_params()
    cruise = rng.normal(0.0, 0.3, 2 * n)
    pushed = np.full(2 * n, 8.0)
    u = np.empty(2 * n)
    diag = np.empty((n, len(sf.DIAGNOSTICS)))
    col = {name: k for k, name in enumerate(sf.DIAGNOSTICS)}
    row: dict = {"num_robots": n, "shape": shape, "spacing_m": SHAPES[shape]}
    for name, u_nom in (("cruise", cruise), ("pushed", pushed)):
        load0 = _load()
        us = time_call(
            lambda u_nom=u_nom: sf.filter_torques(u_nom, state, obstacles, params, u, diag)
        )
        row[f"filter_{name}_us"] = us
        row[f"filter_{name}_intervened_share"] = float(diag[:, col["intervened"]].mean())
        row[f"filter_{name}_infeasible_share"] = float(diag[:, col["infeasible"]].mean())
        row[f"filter_{name}_load"] = [load0, _load()]
    row["rows_per_robot"] = float(diag[:, col["constraints"]].mean())
    row["obstacle_rows_per_robot"] = row["rows_per_robot"] - neighbours_per_robot(state, params)
    coeffs = np.array(dataclasses.astuple(plant_coefficients(RobotParams())) + (0.0,))
    dist = rng.normal(0.0, 1.0, 2 * n)
    memory = np.concatenate([state, [0.0], dist])
    out = np.empty(5 * n)

    def fused_tick() -> None:
        k_plant.fused_rk2_state(1e-3, memory, cruise, dist, coeffs, out)
        k_plant.fused_rk2_hold(0.0, out, dist, memory)
        memory[5 * n] = 0.0

    def rk2_derivatives() -> None:
        k_plant.plant_derivatives_step(state, cruise, dist, coeffs, out)
        k_plant.plant_derivatives_step(state, cruise, dist, coeffs, out)

    row["plant_fused_rk2_us"] = time_call(fused_tick)
    row["plant_rk2_derivatives_us"] = time_call(rk2_derivatives)
    row["filter_cruise_over_fused_plant"] = row["filter_cruise_us"] / row["plant_fused_rk2_us"]
    row["filter_pushed_over_fused_plant"] = row["filter_pushed_us"] / row["plant_fused_rk2_us"]
    return row


def neighbours_per_robot(state: np.ndarray, params: np.ndarray) -> float:
    """Mean number of robots within the sensing radius of each look-ahead point."""
    from formation_drake.kernels import safety_filter as sf

    p = dict(zip(sf.PARAMS, params, strict=True))
    s = state.reshape(-1, 5)
    look = s[:, :2] + p["lookahead"] * np.column_stack([np.cos(s[:, 2]), np.sin(s[:, 2])])
    offsets, _ = sf.neighbour_lists(look[:, 0].copy(), look[:, 1].copy(), p["sensing_radius"])
    return float(np.diff(offsets).mean())


def simulation_us_per_tick(n: int, seconds: float) -> dict:
    """Marginal CPU per tick of the whole simulation (fused_rk2) without a filter."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate

    name = "wedge_1000" if n == 1000 else "grid_300"
    cpu = {}
    load0 = _load()
    for duration in (seconds, 3 * seconds):
        s = load_scenario(name)
        s.formation.num_robots = n
        s.simulation.duration = duration
        s.simulation.integrator = "fused_rk2"
        built = build_diagram(s)
        best = float("inf")
        for _ in range(2):  # the better of two: the set-up's noise is what cancels
            c0 = time.process_time()
            simulate(built)
            best = min(best, time.process_time() - c0)
        cpu[duration] = best
    ticks = round(2 * seconds * s.controller.rate_hz)
    return {
        "scenario": name,
        "us_per_tick": (cpu[3 * seconds] - cpu[seconds]) / ticks * 1e6,
        "cpu_s": {str(k): v for k, v in cpu.items()},
        "load": [load0, _load()],
    }


def markdown(results: dict) -> str:
    """The dated section of BENCHMARKS.md: machine, load, the table, the ratios."""
    m = results["machine"]
    lines = [
        f"## The `cbf` safety filter's kernel per tick ({m['date_utc'][:10]})",
        "",
        f"Machine: `{m['cpu']}`, **{m['cores']} cores**, Python {m['python']}, numpy "
        f"{m['numpy']}, Drake {m['drake']}; commit {m['git_commit']}; 1-minute load average "
        f"{results['load_before'][0]} before, {results['load_after'][0]} after. "
        "`python -m analysis.bench_safety_filter` (`safety_filter_benchmark.json`): CPU "
        "us per tick, best of 15 repeats, all in one process. Formations at the shipped "
        "scenarios' spacing, 12 obstacles, default filter parameters (sensing radius "
        "1.5 m, robust term on). cruise: small nominal torques; pushed: every robot "
        "driven forward at 16 N m (most QPs move). 'moved' is the share of robots whose "
        "torque the filter changed, 'fallback' the share on the least-violation "
        "fallback (about 30 QP solves each). The wedge 0.5 m apart sits at its pair "
        "barrier with the robust term (D = 0.4 m between look-ahead points, h = 0.09 "
        "m^2): nearly every robot moves even when cruising and a few percent are "
        "squeezed between two neighbours into the fallback, which is why it costs "
        "more per robot than the grid with more rows.",
        "",
        "| N | formation | rows/robot | filter cruise | moved, fallback (cruise) | "
        "filter pushed | moved (pushed) | fused RK2 plant | RK2 derivatives | "
        "cruise / plant | pushed / plant |",
        "| --- " * 11 + "|",
    ]
    for r in results["rows"]:
        lines.append(
            f"| {r['num_robots']} | {r['shape']} {r['spacing_m']:g} m | "
            f"{r['rows_per_robot']:.1f} | {r['filter_cruise_us']:.1f} | "
            f"{100 * r['filter_cruise_intervened_share']:.1f} %, "
            f"{100 * r['filter_cruise_infeasible_share']:.1f} % | "
            f"{r['filter_pushed_us']:.1f} | {100 * r['filter_pushed_intervened_share']:.0f} % | "
            f"{r['plant_fused_rk2_us']:.1f} | {r['plant_rk2_derivatives_us']:.1f} | "
            f"{r['filter_cruise_over_fused_plant']:.2f} | "
            f"{r['filter_pushed_over_fused_plant']:.2f} |"
        )
    sims = results.get("simulation", {})
    if sims:
        lines += [
            "",
            "Against the whole simulation's marginal CPU per tick (fused_rk2, no filter; "
            "same process): the kernel alone would make it",
            "",
            "| N | scenario | simulation us/tick | worst filter us/tick | (sim + filter) / sim "
            "| target (whole simulation with / without) |",
            "| --- " * 6 + "|",
        ]
        for n, sim in sims.items():
            worst = max(
                r["filter_pushed_us"] for r in results["rows"] if r["num_robots"] == int(n)
            )
            target = RATIO_TARGETS.get(int(n))
            lines.append(
                f"| {n} | {sim['scenario']} | {sim['us_per_tick']:.0f} | {worst:.1f} | "
                f"{(sim['us_per_tick'] + worst) / sim['us_per_tick']:.2f} | "
                f"{'<= ' + format(target, 'g') if target else '-'} |"
            )
        lines += [
            "",
            "The last column but one counts the kernel only; the filter block's Drake "
            "callback (its input and output ports) comes on top of it.",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_safety_filter`."""
    from analysis.bench_simulation import machine_info
    from formation_drake.atomic_io import write_json, write_text

    ap = argparse.ArgumentParser(
        prog="python -m analysis.bench_safety_filter",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--simulate", type=float, default=1.0, help="simulated seconds (0: off)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--no-markdown", action="store_true", help="do not append to BENCHMARKS.md")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    results: dict = {
        "units": "CPU microseconds per tick (best of 15 repeats)",
        "load_before": _load(),
        "rows": [],
    }
    for n in args.sizes:
        for shape in SHAPES:
            r = kernel_timings(n, shape, rng)
            results["rows"].append(r)
            print(
                f"N={n:5d} {shape:5s} rows/robot {r['rows_per_robot']:5.1f}  filter cruise "
                f"{r['filter_cruise_us']:8.1f} us  pushed {r['filter_pushed_us']:8.1f} us "
                f"(moved {100 * r['filter_pushed_intervened_share']:3.0f} %)  fused plant "
                f"{r['plant_fused_rk2_us']:7.1f} us  "
                f"ratio {r['filter_pushed_over_fused_plant']:5.2f}",
                flush=True,
            )
    if args.simulate > 0:
        results["simulation"] = {}
        for n in args.sizes:
            sim = simulation_us_per_tick(n, args.simulate)
            results["simulation"][str(n)] = sim
            print(f"N={n:5d} whole simulation {sim['us_per_tick']:8.1f} us/tick", flush=True)
    results["load_after"] = _load()
    results["machine"] = machine_info()
    write_json(args.out, results)
    text = markdown(results)
    print(text)
    if not args.no_markdown:
        # newest section first, below the title, as the file keeps them
        old = BENCHMARKS_MD.read_text() if BENCHMARKS_MD.exists() else "# Benchmarks\n\n"
        head, sep, rest = old.partition("\n## ")
        write_text(
            BENCHMARKS_MD, head.rstrip("\n") + "\n\n" + text + ("\n## " + rest if sep else "")
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
