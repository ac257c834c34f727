"""The `cbf` safety filter's kernel (formation_drake.kernels.safety_filter).

The compiled kernel equals its plain-Python form; its QP solutions equal those of
Drake's MathematicalProgram (Clarabel, tight tolerances) on thousands of random feasible
instances, with the same active constraints; the barrier rows equal rows derived here
independently from the plant's own rates (`kernels.plant.robot_rates`) by differencing;
hand-derived cases; a closed loop in which the filter keeps h >= 0 where the nominal
controller alone collides; the cell list finds the all-pairs neighbours; infeasible
instances give finite torques inside the limits at the least possible violation.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from formation_drake.kernels import safety_filter as sf
from formation_drake.kernels.plant import plant_derivatives_step, robot_rates
from formation_drake.laws.plant import RobotParams, plant_coefficients

COEFFS = plant_coefficients(RobotParams())
COL = {name: k for k, name in enumerate(sf.DIAGNOSTICS)}
# Residual below which a (unit) row counts as active at Drake's solution, and the band of
# residuals in which activity is ambiguous at that tolerance (such instances are set aside).
DRAKE_ACTIVE = 1e-7
AMBIGUOUS = 1e-4


def make_params(**over: float) -> np.ndarray:
    """The params vector by name: the paper's robot, the suggested defaults, overrides."""
    values = dict(
        a_v=COEFFS.a_v, f_v=COEFFS.f_v, a_w=COEFFS.a_w, f_w=COEFFS.f_w, com_offset=0.0,
        footprint_radius=RobotParams().footprint_radius, torque_limit=0.0, **sf.DEFAULTS,
    )  # fmt: skip
    values.update(over)
    assert set(values) == set(sf.PARAMS)
    return np.array([values[name] for name in sf.PARAMS])


def run_filter(u_nom, state, obstacles, params, compiled=True):
    n = len(state) // 5
    u, diag = np.empty(2 * n), np.empty((n, len(sf.DIAGNOSTICS)))
    kernel = sf.filter_torques if compiled else sf.filter_torques.py_func
    kernel(u_nom, state, np.asarray(obstacles, float).reshape(-1, 3), params, u, diag)
    return u, diag


# --- Drake's reference QP ---------------------------------------------------------------


def _clarabel_options(tol: float) -> SolverOptions:
    options = SolverOptions()
    for key, value in dict(
        tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, tol_ktratio=1e-8,
        static_regularization_constant=1e-12, max_iter=400,
    ).items():  # fmt: skip
        options.SetOption(ClarabelSolver.id(), key, value)
    return options


# Clarabel's defaults (1e-8) leave 1e-6 errors where a torque limit is active; 1e-12
# reaches 1e-8 on the random instances here (the kernel agrees with an enumeration of
# every vertex to 1e-13 on them), and where it runs out of iterations 1e-10 does.
SOLVER = ClarabelSolver()
OPTIONS = [_clarabel_options(1e-12), _clarabel_options(1e-10)]


def drake_qp(rows: np.ndarray, u_nom: np.ndarray, limit: float):
    """min |u - u_nom|^2 s.t. rows[:, :2] u >= rows[:, 2], |u_i| <= limit: (u, ok)."""
    rows = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)  # the same half-planes
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(2, "u")
    prog.AddQuadraticCost(2.0 * np.eye(2), -2.0 * u_nom, u_nom @ u_nom, u, is_convex=True)
    if len(rows):
        prog.AddLinearConstraint(rows[:, :2], rows[:, 2], np.full(len(rows), np.inf), u)
    if limit > 0:
        prog.AddBoundingBoxConstraint(-limit, limit, u)
    for options in OPTIONS:
        result = SOLVER.Solve(prog, None, options)
        if result.is_success():
            break
    return result.GetSolution(u), result.is_success()


def drake_least_violation(rows: np.ndarray, limit: float) -> float:
    """min s >= -1 s.t. unit rows a.u >= b - s, |u_i| <= limit: the fallback's s*.

    s* < 0: feasible with room to spare (-s* is the radius of the largest disc inside,
    up to 1); s* > 0: infeasible, the fallback's violation.
    """
    unit = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(2, "u")
    s = prog.NewContinuousVariables(1, "s")
    prog.AddLinearCost([1.0], 0.0, s)
    A = np.hstack([unit[:, :2], np.ones((len(rows), 1))])
    prog.AddLinearConstraint(A, unit[:, 2], np.full(len(rows), np.inf), np.concatenate([u, s]))
    prog.AddBoundingBoxConstraint(-1.0, np.inf, s)
    if limit > 0:
        prog.AddBoundingBoxConstraint(-limit, limit, u)
    result = SOLVER.Solve(prog, None, OPTIONS[1])
    assert result.is_success()
    return float(result.GetSolution(s)[0])


