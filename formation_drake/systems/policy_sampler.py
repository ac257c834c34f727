"""The policy's two systems: its observation and its sampled, held action (docs/learning.md).

`PolicyObservation` computes `formation_drake.laws.observation.observe` on demand (an
output port: it costs nothing between the samples that read it). `PolicySampler` takes
the action every policy period, either from its ``action`` input (the Gymnasium
environment fixes it) or by calling a Python policy on the observation (the ``policy``
controller block in run, compare, sweep, tune), and holds it in its discrete state, so
the speed loops (or the plant) read it at the control rate from C++ state output ports.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from formation_drake.errors import UserError
from formation_drake.laws.observation import (
    ObservationConfig,
    features_per_robot,
    observe,
    robot_bounds,
)

ACTION_MODES = ("velocity", "torque")


class PolicyObservation(LeafSystem):
    """reference (5N), robot_state (5N) -> observation (N d), robot-major.

    Ports:
        reference (input, 5N), robot_state (input, 5N, measured);
        observation (output, N d): `observe` flattened, robot i's d features first.

    Args:
        num_robots: N.
        config: the observation settings.
        speed_bound: V [m/s] (``simulation.divergence_speed``).
        obstacles: (M, 3) [x, y, radius].
        footprint_radius: rho [m].
    """

    def __init__(
        self,
        num_robots: int,
        config: ObservationConfig,
        speed_bound: float,
        obstacles: np.ndarray,
        footprint_radius: float,
    ) -> None:
        super().__init__()
        n = num_robots
        self.num_robots, self.config = n, config
        self._args = (config, float(speed_bound), np.asarray(obstacles, float).reshape(-1, 3))
        self._rho = float(footprint_radius)
        self._bounds = robot_bounds(config, speed_bound)
        self._ref = self.DeclareVectorInputPort("reference", 5 * n)
        self._state = self.DeclareVectorInputPort("robot_state", 5 * n)
        self.size = n * features_per_robot(config)
        self.DeclareVectorOutputPort(
            "observation",
            self.size,
            self._calc,
            {self._ref.ticket(), self._state.ticket()},
        )

    def observe(self, reference: np.ndarray, state: np.ndarray) -> np.ndarray:
        """The (N d,) observation of stacked reference and state (`observe`)."""
        config, bound, obstacles = self._args
        return observe(
            reference, state, config, bound, obstacles, self._rho, self._bounds
        ).reshape(-1)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.observe(self._ref.Eval(context), self._state.Eval(context)))


class PolicySampler(LeafSystem):
    """The action, sampled every `every`-th control tick from t = 0 and held.

    The sampler runs on the control period itself, so that its samples fall on the very
    control ticks (a period of its own, k T, would put its event times an ulp off the
    control ticks' n T), and does nothing on the other ticks. Action layout (robot-major,
    2 per robot): velocity mode [v_c, w_c] [m/s, rad/s], torque mode [u_R, u_L] [N m].
    Before the first sample the held action is zero.

    Ports:
        action (input, 2N) when `policy` is None; else observation (input, N d);
        velocity mode: linear_velocity_command (output, N), angular_velocity_command
        (output, N); torque mode: wheel_torque (output, 2N). All are state outputs.

    Args:
        num_robots: N.
        period: the control period T [s].
        every: k, the control ticks per policy sample (policy period k T).
        mode: "velocity" or "torque".
        observation_size: N d (with a policy).
        policy: observation (N d,) -> action (2N,) or (N, 2); None: the action input.
        check: called on the policy's raw return and the time; returns the (2N,) action
            or raises UserError (`formation_drake.controllers.policy` names the field).
    """

    def __init__(
        self,
        num_robots: int,
        period: float,
        every: int,
        mode: str,
        observation_size: int = 0,
        policy: Callable[[np.ndarray], object] | None = None,
        check: Callable[[object, float], np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        if mode not in ACTION_MODES:
            raise UserError(f"action: unknown {mode!r} (known: {', '.join(ACTION_MODES)})")
        n = num_robots
        self.num_robots, self.mode, self.period = n, mode, float(period)
        self.every = int(every)
        self._policy, self._check = policy, check
        if policy is None:
            self._in = self.DeclareVectorInputPort("action", 2 * n)
        else:
            self._in = self.DeclareVectorInputPort("observation", observation_size)
        if mode == "velocity":
            self._v = self.DeclareDiscreteState(n)
            self._w = self.DeclareDiscreteState(n)
            self.DeclareStateOutputPort("linear_velocity_command", self._v)
            self.DeclareStateOutputPort("angular_velocity_command", self._w)
        else:
            self._u = self.DeclareDiscreteState(2 * n)
            self.DeclareStateOutputPort("wheel_torque", self._u)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        t = context.get_time()
        if self.every > 1 and round(t / self.period) % self.every:
            return  # the buffer holds the current state: the action is held
        value = self._in.Eval(context)
        if self._policy is not None:
            raw = self._policy(value.copy())
            value = self._check(raw, t)
        if self.mode == "velocity":
            discrete_state.set_value(self._v, value[0::2])
            discrete_state.set_value(self._w, value[1::2])
        else:
            discrete_state.set_value(self._u, value)
