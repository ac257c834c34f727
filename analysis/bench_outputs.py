"""What a run costs after its simulation: the log formats, and each stage's CPU and memory.

    python -m analysis.bench_outputs formats [--scenario wedge_1000] [--duration 30]
                                             [--log RUN/log.npz] [--out FILE]
    python -m analysis.bench_outputs stages [--sizes 3 300 1000] [--duration 30]
                                            [--code DIR] [--out FILE]

1. ``formats``: one run's logs (simulated here, or read from ``--log``) written in each
   candidate format of docs/performance.md "A run's outputs": npz deflated at zlib level
   1 (the earlier log.npz), npz stored (today's), zstd level 1 and lz4 (one compressed
   ``.npy`` per array), HDF5 (h5py; uncompressed and lzf) and Zarr (its default zstd
   codec). For each: CPU and wall time of the write (into the page cache, as a run
   writes), the size, the CPU of reading every array back, and whether every array reads
   back bit for bit. A candidate whose library is not installed is listed as such.
2. ``stages``: for each N (triangle_curve, grid_300, wedge_1000), a fresh child process
   runs `run SCENARIO --no-meshcat --no-wait` stage by stage, as `run` does, with the
   figure workers off so that each figure's CPU is its own: build, simulate (Drake's
   AdvanceTo), metrics, logs (log.npz), each figure, the diagram and the page; CPU of
   each stage and the process's peak resident memory after each, the raw bytes of the
   log and the ratio of everything after the simulation to the simulation. ``--code
   DIR`` measures another checkout of the package the same way (before/after).

Writes JSON atomically to analysis/results/outputs_benchmark.json (``stages``) or
log_formats_benchmark.json (``formats``), with the machine and its load averages.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.bench_simulation import machine_info

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "analysis" / "results"
SCENARIOS = {3: "triangle_curve", 300: "grid_300", 1000: "wedge_1000"}


# ---------------------------------------------------------------- formats


def _npy_compressed(folder: Path, arrays: dict, open_writer) -> None:
    folder.mkdir()
    for name, a in arrays.items():
        with open(folder / f"{name}.npy.c", "wb") as raw, open_writer(raw) as f:
            np.lib.format.write_array(f, np.asanyarray(a))


def _read_npy_compressed(folder: Path, open_reader) -> dict:
    out = {}
    for p in sorted(folder.iterdir()):
        with open(p, "rb") as raw, open_reader(raw) as f:
            out[p.name.removesuffix(".npy.c")] = np.lib.format.read_array(f)
    return out


def _candidates() -> dict:
    """name -> (write(path, arrays), read(path) -> dict) or a reason it is missing."""
    from formation_drake.atomic_io import write_npz
    from formation_drake.formats.run_log import read_log, write_log

    out: dict = {
        "npz deflate (zlib 1)": (lambda p, a: write_npz(p, a, compresslevel=1), read_log),
        "npz stored": (write_log, read_log),
    }
    try:
        import zstandard

        def zw(raw):
            return zstandard.ZstdCompressor(level=1).stream_writer(raw, closefd=False)

        def zr(raw):
            return zstandard.ZstdDecompressor().stream_reader(raw, closefd=False)

        out["zstd 1 (zstandard, .npy per array)"] = (
            lambda p, a: _npy_compressed(p, a, zw),
            lambda p: _read_npy_compressed(p, zr),
        )
    except ImportError:
        out["zstd 1 (zstandard, .npy per array)"] = "zstandard not installed"
    try:
        import lz4.frame

        out["lz4 (lz4.frame, .npy per array)"] = (
            lambda p, a: _npy_compressed(p, a, lambda raw: lz4.frame.open(raw, "wb")),
            lambda p: _read_npy_compressed(p, lambda raw: lz4.frame.open(raw, "rb")),
        )
    except ImportError:
        out["lz4 (lz4.frame, .npy per array)"] = "lz4 not installed"
    try:
        import h5py

        def h5_write(path: Path, arrays: dict, compression=None) -> None:
            with h5py.File(path, "w") as f:
                for name, a in arrays.items():
                    f.create_dataset(name, data=a, compression=compression)

        def h5_read(path: Path) -> dict:
            with h5py.File(path, "r") as f:
                return {k: f[k][...] for k in f}

        out["HDF5 (h5py, uncompressed)"] = (h5_write, h5_read)
        out["HDF5 (h5py, lzf)"] = (lambda p, a: h5_write(p, a, "lzf"), h5_read)
    except ImportError:
        out["HDF5 (h5py)"] = "h5py not installed"
    try:
        import zarr

        def zarr_write(path: Path, arrays: dict) -> None:
            group = zarr.open_group(str(path), mode="w")
            for name, a in arrays.items():
                group.create_array(name, data=np.asarray(a))

        def zarr_read(path: Path) -> dict:
            group = zarr.open_group(str(path), mode="r")
            return {k: group[k][...] for k in group.array_keys()}

        out["Zarr (v3, default zstd codec)"] = (zarr_write, zarr_read)
    except ImportError:
        out["Zarr"] = "zarr not installed"
    return out


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def _same(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(
        np.asarray(a[k]).dtype == np.asarray(b[k]).dtype
        and np.asarray(a[k]).shape == np.asarray(b[k]).shape
        and np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes()
        for k in a
    )


def _run_logs(scenario: str, duration: float) -> dict:
    """The logs a run writes (with "errors"), simulated here."""
    from formation_drake.builder import build_diagram
    from formation_drake.cli.run import build_parser, prepare_scenario
    from formation_drake.simulate import simulate

    s = prepare_scenario(build_parser().parse_args([scenario, "--duration", str(duration)]))
    return simulate(build_diagram(s)).logs


def formats(scenario: str, duration: float, log: Path | None, rounds: int) -> dict:
    """Write, size and read-back of every candidate format on one run's logs."""
    from formation_drake.formats.run_log import read_log

    arrays = read_log(log) if log is not None else _run_logs(scenario, duration)
    raw = sum(np.asarray(a).nbytes for a in arrays.values())
    rows = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as tmp:
        for name, how in _candidates().items():
            if isinstance(how, str):
                rows.append({"format": name, "missing": how})
                continue
            write, read = how
            best: dict = {}
            for k in range(rounds):
                path = Path(tmp) / f"log{k}"
                c0, w0 = time.process_time(), time.perf_counter()
                write(path, arrays)
                c1, w1 = time.process_time(), time.perf_counter()
                back = read(path)
                c2 = time.process_time()
                row = {
                    "write_cpu_s": c1 - c0,
                    "write_wall_s": w1 - w0,
                    "read_cpu_s": c2 - c1,
                    "size_mb": _size(path) / 1e6,
                    "bit_identical": _same(arrays, back),
                }
                del back
                if not best or row["write_cpu_s"] < best["write_cpu_s"]:
                    best = row
                shutil.rmtree(path) if path.is_dir() else path.unlink()
            rows.append({"format": name, **best})
            print(
                f"{name:40s} write {best['write_cpu_s']:6.2f} s CPU ({best['write_wall_s']:.2f} s "
                f"wall), {best['size_mb']:7.1f} MB, read {best['read_cpu_s']:5.2f} s CPU, "
                f"identical {best['bit_identical']}",
                flush=True,
            )
    return {"raw_mb": raw / 1e6, "arrays": len(arrays), "rounds": rounds, "formats": rows}


