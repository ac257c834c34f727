# 30 robots in a wedge (a V opening backwards) on a gentle curve: the scaling scenario
# of docs/scaling.md at N = 30, with the paper's robot, disturbance and controller.
#
# Why w_L = 0.05 rad/s and not the paper's 0.6: a slot (p, q) of a leader turning at w_L
# moves at v_d = sqrt((v_L - w_L q)^2 + (w_L p)^2) (docs/equations.md). The wedge spans
# |q| <= 8.2 m and |p| <= 4.2 m, so at w_L = 0.6 (turning radius v_L/w_L = 1.7 m) the
# inner arm would have to drive backwards. At w_L = 0.05 the turning radius is 20 m,
# 2.4 times the half-span, and every slot's speed stays in [0.59, 1.43] m/s, well inside
# the commands' clip of 3 m/s; the leader still turns 1.5 rad in 30 s.
#
# Start: every robot 3 m behind its own slot with a seeded jitter (so seed k of a sweep
# is a different start). The ranked allocation then finds the identity assignment at
# rank 0 (a common translation is the unique minimiser of the sum of squared path
# lengths) and its straight paths are parallel, so the collision check passes at once;
# initialization takes 3 m / 2 m/s = 1.5 s.
name: wedge_30
description: "Scaling: 30-robot wedge on a gentle curve (v_L = 1 m/s, w_L = 0.05 rad/s)"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.05
formation:
  shape: wedge
  num_robots: 30
  spacing: 0.8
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
  # Logs at 50 Hz (state) and 100 Hz (torque, gains, sliding variables) keep a 30 s run
  # small; the chattering metrics then see the torque below 50 Hz only.
  log_period: 0.02
  control_log_period: 0.01
# The seeded start jitter applies to the plain `run` too (enabled), as it did before the
# randomization section existed; no random disturbance phase, so the runs of a sweep and
# of `run` are the ones of earlier releases.
randomization:
  enabled: true
  start_jitter: [0.1, 0.1, 0.05]
  disturbance_phase: false
