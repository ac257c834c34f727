"""The block contract: user blocks by file, module and entry point; bad blocks; examples.

Every bad block is tried through a verb's main(argv) and must end in one ``error:`` line
that names the block (and port and expected size where relevant), exit status 2.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation_drake import registry
from formation_drake.builder import build_diagram
from formation_drake.errors import UserError
from formation_drake.scenario import load_scenario
from formation_drake.simulate import simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# A whole controller that applies zero torque, as a nested Diagram (ports exported).
ZERO = """
import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from formation_drake.blocks import Block, block

def _zero(n, size):
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.zeros(size)))
    b.ExportOutput(src.get_output_port(), "wheel_torque")
    return b.Build()
"""


def write(tmp_path: Path, name: str, body: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def run_main(capsys, *argv: str) -> tuple[int, str]:
    from formation_drake.cli.run import main

    rc = main([*argv, "--no-meshcat", "--duration", "0.05"])
    return rc, capsys.readouterr().err


def scenario_with(controller: str | None = None, plant: str | None = None, duration=2.0):
    s = load_scenario("triangle_curve")
    if controller:  # another block: the scenario's params are fsmc's
        s.controller.name, s.controller.params = controller, {}
    if plant:
        s.plant.name = plant
    s.simulation.duration = duration
    return s


@pytest.mark.slow
def test_examples_run_and_log_what_they_have() -> None:
    pi = simulate(build_diagram(scenario_with(str(EXAMPLES / "pi_speed_loops.py"))))
    assert pi.controller == "pi"
    assert {"v_c", "w_c", "torque"} <= set(pi.logs) and "q_v" not in pi.logs
    assert "s_v" not in pi.logs
    assert np.isfinite(pi.logs["state"]).all()
    k = simulate(build_diagram(scenario_with(str(EXAMPLES / "kanayama.py"))))
    assert k.controller == "kanayama" and "v_c" in k.logs
    # Kanayama's v_c at the first sample: v_r cos(e_theta) + K_x e_x from the start state.
    assert np.all(np.abs(k.logs["state"][-1, :, 3]) < 3.0)
    lag = build_diagram(scenario_with(plant=str(EXAMPLES / "lagged_plant.py")))
    r = simulate(lag)
    assert r.plant == "lagged_wheeled"
    applied, commanded = r.logs["applied_torque"], r.logs["torque"]
    assert applied.shape == commanded.shape
    # The filter starts at zero torque; then it lags the command by tau = 0.02 s: one step
    # of tau' = u - a from a = 0 gives a = (dt / tau) u to first order.
    assert np.all(applied[0] == 0.0)
    dt = r.logs["t_control"][1]
    np.testing.assert_allclose(applied[1], commanded[0] * dt / 0.02, rtol=0.05, atol=1e-9)


def test_controller_without_commands_omits_their_metrics(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "zero.py",
        ZERO
        + """
@block("controller")
def zero(ctx):
    return Block(system=_zero(ctx.num_robots, 2 * ctx.num_robots))
""",
    )
    s = scenario_with(str(path), duration=6.0)
    s.allocation.enabled = False  # tracking from t = 0
    r = simulate(build_diagram(s))
    assert r.controller == "zero"
    assert "v_c" not in r.logs and "q_v" not in r.logs
    assert "ave_sv" not in r.metrics["mean"] and "ave_x" in r.metrics["mean"]
    assert r.metrics["formation"]["max_abs_torque"] == 0.0


def test_params_reach_the_factory_and_are_checked(capsys) -> None:
    path = str(EXAMPLES / "pi_speed_loops.py")
    s = scenario_with(path)
    s.controller.params = {"kp_v": 1.5}
    built = build_diagram(s)
    ctx = built.diagram.CreateDefaultContext()
    loops = built.systems["pi"]
    gains = loops.GetMyContextFromRoot(ctx).get_numeric_parameter(0).get_value()
    assert gains.tolist() == [1.5, 4.0, 200.0, 20.0]  # kp_v, kp_w, ki_v, ki_w
    rc, err = run_main(
        capsys, "triangle_curve", "--controller", path, "--set", "controller.params.kpv=2"
    )
    assert rc == 2
    assert err == (
        "error: controller.params.kpv: block 'pi' has no such parameter (did you mean "
        "'kp_v'?) (known: ki_v, ki_w, kp_v, kp_w)\n"
    )
    rc, err = run_main(
        capsys, "triangle_curve", "--controller", path, "--set", "controller.params.ki_w=-1"
    )
    assert (rc, err) == (2, "error: controller.params.ki_w: block 'pi': must be >= 0, got -1.0\n")
    rc, err = run_main(capsys, "triangle_curve", "--set", "controller.params.kp=2")
    assert rc == 2 and "block 'fsmc' has no such parameter (known: command_filter_hz, fuzzy" in err


BAD = {
    "raises": (
        """
