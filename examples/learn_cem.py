"""Learn a linear formation policy with the cross-entropy method, numpy only.

docs/learning.md, "Learning without heavy dependencies". One linear map, shared by all
robots, from a robot's observation o_i (e_x, e_y, e_theta, v, w, v_d, w_d) to its
velocity command: a_i = clip(W o_i) (2 x 7 gains, 14 numbers; the saved file has a
zero offset b, which `linear_policy` would add). The
cross-entropy method (Rubinstein 1999) samples a population of parameter vectors from a
Gaussian, scores each by an episode's return in `formation_drake.envs.FormationEnv`,
and refits the Gaussian to the best (the elite). Every candidate of an iteration meets
the same training seeds (common random numbers); training seeds start at 1000, so the
comparison seeds 0..K-1 are held out.

    pip install -e ".[rl]"
    python examples/learn_cem.py --out runs/cem            # 12 x 12 episodes of 10 s
    python -m formation_drake.compare triangle_line --seeds 10 --allow-failures \\
        --controllers fsmc \\
        '{name: policy, label: cem, params: {callable:
          "formation_drake.controllers.policy:linear_policy", load: runs/cem/policy.npz}}'

The script runs that comparison itself at the end (``--compare-seeds 0`` skips it).
``--envs K`` rolls the population out on K processes (gymnasium.make_vec, async).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np

from formation_drake.controllers.policy import save_linear_policy
from formation_drake.envs import FormationEnv

FEATURES = 7  # e_x, e_y, e_theta, v, w, v_d, w_d (no neighbours, no obstacles)


def initial_mean() -> np.ndarray:
    """Feed-forward only: v_c = v_d, w_c = w_d (W[0, 5] = W[1, 6] = 1), no feedback."""
    w = np.zeros((2, FEATURES))
    w[0, 5] = w[1, 6] = 1.0
    return w.reshape(-1)


def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(W (2, 7), b = 0 (2,)) of a parameter vector."""
    return theta.reshape(2, FEATURES), np.zeros(2)


