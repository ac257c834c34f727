"""The built-in controllers give the metrics recorded before the block-contract refactor.

tests/data/builtin_metrics.json was written by tests/data/record_builtin_metrics.py at
main 5875e65, before the builder composed blocks. Each case is built through the normal
load + override path (`batch.RunSpec`, `batch.prepare_scenario`), so a later issue that
changes a default on purpose pins the old behaviour here with a scenario override instead
of re-recording. Compared with np.testing.assert_allclose(rtol=1e-9, atol=1e-12): the
refactor itself reproduces the values exactly (checked when it landed), the tolerance
leaves room for compiled kernels that differ by ~1e-13; every printed digit is held.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation_drake.batch import RunSpec, flatten_metrics, prepare_scenario
from formation_drake.builder import build_diagram
from formation_drake.simulate import simulate

DATA = json.loads((Path(__file__).parent / "data" / "builtin_metrics.json").read_text())
# The values are recorded with the paper-literal allocation (the default pads the Eq. (2)
# detours, docs/allocation.md), pinned here. A batch seed applies the scenario's
# randomization section (start jitter, random phases); the values are those of the
# nominal runs, so the section's factors are switched off here (the sensor noise keeps
# generator seed 0).
PAPER_DETOUR = (
    ("allocation.detour", "paper"),
    ("randomization.start_jitter", "[0, 0, 0]"),
    ("randomization.disturbance_phase", "false"),
)
CASES = {
    "triangle_line": ("triangle_line", PAPER_DETOUR),
    "triangle_curve": ("triangle_curve", PAPER_DETOUR),
    "triangle_curve_env": (
        "triangle_curve",
        (
            *PAPER_DETOUR,
            ("environment.sensor_noise", "[0.002, 0.002, 0.002, 0.01, 0.01]"),
            ("environment.actuation_delay", "true"),
            ("environment.torque_limit", "20"),
        ),
    ),
}


# The optional wiring (noise, delay, torque limit) is the same for every speed-loops block;
# fsmc (fuzzy scheduler) and fagntsmc (anti-windup under the limit) cover it.
RUNS = [(case, c) for case in CASES for c in ("fsmc", "smc", "smc_sat", "fagntsmc")]
RUNS = [(case, c) for case, c in RUNS if case != "triangle_curve_env" or c in ("fsmc", "fagntsmc")]


@pytest.mark.parametrize("case, controller", RUNS)
def test_builtin_metrics_unchanged(case: str, controller: str) -> None:
    scenario, overrides = CASES[case]
    spec = RunSpec(scenario, overrides, DATA["seed"], controller, DATA["duration"])
    result = simulate(build_diagram(prepare_scenario(spec)))
    # The groups recorded; the "safety" group (docs/safety.md) is not among them.
    got = {k: v for k, v in flatten_metrics(result.metrics).items() if not k.startswith("safety.")}
    want = DATA["metrics"][case][controller]
    assert sorted(got) == sorted(want)
    keys = sorted(want)
    np.testing.assert_allclose(
        [got[k] for k in keys], [want[k] for k in keys], rtol=1e-9, atol=1e-12
    )
