"""WheeledRobotPlant: N differential-drive robots as one continuous Drake system (Fig. 2, 5)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, ContinuousState, LeafSystem

from formation_drake.kernels.plant import plant_derivatives_step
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

    Implements the corrected Eq. (4), (7)-(9) of the paper (SPEC section 3); the numerics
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
