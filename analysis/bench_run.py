"""What a user waits for: the whole `run --no-meshcat` process, and the kernels' start-up.

    python -m analysis.bench_run [--scenario triangle_curve] [--repeat 2] [--cold]
                                 [--out FILE]

1. The whole process `python -m formation_drake.run SCENARIO --no-meshcat` (fresh
   interpreter, warm kernel cache): wall and CPU time of the process (with its figure
   workers), the simulation's own wall time (`wall_time` in its metrics.json), and the
   difference, the time the process spends on everything else. Each repeat runs it
   twice, alternating: with the figures drawn in forked workers
   (FORMATION_DRAKE_FIGURE_WORKERS=1, whatever the load) and with =0 (one after another
   in the process).
2. Where that time goes: the same run in a child process with timers around the imports
   and each step (build, simulate, logs, metrics, log.npz, each figure, diagram, page),
   with the figure workers off so that each figure's time is seen.
3. The output stage alone (`pipeline.save_results`, `render_outputs`: log.npz, metrics,
   three figures, diagram, page) on one simulated result, with the figure workers on
   and off in alternation, `--rounds` times each after one untimed round: wall, and CPU
   of the process plus its reaped workers.
4. With `--cold`: importing the kernels with an empty numba cache (what the first run
   after an install pays) and again with the filled cache.
5. With `--cost`: what a run costs beyond its simulation, in CPU: the whole process
   `run SCENARIO --no-meshcat --no-wait` (interpreter start, imports, figure workers
   included) minus the CPU of its simulation stage, timed inside the process; `--code
   DIR` measures another checkout of the package the same way (before/after).

Writes JSON atomically to analysis/results/run_benchmark.json.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from analysis.bench_simulation import add_machine_options, machine_info, wait_for_quiet

DEFAULT_OUT = Path(__file__).parent / "results" / "run_benchmark.json"
ROOT = Path(__file__).resolve().parents[1]

# The steps of a run timed in the child: (module, function).
STEPS = (
    ("formation_drake.pipeline", "build_diagram"),
    ("formation_drake.pipeline", "simulate"),
    ("formation_drake.simulate", "collect_logs"),
    ("formation_drake.simulate", "compute_run_metrics"),
    ("formation_drake.pipeline", "save_logs"),
    ("formation_drake.report.run_outputs", "plot_trajectory"),
    ("formation_drake.report.run_outputs", "plot_velocity_errors"),
    ("formation_drake.report.run_outputs", "write_gain_figure"),
    ("formation_drake.report.run_outputs", "write_diagram"),
    ("formation_drake.report.run_outputs", "write_run_page"),
    ("formation_drake.report.run_outputs", "render_outputs"),
)
WORKERS_OFF = {"FORMATION_DRAKE_FIGURE_WORKERS": "0"}
WORKERS_ON = {"FORMATION_DRAKE_FIGURE_WORKERS": "1"}  # whatever the load


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _timed_child(
    args: list[str], env: dict | None = None, cwd: Path = ROOT
) -> tuple[float, float, str]:
    """(wall, CPU of the child, stdout) of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    out = subprocess.run(
        args, env=env or _env(), capture_output=True, text=True, check=True, cwd=cwd
    )
    wall = time.perf_counter() - w0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, out.stdout


def whole_process(scenario: str, workers: bool = True) -> dict:
    """Wall and CPU time of one `run --no-meshcat` process and of its simulation.

    CPU includes the figure workers (reaped children count in RUSAGE_CHILDREN).
    """
    env = {**_env(), **(WORKERS_ON if workers else WORKERS_OFF)}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "formation_drake.run", scenario, "--no-meshcat"]
        wall, cpu, _ = _timed_child([*cmd, "--out", tmp], env)
        sim = json.loads((Path(tmp) / "metrics.json").read_text())["wall_time"]
    return {
        "figure_workers": workers,
        "process_wall_s": wall,
        "process_cpu_s": cpu,
        "simulation_wall_s": sim,
        "process_minus_simulation_wall_s": wall - sim,
    }


def _child_breakdown(scenario: str, out_dir: str) -> dict:
    """In a fresh process: time the imports and every step of STEPS (wall, CPU)."""
    import importlib

    times: dict[str, list[float]] = {}
    c0, w0 = time.process_time(), time.perf_counter()
    import formation_drake.cli.run as run

    times["import formation_drake.cli.run"] = [time.perf_counter() - w0, time.process_time() - c0]
    c1, w1 = time.process_time(), time.perf_counter()
    importlib.import_module("formation_drake.report.run_outputs")
    times["import run_outputs (the report)"] = [
        time.perf_counter() - w1,
        time.process_time() - c1,
    ]
    for module_name, name in STEPS:
        module = importlib.import_module(module_name)
        f = getattr(module, name)

        def timed(*a, _f=f, _name=name, **k):
            w, c = time.perf_counter(), time.process_time()
            try:
                return _f(*a, **k)
            finally:
                t = times.setdefault(_name, [0.0, 0.0])
                t[0] += time.perf_counter() - w
                t[1] += time.process_time() - c

        setattr(module, name, timed)
    run.main([scenario, "--no-meshcat", "--out", out_dir])
    times["whole (after interpreter start)"] = [
        time.perf_counter() - w0,
        time.process_time() - c0,
    ]
    return {k: {"wall_s": v[0], "cpu_s": v[1]} for k, v in times.items()}


