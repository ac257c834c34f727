"""Record the built-in controllers' metrics as the reference for tests/test_builtin_metrics.py.

Run once from the code BEFORE a refactor that must not change numbers:

    python tests/data/record_builtin_metrics.py

It builds each scenario through the normal load + override path (`batch.RunSpec` and
`batch.prepare_scenario`), simulates triangle_line and triangle_curve for DURATION s
(past the ~5.3 s allocation phase, so tracking is covered) with each built-in controller,
and writes the flattened metrics (`batch.flatten_metrics`) to builtin_metrics.json.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

# (label, scenario, overrides): the two paper scenarios, and triangle_curve with every
# optional wiring of the builder on (sensor noise, actuation delay, torque limit).
CASES = (
    ("triangle_line", "triangle_line", ()),
    ("triangle_curve", "triangle_curve", ()),
    (
        "triangle_curve_env",
        "triangle_curve",
        (
            ("environment.sensor_noise", "[0.002, 0.002, 0.002, 0.01, 0.01]"),
            ("environment.actuation_delay", "true"),
            ("environment.torque_limit", "20"),
        ),
    ),
)
CONTROLLERS = ("fsmc", "smc", "smc_sat", "fagntsmc")
DURATION = 8.0
SEED = 0
OUT = Path(__file__).with_name("builtin_metrics.json")


def record() -> dict:
    """{case label: {controller: {flattened metric: value}}} of the current code."""
    from formation_drake.batch import RunSpec, flatten_metrics, prepare_scenario
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    out: dict = {}
    for label, scenario, overrides in CASES:
        for controller in CONTROLLERS:
            spec = RunSpec(scenario, overrides, SEED, controller, DURATION)
            result = simulate(build_diagram(prepare_scenario(spec)))
            out.setdefault(label, {})[controller] = flatten_metrics(result.metrics)
    return out


if __name__ == "__main__":
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=OUT.parent
    ).stdout.strip()
    data = {"commit": commit, "duration": DURATION, "seed": SEED, "metrics": record()}
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT} (recorded at {commit})")
    sys.exit(0)
