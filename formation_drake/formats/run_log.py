"""A run's log file, log.npz: written uncompressed and atomically, read as numpy reads it.

The format is numpy's .npz (a zip archive of one ``NAME.npy`` per array) with the members
stored, not deflated: ``numpy.load("RUN/log.npz")`` reads it, as it reads the deflated
log.npz of earlier releases, and `read_log` is that plus a clear error for a damaged
file. Why stored: docs/performance.md, "A run's outputs" (zlib took 8.9 s of CPU to
shrink a 30 s, 1000-robot log from 396 to 284 MB; stored it is written at the speed of
the disk's page cache, and every array is the same to the last bit, as with any
lossless codec).

Failure behaviour (docs/failures.md): the file is written under a temporary name beside
it and moved onto log.npz only when complete, so a full disk or an unwritable folder
leaves no log.npz that looks complete; a truncated or otherwise damaged log.npz is
reported by every reader as one `DamagedLogError` line naming the file.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from formation_drake import atomic_io
from formation_drake.errors import UserError

# The log file of a run folder (and of `<log_dir>/<run_id>/` of a study).
LOG_NAME = "log.npz"


class DamagedLogError(UserError):
    """A log.npz that cannot be read whole: truncated, overwritten or not a log."""


def write_log(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write `arrays` (name -> array) to `path` atomically as an uncompressed .npz.

    One stored ``NAME.npy`` member per array (numpy's `numpy.savez` layout, zip64 for
    members over 4 GiB), each written from the array in chunks, without a copy of the
    whole array. On any failure the temporary file is removed and `path` is untouched.

    Args:
        path: the log file to write (its folder is created).
        arrays: the logged signals, written in this order.
    """
    with atomic_io.atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    _write_npy(f, np.asanyarray(value))
    return Path(path)


def _write_npy(f, a: np.ndarray) -> None:
    """`a` as the bytes of `numpy.save`: a C-ordered array of plain numbers straight from
    its memory (numpy's own writer copies it in 16 MiB pieces first), else numpy's."""
    plain = a.flags.c_contiguous and not a.dtype.hasobject and a.dtype.fields is None
    if plain and a.dtype.isnative:
        try:
            header = np.lib.format.header_data_from_array_1_0(a)
            np.lib.format.write_array_header_1_0(f, header)
        except ValueError:  # a header too long for format 1.0: numpy picks its version
            pass
        else:
            f.write(memoryview(a.reshape(-1)).cast("B"))
            return
    np.lib.format.write_array(f, a, allow_pickle=True)


def read_log(path: str | os.PathLike, keys: tuple[str, ...] | None = None) -> dict:
    """The arrays of a log.npz (stored or deflated) as a dict, read whole.

    Args:
        path: a log.npz.
        keys: read only these arrays (all when None); a missing one is a
            `DamagedLogError` too, naming it.

    Raises:
        FileNotFoundError: no file at `path`.
        DamagedLogError: the file is truncated, damaged or not an .npz (one line).
    """
    path = Path(path)
    try:
        # Our own file object: numpy leaves its own open when the zip is damaged.
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            names = data.files if keys is None else keys
            missing = [k for k in names if k not in data.files]
            if missing:
                raise DamagedLogError(
                    f"{path}: the log has no {', '.join(missing)} (is it a log.npz of `run`?)"
                )
            return {k: data[k] for k in names}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, EOFError, ValueError, OSError) as e:
        detail = " ".join(str(e).split()) or type(e).__name__
        raise DamagedLogError(
            f"{path}: the log file is truncated or damaged ({detail}); run the scenario "
            "again to write it anew"
        ) from None