def breakdown(scenario: str) -> dict:
    """The step timings of `_child_breakdown`, measured in a fresh child process."""
    with tempfile.TemporaryDirectory() as tmp:
        code = (
            "import json, sys; from analysis.bench_run import _child_breakdown; "
            f"r = _child_breakdown({scenario!r}, {tmp!r}); print('JSON' + json.dumps(r))"
        )
        _, _, out = _timed_child([sys.executable, "-c", code], {**_env(), **WORKERS_OFF})
    line = next(ln for ln in out.splitlines() if ln.startswith("JSON"))
    return json.loads(line[4:])


def _child_outputs(scenario: str, out_dir: str, rounds: int) -> dict:
    """In a fresh process: simulate once, then time `write_outputs` with the workers on
    and off in alternation, after one untimed round (matplotlib imported, caches warm)."""
    from formation_drake.builder import build_diagram
    from formation_drake.cli.run import build_parser, scenario_from_args
    from formation_drake.pipeline import Run, save_results
    from formation_drake.report.run_outputs import render_outputs
    from formation_drake.simulate import simulate

    s = scenario_from_args(build_parser().parse_args([scenario]))
    built = build_diagram(s)
    result = simulate(built)

    def write_outputs(out_dir: Path) -> None:
        out_dir.mkdir(parents=True)
        run = Run(s, out_dir, built, quiet=True, result=result)
        save_results(run)
        render_outputs(run)

    # One untimed round first: the figure stage imports matplotlib once per process, and
    # whichever mode came first would pay for it.
    os.environ.update(WORKERS_OFF)
    write_outputs(Path(out_dir) / "warm")
    times: dict[str, list[dict]] = {"on": [], "off": []}
    for k in range(rounds):
        for mode in ("on", "off"):
            os.environ.update(WORKERS_OFF if mode == "off" else WORKERS_ON)
            c0 = time.process_time()
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            w0 = time.perf_counter()
            write_outputs(Path(out_dir) / f"{mode}{k}")
            wall = time.perf_counter() - w0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            workers = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            own = time.process_time() - c0
            times[mode].append({"wall_s": wall, "cpu_s": own + workers, "workers_cpu_s": workers})
    return times


def outputs_ab(scenario: str, rounds: int) -> dict:
    """`_child_outputs` in a fresh child process."""
    with tempfile.TemporaryDirectory() as tmp:
        code = (
            "import json; from analysis.bench_run import _child_outputs; "
            f"r = _child_outputs({scenario!r}, {tmp!r}, {rounds}); print('JSON' + json.dumps(r))"
        )
        _, _, out = _timed_child([sys.executable, "-c", code])
    line = next(ln for ln in out.splitlines() if ln.startswith("JSON"))
    return json.loads(line[4:])


def kernel_start() -> dict:
    """Importing the kernels with an empty cache (compiling) and then with the cache."""
    code = [sys.executable, "-c", "import formation_drake.kernels"]
    numba_only = _timed_child([sys.executable, "-c", "import numba"])
    with tempfile.TemporaryDirectory() as tmp:
        env = {**_env(), "NUMBA_CACHE_DIR": tmp}
        cold = _timed_child(code, env)
        warm = _timed_child(code, env)
    return {
        "import_numba": {"wall_s": numba_only[0], "cpu_s": numba_only[1]},
        "cold_compile": {"wall_s": cold[0], "cpu_s": cold[1]},
        "warm_cache": {"wall_s": warm[0], "cpu_s": warm[1]},
    }


# Run in the child: time the simulation stage (pipeline.simulate_run, or the older
# run_outputs.simulate), then run the verb as `python -m formation_drake.run` would. The
# child shows the package the verb's command line (sys.orig_argv), so that it starts as a
# verb's process does (one BLAS thread, formation_drake/__init__.py).
_COST_CHILD = """
import sys, time
out = sys.argv[1]
sys.orig_argv = [sys.executable, "-m", "formation_drake.run", *sys.argv[2:]]
try:
    import formation_drake.pipeline as stage
    name = "simulate_run"
except ImportError:
    import formation_drake.report.run_outputs as stage
    name = "simulate"
inner = getattr(stage, name)
def timed(*a, **k):
    c = time.process_time()
    try:
        return inner(*a, **k)
    finally:
        import formation_drake
        open(out, "w").write(repr((time.process_time() - c, formation_drake.__file__)))
setattr(stage, name, timed)
from formation_drake.cli.run import main
raise SystemExit(main(sys.argv[2:]))
"""