from formation_drake.blocks import block
@block("controller")
def boom(ctx):
    raise ValueError("no gains for\\n this robot")
""",
        "error: block 'raises': its factory raised ValueError: no gains for this robot",
    ),
    "wrong_size": (
        ZERO
        + """
@block("controller")
def short(ctx):
    return Block(system=_zero(ctx.num_robots, 5))
""",
        "error: block 'wrong_size': output port 'wheel_torque': expected size 6 (2 x N, N = 3), "
        "found 5",
    ),
    "missing_port": (
        """
from pydrake.systems.framework import LeafSystem
from formation_drake.blocks import Block, block
@block("controller")
def nothing(ctx):
    s = LeafSystem()
    s.DeclareVectorInputPort("robot_state", 5 * ctx.num_robots)
    return Block(system=s)
""",
        "error: block 'missing_port': missing required output port 'wheel_torque' "
        "(expected size 6)",
    ),
    "unknown_port": (
        ZERO
        + """
from pydrake.systems.framework import LeafSystem
@block("controller")
def extra(ctx):
    s = LeafSystem()
    s.DeclareVectorInputPort("gps", 2)
    s.DeclareVectorOutputPort("wheel_torque", 6, lambda c, o: None)
    return Block(system=s)
""",
        "error: block 'unknown_port': input port 'gps' is not in the controller contract (known: "
        "reference, robot_state)",
    ),
    "no_block": (
        "x = 1\n",
        "defines no block (mark its factory with @formation_drake.blocks.block)",
    ),
    "two_blocks": (
        """
from formation_drake.blocks import block
@block("controller")
def a(ctx): pass
@block("controller")
def b(ctx): pass
""",
        "two_blocks.py defines 2 blocks (a, b); name one as two_blocks.py:FACTORY",
    ),
    "clash": (
        """
from formation_drake.blocks import block
@block("speed_loops", name="fsmc")
def mine(ctx): pass
""",
        "its name 'fsmc' clashes with a built-in controller",
    ),
    "syntax": ("def broken(:\n", "importing syntax.py raised SyntaxError (line 1)"),
    "runtime": (
        """
from pydrake.systems.framework import LeafSystem
from formation_drake.blocks import Block, block
class Bad(LeafSystem):
    def __init__(self, n):
        super().__init__()
        self.DeclareVectorInputPort("robot_state", 5 * n)
        self.DeclareVectorOutputPort("wheel_torque", 2 * n, self._calc)
    def _calc(self, context, out):
        raise KeyError("gain table")
@block("controller")
def bad(ctx):
    return Block(system=Bad(ctx.num_robots))
