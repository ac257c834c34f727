"""The console script ``formation-drake <verb> ...`` (pyproject.toml, [project.scripts]).

``formation-drake run triangle_curve`` is ``python -m formation_drake.run triangle_curve``:
the same verb module (formation_drake/cli/<verb>.py), the same options and exit statuses
(README, "The verbs").
"""

from __future__ import annotations

import importlib
import sys

from formation_drake.errors import exit_process

# The verbs, in the order `formation-drake --help` lists them.
VERBS = ("run", "compare", "sweep", "tune", "diagram", "fuzzy", "movie")

USAGE = "usage: formation-drake {" + ",".join(VERBS) + "} [options]  (formation-drake VERB --help)"


def main(argv: list[str] | None = None) -> int:
    """Run ``formation-drake VERB ARGS...``: the verb module's ``main(ARGS)``.

    Args:
        argv: the arguments after the program name (default: sys.argv[1:]).
    """
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if args else 2
    verb, rest = args[0], args[1:]
    if verb not in VERBS:
        print(f"error: unknown verb {verb!r}; one of: {', '.join(VERBS)}", file=sys.stderr)
        return 2
    return importlib.import_module(f"formation_drake.cli.{verb}").main(rest)


def console_script() -> None:
    """The entry point of ``formation-drake``: `main`, then exit with its status."""
    exit_process(main())
