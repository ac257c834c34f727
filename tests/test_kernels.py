"""The compiled kernels (formation_drake.kernels) equal their numpy laws to 1e-12.

Random inputs plus the edge cases each law has: zero speed and zero errors (sgn(0) = 0),
the w_c denominator guard, command and boundary-layer saturation, the FAGNTSMC
anti-windup and gain projection, table edges of the fuzzy schedules, arcs, lines and
arrival on the allocation paths.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

from formation_drake import kernels
from formation_drake.allocation import allocate, path_point
from formation_drake.kernels import allocation as k_alloc
from formation_drake.kernels import fuzzy_rules as k_fuzzy
from formation_drake.kernels import plant as k_plant
from formation_drake.kernels import position_loop as k_pos
from formation_drake.kernels import speed_loops as k_speed
from formation_drake.kernels import virtual_leader as k_leader
from formation_drake.laws.fagntsmc import angular_default_gains, linear_default_gains
from formation_drake.laws.formation import follower_errors, slot_reference
from formation_drake.laws.fuzzy_rules import (
    FuzzyGainConfig,
    FuzzyGainSchedule,
    build_gain_table,
    default_rule_base,
    two_input_rule_base,
)
from formation_drake.laws.plant import RobotParams, plant_coefficients
from formation_drake.scenario import PositionLoopConfig

TOL = 1e-12
N = 64


def close(a, b, tol=TOL) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    scale = np.maximum(1.0, np.abs(b))
    assert np.all(np.abs(a - b) <= tol * scale), np.max(np.abs(a - b) / scale)


def _with_edges(x: np.ndarray, edges: list[float]) -> np.ndarray:
    x = x.copy()
    x[: len(edges)] = edges
    return x


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12)


def test_cache_folder_is_writable_and_exported() -> None:
    import os

    assert os.environ["NUMBA_CACHE_DIR"] == str(kernels.CACHE_DIR)
    assert kernels.CACHE_DIR.is_dir()


def test_cache_folder_choice(tmp_path, monkeypatch) -> None:
    import tempfile

    import numba.core.config

    # restored after the test (configure_cache tells an imported numba the folder)
    monkeypatch.setattr(numba.core.config, "CACHE_DIR", numba.core.config.CACHE_DIR)
    # $NUMBA_CACHE_DIR wins; else the user cache folder; else (not writable, e.g. a
    # read-only home) a folder in the temporary directory.
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert kernels.configure_cache() == tmp_path / "mine"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernels.configure_cache() == tmp_path / "xdg" / "formation_drake" / "numba"
    assert (tmp_path / "xdg" / "formation_drake" / "numba").is_dir()
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "below_a_file"))
    path = kernels.configure_cache()
    assert path.parent == Path(tempfile.gettempdir())
    assert path.name.startswith("formation_drake-numba-")
    assert numba.core.config.CACHE_DIR == str(path)  # numba already imported: told too


def test_an_unwritable_numba_cache_dir_is_replaced_and_named(tmp_path, monkeypatch, capsys):
    import numba.core.config

    monkeypatch.setattr(numba.core.config, "CACHE_DIR", numba.core.config.CACHE_DIR)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    path = kernels.configure_cache()
    assert path == tmp_path / "xdg" / "formation_drake" / "numba"
    assert capsys.readouterr().err == (
        f"warning: formation_drake: $NUMBA_CACHE_DIR ({blocker / 'cache'}) cannot be written; "
        f"the numba kernels are cached in {path} instead\n"
    )
    assert os.environ["NUMBA_CACHE_DIR"] == str(path) == numba.core.config.CACHE_DIR


@pytest.mark.parametrize("law", ["smc", "kanayama"])
def test_position_loop_kernel_equals_its_reference(rng, law) -> None:
    cfg = PositionLoopConfig(law=law)
    state = rng.normal(0.0, 2.0, (N, 5))
    ref = state + rng.normal(0.0, 0.5, (N, 5))
    # zero error; errors driving the denominator below its guard; large errors that
    # saturate both commands; heading errors across the wrap; zero slot speed.
    ref[0] = state[0]
    th1 = state[1, 2]
    ref[1, :3] = state[1, :3] + [-3.0 * math.cos(th1), -3.0 * math.sin(th1), 0.0]
    ref[1, 3] = 2.0
    ref[2, :2] = state[2, :2] + 40.0
    ref[3, 2] = state[3, 2] + 3.1
    ref[4, 2] = state[4, 2] - 3.2
    ref[5, 3] = 0.0
    gain = 10.0
    params = np.array(
        [cfg.lateral_gain, *cfg.eps, *cfg.phi, cfg.max_speed, cfg.max_yaw_rate,
         cfg.min_denominator, *cfg.kanayama_gains]
    )  # fmt: skip
    assert len(params) == len(k_pos.PARAMS)
    code = k_pos.LAW_KANAYAMA if law == "kanayama" else k_pos.LAW_SMC
    out = {}
    for compiled in (True, False):
        v, w, e = np.empty(N), np.empty(N), np.empty(3 * N)
        k_pos.position_loop_step(
            ref.reshape(-1), state.reshape(-1), np.array([gain]), params, code, v, w, e,
            np.empty(N), np.empty(N), compiled=compiled,
        )  # fmt: skip
        out[compiled] = v, w, e
    v, w, e = out[False]
    for a, b in zip(out[True], out[False], strict=True):
        close(a, b)
    # the errors are those of Eq. (10) (the whole-log form that the metrics use) ...
    e_x, e_y, e_th = follower_errors(*state[:, :3].T, *ref[:, :3].T)
    close(e, np.concatenate([e_x, e_y, e_th]))
    # ... and the edge cases do what they are there for
    if law == "smc":
        dalpha = cfg.lateral_gain * ref[1, 3] / (1 + (cfg.lateral_gain * ref[1, 3] * e_y[1]) ** 2)
        assert 1.0 + dalpha * e_x[1] < cfg.min_denominator
    assert abs(v[2]) == cfg.max_speed
    # no error: both laws command the slot's speeds
    assert v[0] == pytest.approx(np.clip(ref[0, 3], -cfg.max_speed, cfg.max_speed), abs=1e-15)
    assert np.all(np.abs(w) <= cfg.max_yaw_rate)


@pytest.mark.parametrize("com_offset", [0.0, 0.07])
def test_plant_kernel_equals_its_reference(rng, com_offset) -> None:
    coeffs = plant_coefficients(RobotParams(com_offset=com_offset))
    x = rng.normal(0.0, 3.0, 5 * N)
    x[3:10:5] = 0.0  # robots at rest
    x[2] = 1e6  # a heading far from zero
    u = rng.normal(0.0, 5.0, 2 * N)
    d = rng.normal(0.0, 1.0, 2 * N)
    c = np.array(dataclasses.astuple(coeffs) + (com_offset,))
    assert len(c) == len(k_plant.COEFFS)
    out, ref = np.empty(5 * N), np.empty(5 * N)
    k_plant.plant_derivatives_step(x, u, d, c, out)
    k_plant.plant_derivatives_step.py_func(x, u, d, c, ref)
    close(out, ref)


def _speed_inputs(rng, channel, started):
    state = rng.normal(0.0, 1.0, (N, 5))
    cmd = _with_edges(rng.normal(0.0, 1.0, N), [0.0, 0.0])
    state[0, channel] = 0.0  # s = 0: sgn(0) = 0
    state[1, channel] = 5.0  # |s| >> phi: saturated boundary layer
    return state.reshape(-1), cmd, 1.0 if started else 0.0


@pytest.mark.parametrize("phi", [0.0, 0.02])
@pytest.mark.parametrize("started", [False, True])
def test_smc_speed_loop_kernel_equals_its_reference(rng, phi, started) -> None:
    a, f, C, period, alpha = 0.25, 0.01, 10.0, 1e-3, 0.3
    channel = 3
    state, cmd, flag = _speed_inputs(rng, channel, started)
    q = rng.uniform(0.5, 3.0, N)
    memory = np.concatenate([rng.normal(0, 1, 3 * N), [flag]])
    out = {}
    for kernel in (k_speed.smc_speed_loop_step, k_speed.smc_speed_loop_step.py_func):
        mem, u, sv = memory.copy(), np.empty(N), np.empty(2 * N)
        kernel(cmd, state, channel, q, np.array([C, phi]), np.array([a, f, alpha, period]),
               mem, u, sv)  # fmt: skip
        out[kernel] = u, sv, mem
    compiled, reference = out.values()
    for a_, b_ in zip(compiled, reference, strict=True):
        close(a_, b_)
    u, sv, mem = reference
    # the memory is [cmd, rate, s, started]; s = cmd - x; s' = 0 at the first sample
    np.testing.assert_array_equal(mem[:N], cmd)
    np.testing.assert_array_equal(sv[:N], cmd - state[channel::5])
    assert mem[-1] == 1.0
    if not started:
        np.testing.assert_array_equal(sv[N:], 0.0)
        np.testing.assert_array_equal(mem[N : 2 * N], 0.0)
    # u = (C s + rate + f x + q switch(s)) / a, switch(0) = 0
    x0 = state[channel]
    assert u[0] == pytest.approx((mem[N] + f * x0) / a, abs=1e-15)


@pytest.mark.parametrize("channel", [3, 4])
@pytest.mark.parametrize("u_max", [math.inf, 1.0])
def test_fagntsmc_speed_loop_kernel_equals_its_reference(rng, channel, u_max) -> None:
    gains = linear_default_gains() if channel == 3 else angular_default_gains()
    a, f, period, alpha = 0.25, 0.01, 1e-3, 1.0
    state = rng.normal(0.0, 1.0, (N, 5))
    cmd = rng.normal(0.0, 1.0, N)
    cmd[0] = state[0, channel]  # e = 0
    E = _with_edges(rng.normal(0.0, 0.05, N), [0.0, 0.0])  # E = 0 (and e = 0 at robot 0)
    K = _with_edges(rng.uniform(gains.K_min, gains.K_max, N), [gains.K_min, gains.K_max])
    memory = np.concatenate([rng.normal(0, 1, 3 * N), E, [1.0]])
    g = np.array(
        [gains.k1, gains.g1, gains.k2, gains.g2, gains.lam, gains.gamma, gains.eps,
         gains.leak, gains.K_min, gains.K_max]
    )  # fmt: skip
    out = {}
    for compiled in (True, False):
        mem, k, u, sv = memory.copy(), K.copy(), np.empty(N), np.empty(2 * N)
        k_speed.fagntsmc_sample(
            cmd, state.reshape(-1), channel, g, np.array([a, f, alpha, period]),
            np.array([u_max]), mem, k, u, sv, np.empty(3 * N), np.empty(4 * N),
            compiled=compiled,
        )  # fmt: skip
        out[compiled] = u, sv, k, mem
    for a_, b_ in zip(out[True], out[False], strict=True):
        close(a_, b_)
    u, _, k, mem = out[False]
    if u_max < math.inf:
        held = np.abs(u) > u_max
        assert np.any(held)  # the anti-windup holds some integrals
        np.testing.assert_array_equal(mem[3 * N : 4 * N][held], E[held])
    assert np.any(k == gains.K_max) and np.any(k == gains.K_min)  # projection


def test_wheel_mix_kernel_equals_its_reference(rng) -> None:
    u_S, u_D = rng.normal(0, 3, N), rng.normal(0, 3, N)
    out, ref = np.empty(2 * N), np.empty(2 * N)
    k_speed.mix_wheel_torques(u_S, u_D, out)
    k_speed.mix_wheel_torques.py_func(u_S, u_D, ref)
    close(out, ref)
    close(out[0::2] + out[1::2], u_S)  # u_R + u_L = u_S
    close(out[0::2] - out[1::2], u_D)  # u_R - u_L = u_D


@pytest.mark.parametrize("two_inputs", [False, True])
def test_fuzzy_kernels_equal_schedules(rng, two_inputs) -> None:
    cfg = FuzzyGainConfig()
    rb = two_input_rule_base() if two_inputs else default_rule_base()
    table = build_gain_table(rb)
    unit = {"q_min": 0.0, "q_max": 1.0}
    sched_v = FuzzyGainSchedule(dataclasses.replace(cfg.linear, **unit), table)
    sched_w = FuzzyGainSchedule(dataclasses.replace(cfg.angular, **unit), table)
    s_v = rng.normal(0.0, 0.5, 2 * N)
    s_w = rng.normal(0.0, 2.0, 2 * N)
    # s = 0, grid points, beyond the grid, far beyond, negative sdot
    grid = sched_v._s_grid
    s_v[:6] = [0.0, grid[1], grid[-1], 10 * grid[-1], -grid[3], 0.5 * (grid[2] + grid[3])]
    s_v[N : N + 6] = [0.0, 1.0, -1e3, 1e3, 0.0, -5.0]
    bounds = np.array([0.6, 3.0, 6.0, 20.0])
    n = N
    if two_inputs:
        yv, yw = sched_v(s_v[:n], s_v[n:]), sched_w(s_w[:n], s_w[n:])
    else:
        yv, yw = sched_v(s_v[:n]), sched_w(s_w[:n])
    qv_k, qw_k = np.empty(n), np.empty(n)
    if two_inputs:

        def consts(sc):
            return np.array([sc._k1, sc._o1, sc._k2, sc._o2, *sc._shape], dtype=float)

        k_fuzzy.two_input_gains(
            s_v, s_w, sched_v._cells, consts(sched_v), sched_w._cells, consts(sched_w),
            bounds, qv_k, qw_k,
        )  # fmt: skip
    else:
        k_fuzzy.one_input_gains(
            s_v, s_w, sched_v._s_grid, sched_v._q, sched_w._s_grid, sched_w._q, bounds,
            qv_k, qw_k,
        )  # fmt: skip
    close(qv_k, 0.6 + (3.0 - 0.6) * yv)
    close(qw_k, 6.0 + (20.0 - 6.0) * yw)


@pytest.mark.parametrize("w_L", [0.6, 0.0])
@pytest.mark.parametrize("t", [1.0, 12.5, 40.0])
def test_leader_kernel_equals_slot_reference(rng, w_L, t) -> None:
    p, q = rng.normal(0, 5, N), rng.normal(0, 5, N)
    v_L, init_time = 1.0, 5.3
    start = (3.0, -2.0, 7.5)
    x_L, y_L, th_L = k_leader.leader_pose(t, np.array([*start, v_L, w_L, init_time]))
    x_d, y_d, th_d, v_d, w_d = slot_reference(x_L, y_L, th_L, v_L, w_L, p, q)
    _, _, dth, _, _ = slot_reference(0.0, 0.0, 0.0, v_L, w_L, p, q)
    out = np.empty(5 * N)
    leader = np.array([*start, v_L, w_L, init_time])
    assert len(leader) == len(k_leader.LEADER)
    speed = np.concatenate([v_d, w_d])
    k_leader.tracking_reference(t, leader, p, q, dth, speed, out)
    ref = np.empty(5 * N)
    k_leader.tracking_reference.py_func(t, leader, p, q, dth, speed, ref)
    close(out, ref)
    # and the slots' closed-form reference of Eq. (5)-(6)
    close(out.reshape(-1, 5), np.stack([x_d, y_d, th_d, v_d, w_d], axis=1))


def test_path_point_kernel_equals_numpy() -> None:
    starts = np.array([[-9.0, 4.0], [-8.5, -3.5], [-7.0, -8.0], [-6.0, 0.0]])
    targets = np.array([[0.0, 0.0], [-0.5, 1.0], [-0.5, -1.0], [-6.0, 0.0]])  # robot 3: 0 m
    alloc = allocate(
        starts, targets, speed=2.0, safety_distance=0.3,
        obstacles=[(-4.6, 2.2, 0.4), (-3.6, -4.3, 0.4)],
    )  # fmt: skip
    g = alloc.geometry
    assert (g.kind == 1).any()  # detours around the obstacles: arcs and lines are exercised
    for t in [-1.0, 0.0, *np.linspace(0.01, alloc.init_time + 1.0, 400), alloc.init_time]:
        ref = path_point(alloc, t)
        got = k_alloc.path_point(alloc, t)
        for a, b in zip(got, ref, strict=True):
            close(a, b)


@pytest.mark.parametrize("grid", ["uniform", "uneven"])
def test_interp_equals_numpy_interp(rng, grid) -> None:
    xp = np.linspace(0.0, 2.0, 51) if grid == "uniform" else np.cumsum(rng.uniform(0.01, 1, 51))
    fp = rng.normal(0.0, 1.0, 51)
    x = np.concatenate([rng.uniform(xp[0] - 1, xp[-1] + 1, 2000), xp, [xp[0], xp[-1]]])
    got = np.array([k_fuzzy._interp(v, xp, fp) for v in x])
    np.testing.assert_array_equal(got, np.interp(x, xp, fp))


def test_elemental_laws_on_robot_vectors_equal_the_compiled_loops(rng) -> None:
    """The elemental laws that the kernels loop over, run by numpy on whole robot vectors
    (as analysis.numpy_floor runs them), give the compiled kernels' numbers."""
    x = rng.normal(0.0, 2.0, 5 * N)
    ref = x + rng.normal(0.0, 0.5, 5 * N)
    u = rng.normal(0.0, 5.0, 2 * N)
    d0, d1 = rng.normal(0.0, 1.0, 2 * N), rng.normal(0.0, 1.0, 2 * N)
    coeffs = np.array(dataclasses.astuple(plant_coefficients(RobotParams())) + (0.0,))
    h = 1e-3
    memory = np.concatenate([x, [0.0], d0])
    out = np.empty(5 * N)
    k_plant.fused_rk2_state(h, memory, u, d1, coeffs, out)
    step = k_plant.robot_rk2_step(
        x[0::5], x[1::5], x[2::5], x[3::5], x[4::5], u[0::2], u[1::2], d0[0::2], d0[1::2],
        d1[0::2], d1[1::2], coeffs, h,
    )  # fmt: skip
    close(out.reshape(-1, 5), np.stack(step, axis=1))
    # no time since the last sample: the held state
    k_plant.fused_rk2_state(0.0, memory, u, d1, coeffs, out)
    np.testing.assert_array_equal(out, x)

    cfg = PositionLoopConfig()
    params = np.array(
        [cfg.lateral_gain, *cfg.eps, *cfg.phi, cfg.max_speed, cfg.max_yaw_rate,
         cfg.min_denominator, *cfg.kanayama_gains]
    )  # fmt: skip
    v, w, e = np.empty(N), np.empty(N), np.empty(3 * N)
    k_pos.position_loop_step(
        ref, x, np.array([10.0]), params, k_pos.LAW_SMC, v, w, e, np.empty(N), np.empty(N)
    )
    e_x, e_y, e_th, kve = k_pos.follower_errors(
        x[0::5], x[1::5], x[2::5], ref[0::5], ref[1::5], ref[2::5], ref[3::5], params[0]
    )
    close(e, np.concatenate([e_x, e_y, e_th]))
    consts = k_pos.command_constants(10.0, params)
    v_e, w_e = k_pos.position_commands(
        e_x, e_y, e_th, ref[3::5], ref[4::5], kve, np.arctan(kve), consts, k_pos.LAW_SMC
    )
    close(v, v_e)
    close(w, w_e)

    q = rng.uniform(0.5, 3.0, N)
    memory = np.concatenate([rng.normal(0, 1, 3 * N), [1.0]])
    mem, u_k, sv = memory.copy(), np.empty(N), np.empty(2 * N)
    timing = np.array([0.25, 0.05, 0.3, h])
    k_speed.smc_speed_loop_step(v, x, 3, q, np.array([10.0, 0.0]), timing, mem, u_k, sv)
    rate = k_speed.command_rate(v, memory[:N], memory[N : 2 * N], 1.0 / h, 0.3)
    s = v - x[3::5]
    close(u_k, k_speed.smc_speed_law(s, x[3::5], rate, q, 10.0, 0.0, 0.25, 0.05))
    close(sv, np.concatenate([s, (s - memory[2 * N : 3 * N]) / h]))

    mix = np.empty(2 * N)
    k_speed.mix_wheel_torques(u_k, v, mix)
    u_R, u_L = k_speed.wheel_torques(u_k, v)
    close(mix, np.stack([u_R, u_L], axis=1).reshape(-1))
