"""The HTML page of a run (and of a comparison): one self-contained index.html per folder.

The page opens from the file system with no server and no network: its style is inline,
every link is relative to the folder (figures, the diagram, the Meshcat replay), and
nothing is fetched from a CDN. `write_run_page` writes the page of `run` (README, "The verbs"):
scenario, controller, allocation, the Table-2 style metrics table, every figure, the
diagram and the recorded Meshcat replay (linked and embedded). `write_comparison_page`
is the same frame for `compare`: a title, a Markdown (or HTML) table and figures.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from formation_drake.atomic_io import write_text
from formation_drake.builder import randomization
from formation_drake.configs import describe_params
from formation_drake.evaluation.metrics import (
    DISPLAY,
    F_OF_MEAN_ERROR,
    F_ROBOT_MEAN,
    OF_MEAN_ERROR,
)

PAGE_NAME = "index.html"
# A run's figures, the one that answers "did it work" first (the page opens with it).
RUN_FIGURES = ("trajectory.png", "velocity_errors.png", "torque.png", "fuzzy_gain.png")
# The page's content width [px] (its body's max-width) and the greatest height of the
# first figure [px]: what the reading rule of the figures' texts measures against
# (docs/visualization.md, "Text in figures").
PAGE_WIDTH = 1200
FIRST_FIGURE_MAX_HEIGHT = 560
# The figure of a run with a safety filter (docs/safety.md "What a run says").
SAFETY_FILTER_FIGURE = "safety_filter.png"
# The other files of a run folder, linked from its page.
RUN_DATA_FILES = (
    "metrics.json",
    "log.npz",
    "diagram.dot",
    "diagram.svg",
    "replay.html",
    "movie.mp4",
    "movie.gif",
)
# Beyond this many robots the metrics table shows min / median / max over the robots.
MAX_ROBOT_COLUMNS = 12

# What each figure of a run shows and how to read it (paper figure numbers where there
# is one; colours as in colours.py and docs/visualization.md).
FIGURE_CAPTIONS = {
    "trajectory.png": "Did the formation form and hold? Robot paths f1..fN in their "
    "colours (one colour per robot, the same in every figure and the replay), the virtual "
    "leader's path (black dashed), the allocated initialization paths (grey dotted) from "
    "the start circles, the formation's outline at a few instants with their times, "
    "obstacles as grey discs to scale inside a dashed grey margin ring, and the worst "
    "safety violation (magenta ring), if any (paper Fig. 7).",
    "velocity_errors.png": "How fast the speeds settled: the robot-averaged |v_d - v| "
    "(top) and |w_d - w| (bottom) on a log axis against the time since tracking started; "
    "the dotted grey lines are the settling bands (metrics.settle_band), a dashed vertical "
    "line marks when the error entered its band for good (paper Fig. 8/9).",
    "torque.png": "The wheel torque the plant applied per robot over the run, right "
    "wheel (top) and left wheel (bottom), with the binding torque limit as dashed grey "
    "lines when one is in force.",
    "fuzzy_gain.png": "The fuzzy switching gains q_v(t), q_w(t) beside the sliding "
    "variables s_v, s_w per robot (robot colours; above 8 robots a shaded 5-95 % band "
    "over robots with its median), dashed grey lines at q_min and q_max, and how often "
    "each rule fired (Eq. (16), Fig. 6).",
    SAFETY_FILTER_FIGURE: "What the safety filter did: the smallest barrier value h over "
    "the robots (top; h < 0 means a barrier was violated, the dashed red line is h = 0), "
    "and below the share of robots whose torques it changed (shaded) with the largest "
    "change |u - u_nom| over the robots (black line); dotted grey: tracking starts "
    "(docs/safety.md).",
}


def trajectory_caption(
    num_robots: int,
    obstacles: int,
    initialization: bool,
    formation: str,
    violations: int,
) -> str:
    """The caption of one run's trajectory.png: only the marks that figure has.

    Args:
        num_robots: N.
        obstacles: how many obstacles the scenario has.
        initialization: whether the allocated initialization paths are drawn.
        formation: "snapshots" (the outline at a few instants), "final" (the formation
            where the run ended, beyond `figures.MAX_SNAPSHOT_ROBOTS` robots) or "" (none).
        violations: how many worst safety violations are marked.
    """
    colour = (
        "one colour per robot along the colour bar"
        if num_robots > 7
        else "one colour per robot, the same in every figure and the replay"
    )
    parts = [
        f"Did the formation form and hold? Robot paths f1..f{num_robots} ({colour}), "
        "the virtual leader's path (black dashed)"
    ]
    if initialization:
        parts.append("the allocated initialization paths (grey dotted) from the start circles")
    if formation == "snapshots":
        parts.append("the formation's outline at a few instants with their times")
    elif formation == "final":
        parts.append("the formation's outline where the run ended")
    if obstacles:
        parts.append(
            f"the {obstacles} obstacle{'s' if obstacles > 1 else ''} as grey discs to scale "
            "inside a dashed grey margin ring"
        )
    if violations:
        parts.append("the worst safety violation (magenta ring, see Safety)")
    text = ", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else parts[0]
    return text + " (paper Fig. 7)."


def velocity_caption(settled: bool) -> str:
    """The caption of one run's velocity_errors.png (docs/visualization.md, "The run
    page"); the dashed settling lines are mentioned only when an error settled.

    Args:
        settled: whether the robot-averaged |e_v| or |e_w| settled (metrics' settle_v,
            settle_w finite).
    """
    text = (
        "How fast the speeds settled: the robot-averaged |v_d - v| (top) and |w_d - w| "
        "(bottom) on a log axis against the time since tracking started; the dotted grey "
        "lines are the settling bands (metrics.settle_band)"
    )
    if settled:
        text += ", a dashed vertical line marks when the error entered its band for good"
    else:
        text += "; neither error stayed inside its band, so no settling time is marked"
    return text + " (paper Fig. 8/9)."


def torque_caption(limited: bool, num_robots: int, band: bool) -> str:
    """The caption of torque.png (`figures.plot_wheel_torque`; docs/visualization.md,
    "Reading the figures").

    Args:
        limited: whether a torque limit is in force (drawn as dashed lines).
        num_robots: N.
        band: whether the figure draws a band over robots instead of one line each.
    """
    who = (
        f"the 5-95 % band over the {num_robots} robots (grey) with the largest |u| "
        "of any robot (black)"
        if band
        else "one line per robot in its colour"
    )
    text = (
        "The wheel torque the plant applied, right wheel (top) and left wheel (bottom), "
        f"over the run: {who}"
    )
    if limited:
        text += (
            "; the dashed grey lines are the binding torque limit ±, so a curve along them "
            "is a controller at its limit (the commanded torque beyond it is in the "
            "Result table)"
        )
    else:
        text += "; no torque limit is in force, so the applied torque is the commanded one"
    return text + "."


def gain_caption(band: bool) -> str:
    """The caption of fuzzy_gain.png (docs/visualization.md, "Reading the figures").

    Args:
        band: more robots than the figure draws lines for (a 5-95 % band instead).
    """
    who = (
        "a shaded 5-95 % band over the robots with its median"
        if band
        else "one line per robot in its colour"
    )
    return (
        "The fuzzy switching gains q_v(t), q_w(t) beside the sliding variables s_v, s_w "
        f"({who}), dashed grey lines at q_min and q_max, and how often each rule fired "
        "(Eq. (16), Fig. 6)."
    )


_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       margin: 0 auto; max-width: PAGE_WIDTHpx; padding: 1em 2em 3em; color: #1d1d1f; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid #ddd; }
p.lead { color: #444; margin-top: 0; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.6em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; }
td:first-child, th:first-child { text-align: left; }
table.facts td { text-align: left; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { margin: 1em 0 2em; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.9em; }
figcaption code { font-size: 0.95em; }
div.first img { max-height: FIRST_HEIGHTpx; width: auto; }
p.verdict { font-size: 1.05em; background: #f4f6f8; border-left: 4px solid #888;
            padding: 0.5em 0.8em; }
iframe.replay { width: 100%; aspect-ratio: 4 / 3; border: 1px solid #ccc; }
div.diagram { border: 1px solid #eee; }
img.diagram { max-width: 100%; height: auto; }
.note { color: #8a5300; }
div.verdict { border: 2px solid #b00020; color: #b00020; padding: 0 1em; margin: 1em 0; }
h1 .outcome { font-size: 0.8em; padding: 0.05em 0.45em; border-radius: 4px; color: #fff; }
h1 .outcome.ok { background: #2e7d32; }
h1 .outcome.failed { background: #b00020; }
h1 .outcome.untracked { background: #8a5300; }
table.torque td, table.torque th { text-align: left; }
table.torque td:first-child { font-weight: 600; }
nav a { margin-right: 1em; }
""".replace("PAGE_WIDTH", str(PAGE_WIDTH)).replace("FIRST_HEIGHT", str(FIRST_FIGURE_MAX_HEIGHT))