# ---------------------------------------------------------------- stages


def _child_stages(scenario: str, duration: float, out_dir: str) -> dict:
    """In a fresh process: `run`'s stages one by one, CPU and peak RSS after each."""
    import resource

    os.environ["FORMATION_DRAKE_FIGURE_WORKERS"] = "0"
    cpu: dict[str, float] = {}
    rss: dict[str, float] = {}

    def peak_mb() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    def timed(module, name: str, label: str):
        f = getattr(module, name)

        def wrapper(*a, **k):
            c = time.process_time()
            try:
                return f(*a, **k)
            finally:
                cpu[label] = cpu.get(label, 0.0) + time.process_time() - c
                rss[label] = peak_mb()

        setattr(module, name, wrapper)

    c0 = time.process_time()
    from formation_drake import pipeline
    from formation_drake import simulate as sim_module
    from formation_drake.cli.run import build_parser, prepare_scenario
    from formation_drake.report import run_outputs

    cpu["imports"] = time.process_time() - c0
    rss["imports"] = peak_mb()
    for module, name, label in (
        (pipeline, "build_diagram", "build"),
        (sim_module, "collect_logs", "collect logs"),
        (sim_module, "compute_run_metrics", "metrics"),
        (sim_module, "safety_metrics", "metrics"),
        (sim_module, "nearest_neighbours", "metrics"),
        (sim_module, "tracking_errors", "metrics"),
        (pipeline, "save_logs", "logs (log.npz)"),
        (run_outputs, "_trajectory_figure", "figure: trajectory"),
        (run_outputs, "_velocity_figure", "figure: velocity errors"),
        (run_outputs, "write_gain_figure", "figure: fuzzy gain"),
        (run_outputs, "write_diagram", "diagram"),
        (run_outputs, "write_run_page", "page"),
    ):
        if hasattr(module, name):
            timed(module, name, label)
    args = build_parser().parse_args([scenario, "--duration", str(duration)])
    s = prepare_scenario(args)
    run = pipeline.start_run(s, Path(out_dir), meshcat=False, quiet=True)
    c = time.process_time()
    result = pipeline.simulate_run(run)
    whole_sim = time.process_time() - c
    after_sim = sum(cpu.get(k, 0.0) for k in ("collect logs", "metrics"))
    cpu["simulate (AdvanceTo)"] = whole_sim - after_sim
    rss_before_logs = rss.get("metrics", peak_mb())
    c = time.process_time()
    pipeline.save_results(run)
    run_outputs.render_outputs(run)
    cpu["outputs (save_results + render_outputs)"] = time.process_time() - c
    raw = sum(np.asarray(a).nbytes for a in result.logs.values())
    if "errors" not in result.logs:  # an older checkout adds them in save_logs
        raw += result.logs["state"].nbytes
    after = (
        cpu.get("collect logs", 0.0)
        + cpu.get("metrics", 0.0)
        + cpu["outputs (save_results + render_outputs)"]
    )
    return {
        "scenario": scenario,
        "num_robots": result.num_robots,
        "duration_s": duration,
        "cpu_s": cpu,
        "peak_rss_mb_after": rss,
        "peak_rss_mb": peak_mb(),
        "peak_rss_mb_before_logs": rss_before_logs,
        "rss_mb_after_build": rss.get("build"),
        "log_raw_mb": raw / 2**20,
        "after_simulation_cpu_s": after,
        "after_over_simulation": after / cpu["simulate (AdvanceTo)"],
        "peak_over_log_raw": peak_mb() / (raw / 2**20),
        "peak_above_build_over_log_raw": (peak_mb() - (rss.get("build") or 0.0)) / (raw / 2**20),
    }


