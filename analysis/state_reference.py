"""Final states of reference runs, saved from one commit and checked against another.

    python -m analysis.state_reference save  [--out FILE]   # on the reference commit
    python -m analysis.state_reference check [--ref FILE]   # on the commit under test

The runs: triangle_curve and grid_300 for 30 s with fsmc (the benchmark cases),
and short runs with every other built-in controller, the Kanayama outer loop, the
two-input fuzzy rule base, the command filter, torque limits, the centre-of-mass offset,
sensor noise and the actuation delay, so that every compiled block is exercised against
the saved states. `check` prints the largest absolute difference of the
final state (5N values) and of the logged control signals per run and exits 1 if a state
differs by more than 1e-12.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_REF = Path(__file__).parent / "results" / "reference_states.npz"
TOLERANCE = 1e-12


def _set(**changes):
    """A function applying dotted-path `changes` (with "__" for ".") to a scenario."""

    def apply(s):
        for dotted, value in changes.items():
            obj = s
            *path, last = dotted.split("__")
            for name in path:
                obj = getattr(obj, name)
            setattr(obj, last, value() if callable(value) else value)

    return apply


def _with_params(name: str | None = None, **params):
    """A function giving the scenario's controller (`name`, default the scenario's) params.

    Keys use "__" for "." (``position__law``); a callable value is called (a fresh value).
    """

    def apply(s):
        from formation_drake.blocks import BlockSpec
        from formation_drake.configs import set_path, to_raw
        from formation_drake.scenario import apply_block_spec

        raw: dict = {}
        for dotted, value in params.items():
            value = value() if callable(value) else value
            set_path(raw, dotted.split("__"), to_raw(value))
        apply_block_spec(s, "controller", BlockSpec(name or s.controller.name, raw))

    return apply


def _both(*modifiers):
    def apply(s):
        for modify in modifiers:
            modify(s)

    return apply


def _runs() -> dict[str, tuple[str, float, object]]:
    """name -> (scenario, duration, modifier) of the reference runs."""
    from formation_drake.laws.fuzzy_rules import two_input_rule_base

    runs = {
        "triangle_curve_fsmc_30s": ("triangle_curve", 30.0, None),
        "grid_300_fsmc_30s": ("grid_300", 30.0, None),
    }
    for ctrl in ("smc", "smc_sat", "fagntsmc"):
        runs[f"triangle_curve_{ctrl}_5s"] = ("triangle_curve", 5.0, _with_params(ctrl))
    runs["triangle_curve_kanayama_5s"] = (
        "triangle_curve",
        5.0,
        _with_params(position__law="kanayama"),
    )
    runs["triangle_curve_fsmc_two_input_5s"] = (
        "triangle_curve",
        5.0,
        _with_params(fuzzy__rule_base=two_input_rule_base),
    )
    runs["triangle_curve_fagntsmc_limit_filter_com_5s"] = (
        "triangle_curve",
        5.0,
        _both(
            _with_params("fagntsmc", command_filter_hz=20.0),
            _set(environment__torque_limit=3.0, robot__com_offset=0.05),
        ),
    )
    runs["triangle_line_smc_sat_noise_delay_5s"] = (
        "triangle_line",
        5.0,
        _both(
            _with_params("smc_sat"),
            _set(
                environment__sensor_noise=[0.001, 0.001, 0.001, 0.01, 0.01],
                environment__actuation_delay=True,
            ),
        ),
    )
    runs["wedge_30_fsmc_3s"] = ("wedge_30", 3.0, None)
    return runs


def _run(scenario: str, duration: float, modify) -> dict[str, np.ndarray]:
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario, validate_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(scenario)
    # The references hold the paper-literal allocation (docs/allocation.md, "Padded
    # detours"), so that they check the loop, not the choice of detour.
    s.allocation.detour = "paper"
    if modify is not None:
        modify(s)
        validate_scenario(s)
    s.simulation.duration = duration
    result = simulate(build_diagram(s))
    logs = result.logs
    return {
        "final_state": logs["state"][-1].reshape(-1),
        "torque": logs["torque"][-1],
        "metrics_mean_ave_x": np.array(result.metrics.get("mean", {}).get("ave_x", np.nan)),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.state_reference`."""
    ap = argparse.ArgumentParser(prog="python -m analysis.state_reference")
    ap.add_argument("mode", choices=["save", "check"])
    ap.add_argument("--ref", "--out", dest="ref", type=Path, default=DEFAULT_REF)
    ap.add_argument("--only", nargs="*", help="names of runs to do (default: all)")
    args = ap.parse_args(argv)
    runs = _runs()
    names = args.only or list(runs)
    if args.mode == "save":
        data = {}
        for name in names:
            t0 = time.perf_counter()
            out = _run(*runs[name])
            print(f"{name}: {time.perf_counter() - t0:.1f} s", flush=True)
            for key, value in out.items():
                data[f"{name}/{key}"] = value
        args.ref.parent.mkdir(parents=True, exist_ok=True)
        np.savez(args.ref, **data)
        print(f"written {args.ref}")
        return 0
    ref = np.load(args.ref)
    worst = 0.0
    for name in names:
        if f"{name}/final_state" not in ref:
            print(f"{name}: not in {args.ref}")
            continue
        t0 = time.perf_counter()
        out = _run(*runs[name])
        d_state = float(np.max(np.abs(out["final_state"] - ref[f"{name}/final_state"])))
        d_torque = float(np.max(np.abs(out["torque"] - ref[f"{name}/torque"])))
        same_metric = np.array_equal(
            out["metrics_mean_ave_x"], ref[f"{name}/metrics_mean_ave_x"], equal_nan=True
        )
        worst = max(worst, d_state)
        print(
            f"{name}: state {d_state:.2e}, last torque {d_torque:.2e}, "
            f"mean ave_x identical: {bool(same_metric)} ({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )
    print(f"largest state difference {worst:.2e} (tolerance {TOLERANCE:g})")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())
