"""formation_drake: formation control of differential-drive robots on Drake.

Implements "Formation Control Algorithm for Multiple Mobile Robots Based on Fuzzy
Mathematics": target-point allocation, a virtual leader, the three closed-loop fuzzy
sliding-mode controller, the wheeled robot plant, comparison controllers and metrics.

The public plant interface is importable from the top level:
``formation_drake.WheeledRobotPlant(num_robots, params)`` and
``formation_drake.RobotParams``. They are loaded lazily so that the pure numerical modules
(``formation_drake.allocation``, ``formation_drake.laws``) do not import Drake.

A verb's process (``python -m formation_drake.<verb>``, ``formation-drake <verb>``) runs
numpy's and scipy's BLAS on one thread unless the environment says otherwise: the
product's matrices are small,
and each library's OpenBLAS pool otherwise spins up threads that cost 0.2-0.3 s of CPU
per process and nothing else (docs/performance.md, "One BLAS thread"). Dask's workers
do the same by default. Importing the package from your own program changes nothing.
"""

import os as _os
import sys as _sys

__all__ = ["RobotParams", "WheeledRobotPlant"]

# The variables that size the BLAS / OpenMP thread pools numpy and scipy start.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _started_as_verb(argv: list[str]) -> bool:
    """Whether the interpreter's command line `argv` is ``python -m formation_drake.X`` or
    the console script ``formation-drake X``."""
    args = iter(argv[1:])
    for arg in args:
        if arg == "-m":
            return next(args, "").startswith("formation_drake.")
        if arg.startswith("-m"):
            return arg[2:].startswith("formation_drake.")
        if arg in ("-X", "-W"):  # options with a separate argument
            next(args, None)
        elif arg == "-c":
            return False
        elif not arg.startswith("-"):  # a script: the console script formation-drake
            return _os.path.basename(arg) == "formation-drake"
    return False


if "numpy" not in _sys.modules and _started_as_verb(list(getattr(_sys, "orig_argv", []))):
    for _name in BLAS_THREAD_VARIABLES:
        _os.environ.setdefault(_name, "1")


def __getattr__(name: str) -> object:
    if name == "RobotParams":
        from formation_drake.laws.plant import RobotParams

        return RobotParams
    if name == "WheeledRobotPlant":
        from formation_drake.systems.wheeled_robot_plant import WheeledRobotPlant

        return WheeledRobotPlant
    raise AttributeError(f"module 'formation_drake' has no attribute {name!r}")
