"""examples/learn_cem.py, tiny: CEM learns a linear policy that compare then runs."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium", reason='the example needs gymnasium: pip install -e ".[rl]"')

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_cem_learns_a_policy_that_compare_runs_against_fsmc(tmp_path: Path) -> None:
    out = tmp_path / "cem"
    proc = subprocess.run(
        [
            sys.executable, str(REPO / "examples" / "learn_cem.py"),
            "--iterations", "2", "--population", "4", "--elite", "2", "--duration", "2",
            "--out", str(out), "--compare-seeds", "2", "--compare-duration", "7",
            "--workers", "0",
        ],
        capture_output=True, text=True, timeout=900, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with np.load(out / "policy.npz") as policy:
        assert policy["W"].shape == (2, 7) and policy["b"].shape == (2,)
        assert policy["high"].tolist() == [3.0, 6.0]
    with open(out / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["iteration"] for r in rows] == ["0", "1"]
    assert all(float(r["return_best"]) >= float(r["return_mean"]) for r in rows)
    with open(out / "compare" / "comparison.csv") as f:
        table = f.read()
    assert "fsmc" in table and "cem" in table
    # The learned policy's runs are the policy block's: the linear map of the saved file.
    from formation_drake.controllers.policy import linear_policy

    act = linear_policy(str(out / "policy.npz"))
    o = np.arange(21, dtype=float) / 10
    with np.load(out / "policy.npz") as p:
        expected = np.clip(o.reshape(3, 7) @ p["W"].T + p["b"], p["low"], p["high"])
    np.testing.assert_array_equal(act(o), expected.reshape(-1))