""",
        "error: block 'runtime': raised KeyError at t = 0.0000 s in runtime.py:10: 'gain table'",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_block_is_one_line(case: str, tmp_path: Path, capsys) -> None:
    body, message = BAD[case]
    path = write(tmp_path, f"{case}.py", body)
    rc, err = run_main(
        capsys, "triangle_curve", "--controller", str(path), "--out", str(tmp_path / "o")
    )
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert "Traceback" not in err
    assert message in lines[0], lines[0]


@pytest.mark.parametrize(
    "name, message",
    [
        ("missing.py", "error: --controller: controller block 'missing.py': no such file"),
        ("no_such_pkg.mod:make", "cannot import 'no_such_pkg.mod'"),
        ("formation_drake.blocks:nope", "module 'formation_drake.blocks' has no factory 'nope'"),
        ("fsmcc", "unknown name (did you mean 'fsmc'"),
    ],
)
def test_unknown_block_is_one_line(name: str, message: str, capsys) -> None:
    rc, err = run_main(capsys, "triangle_curve", "--controller", name)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err, err


def test_the_tutorial_controller_runs(tmp_path: Path) -> None:
    """The code of docs/extending.md, as a reader would save it, runs and tracks."""
    text = (EXAMPLES.parent / "docs" / "extending.md").read_text()
    start = text.index('```python\n"""My speed loops') + len("```python\n")
    path = write(tmp_path, "my_ctrl.py", text[start : text.index("```", start)])
    r = simulate(build_diagram(scenario_with(str(path))))
    assert r.controller == "my_ctrl"
    # Robots start at rest and the loops drive them to their commands within 2 s.
    assert np.abs(r.logs["v_c"][-1] - r.logs["state"][-1, :, 3]).max() < 0.3


def test_plant_block_errors_name_the_option(capsys) -> None:
    rc, err = run_main(capsys, "triangle_curve", "--plant", str(EXAMPLES / "pi_speed_loops.py"))
    assert rc == 2
    assert "--plant: plant block" in err and "is a speed_loops block, expected plant" in err


def test_module_factory_and_entry_point(tmp_path: Path, monkeypatch) -> None:
    pkg = tmp_path / "site" / "acme_blocks"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(
        (EXAMPLES / "pi_speed_loops.py").read_text().replace('name="pi", ', "")
    )
    dist = tmp_path / "site" / "acme_blocks-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-blocks\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[formation_drake.controllers]\nacme_pi = acme_blocks:pi_speed_loops\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    by_module = registry.resolve("controller", "acme_blocks:pi_speed_loops")
    assert by_module.name == "pi_speed_loops" and by_module.spec == "acme_blocks:pi_speed_loops"
    entry = registry.resolve("controller", "acme_pi")
    assert entry.name == "acme_pi" and entry.factory is by_module.factory
    built = build_diagram(scenario_with("acme_pi"))
    assert built.controller_name == "acme_pi"
    assert "acme_pi" not in registry.registered("controller")  # found, not registered
    sys.modules.pop("acme_blocks", None)


def test_register_refuses_a_builtin_name() -> None:
    from formation_drake.controllers.fsmc import fsmc

    with pytest.raises(UserError, match="block 'smc': the name clashes with a built-in"):
        registry.register("smc", fsmc)


