# The paper's curved-trajectory experiment (Sec. 4, Fig. 7(b), Fig. 8, Table 2):
# 3 robots in a triangle, virtual leader at v_L = 1 m/s, w_L = 0.6 rad/s,
# wheel disturbances d_R = sin t + cos t, d_L = sin t - cos t, C = [10, 10, 10].
# The paper does not publish its start positions; ours are placed so that the
# initialization paths have the paper's scale (about 10 m for the longest).
name: triangle_curve
description: "Paper Sec. 4: triangle formation on the curve (v_L = 1 m/s, w_L = 0.6 rad/s)"
leader:
  start: [0.0, 0.0, 0.0]
  linear_speed: 1.0
  angular_speed: 0.6
formation:
  shape: triangle
  num_robots: 3
  spacing: 1.0
initial:
  poses:
    - [-9.0, 4.0, 0.0]
    - [-8.5, -3.5, 0.0]
    - [-7.0, -8.0, 0.0]
# The obstacles belong to the world: allocation plans its detours around them, the
# safety metrics and a safety filter see them, the figures draw them.
world:
  obstacles:
    - [-4.6, 2.2, 0.04]
    - [-3.6, -4.3, 0.04]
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
