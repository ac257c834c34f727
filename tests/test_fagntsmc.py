"""Tests of the FAGNTSMC comparison controller ("F algorithm", docs/controllers.md)."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import pytest
from pydrake.common import yaml

from formation_drake.errors import UserError
from formation_drake.kernels.speed_loops import FAGNTSMC_GAINS, fagntsmc_sample
from formation_drake.laws.fagntsmc import (
    PAPER_ANGULAR_DISTURBANCE_BOUND,
    PAPER_LINEAR_DISTURBANCE_BOUND,
    FagntsmcConfig,
    FagntsmcGains,
    angular_default_gains,
    linear_default_gains,
    matched_config,
    validate_config,
    validate_gains,
)
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig
from formation_drake.laws.speed_loops import channel_coefficients

A_V, F_V, A_W, F_W = channel_coefficients(20.0, 0.162, 0.1, 0.1, 0.135, 1.0, 0.01)

# k2 g2 = 0.06 * 5/3 = 0.1, so 1/(k2 g2) = 10; lam = 10 for round numbers.
HAND = FagntsmcGains(k1=1.0, g1=2.0, k2=0.06, p=5, q=3, lam=10.0)


class FagntsmcState(NamedTuple):
    E: np.ndarray  # integral of the speed error, per robot
    K_hat: np.ndarray  # adapted switching gain, per robot


def initial_state(n: int, gains: FagntsmcGains) -> FagntsmcState:
    return FagntsmcState(np.zeros(n), np.full(n, float(gains.K0)))


def fagntsmc_step(state, cmd, cmd_rate, x, a, f, gains, dt, u_max=math.inf):
    """One sample of the speed-loop kernel's plain-Python reference -> (u, new state, s).

    The command rate is given: with the filter coefficient 0 the kernel keeps the rate in
    its memory unchanged. The state is not modified in place.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    cmd = np.broadcast_to(np.asarray(cmd, dtype=float), (n,)).copy()
    rate = np.broadcast_to(np.asarray(cmd_rate, dtype=float), (n,))
    robots = np.zeros((n, 5))
    robots[:, 3] = x
    memory = np.concatenate([cmd, rate, np.zeros(n), state.E, [1.0]])
    values = {**vars(gains), "g2": gains.g2}
    k_hat = np.array(state.K_hat, dtype=float)
    u, sliding = np.empty(n), np.empty(2 * n)
    fagntsmc_sample(
        cmd, robots.reshape(-1), 3, np.array([float(values[k]) for k in FAGNTSMC_GAINS]),
        np.array([a, f, 0.0, dt]), np.array([u_max]), memory, k_hat, u, sliding,
        np.empty(3 * n), np.empty(4 * n), compiled=False,
    )  # fmt: skip
    return u, FagntsmcState(memory[3 * n : 4 * n].copy(), k_hat), sliding[:n]


def fagntsmc_control(cmd_rate, x, e, E, K_hat, a, f, gains):
    """(u, s) of the law for the speed error e = cmd - x."""
    x = np.broadcast_to(np.asarray(x, dtype=float), np.shape(e))
    n = len(x)
    state = FagntsmcState(np.asarray(E, dtype=float), np.broadcast_to(K_hat, (n,)))
    u, _, s = fagntsmc_step(state, x + e, cmd_rate, x, a, f, gains, 1e-3)
    return u, s


def fagntsmc_surface(E, e, gains):
    """s = E + k1 |E|^g1 sgn(E) + k2 |e|^g2 sgn(e), from the kernel."""
    return fagntsmc_control(0.0, np.zeros(len(e)), e, E, 1.0, 1.0, 0.0, gains)[1]


def adapt_gain(K_hat, s, gains, dt):
    """K after one sample with sliding variable s (k1 = 0, e = 0 and E = s give it)."""
    n = len(s)
    surface_is_E = dataclasses.replace(gains, k1=0.0)
    state = FagntsmcState(np.array(s, dtype=float), np.array(K_hat, dtype=float))
    return fagntsmc_step(state, np.zeros(n), 0.0, np.zeros(n), 1.0, 0.0, surface_is_E, dt)[1].K_hat


def test_surface_against_hand_values():
    # e = 0.125: |e|^(5/3) = 0.5^5 = 0.03125; E = 0.5: |E|^2 = 0.25.
    # s = 0.5 + 1*0.25 + 0.06*0.03125 = 0.751875 (and odd in (E, e)).
    s = fagntsmc_surface(np.array([0.5, -0.5, 0.0]), np.array([0.125, -0.125, 0.0]), HAND)
    np.testing.assert_allclose(s, [0.751875, -0.751875, 0.0], rtol=1e-14)