def enumerated_qp(rows: np.ndarray, u_nom: np.ndarray, limit: float) -> np.ndarray | None:
    """The same QP by enumeration: u_nom, every projection, every vertex (O(K^3))."""
    unit = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
    if limit > 0:
        unit = np.vstack(
            [unit, [[1, 0, -limit], [-1, 0, -limit], [0, 1, -limit], [0, -1, -limit]]]
        )
    cands = [u_nom] + [u_nom + (row[2] - row[:2] @ u_nom) * row[:2] for row in unit]
    for j, k in itertools.combinations(range(len(unit)), 2):
        M = unit[[j, k], :2]
        if abs(np.linalg.det(M)) > 1e-12:
            cands.append(np.linalg.solve(M, unit[[j, k], 2]))
    feasible = [c for c in cands if np.all(unit[:, :2] @ c >= unit[:, 2] - 1e-9)]
    return min(feasible, key=lambda c: np.sum((c - u_nom) ** 2)) if feasible else None


def active_set(rows: np.ndarray, u: np.ndarray, limit: float, tol: float) -> frozenset:
    """Indices of the unit rows with |a.u - b| <= tol; 'R', 'L' for active torque limits."""
    unit = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
    res = unit[:, :2] @ u - unit[:, 2]
    active = {k for k in range(len(rows)) if abs(res[k]) <= tol}
    if limit > 0:
        active |= {w for w, x in zip("RL", u, strict=True) if abs(abs(x) - limit) <= tol}
    return frozenset(active)


def ambiguous(rows: np.ndarray, u: np.ndarray, limit: float) -> bool:
    """A residual between the activity tolerance and AMBIGUOUS (activity is not clear)."""
    unit = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
    res = np.abs(unit[:, :2] @ u - unit[:, 2])
    if limit > 0:
        res = np.concatenate([res, np.abs(np.abs(u) - limit)])
    return bool(np.any((res > DRAKE_ACTIVE) & (res < AMBIGUOUS)))


# --- random QPs --------------------------------------------------------------------------


def random_feasible_qp(rng: np.random.Generator):
    """Rows that a point strictly inside the box satisfies strictly, at random scales."""
    limit = 0.0 if rng.random() < 0.4 else rng.uniform(0.5, 10.0)
    spread = limit if limit > 0 else 5.0
    u_f = rng.uniform(-0.9, 0.9, 2) * spread
    k = int(rng.integers(1, 13))
    angle = rng.uniform(0, 2 * np.pi, k)
    a = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    b = a @ u_f - rng.exponential(0.3 * spread, k) - 1e-3
    scale = 10.0 ** rng.uniform(-2, 2, k)  # the kernel normalizes the rows itself
    rows = np.column_stack([a, b]) * scale[:, None]
    u_nom = u_f + rng.normal(0.0, 1.5 * spread, 2)
    return rows, u_nom, limit


def test_qp_solutions_equal_drake_on_random_feasible_instances() -> None:
    rng = np.random.default_rng(7)
    compared = moved = set_aside = 0
    two_active = 0
    for _ in range(3000):
        rows, u_nom, limit = random_feasible_qp(rng)
        out = sf.solve_torque_qp_step(rows, u_nom[0], u_nom[1], limit)
        ref, ok = drake_qp(rows, u_nom, limit)
        assert ok
        assert out[2] == 1.0 and out[3] == 0.0  # feasible, no relaxation
        u = out[:2]
        np.testing.assert_allclose(u, ref, rtol=0, atol=1e-6)
        if ambiguous(rows, ref, limit):
            set_aside += 1
            continue
        scale = 1 + np.abs(u_nom).sum() + limit
        mine = active_set(rows, u, limit, sf.ACTIVE_TOL * scale)
        assert mine == active_set(rows, ref, limit, DRAKE_ACTIVE)
        assert out[4] == len(mine)
        compared += 1
        moved += bool(mine)
        two_active += len(mine) == 2
    assert set_aside < 30
    # the instances exercise projections onto one constraint and vertices of two
    assert moved > 1500 and two_active > 300


