"""Every verb writes under runs/ (or --out), never into the current folder."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

# Each test runs a verb in a subprocess.
pytestmark = pytest.mark.slow

VERBS = {
    "run": ["triangle_line", "--no-meshcat", "--duration", "0.3"],
    # 0.3 s of tracking cannot settle: verdict failures, not the point here.
    "compare": ["triangle_line", "--controllers", "fsmc", "smc", "--seeds", "1",
                "--set", "allocation.enabled=false", "--allow-failures",
                "--duration", "0.3", "--workers", "0", "--no-progress"],
    "sweep": ["triangle_line", "--grid", "allocation.enabled=false", "--allow-failures",
              "--duration", "0.3", "--workers", "0", "--no-progress"],
    "diagram": ["triangle_line"],
    "fuzzy": [],
}  # fmt: skip


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_default_output_is_one_new_folder_under_runs(verb: str, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    main = importlib.import_module(f"formation_drake.cli.{verb}").main
    assert main(VERBS[verb]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.is_dir() and any(folder.iterdir())
    prefix = {"run": "triangle_line-fsmc-", "fuzzy": "fuzzy-default-"}.get(
        verb, f"{verb}-triangle_line-"
    )
    assert folder.name.startswith(prefix), folder.name
