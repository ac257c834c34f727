"""Every table the product writes keeps each cell in its column (formats/text_tables.py).

A cell holding ``|`` (the row names ``Ave |v_c - v|``, ``Ave |w_c - w|``) must not split
its row: in Markdown (comparison.md, the comparison's page, compare's terminal output)
markdown-it-py reads each row with exactly its header's cells, and the p-value columns
of the paired table hold the p-values; in the terminal tables of `run` and `sweep` each
row has its header's cells and every separator sits in one column.

Inputs are real: the metrics of the built-in controllers recorded in
tests/data/builtin_metrics.json (three scenarios, used as three seeds of one study), and,
in the slow tests, tiny studies of `compare`, `sweep`, `tune` and `run`.
"""

from __future__ import annotations

import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from markdown_it import MarkdownIt

from formation_drake.batch.result_table import row_to_metrics
from formation_drake.batch.run_spec import RunSpec
from formation_drake.cli.sweep import summary_table
from formation_drake.evaluation.metrics import DISPLAY
from formation_drake.evaluation.safety import safety_markdown
from formation_drake.formats.text_tables import markdown_table, table_cell, terminal_table
from formation_drake.report.comparison import (
    comparison_markdown,
    comparison_rows,
    failures,
    results_by_controller,
    row_of,
)
from formation_drake.report.tables import metrics_table

DATA = json.loads((Path(__file__).parent / "data" / "builtin_metrics.json").read_text())
CONTROLLERS = ["fsmc", "smc", "fagntsmc"]
PIPED = [d.label for d in DISPLAY if "|" in d.label]  # Ave |v_c - v|, Ave |w_c - w|


# ----------------------------------------------------------------------------- readers


def source_cells(line: str) -> list[str]:
    """The cells of one table row as GitHub Markdown splits it: on each ``|`` that no
    backslash escapes; the outer pipes are optional. Cells stripped, still escaped."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    cells, cur, i = [], "", 0
    while i < len(body):
        if body[i] == "\\" and i + 1 < len(body):
            cur, i = cur + body[i : i + 2], i + 2
        elif body[i] == "|":
            cells, cur, i = [*cells, cur.strip()], "", i + 1
        else:
            cur, i = cur + body[i], i + 1
    return cells + ([cur.strip()] if cur.strip() else [])


def unescaped(cell: str) -> str:
    """A source cell as its reader sees it: ``\\|`` -> ``|``, ``\\\\`` -> ``\\``."""
    return re.sub(r"\\(.)", r"\1", cell)


def separator_columns(line: str) -> list[int]:
    """Where the unescaped ``|`` of a line stand (what makes a table line up)."""
    out, i = [], 0
    while i < len(line):
        if line[i] == "\\":
            i += 2
            continue
        if line[i] == "|":
            out.append(i)
        i += 1
    return out


def markdown_tables(text: str) -> list[dict]:
    """Every pipe table markdown-it-py finds in `text`: its source lines, and per row
    its source line and the text of the cells it renders (header first)."""
    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    lines = text.split("\n")
    tables, rendered, row = [], None, None
    for tok in tokens:
        if tok.type == "table_open":
            rendered = []
            tables.append({"lines": lines[tok.map[0] : tok.map[1]], "rows": rendered})
        elif tok.type == "tr_open":
            row = []
            rendered.append({"line": lines[tok.map[0]], "cells": row})
        elif tok.type == "inline" and row is not None and rendered is not None:
            row.append("".join(child.content for child in tok.children or []))
        elif tok.type == "tr_close":
            row = None
        elif tok.type == "table_close":
            rendered = None
    return tables


def check_markdown(text: str) -> list[dict]:
    """Assert that each table row has its header's cells, in source and as rendered, and
    that the raw text lines up; returns the tables with their cells unescaped."""
    tables = markdown_tables(text)
    out = []
    for table in tables:
        header = source_cells(table["rows"][0]["line"])
        rows = []
        for row in table["rows"]:
            cells = source_cells(row["line"])
            assert len(cells) == len(header), f"{len(cells)} cells under {header}: {row['line']}"
            # What markdown-it renders is the source cells, nothing dropped or moved.
            assert row["cells"] == [unescaped(c) for c in cells], row["line"]
            rows.append(row["cells"])
        columns = separator_columns(table["lines"][0])
        for line in table["lines"]:
            assert separator_columns(line) == columns, f"not lined up:\n{line}"
        out.append({"header": rows[0], "rows": rows[1:]})
    return out


def terminal_blocks(text: str) -> list[list[str]]:
    """The plain-text tables in `text`: a header line, a ``-+-`` rule, rows to a blank."""
    lines, blocks = text.split("\n"), []
    for i in range(1, len(lines)):
        if re.fullmatch(r"-+(-\+-+)+", lines[i]):
            end = i + 1
            while end < len(lines) and separator_columns(lines[end]):
                end += 1
            blocks.append([lines[i - 1], *lines[i + 1 : end]])
    return blocks


def check_terminal(text: str) -> list[list[list[str]]]:
    """Assert each plain-text table row has its header's cells at the header's columns."""
    blocks = terminal_blocks(text)
    assert blocks, text
    out = []
    for block in blocks:
        columns = separator_columns(block[0])
        cells = [[unescaped(c) for c in source_cells(line)] for line in block]
        for line, row in zip(block, cells, strict=True):
            assert len(row) == len(cells[0]), f"{len(row)} cells under {cells[0]}: {line}"
            assert separator_columns(line) == columns, f"not lined up:\n{block[0]}\n{line}"
        out.append(cells)
    return out


class _HtmlTables(HTMLParser):
    """The cells of every <table> of a page, row by row."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def check_html(page: Path) -> list[list[list[str]]]:
    """Assert each row of each table of the page has as many cells as the table's first."""
    parser = _HtmlTables()
    parser.feed(page.read_text())
    for table in parser.tables:
        for row in table:
            assert len(row) == len(table[0]), (page, table[0], row)
    return parser.tables


