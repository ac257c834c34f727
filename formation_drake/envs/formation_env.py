"""FormationEnv: a Gymnasium environment on the very diagram `run` builds (docs/learning.md).

The diagram is `formation_drake.builder.build_diagram` of the scenario with the
``policy`` controller block in its environment form: the block's observation
(`formation_drake.laws.observation`) is exported as the diagram's ``observation`` output
and its sampled action as the ``action`` input, which `pydrake.gym.DrakeGymEnv` fixes
every step. The plant, the disturbances, the allocation, the speed loops and the loggers
are the run's; the Simulator is the run's (`formation_drake.simulate.make_simulator`).
"""

from __future__ import annotations

import contextlib
import copy
import math

import gymnasium
import numpy as np
from gymnasium import spaces
from pydrake.gym import DrakeGymEnv
from pydrake.systems.framework import DiagramBuilder

from formation_drake.batch.run_spec import RunSpec, prepare_scenario
from formation_drake.blocks import BlockSpec
from formation_drake.builder import BuiltDiagram, build_diagram, randomization
from formation_drake.controllers.policy import (
    ACTION_PORT,
    OBSERVATION_SYSTEM,
    SAMPLER_SYSTEM,
    action_bounds,
    policy_every,
    speed_bounds,
    torque_bound,
)
from formation_drake.errors import UserError
from formation_drake.laws.observation import YAW_RATE_FACTOR, features_per_robot, robot_bounds
from formation_drake.registry import resolve
from formation_drake.simulate import (
    LogDrain,
    RunResult,
    collect_logs,
    compute_run_metrics,
    make_simulator,
)
from formation_drake.systems.drake_views import trusted_views

# Weights of the reward's terms (docs/learning.md, "Reward").
DEFAULT_REWARD_WEIGHTS = {
    "tracking": 1.0,
    "torque_variation": 1e-4,
    "collision": 10.0,
    "termination": 10.0,
}


class FormationEnvError(gymnasium.error.Error, ValueError):
    """A bad argument of the environment: one line naming the argument (or field)."""


def _env_error(e: UserError) -> FormationEnvError:
    """The UserError of a field, named by the environment's argument where it is one
    (``controller.params.observation.neighbours`` -> ``neighbours``)."""
    text = str(e)
    for prefix in ("controller.params.observation.", "controller.params."):
        if text.startswith(prefix):
            return FormationEnvError(text[len(prefix) :])
    return FormationEnvError(text)


