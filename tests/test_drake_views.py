"""The lean wrappers keep views of Drake's vectors: they must never read stale memory.

A view is bound per context and update buffer and forgotten at initialization, so the
same diagram simulated twice (a second Simulator, whose buffers may reuse the freed
memory of the first) gives the same numbers, and a block in a small diagram of its own
gives what its numpy law gives (`commands`), with live-tuned gain.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from formation_drake.builder import build_diagram
from formation_drake.scenario import PositionLoopConfig, load_scenario
from formation_drake.simulate import simulate
from formation_drake.systems.drake_views import InputView, KeptViews, numpy_view
from formation_drake.systems.position_loop import PositionLoop


def test_numpy_view_refuses_a_copy() -> None:
    a = np.arange(4.0)
    assert numpy_view(a[1:]) is not None
    with pytest.raises(AssertionError, match="not a view"):
        numpy_view(a.copy())


@pytest.mark.parametrize("controller", ["fsmc", "fagntsmc"])
@pytest.mark.slow
def test_same_diagram_simulated_twice_gives_the_same_numbers(controller) -> None:
    s = load_scenario("triangle_curve")
    built = build_diagram(s, controller)
    a = simulate(built, duration=0.3)
    b = simulate(built, duration=0.3)
    fresh = simulate(build_diagram(s, controller), duration=0.3)
    for key in ("state", "torque", "v_c", "s_v"):
        np.testing.assert_array_equal(a.logs[key], b.logs[key])
        np.testing.assert_array_equal(a.logs[key], fresh.logs[key])


@pytest.mark.parametrize("law", ["smc", "kanayama"])
def test_position_loop_in_fresh_simulators_equals_its_reference(law) -> None:
    rng = np.random.default_rng(3)
    n = 4
    ref, state = rng.normal(0, 1, 5 * n), rng.normal(0, 1, 5 * n)
    b = DiagramBuilder()
    loop = b.AddSystem(PositionLoop(n, 1e-3, 10.0, PositionLoopConfig(law=law)))
    b.Connect(b.AddSystem(ConstantVectorSource(ref)).get_output_port(), loop.get_input_port(0))
    b.Connect(b.AddSystem(ConstantVectorSource(state)).get_output_port(), loop.get_input_port(1))
    diagram = b.Build()
    v_c, w_c, e_x, e_y, e_th = loop.commands(ref, state, 7.0)
    for _ in range(2):  # two Simulators and contexts, one after the other
        root = diagram.CreateDefaultContext()
        loop.set_gain(loop.GetMyMutableContextFromRoot(root), 7.0)
        sim = Simulator(diagram, root)
        sim.AdvanceTo(1e-4)  # the sample at t = 0 only
        x = loop.GetMyContextFromRoot(root).get_discrete_state()
        e = np.concatenate([e_x, e_y, e_th])
        for i, expected in enumerate([v_c, w_c, e]):
            np.testing.assert_allclose(x.get_vector(i).value(), expected, rtol=0, atol=1e-12)


def test_views_are_kept_only_inside_simulate() -> None:
    """Outside `simulate` every callback fetches fresh views: a context that a caller
    makes and drops must never leave a view behind that a later context's call reuses."""
    from formation_drake.kernels.plant import plant_derivatives_step

    s = load_scenario("triangle_line")
    s.allocation.enabled = False
    built = build_diagram(s, with_loggers=True)
    seen = []
    simulate(built, duration=0.2, chunk=0.1, on_chunk=lambda c: seen.append(_trusted(built)))
    assert seen == [True, True]  # kept while simulate's Simulator owns the contexts
    assert not _trusted(built)  # and let go once it returns
    plant, rng = built.plant, np.random.default_rng(5)
    derivatives = built.diagram.AllocateTimeDerivatives()  # one buffer, many contexts
    for _ in range(20):
        root = built.diagram.CreateDefaultContext()
        context = plant.GetMyMutableContextFromRoot(root)
        x = rng.normal(0.0, 1.0, 15)
        context.SetContinuousState(x)
        built.diagram.CalcTimeDerivatives(root, derivatives)
        u = plant.GetInputPort("wheel_torque").Eval(context)
        d = plant.GetInputPort("disturbance").Eval(context)
        expected = np.empty(15)
        plant_derivatives_step.py_func(x, u, d, plant._kernel_coeffs, expected)
        np.testing.assert_allclose(derivatives.CopyToVector(), expected, rtol=1e-12)


def _trusted(built) -> bool:
    return bool(built.plant._views_trusted and built.systems["position_loop"]._views_trusted)


@pytest.mark.parametrize("controller", ["fsmc", "fagntsmc"])
def test_no_view_outlives_simulate(controller) -> None:
    """After `simulate`, and after a direct call outside it, no system keeps a view of
    Drake's memory: a kept view keeps the wrapper of a context that its Simulator freed,
    and pybind11 would hand that wrapper back for a new context at the same address (the
    segfault this guards against came from exactly that)."""
    s = load_scenario("triangle_line")
    s.allocation.enabled = False
    built = build_diagram(s, controller)
    simulate(built, duration=0.05)
    root = built.diagram.CreateDefaultContext()
    built.plant.GetMyMutableContextFromRoot(root).SetContinuousState(built.initial_state)
    built.diagram.CalcTimeDerivatives(root, built.diagram.AllocateTimeDerivatives())
    kept = [sys for sys in built.diagram.GetSystems() if isinstance(sys, KeptViews)]
    assert len(kept) >= 5
    for system in kept:
        assert system._bound == (None, None), system.get_name()
        for name, value in vars(system).items():
            if isinstance(value, InputView):
                assert value._value is None, (system.get_name(), name)
            if isinstance(value, np.ndarray):
                drake_view = not value.flags.owndata and not isinstance(value.base, np.ndarray)
                assert not drake_view, (system.get_name(), name)
