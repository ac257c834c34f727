"""A verb's process runs BLAS on one thread; importing the package changes nothing
(formation_drake/__init__.py; docs/performance.md, "One BLAS thread")."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import formation_drake

_PRINT = (
    "import sys; sys.orig_argv = {argv!r}; import formation_drake, os; "
    "print([os.environ.get(v) for v in formation_drake.BLAS_THREAD_VARIABLES])"
)


def _child(argv: list[str], **env: str) -> list:
    clean = {k: v for k, v in os.environ.items() if k not in formation_drake.BLAS_THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", _PRINT.format(argv=argv)],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return eval(out.stdout)  # noqa: S307 - our own child's list literal


@pytest.mark.parametrize(
    ("argv", "verb"),
    [
        (["python", "-m", "formation_drake.run", "triangle_curve"], True),
        (["python", "-X", "importtime", "-m", "formation_drake.sweep"], True),
        (["python", "-mformation_drake.compare"], True),
        (["python", "-m", "pytest", "tests"], False),
        (["python", "-c", "import formation_drake"], False),
        (["python", "my_study.py", "-m", "formation_drake.run"], False),
        (["/venv/bin/python", "/venv/bin/formation-drake", "run", "triangle_curve"], True),
        (["python"], False),
    ],
)
def test_started_as_verb(argv, verb):
    assert formation_drake._started_as_verb(argv) is verb


def test_a_verb_process_gets_one_blas_thread_unless_the_user_set_one():
    verb = ["python", "-m", "formation_drake.run", "triangle_curve"]
    assert _child(verb) == ["1", "1", "1"]
    assert _child(verb, OPENBLAS_NUM_THREADS="4") == ["4", "1", "1"]
    # A program that imports the package keeps numpy's own default.
    assert _child(["python", "my_study.py"]) == [None, None, None]