def run_cost(scenario: str, code: Path | None = None) -> dict:
    """CPU of one whole `run --no-meshcat --no-wait` process and of its simulation stage.

    Args:
        scenario: the scenario to run.
        code: the folder that holds the formation_drake to measure (default: this one).
    """
    env = _env()
    if code is not None:
        env["PYTHONPATH"] = str(code) + os.pathsep + env["PYTHONPATH"]
    with tempfile.TemporaryDirectory() as tmp:
        sim_file = Path(tmp) / "sim_cpu"
        args = [scenario, "--no-meshcat", "--no-wait", "--out", str(Path(tmp) / "run")]
        # Started in the empty temporary folder: `python -c` puts its working folder
        # first on sys.path, and in ROOT that would import ROOT's package whatever
        # PYTHONPATH says.
        cmd = [sys.executable, "-c", _COST_CHILD, str(sim_file), *args]
        wall, cpu, _ = _timed_child(cmd, env, cwd=Path(tmp))
        sim_cpu, loaded = ast.literal_eval(sim_file.read_text())
    expected = Path(code or ROOT).resolve()
    if not Path(loaded).resolve().is_relative_to(expected):
        raise SystemExit(
            f"bench_run --cost: the child imported {loaded}, not the package in {expected}"
        )
    return {
        "code": str(code or ROOT),
        "process_wall_s": wall,
        "process_cpu_s": cpu,
        "simulation_cpu_s": sim_cpu,
        "process_minus_simulation_cpu_s": cpu - sim_cpu,
        "load_average": [round(v, 2) for v in os.getloadavg()],
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.bench_run`."""
    from formation_drake.atomic_io import write_json

    ap = argparse.ArgumentParser(prog="python -m analysis.bench_run", description=__doc__)
    ap.add_argument("--scenario", default="triangle_curve")
    ap.add_argument("--repeat", type=int, default=2, help="whole-process runs")
    ap.add_argument("--rounds", type=int, default=3, help="output-stage rounds per mode")
    ap.add_argument("--cold", action="store_true", help="also time a cold kernel compile")
    ap.add_argument(
        "--cost",
        action="store_true",
        help="only measure the run's CPU beyond its simulation (item 5), --repeat times",
    )
    ap.add_argument(
        "--code",
        type=Path,
        action="append",
        default=[],
        help="with --cost: also measure the package in this folder (repeatable)",
    )
    add_machine_options(ap, DEFAULT_OUT)
    args = ap.parse_args(argv)
    wait_for_quiet(args.max_wait)
    out: dict = {"machine": machine_info(), "scenario": args.scenario}
    if args.cost:
        codes = [*args.code, None]
        rows = [run_cost(args.scenario, code) for _ in range(args.repeat) for code in codes]
        out["run_cost"] = rows
        for r in rows:
            print(
                f"{r['code']}: process {r['process_cpu_s']:.2f} s CPU, simulation "
                f"{r['simulation_cpu_s']:.2f} s CPU, the rest "
                f"{r['process_minus_simulation_cpu_s']:.2f} s CPU (load {r['load_average']})"
            )
        write_json(args.out, out)
        print(f"written {args.out}")
        return 0
    if args.cold:
        out["kernel_start"] = ks = kernel_start()
        for key, v in ks.items():
            print(f"{key:>14}: {v['wall_s']:6.2f} s wall, {v['cpu_s']:6.2f} s CPU")
    out["load_average_before"] = [round(v, 2) for v in os.getloadavg()]
    runs = [
        whole_process(args.scenario, workers)
        for _ in range(args.repeat)
        for workers in (True, False)
    ]
    out["whole_process"] = runs
    for r in runs:
        print(
            f"run --no-meshcat, figure workers {'on ' if r['figure_workers'] else 'off'}: "
            f"process {r['process_wall_s']:.2f} s wall "
            f"({r['process_cpu_s']:.2f} s CPU), simulation {r['simulation_wall_s']:.2f} s, "
            f"everything else {r['process_minus_simulation_wall_s']:.2f} s"
        )
    out["breakdown"] = bd = breakdown(args.scenario)
    for key, v in bd.items():
        print(f"  {key:<48} {v['wall_s']:6.2f} s wall {v['cpu_s']:6.2f} s CPU")
    out["outputs"] = ab = outputs_ab(args.scenario, args.rounds)
    for mode, rows in ab.items():
        for r in rows:
            print(
                f"  write_outputs, figure workers {mode:<3}: {r['wall_s']:5.2f} s wall "
                f"{r['cpu_s']:5.2f} s CPU (of which workers {r['workers_cpu_s']:.2f})"
            )
    out["load_average_after"] = [round(v, 2) for v in os.getloadavg()]
    write_json(args.out, out)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