@dataclass
class Section:
    """One titled block of a page; `body` is HTML (already escaped)."""

    title: str
    body: str
    anchor: str = ""


def esc(text: object) -> str:
    """HTML-escape `text` (quotes too, so it is safe in attributes)."""
    return html.escape(str(text), quote=True)


def _fmt(x: object) -> str:
    """A number as the tables print it: 3 significant digits, n/a for missing."""
    if x is None:
        return "n/a"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return esc(x)
    if not math.isfinite(v):
        return "n/a"
    if v == 0:
        return "0"
    if abs(v) >= 1000 or abs(v) < 0.01:
        return f"{v:.3g}"
    return f"{v:.3f}".rstrip("0").rstrip(".") if abs(v) < 100 else f"{v:.1f}"


def render_page(
    title: str, sections: Sequence[Section], subtitle: str = "", outcome: str = ""
) -> str:
    """A complete, self-contained HTML document (inline style, no scripts, no network).

    Args:
        title: the page's heading and (with `outcome`) its window title.
        sections: the page's blocks, in order.
        subtitle: a line under the heading.
        outcome: a few words after the title, on a coloured badge ("ok", "FAILED", "no
            tracking phase"; `run_outcome`; "all 8 runs ok", "2 of 8 runs FAILED"), so
            the tab and the heading say it: red with FAILED, green ending in "ok".
    """
    nav = " ".join(f'<a href="#{esc(s.anchor)}">{esc(s.title)}</a>' for s in sections if s.anchor)
    badge = ""
    if outcome:
        kind = "failed" if "FAILED" in outcome else "ok" if outcome.endswith("ok") else "untracked"
        badge = f' <span class="outcome {kind}">{esc(outcome)}</span>'
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}{esc(': ' + outcome) if outcome else ''}</title>",
        f"<style>{_STYLE}</style>",
        "</head>",
        "<body>",
        f"<h1>{esc(title)}{badge}</h1>",
    ]
    if subtitle:
        parts.append(f'<p class="lead">{esc(subtitle)}</p>')
    if nav:
        parts.append(f"<nav>{nav}</nav>")
    for s in sections:
        anchor = f' id="{esc(s.anchor)}"' if s.anchor else ""
        parts.append(f"<h2{anchor}>{esc(s.title)}</h2>")
        parts.append(s.body)
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def write_page(
    out_dir: str | Path,
    title: str,
    sections: Sequence[Section],
    subtitle: str = "",
    name: str = PAGE_NAME,
    outcome: str = "",
) -> Path:
    """Write `render_page(...)` to `out_dir/name` atomically; returns the path."""
    return write_text(Path(out_dir) / name, render_page(title, sections, subtitle, outcome))


