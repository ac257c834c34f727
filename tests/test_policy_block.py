"""The `policy` controller block: a Python policy at its rate, in run like fsmc.

docs/learning.md, "The policy block". None of these needs gymnasium.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation_drake.batch.run_spec import RunSpec, prepare_scenario
from formation_drake.blocks import BlockSpec
from formation_drake.builder import build_diagram
from formation_drake.controllers.policy import PositionLoopPolicy
from formation_drake.errors import UserError
from formation_drake.laws.observation import ObservationConfig, feature_names, observe
from formation_drake.simulate import simulate

EXPERT = "formation_drake.controllers.policy:paper_position_loop"


def _run(controller: object, seed: int | None = 3, duration: float = 2.0, **kw: object):
    spec = RunSpec("triangle_line", seed=seed, controller=controller, duration=duration, **kw)
    return simulate(build_diagram(prepare_scenario(spec)))


def test_the_paper_position_loop_as_a_policy_at_the_control_rate_is_fsmc() -> None:
    # The position loop samples its inputs on every control tick and the speed loops read
    # its command one tick later; the policy sampled on every tick (1 kHz) with the same
    # law is the same controller, so the trajectories agree to the last bit we ask for.
    fsmc = _run("fsmc")
    policy = _run(BlockSpec("policy", {"callable": EXPERT, "rate_hz": 1000.0}))
    assert fsmc.logs["state"].shape == policy.logs["state"].shape
    assert np.abs(fsmc.logs["state"][..., :2] - policy.logs["state"][..., :2]).max() <= 1e-9
    np.testing.assert_array_equal(fsmc.logs["v_c"], policy.logs["v_c"])
    # The logs carry the same keys (switching gains, sliding variables), so every
    # table and figure of fsmc exists for a policy.
    assert sorted(fsmc.logs) == sorted(policy.logs)
    assert policy.controller == "policy"


def test_a_slower_policy_is_sampled_on_every_kth_tick_and_held(tmp_path: Path) -> None:
    # 1 s at 50 Hz: samples at t = 0, 0.02, ..., 0.98 (the run stops before the events
    # of t = 1 s): 50 calls. Between samples the command is held.
    (tmp_path / "counting.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from formation_drake.controllers.policy import paper_position_loop
            calls = []
            def policy(observation):
                calls.append(observation.copy())
                return paper_position_loop(observation)
            """
        )
    )
    spec = BlockSpec("policy", {"callable": str(tmp_path / "counting.py"), "rate_hz": 50.0})
    result = _run(spec, duration=1.0)
    from formation_drake.controllers import policy as module

    (counting,) = [m for p, m in module._file_policies.items() if p.endswith("counting.py")]
    assert len(counting.calls) == 50
    v_c = result.logs["v_c"]  # logged every 10 ms: two log samples per held command
    changes = np.flatnonzero(np.any(np.diff(v_c, axis=0) != 0, axis=1))
    assert len(changes) <= 50 and np.all(np.diff(changes) >= 2)


def test_observation_features_by_hand() -> None:
    # Robot 0 at the origin heading +y, its reference 1 m ahead of it and 2 m to its
    # right; robot 1 at (3, 0); one obstacle at (0, 2) of radius 0.5.
    state = np.array([0.0, 0.0, np.pi / 2, 0.4, 0.1, 3.0, 0.0, 0.0, 0.0, 0.0])
    reference = np.array([2.0, 1.0, np.pi / 2, 1.0, 0.0, 3.0, 0.0, 0.0, 1.0, 0.0])
    config = ObservationConfig(neighbours=1, obstacles=1, sensing_range=5.0)
    o = observe(reference, state, config, 50.0, np.array([[0.0, 2.0, 0.5]]), 0.2)
    names = feature_names(config)
    row = dict(zip(names, o[0], strict=True))
    assert row["e_x"] == pytest.approx(1.0) and row["e_y"] == pytest.approx(-2.0)
    assert row["e_theta"] == pytest.approx(0.0)
    assert (row["v"], row["w"], row["v_d"], row["w_d"]) == (0.4, 0.1, 1.0, 0.0)
    # Robot 1 lies 3 m to robot 0's right (robot frame: dx ahead, dy left).
    assert row["neighbour0.dx"] == pytest.approx(0.0, abs=1e-12)
    assert row["neighbour0.dy"] == pytest.approx(-3.0) and row["neighbour0.present"] == 1.0
    # The obstacle is 2 m straight ahead: clearance 2 - 0.5 - 0.2.
    assert row["obstacle0.dx"] == pytest.approx(2.0) and row["obstacle0.dy"] == pytest.approx(0)
    assert row["obstacle0.clearance"] == pytest.approx(1.3)
    # Robot 1 (heading +x) sees robot 0 3 m behind it; the obstacle at clearance
    # sqrt(13) - 0.7 m.
    assert o[1, names.index("neighbour0.dx")] == pytest.approx(-3.0)
    assert o[1, names.index("obstacle0.clearance")] == pytest.approx(np.sqrt(13) - 0.7)
    # Out of range: with a 2 m range the neighbour is absent and reads zeros.
    near = observe(reference, state, ObservationConfig(neighbours=2, sensing_range=2.0), 50.0)
    assert near[0, 7:].tolist() == [0.0] * 6


