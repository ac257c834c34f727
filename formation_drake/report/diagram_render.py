"""The Drake diagram as Graphviz DOT and, when Graphviz's `dot` is installed, SVG.

Two styles:

* ``paper`` (default): the closed loop as the paper draws it (Fig. 4 three closed loops,
  Fig. 6 fuzzy sliding-mode structure), computed from the built Diagram by
  `report.signal_flow`: four clusters, one row each from top to bottom, so that the
  picture fits a page's width (allocation and virtual leader; outer position loop;
  speed loops with the gain scheduler; torque mix, plant and disturbance), signals left
  to right inside a row, short block names, port names and signal sizes (`5N`) on the
  edges (inside a row the paper's symbol only), the measured state fed back up the
  right-hand side, no label at an arrowhead, logging sinks and visualizers hidden.
* ``drake``: Drake's own `Diagram.GetGraphvizString` (every port of every system).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

from formation_drake.atomic_io import atomic_path, write_text
from formation_drake.report.signal_flow import SignalFlow, edge_port_name, signal_flow

if TYPE_CHECKING:
    from pydrake.systems.framework import Diagram

# The two styles of the picture (`diagram --style`).
STYLES = ("paper", "drake")

MISSING_DOT = (
    "{svg}: not drawn, Graphviz's `dot` is not installed (install it with "
    "`apt-get install graphviz`); {dot} is there"
)


class GraphvizError(RuntimeError):
    """Graphviz's `dot` is there but failed (a broken or half-installed Graphviz)."""


# Titles and paper references of the built-in blocks (a user's block gets its own name
# and class). Keys are system names as builder/ adds them.
BLOCK_LABELS = {
    "target_allocator": ("Target allocator", "Sec. 3.1, Eq. (1)-(3)"),
    "virtual_leader": ("Virtual leader", "q_d, u_d"),
    "position_loop": ("Position loop", "outer loop, Eq. (10)"),
    "linear_speed_loop": ("Linear speed loop", "middle loop, SMC Eq. (13)-(16)"),
    "angular_speed_loop": ("Angular speed loop", "inner loop, SMC Eq. (13)-(16)"),
    "fagntsmc_linear_speed_loop": ("Linear speed loop", "middle loop, FAGNTSMC"),
    "fagntsmc_angular_speed_loop": ("Angular speed loop", "inner loop, FAGNTSMC"),
    "fuzzy_gain_scheduler": ("Fuzzy gain scheduler", "q(t) from s, Eq. (16)"),
    "constant_linear_switching_gain": ("Constant gain q_v", "smc / smc_sat"),
    "constant_angular_switching_gain": ("Constant gain q_ω", "smc / smc_sat"),
    "torque_sum_difference": ("mux", "[u_S; u_D]"),
    "wheel_torque_mix": ("Wheel torque mix", "u_R,L = (u_S ± u_D) / 2"),
    "cbf_safety_filter": ("Safety filter", "cbf: barrier certificates, QP per robot"),
    "actuation_delay": ("Actuation delay", "one control period"),
    "torque_limit": ("Torque limit", "saturation"),
    "wheeled_robot_plant": ("Wheeled robot plant", "Eq. (7)-(9)"),
    "disturbance_source": ("Disturbance", "d_R, d_L"),
    "sensor_noise": ("Sensor noise", "Gaussian"),
    "sensor_noise_std": ("Noise std", "gain"),
    "measured_state": ("Measured state", "state + noise"),
}
# Paper symbols of the built-in port names, printed under the port name on an edge.
PORT_SYMBOLS = {
    "allocation": "assignment, paths",
    "reference": "q_d, u_d per slot",
    "linear_velocity_command": "v_c",
    "angular_velocity_command": "ω_c",
    "linear_sliding_variable": "s_v, s_v'",
    "angular_sliding_variable": "s_ω, s_ω'",
    "linear_switching_gain": "q_v(t)",
    "angular_switching_gain": "q_ω(t)",
    "torque_sum": "u_S",
    "torque_difference": "u_D",
    "wheel_torque": "u_R, u_L",
    "disturbance": "d_R, d_L",
    "state": "x, y, θ, v, ω",
    "robot_state": "x, y, θ, v, ω",
}
# Fill and frame colours of the clusters (4: a safety filter's, "plant": the plant's
# side, the last stage), and of the feedback edges.
CLUSTER_COLORS = {
    1: ("#f3f6fb", "#8da4c4"),
    2: ("#f4faf3", "#8fb58a"),
    3: ("#fbf6ee", "#c9a46a"),
    4: ("#fdf1f0", "#c98a84"),
    "plant": ("#f7f3f8", "#a48bb0"),
}
FEEDBACK_COLOR = "#b03a2e"


