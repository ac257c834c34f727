"""Wheel torque mix: (u_S, u_D) -> robot-major (u_R, u_L), the last step of Eq. (16)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem
from pydrake.systems.primitives import MatrixGain

from formation_drake.kernels.speed_loops import mix_wheel_torques
from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view, releases_views

# Up to this many robots Drake's C++ MatrixGain (dense 2N x 2N) is cheaper than a Python
# block; beyond it the dense product costs more than one vectorized Python call.
DENSE_MIX_MAX_ROBOTS = 32


class WheelTorqueMix(LeafSystem, KeptViews):
    """u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2, interleaved robot-major.

    The wheel mix of Eq. (13)-(16), docs/equations.md, "Three closed loops".

    Ports:
        torque_sum (input, N), torque_difference (input, N);
        wheel_torque (output, 2N): [u_R0, u_L0, u_R1, u_L1, ...] [N m].
    """

    def __init__(self, num_robots: int) -> None:
        super().__init__()
        n = num_robots
        self._sum_port = self.DeclareVectorInputPort("torque_sum", n)
        self._diff_port = self.DeclareVectorInputPort("torque_difference", n)
        self._sum_in = InputView(self._sum_port)
        self._diff_in = InputView(self._diff_port)
        self._out_vector = None
        self._out_view: np.ndarray | None = None
        # Depends on the two inputs only (not on time or the plant state), so Drake keeps
        # the result for both RK2 stages of a step instead of recomputing it.
        self.DeclareVectorOutputPort(
            "wheel_torque",
            2 * n,
            self._calc,
            {self._sum_port.ticket(), self._diff_port.ticket()},
        )
        self.DeclareInitializationPublishEvent(self._forget_views)

    def _forget_views(self, context: Context) -> None:
        self._sum_in.forget()
        self._diff_in.forget()
        self._out_vector = None

    @releases_views
    def _calc(self, context: Context, output: BasicVector) -> None:
        # Straight into a view of the output vector: no copy, no temporary.
        if not self._views_trusted or output is not self._out_vector:
            self._out_vector = output
            self._out_view = numpy_view(output.get_mutable_value())
        mix_wheel_torques(self._sum_in.read(context), self._diff_in.read(context), self._out_view)


def mix_matrix(num_robots: int) -> np.ndarray:
    """The (2N, 2N) matrix taking [u_S (N); u_D (N)] to robot-major [u_R, u_L] pairs."""
    n = num_robots
    m = np.zeros((2 * n, 2 * n))
    i = np.arange(n)
    m[2 * i, i] = 0.5
    m[2 * i, n + i] = 0.5
    m[2 * i + 1, i] = 0.5
    m[2 * i + 1, n + i] = -0.5
    return m


def make_dense_mix(num_robots: int) -> MatrixGain:
    """The same map as WheelTorqueMix as a C++ MatrixGain on the stacked [u_S; u_D]."""
    return MatrixGain(mix_matrix(num_robots))
