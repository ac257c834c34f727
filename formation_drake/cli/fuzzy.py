"""Plot the fuzzy switching-gain rule base (Eq. (16), Fig. 6): membership functions and surface.

    python -m formation_drake.fuzzy                       # the default rule base
    python -m formation_drake.fuzzy --scenario triangle_curve --out results/
    python -m formation_drake.fuzzy --rule-base my_rules.yaml
    python -m formation_drake.fuzzy --example two_input --dump-yaml > my_rules.yaml

Writes ``fuzzy_rule_base.png`` into --out (default runs/fuzzy-<source>-<UTC>/, like every
other verb) and prints its path.
"""

from __future__ import annotations

import argparse
import dataclasses
import textwrap
import typing
from pathlib import Path

from formation_drake.errors import ArgumentParser, UserError, cli_entry, help_epilog
from formation_drake.laws.fuzzy_rules import (
    FuzzyGainConfig,
    disturbance_bounds,
    two_input_rule_base,
    validate_config,
)

FIGURE_NAME = "fuzzy_rule_base.png"
EXAMPLES = ("default", "two_input")


def example_config(name: str) -> FuzzyGainConfig:
    """A built-in configuration: "default" (1 input, 5 rules) or "two_input" (15 rules)."""
    if name == "default":
        return FuzzyGainConfig()
    if name == "two_input":
        return FuzzyGainConfig(rule_base=two_input_rule_base())
    raise UserError(f"--example: unknown example {name!r} (known: {', '.join(EXAMPLES)})")


def _check_schema(data: object, schema: type, path: str) -> None:
    """Reject unknown keys and wrong types with the dotted path of the field."""
    where = path or "top level"
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            raise UserError(f"{where}: expected a mapping of fields, got {data!r}")
        hints = typing.get_type_hints(schema)
        for key, value in data.items():
            if key not in hints:
                known = ", ".join(hints)
                raise UserError(f"{where}: unknown field {key!r} (known: {known})")
            _check_schema(value, hints[key], f"{path}.{key}" if path else str(key))
        return
    origin = typing.get_origin(schema)
    if origin is list:
        if not isinstance(data, list):
            raise UserError(f"{where}: expected a list, got {data!r}")
        (item,) = typing.get_args(schema)
        for i, value in enumerate(data):
            _check_schema(value, item, f"{path}[{i}]")
        return
    ok = {
        float: isinstance(data, int | float) and not isinstance(data, bool),
        int: isinstance(data, int) and not isinstance(data, bool),
        str: isinstance(data, str),
        bool: isinstance(data, bool),
    }.get(schema, True)
    if not ok:
        raise UserError(f"{where}: expected {schema.__name__}, got {data!r}")


def load_fuzzy_config_file(path: str | Path) -> FuzzyGainConfig:
    """Load and validate a FuzzyGainConfig YAML file; errors name the file and field."""
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    from formation_drake.formats.yaml_numbers import load_yaml

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--rule-base: no such file {str(path)!r}")
    text = path.read_text()
    try:
        raw = load_yaml(text)
    except yaml.YAMLError as e:
        raise UserError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
    try:
        _check_schema(raw if raw is not None else {}, FuzzyGainConfig, "")
        config = yaml_load_typed(schema=FuzzyGainConfig, data=text if raw is not None else "{}")
        validate_config(config, prefix="")
    except UserError as e:
        raise UserError(f"{path}: {e}") from None
    except (RuntimeError, ValueError, TypeError) as e:
        raise UserError(f"{path}: {e}") from None
    return config


