"""LinearSpeedLoop (middle) and AngularSpeedLoop (inner) of Fig. 4: Eq. (13)-(16).

Both are first-order sliding-mode speed loops, s = cmd - x, with the reaching law
s' = -C s - q(t) sgn(s); the switching gain q(t) arrives on an input port, so the same
block serves the fuzzy SMC (gain from the FuzzyGainScheduler), the constant-gain SMC (a
ConstantVectorSource) and the boundary-layer SMC (phi > 0).
"""

from __future__ import annotations

from pydrake.systems.framework import BasicVector, Context, DiscreteValues

from formation_drake.kernels.speed_loops import smc_speed_loop_step
from formation_drake.systems.drake_views import InputView, numpy_view, releases_views
from formation_drake.systems.sampled_speed_loop import ANGULAR, LINEAR, SampledSpeedLoop


class _SmcSpeedLoop(SampledSpeedLoop):
    """The SMC law of one channel on the shared sampled speed-loop block.

    A sample is one call of the compiled `smc_speed_loop_step` (Eq. (13)-(16)).
    """

    def __init__(
        self,
        num_robots: int,
        period: float,
        a: float,
        f: float,
        gain: float,
        boundary_layer: float = 0.0,
        command_filter_hz: float = 0.0,
    ) -> None:
        super().__init__(num_robots, period, command_filter_hz)
        self.a, self.f = float(a), float(f)
        # [C, phi] live in the context so that live tuning can change them between steps.
        self._param = self.DeclareNumericParameter(
            BasicVector([float(gain), float(boundary_layer)])
        )
        self._gain_port = self.DeclareVectorInputPort("switching_gain", num_robots)
        self._gain_in = InputView(self._gain_port)
        self._input_views.append(self._gain_in)
        self._timing[:2] = self.a, self.f

    def set_gain(self, context: Context, gain: float) -> None:
        """Set the loop gain C (C2 or C3) in this system's `context` (live tuning)."""
        context.get_mutable_numeric_parameter(self._param).SetAtIndex(0, float(gain))

    def _bind(self, context: Context, discrete_state: DiscreteValues) -> None:
        super()._bind(context, discrete_state)
        self._param_view = numpy_view(context.get_numeric_parameter(self._param).get_value())

    @releases_views
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        if self._stale(context, discrete_state):
            self._bind(context, discrete_state)
        if self._param_view[1] < 0.0:
            raise ValueError(f"boundary-layer width phi must be >= 0, got {self._param_view[1]}")
        smc_speed_loop_step(
            self._cmd_in.read(context),
            self._state_in.read(context),
            self._channel,
            self._gain_in.read(context),
            self._param_view,
            self._timing,
            self._mem_out,
            self._u_out,
            self._sv_out,
        )


class LinearSpeedLoop(_SmcSpeedLoop):
    """Middle loop: v_c, robot state, q_v(t) -> torque sum u_S (Eq. (13)-(16), Fig. 4).

    u_S = (1/a_v)[v_c' + f_v v + C2 s_v + q_v sgn(s_v)], s_v = v_c - v, with v_c' by a
    backward difference (optionally low-pass filtered).

    Ports:
        linear_velocity_command (input, N), robot_state (input, 5N),
        switching_gain (input, N): q_v;
        torque_sum (output, N): u_S = u_R + u_L [N m];
        sliding_variable (output, 2N): [s_v (N), s_v' (N)].
    """

    _channel = LINEAR
    _command_port_name = "linear_velocity_command"
    _output_name = "torque_sum"


class AngularSpeedLoop(_SmcSpeedLoop):
    """Inner loop: w_c, robot state, q_w(t) -> torque difference u_D (Eq. (13)-(16)).

    u_D = (1/a_w)[w_c' + f_w w + C3 s_w + q_w sgn(s_w)], s_w = w_c - w.

    Ports:
        angular_velocity_command (input, N), robot_state (input, 5N),
        switching_gain (input, N): q_w;
        torque_difference (output, N): u_D = u_R - u_L [N m];
        sliding_variable (output, 2N): [s_w (N), s_w' (N)].
    """

    _channel = ANGULAR
    _command_port_name = "angular_velocity_command"
    _output_name = "torque_difference"
