"""The Meshcat replay and the run page in a real browser (headless Chromium via Playwright).

Skips, with the reason, only when Debian's Chromium is missing (.ci/run installs it). Set
FORMATION_DRAKE_UPDATE_SCREENSHOT=1 to refresh the screenshots in docs/img (the replay,
the run and compare pages, the diagram, the grid_300 replay).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

# Found on PATH only, so that a PATH without it (.ci/run's fresh-machine step) skips.
CHROMIUM = shutil.which("chromium")
# playwright is a declared dev dependency (imported, never skipped); Chromium is a system
# package that .ci/run installs, so only its absence skips, and says so.
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        CHROMIUM is None,
        reason="Chromium is not installed (no `chromium` on PATH; install Debian's chromium: "
        "`apt-get install chromium`)",
    ),
]

# Headless Chromium without GPU, network or background services (WebGL by SwiftShader).
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
]
VIEWPORT = {"width": 1000, "height": 750}
SCREENSHOT = Path(__file__).resolve().parents[1] / "docs" / "img" / "replay_screenshot.png"
DURATION = 7.0  # initialization ends at 5.35 s, then 1.65 s of formation tracking
TIMES = (1.0, 6.5)  # animation times of the two screenshots [s]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A short triangle_line run with Meshcat on: initialization, then tracking."""
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    s = load_scenario("triangle_line")
    s.simulation.duration = DURATION
    out = tmp_path_factory.mktemp("browser_run")
    execute_run(s, out, meshcat=True, quiet=True)
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _next_frames(page) -> None:
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def _robot_pixels(png: bytes, n: int, legend: dict | None = None) -> list[np.ndarray]:
    """(K, 2) pixel coordinates of each robot's body colour (its palette hue, saturated),
    outside the `legend` box (whose swatches have the robots' colours)."""
    import io

    from matplotlib.colors import rgb_to_hsv
    from PIL import Image

    from formation_drake.colours import ROBOT_HUES

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float) / 255.0
    hsv = rgb_to_hsv(rgb)
    # Trails, halos and slots are pale (saturation < 0.7); the bodies are ~1.
    vivid = (hsv[..., 1] > 0.8) & (hsv[..., 2] > 0.3)
    if legend is not None:
        x0, y0 = int(legend["x"]), int(legend["y"])
        vivid[y0 : y0 + int(legend["height"]) + 2, x0 : x0 + int(legend["width"]) + 2] = False
    out = []
    for i in range(n):
        dh = np.abs((hsv[..., 0] - ROBOT_HUES[i] + 0.5) % 1.0 - 0.5)
        ys, xs = np.nonzero(vivid & (dh < 0.06))
        out.append(np.stack([xs, ys], axis=1))
    return out


def test_replay_draws_moving_robots(run_dir: Path, browser) -> None:
    """Each robot's colour is on screen at two animation times, and it has moved."""
    replay = run_dir / "replay.html"
    assert replay.is_file()
    page = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(replay.as_uri())
    page.wait_for_selector("canvas", timeout=20_000)
    # The recording is decoded asynchronously; wait until the animation is loaded.
    page.wait_for_function(
        "() => window.viewer && viewer.animator.actions.length > 0", timeout=20_000
    )
    duration = page.evaluate(
        "() => Math.max(...viewer.animator.actions.map(a => a._clip.duration))"
    )
    assert duration == pytest.approx(DURATION, abs=0.2)
    shots = []
    for t in TIMES:
        page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({t}); }}")
        _next_frames(page)
        shots.append(page.screenshot())
    legend = page.locator("#formation-legend").bounding_box()
    if os.environ.get("FORMATION_DRAKE_UPDATE_SCREENSHOT"):
        SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        SCREENSHOT.write_bytes(shots[1])
    (run_dir / "replay_screenshot.png").write_bytes(shots[1])
    page.close()

    assert not errors, errors
    assert all(u.startswith(("file:", "data:", "blob:")) for u in requests), requests
    n = 3
    before, after = _robot_pixels(shots[0], n, legend), _robot_pixels(shots[1], n, legend)
    for i in range(n):
        # A 0.36 m x 0.27 m body is a few hundred pixels at this framing.
        assert len(before[i]) > 50 and len(after[i]) > 50, (i, len(before[i]), len(after[i]))
        c0, c1 = before[i].mean(axis=0), after[i].mean(axis=0)
        # 4 s at the initialization speed of 2 m/s, then 1 m/s: metres, ~100 px or more.
        assert np.hypot(*(c1 - c0)) > 40, (i, c0, c1)
        # Every robot heads for its target near the leader at the origin, i.e. to +x.
        assert c1[0] > c0[0] + 20, (i, c0, c1)
        # And stays a compact blob (a robot, not a scattered trail).
        assert np.ptp(after[i], axis=0).max() < 80, (i, np.ptp(after[i], axis=0))


