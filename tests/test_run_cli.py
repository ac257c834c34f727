"""`python -m formation_drake.run` end to end: exit status, printed table, every file."""

from __future__ import annotations

import json
import re
import shutil
import urllib.request
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from terminal_run import WAIT_RE, TerminalRun

FILES = (
    "metrics.json",
    "log.npz",
    "trajectory.png",
    "velocity_errors.png",
    "torque.png",
    "fuzzy_gain.png",
    "diagram.dot",
    "index.html",
)
# URLs that the Meshcat viewer's inlined JavaScript names but never fetches while replaying:
# WebXR controller models (only fetched inside a VR session), and links in comments or
# console messages.
INERT_REPLAY_URLS = (
    "https://cdn.jsdelivr.net/npm/@webxr-input-profiles/",
    "https://immersiveweb.dev/",
    "https://developer.mozilla.org/",
    "https://beej.us/",
    "http://www.w3.org/",
)


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if key in ("src", "href") and value is not None:
                self.links.append(value)


def page_links(path: Path) -> list[str]:
    parser = _Links()
    parser.feed(path.read_text())
    return parser.links


def check_page(out: Path) -> list[str]:
    """Every src/href of index.html is relative and exists; no http(s) anywhere."""
    page = out / "index.html"
    text = page.read_text()
    assert not re.search(r"https?://", text), "index.html must not reference the network"
    links = page_links(page)
    for link in links:
        assert not re.match(r"^[a-z]+:", link) and not link.startswith("/"), link
        target = link.split("#", 1)[0]
        if target:
            assert (out / target).is_file(), f"index.html links {link!r}, which is missing"
    return links


@pytest.fixture(scope="module")
def plain_run(tmp_path_factory, run_verb):
    """The literal command: 2 s is still inside the 5.35 s initialization phase (padded
    Eq. (2) detours, docs/allocation.md; 5.03 s with allocation.detour=paper)."""
    out = tmp_path_factory.mktemp("cli") / "run"
    proc = run_verb("run", "triangle_line", "--duration", "2", "--no-meshcat", "--out", str(out))
    return proc, out


@pytest.fixture(scope="module")
def tracking_run(tmp_path_factory, run_verb):
    """Allocation off, Meshcat on: tracking from t = 0, so there are metrics and a replay."""
    out = tmp_path_factory.mktemp("cli") / "run"
    proc = run_verb(
        "run",
        "triangle_line",
        "--duration",
        "2",
        "--set",
        "allocation.enabled=false",
        "--allow-failures",  # 2 s from off-slot starts cannot settle: a verdict failure
        "--out",
        str(out),
    )
    return proc, out


@pytest.mark.slow
def test_run_writes_every_file(plain_run) -> None:
    proc, out = plain_run
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    for name in FILES:
        assert (out / name).is_file(), name
    if shutil.which("dot"):
        assert (out / "diagram.svg").is_file()
    assert not (out / "replay.html").exists()  # --no-meshcat
    # Nothing half-written is left behind (atomic writes use hidden temporary names).
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    assert "allocation (robot f1..fN -> formation slot 1..N): f1->slot" in proc.stdout
    assert "no tracking phase in the simulated time" in proc.stdout
    assert "tracking starts at t = 5.355 s" in proc.stdout


@pytest.mark.slow
def test_metrics_json_and_log_npz(plain_run) -> None:
    _, out = plain_run
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "triangle_line" and m["controller"] == "fsmc"
    assert m["num_robots"] == 3 and m["duration"] == pytest.approx(2.0)
    a = m["allocation"]
    assert sorted(a["assignment"]) == [0, 1, 2]
    assert a["init_time"] == pytest.approx(a["longest_path"] / 2.0)
    with np.load(out / "log.npz") as log:
        keys = set(log.files)
        assert {
            "t",
            "state",
            "reference",
            "leader",
            "v_c",
            "w_c",
            "t_control",
            "torque",
            "q_v",
            "q_w",
            "s_v",
            "s_w",
            "s_v_dot",
            "s_w_dot",
            "errors",
        } <= keys
        T, Tc = len(log["t"]), len(log["t_control"])
        assert T == pytest.approx(2.0 / 0.01 + 1, abs=1)
        assert Tc == pytest.approx(2.0 / 0.001 + 1, abs=1)
        assert log["state"].shape == (T, 3, 5)
        assert log["reference"].shape == (T, 3, 5)
        assert log["errors"].shape == (T, 3, 5)
        assert log["leader"].shape == (T, 3)
        assert log["v_c"].shape == log["w_c"].shape == (T, 3)
        assert log["torque"].shape == (Tc, 6)
        for key in ("q_v", "q_w", "s_v", "s_w"):
            assert log[key].shape == (Tc, 3), key
        assert np.isfinite(log["state"]).all()
        # Robots leave their starts towards their targets at the initialization speed.
        assert np.abs(log["state"][-1, :, 3]).max() == pytest.approx(2.0, abs=0.1)