# ------------------------------------------------------------------------ the escaping


def test_a_cell_keeps_pipes_backslashes_and_loses_line_breaks():
    assert table_cell("Ave |v_c - v|") == r"Ave \|v_c - v\|"
    assert table_cell("C:\\runs|x") == r"C:\\runs\|x"
    assert table_cell("one\ntwo\r\nthree\rfour") == "one two three four"
    assert table_cell(2.5) == "2.5"
    text = markdown_table(["a", "b", "c"], [["x | y", "back\\slash|", "line\nbreak"]])
    (table,) = check_markdown(text)
    assert table["rows"] == [["x | y", "back\\slash|", "line break"]]
    with pytest.raises(ValueError, match="a row of 2 cells under a header of 3"):
        markdown_table(["a", "b", "c"], [["x", "y"]])
    right = markdown_table(["name", "n"], [["a", 1], ["bb", 22]], ["left", "right"])
    assert right.splitlines() == [
        "| name |   n |",
        "|------|----:|",
        "| a    |   1 |",
        "| bb   |  22 |",
    ]
    (block,) = check_terminal("\n".join(terminal_table(["a|b", "c"], [["1", "x|y|z"]])))
    assert block == [["a|b", "c"], ["1", "x|y|z"]]


# ------------------------------------------------- compare, run, sweep on recorded rows


def recorded_batch_rows() -> list[dict]:
    """The recorded metrics as `batch` rows: scenario k is seed k of each controller."""
    rows = []
    for seed, scenario in enumerate(sorted(DATA["metrics"])):
        for controller in CONTROLLERS:
            metrics = DATA["metrics"][scenario][controller]
            rows.append(
                {
                    "run_id": f"{controller}{seed}",
                    "scenario": "recorded",
                    "controller": controller,
                    "seed": seed,
                    "duration": DATA["duration"],
                    "status": "ok",
                    "error": "",
                    "wall_time": 1.0,
                    "init_time": 0.0,
                    **metrics,
                }
            )
    return rows


