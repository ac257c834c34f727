"""N differential-drive robots as one Drake system (Fig. 2, 5): continuous, or fused RK2."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import (
    BasicVector,
    Context,
    ContinuousState,
    DiscreteValues,
    LeafSystem,
)

from formation_drake.kernels.plant import (
    fused_rk2_hold,
    fused_rk2_state,
    plant_derivatives_step,
)
from formation_drake.laws.plant import (
    STATE_SIZE,
    WHEELS,
    RobotParams,
    plant_coefficients,
    validate_robot_params,
)
from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view, releases_views


class WheeledRobotPlant(LeafSystem, KeptViews):
    """N wheeled robots with wheel torques and disturbance torques as inputs.

    Implements the corrected Eq. (4), (7)-(9) of the paper (docs/equations.md, "Plant"); the
    numerics
    are the kernel `formation_drake.kernels.plant.plant_derivatives_step` (run on views
    of the state, the inputs and the derivative buffer, `drake_views`).

    Ports:
        wheel_torque (input, 2N): robot-major [u_R0, u_L0, u_R1, u_L1, ...] [N m].
        disturbance (input, 2N): robot-major [d_R0, d_L0, ...] [N m].
        state (output, 5N): robot-major [x0, y0, theta0, v0, w0, x1, ...]; the
            continuous state itself (no direct feedthrough).

    Args:
        num_robots: N >= 1.
        params: the physical parameters, shared by all robots.
    """

    def __init__(self, num_robots: int, params: RobotParams | None = None) -> None:
        super().__init__()
        if num_robots < 1:
            from formation_drake.errors import UserError

            raise UserError(f"num_robots: must be at least 1, got {num_robots}")
        self.params = params if params is not None else RobotParams()
        validate_robot_params(self.params)
        self.num_robots = num_robots
        self._coeffs = plant_coefficients(self.params)
        self._com_offset = float(self.params.com_offset)
        n = num_robots
        self._torque_port = self.DeclareVectorInputPort("wheel_torque", WHEELS * n)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", WHEELS * n)
        state_index = self.DeclareContinuousState(STATE_SIZE * n)
        self.DeclareStateOutputPort("state", state_index)
        c = self._coeffs
        self._kernel_coeffs = np.array(
            [c.a_v, c.f_v, c.g_v, c.a_w, c.f_w, c.g_w, self._com_offset], dtype=float
        )
        self._torque_in = InputView(self._torque_port)
        self._disturbance_in = InputView(self._disturbance_port)
        self._bound: tuple = (None, None)
        self.DeclareInitializationPublishEvent(self._forget_views)

    def _forget_views(self, context: Context) -> None:
        self._bound = (None, None)
        self._torque_in.forget()
        self._disturbance_in.forget()

    def _bind(self, context: Context, derivatives: ContinuousState) -> None:
        self._bound = (context, derivatives)
        self._x = numpy_view(context.get_continuous_state_vector().get_value())
        self._xdot = numpy_view(derivatives.get_mutable_vector().get_mutable_value())

    def set_initial_state(self, context: Context, state: np.ndarray) -> None:
        """Write the stacked (5N,) initial state into `context`."""
        context.SetContinuousState(np.asarray(state, dtype=float).reshape(-1))

    @releases_views
    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        if self._stale(context, derivatives):
            self._bind(context, derivatives)
        plant_derivatives_step(
            self._x,
            self._torque_in.read(context),
            self._disturbance_in.read(context),
            self._kernel_coeffs,
            self._xdot,
        )


class FusedWheeledRobotPlant(LeafSystem, KeptViews):
    """The robots of `WheeledRobotPlant` as a periodic discrete system that steps itself.

    Implements the corrected Eq. (4), (7)-(9) of the paper with the RK2 step of Drake's
    RungeKutta2Integrator fused into one compiled kernel
    (`formation_drake.kernels.plant.fused_rk2_state`), so that the Simulator drives the
    plant by its events and has no continuous state to integrate (the
    ``simulation.integrator: fused_rk2`` mode). The discrete state holds the robots'
    state at the last sample t_k and the disturbance there; the `state` output at time
    t > t_k is the step from it over h = t - t_k with the wheel torque held and the
    disturbance of the input at t, which is what the continuous plant under runge_kutta2
    with step h sees (the torque comes from discrete blocks). At each sample the update
    keeps that output, so every block sampled at t_{k+1}, and every logger, reads
    x(t_{k+1}) as it would from the continuous plant.

    Ports: as `WheeledRobotPlant` (wheel_torque, disturbance -> state), but `state` now
    depends on both inputs (it is the step's result).

    Args:
        num_robots: N >= 1.
        period: the sample period h [s] (the control period).
        params: the physical parameters, shared by all robots.
    """

    def __init__(self, num_robots: int, period: float, params: RobotParams | None = None) -> None:
        super().__init__()
        if num_robots < 1:
            from formation_drake.errors import UserError

            raise UserError(f"num_robots: must be at least 1, got {num_robots}")
        self.params = params if params is not None else RobotParams()
        validate_robot_params(self.params)
        self.num_robots = n = num_robots
        c = plant_coefficients(self.params)
        self._kernel_coeffs = np.array(
            [c.a_v, c.f_v, c.g_v, c.a_w, c.f_w, c.g_w, float(self.params.com_offset)]
        )
        self._torque_port = self.DeclareVectorInputPort("wheel_torque", WHEELS * n)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", WHEELS * n)
        # [x (5N), t of the last sample, disturbance there (2N)]
        self._memory_index = self.DeclareDiscreteState((STATE_SIZE + WHEELS) * n + 1)
        self._state_port = self.DeclareVectorOutputPort(
            "state",
            STATE_SIZE * n,
            self._calc_state,
            {
                self.time_ticket(),
                self.xd_ticket(),
                self._torque_port.ticket(),
                self._disturbance_port.ticket(),
            },
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(self._forget_views)
        self._torque_in = InputView(self._torque_port)
        self._disturbance_in = InputView(self._disturbance_port)
        self._out_vector = None
        self._out_view: np.ndarray | None = None
        self._computed: tuple | None = None  # (t, disturbance view) of the last output
        self._bound: tuple = (None, None)

    def _forget_views(self, context: Context) -> None:
        self._bound = (None, None)
        self._out_vector = None
        self._computed = None
        self._torque_in.forget()
        self._disturbance_in.forget()

    def set_initial_state(self, context: Context, state: np.ndarray) -> None:
        """Write the stacked (5N,) initial state into `context` (held from t = 0)."""
        n = self.num_robots
        memory = np.zeros((STATE_SIZE + WHEELS) * n + 1)
        memory[: STATE_SIZE * n] = np.asarray(state, dtype=float).reshape(-1)
        memory[STATE_SIZE * n] = context.get_time()
        context.SetDiscreteState(memory)

    @releases_views
    def _calc_state(self, context: Context, output: BasicVector) -> None:
        if not self._views_trusted or output is not self._out_vector:
            self._out_vector = output
            self._out_view = numpy_view(output.get_mutable_value())
        t = context.get_time()
        disturbance = self._disturbance_in.read(context)
        fused_rk2_state(
            t,
            context.get_discrete_state(self._memory_index).get_value(),
            self._torque_in.read(context),
            disturbance,
            self._kernel_coeffs,
            self._out_view,
        )
        # What the update at t keeps, while the views are trusted (see `_update`).
        self._computed = (t, disturbance) if self._views_trusted else None

    @releases_views
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        t = context.get_time()
        computed = self._computed
        if self._views_trusted and computed is not None and computed[0] == t:
            # The output was computed at this sample (for a logger or a block sampled
            # now) from this very state and these inputs, none of which has changed
            # since: keep what it computed, without two more calls into Drake.
            state, disturbance = self._out_view, computed[1]
        else:
            # Before the views are bound: outside `trusted_views` the output's callback
            # lets go of every view when it returns.
            state = self._state_port.Eval(context)
            disturbance = self._disturbance_in.read(context)
        if self._stale(context, discrete_state):
            self._bound = (context, discrete_state)
            self._memory_out = numpy_view(discrete_state.get_mutable_value(self._memory_index))
        fused_rk2_hold(t, state, disturbance, self._memory_out)