# ---------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------


def facts_html(rows: Iterable[tuple[str, object]]) -> str:
    """A two-column table of label / value."""
    body = "".join(f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>" for k, v in rows)
    return f'<table class="facts">{body}</table>'


def figure_html(out_dir: str | Path, name: str, caption: str = "") -> str:
    """An <img> of `name` (relative to the page) with a caption, or a note if missing."""
    if not (Path(out_dir) / name).is_file():
        return f'<p class="note">{esc(name)} was not written for this run.</p>'
    cap = caption or FIGURE_CAPTIONS.get(name, "")
    return (
        f'<figure><a href="{esc(name)}"><img src="{esc(name)}" alt="{esc(name)}"></a>'
        f"<figcaption>{esc(cap) + ' ' if cap else ''}(<code>{esc(name)}</code>)"
        "</figcaption></figure>"
    )


def figures_html(out_dir: str | Path, names: Sequence[str], captions: dict | None = None) -> str:
    """Every figure in `names`, in order."""
    captions = captions or {}
    return "\n".join(figure_html(out_dir, n, captions.get(n, "")) for n in names)


def diagram_html(out_dir: str | Path, stem: str = "diagram") -> str:
    """The closed loop's diagram: the SVG (linked and shown), else a one-line note.

    Without Graphviz there is no SVG; the page then says so in one line and links the
    DOT file (its source is not pasted into the page).
    """
    out = Path(out_dir)
    svg, dot = f"{stem}.svg", f"{stem}.dot"
    if (out / svg).is_file():
        dot_link = (
            f', <a href="{dot}">{dot}</a> (Graphviz source)' if (out / dot).is_file() else ""
        )
        return (
            "<p>The closed loop as built (Fig. 4 three loops, Fig. 6 fuzzy sliding-mode "
            "structure), read from the Drake Diagram: allocation and virtual leader, outer "
            "position loop, speed loops with the gain scheduler, torque mix, plant and "
            "disturbance, one row each from top to bottom, signals left to right inside a "
            "row; the measured state (red) is fed back up the right-hand side; edges carry "
            "port names (or the paper's symbols) and sizes in multiples of N; log sinks and the "
            f'visualizer are left out: <a href="{svg}">{svg}</a>{dot_link}.</p>'
            f'<div class="diagram"><a href="{svg}">'
            f'<img class="diagram" src="{svg}" alt="block diagram of the closed loop"></a></div>'
        )
    if (out / dot).is_file():
        return (
            f'<p class="note">No picture: Graphviz\'s <code>dot</code> was not found or '
            f'failed (install Graphviz); <a href="{dot}">{dot}</a> renders with '
            f"<code>dot -Tsvg {dot}</code>.</p>"
        )
    return '<p class="note">No diagram was written.</p>'


def replay_html(out_dir: str | Path, name: str = "replay.html") -> str:
    """The recorded Meshcat replay: a link and an embedded player, or a note."""
    if not (Path(out_dir) / name).is_file():
        return (
            '<p class="note">No Meshcat replay for this run (it was run with '
            "<code>--no-meshcat</code>).</p>"
        )
    return (
        f'<p>The recorded Meshcat animation, seen from above: <a href="{name}">open '
        f"{name} full window</a>. It plays by itself; the time of the frame shown is in "
        "the top-left corner, a legend in the bottom-left and a scale bar in the "
        "bottom-right; the <em>Open Controls</em> panel has Animations &rarr; play / "
        "pause / time scrubber. Robots are boxes in their colours (black nose = front) "
        "over a pale halo, each inside the dark square of its slot; pale trails grow with "
        "the time; grey bars join the robots along the formation's outline; the dark disc "
        "with a bar is the virtual leader; obstacles are grey discs of their true radius "
        "inside a dashed grey ring at radius + the robot's footprint; a magenta disc marks "
        "the worst safety violation (if any; see Safety). A 3-D plant's replay opens "
        "with an oblique camera: drag to orbit, scroll to zoom.</p>"
        f'<iframe class="replay" src="{name}" title="Meshcat replay" loading="lazy">'
        "</iframe>"
    )


def movie_html(out_dir: str | Path) -> str:
    """The run's movie (`run --movie`, report/movie_render.py) as a video, or "" without one."""
    if not (Path(out_dir) / "movie.mp4").is_file():
        return ""
    gif = (
        ' and <a href="movie.gif">movie.gif</a> (for slides)'
        if (Path(out_dir) / "movie.gif").is_file()
        else ""
    )
    return (
        "<p>The top-down view from log.npz with trails, the time and a scale bar: "
        f'<a href="movie.mp4">movie.mp4</a>{gif}.</p>'
        '<video src="movie.mp4" controls muted style="max-width:100%"></video>'
    )


def links_html(out_dir: str | Path, names: Sequence[str]) -> str:
    """A list of links to those of `names` that exist in `out_dir`."""
    items = [
        f'<li><a href="{esc(n)}">{esc(n)}</a></li>' for n in names if (Path(out_dir) / n).is_file()
    ]
    return f"<ul>{''.join(items)}</ul>" if items else "<p>none</p>"


def metrics_table_html(metrics: dict, torque: dict | None = None) -> str:
    """The metrics of a run as an HTML table (Table 2 layout, `metrics.DISPLAY` units).

    One row per index: paper unit, each detection point f1..fN (or min / median / max
    over robots beyond MAX_ROBOT_COLUMNS robots), the mean f in paper units and in SI.
    Below: the steady-state means and the formation-level numbers.

    Args:
        metrics: the run's metrics (metrics.json).
        torque: the commanded and applied torque (`verdict.applied_torque`): the
            formation-level numbers then give both beside each other.
    """
    per, mean = metrics.get("per_robot", {}), metrics.get("mean", {})
    if not per:
        form = metrics.get("formation", {})
        start = form.get("tracking_start")
        when = f" (tracking starts at t = {_fmt(start)} s)" if start is not None else ""
        return (
            '<p class="note">No tracking phase in the simulated time, so no metrics'
            f"{esc(when)}. Run longer (<code>--duration</code>).</p>"
        )
    n = len(next(iter(per.values())))
    wide = n > MAX_ROBOT_COLUMNS
    cols = (
        ["min over robots", "median", "max over robots"]
        if wide
        else [f"f{i + 1}" for i in range(n)]
    )
    groups: dict[bool, list[str]] = {False: [], True: []}
    for d in DISPLAY:
        if d.name not in per:
            continue
        vals = [float("nan") if v is None else float(v) for v in per[d.name]]
        if wide:
            finite = sorted(v for v in vals if math.isfinite(v))
            shown = [finite[0], finite[len(finite) // 2], finite[-1]] if finite else [math.nan] * 3
        else:
            shown = vals
        m = mean.get(d.name)
        m = float("nan") if m is None else float(m)
        cells = [esc(d.label), esc(d.paper_unit)]
        cells += [_fmt(v * d.scale) for v in shown]
        si = f"{_fmt(m)} (fraction)" if d.unit == "1" else f"{_fmt(m)} {esc(d.unit)}"
        cells += [f"<strong>{_fmt(m * d.scale)}</strong>", si]
        row = "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>"
        groups[d.name in OF_MEAN_ERROR].append(row)
    tables = []
    for of_mean_error, rows in groups.items():
        if not rows:
            continue
        first = "Settling time" if of_mean_error else "Index"
        f_col = F_OF_MEAN_ERROR if of_mean_error else F_ROBOT_MEAN
        head = [first, "Paper unit", *cols, f_col, "f in SI units"]
        tables.append(
            "<table><thead><tr>"
            + "".join(f"<th>{esc(h)}</th>" for h in head)
            + "</tr></thead><tbody>"
            + "".join(rows)
            + "</tbody></table>"
        )
    table = "\n".join(tables)
    out = [
        "<p>Per robot (the paper's detection points f1..fN) and f over the tracking phase: "
        "f (robot mean) is the mean of f1..fN; for the settling times, f (of the mean "
        "error) is the settling time of the robot-averaged error (Fig. 8), not the mean "
        "of f1..fN. Definitions: <code>formation_drake/evaluation/metrics.py</code>.</p>",
        table,
    ]
    steady = metrics.get("steady") or {}
    form = metrics.get("formation", {})
    if steady:
        srows = [
            f"<tr><td>{esc(d.label)}</td><td>{esc(d.paper_unit)}</td>"
            f"<td>{_fmt(float(steady[d.name]) * d.scale if steady[d.name] is not None else None)}"
            "</td></tr>"
            for d in DISPLAY
            if d.name in steady
        ]
        out.append(
            f"<p>Steady state: the means f from t = {_fmt(form.get('steady_from'))} s.</p>"
            "<table><thead><tr><th>Index</th><th>Paper unit</th><th>f (robot mean)</th></tr>"
            f"</thead><tbody>{''.join(srows)}</tbody></table>"
        )
    if form:
        labels = {
            "min_distance": ("Minimum distance between robots, tracking phase", "m"),
            "max_abs_torque": (
                "Largest commanded wheel torque, tracking phase (before any limit)",
                "N m",
            ),
            "tracking_start": ("Tracking starts (end of initialization)", "s"),
            "averaged_from": ("Averages from", "s"),
            "duration": ("Tracking phase simulated", "s"),
        }
        frows = [
            (label, f"{_fmt(form[key])} {unit}")
            for key, (label, unit) in labels.items()
            if key in form
        ]
        if torque and torque.get("max_abs_applied") is not None:
            frows.append(
                (
                    "Largest wheel torque, whole run: commanded / applied",
                    f"{_fmt(torque.get('max_abs_commanded'))} N m / "
                    f"{_fmt(torque.get('max_abs_applied'))} N m",
                )
            )
        out.append(facts_html(frows))
    return "\n".join(out)


def safety_html(safety: dict, tracking_start: float) -> str:
    """Clearance and separation over the whole run (`formation_drake.evaluation.safety`).

    The warning lines of a violation first, then the minimum obstacle clearance and
    robot distance, overall and per phase, and the time spent in violation.
    """
    from formation_drake.evaluation.safety import violation_lines

    if not safety:
        return '<p class="note">No safety numbers for this run.</p>'
    warnings = violation_lines(safety, tracking_start)
    head = (
        "".join(f'<p class="note"><strong>Warning:</strong> {esc(w)}</p>' for w in warnings)
        if warnings
        else "<p>No violation: every robot kept its footprint out of every obstacle and "
        "every pair stayed at least the safety distance apart, at every logged sample.</p>"
    )

    def robot(key: str) -> str:
        v = safety.get(key)
        return "n/a" if v is None or not math.isfinite(float(v)) else f"f{int(v) + 1}"

    def measured(key: str) -> bool:
        v = safety.get(key)
        return v is not None and math.isfinite(float(v))

    rows = [
        ("Footprint radius (robot.footprint_radius)", f"{_fmt(safety.get('footprint_radius'))} m")
    ]
    # Only what the run has: a scenario without obstacles (or with one robot) gets one
    # line that says so instead of rows of n/a.
    if measured("min_obstacle_clearance"):
        obstacle = safety.get("obstacle_worst_obstacle")
        rows += [
            (
                "Minimum obstacle clearance (distance - influence radius - footprint)",
                f"{_fmt(safety.get('min_obstacle_clearance'))} m (robot "
                f"{robot('obstacle_worst_robot')}, world.obstacles[{int(obstacle)}], "
                f"t = {_fmt(safety.get('obstacle_worst_time'))} s)",
            ),
            (
                "... during initialization / tracking",
                f"{_fmt(safety.get('min_obstacle_clearance_initialization'))} m / "
                f"{_fmt(safety.get('min_obstacle_clearance_tracking'))} m",
            ),
            ("Time inside an obstacle", f"{_fmt(safety.get('obstacle_violation_time'))} s"),
        ]
    else:
        rows.append(("Obstacles", "none in this scenario (world.obstacles is empty)"))
    if measured("min_robot_distance"):
        rows += [
            (
                "Minimum distance between robots (whole run)",
                f"{_fmt(safety.get('min_robot_distance'))} m (robots "
                f"{robot('robot_worst_i')}, {robot('robot_worst_j')}, t = "
                f"{_fmt(safety.get('robot_worst_time'))} s; safety distance "
                f"{_fmt(safety.get('safety_distance'))} m)",
            ),
            (
                "... during initialization / tracking",
                f"{_fmt(safety.get('min_robot_distance_initialization'))} m / "
                f"{_fmt(safety.get('min_robot_distance_tracking'))} m",
            ),
            (
                "Time closer than the safety distance",
                f"{_fmt(safety.get('robot_violation_time'))} s",
            ),
        ]
    else:
        rows.append(("Distance between robots", "one robot: no pair to measure"))
    return head + facts_html(rows)


def run_summary(metrics: dict, tracking_start: float, notes: Sequence[str] = ()) -> str:
    """The run's summary in one line: settled (and when), safety, what is missing.

    Args:
        metrics: the run's metrics (metrics.json): mean settle_v / settle_w, safety.
        tracking_start: end of the initialization [s].
        notes: the run's notes (a figure not drawn, a reduced replay, ...).
    """
    from formation_drake.evaluation.safety import violation_lines

    mean = metrics.get("mean") or {}
    if not metrics.get("per_robot"):
        settled = f"no tracking phase (initialization ends at t = {_fmt(tracking_start)} s)"
    else:
        sv, sw = mean.get("settle_v"), mean.get("settle_w")
        ok = [v is not None and math.isfinite(float(v)) for v in (sv, sw)]
        if all(ok):
            settled = (
                f"settled: v after {_fmt(sv)} s, w after {_fmt(sw)} s of tracking "
                "(robot-averaged error inside its band)"
            )
        else:
            bad = [k for k, good in zip(("v", "w"), ok, strict=True) if not good]
            band = "its band" if len(bad) == 1 else "their bands"
            settled = f"NOT settled: {' and '.join(bad)} never stayed inside {band}"
    safety = metrics.get("safety") or {}
    lines = violation_lines(safety, tracking_start) if safety else []
    if not safety:
        safe = "safety: not measured"
    elif lines:
        safe = f"safety: {len(lines)} kind(s) of violation (see Safety)"
    else:
        safe = (
            f"safety: no violation (closest robots {_fmt(safety.get('min_robot_distance'))} m"
            + (
                f", obstacle clearance {_fmt(safety.get('min_obstacle_clearance'))} m"
                if safety.get("min_obstacle_clearance") is not None
                and math.isfinite(float(safety.get("min_obstacle_clearance")))
                else ""
            )
            + ")"
        )
    more = f"; {len(notes)} note(s) below" if notes else ""
    return f"{settled}; {safe}{more}."


def markdown_to_html(text: str) -> str:
    """Markdown (CommonMark with GitHub pipe tables) as HTML, by markdown-it-py.

    Raw HTML inside the Markdown is escaped, not passed through; a text that starts with
    "<" is taken as HTML already and returned as it is.
    """
    if text.lstrip().startswith("<"):
        return text
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False}).enable("table").render(text)


def strip_title(markdown: str, title: str) -> str:
    """`markdown` without a first line "# <title>" (the page shows the title itself)."""
    lines = markdown.lstrip("\n").split("\n")
    if lines and lines[0].strip() == f"# {title}".strip():
        return "\n".join(lines[1:]).lstrip("\n")
    return markdown


# ---------------------------------------------------------------------------------------
# The two pages
# ---------------------------------------------------------------------------------------


def _disturbance_text(s: object) -> str:
    d = s.disturbance
    if d.scale == 0:
        return "none"
    phase = ", seeded random phase per robot" if randomization.random_phase(s) else ""
    return (
        f"{d.scale:g} x (d_R = sin {d.frequency:g}t + cos {d.frequency:g}t, "
        f"d_L = sin {d.frequency:g}t - cos {d.frequency:g}t) N m{phase}"
    )


def _environment_text(s: object, torque: dict | None = None) -> str:
    """Noise, delay and every torque limit in force (the plant's own included)."""
    e = s.environment
    parts = []
    if any(v > 0 for v in e.sensor_noise):
        parts.append(f"sensor noise std {list(e.sensor_noise)}")
    if e.actuation_delay:
        parts.append("one-sample actuation delay")
    limits = list((torque or {}).get("limits", []))
    if not limits and e.torque_limit > 0:
        limits = [f"torque limit {e.torque_limit:g} N m"]
    parts += limits
    return ", ".join(parts) if parts else "ideal (no noise, delay or torque limit)"


def verdict_html(verdict: Sequence[str]) -> str:
    """The verdict line at the top of a run's page: failed (and why) or nothing."""
    if not verdict:
        return ""
    items = "".join(f"<li>{esc(v)}</li>" for v in verdict)
    return (
        '<div class="verdict"><p><strong>Verdict: this run failed.</strong> It ended '
        f"without an error, but:</p><ul>{items}</ul></div>"
    )


def missing_outputs_html(missing: Sequence[str]) -> str:
    """A note listing the optional outputs that could not be written, and why."""
    if not missing:
        return ""
    items = "".join(f"<li>{esc(m)}</li>" for m in missing)
    return f'<div class="note"><p><strong>Missing outputs:</strong></p><ul>{items}</ul></div>'


def binding_limit(limits: Sequence[tuple[str, float]]) -> tuple[str, float] | None:
    """The tightest of the torque limits in force, the one that decides the applied
    torque (docs/failures.md "A failed run says so"); None without a limit.

    Args:
        limits: `verdict.torque_limits`: (description, limit on the logged wheel torque
            u [N m]) of each limit in force.
    """
    return min(limits, key=lambda lim: lim[1]) if limits else None


def torque_table_html(torque: dict, limits: Sequence[tuple[str, float]] = ()) -> str:
    """Commanded and applied wheel torque side by side, with the limit that binds.

    The commanded torque is the controller's output u; the applied one is u clipped to
    the tightest limit in force (docs/failures.md "A failed run says so"), so a run at
    its plant's motor limit shows both numbers in one row.

    Args:
        torque: `verdict.applied_torque` (max_abs_commanded, max_abs_applied,
            saturated_share).
        limits: `verdict.torque_limits` of the run.
    """
    bind = binding_limit(limits)
    if bind is None:
        limit = "none: no torque limit in force"
    else:
        others = [d for d, _ in limits if d != bind[0]]
        limit = f"{_fmt(bind[1])} N m on u: {bind[0]}" + (
            f" (also in force: {'; '.join(others)})" if others else ""
        )
    share = torque.get("saturated_share")
    at = (
        f"{100 * float(share):.0f} % of the tracking phase"
        if share is not None and math.isfinite(float(share))
        else "n/a (no limit)"
        if bind is None
        else "n/a (no tracking phase)"
    )
    head = ["Wheel torque", "commanded (controller)", "applied (plant)", "binding limit"]
    head.append("at the limit")
    row = [
        "largest |u|, whole run",
        f"{_fmt(torque.get('max_abs_commanded'))} N m",
        f"{_fmt(torque.get('max_abs_applied'))} N m",
        limit,
        at,
    ]
    return (
        '<table class="torque"><thead><tr>'
        + "".join(f"<th>{esc(h)}</th>" for h in head)
        + "</tr></thead><tbody><tr>"
        + "".join(f"<td>{esc(c)}</td>" for c in row)
        + "</tr></tbody></table>"
    )


def run_outcome(metrics: dict, verdict: Sequence[str]) -> str:
    """The run's outcome in a word for its title (docs/visualization.md, "The run
    page"): "FAILED" (a verdict line), "no tracking phase" (nothing to judge) or "ok".

    Args:
        metrics: the run's metrics (an empty per_robot: no tracking phase).
        verdict: `verdict.run_verdict`'s lines.
    """
    if verdict:
        return "FAILED"
    if not metrics.get("per_robot"):
        return "no tracking phase"
    return "ok"


def torque_text(torque: dict) -> str:
    """Largest commanded and applied wheel torque, and the time at the limit."""
    commanded, applied = torque.get("max_abs_commanded"), torque.get("max_abs_applied")
    text = f"largest commanded {_fmt(commanded)} N m, largest applied {_fmt(applied)} N m"
    share = torque.get("saturated_share")
    if share is not None and math.isfinite(float(share)):
        text += f"; at the limit {100 * float(share):.0f} % of the tracking phase"
    return text


def write_run_page(
    out_dir: str | Path,
    scenario: object,
    result: object,
    allocation_text: str,
    figures: Sequence[str] = RUN_FIGURES,
    notes: Sequence[str] = (),
    files: Sequence[str] = RUN_DATA_FILES,
    verdict: Sequence[str] = (),
    missing: Sequence[str] = (),
    torque: dict | None = None,
    limits: Sequence[tuple[str, float]] = (),
    captions: dict[str, str] | None = None,
) -> Path:
    """Write the run's index.html into `out_dir` (after every other file of the run).

    The title names the scenario, the controller, the plant and the outcome
    (`run_outcome`); the first screen holds the verdict, the commanded and applied
    torque beside the binding limit, then the trajectory figure.

    Args:
        out_dir: the run's folder; every link of the page is relative to it.
        scenario: the `Scenario` that ran (name, description, controller).
        result: its `RunResult` (metrics, timing, seed, number of robots).
        allocation_text: the allocation summary that `run` prints.
        figures: figure files to show, in order; a missing one becomes a note.
        notes: extra remarks shown near the top (e.g. a figure that was skipped).
        files: result files to link.
        verdict: why the run failed
            (`formation_drake.evaluation.verdict.run_verdict`), shown first.
        missing: the optional outputs that could not be written, one line each.
        torque: the commanded and applied torque (`verdict.applied_torque`).
        limits: the torque limits in force (`verdict.torque_limits`).
        captions: a caption per figure that describes what this run's figure shows
            (default FIGURE_CAPTIONS).

    Returns:
        The path of index.html.
    """
    s, r = scenario, result
    c = s.controller
    plant = getattr(r, "plant", s.plant.name)
    title = f"{s.name}: {r.controller} on the {plant} plant"
    params = describe_params(c.params)
    plant_params = describe_params(s.plant.params)
    facts = [
        ("Scenario", s.name),
        ("Description", s.description or "(none)"),
        (
            "Controller",
            f"{r.controller} at {c.rate_hz:g} Hz"
            + (f"; params {params}" if params else "; its default params"),
        ),
        ("Plant", plant + (f"; params {plant_params}" if plant_params else "")),
        ("Robots", r.num_robots),
        ("Seed", r.seed),
        ("Seed changes", randomization.describe(s)),
        ("Simulated", f"{r.duration:g} s of {s.simulation.duration:g} s planned"),
        ("Wall time", f"{r.wall_time:.2f} s (real-time factor {r.realtime_factor:.2f})"),
        ("Disturbance", _disturbance_text(s)),
        ("Environment", _environment_text(s, torque)),
    ]
    if torque:
        facts.append(("Wheel torque", torque_text(torque)))
    sf = r.metrics.get("safety_filter")
    if sf:
        facts.append(
            ("Safety filter", safety_filter_text(sf, r.safety_filter, s.safety_filter.params))
        )
    overview = facts_html(facts)
    # The first screen: the verdict and the torque against its limit, then the figure
    # that answers "did it work", then the notes; the tables follow.
    first, rest = list(figures[:1]), list(figures[1:])
    summary = run_summary(r.metrics, r.tracking_start, notes)
    captions = {**FIGURE_CAPTIONS, **(captions or {})}
    result_body = (
        verdict_html(verdict)
        + f'<p class="verdict">{esc(summary)}</p>'
        + (torque_table_html(torque, limits) if torque else "")
        + missing_outputs_html(missing)
        + f'<div class="first">{figures_html(out_dir, first, captions)}</div>'
    )
    if notes:
        result_body += "".join(f'<p class="note">{esc(n)}</p>' for n in notes)
    sections = [
        Section("Result", result_body, "result"),
        Section("Metrics (Table 2 layout)", metrics_table_html(r.metrics, torque), "metrics"),
        Section("Safety", safety_html(r.metrics.get("safety", {}), r.tracking_start), "safety"),
        Section("More figures", figures_html(out_dir, rest, captions), "figures"),
        Section("Meshcat replay", replay_html(out_dir), "replay"),
        *([Section("Movie", movie_html(out_dir), "movie")] if movie_html(out_dir) else []),
        Section("Diagram", diagram_html(out_dir), "diagram"),
        Section("Run", overview, "run"),
        Section("Allocation (Sec. 3.1)", f"<pre>{esc(allocation_text)}</pre>", "allocation"),
        Section("Files", links_html(out_dir, files), "files"),
    ]
    subtitle = s.description or ""
    outcome = run_outcome(r.metrics, verdict)
    return write_page(out_dir, title, sections, subtitle=subtitle, outcome=outcome)


def safety_filter_text(sf: dict, name: str | None, params: dict | None = None) -> str:
    """One line of what the run's safety filter did (metrics.json's safety_filter group)."""
    given = describe_params(params or {})

    def num(key: str, fmt: str) -> str:
        x = sf.get(key)
        return format(x, fmt) if isinstance(x, int | float) and x == x else "n/a"

    return (
        f"{name}"
        + (f" (params {given})" if given else "")
        + f": acted in {num('intervened_share', '.1%')} of the control samples; "
        f"|u - u_nom| mean {num('mean_correction', '.3g')}, largest "
        f"{num('max_correction', '.3g')} N m; smallest barrier value "
        f"{num('min_barrier', '.3g')}; infeasible in {num('infeasible_samples', 'g')} "
        f"samples; {num('time_per_tick_us', '.1f')} us per tick"
    )


def write_comparison_page(
    out_dir: str | Path,
    title: str,
    table: str,
    figures: Sequence[str] = (),
    intro: str = "",
    captions: dict[str, str] | None = None,
    links: Sequence[str] = (),
    name: str = PAGE_NAME,
    verdict: str = "",
    runs: Sequence[tuple[str, str]] = (),
    outcome: str = "",
) -> Path:
    """Write the index.html of a comparison (`compare`) into `out_dir`.

    Args:
        out_dir: the comparison's folder; figure and link names are relative to it.
        title: page title, e.g. "triangle_line: fsmc vs fagntsmc, 10 seeds".
        table: the comparison as Markdown (e.g. comparison.md: its "# <title>" line is
            dropped, the page has the title) or as HTML (anything starting with "<").
        figures: image file names in `out_dir`, shown in order (missing ones noted).
        intro: Markdown shown above the table, for what `table` does not say already.
        captions: optional caption per figure name.
        links: further files in `out_dir` to link (CSV, JSON, the runs' pages).
        name: the page's file name.
        verdict: one line shown under the first figure (`comparison_verdict`).
        runs: (label, relative folder) of each per-seed run, linked in "Runs".
        outcome: the badge after the title (`comparison.comparison_outcome`).

    Returns:
        The path written.

    The page opens with the verdict and the first figure (the one that answers "which
    is better"), then the tables, the other figures, the runs and the files.
    """
    sections = []
    table = strip_title(table, title)
    body = (markdown_to_html(intro) + "\n" if intro else "") + markdown_to_html(table)
    captions = captions or {}
    if figures:
        # The verdict first, on the first screen, then the figure that answers "which is
        # better".
        head = f'<p class="verdict">{esc(verdict)}</p>' if verdict else ""
        head += f'<div class="first">{figures_html(out_dir, figures[:1], captions)}</div>'
        sections.append(Section("Result", head, "result"))
    sections.append(Section("Tables", body, "results"))
    if len(figures) > 1:
        more = figures_html(out_dir, figures[1:], captions)
        sections.append(Section("More figures", more, "figures"))
    if runs:
        items = "".join(
            f'<li><a href="{esc(path)}/">{esc(label)}</a></li>' for label, path in runs
        )
        sections.append(
            Section(
                "Runs",
                "<p>One folder per controller and seed, with its <code>log.npz</code> "
                f'(the format of <code>run</code>):</p><ul class="runs">{items}</ul>',
                "runs",
            )
        )
    if links:
        sections.append(Section("Files", links_html(out_dir, links), "files"))
    return write_page(out_dir, title, sections, name=name, outcome=outcome)
