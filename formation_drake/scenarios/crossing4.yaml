# Four robots in a line abreast, each starting on the mirror side of its slot: robot f1
# (slot q = -1.5 m) starts at q = +1.5 m and so on, so that all four cross the
# centre line at about the same time on their way to their slots. Without allocation
# (robot i takes slot i) the paper's controllers drive them through each other; a
# safety filter keeps them apart (docs/safety.md "Safety filter"):
#   python -m formation_drake.run crossing4
#   python -m formation_drake.run crossing4 --safety-filter cbf
name: crossing4
description: "Four robots abreast, each starting on the mirror side of its slot: their paths cross"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.0
formation:
  shape: line
  num_robots: 4
  spacing: 1.0
initial:
  poses:
    - [-1.0, 1.5, 0.0]
    - [-1.0, 0.5, 0.0]
    - [-1.0, -0.5, 0.0]
    - [-1.0, -1.5, 0.0]
controller:
  name: fsmc
  rate_hz: 1000.0
simulation:
  duration: 12.0