def _q(text: str) -> str:
    """A DOT double-quoted string."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _h(text: str) -> str:
    """Text for a DOT HTML-like label."""
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def block_label(flow: SignalFlow, name: str) -> tuple[str, str]:
    """(title, subtitle) of a block: the built-in table, else its name and class."""
    if name in BLOCK_LABELS:
        return BLOCK_LABELS[name]
    b = flow.blocks[name]
    title = name.replace("_", " ").strip() or b.type_name
    title = title[:1].upper() + title[1:]
    sub = b.type_name
    if b.num_subsystems:
        k = b.num_subsystems
        sub += f" (Diagram of {k} system{'' if k == 1 else 's'})"
    return title, sub


def _edge_label(flow: SignalFlow, g, short: bool = False) -> str:
    port = edge_port_name(g)
    if short and (PORT_SYMBOLS.get(g.src_port) or PORT_SYMBOLS.get(g.dst_port)):
        port = ""
    sym = PORT_SYMBOLS.get(g.src_port) or PORT_SYMBOLS.get(g.dst_port, "")
    size = flow.size_text(g.size)
    lines = [port] if port else []
    tail = " · ".join(x for x in (sym, size) if x)
    if tail:
        lines.append(tail)
    return "\\n".join(_q(x)[1:-1] for x in lines)


def paper_dot(diagram: Diagram, num_robots: int | None = None) -> str:
    """Graphviz source of `diagram` in the paper's layout (Fig. 4 and Fig. 6).

    Computed from the built Diagram's systems and connections (`signal_flow`), so a
    user's block lands in the cluster of its place in the loop. The DOT text lists the
    clusters in stage order 1..4 and the forward edges in signal order, then the
    feedback edges (the measured state), which leave and enter the blocks at their
    bottom (`:s`) and do not constrain the left-to-right layout.
    """
    flow = signal_flow(diagram, num_robots)
    ids = {b: f"b{k}" for k, b in enumerate(flow.order)}
    out = [
        f"digraph {_q(diagram.get_name() or 'diagram')} {{",
        "  graph [rankdir=TB, newrank=true, splines=spline, forcelabels=true, nodesep=0.2, "
        'ranksep=0.5, fontname="Helvetica", fontsize=12, labeljust=l, pad=0.25, '
        # "\\l" ends a left-justified line of the caption (not escaped by _q).
        f"label={_q(_caption(flow)).replace(chr(92) * 2 + 'l', chr(92) + 'l')}, labelloc=b];",
        '  node [shape=box, style="rounded,filled", fillcolor=white, color="#444444", '
        'fontname="Helvetica", fontsize=11, margin="0.12,0.05"];',
        '  edge [fontname="Helvetica", fontsize=8, arrowsize=0.6, color="#333333"];',
    ]
    for k, title in flow.titles.items():
        members = flow.blocks_in(k)
        if not members:
            continue
        fill, frame = CLUSTER_COLORS["plant" if k == flow.plant_stage else k]
        out.append(f"  subgraph cluster_{k} {{")
        heading = _h(title[:1].upper() + title[1:])
        out.append(
            f'    label=<<B>{k}  {heading}</B>>; style="rounded,filled"; '
            f'fillcolor="{fill}"; color="{frame}"; fontsize=11; labelloc=t;'
        )
        for b in members:
            t, sub = block_label(flow, b)
            label = f'<<B>{_h(t)}</B><BR/><FONT POINT-SIZE="8">{_h(sub)}</FONT>>'
            extra = ", penwidth=2" if flow.role[b] == "plant" else ""
            out.append(f"    {ids[b]} [label={label}, tooltip={_q(b)}{extra}];")
        out.append("  }")
    rank_of = _ranks(flow)
    # One row per stage, top to bottom (so the picture fits a page's width), the last
    # stage in two: torque mix, actuation and plant, then under them what only the
    # plant's side has (exogenous sources such as the disturbance, and sensing). Inside
    # a row the blocks run left to right in the order of their columns (`_ranks`).
    top_down = _column_order(flow)

    def row_key(b: str) -> int:
        under = flow.stage[b] == flow.plant_stage and flow.role[b] in ("environment", "sensing")
        return 2 * flow.stage[b] + under

    rows = [
        sorted(
            (b for b in top_down if row_key(b) == k),
            key=lambda b: (rank_of[b], top_down.index(b)),
        )
        for k in sorted({row_key(b) for b in top_down})
    ]
    for k, row in enumerate(rows):
        out.append(f"  {{rank=same; {'; '.join(ids[b] for b in row)};}}")
        for a, b in zip(row, row[1:], strict=False):
            out.append(f"  {ids[a]} -> {ids[b]} [style=invis, weight=4];")
        if k:  # rows start at the same left edge
            out.append(f"  {ids[rows[k - 1][0]]} -> {ids[row[0]]} [style=invis, weight=8];")
    columns = rows
    for g in flow.signals:
        if g in flow.feedback:
            continue
        attrs = [f"tooltip={_q(_edge_tip(g))}"]
        if flow.stage[g.src] == flow.stage[g.dst]:
            # Inside a row: a flat edge, labelled at its middle (never at its arrowhead);
            # the row's order is set above, so the edge does not constrain it.
            # Its label is the paper's symbol and size only (the port name is in the
            # tooltip), so that a row stays narrow.
            attrs = [f'label="{_edge_label(flow, g, short=True)}"', "constraint=false", *attrs]
        else:
            attrs.insert(0, f'label="{_edge_label(flow, g)}"')
            if flow.role[g.src] != "environment":
                attrs.append("weight=6")  # the main line straight: reference -> plant
        out.append(f"  {ids[g.src]} -> {ids[g.dst]} [{', '.join(attrs)}];")
    out += _feedback_buses(flow, ids, rank_of, columns)
    out.append("}")
    return "\n".join(out) + "\n"


def _edge_tip(g) -> str:
    return f"{g.src}.{g.src_port} -> {g.dst}.{g.dst_port}"


def _is_forward(flow: SignalFlow, g) -> bool:
    return (
        g not in flow.feedback
        and g.src != g.dst
        and "gain_scheduler" not in (flow.role[g.src], flow.role[g.dst])
    )


def _ranks(flow: SignalFlow) -> dict[str, int]:
    """Column of each block: forward signals run left to right, stage by stage.

    A block's column is one past its forward predecessors' and at least one past every
    block of an earlier stage; a source (no forward input) sits just left of the block
    it feeds (the disturbance beside the plant). The gain scheduler shares the column
    of the speed loops it serves (Fig. 6: s -> q(t) -> s closes inside the column).
    """
    forward = [g for g in flow.signals if _is_forward(flow, g)]
    preds = {b: {g.src for g in forward if g.dst == b} for b in flow.order}
    succs = {b: {g.dst for g in forward if g.src == b} for b in flow.order}
    rank: dict[str, int] = {}
    floor = 0
    for k in sorted(set(flow.stage.values())):
        members = [b for b in flow.order if flow.stage[b] == k]
        for _ in range(len(members) + 1):
            for b in members:
                before = [rank[p] + 1 for p in preds[b] if p in rank]
                rank[b] = max([floor, *before])
        for b in members:
            if not preds[b] and succs[b] and all(s in rank for s in succs[b]):
                rank[b] = max(floor, min(rank[s] for s in succs[b]) - 1)
        for b in members:
            if flow.role[b] == "gain_scheduler":
                served = [g.dst for g in flow.signals if g.src == b and g.dst in rank]
                served += [g.src for g in flow.signals if g.dst == b and g.src in rank]
                served = [x for x in served if flow.role[x] == "speed_loop"]
                if served:
                    rank[b] = min(rank[x] for x in served)
        floor = max(rank[b] for b in members) + 1
    return rank


def _column_order(flow: SignalFlow) -> list[str]:
    """Blocks in their top-to-bottom order: a scheduler serving several speed loops
    between the first two, one serving a single loop (a constant gain) just above it, so
    the lowest block of the speed column is a loop that takes the feedback from below;
    the rest in signal order."""
    speed = [b for b in flow.order if flow.role[b] == "speed_loop"]
    order = [b for b in flow.order if flow.role[b] != "gain_scheduler"]
    for sched in (b for b in flow.order if flow.role[b] == "gain_scheduler"):
        served = [x for x in speed if any({g.src, g.dst} == {sched, x} for g in flow.signals)]
        if not served:
            order.append(sched)
            continue
        first = order.index(served[0])
        order.insert(first + 1 if len(served) > 1 else first, sched)
    return order


def _feedback_buses(
    flow: SignalFlow, ids: dict[str, str], rank: dict[str, int], rows: list[list[str]]
) -> list[str]:
    """The measured state fed back up the right-hand side: one bus per feedback source.

    Each bus is a chain of junction points, one at the right end of each row (stage)
    that reads the signal, running from the source's row up to the top; each consumer
    takes a branch from its row's junction into its right side if it ends its row, else
    into its top side, above its row (so no branch crosses a block). The chain is
    written as top-to-bottom edges drawn backwards (`dir=back`), so that it keeps the
    rows of the forward layout.
    """
    row_of = {b: k for k, row in enumerate(rows) for b in row}
    out: list[str] = []
    sources: dict[tuple[str, str], list] = {}
    for g in flow.signals:
        if g in flow.feedback:
            sources.setdefault((g.src, g.src_port), []).append(g)
    previous: list[str] = []
    for k, ((src, _port), sigs) in enumerate(sources.items()):
        by_row: dict[int, list] = {}
        for g in sigs:
            by_row.setdefault(row_of[g.dst], []).append(g)
        junctions = []
        for r in sorted(by_row):
            j = f"fb{k}_{r}"
            junctions.append(j)
            out.append(f'  {j} [shape=point, width=0.06, color="{FEEDBACK_COLOR}"];')
            out.append(f"  {{rank=same; {j}; {ids[rows[r][0]]};}}")
            # At the row's right end, right of any earlier bus.
            left = previous[r] if r < len(previous) and previous[r] else ids[rows[r][-1]]
            out.append(f"  {left} -> {j} [style=invis, weight=0];")
            last = max((g.dst for g in by_row[r]), key=rows[r].index)
            for g in by_row[r]:
                # Into the right side of the row's last consumer when nothing sits to
                # its right, else from above.
                side = "e" if g.dst == last and rows[r][-1] == last else "n"
                out.append(
                    f'  {j} -> {ids[g.dst]}:{side} [color="{FEEDBACK_COLOR}", '
                    f"constraint=false, tooltip={_q(_edge_tip(g))}];"
                )
        previous = [f"fb{k}_{r}" if r in by_row else "" for r in range(len(rows))]
        label = _edge_label(flow, sigs[0])
        chain = [*junctions, f"{ids[src]}:s"]
        for a, b in zip(chain, chain[1:], strict=False):
            lab = f', xlabel="{label}", fontcolor="{FEEDBACK_COLOR}"' if b == chain[-1] else ""
            out.append(
                f'  {a} -> {b} [dir=back, arrowtail=none, color="{FEEDBACK_COLOR}", '
                f"penwidth=1.4, weight=0{lab}];"
            )
    return out


def _caption(flow: SignalFlow) -> str:
    n = f"N = {flow.num_robots} robots; " if flow.num_robots else ""
    return (
        f"{n}signal sizes in multiples of N; red: the measured state fed back\\l"
        "(Fig. 4: outer position, middle linear-speed and inner angular-speed loops)\\l"
    )


def drake_dot(diagram: Diagram) -> str:
    """Drake's own Graphviz source of the diagram (`GetGraphvizString`, one level)."""
    return diagram.GetGraphvizString(max_depth=1)


