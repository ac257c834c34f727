# 1000 robots in a wedge (two arms of 500, 0.5 m apart along each arm) on a very gentle
# curve: the largest scaling scenario of docs/scaling.md (analysis/bench_simulation.py).
#
# Why w_L = 0.002 rad/s: a slot (p, q) of a leader turning at w_L moves at
# v_d = sqrt((v_L - w_L q)^2 + (w_L p)^2) (docs/equations.md). This wedge spans |q| <= 177 m
# and |p| <= 88 m; keeping every slot's speed inside [0.64, 1.37] m/s needs a turning
# radius v_L/w_L = 500 m, 2.8 times the half-span. (A 1000-robot formation that turns
# like the paper's curve, radius 1.7 m, does not exist: its inner robots would reverse.)
#
# Start: every robot 3 m behind its own slot with a small seeded jitter (0.02 m, so that
# no two of the robots 0.5 m apart start within the 0.3 m safety distance). The ranked
# allocation finds the identity assignment at rank 0 with parallel paths (one LSA of
# 1000 x 1000, one collision check of 499500 pairs); initialization takes 1.5 s.
name: wedge_1000
description: "Scaling: 1000-robot wedge on a very gentle curve (v_L = 1 m/s, w_L = 0.002 rad/s)"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.002
formation:
  shape: wedge
  num_robots: 1000
  spacing: 0.5
initial:
  offset: [-3.0, 0.0, 0.0]
allocation:
  enabled: true
  method: ranked
  timing: constant_speed
  speed: 2.0
  safety_distance: 0.3
controller:
  name: fsmc
  rate_hz: 1000.0
  # The block's own settings (fsmc's config, docs/controllers.md). They belong to
  # controller.name: another block (--controller) starts from its own defaults.
  params:
    loop_gains: [10.0, 10.0, 10.0]
simulation:
  duration: 30.0
  # Above 30 robots the plant steps itself (the same RK2 step at 1 ms as runge_kutta2,
  # agreeing to 1e-12; docs/scaling.md): Drake then has no continuous state to walk.
  integrator: fused_rk2
  # Logs at 50 Hz (state) and 100 Hz (torque, gains, sliding variables) keep a 30 s run
  # to about 400 MB in memory; the chattering metrics then see the torque below 50 Hz.
  log_period: 0.02
  control_log_period: 0.01
# The seeded start jitter applies to the plain `run` too (enabled), as it did before the
# randomization section existed; no random disturbance phase, so the runs of a sweep and
# of `run` are the ones of earlier releases.
randomization:
  enabled: true
  start_jitter: [0.02, 0.02, 0.02]
  disturbance_phase: false