def stages(n: int, duration: float, code: Path) -> dict:
    """`_child_stages` for the N-robot scenario in a fresh child importing `code`."""
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{code}{os.pathsep}{ROOT}"
    with tempfile.TemporaryDirectory() as tmp:
        prog = (
            "import json; from analysis.bench_outputs import _child_stages; "
            f"r = _child_stages({SCENARIOS[n]!r}, {duration!r}, {tmp!r}); "
            "print('JSON' + json.dumps(r))"
        )
        if code != ROOT:  # the other checkout may lack _child_stages: load this file's
            prog = (
                "import importlib.util, json, sys; "
                f"spec = importlib.util.spec_from_file_location('bench', {str(__file__)!r}); "
                "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); "
                f"r = m._child_stages({SCENARIOS[n]!r}, {duration!r}, {tmp!r}); "
                "print('JSON' + json.dumps(r))"
            )
        load = [round(v, 2) for v in os.getloadavg()]
        out = subprocess.run(
            [sys.executable, "-c", prog], env=env, capture_output=True, text=True, cwd=code
        )
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("JSON"))
    row = json.loads(line[4:])
    row["load_average_at_start"] = load
    row["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    row["code"] = str(code)
    return row


def _print_stages(row: dict) -> None:
    print(
        f"N = {row['num_robots']} ({row['scenario']}, {row['duration_s']:g} s, code "
        f"{row['code']}, load {row['load_average_at_start']}):"
    )
    for k, v in row["cpu_s"].items():
        peak = row["peak_rss_mb_after"].get(k)
        shown = f"peak RSS {peak:7.0f} MB" if peak is not None else ""
        print(f"  {k:42s} {v:7.2f} s CPU  {shown}")
    print(
        f"  after the simulation {row['after_simulation_cpu_s']:.2f} s CPU = "
        f"{row['after_over_simulation']:.2f} x the simulation; peak RSS "
        f"{row['peak_rss_mb']:.0f} MB = {row['peak_over_log_raw']:.2f} x the log's raw "
        f"{row['log_raw_mb']:.0f} MB ({row['peak_above_build_over_log_raw']:.2f} x above "
        f"the {row['rss_mb_after_build']:.0f} MB after the build)",
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse the options, run the part asked for, write the JSON."""
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="part", required=True)
    f = sub.add_parser("formats", help="write/read/size of the candidate log formats")
    f.add_argument("--scenario", default="wedge_1000")
    f.add_argument("--duration", type=float, default=30.0)
    f.add_argument("--log", type=Path, help="measure this log.npz instead of simulating")
    f.add_argument("--rounds", type=int, default=2, help="the fastest write of these")
    f.add_argument("--out", type=Path, default=RESULTS / "log_formats_benchmark.json")
    g = sub.add_parser("stages", help="CPU and peak RSS of each stage of `run`")
    g.add_argument("--sizes", type=int, nargs="+", default=[3, 300, 1000])
    g.add_argument("--duration", type=float, default=30.0)
    g.add_argument("--code", type=Path, nargs="+", default=[ROOT], help="checkouts to time")
    g.add_argument("--out", type=Path, default=RESULTS / "outputs_benchmark.json")
    args = ap.parse_args(argv)
    report: dict = {"machine": machine_info()}
    if args.part == "formats":
        report["formats"] = formats(args.scenario, args.duration, args.log, args.rounds)
    else:
        rows = []
        for n in args.sizes:
            for code in args.code:
                row = stages(n, args.duration, Path(code).resolve())
                _print_stages(row)
                rows.append(row)
        report["stages"] = rows
    report["machine"]["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    write_json(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