def _p_value(cell: str) -> float:
    """A p-value cell as a number (NaN for n/a); "*" after it marks Holm's p < 0.05."""
    assert re.fullmatch(r"(\d+(\.\d*)?(e-\d+)?|n/a)\*?", cell), cell
    return math.nan if cell.startswith("n/a") else float(cell.rstrip("*"))


def check_comparison_tables(text: str, rows: list[dict], controllers: list[str]) -> None:
    """The means table holds every index with its label, the paired table's columns hold
    what their headers say (the p-values equal the table rows' to the printed digits)."""
    tables = check_markdown(text)
    means, tests = tables[0], tables[1]
    assert means["header"] == ["Target", "Unit", "Detection point", *controllers]
    targets = [r[0] for r in means["rows"] if r[0]]
    for label in PIPED:
        assert label in targets, targets
        row = next(r for r in means["rows"] if r[0] == label)
        assert row[1].startswith("10^-3 ") and row[2] == "f1", row
        assert all("±" in c for c in row[3:]), row  # each controller's mean ± std
    ref, others = controllers[0], controllers[1:]
    head = tests["header"]
    assert head[3] == f"Difference - {ref} (95 % CI)" and head[5:8] == [
        "p (paired t)",
        "p (Wilcoxon)",
        "p (Holm)",
    ]
    shown = tests["rows"]
    assert len(shown) == len({r["metric"] for r in rows}) * len(others)
    metric = None
    for k, cells in enumerate(shown):
        if cells[0]:
            label = cells[0]
            metric = next(r["metric"] for r in rows if r["label"] == label)
        c = others[k % len(others)]
        assert cells[2] == c
        row = row_of(rows, metric, "f")
        assert cells[1] == (row["paper_unit"] if k % len(others) == 0 else "")
        # Difference [CI]: numbers only, no unit slid in from the left.
        assert re.fullmatch(r"\S+ \[\S+, \S+\]|n/a", cells[3]), cells
        for column, key in ((5, "p"), (6, "p_wilcoxon"), (7, "p_holm")):
            p, want = _p_value(cells[column]), row[f"{c}.{key}"]
            if math.isnan(want):
                assert math.isnan(p), (cells, key)
            else:
                assert p == pytest.approx(want, rel=0.06, abs=1e-12), (metric, c, key, cells)
        assert cells[8] == str(row[f"{c}.n_pairs"]), cells


def test_comparison_markdown_of_recorded_runs_keeps_every_cell():
    batch = recorded_batch_rows()
    results = results_by_controller(batch, CONTROLLERS)
    rows = comparison_rows(results)
    assert {r["metric"] for r in rows} >= {"ave_sv", "ave_sw"}
    md = comparison_markdown(rows, CONTROLLERS, "recorded", ["seeds: 0..2"], failures(batch))
    md += "\n" + safety_markdown(results, CONTROLLERS)
    check_comparison_tables(md, rows, CONTROLLERS)
    safety = check_markdown(md)[2]
    assert [r[0] for r in safety["rows"]] == CONTROLLERS and safety["rows"][0][1] == "3"


def test_run_metrics_table_of_a_recorded_run_keeps_every_cell():
    metrics = row_to_metrics(DATA["metrics"]["triangle_curve"]["fsmc"])
    indices, settling = check_terminal(metrics_table(metrics))
    assert indices[0][:5] == ["Index", "Paper unit", "f1", "f2", "f3"]
    by_label = {r[0]: r for r in indices[1:]}
    for label, name in zip(PIPED, ("ave_sv", "ave_sw"), strict=True):
        f1 = metrics["per_robot"][name][0] * 1e3
        assert float(by_label[label][2]) == pytest.approx(f1, rel=2e-3), by_label[label]
    assert settling[0][0] == "Settling time"


