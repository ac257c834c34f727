"""formation_drake.envs: the Gymnasium and PettingZoo environments (docs/learning.md)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip(
    "gymnasium", reason='the learning environments need gymnasium: pip install -e ".[rl]"'
)
pytest.importorskip("pettingzoo", reason='needs pettingzoo: pip install -e ".[rl]"')

from formation_drake import envs  # noqa: E402
from formation_drake.batch.run_spec import RunSpec, prepare_scenario  # noqa: E402
from formation_drake.blocks import BlockSpec  # noqa: E402
from formation_drake.builder import build_diagram  # noqa: E402
from formation_drake.controllers.policy import paper_position_loop  # noqa: E402
from formation_drake.envs import FormationEnv, FormationEnvError, FormationParallelEnv  # noqa: E402
from formation_drake.simulate import simulate  # noqa: E402

EXPERT = "formation_drake.controllers.policy:paper_position_loop"
# The action space is in physical units (m/s, rad/s, N m) on purpose; check_env's advice
# to normalise it is a recommendation (gymnasium.wrappers.RescaleAction does it).
NORMALISE_ADVICE = ".*we recommend using a symmetric and normalized space"


def _rollout(env, seed: int, policy=paper_position_loop) -> tuple[float, int]:
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            return total, steps


def _run_states(controller: object, seed: int, duration: float) -> np.ndarray:
    spec = RunSpec("triangle_line", seed=seed, controller=controller, duration=duration)
    return simulate(build_diagram(prepare_scenario(spec))).logs["state"]


def test_ids_are_registered_on_import() -> None:
    assert "formation_drake/Formation-v0" in envs.ENV_IDS
    assert envs.env_id("triangle_curve") == "formation_drake/TriangleCurve-v0"
    for name in ("triangle_line", "triangle_curve", "wedge_30"):
        assert envs.env_id(name) in gymnasium.registry
    env = gymnasium.make("formation_drake/TriangleCurve-v0", duration=0.1)
    assert env.unwrapped.scenario.name == "triangle_curve"
    env = gymnasium.make("formation_drake/Formation-v0", scenario="wedge_30", duration=0.1)
    assert env.unwrapped.num_robots == 30 and env.observation_space.shape == (30 * 7,)


@pytest.mark.slow
def test_the_module_prefix_registers_without_an_import() -> None:
    code = (
        "import gymnasium\n"
        "env = gymnasium.make('formation_drake.envs:formation_drake/Formation-v0', "
        "scenario='triangle_curve', duration=0.1)\n"
        "print(env.unwrapped.scenario.name)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    assert out.stdout.split() == ["triangle_curve"]


def test_check_env_passes() -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=NORMALISE_ADVICE)
        check_env(gymnasium.make("formation_drake/TriangleLine-v0", duration=1.0).unwrapped)
        env = gymnasium.make(
            "formation_drake/Formation-v0",
            scenario="triangle_line",
            duration=1.0,
            action="torque",
            neighbours=2,
            obstacles=2,
            render_mode="ansi",
        )
        check_env(env.unwrapped)
    assert env.observation_space.shape == (3 * (7 + 2 * 3 + 2 * 4),)
    assert env.action_space.high.tolist() == [100.0] * 6


def test_parallel_api_test_passes() -> None:
    from pettingzoo.test import parallel_api_test

    env = FormationParallelEnv("triangle_line", duration=1.0, neighbours=2)
    parallel_api_test(env, num_cycles=60)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    assert env.observation_space("robot_1").shape == (7 + 2 * 3,)
    assert env.action_space("robot_1").high.tolist() == [3.0, 6.0]


def test_a_rollout_with_the_position_loop_is_the_run_of_the_policy_block() -> None:
    # 50 Hz: the env's step and the block's sampler hold the same action over the same
    # ticks, so env.reset(seed=3) + the expert is `run --seed 3` of the policy block.
    env = FormationEnv("triangle_line", duration=2.0)
    _, steps = _rollout(env, seed=3)
    assert steps == 100
    ran = _run_states(BlockSpec("policy", {"callable": EXPERT}), seed=3, duration=2.0)
    stepped = env.episode_logs()["state"]
    assert stepped.shape == ran.shape
    assert np.abs(stepped[..., :2] - ran[..., :2]).max() <= 1e-9


@pytest.mark.slow
def test_a_1khz_rollout_with_the_position_loop_is_the_fsmc_run() -> None:
    env = FormationEnv("triangle_line", duration=1.5, rate_hz=1000.0)
    _, steps = _rollout(env, seed=4)
    assert steps == 1500
    stepped = env.episode_logs()["state"]
    assert np.abs(stepped[..., :2] - _run_states("fsmc", 4, 1.5)[..., :2]).max() <= 1e-9


def test_reset_seed_k_is_run_seed_k() -> None:
    env = FormationEnv("triangle_line", duration=0.1)
    a, info = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert info["seed"] == 3 and not np.array_equal(a, c)  # the start jitter differs
    start = build_diagram(prepare_scenario(RunSpec("triangle_line", seed=4))).initial_state
    x = env._state_port.Eval(env._state_port.get_system().GetMyContextFromRoot(
        env.simulator.get_context()))  # fmt: skip
    np.testing.assert_array_equal(x, start)
    # reset() draws the next seed from the generator reset(seed=k) seeded.
    env.reset(seed=5)
    _, info = env.reset()
    assert info["seed"] == int(np.random.default_rng(5).integers(2**31 - 1))
    _, info = env.reset(options={"nominal": True})
    assert info["seed"] is None
    nominal = build_diagram(prepare_scenario(RunSpec("triangle_line", seed=None)))
    x = env._state_port.Eval(env._state_port.get_system().GetMyContextFromRoot(
        env.simulator.get_context()))  # fmt: skip
    np.testing.assert_array_equal(x, nominal.initial_state)


def test_truncation_at_the_duration_and_the_step_count() -> None:
    env = FormationEnv("triangle_line", duration=0.1, rate_hz=50.0)
    _, steps = _rollout(env, seed=0)
    assert steps == 5  # 0.1 s at 50 Hz
    assert env.simulator.get_context().get_time() == pytest.approx(0.1)
    with pytest.raises(gymnasium.error.ResetNeeded, match="the episode has ended"):
        env.step(np.zeros(6))


def test_torque_variation_terms_sum_to_the_episode_total_variation() -> None:
    # The per-step terms join without a gap or a double count: their sum over the
    # episode is the total variation of the whole logged torque.
    env = FormationEnv(
        "triangle_line",
        duration=0.5,
        reward_weights={"tracking": 0, "torque_variation": 1, "collision": 0, "termination": 0},
    )
    obs, _ = env.reset(seed=1)
    total, terms = 0.0, np.zeros(3)
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(paper_position_loop(obs))
        total += reward
        terms += info["torque_variation"]
        done = terminated or truncated
    torque = env.episode_logs()["torque"]
    tv = np.abs(np.diff(torque, axis=0)).sum(axis=0).reshape(3, 2).mean(axis=1)
    np.testing.assert_allclose(terms, tv, rtol=1e-12)
    assert total == pytest.approx(-tv.mean(), rel=1e-12)


def test_tracking_reward_is_the_paper_cost_of_the_observation() -> None:
    env = FormationEnv(
        "triangle_line",
        duration=0.2,
        reward_weights={"tracking": 2.0, "torque_variation": 0.0, "collision": 0.0},
    )
    env.reset(seed=2)
    obs, reward, *_ = env.step(np.tile([0.5, 0.0], 3))
    o = obs.reshape(3, 7)
    cost = (np.abs(o[:, :3]).sum(axis=1) + np.abs(o[:, 5:7] - o[:, 3:5]).sum(axis=1)) / 5
    assert reward == pytest.approx(-2.0 * 0.02 * cost.mean())


def test_collision_terminates_with_its_penalty() -> None:
    # Robots 0 and 1 start 0.3 m apart: closer than two footprint radii (0.45 m).
    env = FormationEnv(
        "triangle_line",
        duration=1.0,
        overrides=[("initial.poses", "[[-9, 4, 0], [-9, 3.7, 0], [-7, -8, 0]]")],
        reward_weights={"tracking": 0, "torque_variation": 0, "collision": 5, "termination": 2},
    )
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated and info["collision"]
    # The collision penalty of robots 0 and 1, and every robot charged the 0.98 s left.
    assert info["termination_penalty"] == pytest.approx(2 * 0.98)
    np.testing.assert_allclose(info["robot_rewards"], [-6.96, -6.96, -1.96])
    assert reward == pytest.approx(-(6.96 * 2 + 1.96) / 3)
    keep_going = FormationEnv(
        "triangle_line",
        duration=1.0,
        overrides=[("initial.poses", "[[-9, 4, 0], [-9, 3.7, 0], [-7, -8, 0]]")],
        terminate_on_collision=False,
    )
    keep_going.reset(seed=0)
    assert keep_going.step(np.zeros(6))[2] is False


def test_divergence_terminates() -> None:
    # Standing still while the reference leaves: |e| passes 5 cm within the first second.
    env = FormationEnv("triangle_line", duration=5.0, max_tracking_error=0.05)
    env.reset(seed=0)
    for _ in range(250):
        obs, _, terminated, truncated, info = env.step(np.zeros(6))
        if terminated or truncated:
            break
    assert terminated and info["diverged"] and info["time"] < 1.0
    assert np.abs(obs.reshape(3, 7)[:, :2]).max() == 0.05  # clipped to its bound


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(5), r"action: shape \(5,\), expected \(6,\)"),
        (np.array([0, np.nan, 0, 0, 0, 0.0]), r"action\[1\] \(robot f1\): not finite"),
        (np.array([0, 0, 0, 0, 3.5, 0.0]), r"action\[4\] \(robot f3\) = 3.5 is outside"),
        ("fast", "action: str is not an array of numbers"),
    ],
)
def test_bad_actions_raise_invalid_action(action, message) -> None:
    env = FormationEnv("triangle_line", duration=0.1)
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match=message):
        env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scenario": "triangle_lne"}, "scenario: unknown scenario 'triangle_lne'"),
        ({"rate_hz": 300.0}, "rate_hz: 300 Hz does not divide the control rate"),
        ({"action": "force"}, "action: unknown 'force' (known: velocity, torque)"),
        ({"reward_weights": {"trackng": 1.0}}, "reward_weights: unknown term 'trackng'"),
        ({"neighbours": -1}, "neighbours: must be >= 0"),
        ({"overrides": [("simulation.durration", "3")]}, "simulation.durration"),
    ],
)
def test_bad_arguments_raise_one_line(kwargs, message) -> None:
    with pytest.raises(FormationEnvError) as err:
        FormationEnv(**kwargs)
    assert isinstance(err.value, gymnasium.error.Error)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_an_unknown_id_is_gymnasiums_error() -> None:
    with pytest.raises(gymnasium.error.NameNotFound):
        gymnasium.make("formation_drake/TriangleLne-v0")


def test_parallel_rewards_individual_and_shared() -> None:
    poses = [("initial.poses", "[[-9, 4, 0], [-9, 3.7, 0], [-7, -8, 0]]")]
    weights = {"tracking": 0.0, "torque_variation": 0.0, "collision": 1.0, "termination": 0}
    for mode, expected in (("individual", [-1.0, -1.0, 0.0]), ("shared", [-2 / 3] * 3)):
        env = FormationParallelEnv(
            "triangle_line", reward=mode, duration=1.0, overrides=poses, reward_weights=weights
        )
        env.reset(seed=0)
        _, rewards, terminations, *_ = env.step({a: np.zeros(2) for a in env.agents})
        assert list(rewards.values()) == pytest.approx(expected)
        assert all(terminations.values()) and env.agents == []
    env = FormationParallelEnv("triangle_line", duration=1.0)
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match="no action for 'robot_2'"):
        env.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})
    with pytest.raises(FormationEnvError, match="reward: unknown 'team'"):
        FormationParallelEnv("triangle_line", reward="team")


@pytest.mark.slow
def test_make_vec_async_rolls_out_two_envs() -> None:
    vec = gymnasium.make_vec(
        "formation_drake/TriangleLine-v0",
        num_envs=2,
        vectorization_mode="async",
        duration=0.2,
    )
    try:
        obs, infos = vec.reset(seed=7)  # env i gets seed 7 + i
        assert obs.shape == (2, 21) and list(infos["seed"]) == [7, 8]
        single = FormationEnv("triangle_line", duration=0.2)
        np.testing.assert_array_equal(obs[1], single.reset(seed=8)[0])
        for _ in range(10):
            obs, rewards, terminated, truncated, _ = vec.step(
                np.stack([paper_position_loop(o) for o in obs])
            )
        assert truncated.all() and rewards.shape == (2,)
    finally:
        vec.close()