class FormationEnv(DrakeGymEnv):
    """Formation control of the scenario's robots by one policy that acts for all of them.

    Spaces (docs/learning.md, "Spaces"): the observation is robot-major (N d,), robot i's d
    features of `formation_drake.laws.observation` first; the action is robot-major
    (2N,): [v_c, w_c] per robot into the speed loops (``action="velocity"``) or
    [u_R, u_L] per robot into the plant (``action="torque"``).

    Args:
        scenario: a shipped scenario name or a YAML path.
        action: "velocity" or "torque".
        rate_hz: the policy's rate [Hz]; controller.rate_hz must be a whole multiple.
        neighbours: K nearest robots observed.
        obstacles: K nearest obstacles observed.
        sensing_range: range of neighbours and obstacles [m].
        max_tracking_error: bound of e_x, e_y [m]; beyond it the episode ends (diverged).
        speed_loops: the speed_loops block behind a velocity action (fsmc: the paper's).
        max_torque: wheel-torque bound of a torque action [N m] (torque_limit wins).
        reward_weights: {"tracking", "torque_variation", "collision", "termination"}
            over `DEFAULT_REWARD_WEIGHTS`.
        terminate_on_collision: end the episode at a collision (else only penalise it).
        duration: episode length [s] (default: simulation.duration); truncation.
        overrides: ("dotted.field", "YAML value") pairs, as ``run --set``.
        render_mode: None or "ansi" (a line of text per render).

    Raises:
        FormationEnvError: one line naming the argument or scenario field at fault.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 50}

    def __init__(
        self,
        scenario: str = "triangle_line",
        *,
        action: str = "velocity",
        rate_hz: float = 50.0,
        neighbours: int = 0,
        obstacles: int = 0,
        sensing_range: float = 5.0,
        max_tracking_error: float = 20.0,
        speed_loops: str = "fsmc",
        max_torque: float = 100.0,
        reward_weights: dict | None = None,
        terminate_on_collision: bool = True,
        duration: float | None = None,
        overrides: tuple | list = (),
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, "ansi"):
            raise FormationEnvError(f"render_mode: unknown {render_mode!r} (known: None, 'ansi')")
        self.weights = dict(DEFAULT_REWARD_WEIGHTS)
        for key, value in dict(reward_weights or {}).items():
            if key not in DEFAULT_REWARD_WEIGHTS:
                raise FormationEnvError(
                    f"reward_weights: unknown term {key!r} (known: "
                    f"{', '.join(DEFAULT_REWARD_WEIGHTS)})"
                )
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise FormationEnvError(f"reward_weights.{key}: must be a number >= 0")
            self.weights[key] = float(value)
        params = {
            "callable": ACTION_PORT,
            "rate_hz": float(rate_hz),
            "action": action,
            "speed_loops": speed_loops,
            "max_torque": float(max_torque),
            "observation": {
                "neighbours": int(neighbours),
                "obstacles": int(obstacles),
                "sensing_range": float(sensing_range),
                "max_tracking_error": float(max_tracking_error),
            },
        }
        spec = RunSpec(
            str(scenario),
            tuple((str(k), str(v)) for k, v in overrides),
            seed=None,
            controller=BlockSpec("policy", params),
            duration=None if duration is None else float(duration),
        )
        try:
            self._base = prepare_scenario(spec)
            s = self._base
            self._every = policy_every(rate_hz, s.controller.rate_hz, "rate_hz")
            probe = build_diagram(s, with_loggers=False)
            config = probe.controller_config
        except UserError as e:
            raise _env_error(e) from None
        self.scenario = s
        self.num_robots = n = probe.num_robots
        self.features = features_per_robot(config.observation)
        self.observation_config = config.observation
        self.control_period = 1.0 / s.controller.rate_hz
        self.duration = float(s.simulation.duration)
        self.terminate_on_collision = bool(terminate_on_collision)
        low, high = robot_bounds(config.observation, s.simulation.divergence_speed)
        self.robot_observation_space = spaces.Box(low, high, dtype=np.float64)
        observation_space = spaces.Box(np.tile(low, n), np.tile(high, n), dtype=np.float64)
        if config.action == "velocity":
            loops = resolve("controller", config.speed_loops)
            speed = speed_bounds(loops.config() if loops.info is not None else None)
            a_low, a_high = action_bounds("velocity", n, speed, 0.0)
        else:
            a_low, a_high = action_bounds("torque", n, (0.0, 0.0), torque_bound(config, s))
        self.robot_action_space = spaces.Box(a_low[:2], a_high[:2], dtype=np.float64)
        action_space = spaces.Box(a_low, a_high, dtype=np.float64)
        self.action_mode = config.action
        self.rate_hz = float(rate_hz)
        self._obstacles = np.asarray(s.world.obstacles, dtype=float).reshape(-1, 3)
        self._built: BuiltDiagram | None = None
        self._views = contextlib.ExitStack()
        self._episode_seed: int | None = None
        self._steps = 0
        self._done = False
        self._torque_seen = 0
        self.robot_rewards = np.zeros(n)
        self._last: dict = {}
        # DrakeGymEnv writes its render modes into self.metadata: an instance copy, so
        # the class's (which gymnasium.make reads) stays.
        self.metadata = dict(type(self).metadata)
        super().__init__(
            simulator=self._new_simulator,
            time_step=self._every * self.control_period,
            action_space=action_space,
            observation_space=observation_space,
            reward=self._reward,
            action_port_id="action",
            observation_port_id="observation",
            hardware=True,  # the start state is the scenario's, not a random context
        )
        self.metadata = {"render_modes": ["ansi"], "render_fps": self.rate_hz}
        self.render_mode = render_mode

    # -- building -----------------------------------------------------------------
    def episode_scenario(self, seed: int | None) -> object:
        """The scenario of an episode: ``run --seed seed`` (None: the nominal run)."""
        if seed is None:
            return copy.deepcopy(self._base)
        return randomization.seeded(self._base, seed)

    def _export(self, builder: DiagramBuilder) -> None:
        sampler = builder.GetSubsystemByName(SAMPLER_SYSTEM)
        observation = builder.GetSubsystemByName(OBSERVATION_SYSTEM)
        builder.ExportInput(sampler.GetInputPort("action"), "action")
        builder.ExportOutput(observation.GetOutputPort("observation"), "observation")

    def _new_simulator(self, generator: object) -> object:
        self._views.close()
        self._built = build_diagram(
            self.episode_scenario(self._episode_seed), before_build=self._export
        )
        simulator = make_simulator(self._built)
        self._views = contextlib.ExitStack()
        self._views.enter_context(trusted_views(self._built.diagram))
        plant_state = self._built.plant_block.outputs["state"]
        self._state_port = plant_state
        return simulator

    # -- the Gymnasium API --------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        """Start an episode: ``reset(seed=k)`` is ``run --seed k``; ``reset()`` draws the
        next seed from the environment's generator; ``options={"nominal": True}`` is the
        nominal run (``run`` without ``--seed``)."""
        options = dict(options or {})
        for key in options:
            if key != "nominal":
                raise FormationEnvError(f"options: unknown key {key!r} (known: nominal)")
        if seed is not None and (not isinstance(seed, int | np.integer) or seed < 0):
            raise FormationEnvError(f"seed: must be an integer >= 0, got {seed!r}")
        if options.get("nominal"):
            self._episode_seed = None
        elif seed is not None:
            self._episode_seed = int(seed)
        else:
            self._episode_seed = int(self.np_random.integers(2**31 - 1))
        self._steps = 0
        self._done = False
        self._torque_seen = 0
        try:
            observation, _ = super().reset(seed=seed)
        except UserError as e:
            raise _env_error(e) from None
        self.robot_rewards = np.zeros(self.num_robots)
        self._last = {"collision": np.zeros(self.num_robots, bool), "diverged": False}
        return observation, self._info()

    def step(self, action: object) -> tuple:
        """Hold `action` for one policy period (docs/learning.md, "Rates").

        Raises:
            gymnasium.error.ResetNeeded: before reset() or after the episode ended.
            gymnasium.error.InvalidAction: an action of the wrong shape, non-finite or
                outside the action space.
        """
        if self.simulator is None or self._built is None:
            raise gymnasium.error.ResetNeeded("step: call reset() first")
        if self._done:
            raise gymnasium.error.ResetNeeded("step: the episode has ended; call reset()")
        a = self.check_action(action)
        context = self.simulator.get_context()
        # The step ends on a control tick, n T, computed as the ticks are.
        target = min((self._steps + 1) * self._every * self.control_period, self.duration)
        self.time_step = target - context.get_time()
        observation, reward, terminated, truncated, _ = super().step(a)
        self._steps += 1
        terminated = bool(
            terminated
            or self._last["diverged"]
            or (self.terminate_on_collision and self._last["collision"].any())
        )
        truncated = bool(truncated or context.get_time() >= self.duration - 1e-9)
        if terminated:
            # Ending early must not pay: every robot is charged the time it leaves.
            left = max(self.duration - context.get_time(), 0.0)
            penalty = self.weights["termination"] * left
            self.robot_rewards = self.robot_rewards - penalty
            reward = float(self.robot_rewards.mean())
            self._last["termination"] = penalty
        self._done = terminated or truncated
        return observation, float(reward), terminated, truncated, self._info()

    def check_action(self, action: object) -> np.ndarray:
        """`action` as a (2N,) float array; InvalidAction naming what is wrong."""
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise gymnasium.error.InvalidAction(
                f"action: {type(action).__name__} is not an array of numbers"
            ) from None
        shape = self.action_space.shape
        if a.shape != shape:
            raise gymnasium.error.InvalidAction(
                f"action: shape {a.shape}, expected {shape} (2 per robot, robot-major)"
            )
        bad = ~np.isfinite(a)
        if bad.any():
            j = int(np.argmax(bad))
            raise gymnasium.error.InvalidAction(f"action[{j}] (robot f{j // 2 + 1}): not finite")
        low, high = self.action_space.low, self.action_space.high
        out = (a < low) | (a > high)
        if out.any():
            j = int(np.argmax(out))
            raise gymnasium.error.InvalidAction(
                f"action[{j}] (robot f{j // 2 + 1}) = {a[j]:g} is outside the action space "
                f"[{low[j]:g}, {high[j]:g}] (gymnasium.wrappers.ClipAction clips)"
            )
        return a

    def render(self) -> str | None:
        """ "ansi": one line (time, mean |e_x|, |e_y|, |e_theta|); None otherwise."""
        if self.render_mode != "ansi" or self.simulator is None:
            return None
        o = self.observation_port.Eval(self.simulator.get_context()).reshape(self.num_robots, -1)
        e = np.abs(o[:, :3]).mean(axis=0)
        t = self.simulator.get_context().get_time()
        return (
            f"t = {t:.3f} s  mean |e_x| = {e[0]:.4f} m  |e_y| = {e[1]:.4f} m  "
            f"|e_theta| = {e[2]:.4f} rad"
        )

    def close(self) -> None:
        """Drop the episode's Simulator and diagram."""
        self._views.close()
        self.simulator = None
        self._built = None
        super().close()

    # -- reward, termination, info ------------------------------------------------
    def _reward(self, system: object, context: object) -> float:
        """The team reward: the mean of `robot_rewards` (docs/learning.md, "Reward")."""
        n, built = self.num_robots, self._built
        o = self.observation_port.Eval(context).reshape(n, self.features)
        dt = self._every * self.control_period
        # The paper's tracking cost (Ave_c's integrand, docs/equations.md "Metrics").
        tracking = dt * (
            np.abs(o[:, 0]) + np.abs(o[:, 1]) + np.abs(o[:, 2])
            + np.abs(o[:, 5] - o[:, 3]) + np.abs(o[:, 6] - o[:, 4])
        ) / 5.0  # fmt: skip
        # Total variation of the applied wheel torques over the step (tv_torque's sum).
        log = built.loggers["control"].FindLog(context)
        torque = log.data()[: 2 * n, max(self._torque_seen - 1, 0) :]
        self._torque_seen = log.num_samples()
        with np.errstate(invalid="ignore"):
            tv = np.abs(np.diff(torque, axis=1)).sum(axis=1).reshape(n, 2).mean(axis=1)
        tv[~np.isfinite(tv)] = 0.0  # a diverged torque: the divergence ends the episode
        state_ctx = self._state_port.get_system().GetMyContextFromRoot(context)
        x = np.asarray(self._state_port.Eval(state_ctx)).reshape(n, 5)
        collision = self._collisions(x)
        bound = self.scenario.simulation.divergence_speed
        e_max = self.observation_config.max_tracking_error
        diverged = bool(
            not np.isfinite(x).all()
            or (np.abs(x[:, 3]) > bound).any()
            or (np.abs(x[:, 4]) > YAW_RATE_FACTOR * bound).any()
            or (np.abs(o[:, :2]) >= e_max).any()
        )
        w = self.weights
        r = -(w["tracking"] * tracking + w["torque_variation"] * tv + w["collision"] * collision)
        r[np.isnan(r)] = -w["collision"]
        self.robot_rewards = r
        self._last = {
            "collision": collision,
            "diverged": diverged,
            "tracking": tracking,
            "torque_variation": tv,
        }
        return float(self.robot_rewards.mean())

    def _collisions(self, x: np.ndarray) -> np.ndarray:
        """(N,) robot i overlaps another robot (centres closer than 2 rho) or an obstacle
        (clearance < 0, `formation_drake.evaluation.safety`)."""
        rho = self.scenario.robot.footprint_radius
        xy = x[:, :2]
        hit = np.zeros(len(xy), bool)
        if len(xy) > 1:
            d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            hit |= (d < 2.0 * rho).any(axis=1)
        if len(self._obstacles):
            ob = self._obstacles
            c = np.hypot(xy[:, None, 0] - ob[None, :, 0], xy[:, None, 1] - ob[None, :, 1])
            hit |= (c - ob[None, :, 2] - rho < 0).any(axis=1)
        return hit

    def _info(self) -> dict:
        context = self.simulator.get_context()
        info = {
            "time": float(context.get_time()),
            "seed": self._episode_seed,
            "robot_rewards": self.robot_rewards.copy(),
            "collision": bool(self._last["collision"].any()),
            "diverged": bool(self._last["diverged"]),
            "termination_penalty": float(self._last.get("termination", 0.0)),
        }
        for key in ("tracking", "torque_variation"):
            if key in self._last:
                info[key] = self._last[key].copy()
        return info

    # -- the episode as a run -----------------------------------------------------
    def episode_logs(self) -> dict[str, np.ndarray]:
        """The episode's logs so far, as a run's log.npz (`simulate.collect_logs`)."""
        if self._built is None:
            raise gymnasium.error.ResetNeeded("episode_logs: call reset() first")
        context = self.simulator.get_context()
        drain = LogDrain(self._built, float(context.get_time()))
        drain.drain(context, clear=False)  # the step's reward reads the Drake log too
        return collect_logs(self._built, drain)

    def episode_metrics(self) -> dict:
        """The paper's metrics of the episode so far (docs/equations.md "Metrics")."""
        built, context = self._built, self.simulator.get_context()
        allocation = built.allocator.get_allocation(built.allocator.GetMyContextFromRoot(context))
        logs = self.episode_logs()
        result = RunResult(
            scenario_name=built.scenario.name,
            controller="policy",
            num_robots=self.num_robots,
            seed=built.scenario.simulation.seed,
            duration=float(context.get_time()),
            logs=logs,
            allocation=allocation,
            tracking_start=float(allocation.init_time),
            wall_time=0.0,
        )
        return compute_run_metrics(built, result)