@pytest.mark.slow
def test_page_links_exist_and_are_offline(plain_run) -> None:
    _, out = plain_run
    links = check_page(out)
    for name in ("trajectory.png", "velocity_errors.png", "fuzzy_gain.png", "diagram.dot"):
        assert name in links
    text = (out / "index.html").read_text()
    assert "triangle_line" in text and "fsmc" in text
    assert "No tracking phase" in text and "--no-meshcat" in text
    if not shutil.which("dot"):  # one note and a link to the DOT file, not its source
        assert "<pre>digraph" not in text and "renders with <code>dot -Tsvg" in text


@pytest.mark.slow
def test_tracking_run_prints_the_metrics_table(tracking_run) -> None:
    proc, out = tracking_run
    assert proc.returncode == 0, proc.stderr
    header = next(line for line in proc.stdout.splitlines() if line.startswith("Index"))
    assert re.search(
        r"f1\s*\|\s*f2\s*\|\s*f3\s*\|\s*f \(robot mean\)\s*\|\s*f in SI units", header
    )
    assert re.search(r"^Settling time\s+\|.*\| f \(of the mean error\) \|", proc.stdout, re.M)
    for label in ("Ave_x", "Ave_y", "Ave_theta", "Ave_v", "Ave_w", "Settling time v"):
        assert re.search(rf"^{re.escape(label)}\s+\|", proc.stdout, re.M), label
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["per_robot"]["ave_x"]) == 3
    assert m["mean"]["ave_x"] == pytest.approx(np.mean(m["per_robot"]["ave_x"]))
    text = (out / "index.html").read_text()
    # The HTML metrics table: one column per detection point, the mean, and SI.
    for cell in (
        "<th>f1</th>",
        "<th>f2</th>",
        "<th>f3</th>",
        "<th>f (robot mean)</th>",
        "<th>f (of the mean error)</th>",
        "<th>f in SI units</th>",
        "<td>Ave_theta</td>",
        "<td>10^-4 rad</td>",
    ):
        assert cell in text, cell
    links = check_page(out)
    assert "replay.html" in links and '<iframe class="replay" src="replay.html"' in text


@pytest.mark.slow
def test_replay_is_self_contained(tracking_run) -> None:
    """Drake's StaticHtml inlines the viewer's JavaScript and the recording (data: URL)."""
    _, out = tracking_run
    html = (out / "replay.html").read_text()
    assert not re.search(r"<script[^>]*\bsrc=", html), "no external scripts"
    assert not re.search(r"<link[^>]*\bhref=", html), "no external style sheets"
    assert 'fetch("data:' in html  # the recording itself is embedded
    urls = set(re.findall(r"https?://[^\s\"'`)<>]+", html))
    unexpected = {u for u in urls if not u.startswith(INERT_REPLAY_URLS)}
    assert not unexpected, unexpected


@pytest.mark.slow
def test_without_a_terminal_run_does_not_wait(tracking_run) -> None:
    # Meshcat was on and stdin was /dev/null: the run exited as soon as it had written
    # its files (run_verb's timeout would have failed a wait of simulation.meshcat_wait).
    proc, out = tracking_run
    assert proc.returncode == 0, proc.stderr
    assert "Meshcat (localhost only): http://localhost:" in proc.stdout
    assert "press Enter" not in proc.stdout
    assert (out / "replay.html").is_file()
    # The URL line says the viewer does not outlive the run; the console names the
    # phase of each minimum distance and gives every SI cell a unit.
    url_line = next(x for x in proc.stdout.splitlines() if x.startswith("Meshcat (localhost"))
    assert url_line.endswith("(the viewer closes when the run exits; replay.html keeps it)")
    assert "min robot distance, tracking: " in proc.stdout
    assert "min robot distance, whole run: " in proc.stdout
    assert re.search(r"Torque energy > 5 Hz .*\| [0-9.]+ \(fraction\)", proc.stdout)