# The visible trail pieces' x-extent and count, the time readout, the outline bars'
# lengths against the robots' distances, and the first obstacle's disc and ring radii.
MAP_PROBE = """(t) => {
  viewer.animator.pause(); viewer.animator.seek(t);
  const root = viewer.scene_tree.find(["drake", "formation"]);
  const shown = o => {
    for (let q = o; q; q = q.parent) if (!q.visible) return false;
    return true; };
  const world = (o, i) => { o.updateMatrixWorld(true);
    return new o.position.constructor().fromBufferAttribute(o.geometry.attributes.position, i)
      .applyMatrix4(o.matrixWorld); };
  let pieces = 0, x0 = Infinity, x1 = -Infinity;
  root.children.trails.object.traverse(o => {
    if (!o.geometry || !shown(o)) return;
    pieces++;
    for (let i = 0; i < o.geometry.attributes.position.count; i++) {
      const p = world(o, i); x0 = Math.min(x0, p.x); x1 = Math.max(x1, p.x); } });
  const robot = i => root.children["robot_" + i].object.position;
  const bars = Object.values(root.children.outline.children)
    .map(e => e.children.bar.object.scale.x);
  const d = (i, j) => robot(i).distanceTo(robot(j));
  const ob = root.children.obstacles.children.obstacle_0;
  let ring = 0;  // in the obstacle's own frame (Meshcat's world is turned to y-up)
  ob.children.margin.object.traverse(o => { if (o.geometry) {
    const a = o.geometry.attributes.position; ring = Math.hypot(a.getX(0), a.getY(0)); } });
  let disc = 0;
  ob.children.disc.object.traverse(o => { if (o.geometry && o.geometry.parameters)
    disc = o.geometry.parameters.radiusTop; });
  return { pieces, x0, x1, bars, dists: [d(0, 1), d(1, 2), d(2, 0)], ring, disc,
           time: document.getElementById("formation-time").textContent };
}"""


def test_replay_is_a_map_that_follows_the_animation_time(run_dir: Path, browser) -> None:
    """Trails grow with the time, the outline joins the robots, the time is on screen."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto((run_dir / "replay.html").as_uri())
    page.wait_for_function(
        "() => window.viewer && viewer.animator.actions.length > 0", timeout=20_000
    )
    seen = []
    for t in TIMES:
        page.evaluate(MAP_PROBE, t)
        _next_frames(page)  # the readout updates on the next animation frame
        seen.append(page.evaluate(MAP_PROBE, t))
    page.close()
    early, late = seen
    assert early["time"] == "t = 1.00 s" and late["time"] == "t = 6.50 s"
    # The trails start where the robots started (x = -9 m) and end near them: at 1 s they
    # reach about 2 m further, at 6.5 s past the leader (x >= 1.5 m); more pieces show.
    assert early["x0"] == pytest.approx(late["x0"], abs=0.05)
    assert early["x1"] < -4.0 and late["x1"] > 1.5, (early, late)
    assert late["x1"] - late["x0"] > (early["x1"] - early["x0"]) + 5.0
    assert 0 < early["pieces"] < late["pieces"]
    # The outline's three bars span the robots at each time (stretched per frame).
    for probe in seen:
        assert sorted(probe["bars"]) == pytest.approx(sorted(probe["dists"]), abs=1e-3)
    # Obstacle at its true 4-cm radius; its ring at radius + the 0.225-m footprint.
    assert late["disc"] == pytest.approx(0.04)
    assert late["ring"] == pytest.approx(0.04 + 0.225, abs=1e-6)


def test_page_shows_everything_offline(run_dir: Path, browser) -> None:
    """index.html loads every image and the replay iframe from the folder, nothing else."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto((run_dir / "index.html").as_uri())
    page.locator("iframe.replay").scroll_into_view_if_needed()
    page.wait_for_function("() => [...document.images].every(i => i.complete)", timeout=10_000)
    broken = page.evaluate(
        "() => [...document.images].filter(i => i.naturalWidth === 0).map(i => i.src)"
    )
    assert broken == []
    names = {Path(u).name for u in requests if u.startswith("file:")}
    assert {
        "trajectory.png",
        "velocity_errors.png",
        "torque.png",
        "fuzzy_gain.png",
        "replay.html",
    } <= names
    assert all(u.startswith(("file:", "data:", "blob:")) for u in requests), requests
    page.close()


