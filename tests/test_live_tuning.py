"""Live tuning: Meshcat sliders change the gains the controllers use; Stop ends a run."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
from pydrake.systems.analysis import InitializeParams, Simulator

from formation_drake.builder import build_diagram
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig
from formation_drake.laws.plant import plant_coefficients
from formation_drake.pipeline.gain_sliders import STOP_BUTTON, LiveTuner, interrupt_flag
from formation_drake.scenario import load_scenario
from formation_drake.simulate import simulate
from formation_drake.systems.formation_visualizer import start_meshcat


def _msgpack_str(text: str) -> bytes:
    data = text.encode()
    assert len(data) < 32
    return bytes([0xA0 | len(data)]) + data


def press(meshcat, button: str = STOP_BUTTON) -> None:
    """What the browser sends when a button is clicked: msgpack {type: button, name}."""
    message = (
        b"\x82"
        + _msgpack_str("type")
        + _msgpack_str("button")
        + _msgpack_str("name")
        + _msgpack_str(button)
    )
    meshcat._InjectWebsocketMessage(message=message)


@pytest.fixture(scope="module")
def meshcat():
    # Localhost only, first free port from 7000 (docs/equations.md, "Failure behaviour").
    return start_meshcat()


@pytest.fixture
def fsmc(meshcat):
    s = load_scenario("triangle_line")
    built = build_diagram(s, meshcat=meshcat)
    tuner = LiveTuner(meshcat, built)
    yield s, built, tuner
    tuner.close()


def _simulator(built) -> Simulator:
    sim = Simulator(built.diagram)
    ctx = sim.get_mutable_context()
    built.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(built.initial_state)
    sim.Initialize()
    return sim


def test_sliders_start_at_the_scenario_gains(fsmc, meshcat) -> None:
    s, _, tuner = fsmc
    names = tuner.slider_names
    assert set(names) == {"C1", "C2", "C3", "q_min_v", "q_max_v", "q_min_w", "q_max_w"}
    fz = FuzzyGainConfig()
    expected = {
        "C1": 10.0,
        "C2": 10.0,
        "C3": 10.0,
        "q_min_v": fz.linear.q_min,
        "q_max_v": fz.linear.q_max,
        "q_min_w": fz.angular.q_min,
        "q_max_w": fz.angular.q_max,
    }
    for key, value in expected.items():
        assert meshcat.GetSliderValue(names[key]) == pytest.approx(value)
    assert tuner.values() == pytest.approx(expected)
    assert set(meshcat.GetSliderNames()) >= set(names.values())
    assert STOP_BUTTON in meshcat.GetButtonNames()


def test_q_min_slider_changes_the_fuzzy_gain_at_the_next_step(fsmc, meshcat) -> None:
    s, built, tuner = fsmc
    n, period = built.num_robots, 1.0 / s.controller.rate_hz
    sim = _simulator(built)
    ctx = sim.get_mutable_context()
    sim.AdvanceTo(10 * period)
    fuzzy = built.systems["fuzzy_gain_scheduler"]
    fctx = fuzzy.GetMyContextFromRoot(ctx)
    s_v = fuzzy.GetInputPort("linear_sliding_variable").Eval(fctx)[:n].copy()
    assert np.all(np.abs(s_v) < 0.01)  # at rest on the surface: the ZE rule, y = 1/12
    q_min, q_max = FuzzyGainConfig().linear.q_min, FuzzyGainConfig().linear.q_max
    q_before = fuzzy.GetOutputPort("linear_switching_gain").Eval(fctx).copy()
    np.testing.assert_allclose(q_before, q_min + (q_max - q_min) / 12, rtol=1e-6)

    meshcat.SetSliderValue(tuner.slider_names["q_min_v"], 1.2)
    assert tuner.apply(ctx)
    assert not tuner.apply(ctx)  # nothing moved since
    sim.AdvanceTo(11 * period)
    q_after = fuzzy.GetOutputPort("linear_switching_gain").Eval(fctx)
    # q = q_min + (q_max - q_min) y(|s|), y(0) = 1/12: 1.2 + 1.8 / 12 = 1.35.
    np.testing.assert_allclose(q_after, 1.2 + (q_max - 1.2) / 12, rtol=1e-6)
    np.testing.assert_allclose(q_after, 1.2 + (q_max - 1.2) * fuzzy.linear_schedule(s_v))
    # Only q_min of the linear channel moved.
    params = fuzzy.GetMyContextFromRoot(ctx).get_numeric_parameter(0).get_value()
    ang = FuzzyGainConfig().angular
    np.testing.assert_allclose(params, [1.2, q_max, ang.q_min, ang.q_max])


def test_q_max_below_q_min_is_clipped(fsmc, meshcat) -> None:
    s, built, tuner = fsmc
    sim = _simulator(built)
    ctx = sim.get_mutable_context()
    meshcat.SetSliderValue(tuner.slider_names["q_min_w"], 12.0)
    meshcat.SetSliderValue(tuner.slider_names["q_max_w"], 8.0)
    tuner.apply(ctx)
    fuzzy = built.systems["fuzzy_gain_scheduler"]
    params = fuzzy.GetMyContextFromRoot(ctx).get_numeric_parameter(0).get_value()
    np.testing.assert_allclose(params, [0.6, 3.0, 12.0, 12.0])


def test_c2_slider_changes_the_torque_by_the_predicted_amount(fsmc, meshcat) -> None:
    """u_S = (1/a_v)[v_c' + f_v v + C2 s_v + q_v sgn s_v]: C2 -> C2' adds (C2' - C2) s_v / a_v."""
    s, built, tuner = fsmc
    n, period = built.num_robots, 1.0 / s.controller.rate_hz
    sim = _simulator(built)
    ctx = sim.get_mutable_context()
    sim.AdvanceTo(20 * period)
    # A twin of the run, left at C2 = 10; same state, same inputs, same next step.
    twin_ctx = ctx.Clone()
    twin = Simulator(built.diagram, twin_ctx)
    twin.Initialize(InitializeParams(suppress_initialization_events=True))

    meshcat.SetSliderValue(tuner.slider_names["C2"], 25.0)
    tuner.apply(ctx)
    sim.AdvanceTo(21 * period)
    twin.AdvanceTo(21 * period)
    linear = built.systems["linear_speed_loop"]
    u = linear.GetOutputPort("torque_sum").Eval(linear.GetMyContextFromRoot(ctx))
    u_twin = linear.GetOutputPort("torque_sum").Eval(linear.GetMyContextFromRoot(twin_ctx))
    s_v = linear.GetOutputPort("sliding_variable").Eval(linear.GetMyContextFromRoot(ctx))[:n]
    s_twin = linear.GetOutputPort("sliding_variable").Eval(linear.GetMyContextFromRoot(twin_ctx))[
        :n
    ]
    np.testing.assert_array_equal(s_v, s_twin)
    assert np.all(np.abs(s_v) > 1e-6)  # the change is visible
    a_v = plant_coefficients(s.robot).a_v
    np.testing.assert_allclose(u - u_twin, (25.0 - 10.0) * s_v / a_v, rtol=1e-9, atol=1e-12)
    # The angular loop's C3 did not move: its torque is the twin's.
    angular = built.systems["angular_speed_loop"]
    np.testing.assert_array_equal(
        angular.GetOutputPort("torque_difference").Eval(angular.GetMyContextFromRoot(ctx)),
        angular.GetOutputPort("torque_difference").Eval(angular.GetMyContextFromRoot(twin_ctx)),
    )


def test_c1_slider_changes_the_position_commands(fsmc, meshcat) -> None:
    s, built, tuner = fsmc
    period = 1.0 / s.controller.rate_hz
    sim = _simulator(built)
    ctx = sim.get_mutable_context()
    sim.AdvanceTo(10 * period)
    pos = built.systems["position_loop"]
    pctx = pos.GetMyContextFromRoot(ctx)
    ref = pos.GetInputPort("reference").Eval(pctx).copy()
    state = pos.GetInputPort("robot_state").Eval(pctx).copy()
    meshcat.SetSliderValue(tuner.slider_names["C1"], 3.0)
    tuner.apply(ctx)
    sim.AdvanceTo(11 * period)
    v_c = pos.GetOutputPort("linear_velocity_command").Eval(pctx)
    w_c = pos.GetOutputPort("angular_velocity_command").Eval(pctx)
    v_new, w_new, *_ = pos.commands(ref, state, gain=3.0)
    v_old, w_old, *_ = pos.commands(ref, state, gain=10.0)
    np.testing.assert_allclose(v_c, v_new)
    np.testing.assert_allclose(w_c, w_new)
    assert not np.allclose(np.concatenate([v_new, w_new]), np.concatenate([v_old, w_old]))


def test_constant_gain_sliders_for_smc(meshcat) -> None:
    s = load_scenario("triangle_line")
    s.controller.name = "smc"
    built = build_diagram(s, meshcat=meshcat)
    tuner = LiveTuner(meshcat, built)
    try:
        assert {"q_v", "q_w", "C1", "C2", "C3"} == set(tuner.slider_names)
        ctx = built.diagram.CreateDefaultContext()
        meshcat.SetSliderValue(tuner.slider_names["q_v"], 1.5)
        tuner.apply(ctx)
        src = built.diagram.GetSubsystemByName("constant_linear_switching_gain")
        np.testing.assert_allclose(
            src.get_output_port().Eval(src.GetMyContextFromRoot(ctx)), [1.5] * 3
        )
    finally:
        tuner.close()


def test_stop_button_ends_the_run_early(fsmc, meshcat) -> None:
    _, built, tuner = fsmc

    def on_chunk(root_context) -> None:
        tuner.apply(root_context)
        if root_context.get_time() >= 0.2 - 1e-9:
            press(meshcat)

    result = simulate(
        built, duration=5.0, chunk=0.05, on_chunk=on_chunk, stop_requested=tuner.stop_requested
    )
    assert result.duration == pytest.approx(0.2)
    assert result.logs["t"][-1] == pytest.approx(0.2, abs=0.011)


@pytest.mark.slow
def test_interactive_run_writes_everything_when_stopped(tmp_path, capsys) -> None:
    from formation_drake.cli.run import execute_run

    s = load_scenario("triangle_line")
    moved = {}

    def hook(tuner: LiveTuner) -> None:
        # Move a slider and press Stop before the first chunk: the run stops after it.
        mc = tuner._meshcat
        mc.SetSliderValue(tuner.slider_names["C2"], 12.0)
        press(mc)
        moved["names"] = tuner.slider_names

    result = execute_run(
        s, tmp_path, meshcat=True, interactive=True, browser_wait=0.0, tuner_hook=hook
    )
    out = capsys.readouterr().out
    assert "Live tuning" in out and "http://localhost:" in out
    assert "Stop" in out and moved["names"]["q_min_v"] in out
    assert result.duration == pytest.approx(0.05)
    assert result.wall_time >= 0.04  # paced at real time
    for name in (
        "metrics.json",
        "log.npz",
        "trajectory.png",
        "velocity_errors.png",
        "fuzzy_gain.png",
        "diagram.dot",
        "replay.html",
        "index.html",
    ):
        assert (tmp_path / name).is_file(), name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["duration"] == pytest.approx(0.05)
    assert metrics["live_tuning"]["stopped_early"] is True
    assert metrics["live_tuning"]["final_gains"]["C2"] == pytest.approx(12.0)


def test_interactive_needs_meshcat(tmp_path) -> None:
    from formation_drake.cli.run import execute_run
    from formation_drake.errors import UserError

    with pytest.raises(UserError, match="--interactive"):
        execute_run(load_scenario("triangle_line"), tmp_path, meshcat=False, interactive=True)


def _earlier_handler(signum, frame) -> None:  # pragma: no cover - must never run
    raise AssertionError("the earlier SIGINT handler ran while interrupt_flag was active")


@pytest.mark.parametrize("earlier", [_earlier_handler, signal.SIG_IGN])
def test_ctrl_c_sets_the_stop_flag_instead_of_raising(capsys, earlier) -> None:
    # Whatever handler was installed before (a caller's own, or SIG_IGN under nohup and
    # some CI runners) is the one in force again afterwards.
    outer = signal.signal(signal.SIGINT, earlier)
    try:
        with interrupt_flag() as interrupted:
            assert signal.getsignal(signal.SIGINT) is not earlier
            assert not interrupted()
            os.kill(os.getpid(), signal.SIGINT)
            assert interrupted()
        assert signal.getsignal(signal.SIGINT) is earlier
    finally:
        signal.signal(signal.SIGINT, outer)
    assert "Ctrl-C" in capsys.readouterr().out
