"""Tests of the middle and inner sliding-mode speed loops (Eq. (13)-(16), docs/equations.md)."""

from __future__ import annotations

import numpy as np
import pytest

from formation_drake.kernels.speed_loops import mix_wheel_torques, smc_speed_loop_step
from formation_drake.laws.speed_loops import channel_coefficients


def smc_speed_law(cmd, cmd_rate, x, q, a, f, C, phi=0.0):
    """(u, s) of one sample of the SMC kernel's plain-Python reference.

    The command rate is given: with the filter coefficient 0 the kernel keeps the rate in
    its memory unchanged.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    cmd = np.broadcast_to(np.asarray(cmd, dtype=float), (n,)).copy()
    robots = np.zeros((n, 5))
    robots[:, 3] = x
    rate = np.broadcast_to(np.asarray(cmd_rate, dtype=float), (n,))
    memory = np.concatenate([cmd, rate, np.zeros(n), [1.0]])
    u, sliding = np.empty(n), np.empty(2 * n)
    smc_speed_loop_step.py_func(
        cmd, robots.reshape(-1), 3, np.broadcast_to(np.asarray(q, dtype=float), (n,)),
        np.array([C, phi]), np.array([a, f, 0.0, 1e-3]), memory, u, sliding,
    )  # fmt: skip
    return u, sliding[:n]


def switching(s, phi=0.0):
    """The law's switching term: u with C = 0, no feedforward, a = q = 1 and x = 0."""
    s = np.asarray(s, dtype=float)
    return smc_speed_law(s, 0.0, np.zeros(len(s)), 1.0, 1.0, 0.0, 0.0, phi)[0]


# The paper's robot (Sec. 4): M=20, I=0.162, J=0.1, r=0.1, b=0.135, k=1, c=0.01.
PAPER = dict(
    mass=20.0,
    inertia=0.162,
    wheel_inertia=0.1,
    wheel_radius=0.1,
    half_wheelbase=0.135,
    motor_gain=1.0,
    damping=0.01,
)


def test_channel_coefficients_of_the_paper_robot():
    a_v, f_v, a_w, f_w = channel_coefficients(**PAPER)
    # m_e = 20 + 2*0.1/0.01 = 40; a_v = 1/(0.1*40) = 0.25; f_v = 2*0.01/(0.01*40) = 0.05.
    assert a_v == pytest.approx(0.25, rel=1e-14)
    assert f_v == pytest.approx(0.05, rel=1e-14)
    # I_e = 0.162 + 2*0.1*0.135^2/0.01 = 0.162 + 0.3645 = 0.5265.
    # a_w = 1*0.135/(0.1*0.5265) = 1.35/0.5265 = 1/0.39 (since 0.5265 = 0.39*1.35).
    assert a_w == pytest.approx(1.0 / 0.39, rel=1e-13)
    # f_w = 2*0.01*0.018225/(0.01*0.5265) = 0.03645/0.5265 = 0.027/0.39 = 9/130.
    assert f_w == pytest.approx(9.0 / 130.0, rel=1e-13)
    assert all(isinstance(c, float) for c in (a_v, f_v, a_w, f_w))


def test_disturbance_bounds_quoted_in_the_docs():
    # d_R + d_L = 2 sin t enters v' as (d_R + d_L)/(r m_e): bound 2/(0.1*40) = 0.5 m/s^2.
    # d_R - d_L = 2 cos t enters w' as b (d_R - d_L)/(r I_e): bound 2*a_w (k = 1) = 5.128.
    a_v, _, a_w, _ = channel_coefficients(**PAPER)
    assert 2.0 * a_v == pytest.approx(0.5)
    assert 2.0 * a_w == pytest.approx(5.128205, rel=1e-6)


@pytest.mark.parametrize(
    "field, value",
    [("wheel_radius", 0.0), ("half_wheelbase", -0.1), ("mass", -50.0), ("motor_gain", 0.0)],
)
def test_channel_coefficients_rejects_degenerate_robots(field, value):
    with pytest.raises(ValueError):
        channel_coefficients(**{**PAPER, field: value})


