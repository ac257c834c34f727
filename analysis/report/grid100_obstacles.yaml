# The safety filter study's N = 100 case (analysis/safety_filter_study.py, REPORT.md
# "Safety filter: with and without"): a 10 x 10 grid, 1 m apart, driving straight at
# 1 m/s through a field of six obstacles (influence radius 0.3 m) that sit 0.1-0.2 m off
# robots' lines (the lines are at q = +-0.5, +-1.5, ... +-4.5 m), at x = 6-9 m, so that
# every row of the block meets them in turn during tracking (the front row at t ~ 1.5 s,
# the rear row by t ~ 13.5 s). The paper's controllers drive straight through them; a
# safety filter has to steer each robot round while its neighbours, 1 m away, keep
# their 0.3 m separation:
#   python -m formation_drake.run analysis/report/grid100_obstacles.yaml
#   python -m formation_drake.run analysis/report/grid100_obstacles.yaml --safety-filter cbf
name: grid100_obstacles
description: "Safety study: 100-robot grid at 1 m/s through six obstacles of radius 0.3 m"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.0
formation:
  shape: grid
  num_robots: 100
  spacing: 1.0
world:
  obstacles:
    - [6.0, 0.6, 0.3]
    - [6.5, -2.7, 0.3]
    - [7.5, 3.4, 0.3]
    - [8.0, -0.3, 0.3]
    - [8.5, 1.7, 0.3]
    - [9.0, -3.6, 0.3]
allocation:
  safety_distance: 0.3
controller:
  name: fsmc
  rate_hz: 1000.0
simulation:
  duration: 15.0
  # As grid_300 (docs/scaling.md): above 30 robots the plant steps itself, and the logs
  # at 50 Hz (state) and 100 Hz (control signals) keep a run small.
  integrator: fused_rk2
  log_period: 0.02
  control_log_period: 0.01
# The start jitter of grid_300 (docs/scaling.md): compare's default 0.2 m can put two
# neighbours 1 m apart closer than the safety distance at the start.
randomization:
  start_jitter: [0.1, 0.1, 0.05]
