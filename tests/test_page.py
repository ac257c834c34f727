"""The run and comparison pages (report/page.py): content, escaping, offline links."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from formation_drake.report.page import (
    Section,
    diagram_html,
    markdown_to_html,
    metrics_table_html,
    render_page,
    replay_html,
    write_comparison_page,
    write_run_page,
)
from formation_drake.scenario import load_scenario
from formation_drake.simulate import RunResult

PNG = b"\x89PNG\r\n\x1a\n"  # enough for a file that exists; browsers are tested elsewhere


def _metrics(n: int) -> dict:
    per = {
        "ave_x": [1e-3 * (i + 1) for i in range(n)],  # paper unit 10^-3 m: 1, 2, 3, ...
        "ave_theta": [2e-4] * n,  # 10^-4 rad: 2
        "settle_v": [0.5] * n,
        "hf_share": [0.25] * n,  # %: 25
    }
    mean = {k: sum(v) / n for k, v in per.items()}
    return {
        "per_robot": per,
        "mean": mean,
        "formation": {"min_distance": 0.92, "tracking_start": 5.0322, "duration": 3.0},
        "steady": {"ave_x": 5e-4},
    }


def _cells(html: str, label: str) -> list[str]:
    row = re.search(rf"<tr><td>{re.escape(label)}</td>(.*?)</tr>", html)
    assert row, label
    return [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td>(.*?)</td>", row.group(1))]


def test_metrics_table_in_paper_units_per_robot_and_si() -> None:
    html = metrics_table_html(_metrics(3))
    heads = re.findall(r"<th>(.*?)</th>", html)
    assert heads[:7] == [
        "Index",
        "Paper unit",
        "f1",
        "f2",
        "f3",
        "f (robot mean)",
        "f in SI units",
    ]
    # The settling times are their own table: f there is that of the robot-averaged error.
    assert heads[7:14] == [
        "Settling time",
        "Paper unit",
        "f1",
        "f2",
        "f3",
        "f (of the mean error)",
        "f in SI units",
    ]
    assert _cells(html, "Ave_x") == ["10^-3 m", "1", "2", "3", "2", "0.002 m"]
    assert _cells(html, "Torque energy &gt; 5 Hz")[-1] == "0.25 (fraction)"  # unit 1
    assert _cells(html, "Ave_theta") == ["10^-4 rad", "2", "2", "2", "2", "0.0002 rad"]
    assert _cells(html, "Torque energy &gt; 5 Hz")[:2] == ["%", "25"]
    assert "Ave_y" not in html  # only the indices the run has
    assert "0.92 m" in html and "5.032 s" in html
    assert "Steady state" in html


def test_metrics_table_for_many_robots_shows_the_spread() -> None:
    html = metrics_table_html(_metrics(40))
    heads = re.findall(r"<th>(.*?)</th>", html)
    assert heads[2:5] == ["min over robots", "median", "max over robots"]
    assert _cells(html, "Ave_x")[1:4] == ["1", "21", "40"]


def test_metrics_table_without_tracking_phase_says_why() -> None:
    html = metrics_table_html({"per_robot": {}, "mean": {}, "formation": {"tracking_start": 5.0}})
    assert "No tracking phase" in html and "t = 5 s" in html


def test_markdown_table_becomes_html() -> None:
    md = (
        "Welch t-test, **10 seeds**.\n\n"
        "| Index | fsmc | fagntsmc | p |\n"
        "|:---|---:|---:|:---:|\n"
        "| Ave_x | 1.2 | 3.4 | 0.01 |\n"
        "| a \\| b | `x<y` | 2 | 0.5 |\n"
    )
    html = markdown_to_html(md)
    assert "<p>Welch t-test, <strong>10 seeds</strong>.</p>" in html
    assert re.findall(r"<th(?: [^>]*)?>(.*?)</th>", html) == ["Index", "fsmc", "fagntsmc", "p"]
    assert '<td style="text-align:right">1.2</td>' in html
    assert '<td style="text-align:left">Ave_x</td>' in html
    assert '<td style="text-align:center">0.01</td>' in html
    assert "a | b" in html and "<code>x&lt;y</code>" in html
    assert markdown_to_html("<table><tr><td>1</td></tr></table>").startswith("<table>")


def test_page_escapes_and_has_no_network() -> None:
    page = render_page("<b>x</b> & y", [Section("A <i>", "<p>body</p>", "a")], "sub & title")
    assert "<title>&lt;b&gt;x&lt;/b&gt; &amp; y</title>" in page
    assert '<h2 id="a">A &lt;i&gt;</h2>' in page and "<p>body</p>" in page
    assert not re.search(r"https?://", page)
    assert "<script" not in page


def test_diagram_svg_else_a_one_line_note(tmp_path: Path) -> None:
    assert "No diagram" in diagram_html(tmp_path)
    (tmp_path / "diagram.dot").write_text('digraph { a -> b [label="<x>"]; }')
    html = diagram_html(tmp_path)
    # Without Graphviz: one note that links the DOT file, and no DOT source on the page.
    assert html.count("<p") == 1 and "not found" in html
    assert '<a href="diagram.dot">' in html
    assert "digraph" not in html and "<pre>" not in html
    (tmp_path / "diagram.svg").write_text("<svg/>")
    html = diagram_html(tmp_path)
    assert '<img class="diagram" src="diagram.svg"' in html and "<pre>" not in html


def test_replay_embedded_and_linked_or_noted(tmp_path: Path) -> None:
    assert "--no-meshcat" in replay_html(tmp_path)
    (tmp_path / "replay.html").write_text("<html></html>")
    html = replay_html(tmp_path)
    assert '<a href="replay.html">' in html and '<iframe class="replay" src="replay.html"' in html


def _links(page: str) -> list[str]:
    return re.findall(r'(?:src|href)="([^"]*)"', page)


def test_run_page_shows_the_run_and_links_only_existing_files(tmp_path: Path) -> None:
    s = load_scenario("triangle_line")
    result = RunResult(
        scenario_name=s.name,
        controller="fsmc",
        num_robots=3,
        seed=0,
        duration=8.0,
        logs={},
        allocation=None,
        tracking_start=5.0322,
        wall_time=4.0,
        metrics=_metrics(3),
    )
    for name in ("trajectory.png", "velocity_errors.png"):
        (tmp_path / name).write_bytes(PNG)
    (tmp_path / "metrics.json").write_text("{}")
    path = write_run_page(
        tmp_path, s, result, "allocation: f1->slot 2", notes=["fuzzy_gain.png: a note"]
    )
    assert path == tmp_path / "index.html"
    page = path.read_text()
    assert (
        '<h1>triangle_line: fsmc on the wheeled plant <span class="outcome ok">ok</span></h1>'
        in page
    )
    assert "Paper Sec. 4: triangle formation on the straight line" in page
    assert "allocation: f1-&gt;slot 2" in page
    assert "fuzzy_gain.png was not written" in page and "a note" in page
    assert "real-time factor 2.00" in page
    assert "d_R = sin 1t + cos 1t" in page
    for link in _links(page):
        if not link.startswith("#"):
            assert (tmp_path / link).is_file(), link
    assert not re.search(r"https?://", page)


def test_comparison_page(tmp_path: Path) -> None:
    (tmp_path / "ave_bars.png").write_bytes(PNG)
    (tmp_path / "table.csv").write_text("a,b\n")
    path = write_comparison_page(
        tmp_path,
        "triangle_line: fsmc vs fagntsmc",
        "| Index | fsmc |\n|---|---|\n| f | 1 |",
        figures=["ave_bars.png", "missing.png"],
        intro="Welch's t-test over 10 seeds.",
        captions={"ave_bars.png": "Fig. 10"},
        links=["table.csv", "absent.json"],
    )
    page = path.read_text()
    assert "<title>triangle_line: fsmc vs fagntsmc</title>" in page
    assert "<p>Welch's t-test over 10 seeds.</p>" in page
    assert re.search(r"<td>f</td>\s*<td>1</td>", page)
    assert '<img src="ave_bars.png"' in page and "Fig. 10" in page
    assert "missing.png was not written" in page
    assert 'href="table.csv"' in page and "absent.json" not in page


def test_comparison_page_renders_the_markdown_once(tmp_path: Path) -> None:
    md = (
        "# line: a vs b\n\n- scenario: line\n- seeds: 0..4 (5 per controller)\n\n"
        "| Target | a |\n|---|---|\n| Ave_x | 1 |\n\nNote with <b>html</b>.\n"
    )
    page = write_comparison_page(tmp_path, "line: a vs b", md).read_text()
    assert page.count("line: a vs b") == 2  # <title> and <h1>, not a second heading
    assert page.count("seeds: 0..4") == 1
    assert re.search(r"<ul>\s*<li>scenario: line</li>\s*<li>seeds: 0..4", page)
    assert "&lt;b&gt;html&lt;/b&gt;" in page  # raw HTML in the Markdown is escaped


@pytest.mark.parametrize("name", ["index.html", "compare.html"])
def test_comparison_page_name(tmp_path: Path, name: str) -> None:
    assert write_comparison_page(tmp_path, "t", "x", name=name) == tmp_path / name
