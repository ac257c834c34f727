"""`python -m formation_drake.diagram SCENARIO...`: the Drake diagram as Graphviz DOT and SVG.

    python -m formation_drake.diagram triangle_curve                  # runs/diagram-...
    python -m formation_drake.diagram triangle_curve --style drake    # Drake's own view
    python -m formation_drake.diagram triangle_curve triangle_line --every-controller \
        --out diagrams/                                               # the shipped ones
"""

import argparse
import copy
import sys
import textwrap
from pathlib import Path

from formation_drake.errors import ArgumentParser, UserError, cli_entry, help_epilog
from formation_drake.registry import (
    CONTROLLER_HELP,
    PLANT_HELP,
    add_safety_filter_argument,
    builtin_names,
)
from formation_drake.report.diagram_render import STYLES


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `diagram` (README "The verbs")."""
    p = ArgumentParser(
        prog="python -m formation_drake.diagram",
        description=textwrap.fill(
            "Write the scenario's Drake diagram as <scenario>-<controller>.dot and, "
            "with Graphviz installed, .svg. The default `paper` style is computed from the "
            "built Diagram and reads like the paper's Fig. 4 (three closed loops) and Fig. 6 "
            "(fuzzy sliding-mode structure): allocation and virtual leader, outer position "
            "loop, speed loops with the gain scheduler, torque mix, plant and disturbance, "
            "one row each from top to bottom, with the measured state fed back up the "
            "right-hand side and the log sinks left out. `--style drake` writes Drake's own "
            "GetGraphvizString output.",
            88,
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=help_epilog(
            "example: python -m formation_drake.diagram triangle_curve triangle_line "
            "--every-controller --out diagrams/  (regenerates the committed diagrams)"
        ),
    )
    p.add_argument("scenario", nargs="+", help="shipped scenario name(s) or YAML path(s)")
    who = p.add_mutually_exclusive_group()
    who.add_argument(
        "--controller",
        metavar="BLOCK",
        help=CONTROLLER_HELP.format(names=", ".join(builtin_names("controller"))),
    )
    who.add_argument(
        "--every-controller",
        action="store_true",
        help="one diagram per built-in controller (fsmc, smc, smc_sat, fagntsmc; not the "
        "policy block)",
    )
    p.add_argument(
        "--plant", metavar="BLOCK", help=PLANT_HELP.format(names=", ".join(builtin_names("plant")))
    )
    add_safety_filter_argument(p)
    p.add_argument(
        "--style",
        choices=STYLES,
        default="paper",
        help="paper (default): Fig. 4/6 layout; drake: Drake's GetGraphvizString",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default runs/diagram-<scenario>-<UTC>)",
    )
    p.add_argument(
        "--stem",
        default=None,
        help="file name stem (default: <scenario>-<controller>; one diagram only)",
    )
    return p


def diagram_out_dir(scenario: str) -> Path:
    """runs/diagram-<scenario>-<UTC>/, like run, compare and sweep."""
    from formation_drake import atomic_io

    return atomic_io.default_out_dir("diagram", Path(scenario).stem)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.diagram`."""
    args = build_parser().parse_args(argv)
    from formation_drake.blocks import BlockSpec
    from formation_drake.builder import build_diagram
    from formation_drake.registry import (
        parse_block_spec,
        resolve_option,
        safety_filter_overrides,
    )
    from formation_drake.report.diagram_render import write_diagram
    from formation_drake.scenario import apply_block_spec, apply_override, load_scenario

    given = parse_block_spec(args.controller, "--controller") if args.controller else None
    if given is not None:
        resolve_option("--controller", "controller", given.name)
    if args.plant:
        resolve_option("--plant", "plant", args.plant)
    filters = safety_filter_overrides(args.safety_filter)
    scenarios = [load_scenario(name) for name in args.scenario]
    for s in scenarios:
        for key, value in filters:
            apply_override(s, key, value)
    jobs = []
    for s in scenarios:
        if args.every_controller:
            # The policy block has no controller to draw until a callable is named.
            names = [n for n in builtin_names("controller") if n != "policy"]
            specs = [BlockSpec(name) for name in names]
        else:
            specs = [given or BlockSpec(s.controller.name)]
        for spec in specs:
            one = copy.deepcopy(s)
            try:
                apply_block_spec(one, "controller", spec)
            except UserError as e:
                raise UserError(f"--controller: {e}") from None
            jobs.append((one, spec.label))
    if args.stem and len(jobs) > 1:
        raise UserError(f"--stem: one stem for {len(jobs)} diagrams; drop --stem")
    out = args.out or diagram_out_dir(args.scenario[0])
    if out.exists() and not out.is_dir():
        raise UserError(f"--out: {str(out)!r} is not a folder")
    for s, label in jobs:
        built = build_diagram(s, plant=args.plant, with_loggers=False)
        stem = args.stem or f"{s.name}-{label or built.controller_name}"
        for path in write_diagram(
            built.diagram, out, stem=stem, style=args.style, num_robots=built.num_robots
        ):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