def test_a_feasible_nominal_is_returned_unchanged() -> None:
    rows = np.array([[1.0, 0.0, -1.0], [0.0, 2.0, -4.0], [1.0, 1.0, -5.0]])
    out = sf.solve_torque_qp_step(rows, 0.3, -0.7, 2.0)
    assert out[0] == 0.3 and out[1] == -0.7 and out[4] == 0
    # outside the torque limit only: clipped per wheel (the box projection)
    out = sf.solve_torque_qp_step(rows[:0], 3.0, -0.5, 2.0)
    assert (out[0], out[1], out[4]) == (2.0, -0.5, 1)


def test_one_row_is_the_euclidean_projection_onto_its_line() -> None:
    # u_R + 2 u_L >= 5 from u_nom = 0: the foot of the perpendicular, (1, 2)
    out = sf.solve_torque_qp_step(np.array([[1.0, 2.0, 5.0]]), 0.0, 0.0, 0.0)
    np.testing.assert_allclose(out[:2], [1.0, 2.0], atol=1e-15)
    # with |u_i| <= 1.5 the box reaches u_R + 2 u_L <= 4.5 < 5 only: infeasible
    out = sf.solve_torque_qp_step(np.array([[1.0, 2.0, 5.0]]), 0.0, 0.0, 1.5)
    assert out[2] == 0.0
    # with 1.9 the foot (1, 2) is outside (u_L > 1.9); the nearest point of the line
    # inside the box is where it meets u_L = 1.9: u_R = 5 - 3.8 = 1.2, two active
    out = sf.solve_torque_qp_step(np.array([[1.0, 2.0, 5.0]]), 0.0, 0.0, 1.9)
    np.testing.assert_allclose(out[:2], [1.2, 1.9], atol=1e-14)
    assert out[2] == 1.0 and out[4] == 2


# --- barrier rows against rows derived from the plant's rates -------------------------


def _coeff_vector(com_offset: float) -> np.ndarray:
    return np.array(dataclasses.astuple(COEFFS) + (com_offset,))


def lookahead_velocity(s: np.ndarray, look: float, cvec: np.ndarray) -> np.ndarray:
    """p' of p = (x, y) + l (cos, sin) from the plant's rates (no input needed)."""
    dx, dy, dth, _, _ = robot_rates(s[2], s[3], s[4], 0.0, 0.0, 0.0, 0.0, cvec)
    return np.array([dx - look * math.sin(s[2]) * dth, dy + look * math.cos(s[2]) * dth])


def lookahead_acceleration(s, u, d, look, cvec, eps=1e-6) -> np.ndarray:
    """p'' by a central difference of p' along the plant's own state rate f(s, u, d)."""
    f = np.array(robot_rates(s[2], s[3], s[4], u[0], u[1], d[0], d[1], cvec))
    return (
        lookahead_velocity(s + eps * f, look, cvec) - lookahead_velocity(s - eps * f, look, cvec)
    ) / (2 * eps)


def derived_rows(states, obstacles, params, i) -> tuple[np.ndarray, np.ndarray]:
    """Robot i's rows [a_R, a_L, b] and h, from the docs' conditions, all pairs."""
    P = dict(zip(sf.PARAMS, params, strict=True))
    look, lam = P["lookahead"], P["lam"]
    k1, k0 = 2 * lam, lam**2
    cvec = _coeff_vector(P["com_offset"])
    corners = []
    for sv in (-1, 1):
        for sw in (-1, 1):
            d_s = sv * P["delta_v_max"] / COEFFS.g_v
            d_d = sw * P["delta_w_max"] / COEFFS.g_w
            corners.append(((d_s + d_d) / 2, (d_s - d_d) / 2))

    def point(s):
        return s[:2] + look * np.array([math.cos(s[2]), math.sin(s[2])])

    si = states[i]
    pi, vi = point(si), lookahead_velocity(si, look, cvec)
    zero = (0.0, 0.0)
    acc0 = lookahead_acceleration(si, zero, zero, look, cvec)
    acc_r = lookahead_acceleration(si, (1.0, 0.0), zero, look, cvec) - acc0
    acc_l = lookahead_acceleration(si, (0.0, 1.0), zero, look, cvec) - acc0
    others = []  # (r, r', D, share)
    for j, sj in enumerate(states):
        r = pi - point(sj)
        if j != i and r @ r <= P["sensing_radius"] ** 2:
            rv = vi - lookahead_velocity(sj, look, cvec)
            others.append((r, rv, P["robot_distance"] + 2 * look, 0.5))
    for ox, oy, radius in obstacles:
        r = pi - np.array([ox, oy])
        if np.linalg.norm(r) <= radius + P["sensing_radius"]:
            dist = radius + P["footprint_radius"] + look + P["obstacle_margin"]
            others.append((r, vi, dist, 1.0))
    rows, hs = [], []
    for r, rv, dist, share in others:
        h, hd = r @ r - dist**2, 2 * r @ rv
        worst = min(
            2 * r @ (lookahead_acceleration(si, zero, d, look, cvec) - acc0) for d in corners
        )
        # 2 r.p''(u) + worst >= -share (2 |r'|^2 + k1 h' + k0 h)
        rest = share * (2 * rv @ rv + k1 * hd + k0 * h)
        rows.append([2 * r @ acc_r, 2 * r @ acc_l, -rest - 2 * r @ acc0 - worst])
        hs.append(h)
    return np.array(rows).reshape(-1, 3), np.array(hs)


