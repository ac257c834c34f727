"""log.npz (formation_drake/formats/run_log.py): stored, every array to the last bit, old logs
still read, and a damaged file reported as one line by every reader."""

from __future__ import annotations

import errno
import zipfile
from pathlib import Path

import numpy as np
import pytest

from formation_drake.atomic_io import write_npz
from formation_drake.formats.run_log import DamagedLogError, read_log, write_log


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    return {
        "t": np.arange(0.0, 1.0, 0.01),
        "state": rng.normal(size=(100, 7, 5)),
        "reference": rng.normal(size=(100, 7, 5)) * 1e-300,  # subnormal-ish tails
        "t_control": np.linspace(0.0, 1.0, 201),
        "torque": np.where(rng.random((201, 14)) < 0.1, np.nan, rng.normal(size=(201, 14))),
        "q_v": -np.zeros((201, 7)),  # negative zeros keep their sign bit
        "index": np.arange(7, dtype=np.int64),
        "leader": np.asfortranarray(rng.normal(size=(100, 3))),  # not C-ordered
    }


def _bits(a: np.ndarray) -> tuple:
    return a.dtype.str, a.shape, np.ascontiguousarray(a).tobytes()


def test_every_array_reads_back_to_the_last_bit_from_stored_members(tmp_path: Path) -> None:
    arrays = _arrays()
    path = write_log(tmp_path / "log.npz", arrays)
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
    assert [i.filename for i in infos] == [f"{k}.npy" for k in arrays]  # in order
    assert {i.compress_type for i in infos} == {zipfile.ZIP_STORED}
    back = read_log(path)
    assert list(back) == list(arrays)
    for k, a in arrays.items():
        assert _bits(back[k]) == _bits(a), k
    with np.load(path) as data:  # a user's one line reads it too
        assert _bits(data["state"]) == _bits(arrays["state"])
    assert read_log(path, ("t", "index")).keys() == {"t", "index"}


def test_a_deflated_log_of_an_earlier_release_still_reads(tmp_path: Path) -> None:
    arrays = _arrays()
    old = write_npz(tmp_path / "old.npz", arrays)  # the earlier zlib-1 writer
    np.savez_compressed(tmp_path / "older.npz", **arrays)  # and numpy's own
    for path in (old, tmp_path / "older.npz"):
        back = read_log(path)
        assert all(_bits(back[k]) == _bits(a) for k, a in arrays.items())


def test_a_full_disk_leaves_neither_the_log_nor_a_temporary(tmp_path: Path, monkeypatch) -> None:
    from formation_drake.formats import run_log

    calls = []

    def full_after_one(f, a):
        calls.append(1)
        if len(calls) > 1:  # the first array is written, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_npy(f, a)

    write_npy = run_log._write_npy
    monkeypatch.setattr(run_log, "_write_npy", full_after_one)
    with pytest.raises(OSError, match="No space left") as e:
        write_log(tmp_path / "log.npz", _arrays())
    assert e.value.filename == str(tmp_path / "log.npz")  # the name the user knows
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("keep", [0, 10, 0.5, -22])
def test_a_truncated_log_is_one_line_naming_the_file(tmp_path: Path, keep: float) -> None:
    path = write_log(tmp_path / "log.npz", _arrays())
    data = path.read_bytes()
    cut = int(len(data) * keep) if isinstance(keep, float) else keep % len(data)
    path.write_bytes(data[:cut])
    with pytest.raises(DamagedLogError) as e:
        read_log(path)
    line = str(e.value)
    assert line.startswith(f"{path}: the log file is truncated or damaged (")
    assert "\n" not in line


def test_a_log_without_the_arrays_asked_for_names_them(tmp_path: Path) -> None:
    path = write_log(tmp_path / "log.npz", {"t": np.zeros(2)})
    with pytest.raises(DamagedLogError, match=r"the log has no state, leader \(is it a log"):
        read_log(path, ("t", "state", "leader"))


def test_the_movie_of_a_truncated_log_is_one_error_line(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from formation_drake.cli.movie import main
    from formation_drake.report import movie_render as movie

    monkeypatch.setattr(movie, "ffmpeg_exe", lambda: "ffmpeg")  # fails before ffmpeg runs
    path = write_log(tmp_path / "log.npz", _arrays())
    path.write_bytes(path.read_bytes()[:1000])
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        f"error: {path}: the log file is truncated or damaged (File is not a zip file); "
        "run the scenario again to write it anew"
    ]


def test_compare_leaves_a_truncated_log_out_of_its_figures_with_a_warning(
    tmp_path: Path, capsys
) -> None:
    from formation_drake.batch import RunSpec
    from formation_drake.cli.compare import load_logs, seed_logs

    specs = [RunSpec("triangle_line", (), 0, c, 1.0) for c in ("fsmc", "smc")]
    for spec in specs:
        write_log(tmp_path / spec.run_id / "log.npz", _arrays())
    bad = tmp_path / specs[1].run_id / "log.npz"
    bad.write_bytes(bad.read_bytes()[:-30])
    rows = [{"status": "ok", "controller": s.controller, "init_time": 0.5} for s in specs]
    logs, start = seed_logs(specs, rows, tmp_path, 0)
    assert list(logs) == ["fsmc"] and start == 0.5
    assert capsys.readouterr().err.startswith(f"warning: {bad}: the log file is truncated")
    with pytest.raises(DamagedLogError):
        load_logs(tmp_path, specs[1].run_id)
    assert load_logs(tmp_path, "missing") is None


def test_each_member_holds_the_bytes_numpy_save_writes(tmp_path: Path) -> None:
    arrays = {**_arrays(), "sliced": _arrays()["state"][:, :3, 1], "empty": np.zeros((0, 4))}
    ours = write_log(tmp_path / "log.npz", arrays)
    np.savez(tmp_path / "numpy.npz", **arrays)  # numpy's own stored npz
    with zipfile.ZipFile(ours) as a, zipfile.ZipFile(tmp_path / "numpy.npz") as b:
        for name in arrays:
            assert a.read(f"{name}.npy") == b.read(f"{name}.npy"), name
