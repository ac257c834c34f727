"""The learning environment's speed: env steps per second, and one step against `run`.

    python -m analysis.bench_env [--sizes 3 30] [--duration 10] [--repeat 3] [--out FILE]

For N = 3 (triangle_line) and N = 30 (wedge_30), alternating in each repeat:

* ``run``: the scenario with fsmc, the diagram and the Simulator `run` builds
  (`simulate.make_simulator`) advanced in `simulate`'s 1 s chunks for `duration`
  simulated seconds: CPU and wall per 20 ms span (one policy period at 50 Hz);
  initialization and the metrics are not counted, as the env's resets are not;
* ``env``: `FormationEnv` (velocity action, 50 Hz, no termination at a collision) stepped
  with a random policy (uniform over the action space, seeded) for the same simulated
  time: CPU and wall per `step`, resets not counted;
* ``policy``: `run` of the same random policy as the ``policy`` controller block, per
  20 ms span (what a learned policy costs in compare).

The target: one env step costs at most 1.2x the same span of ``run`` (the env adds no
Python per robot per tick: the sampler runs on the control ticks as one vectorized
call, the observation and the reward once per step). Writes JSON atomically to
analysis/results/env_benchmark.json with the machine and the load averages.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet
from formation_drake.atomic_io import write_json

DEFAULT_OUT = Path(__file__).parent / "results" / "env_benchmark.json"
SCENARIOS = {3: "triangle_line", 30: "wedge_30"}
RATE_HZ = 50.0


class RandomPolicy:
    """Uniform actions over [low, high], from a seeded generator (importable by name)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int = 0) -> None:
        self.low, self.high = np.asarray(low), np.asarray(high)
        self.rng = np.random.default_rng(seed)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """An action drawn uniformly, whatever the observation."""
        return self.rng.uniform(self.low, self.high)


def random_policy(num_robots: str) -> RandomPolicy:
    """The policy block's factory (``load: N``): velocity bounds of the paper's loops."""
    n = int(num_robots)
    high = np.tile([3.0, 6.0], n)
    return RandomPolicy(-high, high, seed=0)


def time_run(n: int, duration: float, controller: object) -> dict:
    """CPU and wall of a run's stepping: `simulate`'s Simulator advanced in its 1 s
    chunks (set-up, initialization and the metrics after it are not counted, as the
    env's resets are not)."""
    from formation_drake.batch.run_spec import RunSpec, prepare_scenario
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import make_simulator
    from formation_drake.systems.drake_views import trusted_views

    s = prepare_scenario(RunSpec(SCENARIOS[n], seed=0, controller=controller, duration=duration))
    built = build_diagram(s)
    simulator = make_simulator(built)
    load0 = os.getloadavg()
    cpu = wall = 0.0
    with trusted_views(built.diagram):
        simulator.Initialize()
        t = 0.0
        while t < duration - 1e-12:
            t = min(t + 1.0, duration)
            c0, w0 = time.process_time(), time.perf_counter()
            simulator.AdvanceTo(t)
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
    spans = duration * RATE_HZ
    return {
        "cpu_s": cpu,
        "wall_s": wall,
        "cpu_per_span_ms": 1e3 * cpu / spans,
        "wall_per_span_ms": 1e3 * wall / spans,
        "load_before": load0,
        "load_after": os.getloadavg(),
    }


def time_env(n: int, duration: float) -> dict:
    """CPU and wall per step of the env with a random policy, resets not counted."""
    from formation_drake.envs import FormationEnv

    env = FormationEnv(
        SCENARIOS[n], duration=duration, rate_hz=RATE_HZ, terminate_on_collision=False
    )
    policy = RandomPolicy(env.action_space.low, env.action_space.high, seed=0)
    target = round(duration * RATE_HZ)
    steps, cpu, wall, resets = 0, 0.0, 0.0, 0
    load0 = os.getloadavg()
    while steps < target:
        obs, _ = env.reset(seed=resets)
        resets += 1
        done = False
        while not done and steps < target:
            action = policy(obs)
            c0, w0 = time.process_time(), time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(action)
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
            steps += 1
            done = terminated or truncated
    env.close()
    return {
        "steps": steps,
        "episodes": resets,
        "cpu_s": cpu,
        "wall_s": wall,
        "cpu_per_step_ms": 1e3 * cpu / steps,
        "wall_per_step_ms": 1e3 * wall / steps,
        "steps_per_s": steps / wall,
        "load_before": load0,
        "load_after": os.getloadavg(),
    }


def main() -> None:
    """Measure, print a table, write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 30], choices=sorted(SCENARIOS))
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    ap.add_argument("--repeat", type=int, default=3)
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args()
    waited = wait_for_quiet(args.max_wait)
    from formation_drake.blocks import BlockSpec

    results: dict = {"machine": machine_info(), "waited_s": waited, "sizes": {}}
    for n in args.sizes:
        policy = BlockSpec(
            "policy", {"callable": "analysis.bench_env:random_policy", "load": str(n)}
        )
        time_run(n, 1.0, "fsmc")  # warm the kernels and the caches
        rows: dict[str, list] = {"run": [], "env": [], "policy": []}
        for _ in range(args.repeat):
            rows["run"].append(time_run(n, args.duration, "fsmc"))
            rows["env"].append(time_env(n, args.duration))
            rows["policy"].append(time_run(n, args.duration, policy))
        run_cpu = [r["cpu_per_span_ms"] for r in rows["run"]]
        env_cpu = [r["cpu_per_step_ms"] for r in rows["env"]]
        ratios = [e / r for e, r in zip(env_cpu, run_cpu, strict=True)]
        summary = {
            "scenario": SCENARIOS[n],
            "run_cpu_per_span_ms": run_cpu,
            "env_cpu_per_step_ms": env_cpu,
            "policy_cpu_per_span_ms": [r["cpu_per_span_ms"] for r in rows["policy"]],
            "env_steps_per_s": [r["steps_per_s"] for r in rows["env"]],
            "env_over_run": ratios,
            "env_over_run_median": statistics.median(ratios),
            "target": 1.2,
            "met": statistics.median(ratios) <= 1.2,
        }
        results["sizes"][str(n)] = {"summary": summary, "rounds": rows}
        print(
            f"N = {n:3d} ({SCENARIOS[n]}): env {statistics.median(summary['env_steps_per_s']):.1f}"
            f" steps/s; CPU per 20 ms: run {statistics.median(run_cpu):.2f} ms, env step "
            f"{statistics.median(env_cpu):.2f} ms, policy block "
            f"{statistics.median(summary['policy_cpu_per_span_ms']):.2f} ms; env/run "
            + ", ".join(f"{x:.3f}" for x in ratios)
            + f" (median {summary['env_over_run_median']:.3f}, target <= 1.2); load "
            f"{rows['env'][0]['load_before'][0]:.2f}-{rows['env'][-1]['load_after'][0]:.2f}",
            flush=True,
        )
    write_json(args.out, results)
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