def random_robots(rng, n, side):
    states = np.column_stack([
        rng.uniform(0, side, n), rng.uniform(0, side, n), rng.uniform(-np.pi, np.pi, n),
        rng.normal(0.5, 0.7, n), rng.normal(0.0, 1.0, n),
    ])  # fmt: skip
    obstacles = np.column_stack([rng.uniform(0, side, 4), rng.uniform(0, side, 4),
                                 rng.uniform(0.1, 0.5, 4)])  # fmt: skip
    return states, obstacles


@pytest.mark.parametrize("com_offset,limit", [(0.0, 0.0), (0.04, 6.0)])
def test_kernel_rows_and_torques_equal_the_derived_qp_in_drake(com_offset, limit) -> None:
    rng = np.random.default_rng(3)
    params = make_params(com_offset=com_offset, torque_limit=limit)
    compared = infeasible = drake_failed = 0
    for _ in range(20):
        states, obstacles = random_robots(rng, 25, 4.0)
        u_nom = rng.normal(0.0, 2.0, 50)
        u, diag = run_filter(u_nom, states.reshape(-1), obstacles, params)
        for i in range(25):
            rows, hs = derived_rows(states, obstacles, params, i)
            assert diag[i, COL["constraints"]] == len(rows)
            assert diag[i, COL["min_barrier"]] == pytest.approx(hs.min() if len(hs) else np.inf,
                                                                rel=1e-12)  # fmt: skip
            s_star = drake_least_violation(rows, limit) if len(rows) else -1.0
            if abs(s_star) < 1e-7:  # feasible or not is decided by rounding
                continue
            assert diag[i, COL["infeasible"]] == (s_star > 0)
            if s_star > 0:
                assert diag[i, COL["violation"]] == pytest.approx(s_star, abs=1e-6)
                infeasible += 1
                continue
            ref, ok = drake_qp(rows, u_nom[2 * i : 2 * i + 2], limit)
            if not ok:  # Clarabel runs out of iterations on a few: the enumeration decides
                ref = enumerated_qp(rows, u_nom[2 * i : 2 * i + 2], limit)
                drake_failed += 1
            np.testing.assert_allclose(u[2 * i : 2 * i + 2], ref, rtol=0, atol=1e-6)
            moved = not np.array_equal(u[2 * i : 2 * i + 2], u_nom[2 * i : 2 * i + 2])
            assert diag[i, COL["intervened"]] == moved
            compared += 1
    assert compared > 150 and infeasible > 20 and drake_failed < 5


# --- hand-derived cases ------------------------------------------------------------------


