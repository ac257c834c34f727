# A five-robot wedge whose straight path crosses three obstacles (radius 0.3 m) during
# tracking: the paper's controllers track the reference straight through them (the
# paper ignores obstacles once the formation moves), a safety filter keeps the robots
# out (docs/safety.md "Safety filter"). Run with and without it:
#   python -m formation_drake.run wedge5_obstacles
#   python -m formation_drake.run wedge5_obstacles --safety-filter cbf
name: wedge5_obstacles
description: "Five-robot wedge at 1 m/s through three obstacles of radius 0.3 m on the robots' paths"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.0
formation:
  shape: wedge
  num_robots: 5
  spacing: 1.0
# Slots (leader frame) of the wedge: f1 (0.85, 0), f2, f3 (0.14, +-0.71), f4, f5
# (-0.57, +-1.41). Each obstacle sits a little off one robot's line, so that the
# filter can steer round it rather than stop in front of it.
world:
  obstacles:
    - [5.0, 0.1, 0.3]
    - [9.0, 0.8, 0.3]
    - [13.0, -1.3, 0.3]
controller:
  name: fsmc
  rate_hz: 1000.0
simulation:
  duration: 18.0