def act(theta: np.ndarray, obs: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The linear policy on a robot-major observation (as `linear_policy` applies it)."""
    w, b = unpack(theta)
    o = obs.reshape(-1, FEATURES)
    return np.clip(o @ w.T + b, low, high).reshape(-1)


def episode_returns(env: object, thetas: np.ndarray, seeds: list[int]) -> np.ndarray:
    """Mean return of each parameter vector over `seeds`, one environment, in turn."""
    low, high = env.robot_action_space.low, env.robot_action_space.high
    out = np.zeros(len(thetas))
    for i, theta in enumerate(thetas):
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(act(theta, obs, low, high))
                out[i] += reward / len(seeds)
                done = terminated or truncated
    return out


def vector_returns(vec: object, one: object, thetas: np.ndarray, seeds: list[int]) -> np.ndarray:
    """As `episode_returns`, K candidates at a time on an async vector environment."""
    low, high = one.robot_action_space.low, one.robot_action_space.high
    k = vec.num_envs
    out = np.zeros(len(thetas))
    for seed in seeds:
        for start in range(0, len(thetas), k):
            batch = thetas[start : start + k]
            obs, _ = vec.reset(seed=[seed] * k)
            total, done = np.zeros(k), np.zeros(k, bool)
            while not done[: len(batch)].all():
                actions = np.stack(
                    [act(batch[min(j, len(batch) - 1)], obs[j], low, high) for j in range(k)]
                )
                obs, reward, terminated, truncated, _ = vec.step(actions)
                total += np.where(done, 0.0, reward)
                done |= terminated | truncated
            out[start : start + len(batch)] += total[: len(batch)] / len(seeds)
    return out


def main(argv: list[str] | None = None) -> int:
    """Train, save runs/cem/policy.npz and history.csv, then compare against fsmc."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="triangle_line")
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("--population", type=int, default=12)
    p.add_argument("--elite", type=int, default=3)
    p.add_argument("--episodes", type=int, default=1, help="training seeds per iteration")
    p.add_argument(
        "--duration",
        type=float,
        default=10.0,
        help="episode length [s]: past the initialization (5.35 s on triangle_line), so that "
        "formation tracking is learned too",
    )
    p.add_argument("--rate-hz", type=float, default=50.0, help="policy rate [Hz]")
    p.add_argument("--std", type=float, default=0.5, help="initial std of every parameter")
    p.add_argument("--first-seed", type=int, default=1000, help="first training seed")
    p.add_argument("--envs", type=int, default=1, help="rollout processes (make_vec async)")
    p.add_argument("--out", type=Path, default=Path("runs/cem"))
    p.add_argument("--compare-seeds", type=int, default=10, help="held-out seeds 0..K-1")
    p.add_argument("--compare-duration", type=float, default=None)
    p.add_argument("--workers", type=int, default=None, help="compare's --workers")
    p.add_argument("--rng", type=int, default=0, help="seed of the CEM sampler")
    args = p.parse_args(argv)
    if not 0 < args.elite <= args.population:
        p.error("--elite: must be in 1..--population")
    kwargs = {"scenario": args.scenario, "duration": args.duration, "rate_hz": args.rate_hz}
    env = FormationEnv(**kwargs)
    vec = None
    if args.envs > 1:
        vec = gymnasium.make_vec(
            "formation_drake/Formation-v0",
            num_envs=args.envs,
            vectorization_mode="async",
            **kwargs,
        )
    rng = np.random.default_rng(args.rng)
    mean, std = initial_mean(), np.full(2 * FEATURES, args.std)
    args.out.mkdir(parents=True, exist_ok=True)
    history = []
    t0 = time.perf_counter()
    try:
        for it in range(args.iterations):
            seeds = [args.first_seed + it * args.episodes + e for e in range(args.episodes)]
            thetas = mean + std * rng.standard_normal((args.population, mean.size))
            thetas[0] = mean  # the current mean is always a candidate
            if vec is None:
                scores = episode_returns(env, thetas, seeds)
            else:
                scores = vector_returns(vec, env, thetas, seeds)
            elite = thetas[np.argsort(scores)[::-1][: args.elite]]
            mean, std = elite.mean(axis=0), elite.std(axis=0) + 1e-3
            history.append((it, float(scores.mean()), float(scores.max()), float(scores[0])))
            print(
                f"iteration {it + 1}/{args.iterations}: return mean {scores.mean():.3f}, "
                f"best {scores.max():.3f}, of the mean {scores[0]:.3f} "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    finally:
        if vec is not None:
            vec.close()
    w, b = unpack(mean)
    policy_file = args.out / "policy.npz"
    save_linear_policy(policy_file, w, b, env.robot_action_space.low, env.robot_action_space.high)
    with open(args.out / "history.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["iteration", "return_mean", "return_best", "return_of_mean"])
        writer.writerows(history)
    print(f"policy written to {policy_file}")
    if args.compare_seeds <= 0:
        return 0
    learned = (
        "{name: policy, label: cem, params: {callable: "
        "'formation_drake.controllers.policy:linear_policy', "
        f"load: '{policy_file.resolve()}', rate_hz: {args.rate_hz:g}}}}}"
    )
    command = [
        sys.executable, "-m", "formation_drake.compare", args.scenario,
        "--controllers", "fsmc", learned, "--seeds", str(args.compare_seeds),
        "--out", str(args.out / "compare"), "--no-progress",
        # A learned policy that fails its verdict is what the comparison is there to show;
        # its runs stay in the tables either way, so the study exits 0 (docs/failures.md).
        "--allow-failures",
    ]  # fmt: skip
    if args.compare_duration is not None:
        command += ["--duration", str(args.compare_duration)]
    if args.workers is not None:
        command += ["--workers", str(args.workers)]
    print("+", " ".join(command), flush=True)
    return subprocess.run(command).returncode


if __name__ == "__main__":
    sys.exit(main())