def test_observation_is_clipped_into_its_bounds() -> None:
    state = np.array([0.0, 0.0, 0.0, 80.0, np.nan])
    reference = np.array([100.0, 0.0, 0.0, 1.0, 0.0])
    o = observe(reference, state, ObservationConfig(max_tracking_error=20.0), 50.0)
    assert o[0, 0] == 20.0 and o[0, 3] == 50.0 and o[0, 4] == 0.0


def test_the_expert_policy_is_the_position_loop_kernel() -> None:
    from formation_drake.laws.position_loop import PositionLoopConfig
    from formation_drake.systems.position_loop import PositionLoop

    rng = np.random.default_rng(0)
    state, reference = rng.normal(size=15), rng.normal(size=15)
    loop = PositionLoop(3, 1e-3, 10.0, PositionLoopConfig())
    v_c, w_c, *_ = loop.commands(reference, state)
    o = observe(reference, state, ObservationConfig(), 50.0)
    a = PositionLoopPolicy()(o.reshape(-1))
    np.testing.assert_array_equal(a[0::2], v_c)
    np.testing.assert_array_equal(a[1::2], w_c)


POLICIES = """
import numpy as np
def wrong_shape(observation):
    return np.zeros(3)
def not_finite(observation):
    return np.full(6, np.nan)
def too_fast(observation):
    return np.tile([9.0, 0.0], 3)
def raises(observation):
    raise RuntimeError("boom")
def policy(observation):
    return np.zeros(6)
"""


@pytest.mark.parametrize(
    ("attr", "params", "message"),
    [
        (
            "wrong_shape",
            {},
            "returned shape (3,) at t = 0.000 s, expected (6,) or (3, 2) (2 per robot)",
        ),
        ("not_finite", {}, "returned a non-finite action for robot f1 at t = 0.000 s"),
        (
            "too_fast",
            {},
            "action[0] = 9 of robot 0 at t = 0.000 s is outside the action space [-3, 3]",
        ),
        ("raises", {}, "raised RuntimeError: boom"),
        ("policy", {"rate_hz": 300.0}, "controller.params.rate_hz: 300 Hz does not divide"),
        ("policy", {"action": "force"}, "controller.params.action: unknown 'force'"),
        ("nowhere", {}, "has no callable 'nowhere'"),
    ],
)
def test_bad_policies_are_one_line_naming_the_field(tmp_path, attr, params, message) -> None:
    path = tmp_path / "policies.py"
    path.write_text(POLICIES)
    spec = BlockSpec("policy", {"callable": f"{path}:{attr}", **params})
    with pytest.raises(UserError) as err:
        _run(spec, duration=0.1)
    text = str(err.value)
    assert "\n" not in text and message in text
    assert text.startswith("controller.params.")


def test_clip_lets_an_action_outside_the_space_run_clipped(tmp_path: Path) -> None:
    path = tmp_path / "policies.py"
    path.write_text(POLICIES)
    spec = BlockSpec("policy", {"callable": f"{path}:too_fast", "clip": True, "rate_hz": 100})
    result = _run(spec, duration=0.1)
    assert np.all(result.logs["v_c"][1:] == 3.0)  # clipped to max_speed


@pytest.mark.slow
def test_the_run_verb_exits_2_with_one_line(run_verb, tmp_path: Path) -> None:
    path = tmp_path / "policies.py"
    path.write_text(POLICIES)
    proc = run_verb(
        "run", "triangle_line", "--no-meshcat", "--no-wait", "--duration", "0.1",
        "--out", str(tmp_path / "out"),
        "--controller", f"{{name: policy, params: {{callable: '{path}:wrong_shape'}}}}",
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: controller.params.callable: ")
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    proc = run_verb(
        "run", "triangle_line", "--no-meshcat", "--no-wait", "--duration", "0.1",
        "--out", str(tmp_path / "out2"),
        "--controller", "{name: policy, params: {callable: no_such_module:policy}}",
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: controller.params.callable: importing 'no_such_module'")


@pytest.mark.slow
def test_the_core_install_runs_without_gymnasium() -> None:
    # gymnasium and pettingzoo made unimportable: formation_drake imports and runs a
    # scenario (with the policy block too); formation_drake.envs says what to install.
    code = textwrap.dedent(
        f"""
        import sys
        sys.modules["gymnasium"] = None
        sys.modules["pettingzoo"] = None
        import formation_drake
        from formation_drake.blocks import BlockSpec
        from formation_drake.builder import build_diagram
        from formation_drake.batch.run_spec import RunSpec, prepare_scenario
        from formation_drake.simulate import simulate
        for c in ("fsmc", BlockSpec("policy", {{"callable": "{EXPERT}"}})):
            r = simulate(build_diagram(prepare_scenario(
                RunSpec("triangle_line", duration=0.2, controller=c))))
            assert r.logs["state"].shape == (21, 3, 5)
        try:
            import formation_drake.envs
        except ImportError as e:
            print(e)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    (line,) = out.stdout.splitlines()
    assert line.endswith('pip install -e ".[rl]"') and "gymnasium" in line