def test_control_against_hand_values():
    e = np.array([0.125, -0.125, 0.0])
    E = np.array([0.5, -0.5, 0.5])
    x = np.array([2.0, -1.0, 0.4])
    cmd_rate = np.array([0.2, 0.0, 0.3])
    K = np.array([1.0, 1.0, 2.0])
    u, s = fagntsmc_control(cmd_rate, x, e, E, K, a=0.25, f=0.05, gains=HAND)
    # |e|^(2-g2) = 0.125^(1/3) = 0.5; 1 + k1 g1 |E|^(g1-1) = 1 + 2*0.5 = 2.
    # robot 0: (0.2 + 0.05*2 + 10*0.5*2 + 1*1 + 10*0.751875)/0.25 = 18.81875/0.25 = 75.275
    # robot 1: (0 - 0.05 - 10 - 1 - 7.51875)/0.25 = -74.275
    # robot 2: e = 0, s = 0.5 + 0.25 = 0.75: (0.3 + 0.02 + 0 + 2 + 7.5)/0.25 = 39.28
    np.testing.assert_allclose(s, [0.751875, -0.751875, 0.75], rtol=1e-14)
    np.testing.assert_allclose(u, [75.275, -74.275, 39.28], rtol=1e-13)


def test_nonsingular_where_the_errors_vanish():
    tiny = 1e-300
    e = np.array([0.0, tiny, -tiny, 0.0, 0.0])
    E = np.array([0.0, 0.0, tiny, 0.3, -tiny])
    s = fagntsmc_surface(E, e, linear_default_gains())
    x = np.array([0.5, 0.0, 0.0, 0.5, 0.5])  # x + e = cmd keeps the tiny errors
    u, s2 = fagntsmc_control(0.0, x, e, E, 1.0, A_V, F_V, linear_default_gains())
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(u))
    np.testing.assert_array_equal(s, s2)
    # At e = E = 0 only the feedforward f x / a remains.
    assert u[0] == pytest.approx(F_V * 0.5 / A_V)


@pytest.mark.parametrize("d", [0.0, 0.3, -0.4])
def test_closed_loop_surface_dynamics_on_the_nominal_model(d):
    """s' = k2 g2 |e|^(g2-1) (-K sgn(s) - lam s - d) (derivation in docs/controllers.md)."""
    g = linear_default_gains()
    rng = np.random.default_rng(7)
    n, h = 8, 1e-7
    cmd, cmd_rate = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    x, E = rng.uniform(-1, 1, n), rng.uniform(-0.2, 0.2, n)
    K = rng.uniform(g.K_min, g.K_max, n)
    e = cmd - x
    u, s = fagntsmc_control(cmd_rate, x, e, E, K, A_V, F_V, g)
    x_next = x + h * (A_V * u - F_V * x + d)
    s_next = fagntsmc_surface(E + h * e, (cmd + h * cmd_rate) - x_next, g)
    expected = g.k2 * g.g2 * np.abs(e) ** (g.g2 - 1) * (-K * np.sign(s) - g.lam * s - d)
    np.testing.assert_allclose((s_next - s) / h, expected, rtol=2e-5, atol=1e-6)


def _simulate(gains, a, f, cmd_fn, dist_fn, x0, n=3, T=4.0, dt=1e-3, substeps=10):
    """Discrete controller at dt, plant x' = a u - f x + d by Euler substeps (u held)."""
    state = initial_state(n, gains)
    x = np.full(n, x0, dtype=float) + np.linspace(0.0, 0.2, n)
    log_t, log_e, log_s, log_K = [], [], [], []
    for k in range(int(round(T / dt))):
        t = k * dt
        cmd, rate = cmd_fn(t)
        e = cmd - x
        u, state, s = fagntsmc_step(state, np.full(n, cmd), np.full(n, rate), x, a, f, gains, dt)
        for j in range(substeps):
            x = x + (dt / substeps) * (a * u - f * x + dist_fn(t + j * dt / substeps))
        log_t.append(t)
        log_e.append(e)
        log_s.append(s)
        log_K.append(state.K_hat)
    return np.array(log_t), np.array(log_e), np.array(log_s), np.array(log_K)