def test_live_sliders_and_stop_button_in_the_browser(browser) -> None:
    """`run --interactive` as a user sees it: type a gain into a slider, click Stop."""
    from formation_drake.builder import build_diagram
    from formation_drake.pipeline.gain_sliders import LiveTuner
    from formation_drake.scenario import load_scenario
    from formation_drake.simulate import simulate
    from formation_drake.systems.formation_visualizer import start_meshcat

    meshcat = start_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")
    built = build_diagram(load_scenario("triangle_line"), meshcat=meshcat)
    tuner = LiveTuner(meshcat, built)
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(meshcat.web_url())
        page.wait_for_selector("canvas", timeout=20_000)
        page.get_by_text("Open Controls").click()
        names = tuner.slider_names
        row = page.locator("li.cr.number", has_text=names["C2"])
        row.locator("input").fill("12")
        row.locator("input").press("Enter")

        def on_chunk(root_context) -> None:
            tuner.apply(root_context)
            if root_context.get_time() >= 0.1 - 1e-9 and not clicked:
                page.get_by_text("Stop", exact=True).click()
                clicked.append(True)

        clicked: list[bool] = []
        result = simulate(
            built, duration=3.0, chunk=0.05, on_chunk=on_chunk, stop_requested=tuner.stop_requested
        )
    finally:
        page.close()
    # The typed value reached the tuner (its write into the loop's parameter is checked
    # in tests/test_live_tuning.py), and the click ended the 3-s run early.
    assert tuner.values()["C2"] == pytest.approx(12.0)
    assert clicked and result.duration < 0.5


