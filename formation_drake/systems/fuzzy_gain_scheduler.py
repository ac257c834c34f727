"""FuzzyGainScheduler: sliding variables -> switching gains q_v(t), q_w(t) (Eq. (16), Fig. 6)."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from formation_drake.kernels.fuzzy_rules import one_input_gains, two_input_gains
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig, FuzzyGainSchedule, build_gain_table
from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view, releases_views


class FuzzyGainScheduler(LeafSystem, KeptViews):
    """The fuzzy switching gain of both speed loops, sampled every `period` seconds.

    Implements q(t) of Eq. (16) and Fig. 6: Mamdani inference on |s| (and optionally
    s s') of each channel, evaluated through a precomputed lookup table
    (`formation_drake.laws.fuzzy_rules`), mapped to [q_min, q_max]. A sample is one call of
    the compiled `formation_drake.kernels.fuzzy_rules` read of the same table.

    Ports:
        linear_sliding_variable (input, 2N): [s_v (N), s_v' (N)] from the LinearSpeedLoop.
        angular_sliding_variable (input, 2N): [s_w (N), s_w' (N)] from the AngularSpeedLoop.
        linear_switching_gain (output, N): q_v [m/s^2].
        angular_switching_gain (output, N): q_w [rad/s^2].
    """

    def __init__(self, num_robots: int, period: float, config: FuzzyGainConfig) -> None:
        super().__init__()
        n = self.num_robots = num_robots
        self.config = config
        table = build_gain_table(config.rule_base)
        # The schedules return the normalised gain in [0, 1]; [q_min, q_max] of each
        # channel live in the context so that live tuning can change them between steps.
        unit = {"q_min": 0.0, "q_max": 1.0}
        self.linear_schedule = FuzzyGainSchedule(dataclasses.replace(config.linear, **unit), table)
        self.angular_schedule = FuzzyGainSchedule(
            dataclasses.replace(config.angular, **unit), table
        )
        self._two_inputs = self.linear_schedule.num_inputs == 2
        self._param = self.DeclareNumericParameter(
            BasicVector(
                [
                    config.linear.q_min,
                    config.linear.q_max,
                    config.angular.q_min,
                    config.angular.q_max,
                ]
            )
        )
        self._sv_port = self.DeclareVectorInputPort("linear_sliding_variable", 2 * n)
        self._sw_port = self.DeclareVectorInputPort("angular_sliding_variable", 2 * n)
        # Before the first sample the gains are those of s = 0.
        z = np.zeros(n)
        lo_v, hi_v = config.linear.q_min, config.linear.q_max
        lo_w, hi_w = config.angular.q_min, config.angular.q_max
        self._qv_index = self.DeclareDiscreteState(
            lo_v + (hi_v - lo_v) * self.linear_schedule(z, z)
        )
        self._qw_index = self.DeclareDiscreteState(
            lo_w + (hi_w - lo_w) * self.angular_schedule(z, z)
        )
        self.DeclareStateOutputPort("linear_switching_gain", self._qv_index)
        self.DeclareStateOutputPort("angular_switching_gain", self._qw_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationPublishEvent(self._forget_views)
        self._sv_in = InputView(self._sv_port)
        self._sw_in = InputView(self._sw_port)
        self._bound: tuple = (None, None)
        lin, ang = self.linear_schedule, self.angular_schedule
        if self._two_inputs:

            def consts(sc: FuzzyGainSchedule) -> np.ndarray:
                return np.array([sc._k1, sc._o1, sc._k2, sc._o2, *sc._shape], dtype=float)

            self._kernel = two_input_gains
            self._tables = (
                np.ascontiguousarray(lin._cells),
                consts(lin),
                np.ascontiguousarray(ang._cells),
                consts(ang),
            )
        else:
            self._kernel = one_input_gains
            self._tables = tuple(
                np.ascontiguousarray(a, dtype=float)
                for a in (lin._s_grid, lin._q, ang._s_grid, ang._q)
            )

    def _forget_views(self, context: Context) -> None:
        self._bound = (None, None)
        self._sv_in.forget()
        self._sw_in.forget()

    def _bind(self, context: Context, discrete_state: DiscreteValues) -> None:
        self._bound = (context, discrete_state)
        self._bounds_view = numpy_view(context.get_numeric_parameter(self._param).get_value())
        self._qv_out = numpy_view(discrete_state.get_mutable_value(self._qv_index))
        self._qw_out = numpy_view(discrete_state.get_mutable_value(self._qw_index))

    def set_gain_bounds(
        self, context: Context, linear: tuple[float, float], angular: tuple[float, float]
    ) -> None:
        """Set [q_min, q_max] of both channels in this system's `context` (live tuning)."""
        context.get_mutable_numeric_parameter(self._param).SetFromVector([*linear, *angular])

    @releases_views
    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        if self._stale(context, discrete_state):
            self._bind(context, discrete_state)
        self._kernel(
            self._sv_in.read(context),
            self._sw_in.read(context),
            *self._tables,
            self._bounds_view,
            self._qv_out,
            self._qw_out,
        )