CASES = {
    # channel, gains, a, f, command (value, rate), disturbance on the acceleration, x(0)
    "linear_step": (linear_default_gains(), A_V, F_V, lambda t: (1.0, 0.0), 0.0),
    "angular_step": (angular_default_gains(), A_W, F_W, lambda t: (0.6, 0.0), 0.0),
    "angular_sine": (
        angular_default_gains(),
        A_W,
        F_W,
        lambda t: (0.6 * math.sin(2 * t), 1.2 * math.cos(2 * t)),
        0.5,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("disturbed", [False, True])
@pytest.mark.slow
def test_simulated_channel_converges(case, disturbed):
    gains, a, f, cmd_fn, x0 = CASES[case]
    bound = PAPER_LINEAR_DISTURBANCE_BOUND if a == A_V else PAPER_ANGULAR_DISTURBANCE_BOUND
    # Within the gain band: the paper's disturbance reaches exactly its bound.
    dist = (lambda t: bound * math.cos(t)) if disturbed else (lambda t: 0.0)
    t, e, s, K = _simulate(gains, a, f, cmd_fn, dist, x0)
    assert abs(e[0]).max() > 0.3  # a real transient
    tail = t > 3.0
    # Discrete-time sliding at 1 kHz: e chatters at the scale K dt, s far below it.
    assert np.abs(e[tail]).max() < 2.0 * gains.K_max * 1e-3
    assert np.abs(s[tail]).max() < 1e-4
    assert np.all(K >= gains.K_min) and np.all(K <= gains.K_max)


def test_projection_keeps_gain_in_band():
    g = dataclasses.replace(linear_default_gains(), gamma=1e6, eps=0.01)
    K = np.array([g.K_min, 1.0, g.K_max, 1.0])
    s = np.array([-1e3, 1e3, 1e3, 0.005])  # 0.005 < eps: K decreases
    up = adapt_gain(K, s, g, dt=1.0)
    np.testing.assert_allclose(up, [g.K_max, g.K_max, g.K_max, g.K_min])
    # Leakage alone (s = 0) pulls K towards K_min and never below it.
    down = adapt_gain(np.array([g.K_max, g.K_min]), np.zeros(2), g, dt=1e3)
    np.testing.assert_allclose(down, [g.K_min, g.K_min])


def test_adaptive_law_small_steps():
    # K + dt (gamma |s| sgn(|s| - eps) - leak (K - K_min)), inside the band:
    g = dataclasses.replace(linear_default_gains(), gamma=2.0, eps=0.01, leak=0.5, K_min=0.6)
    K = np.array([1.0, 1.0, 1.0, 0.6])
    s = np.array([0.1, -0.1, 0.004, 0.0])
    # robot 0, 1: 1 + 0.5 (2*0.1 - 0.5*0.4) = 1.0; robot 2: 1 + 0.5 (-2*0.004 - 0.2) = 0.896;
    # robot 3: at K_min with s = 0: stays 0.6.
    np.testing.assert_allclose(adapt_gain(K, s, g, dt=0.5), [1.0, 1.0, 0.896, 0.6])
    no_leak = dataclasses.replace(g, leak=0.0)
    np.testing.assert_allclose(adapt_gain(K[:3], s[:3], no_leak, dt=0.5), [1.1, 1.1, 0.996])


def test_step_integrates_by_forward_euler_from_the_current_state():
    g = linear_default_gains()
    state = FagntsmcState(np.array([0.1, -0.2]), np.array([0.7, 1.2]))
    cmd, rate, x = np.array([1.0, 0.0]), np.array([0.0, 0.5]), np.array([0.5, 0.25])
    u, new, s = fagntsmc_step(state, cmd, rate, x, A_V, F_V, g, dt=0.01)
    u_ref, s_ref = fagntsmc_control(rate, x, cmd - x, state.E, state.K_hat, A_V, F_V, g)
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_array_equal(s, s_ref)
    np.testing.assert_allclose(new.E, [0.1 + 0.01 * 0.5, -0.2 - 0.01 * 0.25])
    np.testing.assert_allclose(new.K_hat, adapt_gain(state.K_hat, s, g, 0.01))
    # The input state is not modified in place.
    np.testing.assert_array_equal(state.E, [0.1, -0.2])


def test_default_gains_follow_the_single_tuning_rule():
    lin, ang = linear_default_gains(), angular_default_gains()
    assert PAPER_ANGULAR_DISTURBANCE_BOUND == pytest.approx(5.128205, rel=1e-6)
    for g, bound in ((lin, 0.5), (ang, PAPER_ANGULAR_DISTURBANCE_BOUND)):
        assert g.g2 == pytest.approx(5 / 3)
        assert 1.0 / (g.k2 * g.g2) == pytest.approx(10.0)  # equivalent-control slope C
        assert g.lam * g.k2 * g.g2 == pytest.approx(10.0)  # reaching pole C
        assert g.K_min > bound  # sliding is kept whatever the adaptation does
        assert g.K0 == g.K_min
        assert g.leak == pytest.approx(2.0)
        assert g.gamma == pytest.approx((g.K_max - g.K_min) / (0.5 * 0.01))
        validate_gains(g, "controller.fagntsmc.x")
    assert (lin.K_min, lin.K_max, ang.K_min, ang.K_max) == (0.6, 3.0, 6.0, 20.0)
    cfg = matched_config(10.0, (0.6, 3.0), (6.0, 20.0))
    default = FagntsmcConfig()
    for mine, ref in ((cfg.linear, default.linear), (cfg.angular, default.angular)):
        for fld in dataclasses.fields(FagntsmcGains):
            assert getattr(mine, fld.name) == pytest.approx(getattr(ref, fld.name))
    validate_config(default, "controller.fagntsmc")


P = "controller.fagntsmc"


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(p=4), f"{P}.p: p/q = 4/3 needs p and q odd positive integers; p = 4 is even"),
        (dict(q=2), f"{P}.q: p/q = 5/2 needs p and q odd positive integers; q = 2 is even"),
        (
            dict(p=-5, q=3),
            f"{P}.p: p/q = -5/3 needs p and q odd positive integers; p = -5 is not positive",
        ),
        (dict(p=7, q=3), f"{P}.p: p/q = 7/3 = 2.33333 must lie strictly in (1, 2)"),
        (dict(p=3, q=3), f"{P}.p: p/q = 3/3 = 1 must lie strictly in (1, 2)"),
        (dict(p=5.0), f"{P}.p: must be an integer, got 5.0"),
        (dict(k1=0.0), f"{P}.k1: must be positive, got 0.0"),
        (dict(k2=-0.1), f"{P}.k2: must be positive, got -0.1"),
        (
            dict(g1=1.0),
            f"{P}.g1: must be greater than 1 (|E|^(g1-1) must stay finite at E = 0), got 1.0",
        ),
        (dict(lam=float("nan")), f"{P}.lam: nan is not a finite number"),
        (dict(K_max=float("inf")), f"{P}.K_max: inf is not a finite number"),
        (dict(gamma=-1.0), f"{P}.gamma: must be non-negative, got -1.0"),
        (dict(K_min=4.0, K0=4.0), f"{P}.K_min: K_min = 4.0 exceeds K_max = 3.0"),
        (dict(K0=0.5), f"{P}.K0: K0 = 0.5 must lie in [K_min, K_max] = [0.6, 3.0]"),
        (dict(leak=-2.0), f"{P}.leak: must be non-negative, got -2.0"),
        (dict(eps="small"), f"{P}.eps: must be a number, got 'small'"),
    ],
)
def test_validation_messages(change, message):
    gains = dataclasses.replace(linear_default_gains(), **change)
    with pytest.raises(UserError) as info:
        validate_gains(gains, P)
    assert str(info.value) == message