def test_diagram_and_sweep_take_a_file_block(tmp_path: Path, capsys) -> None:
    from formation_drake.cli.diagram import main as diagram_main
    from formation_drake.cli.sweep import main as sweep_main

    path = str(EXAMPLES / "pi_speed_loops.py")
    assert diagram_main(["triangle_curve", "--controller", path, "--out", str(tmp_path)]) == 0
    dot = (tmp_path / "triangle_curve-pi.dot").read_text()
    assert "position_loop" in dot and "pi" in dot
    out = tmp_path / "sweep"
    args = ["triangle_curve", "--controller", path, "--grid", "controller.params.kp_v=20,40"]
    # No allocation phase, so that 0.2 s reach tracking (sweep refuses runs that do not).
    args += ["--grid", "allocation.enabled=false", "--grid", "initial.poses=[]"]
    args += ["--allow-failures"]  # 0.2 s cannot settle: a verdict failure, not the point
    rc = sweep_main([*args, "--duration", "0.2", "--workers", "0", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 3 and all(",pi," in r for r in rows[1:])


@pytest.mark.dask
def test_compare_file_block_on_a_local_cluster(tmp_path: Path, capsys) -> None:
    """Two Dask worker processes load the block from its file (shipped by absolute path)."""
    from formation_drake.cli.compare import main

    path = EXAMPLES / "pi_speed_loops.py"
    rc = main(
        ["triangle_curve", "--controllers", "fsmc", str(path), "--seeds", "1"]
        + ["--duration", "5.6", "--workers", "2", "--no-progress", "--out", str(tmp_path)]
        + ["--allow-failures"]  # 0.3 s of tracking cannot settle: not the point here
    )
    out = capsys.readouterr()
    assert rc == 0, out.err
    table = (tmp_path / "comparison.md").read_text()
    assert "| pi" in table or " pi " in table
    runs = (tmp_path / "runs.csv").read_text()
    assert runs.count(",ok,") == 2 and ",pi," in runs


def test_block_tunables_become_sliders() -> None:
    """A block's declared tunables get sliders; a moved slider reaches its parameter."""
    from formation_drake.pipeline.gain_sliders import LiveTuner
    from formation_drake.systems.formation_visualizer import start_meshcat

    meshcat = start_meshcat()
    built = build_diagram(scenario_with(str(EXAMPLES / "pi_speed_loops.py")), meshcat=meshcat)
    tuner = LiveTuner(meshcat, built)
    try:
        assert set(tuner.slider_names) == {"C1", "kp_v", "kp_w", "ki_v", "ki_w"}
        assert meshcat.GetSliderValue("kp_w") == pytest.approx(4.0)
        meshcat.SetSliderValue("kp_w", 7.5)
        ctx = built.diagram.CreateDefaultContext()
        assert tuner.apply(ctx)
        loops = built.systems["pi"]
        gains = loops.GetMyContextFromRoot(ctx).get_numeric_parameter(0).get_value()
        assert gains.tolist() == [40.0, 7.5, 200.0, 20.0]
        assert "kp_w = 7.5: parameter of the block pi" in tuner.instructions()
    finally:
        tuner.close()


def test_a_worker_without_the_file_loads_the_shipped_text(tmp_path: Path) -> None:
    """A remote worker has no copy of the file: run_one loads the text shipped in the spec."""
    from formation_drake.batch import RunSpec, run_one

    text = (EXAMPLES / "pi_speed_loops.py").read_text().replace('name="pi"', 'name="pi_far"')
    missing = str(tmp_path / "elsewhere" / "far_pi.py")  # never written on this machine
    spec = RunSpec("triangle_curve", (), 0, missing, 0.2, ((missing, text),))
    row = run_one(spec)
    assert row["status"] == "ok", row["error"]
    assert row["controller"] == "pi_far"
    assert spec.run_id != RunSpec("triangle_curve", (), 0, missing, 0.2).run_id
    assert RunSpec("triangle_curve", seed=1).run_id == RunSpec("triangle_curve", (), 1).run_id


def test_plant_geometry_query_gets_a_meshcat_visualizer(tmp_path: Path) -> None:
    """A plant with a geometry_query output is shown by Drake's MeshcatVisualizer."""
    from pydrake.geometry import MeshcatVisualizer

    from formation_drake.systems.formation_visualizer import start_meshcat

    path = write(
        tmp_path,
        "scene_plant.py",
        """
from pydrake.geometry import SceneGraph
from pydrake.systems.framework import DiagramBuilder
from formation_drake import WheeledRobotPlant
from formation_drake.blocks import Block, block

@block("plant")
def scene_plant(ctx):
    b = DiagramBuilder()
    robots = b.AddNamedSystem("robots", WheeledRobotPlant(ctx.num_robots))
    scene = b.AddNamedSystem("scene_graph", SceneGraph())
    for name in ("wheel_torque", "disturbance"):
        b.ExportInput(robots.GetInputPort(name), name)
    b.ExportOutput(robots.GetOutputPort("state"), "state")
    b.ExportOutput(scene.get_query_output_port(), "geometry_query")
    return Block(system=b.Build())
""",
    )
    meshcat = start_meshcat()
    built = build_diagram(scenario_with(plant=str(path), duration=0.1), meshcat=meshcat)
    kinds = [type(s) for s in built.diagram.GetSystems()]
    assert MeshcatVisualizer in kinds
    r = simulate(built)
    assert r.plant == "scene_plant" and np.isfinite(r.logs["state"]).all()
    no_viz = build_diagram(scenario_with(plant=str(path), duration=0.1))
    assert MeshcatVisualizer not in [type(s) for s in no_viz.diagram.GetSystems()]
