"""The paper-style diagram (Fig. 4/6) is computed from the built Diagram, for any block."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from formation_drake.builder import build_diagram
from formation_drake.report.diagram_render import diagram_dot
from formation_drake.report.signal_flow import signal_flow

NODE = re.compile(r'^\s+(b\d+) \[label=.*tooltip="([^"]+)"', re.M)
EDGE = re.compile(r"^  (\w+)(?::\w)? -> (\w+)(?::\w)? \[(.*)\];$", re.M)
CLUSTER = re.compile(r"subgraph cluster_(\d) \{\n(.*?)\n  \}", re.S)


def parse(dot: str) -> tuple[list[tuple[int, list[str]]], list[tuple[str, str, str]]]:
    """(stage, block names) per cluster in text order; (src, dst, attrs) per visible edge."""
    names = dict(NODE.findall(dot))
    clusters = [
        (int(k), [names[i] for i, _ in NODE.findall(body)]) for k, body in CLUSTER.findall(dot)
    ]
    edges = [
        (names.get(a, a), names.get(b, b), attrs)
        for a, b, attrs in EDGE.findall(dot)
        if "style=invis" not in attrs
    ]
    return clusters, edges


def test_fsmc_reads_like_fig4_and_fig6_stage_by_stage(short_scenario) -> None:
    built = build_diagram(
        short_scenario("triangle_curve", duration=1.0), "fsmc", with_loggers=True
    )
    dot = diagram_dot(built.diagram)
    clusters, edges = parse(dot)
    assert clusters == [
        (1, ["target_allocator", "virtual_leader"]),
        (2, ["position_loop"]),
        (3, ["linear_speed_loop", "angular_speed_loop", "fuzzy_gain_scheduler"]),
        (4, ["disturbance_source", "torque_sum_difference", "wheel_torque_mix",
             "wheeled_robot_plant"]),
    ]  # fmt: skip
    # The log sinks (and their muxes) are hidden: the view equals the one built without.
    assert "log_" not in dot
    assert dot == diagram_dot(
        build_diagram(
            short_scenario("triangle_curve", duration=1.0), "fsmc", with_loggers=False
        ).diagram
    )
    # Forward edges in signal order, the main line first to last, then the feedback.
    pairs = [(a, b) for a, b, _ in edges]
    main_line = [
        ("target_allocator", "virtual_leader"),
        ("virtual_leader", "position_loop"),
        ("position_loop", "linear_speed_loop"),
        ("linear_speed_loop", "torque_sum_difference"),
        ("torque_sum_difference", "wheel_torque_mix"),
        ("wheel_torque_mix", "wheeled_robot_plant"),
    ]
    idx = [pairs.index(p) for p in main_line]
    assert idx == sorted(idx)
    feedback = [k for k, (_, _, attrs) in enumerate(edges) if "#b03a2e" in attrs]
    assert feedback and min(feedback) > max(idx)
    assert all(k in feedback for k in range(min(feedback), len(edges)))
    # The measured state leaves the plant at its bottom and runs back through one
    # junction per column to the allocator, the position loop and both speed loops.
    assert re.search(r"  fb0_\d+ -> b\d+:s \[dir=back.*label=\"state", dot)
    into = {b for a, b, _ in edges if a.startswith("fb") and not b.startswith("fb")}
    into.discard("wheeled_robot_plant")  # the trunk's end (drawn backwards)
    assert into == {"target_allocator", "position_loop", "linear_speed_loop",
                    "angular_speed_loop"}  # fmt: skip
    # Port names and sizes in multiples of N on the edges; short block names.
    assert 'label="reference\\nq_d, u_d per slot · 5N"' in dot
    assert 'label="torque_sum\\nu_S · N"' in dot
    # Inside a row (the speed loops and their scheduler) the paper's symbol only, at the
    # edge's middle: no label sits on an arrowhead anywhere.
    assert 'label="s_v, s_v\' · 2N"' in dot
    assert "headlabel" not in dot and "taillabel" not in dot
    assert "<B>Position loop</B>" in dot and "formation_drake.systems" not in dot


@pytest.mark.parametrize(
    ("controller", "stage3"),
    [
        ("smc", ["constant_linear_switching_gain", "linear_speed_loop",
                 "constant_angular_switching_gain", "angular_speed_loop"]),
        ("fagntsmc", ["fagntsmc_linear_speed_loop", "fagntsmc_angular_speed_loop"]),
    ],
)  # fmt: skip
def test_other_controllers_keep_the_four_stages(
    controller: str, stage3: list[str], short_scenario
) -> None:
    clusters, _ = parse(
        diagram_dot(
            build_diagram(short_scenario("triangle_curve", duration=1.0), controller).diagram
        )
    )
    assert [k for k, _ in clusters] == [1, 2, 3, 4]
    assert sorted(dict(clusters)[3]) == sorted(stage3)


def test_noise_delay_and_torque_limit_land_on_the_plant_side(short_scenario) -> None:
    s = short_scenario("triangle_curve", duration=1.0)
    s.environment.sensor_noise = [0.01, 0.01, 0.0, 0.0, 0.0]
    s.environment.actuation_delay = True
    s.environment.torque_limit = 5.0
    flow = signal_flow(build_diagram(s, "fsmc").diagram)
    assert flow.role["measured_state"] == "sensing"
    assert flow.role["sensor_noise"] == flow.role["sensor_noise_std"] == "environment"
    assert flow.role["actuation_delay"] == flow.role["torque_limit"] == "actuation"
    assert flow.role["position_loop"] == "position_loop"
    # The controllers read the measured state; the allocator reads the true one.
    srcs = {g.dst: g.src for g in flow.feedback}
    assert srcs["position_loop"] == srcs["linear_speed_loop"] == "measured_state"
    assert srcs["target_allocator"] == "wheeled_robot_plant"
    # Two feedback buses up the right-hand side, each ending at its source's bottom:
    # the plant's true state to the allocator, the measured state to the loops.
    dot = diagram_dot(build_diagram(s, "fsmc").diagram)
    ids = dict(re.findall(r'^\s+(b\d+) \[label=.*tooltip="([^"]+)"', dot, re.M))
    ends = re.findall(r"  fb(\d)_\d+ -> (b\d+):s \[dir=back", dot)
    assert sorted((k, ids[b]) for k, b in ends) == [
        ("0", "wheeled_robot_plant"),
        ("1", "measured_state"),
    ]


class _Block(LeafSystem):
    """A user's block: named vector ports, outputs that depend on time only."""

    def __init__(self, inputs: dict[str, int], outputs: dict[str, int], states: int = 0):
        super().__init__()
        for name, size in inputs.items():
            self.DeclareVectorInputPort(name, size)
        for name, size in outputs.items():
            self.DeclareVectorOutputPort(
                name,
                size,
                lambda context, out: out.SetFromVector([0.0] * out.size()),
                prerequisites_of_calc={self.time_ticket()},
            )
        if states:
            self.DeclareContinuousState(states)

    def DoCalcTimeDerivatives(self, context, derivatives):  # noqa: D102
        derivatives.get_mutable_vector().SetFromVector([0.0] * derivatives.size())