def test_smc_law_against_hand_values():
    cmd = np.array([1.0, 0.5])
    cmd_rate = np.array([0.2, 0.0])
    x = np.array([0.8, 0.7])
    # s = [0.2, -0.2]
    # u0 = (0.2 + 0.05*0.8 + 10*0.2 + 0.6*1) / 0.25 = 4*2.84 = 11.36
    # u1 = (0.0 + 0.05*0.7 - 10*0.2 - 0.6) / 0.25 = 4*(-2.565) = -10.26
    u, s = smc_speed_law(cmd, cmd_rate, x, q=0.6, a=0.25, f=0.05, C=10.0)
    np.testing.assert_allclose(s, [0.2, -0.2], rtol=1e-14)
    np.testing.assert_allclose(u, [11.36, -10.26], rtol=1e-13)
    # With phi = 0.4 the switch is sat(s/phi) = [0.5, -0.5]:
    # u0 = 4*(0.2 + 0.04 + 2 + 0.3) = 10.16, u1 = 4*(0.035 - 2 - 0.3) = -9.06
    u_sat, _ = smc_speed_law(cmd, cmd_rate, x, q=0.6, a=0.25, f=0.05, C=10.0, phi=0.4)
    np.testing.assert_allclose(u_sat, [10.16, -9.06], rtol=1e-13)


def test_smc_law_per_robot_gain_and_zero_error():
    # sgn(0) = 0: with s = 0 only the feedforward remains, u = (cmd_rate + f x)/a.
    u, s = smc_speed_law(
        np.array([0.3, 0.3]),
        0.1,
        np.array([0.3, 0.1]),
        q=np.array([5.0, 2.0]),
        a=2.0,
        f=0.5,
        C=3.0,
    )
    np.testing.assert_allclose(s, [0.0, 0.2])
    np.testing.assert_allclose(u, [(0.1 + 0.15) / 2.0, (0.1 + 0.05 + 0.6 + 2.0) / 2.0])


@pytest.mark.parametrize("phi", [0.0, 0.05])
def test_closed_loop_reaching_law_on_the_nominal_model(phi):
    """On x' = a u - f x the law gives s' = -C s - q switch(s) (Eq. (15)-(16))."""
    rng = np.random.default_rng(3)
    a_v, f_v, a_w, f_w = channel_coefficients(**PAPER)
    n, h, C = 6, 1e-6, 10.0
    for a, f, q in ((a_v, f_v, 0.6), (a_w, f_w, 6.2)):
        cmd = rng.uniform(-1, 1, n)
        cmd_rate = rng.uniform(-1, 1, n)
        x = rng.uniform(-1, 1, n)
        u, s = smc_speed_law(cmd, cmd_rate, x, q, a, f, C, phi)
        x_next = x + h * (a * u - f * x)
        s_next = (cmd + h * cmd_rate) - x_next
        expected = -C * s - q * switching(s, phi)
        np.testing.assert_allclose((s_next - s) / h, expected, rtol=1e-6, atol=1e-6)


def test_sat_versus_sign():
    s = np.array([-2.0, -0.05, 0.0, 0.02, 0.1, 3.0])
    np.testing.assert_array_equal(switching(s), [-1.0, -1.0, 0.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(switching(s, 0.1), [-1.0, -0.5, 0.0, 0.2, 1.0, 1.0])
    # Outside the layer sat equals sgn; inside it is linear with slope 1/phi.
    outside = np.abs(s) >= 0.1
    np.testing.assert_array_equal(switching(s, 0.1)[outside], np.sign(s)[outside])


def test_mix_wheel_torques_layout_and_round_trip():
    u_S = np.array([2.0, -1.0, 0.5])
    u_D = np.array([1.0, 3.0, -0.5])
    u = np.full(6, np.nan)
    mix_wheel_torques(u_S, u_D, u)
    # robot 0: u_R = 1.5, u_L = 0.5; robot 1: u_R = 1, u_L = -2; robot 2: u_R = 0, u_L = 0.5
    np.testing.assert_allclose(u, [1.5, 0.5, 1.0, -2.0, 0.0, 0.5])
    np.testing.assert_allclose(u[0::2] + u[1::2], u_S)
    np.testing.assert_allclose(u[0::2] - u[1::2], u_D)
