"""Tables as text: the one cell escaping, and the two layouts every table is written in.

Every table the package writes as text goes through here (docs/comparison.md "The
tables as text"):

* `markdown_table`: a GitHub pipe table (comparison.md, the comparison's page, the
  terminal of `compare`), its columns padded to one width so that the raw text lines up
  in a terminal as well as it renders;
* `terminal_table`: the ``a | b`` layout with a ``-+-`` rule that `run` and `sweep`
  print (and `sweep` writes to summary.txt).

Both pass every cell through `table_cell`, so a row name such as ``Ave |v_c - v|`` stays
one cell: ``|`` is written ``\\|`` (what GitHub Markdown and markdown-it-py read back as
``|``), a backslash ``\\\\`` and a line break a space. The HTML tables of the pages escape
their cells as HTML instead (`report.page.esc`).
"""

from __future__ import annotations

from collections.abc import Sequence

ALIGNMENTS = ("left", "right")


def table_cell(value: object) -> str:
    """One cell as text that cannot split its row: ``|`` -> ``\\|``, ``\\`` -> ``\\\\``,
    line breaks -> one space (docs/comparison.md "The tables as text").

    Args:
        value: anything; written with ``str``.
    """
    text = str(value).replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    return text.replace("\\", "\\\\").replace("|", "\\|")


def _widths(table: Sequence[Sequence[str]], columns: int) -> list[int]:
    """The width of each column: its widest cell (at least 3, a Markdown rule's minimum)."""
    return [max([3, *(len(row[i]) for row in table)]) for i in range(columns)]


def _checked(header: Sequence[object], rows: Sequence[Sequence[object]]) -> list[list[str]]:
    """Header and rows as escaped cells; a row of another length is a bug of the caller."""
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"a row of {len(row)} cells under a header of {len(header)}: {row}")
    return [[table_cell(c) for c in r] for r in [header, *rows]]


def markdown_table(
    header: Sequence[object],
    rows: Sequence[Sequence[object]],
    align: Sequence[str] | None = None,
) -> str:
    """A GitHub pipe table with escaped cells, padded so that the raw text lines up
    (docs/comparison.md "The tables as text").

    Args:
        header: the column names.
        rows: the cells of each row, as many as `header`.
        align: "left" or "right" per column (default: all left); a right column gets a
            ``---:`` rule and right-justified cells.
    """
    align = list(align or ["left"] * len(header))
    if len(align) != len(header) or any(a not in ALIGNMENTS for a in align):
        raise ValueError(f"align: one of {ALIGNMENTS} per column, got {align}")
    table = _checked(header, rows)
    widths = _widths(table, len(header))

    def line(cells: list[str]) -> str:
        padded = (
            c.rjust(w) if a == "right" else c.ljust(w)
            for c, w, a in zip(cells, widths, align, strict=True)
        )
        return "| " + " | ".join(padded) + " |"

    rule = "|" + "".join(
        "-" * (w + 1) + (":" if a == "right" else "-") + "|"
        for w, a in zip(widths, align, strict=True)
    )
    body = [line(table[0]), rule, *(line(r) for r in table[1:])]
    return "\n".join(body) + "\n"


def terminal_table(header: Sequence[object], rows: Sequence[Sequence[object]]) -> list[str]:
    """The lines of a plain-text table: ``a | b`` cells padded to their column, a ``-+-``
    rule under the header; cells escaped as in Markdown, so no cell holds a bare ``|``
    (docs/comparison.md "The tables as text").

    Args:
        header: the column names.
        rows: the cells of each row, as many as `header`.
    """
    table = _checked(header, rows)
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines = [" | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in table]
    lines.insert(1, "-+-".join("-" * w for w in widths))
    return lines
