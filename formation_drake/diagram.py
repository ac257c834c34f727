"""`python -m formation_drake.diagram SCENARIO`: the Drake diagram as Graphviz DOT and SVG."""

import argparse
import sys
from pathlib import Path

from formation_drake.errors import ArgumentParser, cli_entry


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `diagram` (SPEC section 1)."""
    p = ArgumentParser(
        prog="python -m formation_drake.diagram",
        description="Write the scenario's Drake diagram (Fig. 4 three closed loops, Fig. 6 "
        "fuzzy sliding-mode structure) as diagram.dot and, with Graphviz installed, "
        "diagram.svg.",
        epilog="example: python -m formation_drake.diagram triangle_curve --controller smc "
        "--out diagrams/",
    )
    p.add_argument("scenario", help="shipped scenario name or YAML path")
    p.add_argument(
        "--controller",
        metavar="BLOCK",
        help="controller block: fsmc | smc | smc_sat | fagntsmc, an entry point name, "
        "package.module:factory or path/to/file.py[:factory] (default: scenario's)",
    )
    p.add_argument(
        "--plant",
        metavar="BLOCK",
        help="plant block: wheeled (the paper's robots) or a name/path as for --controller "
        "(default: scenario's)",
    )
    p.add_argument("--out", type=Path, default=Path("."), help="output folder (default: .)")
    p.add_argument(
        "--stem", default=None, help="file name stem (default: <scenario>-<controller>)"
    )
    return p


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.diagram`."""
    args = build_parser().parse_args(argv)
    from formation_drake.builder import build_diagram
    from formation_drake.registry import resolve_option
    from formation_drake.report.diagram_render import write_diagram
    from formation_drake.scenario import load_scenario

    s = load_scenario(args.scenario)
    if args.controller:
        resolve_option("--controller", "controller", args.controller)
    if args.plant:
        resolve_option("--plant", "plant", args.plant)
    built = build_diagram(s, controller=args.controller, plant=args.plant, with_loggers=False)
    stem = args.stem or f"{s.name}-{built.controller_name}"
    for path in write_diagram(built.diagram, args.out, stem=stem):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
