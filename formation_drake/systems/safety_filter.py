"""CbfSafetyFilter: nominal wheel torques, robot state -> filtered torques (docs/safety.md).

A sampled block at the control rate. At each tick it holds the robot state it sees; its
output is the compiled filter (`formation_drake.kernels.safety_filter.filter_torques`)
applied to the nominal torque on its input and that held state, computed once per tick
(a cache entry that depends on the nominal torque and the held state only, not on the
plant's state between ticks; a call with the inputs of the last one reuses its result).
So the filter adds no sample of delay: on [t, t + h) the
plant gets filter(u_nom(t), x(t)), and a filter that never acts leaves every number of
a run as it is without it.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

# Log name of each diagnostic the compiled filter writes per robot: safety_<name>.
SIGNAL_PREFIX = "safety_"


class CbfSafetyFilter(LeafSystem):
    """The built-in cbf filter: one compiled call per control tick for all N robots.

    Ports:
        wheel_torque (input, 2N): the nominal torques u_nom [u_R, u_L per robot] [N m].
        robot_state (input, 5N): the measured state, sampled at every tick.
        wheel_torque (output, 2N): the filtered torques u [N m].
        safety_<name> (output, N each): the filter's diagnostics per robot, one port per
            name of the kernel's DIAGNOSTICS (``safety_intervened``,
            ``safety_min_barrier``, ...), logged at the control log rate.

    Args:
        num_robots: N.
        period: the control period [s].
        obstacles: (M, 3) rows x, y, influence radius [m].
        params: the kernel's params vector (names: ``kernel.PARAMS``), fixed for the run.
        kernel: the module with ``filter_torques``, ``PARAMS`` and ``DIAGNOSTICS``.
    """

    def __init__(
        self,
        num_robots: int,
        period: float,
        obstacles: np.ndarray,
        params: np.ndarray,
        kernel: object,
    ) -> None:
        super().__init__()
        self.set_name("cbf_safety_filter")
        n = self.num_robots = int(num_robots)
        self.period = float(period)
        self.obstacles = np.ascontiguousarray(obstacles, dtype=float).reshape(-1, 3)
        self.kernel = kernel
        self.diagnostics = tuple(kernel.DIAGNOSTICS)
        self.signal_names = tuple(SIGNAL_PREFIX + name for name in self.diagnostics)
        d = len(self.diagnostics)
        self._nominal = self.DeclareVectorInputPort("wheel_torque", 2 * n)
        self._state = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._held = self.DeclareDiscreteState(5 * n)
        self.params = np.ascontiguousarray(params, dtype=float)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._sample)
        self.DeclareInitializationDiscreteUpdateEvent(self._sample)
        # The kernel's result [u (2N), diagnostics (N x D)], once per tick.
        self._result = self.DeclareCacheEntry(
            "filtered_torques",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(2 * n + n * d)),
                calc=self._filter,
            ),
            {self.xd_ticket(), self.input_port_ticket(self._nominal.get_index())},
        )
        prerequisites = {self._result.ticket()}
        self.DeclareVectorOutputPort("wheel_torque", 2 * n, self._output_torque, prerequisites)
        for k, name in enumerate(self.signal_names):
            self.DeclareVectorOutputPort(
                name, n, lambda c, out, k=k: self._output_diagnostic(c, out, k), prerequisites
            )
        self.ticks = 0  # kernel calls, and their wall time [s] (metrics.json)
        self.seconds = 0.0
        # (u_nom, state, result) of the last kernel call: with a continuous plant Drake
        # evaluates the cache entry up to three times per tick (a discrete update marks
        # every discrete state changed; a log sink asks before the update), and the same
        # inputs give the same result.
        self._memo: tuple | None = None

    def _sample(self, context: Context, discrete_state: object) -> None:
        discrete_state.get_mutable_vector(self._held).SetFromVector(self._state.Eval(context))

    def _filter(self, context: Context, value: AbstractValue) -> None:
        n = self.num_robots
        out = value.get_mutable_value()
        # Views of Drake's vectors (no copies); the kernel only reads them.
        u_nom = self._nominal.EvalBasicVector(context).get_value()
        state = context.get_discrete_state(self._held).get_value()
        memo = self._memo
        if memo is not None and np.array_equal(memo[0], u_nom) and np.array_equal(memo[1], state):
            out[:] = memo[2]  # the same inputs as the last call: Drake re-asked
            return
        u_out = out[: 2 * n]
        diag = out[2 * n :].reshape(n, len(self.diagnostics))
        start = time.perf_counter()
        self.kernel.filter_torques(u_nom, state, self.obstacles, self.params, u_out, diag)
        self.seconds += time.perf_counter() - start
        self.ticks += 1
        self._memo = (u_nom.copy(), state.copy(), out.copy())

    def _output_torque(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._result.Eval(context)[: 2 * self.num_robots])

    def _output_diagnostic(self, context: Context, output: BasicVector, k: int) -> None:
        n = self.num_robots
        diag = self._result.Eval(context)[2 * n :].reshape(n, len(self.diagnostics))
        output.SetFromVector(diag[:, k])

    def time_per_tick(self) -> float:
        """Mean wall time of one kernel call so far [s] (NaN before the first)."""
        return self.seconds / self.ticks if self.ticks else float("nan")
