"""docs/tutorial: the jupytext pair holds the same cells, and the notebook runs."""

import re
from pathlib import Path

import jupytext
import nbformat
from nbclient import NotebookClient

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _cells(nb) -> list[tuple[str, str]]:
    return [(c.cell_type, c.source) for c in nb.cells]


def test_the_notebook_and_its_script_hold_the_same_cells():
    script = jupytext.read(DOCS / "tutorial.py")
    notebook = nbformat.read(DOCS / "tutorial.ipynb", as_version=4)
    assert _cells(script) == _cells(notebook)


def test_the_tutorial_runs_and_shows_its_figures(tmp_path):
    nb = jupytext.read(DOCS / "tutorial.py")
    client = NotebookClient(
        nb, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    figures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(figures) == 3  # the run's trajectory, the study's history, the comparison
    text = "".join(o.get("text", "") for o in outputs)
    assert "kanayama_p_tuned" in text  # best.yaml's block spec, printed
    assert re.search(r"^\| Ave_x +\|", text, re.M)  # compare's table, against fsmc
