"""The closed loop of Fig. 4/6 as a plain numpy fixed-step loop: the floor under Drake.

    python -m analysis.numpy_floor [--sizes 3 300] [--duration 30] [--out FILE]

Runs the same scenarios as `analysis.bench_simulation` (N = 3: triangle_curve, N = 300:
grid_300) twice: through the Drake diagram (`build_diagram` + `simulate`) and through
the loop below, which calls the same laws, the elemental functions that the compiled
kernels loop over (`formation_drake.kernels`: written in operators and numpy ufuncs),
on whole robot vectors in plain numpy, with the diagram's semantics but none of its
code:

* every controller block is sampled at t_k = k h (h = 1 / rate_hz, first sample at
  t = 0); at a sample each block reads the *pre-update* outputs of its upstream blocks,
  which in the diagram are their discrete states: the speed loops see the v_c, w_c the
  position loop computed one tick earlier, the fuzzy scheduler sees the sliding
  variables of one tick earlier and the speed loops its gains of one tick earlier
  (position loop -> speed loop -> fuzzy gain: one tick of delay per arrow);
* the wheel torques mixed from the updated speed-loop outputs are held (zero-order
  hold) over [t_k, t_k+1];
* the plant is integrated by explicit RK2 (Heun, Drake's RungeKutta2Integrator) with
  step h, the disturbance d = sqrt(2) sin(t + phase) evaluated at both stage times;
* the state, reference and commands are logged every `log_period`, the torques, gains
  and sliding variables every `control_log_period`, as the diagram's loggers do.

Set-up (slots, start poses, disturbance phases) is taken from the built diagram; the
allocation is recomputed by `TargetAllocator.compute`; both are outside the timed loop
except the allocation, which `simulate` times too. Prints the wall times, the ratio
Drake / numpy, and the largest difference between the two logged state trajectories,
and writes them atomically as the "numpy_floor" section of
analysis/results/simulation_benchmark.json (the rest of the file is kept).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from formation_drake.allocation import path_point
from formation_drake.kernels.plant import robot_rk2_step
from formation_drake.kernels.position_loop import (
    LAW_KANAYAMA,
    LAW_SMC,
    command_constants,
    follower_errors,
    params_vector,
    position_commands,
)
from formation_drake.kernels.speed_loops import command_rate, smc_speed_law, wheel_torques
from formation_drake.kernels.virtual_leader import leader_pose, slot_pose
from formation_drake.laws.formation import slot_reference
from formation_drake.laws.fuzzy_rules import FuzzyGainSchedule, build_gain_table
from formation_drake.laws.plant import plant_coefficients
from formation_drake.simulate import logged_metrics
from formation_drake.systems.target_allocator import TargetAllocator

SCENARIOS = {3: "triangle_curve", 30: "wedge_30", 300: "grid_300", 1000: "wedge_1000"}
RESULTS = Path(__file__).parent / "results"
# Targets for Drake / numpy (docs/performance.md) (wall time of 30 s simulated).
RATIO_TARGETS = {3: 0.5, 300: 1.0}
DEFAULT_OUT = RESULTS / "simulation_benchmark.json"


def simulate_numpy(
    s, slots: np.ndarray, targets: np.ndarray, x0: np.ndarray, phases: np.ndarray, duration: float
) -> dict:
    """The fsmc / smc / smc_sat closed loop in numpy; returns logs and the wall time.

    Args:
        s: the scenario (default environment: no noise, delay or torque limit).
        slots, targets: (M, 2) from the builder; x0: (5N,) start state;
        phases: (2N,) disturbance phases; duration: simulated time [s].
    """
    c = s.controller
    env = s.environment
    if c.name == "fagntsmc" or any(env.sensor_noise) or env.actuation_delay or env.torque_limit:
        raise ValueError("the numpy floor covers fsmc/smc/smc_sat in the ideal environment")
    if s.simulation.integrator not in ("runge_kutta2", "fused_rk2"):
        raise ValueError("the numpy floor integrates with RK2 only (runge_kutta2, fused_rk2)")
    n = len(x0) // 5
    h = 1.0 / c.rate_hz
    if abs(s.simulation.max_step - h) > 1e-12:
        raise ValueError("the numpy floor takes one RK2 step per control period")
    ticks = int(round(duration / h))
    log_every = int(round(s.simulation.log_period / h))
    ctl_every = int(round(s.simulation.control_log_period / h))
    coeffs = plant_coefficients(s.robot)
    com = float(s.robot.com_offset)
    from formation_drake.scenario import block_settings

    cfg = block_settings(s, "controller")  # the block's config: its params over defaults
    pl = cfg.position
    C1, C2, C3 = cfg.loop_gains
    phi_v, phi_w = cfg.boundary_layer if c.name == "smc_sat" else (0.0, 0.0)
    f_hz = cfg.command_filter_hz
    alpha = 1.0 - math.exp(-2 * math.pi * f_hz * h) if f_hz else 1.0
    if c.name == "fsmc":
        table = build_gain_table(cfg.fuzzy.rule_base)
        sched_v = FuzzyGainSchedule(cfg.fuzzy.linear, table)
        sched_w = FuzzyGainSchedule(cfg.fuzzy.angular, table)
        two = sched_v.num_inputs == 2
    else:
        qc_v, qc_w = (float(q) for q in cfg.constant_gain)
    amp = math.sqrt(2.0) * s.disturbance.scale
    freq = s.disturbance.frequency
    x0_L, y0_L, th0_L = (float(v) for v in s.leader.start)
    v_L, w_L = float(s.leader.linear_speed), float(s.leader.angular_speed)

    n_log = ticks // log_every + 1
    n_ctl = ticks // ctl_every + 1
    logs = {
        "t": np.empty(n_log),
        "state": np.empty((n_log, n, 5)),
        "reference": np.empty((n_log, n, 5)),
        "v_c": np.empty((n_log, n)),
        "w_c": np.empty((n_log, n)),
        "t_control": np.empty(n_ctl),
        "torque": np.empty((n_ctl, 2 * n)),
        "q_v": np.empty((n_ctl, n)),
        "q_w": np.empty((n_ctl, n)),
    }

    wall0 = time.perf_counter()
    # The allocator's own pure computation (padded detours and the path-aware collision
    # check included), so that the floor starts from the allocation the diagram uses.
    alloc = TargetAllocator(
        n, targets, s.allocation, s.robot.footprint_radius, s.world.obstacles
    ).compute(x0)
    pq = slots[alloc.assignment]
    p, q = pq[:, 0].copy(), pq[:, 1].copy()

    # Per-slot constants of the tracking reference (heading offsets, v_d, w_d).
    _, _, dth, v_d, w_d = slot_reference(0.0, 0.0, 0.0, v_L, w_L, p, q)
    leader = np.array([x0_L, y0_L, th0_L, v_L, w_L, alloc.init_time])

    def reference(t: float) -> np.ndarray:
        out = np.empty((n, 5))
        if t < alloc.init_time:
            xy, heading, speed_, yaw_rate = path_point(alloc, t)
            out[:, 0:2] = xy
            out[:, 2], out[:, 3], out[:, 4] = heading, speed_, yaw_rate
            return out
        x_L, y_L, th_L = leader_pose(t, leader)
        c_L, s_L = math.cos(th_L), math.sin(th_L)
        out[:, 0], out[:, 1], out[:, 2] = slot_pose(p, q, dth, x_L, y_L, th_L, c_L, s_L)
        out[:, 3], out[:, 4] = v_d, w_d
        return out

    # Discrete states, initialized as the diagram's.
    x = np.array(x0, dtype=float)
    v_c = np.zeros(n)
    w_c = np.zeros(n)
    s_v = np.zeros(n)
    s_w = np.zeros(n)
    sd_v = np.zeros(n)
    sd_w = np.zeros(n)
    mem_v = [np.zeros(n), np.zeros(n), np.zeros(n), False]  # cmd, rate, s, started
    mem_w = [np.zeros(n), np.zeros(n), np.zeros(n), False]
    params = params_vector(pl)
    law = LAW_KANAYAMA if pl.law == "kanayama" else LAW_SMC
    consts = command_constants(float(C1), params)
    plant_coeffs = np.array(
        [coeffs.a_v, coeffs.f_v, coeffs.g_v, coeffs.a_w, coeffs.f_w, coeffs.g_w, com]
    )
    if c.name == "fsmc":
        q_v = sched_v(np.zeros(n), np.zeros(n)) if two else sched_v(np.zeros(n))
        q_w = sched_w(np.zeros(n), np.zeros(n)) if two else sched_w(np.zeros(n))
    else:
        q_v, q_w = np.full(n, qc_v), np.full(n, qc_w)
    torque = np.zeros(2 * n)
    inv_h = 1.0 / h

    def speed_loop(mem, cmd, meas, q, C, phi, a, f):
        cmd_prev, rate_prev, s_prev, started = mem
        rate = command_rate(cmd, cmd_prev, rate_prev, inv_h, alpha) if started else np.zeros(n)
        s_new = cmd - meas
        u = smc_speed_law(s_new, meas, rate, q, C, phi, a, f)
        sdot = (s_new - s_prev) * inv_h if started else np.zeros(n)
        return u, s_new, sdot, [cmd.copy(), rate, s_new, True]

    for k in range(ticks + 1):
        t = k * h
        xs = x.reshape(n, 5)
        ref = reference(t)
        if k % log_every == 0:  # the loggers publish before the update at t
            i = k // log_every
            logs["t"][i] = t
            logs["state"][i] = xs
            logs["reference"][i] = ref
            logs["v_c"][i], logs["w_c"][i] = v_c, w_c
        if k % ctl_every == 0:
            i = k // ctl_every
            logs["t_control"][i] = t
            logs["torque"][i] = torque
            logs["q_v"][i], logs["q_w"][i] = q_v, q_w
        if k == ticks:
            break
        # Position loop (outer): reference and state at t_k.
        e_x, e_y, e_th, kve = follower_errors(
            xs[:, 0], xs[:, 1], xs[:, 2], ref[:, 0], ref[:, 1], ref[:, 2], ref[:, 3],
            params[0],
        )  # fmt: skip
        atan_kve = np.arctan(kve) if law == LAW_SMC else kve
        v_c_new, w_c_new = position_commands(
            e_x, e_y, e_th, ref[:, 3], ref[:, 4], kve, atan_kve, consts, law
        )
        # Speed loops (middle, inner): the commands and gains of the previous tick.
        u_S, s_v_new, sd_v_new, mem_v = speed_loop(
            mem_v, v_c, xs[:, 3], q_v, C2, phi_v, coeffs.a_v, coeffs.f_v
        )
        u_D, s_w_new, sd_w_new, mem_w = speed_loop(
            mem_w, w_c, xs[:, 4], q_w, C3, phi_w, coeffs.a_w, coeffs.f_w
        )
        # Fuzzy gain: the sliding variables of the previous tick.
        if c.name == "fsmc":
            if two:
                q_v, q_w = sched_v(s_v, sd_v), sched_w(s_w, sd_w)
            else:
                q_v, q_w = sched_v(s_v), sched_w(s_w)
        v_c, w_c = v_c_new, w_c_new
        s_v, sd_v, s_w, sd_w = s_v_new, sd_v_new, s_w_new, sd_w_new
        torque[0::2], torque[1::2] = wheel_torques(u_S, u_D)
        # Plant: RK2 over [t_k, t_k + h], torque held, disturbance at both stages.
        d0 = amp * np.sin(freq * t + phases)
        d1 = amp * np.sin(freq * (k + 1) * h + phases)
        xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3], xs[:, 4] = robot_rk2_step(
            xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3], xs[:, 4], torque[0::2], torque[1::2],
            d0[0::2], d0[1::2], d1[0::2], d1[1::2], plant_coeffs, h,
        )  # fmt: skip
    wall = time.perf_counter() - wall0
    return {"logs": logs, "wall_time": wall, "allocation": alloc}


def compare(n: int, duration: float) -> dict:
    """Drake run and numpy run of the scenario with N robots; times and differences."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(SCENARIOS[n])
    s.simulation.duration = duration
    built = build_diagram(s)
    c0 = time.process_time()
    drake = simulate(built)
    c1 = time.process_time()
    floor = simulate_numpy(
        built.scenario,
        built.slots,
        built.targets,
        built.initial_state,
        built.disturbance_phases,
        duration,
    )
    c2 = time.process_time()
    # Drake's CPU time includes its metrics; time the same metrics on the numpy logs.
    lg = floor["logs"]
    m = s.metrics
    if lg["t"][-1] >= floor["allocation"].init_time:  # as simulate: no tracking, no metrics
        logged_metrics(lg, floor["allocation"].init_time, m, m.skip_transient)
    metrics_cpu = time.process_time() - c2
    a, b = drake.logs, floor["logs"]
    k = min(len(a["t"]), len(b["t"]))
    if not np.allclose(a["t"][:k], b["t"][:k]):
        raise RuntimeError("the two logs are not sampled at the same times")
    diff = np.abs(a["state"][:k] - b["state"][:k])
    ctl = min(len(a["t_control"]), len(b["t_control"]))
    torque_diff = np.abs(a["torque"][:ctl] - b["torque"][:ctl])
    return {
        "scenario": s.name,
        "num_robots": n,
        "duration": duration,
        "drake_wall_s": drake.wall_time,
        "numpy_wall_s": floor["wall_time"],
        "ratio_drake_over_numpy": drake.wall_time / floor["wall_time"],
        # CPU times (Drake's includes logs and metrics): robust to a busy machine.
        "drake_cpu_s": c1 - c0,
        "numpy_cpu_s": c2 - c1,
        "metrics_cpu_s": metrics_cpu,
        # Loop against loop: Drake's CPU less the metrics, over numpy's loop.
        "ratio_drake_over_numpy_cpu": (c1 - c0 - metrics_cpu) / (c2 - c1),
        "max_state_difference": {
            name: float(diff[..., i].max())
            for i, name in enumerate(("x_m", "y_m", "theta_rad", "v_m_s", "w_rad_s"))
        },
        "final_state_max_difference": float(diff[-1].max()),
        "max_torque_difference_Nm": float(torque_diff.max()),
        "max_abs_torque_Nm": float(np.abs(a["torque"][:ctl]).max()),
        "same_assignment": bool(
            np.array_equal(drake.allocation.assignment, floor["allocation"].assignment)
        ),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.numpy_floor`."""
    from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(
        prog="python -m analysis.numpy_floor",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 300], choices=sorted(SCENARIOS))
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    machine = machine_info()
    rows = []
    for n in args.sizes:
        r = compare(n, args.duration)
        target = RATIO_TARGETS.get(n)
        r["ratio_target"] = target
        r["meets_ratio_target"] = None if target is None else r["ratio_drake_over_numpy"] <= target
        rows.append(r)
        print(
            f"N = {n:4d} ({r['scenario']}): Drake {r['drake_wall_s']:.2f} s, numpy "
            f"{r['numpy_wall_s']:.2f} s, Drake / numpy = {r['ratio_drake_over_numpy']:.2f} "
            f"(CPU of the loops {r['drake_cpu_s'] - r['metrics_cpu_s']:.2f} s / "
            f"{r['numpy_cpu_s']:.2f} s = {r['ratio_drake_over_numpy_cpu']:.2f}); "
            f"max |state difference| over the run: "
            + ", ".join(f"{k} {v:.2e}" for k, v in r["max_state_difference"].items())
            + f"; torques {r['max_torque_difference_Nm']:.2e} N m "
            f"(of {r['max_abs_torque_Nm']:.3g})"
            + ("" if target is None else f"; target <= {target:g}"),
            flush=True,
        )
    # One results file for the simulation benchmarks: this is its "numpy_floor" section.
    data = json.loads(args.out.read_text()) if args.out.is_file() else {}
    data["numpy_floor"] = {
        "machine": machine,
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "duration_s": args.duration,
        "control_rate_hz": 1000.0,
        "results": rows,
    }
    write_json(args.out, data)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
