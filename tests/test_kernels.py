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
from formation_drake.kernels import fuzzy as k_fuzzy
from formation_drake.kernels import plant as k_plant
from formation_drake.kernels import position_loop as k_pos
from formation_drake.kernels import speed_loops as k_speed
from formation_drake.kernels import virtual_leader as k_leader
from formation_drake.laws.fagntsmc import (
    FagntsmcState,
    angular_default_gains,
    fagntsmc_step,
    linear_default_gains,
)
from formation_drake.laws.formation import follower_errors, leader_pose, slot_reference
from formation_drake.laws.fuzzy import (
    FuzzyGainConfig,
    FuzzyGainSchedule,
    build_gain_table,
    default_rule_base,
    two_input_rule_base,
)
from formation_drake.laws.plant import RobotParams, plant_coefficients, plant_derivatives
from formation_drake.laws.position_loop import kanayama, kinematic_smc
from formation_drake.laws.speed_loops import smc_speed_law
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
def test_position_loop_kernel_equals_laws(rng, law) -> None:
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
    e_x, e_y, e_th = follower_errors(*state[:, :3].T, *ref[:, :3].T)
    if law == "smc":
        v, w = kinematic_smc(
            e_x, e_y, e_th, ref[:, 3], ref[:, 4], gain, cfg.lateral_gain, cfg.eps, cfg.phi,
            cfg.max_speed, cfg.max_yaw_rate, cfg.min_denominator,
        )  # fmt: skip
    else:
        v, w = kanayama(
            e_x, e_y, e_th, ref[:, 3], ref[:, 4], cfg.kanayama_gains, cfg.max_speed,
            cfg.max_yaw_rate,
        )  # fmt: skip
    # the edge cases do what they are there for
    if law == "smc":
        dalpha = cfg.lateral_gain * ref[1, 3] / (1 + (cfg.lateral_gain * ref[1, 3] * e_y[1]) ** 2)
        assert 1.0 + dalpha * e_x[1] < cfg.min_denominator
    assert abs(v[2]) == cfg.max_speed
    params = np.array(
        [cfg.lateral_gain, *cfg.eps, *cfg.phi, cfg.max_speed, cfg.max_yaw_rate,
         cfg.min_denominator, *cfg.kanayama_gains]
    )  # fmt: skip
    assert len(params) == len(k_pos.PARAMS)
    v_k, w_k, e_k = np.empty(N), np.empty(N), np.empty(3 * N)
    code = k_pos.LAW_KANAYAMA if law == "kanayama" else k_pos.LAW_SMC
    k_pos.position_loop_step(
        ref.reshape(-1), state.reshape(-1), np.array([gain]), params, code, v_k, w_k, e_k,
        np.empty(N), np.empty(N),
    )  # fmt: skip
    close(e_k, np.concatenate([e_x, e_y, e_th]))
    close(v_k, v)
    close(w_k, w)


@pytest.mark.parametrize("com_offset", [0.0, 0.07])
def test_plant_kernel_equals_law(rng, com_offset) -> None:
    coeffs = plant_coefficients(RobotParams(com_offset=com_offset))
    x = rng.normal(0.0, 3.0, 5 * N)
    x[3:10:5] = 0.0  # robots at rest
    u = rng.normal(0.0, 5.0, 2 * N)
    d = rng.normal(0.0, 1.0, 2 * N)
    ref = plant_derivatives(x, u, d, coeffs, com_offset)
    out = np.empty(5 * N)
    c = dataclasses.astuple(coeffs) + (com_offset,)
    assert len(c) == len(k_plant.COEFFS)
    k_plant.plant_derivatives_step(x, u, d, np.array(c), out)
    close(out, ref)


def _numpy_sampled_loop(memory, cmd, x, period, alpha, law):
    """SampledSpeedLoop._update in numpy: rate, law, sliding variable, memory."""
    n = len(cmd)
    started = memory[-1] > 0.5
    if started:
        rate = ((cmd - memory[:n]) * (1.0 / period) - memory[n : 2 * n]) * alpha
        rate += memory[n : 2 * n]
    else:
        rate = np.zeros(n)
    u, s = law(rate)
    sdot = (s - memory[2 * n : 3 * n]) * (1.0 / period) if started else np.zeros(n)
    return u, np.concatenate([s, sdot]), rate, s