def test_sweep_summary_of_recorded_runs_keeps_every_cell():
    batch = recorded_batch_rows()
    # A grid value may hold a pipe: here block files such as ./blocks/a|b.py.
    points = [(("controller.name", f"./blocks/{c}|v2.py"),) for c in CONTROLLERS]
    specs, rows = [], []
    for row in batch:
        point = points[CONTROLLERS.index(row["controller"])]
        specs.append(RunSpec("recorded", point, row["seed"], row["controller"], 8.0))
        rows.append(row)
    (table,) = check_terminal(summary_table(points, specs, rows))
    assert table[0][:3] == ["grid point", "ok", "failed"]
    assert [r[:3] for r in table[1:]] == [
        [f"controller.name=./blocks/{c}|v2.py", "3", "0"] for c in CONTROLLERS
    ]


# ------------------------------------------------------------ the verbs, end to end

TINY_SETS = ["--set", "allocation.enabled=false", "--set", "initial.poses=[]"]
# Runs of a second or two fail their verdict (nothing settles that fast), which exits 3;
# these tests read the tables, which are written all the same.
ALLOW = ["--allow-failures"]


@pytest.mark.slow
def test_compare_outputs_keep_every_cell(tmp_path, capsys):
    from formation_drake.cli.compare import main
    from formation_drake.stats import read_table_csv

    argv = ["triangle_curve", "--controllers", "fsmc", "smc", "--seeds", "2"]
    argv += ["--duration", "1.5", "--workers", "0", "--no-progress", *TINY_SETS, *ALLOW]
    assert main([*argv, "--out", str(tmp_path / "compare")]) == 0
    printed = capsys.readouterr().out
    out = tmp_path / "compare"
    rows = read_table_csv(out / "comparison.csv")
    for text in (printed, (out / "comparison.md").read_text()):
        check_comparison_tables(text, rows, ["fsmc", "smc"])
    tables = check_html(out / "index.html")
    labels = {t[r][0] for t in tables for r in range(len(t)) if t[r]}
    assert set(PIPED) <= labels


@pytest.mark.slow
def test_sweep_summary_keeps_every_cell(tmp_path, capsys):
    from formation_drake.cli.sweep import main

    grid = ["controller.name=fsmc,smc", "allocation.enabled=false", "initial.poses=[]"]
    argv = ["triangle_line", *(a for g in grid for a in ("--grid", g)), "--seeds", "1"]
    argv += ["--duration", "1", "--workers", "0", "--no-progress", *ALLOW]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    (table,) = check_terminal((tmp_path / "summary.txt").read_text())
    # One run per point, each a one-second run that failed its verdict: ok 0, failed 1.
    assert len(table) == 3 and [r[1:3] for r in table[1:]] == [["0", "1"], ["0", "1"]]
    check_terminal(capsys.readouterr().out)


@pytest.mark.slow
def test_tune_page_keeps_every_cell(tmp_path, capsys):
    from formation_drake.cli.tune import main

    space = tmp_path / "space.yaml"
    space.write_text("k_x: {low: 1.0, high: 6.0}\n")
    kanayama = str(Path(__file__).resolve().parents[1] / "examples" / "kanayama.py")
    argv = ["triangle_line", "--controller", kanayama, "--space", str(space), "--trials", "2"]
    argv += ["--seeds", "1", "--duration", "1", "--workers", "0", "--no-progress", *TINY_SETS]
    assert main([*argv, *ALLOW, "--out", str(tmp_path / "tune")]) == 0
    tables = check_html(tmp_path / "tune" / "index.html")
    assert tables


@pytest.mark.slow
def test_run_outputs_keep_every_cell(tmp_path, capsys):
    from formation_drake.cli.run import main

    argv = ["triangle_line", "--duration", "1", "--no-meshcat", "--no-wait", *TINY_SETS]
    assert main([*argv, *ALLOW, "--out", str(tmp_path)]) == 0
    indices, _ = check_terminal(capsys.readouterr().out)
    assert set(PIPED) <= {r[0] for r in indices}
    tables = check_html(tmp_path / "index.html")
    assert set(PIPED) <= {r[0] for t in tables for r in t if r}