def test_validate_config_names_the_channel():
    cfg = FagntsmcConfig(angular=dataclasses.replace(angular_default_gains(), q=9))
    with pytest.raises(UserError, match=r"^controller\.fagntsmc\.angular\.p: p/q = 5/9"):
        validate_config(cfg, "controller.fagntsmc")


def test_config_loads_from_yaml_with_field_names():
    cfg = yaml.yaml_load_typed(
        schema=FagntsmcConfig, data="linear: {p: 7, q: 5, K_max: 2.0}\nangular: {lam: 50.0}"
    )
    assert (cfg.linear.p, cfg.linear.q, cfg.linear.K_max) == (7, 5, 2.0)
    assert cfg.angular.lam == 50.0 and cfg.angular.K_min == angular_default_gains().K_min
    with pytest.raises(RuntimeError, match="kk"):
        yaml.yaml_load_typed(schema=FagntsmcConfig, data="linear: {kk: 1.0}")


def test_gain_band_is_the_fuzzy_schedulers():
    """The single tuning rule: FAGNTSMC's [K_min, K_max] is the fuzzy SMC's [q_min, q_max]."""
    f = FuzzyGainConfig()
    lin, ang = linear_default_gains(), angular_default_gains()
    assert (lin.K_min, lin.K_max) == (f.linear.q_min, f.linear.q_max)
    assert (ang.K_min, ang.K_max) == (f.angular.q_min, f.angular.q_max)


def test_integral_is_held_where_the_torque_cannot_be_delivered():
    # Conditional integration (anti-windup): robot 0 asks for far more than u_max, robot 1
    # for less; only robot 1's integral of the error moves.
    gains = linear_default_gains()
    state = FagntsmcState(np.array([0.01, 0.01]), np.array([gains.K0, gains.K0]))
    cmd, x = np.array([5.0, 0.001]), np.zeros(2)
    u, new, _ = fagntsmc_step(state, cmd, np.zeros(2), x, 0.25, 0.05, gains, 1e-3, u_max=50.0)
    assert abs(u[0]) > 50.0 and abs(u[1]) < 50.0
    assert new.E[0] == 0.01
    assert new.E[1] == pytest.approx(0.01 + 1e-3 * 0.001)
    _, free, _ = fagntsmc_step(state, cmd, np.zeros(2), x, 0.25, 0.05, gains, 1e-3)
    assert free.E[0] == pytest.approx(0.01 + 1e-3 * 5.0)
