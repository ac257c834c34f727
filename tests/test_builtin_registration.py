"""A built-in block registers beside its factory: the registry reads the family
packages' modules for ``@block(..., rank=N)`` (docs/extending.md, "A new built-in block")."""

from __future__ import annotations

from pathlib import Path

from formation_drake import registry


def _family(tmp_path: Path, files: dict[str, str]) -> Path:
    folder = tmp_path / "acme"
    (folder / "controllers").mkdir(parents=True)
    for name, text in files.items():
        (folder / "controllers" / name).write_text(text)
    return folder


def test_a_new_module_with_a_ranked_factory_is_a_builtin_without_being_imported(
    tmp_path: Path,
) -> None:
    folder = _family(
        tmp_path,
        {
            "pid.py": (
                "raise RuntimeError('listing a built-in must not import it')\n"
                "@block('speed_loops', description='pid', rank=2)\n"
                "def pid(ctx):\n    ...\n"
                "def helper(ctx):\n    ...\n"
            ),
            "bang.py": "@block('controller', rank=1)\ndef bang(ctx):\n    ...\n",
            "mine.py": "@block('speed_loops')\ndef mine(ctx):\n    ...\n",  # no rank
        },
    )
    found = registry.builtin_targets(folder, ("controllers",))
    assert found["controller"] == {
        "bang": "acme.controllers.bang:bang",
        "pid": "acme.controllers.pid:pid",
    }
    assert found["plant"] == {} and found["gain_scheduler"] == {}


def test_formation_drakes_builtins_are_listed_by_rank_with_no_table() -> None:
    assert not hasattr(registry, "BUILTINS")
    found = registry.builtin_targets()
    assert list(found["controller"])[:4] == ["fsmc", "smc", "smc_sat", "fagntsmc"]
    assert found["controller"]["fsmc"] == "formation_drake.controllers.fsmc:fsmc"
    assert list(found["plant"]) == ["wheeled", "multibody"]
    assert list(found["gain_scheduler"]) == ["fuzzy", "constant"]
    assert registry.builtin_names("controller")[:4] == ["fsmc", "smc", "smc_sat", "fagntsmc"]
