"""DisturbanceSource: the wheel disturbance torques of Sec. 4 as Drake's C++ Sine block."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.primitives import Sine

if TYPE_CHECKING:  # a config type in signatures only: systems sit below scenario
    from formation_drake.scenario import DisturbanceConfig


def disturbance_phases(
    config: DisturbanceConfig,
    num_robots: int,
    rng: np.random.Generator,
    random_phase: bool = False,
) -> np.ndarray:
    """Per-wheel phases (2N,) such that d = A sin(w t + phase) reproduces Sec. 4.

    d_R = sin t + cos t = sqrt(2) sin(t + pi/4) and d_L = sin t - cos t
    = sqrt(2) sin(t - pi/4); with `random_phase` (randomization.disturbance_phase of a
    seeded run) every robot gets one extra seeded phase (the same for both of its wheels,
    and the same for every controller at one seed).
    """
    base = np.tile([math.pi / 4, -math.pi / 4], num_robots)
    if random_phase:
        base = base + np.repeat(rng.uniform(0.0, 2.0 * math.pi, num_robots), 2)
    return base


def make_disturbance_source(config: DisturbanceConfig, phases: np.ndarray) -> Sine:
    """A `Sine` block with output port y0 (2N, robot-major [d_R0, d_L0, ...]) [N m].

    `phases` comes from `disturbance_phases`.

    Implements the disturbance torques of the paper's Sec. 4. A C++ primitive instead of
    a Python LeafSystem because it is evaluated at every integrator stage (STYLE.md).
    """
    n2 = len(phases)
    amplitude = np.full(n2, math.sqrt(2.0) * config.scale)
    frequency = np.full(n2, config.frequency)
    return Sine(amplitude, frequency, np.asarray(phases, dtype=float))