def test_obstacle_straight_ahead_caps_the_torque_sum_at_the_hand_derived_value() -> None:
    # heading +x at v, w = 0; obstacle centre on the x axis at distance rho from p.
    # h = rho^2 - D^2, h' = -2 rho v, h'' = 2 v^2 - 2 rho v' (rho' = -v, rho'' = -v'), so
    # h'' + k1 h' + k0 h >= 0 with the worst disturbance dv pushing forward is
    # v' <= (2 v^2 - 2 k1 rho v + k0 (rho^2 - D^2)) / (2 rho) - dv, v' = a_v u_S - f_v v.
    v, look, lam, dv = 1.2, 0.1, 3.0, 0.5
    params = make_params(lookahead=look, lam=lam, delta_v_max=dv, delta_w_max=5.13)
    P = dict(zip(sf.PARAMS, params, strict=True))
    r_o, x_o = 0.3, 1.2  # the obstacle's edge within the sensing radius of p
    rho = x_o - look
    D = r_o + P["footprint_radius"] + look + P["obstacle_margin"]
    k1, k0 = 2 * lam, lam**2
    vdot_max = (2 * v**2 - 2 * k1 * rho * v + k0 * (rho**2 - D**2)) / (2 * rho) - dv
    s_max = (vdot_max + P["f_v"] * v) / P["a_v"]
    u_nom = np.array([6.0, 4.0])  # full ahead, turning a little: u_S = 10 > s_max
    assert u_nom.sum() > s_max
    u, diag = run_filter(u_nom, np.array([0.0, 0.0, 0.0, v, 0.0]), [[x_o, 0.0, r_o]], params)
    # the projection onto u_R + u_L <= s_max keeps u_R - u_L
    excess = (u_nom.sum() - s_max) / 2
    np.testing.assert_allclose(u, u_nom - excess, rtol=0, atol=1e-12)
    assert diag[0, COL["correction"]] == pytest.approx(excess * math.sqrt(2), rel=1e-12)
    assert diag[0, COL["min_barrier"]] == pytest.approx(rho**2 - D**2, rel=1e-12)
    assert diag[0, [COL["intervened"], COL["active"], COL["infeasible"]]].tolist() == [1, 1, 0]
    # far from the obstacle, or beyond the sensing radius, the same nominal passes
    u, diag = run_filter(u_nom, np.array([-5.0, 0.0, 0.0, v, 0.0]), [[x_o, 0.0, r_o]], params)
    assert u.tolist() == u_nom.tolist() and diag[0, COL["constraints"]] == 0
    assert diag[0, COL["min_barrier"]] == np.inf


def test_two_robots_take_half_of_their_pair_condition_each() -> None:
    # head-on along x, symmetric: each robot's row is the mirror of the other's, and the
    # two halves add up to the pair's condition
    params = make_params(delta_v_max=0.0, delta_w_max=0.0)
    state = np.array([-0.5, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0, np.pi, 1.0, 0.0])
    u_nom = np.array([5.0, 5.0, 5.0, 5.0])
    u, diag = run_filter(u_nom, state, np.empty((0, 3)), params)
    np.testing.assert_allclose(u[:2], u[2:], atol=1e-12)
    P = dict(zip(sf.PARAMS, params, strict=True))
    look, v, k1, k0 = P["lookahead"], 1.0, 2 * P["lam"], P["lam"] ** 2
    gap = 1.0 - 2 * look  # distance between the look-ahead points
    D = P["robot_distance"] + 2 * look
    # h = gap^2 - D^2, h' = -2 gap (2 v), h'' = 2 (2v)^2 - 2 gap (v'_1 + v'_2); v'_1 = v'_2
    vdot = (2 * (2 * v) ** 2 - k1 * 2 * gap * 2 * v + k0 * (gap**2 - D**2)) / (4 * gap)
    s_max = (vdot + P["f_v"] * v) / P["a_v"]
    np.testing.assert_allclose(u[:2], [s_max / 2, s_max / 2], atol=1e-12)
    assert diag[:, COL["constraints"]].tolist() == [1, 1]


# --- closed loop: the filter keeps h >= 0 -------------------------------------------------


