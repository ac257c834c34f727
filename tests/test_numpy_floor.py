"""The numpy floor of the benchmarks is the same closed loop as the Drake diagram.

`analysis/numpy_floor.py` is the yardstick of the "Drake / numpy" ratios, so it
must simulate what the diagram simulates: the same allocation (padded Eq. (2) detours
included), the same loop. A copy of the allocation call that differs from the
allocator's parts the two runs (by 0.8 m for a missed padding); this keeps them together.
"""

import pytest

from analysis.numpy_floor import compare


@pytest.mark.slow
def test_numpy_floor_follows_the_drake_diagram_through_allocation_and_tracking():
    r = compare(3, 6.0)  # triangle_curve: initialization ends at 5.355 s, then tracking
    assert r["same_assignment"]
    assert max(r["max_state_difference"].values()) < 1e-9, r["max_state_difference"]
    assert r["max_torque_difference_Nm"] < 1e-6 * r["max_abs_torque_Nm"]
