"""Atomic file output: a run never leaves a half-written file that looks complete.

Why and where it matters: docs/failures.md and docs/equations.md, "Failure behaviour".
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success move it onto `path` atomically.

    On an exception (or Ctrl-C) the temporary file is removed and `path` is untouched.
    `suffix` keeps the extension for writers that infer the format from it (matplotlib).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix or target.suffix, dir=target.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are for reading
        os.replace(tmp, target)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and not e.filename and e.errno is not None:
            # Name the file the user asked for, not the hidden temporary (or nothing).
            raise OSError(e.errno, e.strerror or str(e), str(target)) from e
        raise


def default_out_dir(*parts: str) -> Path:
    """runs/<part>-<part>-...-<UTC time>/: where a verb writes when --out is not given."""
    import datetime as dt

    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("runs") / "-".join((*parts, stamp))


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, obj: object) -> Path:
    """Write `obj` as indented JSON to `path` atomically (NaN written as null)."""
    return write_text(path, json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n")


# zlib level of log.npz: level 1 writes it in half the time of numpy's savez_compressed
# (level 6) and within 0.5 % of its size (the logs are noisy floats; docs/performance.md).
NPZ_COMPRESSLEVEL = 1


def write_npz(
    path: str | os.PathLike, arrays: dict, compresslevel: int = NPZ_COMPRESSLEVEL
) -> Path:
    """Write `arrays` (name -> array) to `path` atomically as a compressed .npz.

    The same file format as `numpy.savez_compressed` (one deflated `NAME.npy` member per
    array, read by `numpy.load`), at zlib level `compresslevel` (numpy's is 6).
    """
    import zipfile

    import numpy as np

    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=True)
    return Path(path)


def _clean(obj: object) -> object:
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