def _nested(name: str, inner: _Block, inner_name: str):
    """`inner` wrapped in a Diagram of its own, every port exported under its name."""
    b = DiagramBuilder()
    leaf = b.AddNamedSystem(inner_name, inner)
    for i in range(leaf.num_input_ports()):
        b.ExportInput(leaf.get_input_port(i), leaf.get_input_port(i).get_name())
    for i in range(leaf.num_output_ports()):
        b.ExportOutput(leaf.get_output_port(i), leaf.get_output_port(i).get_name())
    d = b.Build()
    d.set_name(name)
    return d


def test_a_users_nested_blocks_land_by_signal_flow_not_by_name() -> None:
    """Names unknown to the renderer; a nested-Diagram speed controller and plant."""
    n = 2
    b = DiagramBuilder()
    plant = b.AddSystem(
        _nested(
            "my_multibody_robots",
            _Block({"wheel_torque": 2 * n, "disturbance": 2 * n}, {"state": 5 * n}, 5 * n),
            "mbp",
        )
    )
    wind = b.AddNamedSystem("gusts", ConstantVectorSource([0.0] * (2 * n)))
    plan = b.AddNamedSystem("assign", _Block({"initial_robot_state": 5 * n}, {"plan": 1}))
    guide = b.AddNamedSystem("guide", _Block({"plan": 1}, {"reference": 5 * n}))
    track = b.AddNamedSystem(
        "tracker", _Block({"reference": 5 * n, "robot_state": 5 * n}, {"v": n, "w": n})
    )
    ctrl = b.AddSystem(
        _nested(
            "user_speed_controller",
            _Block(
                {"v": n, "w": n, "robot_state": 5 * n, "gain": n},
                {"wheel_torque": 2 * n, "s": 2 * n},
            ),
            "inner_law",
        )
    )
    tuner = b.AddNamedSystem("tuner", _Block({"s": 2 * n}, {"q": n}))
    log = b.AddNamedSystem("recorder", VectorLogSink(5 * n))
    state = plant.GetOutputPort("state")
    b.Connect(wind.get_output_port(), plant.GetInputPort("disturbance"))
    b.Connect(state, plan.GetInputPort("initial_robot_state"))
    b.Connect(plan.GetOutputPort("plan"), guide.GetInputPort("plan"))
    b.Connect(guide.GetOutputPort("reference"), track.GetInputPort("reference"))
    b.Connect(state, track.GetInputPort("robot_state"))
    b.Connect(track.GetOutputPort("v"), ctrl.GetInputPort("v"))
    b.Connect(track.GetOutputPort("w"), ctrl.GetInputPort("w"))
    b.Connect(state, ctrl.GetInputPort("robot_state"))
    b.Connect(ctrl.GetOutputPort("s"), tuner.GetInputPort("s"))
    b.Connect(tuner.GetOutputPort("q"), ctrl.GetInputPort("gain"))
    b.Connect(ctrl.GetOutputPort("wheel_torque"), plant.GetInputPort("wheel_torque"))
    b.Connect(state, log.get_input_port())
    d = b.Build()
    d.set_name("user_loop")

    flow = signal_flow(d)
    assert flow.plant == "my_multibody_robots" and flow.num_robots == n
    assert flow.role == {
        "assign": "reference",
        "guide": "reference",
        "tracker": "position_loop",
        "user_speed_controller": "speed_loop",
        "tuner": "gain_scheduler",
        "my_multibody_robots": "plant",
        "gusts": "environment",
    }
    assert flow.hidden == ["recorder"]
    dot = diagram_dot(d)
    clusters, edges = parse(dot)
    assert clusters == [
        (1, ["assign", "guide"]),
        (2, ["tracker"]),
        (3, ["user_speed_controller", "tuner"]),
        (4, ["gusts", "my_multibody_robots"]),
    ]
    # Each nested Diagram is one block: nothing of its inside is drawn.
    assert "inner_law" not in dot and "mbp" not in dot
    assert "(Diagram of 1 system)" in dot
    pairs = [(a, c) for a, c, _ in edges]
    order = [
        pairs.index(p)
        for p in [("assign", "guide"), ("guide", "tracker"), ("tracker", "user_speed_controller"),
                  ("user_speed_controller", "my_multibody_robots")]
    ]  # fmt: skip
    assert order == sorted(order)
    assert 'label="wheel_torque\\nu_R, u_L · 2N"' in dot
    if shutil.which("dot"):
        import subprocess

        svg = subprocess.run(["dot", "-Tsvg"], input=dot, capture_output=True, text=True)
        assert svg.returncode == 0 and "<svg" in svg.stdout, svg.stderr


def test_diagram_verb_styles_and_every_controller(tmp_path: Path, monkeypatch, capsys) -> None:
    from formation_drake.cli.diagram import main

    monkeypatch.chdir(tmp_path)
    assert main(["triangle_line"]) == 0
    written = [Path(p) for p in capsys.readouterr().out.split()]
    assert written and all(p.parts[0] == "runs" and p.parts[1].startswith("diagram-triangle_line-")
                           for p in written)  # fmt: skip
    assert written[0].name == "triangle_line-fsmc.dot"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["runs"]
    out = tmp_path / "every"
    assert (
        main(["triangle_line", "--every-controller", "--style", "drake", "--out", str(out)]) == 0
    )
    names = sorted(p.name for p in out.glob("*.dot"))
    assert names == [f"triangle_line-{c}.dot" for c in ("fagntsmc", "fsmc", "smc", "smc_sat")]
    assert "name=wheeled_robot_plant" in (out / "triangle_line-smc.dot").read_text()
    capsys.readouterr()  # without Graphviz: one warning per diagram, the DOT files written
    assert main(["triangle_line", "--every-controller", "--stem", "x"]) == 2
    assert capsys.readouterr().err.startswith("error: --stem:")