def _go_to(state: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Nominal torques driving each robot at 1 m/s straight at its goal (a plain P law)."""
    s = state.reshape(-1, 5)
    heading = np.arctan2(goal[:, 1] - s[:, 1], goal[:, 0] - s[:, 0])
    e = np.angle(np.exp(1j * (heading - s[:, 2])))
    u_s = (4.0 * (1.0 - s[:, 3]) + COEFFS.f_v * s[:, 3]) / COEFFS.a_v
    u_d = (8.0 * (4.0 * e - s[:, 4]) + COEFFS.f_w * s[:, 4]) / COEFFS.a_w
    return np.column_stack([(u_s + u_d) / 2, (u_s - u_d) / 2]).reshape(-1)


def closed_loop(
    state, goal, obstacles, params, filtered, t_end=6.0, dt=1e-3, sub=2, disturbance=None
):
    """A run at 1 kHz (torque held over the tick, RK4 sub-steps) under the worst disturbance.

    The disturbance pushes every robot forward at delta_v_max and turns it at
    +-delta_w_max (a square wave): the bounds the robust term assumes, unless
    `disturbance` gives other (delta_v, delta_w) amplitudes. Returns, at
    every sub-step, the smallest obstacle barrier h and body clearance
    |c - o| - r_o - rho (c = (x, y)), the pair barrier and the centres' distance of
    robots 0 and 1, and the final state.
    """
    P = dict(zip(sf.PARAMS, params, strict=True))
    cvec = _coeff_vector(0.0)
    n = len(state) // 5
    state = state.astype(float).copy()
    obstacles = np.asarray(obstacles, float).reshape(-1, 3)
    look, rho = P["lookahead"], P["footprint_radius"]
    log = {"h_obstacle": [], "clearance": [], "h_pair": [], "distance": [], "intervened": []}
    u = np.empty(2 * n)
    diag = np.empty((n, len(sf.DIAGNOSTICS)))

    def rates(x, u, d):
        out = np.empty(5 * n)
        plant_derivatives_step(x, u, d, cvec, out)
        return out

    for step in range(int(round(t_end / dt))):
        t = step * dt
        u_nom = _go_to(state, goal)
        if filtered:
            sf.filter_torques(u_nom, state, obstacles, params, u, diag)
            assert not diag[:, COL["infeasible"]].any()
            log["intervened"].append(diag[:, COL["intervened"]].sum())
        else:
            u[:] = u_nom
        dv, dw = disturbance or (P["delta_v_max"], P["delta_w_max"])
        d_s = dv / COEFFS.g_v
        d_d = math.copysign(dw, math.sin(7 * t)) / COEFFS.g_w
        d = np.tile([(d_s + d_d) / 2, (d_s - d_d) / 2], n)
        h = dt / sub
        for _ in range(sub):
            k1 = rates(state, u, d)
            k2 = rates(state + h / 2 * k1, u, d)
            k3 = rates(state + h / 2 * k2, u, d)
            k4 = rates(state + h * k3, u, d)
            state += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            s = state.reshape(-1, 5)
            c = s[:, :2]
            p = c + look * np.column_stack([np.cos(s[:, 2]), np.sin(s[:, 2])])
            for ox, oy, r_o in obstacles:
                dist = r_o + rho + look + P["obstacle_margin"]
                log["h_obstacle"].append(np.min(np.sum((p - [ox, oy]) ** 2, axis=1)) - dist**2)
                log["clearance"].append(np.min(np.linalg.norm(c - [ox, oy], axis=1)) - r_o - rho)
            if n > 1:
                gap = np.linalg.norm(p[0] - p[1])
                log["h_pair"].append(gap**2 - (P["robot_distance"] + 2 * look) ** 2)
                log["distance"].append(np.linalg.norm(c[0] - c[1]))
    return {key: np.array(value) for key, value in log.items()}, state


@pytest.mark.parametrize("offset", [0.0, 0.15])
def test_closed_loop_keeps_a_robot_outside_an_obstacle_it_is_driven_at(offset) -> None:
    params = make_params()
    margin = dict(zip(sf.PARAMS, params, strict=True))["obstacle_margin"]
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    goal = np.array([[6.0, 0.0]])
    obstacles = [[3.0, offset, 0.3]]
    t_end = 5.0 if offset else 3.5
    free, _ = closed_loop(start, goal, obstacles, params, filtered=False, t_end=t_end)
    assert free["clearance"].min() < -0.2  # the nominal controller alone drives into it
    log, end = closed_loop(start, goal, obstacles, params, filtered=True, t_end=t_end)
    assert log["h_obstacle"].min() >= 0.0, log["h_obstacle"].min()
    assert log["clearance"].min() >= margin
    assert log["intervened"].sum() > 100  # the filter, not the nominal law, kept it out
    if offset:  # off-centre, the filter steers it round the obstacle
        assert end[0] > 3.0
    else:  # head-on it holds it at the barrier
        assert log["h_obstacle"].min() < 0.05


def test_without_the_robust_term_the_disturbance_pushes_it_through_the_barrier() -> None:
    # the same head-on run, the filter told of no disturbance: held at the barrier, the
    # forward push of 0.5 m/s^2 that the nominal condition does not see drives h below 0
    params = make_params(delta_v_max=0.0, delta_w_max=0.0)
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    log, _ = closed_loop(
        start, np.array([[6.0, 0.0]]), [[3.0, 0.0, 0.3]], params, filtered=True,
        t_end=3.5, disturbance=(0.5, 5.13),
    )  # fmt: skip
    assert log["h_obstacle"].min() < -0.01


def test_closed_loop_keeps_two_robots_driven_at_each_other_apart() -> None:
    # closing at 2 m/s: the default sensing radius 1.5 m meets docs/safety.md's rule
    # R >= v/lam + sqrt((v/lam)^2 + D^2) = 1.44 m (lam = 3/s, D = 0.4 m), so each robot
    # sees the other while h' + lam h >= 0 still holds
    params = make_params()
    safety = dict(zip(sf.PARAMS, params, strict=True))["robot_distance"]
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 4.0, 0.05, np.pi, 0.0, 0.0])
    goal = np.array([[4.0, 0.05], [0.0, 0.0]])
    free, _ = closed_loop(start, goal, [], params, filtered=False, t_end=3.0)
    assert free["distance"].min() < safety / 2
    log, _ = closed_loop(start, goal, [], params, filtered=True, t_end=3.0)
    assert log["h_pair"].min() >= 0.0, log["h_pair"].min()
    assert log["distance"].min() >= safety
    assert log["intervened"].sum() > 100


# --- the cell list ------------------------------------------------------------------------


def all_pairs(px, py, radius):
    d2 = (px[:, None] - px[None, :]) ** 2 + (py[:, None] - py[None, :]) ** 2
    np.fill_diagonal(d2, np.inf)
    return [set(np.flatnonzero(row <= radius**2)) for row in d2]


@pytest.mark.parametrize(
    "case", ["uniform", "clustered", "duplicates", "far_apart", "one", "none", "line"]
)
def test_cell_list_finds_the_all_pairs_neighbours(case) -> None:
    rng = np.random.default_rng(5)
    radius = 0.5  # exact in binary: on the line case distances of exactly radius occur
    if case == "uniform":
        pts = rng.uniform(-10, 10, (800, 2))
    elif case == "clustered":
        pts = np.concatenate([rng.normal(c, 0.4, (100, 2)) for c in ((0, 0), (3, 1), (-2, 5))])
    elif case == "duplicates":
        pts = np.repeat(rng.uniform(0, 2, (30, 2)), 3, axis=0)
        pts[::7] += radius  # exactly at the radius: <= counts
    elif case == "far_apart":  # a grid would have 1e12 cells: the cell size grows
        pts = np.concatenate([rng.uniform(0, 2, (50, 2)), rng.uniform(0, 2, (50, 2)) + 1e6])
    elif case == "line":
        pts = np.column_stack([np.arange(200) * radius, np.zeros(200)])  # exact multiples
    else:
        pts = np.zeros((1 if case == "one" else 0, 2))
    px, py = pts[:, 0].copy(), pts[:, 1].copy()
    offsets, found = sf.neighbour_lists(px, py, radius)
    expected = all_pairs(px, py, radius)
    got = [set(found[offsets[i] : offsets[i + 1]]) for i in range(len(px))]
    assert got == expected
    assert len(found) == sum(len(e) for e in expected)  # and none twice
    if case == "line":
        assert all(len(e) == 2 for e in expected[1:-1])  # the exact radius counts


def test_kernel_neighbours_match_all_pairs_at_scale() -> None:
    # 400 robots: each robot's number of rows is its all-pairs neighbours plus obstacles
    rng = np.random.default_rng(11)
    states, obstacles = random_robots(rng, 400, 12.0)
    params = make_params()
    _, diag = run_filter(rng.normal(0, 1, 800), states.reshape(-1), obstacles, params)
    P = dict(zip(sf.PARAMS, params, strict=True))
    look = P["lookahead"]
    p = states[:, :2] + look * np.column_stack([np.cos(states[:, 2]), np.sin(states[:, 2])])
    pairs = all_pairs(p[:, 0], p[:, 1], P["sensing_radius"])
    near = np.linalg.norm(p[:, None, :] - obstacles[None, :, :2], axis=2) <= (
        obstacles[:, 2] + P["sensing_radius"]
    )
    expected = [len(pairs[i]) + near[i].sum() for i in range(400)]
    assert diag[:, COL["constraints"]].tolist() == expected
    assert np.mean(expected) > 3


# --- compiled == reference, infeasible and bad input ---------------------------------------


def _mixed_instance(rng, n=40):
    states, obstacles = random_robots(rng, n, 2.5)
    u_nom = rng.normal(0.0, 3.0, 2 * n)
    states[3, 3] = np.nan  # a robot with a bad state
    u_nom[9] = np.inf  # and one with a bad nominal torque (robot 4)
    return states.reshape(-1), obstacles, u_nom


@pytest.mark.parametrize("limit", [0.0, 2.0])
def test_compiled_kernel_equals_its_reference(limit) -> None:
    rng = np.random.default_rng(2)
    state, obstacles, u_nom = _mixed_instance(rng)
    params = make_params(torque_limit=limit)
    u, diag = run_filter(u_nom, state, obstacles, params)
    u_ref, diag_ref = run_filter(u_nom, state, obstacles, params, compiled=False)
    np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(diag, diag_ref, rtol=1e-12, atol=1e-12, equal_nan=True)
    # the instance has interventions, infeasible robots and the two bad robots
    assert diag[:, COL["intervened"]].sum() > 5
    assert diag[[3, 4], COL["infeasible"]].tolist() == [1, 1]
    assert math.isnan(diag[3, COL["min_barrier"]]) and u[9] == np.inf
    assert np.all(np.isfinite(np.delete(u, [6, 7, 8, 9])))


def test_infeasible_instances_fall_back_to_the_least_violation_inside_the_limits() -> None:
    rng = np.random.default_rng(9)
    limit = 1.5
    params = make_params(torque_limit=limit)
    found = 0
    for _ in range(40):
        states, obstacles = random_robots(rng, 30, 2.0)
        states[:, 3] = rng.uniform(1.0, 2.5, 30)  # fast, crowded, weak motors
        u_nom = rng.normal(0.0, 3.0, 60)
        u, diag = run_filter(u_nom, states.reshape(-1), obstacles, params)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= limit)
        assert np.all(np.isfinite(diag[:, [0, 1, 3, 4, 5, 6]]))
        for i in np.flatnonzero(diag[:, COL["infeasible"]])[:3]:
            rows, _ = derived_rows(states, obstacles, params, i)
            assert not drake_qp(rows, u_nom[2 * i : 2 * i + 2], limit)[1]
            s_star = drake_least_violation(rows, limit)
            assert diag[i, COL["violation"]] == pytest.approx(s_star, abs=1e-6)
            unit = rows / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
            gaps = unit[:, 2] - unit[:, :2] @ u[2 * i : 2 * i + 2]
            assert gaps.max() <= s_star + 1e-6
            found += 1
    assert found > 20
    # no limits, but barriers that contradict each other: a robot between two at h = 0
    state = np.zeros(15)
    state[0:15:5] = [0.0, 0.5, 1.0]
    state[3:15:5] = 1.0
    u, diag = run_filter(np.full(6, 2.0), state, np.empty((0, 3)), make_params())
    assert diag[1, COL["infeasible"]] == 1 and np.all(np.isfinite(u))
    assert diag[1, COL["violation"]] > 0


def test_obstacles_outside_the_robots_box_are_found_and_bad_ones_ignored() -> None:
    # robots in a row along y = 0; obstacles beside the row (outside the robots' bounding
    # box, where the grid of cells ends), one beyond the sensing radius, one huge, one NaN
    params = make_params()
    P = dict(zip(sf.PARAMS, params, strict=True))
    n = 6
    state = np.zeros((n, 5))
    state[:, 0] = np.arange(n) * 2.0
    obstacles = np.array([
        [4.0, 1.2, 0.3],  # edge 0.9 m from robot 2's p: in range
        [-1.0, -0.8, 0.2],  # beside robot 0, below the box
        [10.0, 3.0, 0.3],  # 2.7 m from the row: out of range
        [5.0, -40.0, 39.0],  # huge: its edge is 1 m below the row, in range of all
        [np.nan, 0.0, 0.3],  # not an obstacle: ignored
    ])  # fmt: skip
    _, diag = run_filter(np.zeros(2 * n), state.reshape(-1), obstacles, params)
    p = state[:, :2] + [P["lookahead"], 0.0]
    near = np.linalg.norm(p[:, None, :] - obstacles[None, :4, :2], axis=2) <= (
        obstacles[:4, 2] + P["sensing_radius"]
    )
    assert near[:, 0].sum() >= 1 and near[:, 1].sum() >= 1 and not near[:, 2].any()
    assert near[:, 3].all()
    assert diag[:, COL["constraints"]].tolist() == near.sum(axis=1).tolist()


def test_the_output_may_be_the_nominal_array_itself() -> None:
    # each robot reads only its own nominal pair before writing its own output
    rng = np.random.default_rng(4)
    states, obstacles = random_robots(rng, 30, 3.0)
    u_nom = rng.normal(0.0, 3.0, 60)
    params = make_params(torque_limit=2.5)
    u, diag = run_filter(u_nom, states.reshape(-1), obstacles, params)
    inplace, diag2 = u_nom.copy(), np.empty_like(diag)
    sf.filter_torques(inplace, states.reshape(-1), obstacles, params, inplace, diag2)
    assert inplace.tolist() == u.tolist() and diag2.tolist() == diag.tolist()
    assert diag[:, COL["intervened"]].sum() > 5
