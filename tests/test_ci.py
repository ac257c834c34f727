"""`.ci/run` runs exactly the README's two commands, so a fresh machine passes."""

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_command(k: int) -> str:
    script = (ROOT / ".ci" / "run").read_text()
    start = script.index("readme_command() {")
    function = script[start : script.index("\n}\n", start) + 3]
    proc = subprocess.run(
        ["bash", "-c", f"{function}\nreadme_command {k}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return proc.stdout.strip()


def test_ci_runs_the_readme_commands_in_order():
    assert _readme_command(1) == "pip install -e . && python -m formation_drake.run triangle_curve"
    assert _readme_command(2) == 'pip install -e ".[dev]" && python -m pytest'


def test_ci_makes_a_fresh_virtual_environment():
    script = (ROOT / ".ci" / "run").read_text()
    venv = script.index('-m venv "$WORK/venv"')
    assert script.index("mktemp -d") < venv < script.index('source "$WORK/venv/bin/activate"')
    assert script.index('eval "$MAIN_JOB"') < script.index('eval "$TEST_COMMAND"')
