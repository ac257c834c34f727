"""SampledSpeedLoop: what every speed-loop block of Fig. 4 shares (middle and inner loops).

A periodic discrete block of one speed channel (v or w) for all N robots: it reads the
commanded speed and the robot state, and holds the channel torque and the sliding
variable [s, s'] as its outputs. The ports, the discrete state and the views live here;
the law (Eq. (13)-(16), or FAGNTSMC) is the subclass's compiled kernel.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view

# Index of the channel in the per-robot state [x, y, theta, v, w].
LINEAR, ANGULAR = 3, 4


class SampledSpeedLoop(LeafSystem, KeptViews):
    """Base of LinearSpeedLoop/AngularSpeedLoop and of the FAGNTSMC speed loops.

    Ports declared here: <command> (input, N), robot_state (input, 5N),
    <torque> (output, N), sliding_variable (output, 2N: [s (N), s' (N)]).

    Subclasses set `_channel`, `_command_port_name`, `_output_name` and implement
    `_update` as one call of their compiled kernel (`formation_drake.kernels.speed_loops`)
    on the views that `_bind` keeps; the memory holds `extra_memory` N-long blocks of the
    subclass's own state after the shared [cmd, cmd', s] blocks (cmd' by the kernels'
    `command_rate`).

    Args:
        num_robots: N.
        period: sample period [s].
        command_filter_hz: cut-off of the first-order filter on the command rate [Hz];
            0 = plain backward difference.
        extra_memory: number of N-long state blocks the subclass needs.
    """

    _channel: int = LINEAR
    _command_port_name = ""
    _output_name = ""

    def __init__(
        self, num_robots: int, period: float, command_filter_hz: float, extra_memory: int = 0
    ) -> None:
        super().__init__()
        n = self.num_robots = num_robots
        self.period = float(period)
        self._alpha = (
            1.0 - math.exp(-2.0 * math.pi * command_filter_hz * period)
            if command_filter_hz > 0
            else 1.0
        )
        self._extra = extra_memory
        self._cmd_port = self.DeclareVectorInputPort(self._command_port_name, n)
        self._state_port = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._u_index = self.DeclareDiscreteState(n)
        self._s_index = self.DeclareDiscreteState(2 * n)
        # [previous command (N), filtered command rate (N), previous s (N),
        #  subclass memory (extra_memory x N), initialized (1)]
        self._mem_index = self.DeclareDiscreteState((3 + extra_memory) * n + 1)
        self.DeclareStateOutputPort(self._output_name, self._u_index)
        self.DeclareStateOutputPort("sliding_variable", self._s_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(self._forget_views)
        self._cmd_in = InputView(self._cmd_port)
        self._state_in = InputView(self._state_port)
        self._input_views = [self._cmd_in, self._state_in]  # subclasses add theirs
        # [a, f, filter alpha, period] of the compiled kernels (a, f set by subclasses).
        self._timing = np.array([1.0, 0.0, self._alpha, self.period])
        self._bound: tuple = (None, None)

    def _forget_views(self, context: Context) -> None:
        self._bound = (None, None)
        for view in self._input_views:
            view.forget()

    def _bind(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Keep views of this sample's update buffer: torque, [s, s'] and memory."""
        self._bound = (context, discrete_state)
        self._u_out = numpy_view(discrete_state.get_mutable_value(self._u_index))
        self._sv_out = numpy_view(discrete_state.get_mutable_value(self._s_index))
        self._mem_out = numpy_view(discrete_state.get_mutable_value(self._mem_index))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """One sample: a subclass runs its compiled kernel on the views `_bind` keeps."""
        raise NotImplementedError
