"""The command-line options the verbs share (README "The verbs").

Each verb builds its parser from `verb_parser` and the groups here, so that an option
that `run`, `compare` and `sweep` all take (the scenario, ``--duration``, ``--out``,
``--set``, the Dask options of a study) reads and behaves the same in each.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from formation_drake.errors import ArgumentParser

SCENARIO_HELP = "shipped scenario name (e.g. triangle_curve) or YAML path"


def verb_parser(verb: str, description: str, epilog: str) -> argparse.ArgumentParser:
    """The parser of ``python -m formation_drake.<verb>`` with its examples as epilog."""
    return ArgumentParser(
        prog=f"python -m formation_drake.{verb}",
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def add_scenario(p: argparse.ArgumentParser) -> None:
    """The positional scenario: a shipped name or a YAML path."""
    p.add_argument("scenario", help=SCENARIO_HELP)


def add_duration(p: argparse.ArgumentParser) -> None:
    """``--duration``: simulated seconds instead of the scenario's."""
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")


def add_out(p: argparse.ArgumentParser, default: str) -> None:
    """``--out``: the output folder; `default` says what is used without it."""
    p.add_argument("--out", type=Path, help=f"output folder (default {default})")


def add_set(p: argparse.ArgumentParser, note: str = "repeatable") -> None:
    """``--set KEY=VALUE`` (repeatable): a scenario field by dotted path."""
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a scenario field by dotted path ({note})",
    )


def add_dask(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler``: where a study's runs execute."""
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local Dask cluster (default: one per core); "
        "0 = run serially in this process",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler (tcp://host:8786) instead of a local cluster",
    )


def add_study_flags(p: argparse.ArgumentParser) -> None:
    """The flags of a study: identical seeds, the progress bar, failed runs' status."""
    p.add_argument(
        "--allow-identical-seeds",
        action="store_true",
        help="run even if the randomization section leaves every seed the same run",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--allow-failures",
        action="store_true",
        help="exit 0 even when runs failed: crashed, diverged or failed their verdict "
        "(by default exit status 3, after every result is written; docs/failures.md)",
    )


def study_execution(args: argparse.Namespace) -> dict:
    """`batch.run_many`'s keywords from the options of `add_dask` and `add_study_flags`."""
    return {"scheduler": args.scheduler, "workers": args.workers, "progress": not args.no_progress}
