"""The comparison controller's speed loops: FAGNTSMC on the middle and inner loops (Sec. 4)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues

from formation_drake.kernels.speed_loops import FAGNTSMC_GAINS, fagntsmc_sample
from formation_drake.laws.fagntsmc import FagntsmcGains
from formation_drake.systems.drake_views import numpy_view, releases_views
from formation_drake.systems.sampled_speed_loop import ANGULAR, LINEAR, SampledSpeedLoop


class _FagntsmcSpeedLoop(SampledSpeedLoop):
    """Fast adaptive-gain nonsingular terminal SMC of one speed channel (docs/controllers.md).

    Same ports as the SMC speed loops except that the switching gain is adapted inside
    (and exposed on `switching_gain` for logging) instead of read from an input. The
    integral E of the speed error is kept in the block's memory. A sample is one call of
    the compiled `fagntsmc_speed_loop_step`.
    """

    def __init__(
        self,
        num_robots: int,
        period: float,
        a: float,
        f: float,
        gains: FagntsmcGains,
        command_filter_hz: float = 0.0,
        torque_limit: float = 0.0,
    ) -> None:
        super().__init__(num_robots, period, command_filter_hz, extra_memory=1)
        self.a, self.f, self.gains = float(a), float(f), gains
        # The channel torque u_S = u_R + u_L (or u_D) can reach twice the wheel limit;
        # beyond it the integral is held (conditional integration, see fagntsmc_speed_loop_step).
        self._u_max = 2.0 * torque_limit if torque_limit > 0 else math.inf
        self._k_index = self.DeclareDiscreteState(np.full(num_robots, float(gains.K0)))
        self.DeclareStateOutputPort("switching_gain", self._k_index)
        self._timing[:2] = self.a, self.f
        values = {**vars(gains), "g2": gains.g2}
        self._gains = np.array([float(values[k]) for k in FAGNTSMC_GAINS])
        self._u_max_array = np.array([self._u_max])
        self._scratch = np.zeros(3 * num_robots)  # e, |E|, |e| of the kernels
        self._powers = np.zeros(4 * num_robots)  # their powers (numpy's pow)

    def _bind(self, context: Context, discrete_state: DiscreteValues) -> None:
        super()._bind(context, discrete_state)
        self._k_out = numpy_view(discrete_state.get_mutable_value(self._k_index))

    @releases_views
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        if self._stale(context, discrete_state):
            self._bind(context, discrete_state)
        fagntsmc_sample(
            self._cmd_in.read(context),
            self._state_in.read(context),
            self._channel,
            self._gains,
            self._timing,
            self._u_max_array,
            self._mem_out,
            self._k_out,
            self._u_out,
            self._sv_out,
            self._scratch,
            self._powers,
        )


class FagntsmcLinearSpeedLoop(_FagntsmcSpeedLoop):
    """Middle loop of the F algorithm: v_c, robot state -> torque sum u_S.

    Ports: linear_velocity_command (N), robot_state (5N) -> torque_sum (N),
    sliding_variable (2N: [s, s']), switching_gain (N: K_hat).
    """

    _channel = LINEAR
    _command_port_name = "linear_velocity_command"
    _output_name = "torque_sum"


class FagntsmcAngularSpeedLoop(_FagntsmcSpeedLoop):
    """Inner loop of the F algorithm: w_c, robot state -> torque difference u_D.

    Ports: angular_velocity_command (N), robot_state (5N) -> torque_difference (N),
    sliding_variable (2N: [s, s']), switching_gain (N: K_hat).
    """

    _channel = ANGULAR
    _command_port_name = "angular_velocity_command"
    _output_name = "torque_difference"
