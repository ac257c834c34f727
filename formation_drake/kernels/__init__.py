"""Compiled (numba) kernels of the blocks of Fig. 4/6: one module per block.

Each per-tick law is written once, here: the compiled kernel is the implementation and
its plain-Python form (`kernel.py_func`) is the readable reference that the tests and
`analysis.numpy_floor` run; tests/test_kernels.py holds each compiled kernel equal to it
to 1e-12. The Drake wrappers in `formation_drake.systems` call the
kernels once per block and tick, on numpy views of what Drake hands over.

Compilation (docs/performance.md):

* numba compiles each kernel once, for the explicit signatures below, and caches the
  machine code in a writable user folder: ``$NUMBA_CACHE_DIR`` if set, else
  ``$XDG_CACHE_HOME/formation_drake/numba`` (``~/.cache/formation_drake/numba``), else a
  folder in the system's temporary directory. The folder is set before numba is
  imported, so a package installed read-only still caches, and Dask workers (which
  inherit the environment, or compute the same default) reuse it.
* The first process after an install (or after a change of the kernels, numba or
  Python) says so once on stderr while it compiles; later processes load the cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

CACHE_ENV = "NUMBA_CACHE_DIR"


def default_cache_dir() -> Path:
    """The user folder of the compiled kernels when $NUMBA_CACHE_DIR is not set."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "formation_drake" / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return True
    except OSError:
        return False


def _fallback_cache_dir() -> Path:
    """The user cache folder if writable, else one in the system's temporary folder."""
    path = default_cache_dir()
    if not _writable(path):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        path = Path(tempfile.gettempdir()) / f"formation_drake-numba-{uid}"
    return path


def configure_cache() -> Path:
    """Choose the cache folder and export it as $NUMBA_CACHE_DIR (before numba loads).

    A $NUMBA_CACHE_DIR that cannot be written is replaced (numba would otherwise cache
    somewhere of its own choosing), and a warning names both folders.
    """
    given = os.environ.get(CACHE_ENV)
    if given and _writable(Path(given)):
        path = Path(given)
    else:
        path = _fallback_cache_dir()
        if given:
            print(
                f"warning: formation_drake: ${CACHE_ENV} ({given}) cannot be written; the "
                f"numba kernels are cached in {path} instead",
                file=sys.stderr,
            )
        os.environ[CACHE_ENV] = str(path)
    if "numba" in sys.modules:  # imported earlier by someone else: tell its config too
        from numba.core import config

        config.CACHE_DIR = str(path)
    return path


CACHE_DIR = configure_cache()


def _source_key() -> str:
    """A hash of what the compiled code depends on: the kernels' source, numba, Python."""
    import numba

    h = hashlib.sha1()
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.read_bytes())
    h.update(numba.__version__.encode())
    h.update(sys.version.encode())
    return h.hexdigest()[:16]


def _marker() -> Path:
    return CACHE_DIR / f"formation_drake-{_source_key()}.compiled"


_MARKER = _marker()
_FIRST = not _MARKER.exists()
if _FIRST:
    print(
        f"formation_drake: compiling the numba kernels once (a few seconds to a minute); "
        f"later runs load them from {CACHE_DIR}",
        file=sys.stderr,
        flush=True,
    )

# Importing the kernel modules compiles (or loads) every kernel for its signatures.
from formation_drake.kernels import (  # noqa: E402
    allocation,
    fuzzy_rules,
    plant,
    position_loop,
    safety_filter,
    speed_loops,
    virtual_leader,
)

if _FIRST:
    try:
        _MARKER.parent.mkdir(parents=True, exist_ok=True)
        _MARKER.write_text("numba kernels of formation_drake compiled into this folder\n")
    except OSError:
        pass

__all__ = [
    "CACHE_DIR",
    "allocation",
    "fuzzy_rules",
    "plant",
    "position_loop",
    "safety_filter",
    "speed_loops",
    "virtual_leader",
]
