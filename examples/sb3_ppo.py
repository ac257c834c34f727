"""Stable-Baselines3 PPO on the Gymnasium environment, then compare against fsmc.

docs/learning.md, "PPO with Stable-Baselines3". Not run by the tests (it needs torch):

    pip install -e ".[rl]" stable-baselines3
    python examples/sb3_ppo.py --timesteps 200000 --envs 4 --out runs/ppo
    python -m formation_drake.compare triangle_line --seeds 10 --controllers fsmc \\
        '{name: policy, label: ppo, params: {callable: examples/sb3_ppo.py:load,
          load: runs/ppo/model.zip}}'

PPO's Gaussian policy wants actions in [-1, 1]: the environment is wrapped in
`gymnasium.wrappers.RescaleAction`, and `load` maps the model's actions back to the
environment's units (m/s, rad/s), so the policy block sees the same policy. Training
episodes use seeds from 1000 on (SB3 seeds its environments with seed + i), so the
comparison's seeds 0..K-1 are held out.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import gymnasium
import numpy as np

import formation_drake.envs  # noqa: F401  (registers formation_drake/...)

ENV_ID = "formation_drake/Formation-v0"


def make_env(scenario: str, duration: float, rate_hz: float) -> gymnasium.Env:
    """The training environment: FormationEnv with actions rescaled to [-1, 1]."""
    env = gymnasium.make(ENV_ID, scenario=scenario, duration=duration, rate_hz=rate_hz)
    return gymnasium.wrappers.RescaleAction(env, min_action=-1.0, max_action=1.0)


def load(path: str) -> Callable[[np.ndarray], np.ndarray]:
    """The trained model as the policy block's callable (``load: runs/ppo/model.zip``):
    the deterministic action, mapped from [-1, 1] back to the environment's bounds."""
    from stable_baselines3 import PPO

    model = PPO.load(path, device="cpu")
    with np.load(Path(path).with_name("bounds.npz")) as bounds:
        low, high = bounds["low"], bounds["high"]

    def act(observation: np.ndarray) -> np.ndarray:
        a, _ = model.predict(np.asarray(observation, dtype=np.float32), deterministic=True)
        return low + (np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * (high - low)

    return act


def main() -> None:
    """Train PPO and save model.zip and bounds.npz into --out."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="triangle_line")
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--envs", type=int, default=4, help="rollout processes")
    p.add_argument("--duration", type=float, default=10.0, help="episode length [s]")
    p.add_argument("--rate-hz", type=float, default=50.0)
    p.add_argument("--out", type=Path, default=Path("runs/ppo"))
    args = p.parse_args()
    vec = make_vec_env(
        make_env,
        n_envs=args.envs,
        seed=1000,
        vec_env_cls=SubprocVecEnv if args.envs > 1 else None,
        env_kwargs={"scenario": args.scenario, "duration": args.duration, "rate_hz": args.rate_hz},
    )
    model = PPO("MlpPolicy", vec, verbose=1, seed=0)
    model.learn(total_timesteps=args.timesteps)
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "model.zip")
    space = gymnasium.make(ENV_ID, scenario=args.scenario, duration=0.1).action_space
    np.savez(args.out / "bounds.npz", low=space.low, high=space.high)
    vec.close()
    print(f"model written to {args.out / 'model.zip'}")


if __name__ == "__main__":
    main()
