"""Benchmark of the fuzzy switching gain q(t) (Eq. (16)): exact inference vs lookup table.

    python -m analysis.bench_fuzzy [--out analysis/results/fuzzy_benchmark.json]

Times, for K = 6, 600 and 2000 sliding variables (2N = 600 is both loops of 300 robots),
the exact vectorized Mamdani inference (`mamdani_infer`), the generic table read
(`switching_gain`: normalise, table, map) and the fast path the Drake system calls every
control period (`FuzzyGainSchedule`), for the default 1-input and the example 2-input
rule base. Prints a table in microseconds per call and writes JSON atomically.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from formation_drake.laws.fuzzy_rules import (
    FuzzyGainConfig,
    FuzzyGainSchedule,
    build_gain_table,
    mamdani_infer,
    normalise_inputs,
    switching_gain,
    two_input_rule_base,
)

SIZES = (6, 600, 2000)
DEFAULT_OUT = Path(__file__).parent / "results" / "fuzzy_benchmark.json"


def time_call(fn: Callable[[], object], budget: float = 0.04, repeats: int = 25) -> float:
    """Best-of-`repeats` mean time of one call [us], each repeat lasting about `budget` s.

    Many short repeats and the minimum: robust to other processes sharing the machine.
    """
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    number = max(1, int(budget / once))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best * 1e6


def bench_rule_base(cfg: FuzzyGainConfig, sizes: tuple[int, ...], rng) -> dict:
    """Timings of one rule base (linear channel) for each K in `sizes`."""
    rb, ch = cfg.rule_base, cfg.linear
    two = len(rb.inputs) == 2
    t0 = time.perf_counter()
    table = build_gain_table(rb)
    build_s = time.perf_counter() - t0
    schedule = FuzzyGainSchedule(ch, table)
    entry = {"table_shape": list(table.values.shape), "table_build_s": build_s, "sizes": {}}
    for k in sizes:
        s = rng.normal(0.0, ch.s_scale, k)
        sdot = rng.normal(0.0, ch.sdot_scale, k) if two else None
        x = normalise_inputs(rb, ch, s, sdot)
        row = {
            "exact_mamdani_infer_us": time_call(lambda x=x: mamdani_infer(rb, x)),
            "table_switching_gain_us": time_call(
                lambda s=s, sd=sdot: switching_gain(ch, table, s, sd)
            ),
            "table_schedule_us": time_call(lambda s=s, sd=sdot: schedule(s, sd)),
        }
        row["speedup_exact_over_schedule"] = (
            row["exact_mamdani_infer_us"] / row["table_schedule_us"]
        )
        entry["sizes"][str(k)] = row
    return entry


def run(sizes: tuple[int, ...] = SIZES, seed: int = 0) -> dict:
    """All timings, with the platform they were measured on."""
    rng = np.random.default_rng(seed)
    configs = {
        "default_1_input": FuzzyGainConfig(),
        "two_input": FuzzyGainConfig(rule_base=two_input_rule_base()),
    }
    return {
        "units": "microseconds per call (best of 25 repeats of the mean over ~40 ms)",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "rule_bases": {name: bench_rule_base(c, sizes, rng) for name, c in configs.items()},
    }


def write_json_atomic(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = parser.parse_args(argv)
    results = run()
    print(
        f"{'rule base':<16} {'K':>5} {'exact [us]':>12} {'switching_gain':>15} "
        f"{'schedule [us]':>14} {'speedup':>8}"
    )
    for name, entry in results["rule_bases"].items():
        for k, row in entry["sizes"].items():
            print(
                f"{name:<16} {k:>5} {row['exact_mamdani_infer_us']:>12.1f} "
                f"{row['table_switching_gain_us']:>15.2f} {row['table_schedule_us']:>14.2f} "
                f"{row['speedup_exact_over_schedule']:>7.0f}x"
            )
        print(f"{name:<16} table {entry['table_shape']} built in {entry['table_build_s']:.3f} s")
    write_json_atomic(results, args.out)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
