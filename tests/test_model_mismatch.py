"""analysis.model_mismatch: pairing by seed, the paired t-test, and REPORT.md's section."""

import math

import pytest
from scipy import stats

from analysis.model_mismatch import CONTROLLERS, PLANTS, mismatch_table
from analysis.reproduce import model_mismatch_section


def _runs(values: dict[str, list[float]]) -> dict:
    """runs.csv-like rows with mean.ave_x = the given per-seed values, every controller."""
    out = {}
    for key, xs in values.items():
        out[key] = {
            (c, k): {"status": "ok" if math.isfinite(x) else "failed", "mean.ave_x": str(x)}
            for c in CONTROLLERS
            for k, x in enumerate(xs)
        }
    return out


def test_pairs_by_seed_and_leaves_failed_runs_out():
    simple = [0.01, 0.02, 0.03, 0.04]
    high = [0.05, 0.04, 0.09, 0.08]
    low = [0.5, math.nan, 0.7, 0.9]  # seed 1 diverged
    keys = [key for key, *_ in PLANTS]
    rows = mismatch_table(_runs(dict(zip(keys, [simple, high, low], strict=True))), 4)
    row = next(r for r in rows if r["controller"] == "fsmc" and r["index"] == "Ave_x")
    assert row["simple_mean"] == pytest.approx(25.0)  # 10^-3 m
    assert row["multibody_high_ratio"] == pytest.approx(0.065 / 0.025)
    assert row["multibody_high_p"] == pytest.approx(stats.ttest_rel(high, simple).pvalue)
    assert row["multibody_low_runs_ok"] == 3
    paired = [0, 2, 3]
    assert row["multibody_low_p"] == pytest.approx(
        stats.ttest_rel([low[i] for i in paired], [simple[i] for i in paired]).pvalue
    )


def test_report_section_is_the_studys_markdown(tmp_path):
    assert model_mismatch_section(tmp_path) == []
    (tmp_path / "model_mismatch.md").write_text("## Model mismatch\n\ntext\n")
    assert model_mismatch_section(tmp_path) == ["## Model mismatch\n\ntext", ""]