@pytest.mark.slow
def test_on_a_terminal_run_serves_the_recording_until_enter(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with TerminalRun("triangle_line", "--duration", "1", "--out", str(out)) as run:
        m = run.read_until(WAIT_RE, timeout=120)
        assert m, run.text
        url = m.group(1)
        assert url.startswith("http://localhost:")  # bound to localhost only
        # Every file is written before the wait starts.
        assert (out / "index.html").is_file() and (out / "replay.html").is_file()
        assert run.proc.poll() is None, run.text  # waiting
        with urllib.request.urlopen(url, timeout=10) as resp:
            assert resp.status == 200
            assert b"meshcat" in resp.read().lower()
        assert run.proc.poll() is None, run.text  # still waiting
        run.type(b"\n")
        assert run.finish(timeout=30) == 0, run.text
    assert "Traceback" not in run.text


@pytest.mark.parametrize(("flag", "keep"), [([], True), (["--no-wait"], False)])
def test_no_wait_option_reaches_execute_run(flag: list[str], keep: bool, monkeypatch) -> None:
    from formation_drake.cli import run

    seen = {}

    def execute_run(s, **kw):
        seen.update(kw)
        return SimpleNamespace(verdict=[])  # a run that worked

    monkeypatch.setattr(run, "execute_run", execute_run)
    assert run.main(["triangle_line", *flag]) == 0
    assert seen["keep_serving"] is keep and seen["meshcat"] is True


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["no_such_scenario"], "scenario"),
        (["triangle_line", "--set", "controller.name=bogus"], "controller.name"),
        (["triangle_line", "--set", "robot.mass=-1"], "robot.mass"),
        (["triangle_line", "--set", "robot.mass=.nan"], "robot.mass"),
        (["triangle_line", "--set", "robot.mas=3"], "robot.mas"),
        (["triangle_line", "--duration", "-1"], "--duration"),
        (["triangle_line", "--controller", "bogus"], "--controller"),
        (["triangle_line", "--duration", "abc"], "--duration"),
        (["triangle_line", "--set", "simulation.meshcat_wait=-1"], "simulation.meshcat_wait"),
    ],
)
@pytest.mark.slow
def test_bad_input_is_one_error_line(
    args: list[str], field: str, tmp_path: Path, run_verb
) -> None:
    proc = run_verb("run", *args, "--no-meshcat", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert field in lines[0], lines[0]
    assert not (tmp_path / "out" / "index.html").exists()


@pytest.mark.slow
def test_misspelled_yaml_key_is_one_error_line(tmp_path: Path, run_verb) -> None:
    bad = tmp_path / "typo.yaml"
    bad.write_text("name: typo\nrobot:\n  mas: 20.0\nsimulation:\n  duration: 1.0\n")
    proc = run_verb("run", str(bad), "--no-meshcat", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "robot.mas" in lines[0] and "mass" in lines[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("verb", ["run", "compare", "sweep", "diagram", "fuzzy"])
@pytest.mark.slow
def test_every_verb_reports_a_bad_option_in_one_line(verb: str, run_verb) -> None:
    # The error contract holds for argparse's own errors too, in every verb.
    proc = run_verb(verb, "--no-such-option")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "--no-such-option" in lines[0] or "required" in lines[0]


@pytest.mark.parametrize(
    ("args", "yaml_text", "message"),
    [
        (
            ["--set", "simulation.seed=3"],
            None,
            "error: --set: simulation.seed: give the seed with --seed K",
        ),
        (["--seed", "-1"], None, "error: --seed: must be >= 0, got -1"),
        (
            [],
            "initial:\n  jitter: [0.1, 0.1, 0.0]\n",
            "error: initial.jitter: moved to randomization.start_jitter (applied to seeded "
            "runs; docs/comparison.md)",
        ),
        (
            [],
            "randomization:\n  start_jitter: [0.1, -0.1, 0.0]\n",
            "error: randomization.start_jitter: standard deviations must be >= 0",
        ),
    ],
)
def test_seed_inputs_are_one_error_line(args, yaml_text, message, tmp_path, capsys) -> None:
    from formation_drake.cli import run

    scenario = "triangle_line"
    if yaml_text is not None:
        scenario = str(tmp_path / "mine.yaml")
        Path(scenario).write_text(yaml_text)
    assert run.main([scenario, *args, "--no-meshcat", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.splitlines() == [message]
    assert not (tmp_path / "out").exists()


def test_run_seed_is_the_study_seed_and_no_seed_is_nominal() -> None:
    from formation_drake.batch import RunSpec
    from formation_drake.batch import prepare_scenario as study_scenario
    from formation_drake.cli.run import build_parser, scenario_from_args

    seeded = scenario_from_args(build_parser().parse_args(["triangle_curve", "--seed", "3"]))
    assert seeded == study_scenario(RunSpec("triangle_curve", (), 3, "fsmc"))
    nominal = scenario_from_args(build_parser().parse_args(["triangle_curve"]))
    assert not nominal.randomization.enabled and nominal.simulation.seed == 0


def test_help_lists_the_built_in_plants_and_controllers() -> None:
    from formation_drake.cli.run import build_parser
    from formation_drake.registry import builtin_names

    text = " ".join(build_parser().format_help().split())  # unwrapped
    assert f"a built-in ({', '.join(builtin_names('controller'))})" in text
    assert f"a built-in ({', '.join(builtin_names('plant'))};" in text
    assert "multibody" in builtin_names("plant") and "--movie" in text