@pytest.mark.parametrize("phi", [0.0, 0.02])
@pytest.mark.parametrize("started", [False, True])
def test_smc_speed_loop_kernel_equals_law(rng, phi, started) -> None:
    a, f, C, period, alpha = 0.25, 0.01, 10.0, 1e-3, 0.3
    channel = 3
    state = rng.normal(0.0, 1.0, (N, 5))
    cmd = _with_edges(rng.normal(0.0, 1.0, N), [0.0, 0.0])
    state[0, channel] = 0.0  # s = 0: sgn(0) = 0
    state[1, channel] = 5.0  # |s| >> phi: saturated boundary layer
    q = rng.uniform(0.5, 3.0, N)
    memory = np.concatenate([rng.normal(0, 1, 3 * N), [1.0 if started else 0.0]])

    def law(rate):
        return smc_speed_law(cmd, rate, state[:, channel], q, a, f, C, phi)

    u, sv, rate, s = _numpy_sampled_loop(memory, cmd, state[:, channel], period, alpha, law)
    mem_k = memory.copy()
    u_k, sv_k = np.empty(N), np.empty(2 * N)
    k_speed.smc_speed_loop_step(
        cmd, state.reshape(-1), channel, q, np.array([C, phi]),
        np.array([a, f, alpha, period]), mem_k, u_k, sv_k,
    )  # fmt: skip
    close(u_k, u)
    close(sv_k, sv)
    close(mem_k, np.concatenate([cmd, rate, s, [1.0]]))


@pytest.mark.parametrize("channel", [3, 4])
@pytest.mark.parametrize("u_max", [math.inf, 1.0])
def test_fagntsmc_speed_loop_kernel_equals_law(rng, channel, u_max) -> None:
    gains = linear_default_gains() if channel == 3 else angular_default_gains()
    a, f, period, alpha = 0.25, 0.01, 1e-3, 1.0
    state = rng.normal(0.0, 1.0, (N, 5))
    cmd = rng.normal(0.0, 1.0, N)
    cmd[0] = state[0, channel]  # e = 0
    E = _with_edges(rng.normal(0.0, 0.05, N), [0.0, 0.0])  # E = 0 (and e = 0 at robot 0)
    K = _with_edges(rng.uniform(gains.K_min, gains.K_max, N), [gains.K_min, gains.K_max])
    memory = np.concatenate([rng.normal(0, 1, 3 * N), E, [1.0]])
    out = {}

    def law(rate):
        u, new, s = fagntsmc_step(
            FagntsmcState(E.copy(), K.copy()), cmd, rate, state[:, channel], a, f, gains,
            period, u_max,
        )  # fmt: skip
        out["new"] = new
        return u, s

    u, sv, rate, s = _numpy_sampled_loop(memory, cmd, state[:, channel], period, alpha, law)
    if u_max < math.inf:
        assert np.any(np.abs(u) > u_max)  # the anti-windup holds some integrals
    new = out["new"]
    assert np.any(new.K_hat == gains.K_max) and np.any(new.K_hat == gains.K_min)  # projection
    g = np.array(
        [gains.k1, gains.g1, gains.k2, gains.g2, gains.lam, gains.gamma, gains.eps,
         gains.leak, gains.K_min, gains.K_max]
    )  # fmt: skip
    mem_k, k_k = memory.copy(), K.copy()
    u_k, sv_k = np.empty(N), np.empty(2 * N)
    k_speed.fagntsmc_sample(
        cmd, state.reshape(-1), channel, g, np.array([a, f, alpha, period]),
        np.array([u_max]), mem_k, k_k, u_k, sv_k, np.empty(3 * N), np.empty(4 * N),
    )  # fmt: skip
    close(u_k, u)
    close(sv_k, sv)
    close(k_k, new.K_hat)
    close(mem_k, np.concatenate([cmd, rate, s, new.E, [1.0]]))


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
    x_L, y_L, th_L = leader_pose(max(t - init_time, 0.0), *start, v_L, w_L)
    x_d, y_d, th_d, v_d, w_d = slot_reference(x_L, y_L, th_L, v_L, w_L, p, q)
    _, _, dth, _, _ = slot_reference(0.0, 0.0, 0.0, v_L, w_L, p, q)
    out = np.empty(5 * N)
    leader = np.array([*start, v_L, w_L, init_time])
    assert len(leader) == len(k_leader.LEADER)
    k_leader.tracking_reference(t, leader, p, q, dth, np.concatenate([v_d, w_d]), out)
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
