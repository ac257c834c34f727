"""What every run of a study shares: the --set overrides and the actual environment.

compare, sweep's seeds and tune build the overrides of their runs here, so that seed k
of every study is the same experiment (docs/comparison.md).
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Sequence

from formation_drake.batch.run_spec import scenario_field_paths
from formation_drake.blocks import BlockSpec
from formation_drake.errors import UserError
from formation_drake.formats.yaml_numbers import load_yaml
from formation_drake.registry import config_type
from formation_drake.scenario import moved_field_message, resolve_scenario_path

# --actual-environment (the paper's Table 3), each unless the scenario file or --set sets
# it; the reasons and the torque measurements behind the values are in docs/comparison.md.
ACTUAL_ENVIRONMENT: tuple[tuple[str, str], ...] = (
    # std of [x, y, theta, v, w]: motion-capture-grade pose, encoder-grade speeds.
    ("environment.sensor_noise", "[0.0005, 0.0005, 0.001, 0.005, 0.005]"),
    ("environment.actuation_delay", "true"),
    # N m per wheel: twice the largest steady need (about 15 N m, smc with this noise),
    # far below the transients (about 400 N m); 20 N m kept robots saturated for seconds.
    ("environment.torque_limit", "30.0"),
    # A backward difference of a noisy command would ask for 100-300 N m of pure noise;
    # set for every controller whose config has the field (the built-ins).
    ("controller.params.command_filter_hz", "10.0"),
)


def scenario_file_keys(scenario: str) -> set[str]:
    """Dotted keys the scenario's YAML file sets explicitly (``initial.jitter``, ...)."""
    raw = load_yaml(resolve_scenario_path(scenario).read_text()) or {}
    keys: set[str] = set()

    def walk(node: object, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                path = f"{prefix}{k}"
                keys.add(path)
                walk(v, f"{path}.")

    walk(raw, "")
    return keys


def parse_sets(items: Sequence[str]) -> list[tuple[str, str]]:
    """``["a.b=1"]`` -> [("a.b", "1")]; UserError on bad syntax, unknown or reserved keys."""
    fields = scenario_field_paths()
    out: list[tuple[str, str]] = []
    for item in items:
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key or not value:
            raise UserError(f"--set: expected KEY=VALUE, got {item!r}")
        block_param = key.startswith(("controller.params.", "plant.params."))
        if moved_field_message(key):
            raise UserError(f"--set: {moved_field_message(key)}")
        if key not in fields and not block_param:
            close = difflib.get_close_matches(key, fields, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise UserError(f"--set: {key}: unknown scenario field{hint}")
        if key == "simulation.seed":
            raise UserError("--set: simulation.seed: the seeds are set by --seeds/--first-seed")
        if key in ("controller.name", "controller.params"):
            raise UserError(
                f"--set: {key}: the controllers (and their params) are set by --controllers"
            )
        if key == "randomization.enabled":
            raise UserError(
                "--set: randomization.enabled: every seed of a study applies the "
                "randomization; set its factors (randomization.start_jitter, ...) instead"
            )
        out.append((key, value))
    return out


def comparison_overrides(
    scenario: str, sets: Sequence[tuple[str, str]] = (), actual_environment: bool = False
) -> tuple[tuple[str, str], ...]:
    """The overrides of every run: the actual environment (if asked), then --set.

    An actual-environment value is left out where the scenario file or --set gives the
    key itself. What the seeds randomize is the scenario's `randomization` section.
    """
    given = scenario_file_keys(scenario) | {k for k, _ in sets}
    defaults = list(ACTUAL_ENVIRONMENT) if actual_environment else []
    return tuple([(k, v) for k, v in defaults if k not in given] + list(sets))


def item_overrides(
    controller: str | BlockSpec, overrides: tuple[tuple[str, str], ...]
) -> tuple[tuple[str, str], ...]:
    """`overrides` for one item: an actual-environment ``controller.params`` setting only
    where the block's config has the field."""
    env = {k for k, _ in ACTUAL_ENVIRONMENT if k.startswith("controller.params.")}
    if not any(k in env for k, _ in overrides):
        return tuple(overrides)
    name = controller.name if isinstance(controller, BlockSpec) else controller
    fields = {f.name for f in dataclasses.fields(config_type("controller", name))}
    return tuple((k, v) for k, v in overrides if k not in env or k.split(".")[2] in fields)
