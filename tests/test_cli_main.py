"""The console script ``formation-drake <verb>`` (formation_drake/cli/main.py) runs the
same verb modules as ``python -m formation_drake.<verb>``."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from formation_drake.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_declares_the_console_script() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["scripts"] == {"formation-drake": "formation_drake.cli.main:console_script"}


def test_every_verb_has_its_module_and_its_python_m_package() -> None:
    for verb in cli_main.VERBS:
        assert (ROOT / "formation_drake" / "cli" / f"{verb}.py").is_file()
        main = (ROOT / "formation_drake" / verb / "__main__.py").read_text()
        assert f"from formation_drake.cli.{verb} import main" in main


def test_an_unknown_verb_is_one_error_line_and_status_2(capsys) -> None:
    assert cli_main.main(["rnu"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "error: unknown verb 'rnu'; one of: run, compare, sweep, tune, diagram, fuzzy, movie\n"
    )


def test_no_verb_prints_the_usage_and_status_2(capsys) -> None:
    assert cli_main.main([]) == 2
    assert capsys.readouterr().out.startswith("usage: formation-drake {run,compare,")


def test_a_verb_gets_the_arguments_after_its_name(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli_main.main(["movie", "--help"])
    assert exit_info.value.code == 0
    assert "usage: python -m formation_drake.movie" in capsys.readouterr().out