def scenario_config(name_or_path: str) -> tuple[FuzzyGainConfig, tuple[float, float]]:
    """A scenario's fuzzy gain config (fsmc's ``controller.params.fuzzy``) and its bounds."""
    try:
        from formation_drake.scenario import load_scenario
    except ImportError as e:  # pragma: no cover - only while scenario.py is being written
        raise UserError(f"--scenario: scenarios are not available ({e})") from None
    scenario = load_scenario(name_or_path)
    p = scenario.robot
    # The paper's |d_R + d_L| <= 2 and |d_R - d_L| <= 2 N m, times the scenario's scale.
    peak = 2.0 * scenario.disturbance.scale
    bounds = disturbance_bounds(
        p.mass, p.inertia, p.wheel_inertia, p.wheel_radius, p.half_wheelbase, peak, peak
    )
    from formation_drake.laws.fuzzy_rules import FuzzyGainConfig as _Config
    from formation_drake.scenario import block_settings

    config = getattr(block_settings(scenario, "controller"), "fuzzy", None)
    if not isinstance(config, _Config):
        raise UserError(
            f"--scenario: its controller {scenario.controller.name!r} has no fuzzy gain "
            "(controller.params.fuzzy of fsmc)"
        )
    return config, bounds


def surfaces_out_dir(args: argparse.Namespace) -> Path:
    """runs/fuzzy-<source>-<UTC>/, like run, compare, sweep and diagram."""
    from formation_drake import atomic_io

    source = args.scenario or args.rule_base or args.example or "default"
    return atomic_io.default_out_dir("fuzzy", Path(source).stem)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `fuzzy` (README "The verbs")."""
    parser = ArgumentParser(
        prog="python -m formation_drake.fuzzy",
        description=textwrap.fill(
            "Plot the fuzzy rule base that schedules the switching gain q(t) of the "
            "linear (middle) and angular (inner) sliding-mode speed loops (Eq. (16), "
            "Fig. 6 of the paper): the membership functions of the inputs |s| (and "
            "s s') and of the output, and the control surface q_v(|s_v|), q_w(|s_w|) "
            f"in physical units. Writes {FIGURE_NAME} into --out and prints its path.",
            88,
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=help_epilog(
            textwrap.fill(
                "Without --scenario, --rule-base or --example the default rule base is "
                "drawn (docs/fuzzy_gain.md). A rule-base file is a FuzzyGainConfig in YAML "
                "(keys rule_base, linear, angular; fsmc's 'controller.params.fuzzy' in a "
                "scenario); --dump-yaml prints one to start from.",
                88,
            )
        ),
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--scenario",
        metavar="S",
        help="a shipped scenario name or a scenario YAML file: plot fsmc's "
        "controller.params.fuzzy",
    )
    source.add_argument(
        "--rule-base",
        metavar="FILE",
        help="a YAML file holding a FuzzyGainConfig (rule_base, linear, angular)",
    )
    source.add_argument(
        "--example",
        choices=EXAMPLES,
        help="a built-in rule base: default (|s|, 5 rules) or two_input (|s|, s s'; 15 rules)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="folder for the figure (default runs/fuzzy-<scenario, file or example>-<UTC>)",
    )
    parser.add_argument(
        "--dump-yaml",
        action="store_true",
        help="print the configuration as YAML (a template for --rule-base) instead of plotting",
    )
    return parser


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.fuzzy`."""
    args = build_parser().parse_args(argv)
    # Reference lines of the plot: the paper's robot and disturbance (docs/equations.md "Plant"),
    # or the scenario's.
    bounds = disturbance_bounds(20.0, 0.162, 0.1, 0.1, 0.135)
    if args.scenario:
        config, bounds = scenario_config(args.scenario)
    elif args.rule_base:
        config = load_fuzzy_config_file(args.rule_base)
    else:
        config = example_config(args.example or "default")
        validate_config(config, prefix="")
    if args.dump_yaml:
        from pydrake.common.yaml import yaml_dump_typed

        print(yaml_dump_typed(config), end="")
        return 0
    from formation_drake.report.fuzzy_surfaces import plot_rule_base

    out = Path(args.out) if args.out else surfaces_out_dir(args)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out: {str(out)!r} is not a folder")
    path = plot_rule_base(config, out / FIGURE_NAME, disturbance_bounds=bounds)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
