"""The allocation in words: the paragraph `run` prints and its page shows (Sec. 3.1)."""

from __future__ import annotations


def allocation_summary(allocation: object, enabled: bool) -> str:
    """One paragraph on the allocation (Sec. 3.1; paper: 28.2035 m, 10.6301 m, 5.3150 s).

    Robots are named f1..fN and their target slots numbered 1..N (formation order), as
    everywhere else in the outputs.
    """
    if not enabled:
        return "allocation: off (robot fi takes slot i; tracking starts at t = 0)"
    a = allocation
    assign = ", ".join(f"f{i + 1}->slot {int(j) + 1}" for i, j in enumerate(a.assignment[:10]))
    more = " ..." if len(a.assignment) > 10 else ""
    return (
        f"allocation (robot f1..fN -> formation slot 1..N): {assign}{more}\n"
        f"  total path {a.total_path:.4f} m, longest path {a.longest_path:.4f} m, "
        f"initialization time {a.init_time:.4f} s (rank {a.rank}, "
        f"{a.candidates_checked} candidate(s) checked)"
    )
