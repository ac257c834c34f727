"""One meaning of "seed" for run, compare and sweep: the `randomization` scenario section.

Seed k of a study is realisation k of the factors the scenario's `randomization` section
names (docs/comparison.md, "What a seed changes"):

* ``start_jitter``: std [m, m, rad] of a Gaussian perturbation of every start pose;
* ``disturbance_phase``: one uniform phase per robot added to its wheel disturbances;
* ``sensor_noise``: the sensor-noise sequence (if environment.sensor_noise > 0) comes
  from the seed (else every seed sees generator seed 0's sequence).

`seeded` is what compare, sweep and ``run --seed k`` do to a scenario: set the seed and
apply the section. A run without a seed (``run SCENARIO``) is the nominal scenario unless
the file sets ``randomization.enabled: true``. Every random draw happens in
`builder.build_diagram` (start jitter, then phases, from ``numpy.random.default_rng``)
and in `simulate.simulate` (the Drake generator of the sensor noise), independently of
the controller, so seed k is the same experiment for every controller.

Pure functions of a `Scenario`; no Drake here.
"""

from __future__ import annotations

import copy

import numpy as np

from formation_drake.scenario import Scenario

# The generator seed of the sensor noise where the seed does not choose it.
FIXED_NOISE_SEED = 0


def seeded(s: Scenario, seed: int) -> Scenario:
    """A copy of `s` as realisation `seed` of its randomization section (compare's seed k)."""
    out = copy.deepcopy(s)
    out.simulation.seed = int(seed)
    out.randomization.enabled = True
    return out


def start_jitter(s: Scenario) -> np.ndarray:
    """(3,) std of the start-pose perturbation that this run draws [m, m, rad]."""
    r = s.randomization
    if not r.enabled:
        return np.zeros(3)
    return np.asarray(r.start_jitter, dtype=float)


def random_phase(s: Scenario) -> bool:
    """Whether this run adds a seeded phase per robot to the disturbance."""
    return bool(s.randomization.enabled and s.randomization.disturbance_phase)


def noise_seed(s: Scenario) -> int:
    """The seed of the Drake generator behind the sensor noise of this run."""
    r = s.randomization
    return int(s.simulation.seed) if r.enabled and r.sensor_noise else FIXED_NOISE_SEED


def seed_effects(s: Scenario) -> list[str]:
    """What a different seed changes in a seeded run of `s`; empty: the seeds are identical.

    A factor counts only where it has an effect: a phase needs a disturbance
    (disturbance.scale > 0), a noise sequence needs noise (environment.sensor_noise > 0).
    """
    r = s.randomization
    out = []
    if any(v > 0 for v in r.start_jitter):
        out.append(f"start poses (jitter std {_list(r.start_jitter)} m, m, rad)")
    if r.disturbance_phase and s.disturbance.scale > 0:
        out.append("disturbance phase per robot")
    if r.sensor_noise and any(v > 0 for v in s.environment.sensor_noise):
        out.append("sensor-noise sequence")
    return out


def identical_seeds_reason(s: Scenario) -> str:
    """Why the seeds of a study of `s` would give identical runs (the fields to change)."""
    r = s.randomization
    parts = [f"randomization.start_jitter is {_list(r.start_jitter)}"]
    if not r.disturbance_phase:
        parts.append("randomization.disturbance_phase is false")
    elif s.disturbance.scale == 0:
        parts.append("disturbance.scale is 0")
    if not any(v > 0 for v in s.environment.sensor_noise):
        parts.append("environment.sensor_noise is all 0")
    elif not r.sensor_noise:
        parts.append("randomization.sensor_noise is false")
    return ", ".join(parts)


def describe(s: Scenario) -> str:
    """One line: what the seed changes in this run (for settings lists and pages)."""
    if not s.randomization.enabled:
        return "none (nominal run: start poses as given, the paper's disturbance phases)"
    effects = seed_effects(s)
    return ", ".join(effects) if effects else "nothing (every seed is the same run)"


def _list(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def check_seeds_differ(s: Scenario, num_seeds: int, allow: bool, where: str = "") -> str:
    """UserError if `num_seeds` >= 2 seeded runs of `s` would be identical, unless `allow`.

    Returns the warning line to print when `allow` lets such a study run ("" otherwise).

    Args:
        s: the scenario of the study (overrides applied).
        num_seeds: how many seeds the study runs.
        allow: ``--allow-identical-seeds`` was given.
        where: names the grid point, for sweep ("" for compare).
    """
    from formation_drake.errors import UserError

    if num_seeds < 2 or seed_effects(s):
        return ""
    point = f" at {where}" if where else ""
    text = (
        f"--seeds: the {num_seeds} seeds{point} would be {num_seeds} identical runs: "
        f"{identical_seeds_reason(s)}"
    )
    if not allow:
        raise UserError(
            text + "; set a randomization field (docs/comparison.md) or pass "
            "--allow-identical-seeds"
        )
    return f"warning: {text} (--allow-identical-seeds)"