def test_live_url_shows_the_recording_while_run_waits(browser, tmp_path: Path) -> None:
    """The URL that `run` prints still shows the run once the results are written."""
    from terminal_run import WAIT_RE, TerminalRun

    live = 2.0  # s of initialization: the robots drive towards their targets at 2 m/s
    with TerminalRun("triangle_line", "--duration", f"{live:g}", "--out", str(tmp_path)) as run:
        m = run.read_until(WAIT_RE, timeout=120)
        assert m, run.text
        page = browser.new_page(viewport=VIEWPORT)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            page.goto(m.group(1))
            page.wait_for_selector("canvas", timeout=20_000)
            # The finished recording was published to the live server: it is playable.
            page.wait_for_function(
                "() => window.viewer && viewer.animator.actions.length > 0", timeout=20_000
            )
            duration = page.evaluate(
                "() => Math.max(...viewer.animator.actions.map(a => a._clip.duration))"
            )
            shots = []
            for t in (0.0, live):
                page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({t}); }}")
                _next_frames(page)
                shots.append(page.screenshot())
        finally:
            page.close()
        assert run.proc.poll() is None, run.text  # still serving
        run.type(b"\n")
        assert run.finish(timeout=30) == 0, run.text
    assert not errors, errors
    assert duration == pytest.approx(live, abs=0.1)
    before, after = _robot_pixels(shots[0], 3), _robot_pixels(shots[1], 3)
    for i in range(3):
        assert len(before[i]) > 50 and len(after[i]) > 50, (i, len(before[i]), len(after[i]))
        # 2 s at 2 m/s towards the targets near the leader, i.e. to +x.
        c0, c1 = before[i].mean(axis=0), after[i].mean(axis=0)
        assert c1[0] > c0[0] + 20, (i, c0, c1)


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory) -> Path:
    """A comparison folder as `compare` writes it, from hand-made runs (no simulation)."""
    from formation_drake.batch import RunSpec
    from formation_drake.cli.compare import collect, write_outputs

    rng = np.random.default_rng(3)
    rows, specs = [], []
    for seed in range(4):
        for k, c in enumerate(("fsmc", "smc")):
            spec = RunSpec("triangle_line", (), seed, c, 7.0)
            row = {"run_id": spec.run_id, "controller": c, "seed": seed, "status": "ok"}
            row["init_time"] = 5.03
            for m in ("ave_x", "ave_y", "ave_v", "settle_v", "tv_torque", "hf_share"):
                per = (1.0 + k) * 1e-3 * (1.0 + 0.1 * rng.standard_normal(3))
                for i, v in enumerate(per):
                    row[f"per_robot.{m}.{i}"] = float(v)
                row[f"mean.{m}"] = float(per.mean())
            rows.append(row)
            specs.append(spec)
    out = tmp_path_factory.mktemp("browser_compare")
    comp = collect(out, ["fsmc", "smc"], specs, rows, out / "runs")
    settings = [
        "scenario: triangle_line",
        "controllers: fsmc, smc",
        "seeds: 0..3 (4 per controller)",
    ]
    write_outputs(comp, "triangle_line: fsmc vs smc", settings)
    return out


