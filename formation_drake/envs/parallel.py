"""FormationParallelEnv: PettingZoo's ParallelEnv, one agent per robot (docs/learning.md).

Each agent ``robot_i`` observes its own d features (its errors, speeds, reference speeds,
its neighbours and obstacles in its own frame: a local observation) and sends its own
[v_c, w_c] (or [u_R, u_L]); all act at once on the same `FormationEnv` diagram. Rewards
are each robot's own terms (``reward="individual"``) or the team's mean for every agent
(``reward="shared"``).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from formation_drake.envs.formation_env import FormationEnv, FormationEnvError

REWARD_MODES = ("individual", "shared")


class FormationParallelEnv(ParallelEnv):
    """The scenario's robots as N agents on one `FormationEnv`.

    Args:
        scenario: a shipped scenario name or a YAML path.
        reward: "individual" (robot i's own reward terms) or "shared" (the team mean).
        **kwargs: the other arguments of `FormationEnv` (action, rate_hz, neighbours, ...).
    """

    metadata = {"name": "formation_drake_formation_v0", "render_modes": ["ansi"]}

    def __init__(
        self, scenario: str = "triangle_line", reward: str = "individual", **kwargs: object
    ) -> None:
        if reward not in REWARD_MODES:
            raise FormationEnvError(
                f"reward: unknown {reward!r} (known: {', '.join(REWARD_MODES)})"
            )
        self.env = FormationEnv(scenario, **kwargs)
        self.reward_mode = reward
        self.render_mode = self.env.render_mode
        self.possible_agents = [f"robot_{i}" for i in range(self.env.num_robots)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Robot `agent`'s d features (`formation_drake.laws.observation`); the same
        space object at every call, as PettingZoo asks."""
        self._check_agent(agent)
        return self.env.robot_observation_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """Robot `agent`'s [v_c, w_c] (or [u_R, u_L])."""
        self._check_agent(agent)
        return self.env.robot_action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise FormationEnvError(
                f"agent: unknown {agent!r} (robot_0 ... robot_{len(self._index) - 1})"
            )

    def _split(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        o = np.asarray(observation).reshape(len(self.possible_agents), -1)
        return {a: o[i].copy() for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """As `FormationEnv.reset`: ``reset(seed=k)`` is ``run --seed k``. Of `options`
        only ``nominal`` means something; PettingZoo's API test passes others, which
        are ignored."""
        known = {k: v for k, v in dict(options or {}).items() if k == "nominal"}
        observation, info = self.env.reset(seed=seed, options=known)
        self.agents = list(self.possible_agents)
        return self._split(observation), {a: dict(info) for a in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        """Every live agent's action at once; InvalidAction names a missing or bad one."""
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise gymnasium.error.InvalidAction(f"actions: no action for {missing[0]!r}")
        extra = [a for a in actions if a not in self.agents]
        if extra:
            raise gymnasium.error.InvalidAction(f"actions: {extra[0]!r} is not a live agent")
        joint = np.concatenate(
            [np.asarray(actions[a], dtype=np.float64).reshape(-1) for a in self.agents]
        )
        if joint.shape != self.env.action_space.shape:
            raise gymnasium.error.InvalidAction(
                f"actions: each agent's action has shape {self.env.robot_action_space.shape}"
            )
        observation, reward, terminated, truncated, info = self.env.step(joint)
        agents = self.agents
        if self.reward_mode == "shared":
            rewards = {a: float(reward) for a in agents}
        else:
            rewards = {a: float(self.env.robot_rewards[self._index[a]]) for a in agents}
        terminations = {a: bool(terminated) for a in agents}
        truncations = {a: bool(truncated) for a in agents}
        infos = {a: dict(info) for a in agents}
        observations = self._split(observation)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str | None:
        """As `FormationEnv.render`."""
        return self.env.render()

    def close(self) -> None:
        """Close the environment."""
        self.env.close()

    def state(self) -> np.ndarray:
        """The global observation: every robot's features, robot-major (N d,)."""
        return np.asarray(
            self.env.observation_port.Eval(self.env.simulator.get_context()), dtype=np.float64
        )


def parallel_env(**kwargs: object) -> FormationParallelEnv:
    """PettingZoo's constructor convention: ``parallel_env(scenario=..., reward=...)``."""
    return FormationParallelEnv(**kwargs)