def diagram_dot(diagram: Diagram, style: str = "paper", num_robots: int | None = None) -> str:
    """Graphviz source of the diagram in `style` (STYLES: paper | drake)."""
    if style == "drake":
        return drake_dot(diagram)
    if style != "paper":
        raise ValueError(f"style: unknown diagram style {style!r} (known: {', '.join(STYLES)})")
    return paper_dot(diagram, num_robots)


def render_svg(dot_path: Path, svg_path: Path) -> Path | None:
    """`dot -Tsvg` of `dot_path` into `svg_path` atomically; None without Graphviz.

    Raises:
        GraphvizError: `dot` exists but exits non-zero or cannot be started; the message
            is one line naming its status and first line of stderr.
    """
    exe = shutil.which("dot")
    if exe is None:
        return None
    with atomic_path(svg_path) as tmp:
        try:
            proc = subprocess.run(
                [exe, "-Tsvg", str(dot_path), "-o", str(tmp)], capture_output=True, text=True
            )
        except OSError as e:
            raise GraphvizError(
                f"{svg_path.name}: not drawn, Graphviz's {exe} cannot be started "
                f"({e.strerror or e}); check the Graphviz install (`dot -V`); "
                f"{dot_path.name} is there"
            ) from None
        if proc.returncode != 0:
            said = next((ln.strip() for ln in proc.stderr.splitlines() if ln.strip()), "")
            raise GraphvizError(
                f"{svg_path.name}: not drawn, Graphviz's {exe} exited with status "
                f"{proc.returncode}" + (f" ({said})" if said else "") + "; check the "
                f"Graphviz install (`dot -V`, `apt-get install --reinstall graphviz`); "
                f"{dot_path.name} is there"
            )
    return svg_path


def write_diagram(
    diagram: Diagram,
    out_dir: str | Path,
    stem: str = "diagram",
    style: str = "paper",
    num_robots: int | None = None,
    quiet: bool = False,
    warnings: list[str] | None = None,
) -> list[Path]:
    """Write `<stem>.dot` and, if `dot` works, `<stem>.svg`; returns the written paths.

    Graphviz missing or failing does not fail the call: the reason (one line) is
    appended to `warnings` when given, else printed as a ``warning:`` line on stderr
    (unless quiet); the DOT file is written either way.
    """
    import sys

    out = Path(out_dir)
    dot_path = write_text(out / f"{stem}.dot", diagram_dot(diagram, style, num_robots))
    try:
        svg = render_svg(dot_path, out / f"{stem}.svg")
        problem = MISSING_DOT.format(svg=f"{stem}.svg", dot=dot_path) if svg is None else None
    except GraphvizError as e:
        svg, problem = None, str(e)
    if problem is None:
        return [dot_path, svg]
    if warnings is not None:
        warnings.append(problem)
    elif not quiet:
        print(f"warning: {problem}", file=sys.stderr)
    return [dot_path]