def test_compare_page_header_settings_and_tables(compare_dir: Path, browser) -> None:
    """The compare page as a reader sees it: one title, one settings list, both tables."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto((compare_dir / "index.html").as_uri())
    # The title and the outcome (a badge after it), shown once.
    assert page.locator("h1").all_inner_texts() == ["triangle_line: fsmc vs smc all 8 runs ok"]
    assert page.locator("h1 .outcome").inner_text() == "all 8 runs ok"
    assert page.get_by_text("triangle_line: fsmc vs smc", exact=False).count() == 1
    # The settings are one bulleted list, each line its own item, shown once.
    items = page.locator("ul").first.locator("li").all_inner_texts()
    assert items == [
        "scenario: triangle_line",
        "controllers: fsmc, smc",
        "seeds: 0..3 (4 per controller)",
    ]
    assert page.get_by_text("seeds: 0..3", exact=False).count() == 1
    tables = page.locator("table")
    assert tables.count() >= 2  # means, tests (and the safety counts)
    heads = tables.nth(0).locator("th").all_inner_texts()
    assert heads == ["Target", "Unit", "Detection point", "fsmc", "smc"]
    points = tables.nth(0).locator("tbody tr td:nth-child(3)").all_inner_texts()
    assert points[:4] == ["f1", "f2", "f3", "f (robot mean)"]
    assert "f (of the mean error)" in points
    tests = page.locator("table", has=page.locator("th", has_text="p (Holm)"))
    assert tests.count() == 1
    test_heads = tests.locator("th").all_inner_texts()
    assert test_heads[:8] == [
        "Target",
        "Unit",
        "Controller",
        "Difference - fsmc (95 % CI)",
        "Ratio to fsmc",
        "p (paired t)",
        "p (Wilcoxon)",
        "p (Holm)",
    ]
    assert tests.locator("tbody tr").count() == 6  # 6 indices x 1 controller at f
    # The table is laid out as a table (columns side by side), not a run-on paragraph.
    boxes = [tables.nth(0).locator("th").nth(i).bounding_box() for i in range(2)]
    assert boxes[1]["x"] > boxes[0]["x"] + boxes[0]["width"] - 1
    page.wait_for_function("() => [...document.images].every(i => i.complete)", timeout=10_000)
    broken = page.evaluate(
        "() => [...document.images].filter(i => i.naturalWidth === 0).map(i => i.src)"
    )
    assert broken == []
    assert all(u.startswith(("file:", "data:", "blob:")) for u in requests), requests
    page.close()


# The 3-D robots of Drake's MeshcatVisualizer in the replay: which model instances are
# under drake/visualizer, and each right wheel's world orientation and each chassis'
# world position at animation time t.
MULTIBODY_PROBE = """(t) => {
  viewer.animator.pause(); viewer.animator.seek(t);
  const root = viewer.scene_tree.find(["drake", "visualizer"]);
  const models = Object.keys(root.children).filter(k => k.startsWith("robot_")).sort();
  const pose = (model, link) => {
    const o = root.children[model].children[link].object;
    o.updateMatrixWorld(true);
    const e = o.matrixWorld.elements;
    return { m: Array.from(e), x: e[12], y: e[13], z: e[14] }; };
  return { models,
           wheels: models.map(m => pose(m, "right_wheel").m),
           chassis: models.map(m => pose(m, "chassis")) };
}"""


# The camera of a replay: perspective or not, orbit controls on, and the elevation of
# the line of sight (Meshcat's three.js world is y-up) [deg].
CAMERA_PROBE = """() => {
  const cam = viewer.camera; cam.updateMatrixWorld(true);
  const p = new cam.position.constructor().setFromMatrixPosition(cam.matrixWorld);
  const d = p.clone().sub(viewer.controls.target);
  return { perspective: !!cam.isPerspectiveCamera, rotate: viewer.controls.enableRotate,
           elevation: Math.asin(d.y / d.length()) * 180 / Math.PI };
}"""


@pytest.mark.multibody
def test_multibody_replay_shows_3d_robots_with_turning_wheels(tmp_path: Path, browser) -> None:
    """`--plant multibody` records Drake's MeshcatVisualizer: three robot models
    in the replay, their chassis move and their wheels turn with the animation time."""
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    s = load_scenario("triangle_line")
    s.plant.name = "multibody"
    s.simulation.duration = 1.5  # initialization: the robots drive towards their targets
    execute_run(s, tmp_path, meshcat=True, quiet=True)
    page = browser.new_page(viewport=VIEWPORT)
    page.goto((tmp_path / "replay.html").as_uri())
    page.wait_for_function(
        "() => window.viewer && viewer.animator.actions.length > 0", timeout=20_000
    )
    # It opens with an oblique perspective camera that can be orbited (3-D robots are
    # seen as 3-D): the view looks down at the formation at 20-70 degrees.
    camera = page.evaluate(CAMERA_PROBE)
    assert camera["perspective"] and camera["rotate"], camera
    assert 20 < camera["elevation"] < 70, camera
    early, late = page.evaluate(MULTIBODY_PROBE, 0.1), page.evaluate(MULTIBODY_PROBE, 1.4)
    assert early["models"] == ["robot_0", "robot_1", "robot_2"]
    for i in range(3):
        a, b = early["chassis"][i], late["chassis"][i]
        assert np.hypot(b["x"] - a["x"], b["z"] - a["z"]) > 0.3, (i, a, b)  # it drove
        turned = np.abs(np.subtract(early["wheels"][i][:12], late["wheels"][i][:12])).max()
        assert turned > 0.2, (i, turned)  # the wheel's orientation changed
    page.close()


# ---------------------------------------------------------------------------------------
# What a researcher sees: pages figures-first, a diagram that fits, a replay that tells
# the time, a large formation's replay that loads.
# ---------------------------------------------------------------------------------------

PAGE_VIEWPORT = {"width": 1280, "height": 900}
# A laptop's screen: the run page's verdict and torque must be on it.
FIRST_SCREEN = {"width": 1280, "height": 800}


def _open_page(browser, path: Path):
    page = browser.new_page(viewport=PAGE_VIEWPORT)
    page.goto(path.as_uri())
    page.wait_for_function("() => [...document.images].every(i => i.complete)", timeout=10_000)
    return page


def test_run_page_opens_with_the_verdict_and_torque_then_the_trajectory(
    run_dir: Path, browser
) -> None:
    """On the first screen of a 1280 x 800 window: the title with the plant and the
    outcome, the verdict, the commanded and applied torque, then the picture that
    answers "did it work"; every figure captioned; the diagram shown whole at its size."""
    page = browser.new_page(viewport=FIRST_SCREEN)
    page.goto((run_dir / "index.html").as_uri())
    page.wait_for_function("() => [...document.images].every(i => i.complete)", timeout=10_000)
    assert page.locator("h1").inner_text() == "triangle_line: fsmc on the wheeled plant ok"
    verdict = page.locator("p.verdict")
    assert verdict.count() == 1
    text = verdict.inner_text()
    assert "settled" in text and "safety: no violation" in text, text
    torque = page.locator("table.torque").bounding_box()
    box = verdict.bounding_box()
    assert box["y"] + box["height"] < torque["y"] + torque["height"] <= FIRST_SCREEN["height"]
    first = page.locator("figure img").first
    assert first.get_attribute("src") == "trajectory.png"
    top = first.bounding_box()["y"]
    assert torque["y"] < top < FIRST_SCREEN["height"], top
    captions = page.locator("figcaption").all_inner_texts()
    assert len(captions) == 4 and all(len(c) > 120 for c in captions), captions
    assert "grey" in captions[0] and "dashed" in captions[0]  # how to read the marks
    diagram = page.evaluate(
        """() => { const i = document.querySelector("img.diagram");
                   const r = i.getBoundingClientRect();
                   return { natural: i.naturalWidth, shown: r.width, right: r.right,
                            page: document.documentElement.clientWidth,
                            scroll: document.documentElement.scrollWidth }; }"""
    )
    # Within the page, no sideways scrolling, and not shrunk: drawn at its own size.
    assert diagram["right"] <= diagram["page"] and diagram["scroll"] <= diagram["page"]
    assert diagram["shown"] >= diagram["natural"] - 1, diagram
    assert diagram["natural"] <= 1200 - 64, diagram
    page.close()


# Pairs (edge label, arrowhead) whose boxes overlap in Graphviz's SVG.
LABEL_ON_ARROWHEAD = """() => {
  const heads = [...document.querySelectorAll("g.edge polygon")].map(p => p.getBBox());
  const texts = [...document.querySelectorAll("g.edge text")]
    .map(t => [t.textContent, t.getBBox()]);
  const hit = (a, b) => a.x < b.x + b.width && b.x < a.x + a.width &&
                        a.y < b.y + b.height && b.y < a.y + a.height;
  const out = [];
  for (const [s, t] of texts) for (const h of heads) if (hit(t, h)) out.push(s);
  return { overlaps: out, heads: heads.length, texts: texts.length };
}"""


def test_diagram_has_no_label_on_an_arrowhead(run_dir: Path, browser) -> None:
    page = browser.new_page(viewport=PAGE_VIEWPORT)
    page.goto((run_dir / "diagram.svg").as_uri())
    found = page.evaluate(LABEL_ON_ARROWHEAD)
    page.close()
    assert found["heads"] > 10 and found["texts"] > 10, found
    assert found["overlaps"] == [], found


def test_compare_page_opens_with_the_verdict_then_a_figure(compare_dir: Path, browser) -> None:
    page = browser.new_page(viewport=FIRST_SCREEN)
    page.goto((compare_dir / "index.html").as_uri())
    page.wait_for_function("() => [...document.images].every(i => i.complete)", timeout=10_000)
    first = page.locator("figure img").first
    assert first.get_attribute("src") == "velocity_indices.png"
    box = page.locator("p.verdict").bounding_box()
    # The verdict on the first screen of a 1280 x 800 window, the figure right under it.
    assert box["y"] + box["height"] < first.bounding_box()["y"] < FIRST_SCREEN["height"]
    verdict = page.locator("p.verdict").inner_text()
    # The fixture has no combined index: the verdict names the first index it has.
    assert verdict.startswith("8 of 8 runs ok; Ave_x at f [10^-3 m], lower is better: fsmc ")
    assert "smc vs fsmc: " in verdict, verdict
    # Every figure says how to read it: what the bars, the error bars and * mean.
    captions = page.locator("figcaption").all_inner_texts()
    assert len(captions) == 3, captions  # velocity_errors.png: no logs in this fixture
    assert "standard deviation over seeds" in captions[0] and "*" in captions[0]
    page.close()


def test_replay_readout_is_the_shown_frames_time_after_autoplay(run_dir: Path, browser) -> None:
    """After the animation played to its end the readout shows its last time (not 0),
    with the robots where that time puts them; moving the scrubber shows its time; the
    legend and the scale bar are on screen."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto((run_dir / "replay.html").as_uri())
    page.wait_for_function(
        "() => window.viewer && viewer.animator.actions.length > 0", timeout=20_000
    )
    page.wait_for_function("() => !viewer.animator.playing", timeout=120_000)
    _next_frames(page)
    probe = """() => { const r = viewer.scene_tree.find(["drake", "formation", "robot_0"]);
        return { time: document.getElementById("formation-time").textContent,
                 x: r.object.position.x, z: r.object.position.z,
                 duration: viewer.animator.duration }; }"""
    ended = page.evaluate(probe)
    assert ended["duration"] == pytest.approx(DURATION, abs=0.05)
    assert ended["time"] == f"t = {ended['duration']:.2f} s", ended
    page.evaluate("(t) => { viewer.animator.seek(t); }", ended["duration"])
    at_end = page.evaluate(probe)
    assert (at_end["x"], at_end["z"]) == pytest.approx((ended["x"], ended["z"]), abs=1e-6)
    # The scrubber of the Animations panel (dat.gui): the readout follows it.
    page.evaluate("() => viewer.animator.time_scrubber.setValue(3.2)")
    _next_frames(page)
    scrubbed = page.evaluate(probe)
    assert scrubbed["time"] == "t = 3.20 s", scrubbed
    assert abs(scrubbed["x"] - ended["x"]) > 1.0  # the robots moved back to 3.2 s
    legend = page.locator("#formation-legend").inner_text()
    for mark in ("robots f1 .. f3", "its slot", "virtual leader", "obstacle", "margin"):
        assert mark in legend, legend
    scale = page.locator("#formation-scale")
    assert scale.is_visible() and scale.inner_text().strip().endswith(" m")
    page.close()


