"""PositionLoop: the outer loop of Fig. 4, reference and robot state -> (v_c, w_c)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from formation_drake.kernels.position_loop import (
    LAW_KANAYAMA,
    LAW_SMC,
    params_vector,
    position_loop_step,
)
from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view, releases_views

if TYPE_CHECKING:  # a config type in signatures only: systems sit below scenario
    from formation_drake.scenario import PositionLoopConfig


class PositionLoop(LeafSystem, KeptViews):
    """Outer position loop of the three closed loops, sampled every `period` seconds.

    Implements Fig. 4 (outer loop) with the follower-frame errors of Eq. (10) and the
    kinematic sliding-mode law of docs/equations.md, "Three closed loops" (or the Kanayama
    law). A sample runs the
    compiled `formation_drake.kernels.position_loop.position_loop_step` on views of the
    inputs and the state (`drake_views`); `commands` runs its plain-Python reference.

    Ports:
        reference (input, 5N): robot-major [x_d, y_d, theta_d, v_d, w_d].
        robot_state (input, 5N): robot-major [x, y, theta, v, w] (measured).
        linear_velocity_command (output, N): v_c, held between samples.
        angular_velocity_command (output, N): w_c, held between samples.
        tracking_error (output, 3N): quantity-major [e_x (N), e_y (N), e_theta (N)].

    Args:
        num_robots: N.
        period: sample period [s].
        gain: C1, the outer-loop gain.
        config: law, switching terms and clipping bounds.
    """

    def __init__(
        self, num_robots: int, period: float, gain: float, config: PositionLoopConfig
    ) -> None:
        super().__init__()
        n = num_robots
        self.num_robots = n
        self.gain = float(gain)
        self.config = config
        # C1 lives in the context so that live tuning can change it between steps.
        self._gain_param = self.DeclareNumericParameter(BasicVector([float(gain)]))
        self._ref_port = self.DeclareVectorInputPort("reference", 5 * n)
        self._state_port = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._v_index = self.DeclareDiscreteState(n)
        self._w_index = self.DeclareDiscreteState(n)
        self._e_index = self.DeclareDiscreteState(3 * n)
        self.DeclareStateOutputPort("linear_velocity_command", self._v_index)
        self.DeclareStateOutputPort("angular_velocity_command", self._w_index)
        self.DeclareStateOutputPort("tracking_error", self._e_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(self._forget_views)
        c = config
        self._params = params_vector(c)
        self._law = LAW_KANAYAMA if c.law == "kanayama" else LAW_SMC
        self._kve = np.zeros(n)  # scratch of the kernels: k_y v_d e_y, its arctan
        self._atan_kve = np.zeros(n)
        self._reference_in = InputView(self._ref_port)
        self._state_in = InputView(self._state_port)
        self._bound: tuple = (None, None)

    def _forget_views(self, context: Context) -> None:
        self._bound = (None, None)
        self._reference_in.forget()
        self._state_in.forget()

    def _bind(self, context: Context, discrete_state: DiscreteValues) -> None:
        self._bound = (context, discrete_state)
        self._gain_view = numpy_view(context.get_numeric_parameter(self._gain_param).get_value())
        self._v_out = numpy_view(discrete_state.get_mutable_value(self._v_index))
        self._w_out = numpy_view(discrete_state.get_mutable_value(self._w_index))
        self._e_out = numpy_view(discrete_state.get_mutable_value(self._e_index))

    def set_gain(self, context: Context, gain: float) -> None:
        """Set C1 in this system's `context` (live tuning)."""
        context.get_mutable_numeric_parameter(self._gain_param).SetAtIndex(0, float(gain))

    def commands(
        self, reference: np.ndarray, state: np.ndarray, gain: float | None = None
    ) -> tuple[np.ndarray, ...]:
        """(v_c, w_c, e_x, e_y, e_th) for stacked reference and state (Eq. (10), Fig. 4).

        The plain-Python reference of the kernels that a sample runs, on copies.
        """
        n = self.num_robots
        v_c, w_c, errors = np.empty(n), np.empty(n), np.empty(3 * n)
        position_loop_step(
            np.asarray(reference, dtype=float),
            np.asarray(state, dtype=float),
            np.array([self.gain if gain is None else float(gain)]),
            self._params,
            self._law,
            v_c,
            w_c,
            errors,
            np.empty(n),
            np.empty(n),
            compiled=False,
        )
        return v_c, w_c, errors[:n], errors[n : 2 * n], errors[2 * n :]

    @releases_views
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        if self._stale(context, discrete_state):
            self._bind(context, discrete_state)
        position_loop_step(
            self._reference_in.read(context),
            self._state_in.read(context),
            self._gain_view,
            self._params,
            self._law,
            self._v_out,
            self._w_out,
            self._e_out,
            self._kve,
            self._atan_kve,
        )