# grid_300: the replay is reduced above FULL_REPLAY_MAX_ROBOTS robots (docs/visualization.md).
GRID_MAX_BYTES = 5_000_000
GRID_MAX_READY_S = 20.0


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory) -> Path:
    """grid_300 as shipped (30 s, 300 robots) with Meshcat on."""
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    out = tmp_path_factory.mktemp("grid_300")
    execute_run(load_scenario("grid_300"), out, meshcat=True, quiet=True)
    return out


def test_grid_300_replay_is_small_and_ready_quickly(grid_dir: Path, browser) -> None:
    import time

    size = (grid_dir / "replay.html").stat().st_size
    assert size < GRID_MAX_BYTES, size
    page = browser.new_page(viewport=VIEWPORT)
    t0 = time.monotonic()
    page.goto((grid_dir / "replay.html").as_uri())
    page.wait_for_function(
        "() => window.viewer && viewer.animator.actions.length > 0",
        timeout=1000 * GRID_MAX_READY_S,
    )
    ready = time.monotonic() - t0
    duration = page.evaluate("() => viewer.animator.duration")
    page.close()
    # The whole run, in fewer frames, to its end (the last frame is the run's last
    # logged instant, not the last kept publish at 29.64 s).
    assert duration == pytest.approx(30.0, abs=0.02), duration
    assert ready < GRID_MAX_READY_S, ready
    # The page says what the replay leaves out.
    html = (grid_dir / "index.html").read_text()
    assert "replay.html is reduced for 300 robots" in html
