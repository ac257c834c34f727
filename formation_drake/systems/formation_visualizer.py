"""FormationVisualizer: draws robots, leader, slots and trails in Drake's Meshcat."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import Context, LeafSystem

from formation_drake import colours

ROBOT_BODY = (0.36, 0.27, 0.10)  # length, width (= wheelbase 2b), height [m]
# Share of white mixed into a robot's colour for its trail, halo and slot marker, so
# that they read as "belonging to" the robot without being mistaken for it.
PALE = 0.6
# Light intensities of the 2-D view: ambient only, so a robot shows its own colour.
FLAT_LIGHTS = {
    "AmbientLight": 1.6,
    "FillLight": 0.0,
    "PointLightNegativeX": 0.0,
    "PointLightPositiveX": 0.0,
    "SpotLight": 0.0,
}
# Width / height of the window the view is fitted to (the run page embeds the replay
# at this aspect ratio).
VIEW_ASPECT = 4.0 / 3.0
# The view is the bounding box of what it frames plus this share of its size per side.
VIEW_MARGIN = 0.08
# Radius of the robot's footprint: the circle around its body (half the diagonal of
# ROBOT_BODY) [m]; the default margin of the ring drawn around each obstacle.
FOOTPRINT_RADIUS = float(np.hypot(ROBOT_BODY[0], ROBOT_BODY[1]) / 2.0)
# The replay's trails are cut into pieces that appear one after the other; at most this
# many pieces in all (a piece is one Meshcat object), at least this many frames each.
MAX_TRAIL_PIECES = 4000
MIN_PIECE_FRAMES = 4
# Above this many robots the replay is reduced so that it stays small and loads fast
# (docs/visualization.md, "Large formations"): it keeps one published frame in
# `replay_frame_step` (about REDUCED_ROBOT_FRAMES_PER_S robot-frames per simulated
# second; Meshcat interpolates between them), draws each robot as its body only (no
# nose, halo or slot marker) and the trails of REDUCED_TRAIL_ROBOTS robots (evenly spread
# over the indices) in at most REDUCED_TRAIL_PIECES pieces. Measured on grid_300 (30 s):
# 8.3 MB with 1000 robot-frames/s and every trail, 26 MB unreduced.
FULL_REPLAY_MAX_ROBOTS = 100
REDUCED_ROBOT_FRAMES_PER_S = 400.0
REDUCED_TRAIL_ROBOTS = 24
REDUCED_TRAIL_PIECES = 8
# Colours of the map (colours.py): formation outline, obstacle, obstacle margin.
OUTLINE_COLOR = Rgba(*colours.OUTLINE, 0.7)
OBSTACLE_COLOR = Rgba(*colours.OBSTACLE, 0.9)
OBSTACLE_RING_COLOR = Rgba(*colours.OBSTACLE, 1.0)
WORST_CASE_COLOR = Rgba(*colours.WORST_CASE, 0.6)
# A robot while the safety filter changes its torques: a dark translucent disc around it
# (a shadow: no robot's hue, and not the worst case's magenta).
SAFETY_FILTER_RGB = (0.1, 0.1, 0.1)
SAFETY_FILTER_COLOR = Rgba(*SAFETY_FILTER_RGB, 0.3)
# Heights of the layers (the camera looks down the z axis; higher draws on top) [m].
Z_TRAIL, Z_OUTLINE, Z_SLOT = 0.01, 0.015, 0.2


def robot_color(i: int, n: int) -> Rgba:
    """Robot i's colour of n (`colours.robot_colour`; the same in Meshcat and figures).

    For 3 robots these are red, green and blue.
    """
    return Rgba(*colours.robot_colour(i, n), 1.0)


def replay_frame_step(num_robots: int, period: float) -> int:
    """Every how many publishes (of `period` s) the replay keeps a frame: 1 up to
    FULL_REPLAY_MAX_ROBOTS robots, beyond that enough to keep the replay near
    REDUCED_ROBOT_FRAMES_PER_S robot-frames per simulated second."""
    if num_robots <= FULL_REPLAY_MAX_ROBOTS:
        return 1
    return max(1, int(np.ceil(num_robots / (REDUCED_ROBOT_FRAMES_PER_S * period))))


def pale(color: Rgba, alpha: float = 1.0, amount: float = PALE) -> Rgba:
    """`color` mixed with `amount` of white, with opacity `alpha`."""
    mix = [c + amount * (1.0 - c) for c in (color.r(), color.g(), color.b())]
    return Rgba(*mix, alpha)


def marker_color(color: Rgba) -> Rgba:
    """A dark, muted version of a robot's colour for its slot marker (`colours.dark`)."""
    return Rgba(*colours.dark((color.r(), color.g(), color.b())), 1.0)


def square_vertices(half: float, z: float = 0.0) -> np.ndarray:
    """(3, 5) vertices of a closed square of half side `half` around the origin: the
    slot marker's shape (obstacles are circles)."""
    x = np.array([-1.0, 1.0, 1.0, -1.0, -1.0]) * half
    y = np.array([-1.0, -1.0, 1.0, 1.0, -1.0]) * half
    return np.vstack([x, y, np.full(5, z)])


def dashed_circle(radius: float, z: float = 0.0, dashes: int = 24) -> tuple[np.ndarray, ...]:
    """(start, end) (3, dashes) vertex arrays of a dashed circle (`Meshcat.SetLineSegments`):
    an obstacle's margin ring."""
    a = np.linspace(0.0, 2.0 * np.pi, 2 * dashes + 1)[:-1]
    a0, a1 = a[0::2], a[1::2]
    start = np.vstack([radius * np.cos(a0), radius * np.sin(a0), np.full_like(a0, z)])
    end = np.vstack([radius * np.cos(a1), radius * np.sin(a1), np.full_like(a1, z)])
    return start, end


def circle_vertices(radius: float, z: float = 0.0, segments: int = 48) -> np.ndarray:
    """(3, segments + 1) vertices of a closed circle of `radius` around the origin."""
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    return np.vstack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, z)])


def trail_pieces(num_frames: int, num_robots: int) -> list[tuple[int, int]]:
    """[start, end] frame index pairs that cut a trail of `num_frames` into pieces.

    Consecutive pieces share their end frame, so the trail has no gaps; a piece has
    at least MIN_PIECE_FRAMES frames and all robots together at most MAX_TRAIL_PIECES
    pieces.
    """
    if num_frames < 2:
        return []
    per_robot = max(1, MAX_TRAIL_PIECES // max(num_robots, 1))
    step = max(MIN_PIECE_FRAMES, -(-(num_frames - 1) // per_robot))
    starts = range(0, num_frames - 1, step)
    return [(a, min(a + step, num_frames - 1)) for a in starts]


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server bound to localhost only (docs/equations.md, "Failure behaviour").

    Args:
        port: a fixed port; by default the first free one from 7000.
    """
    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = port
    return Meshcat(params)


def view_box(
    points: np.ndarray, margin: float = VIEW_MARGIN, min_size: float = 2.0
) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) framing the (K, 2) `points` with a margin.

    Args:
        points: x, y positions to frame [m]; non-finite rows are ignored.
        margin: share of the box size added on each side.
        min_size: the box is at least this wide and tall [m].
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    if p.size == 0:
        p = np.zeros((1, 2))
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = (lo + hi) / 2.0
    half = np.maximum((hi - lo) * (0.5 + margin), min_size / 2.0)
    return (centre[0] - half[0], centre[0] + half[0], centre[1] - half[1], centre[1] + half[1])


class FormationVisualizer(LeafSystem):
    """Publishes the formation to Meshcat every `period` seconds, seen from above: a map.

    Each robot is an oriented box in its own colour (`robot_color`) with a black nose on
    its front showing its heading, over a pale disc of the same hue (its halo) that keeps
    it visible when the view frames a long run. Its slot (its reference) is a square in
    a dark shade of its hue, drawn above the robot so that both stay visible when the
    robot sits on its slot. The virtual leader is a dark grey disc with a bar along its
    heading; obstacles (`draw_obstacles`) are grey discs of their true influence radius
    inside a dashed grey ring at their safety margin (colours: `report.colours`). The
    2-D top-down camera frames `set_view`'s box; `use_oblique_camera` makes it a 3-D
    view that can be orbited (the multibody plant's robots).

    Beyond FULL_REPLAY_MAX_ROBOTS robots the replay is reduced (`reduction_note`): one
    frame in `replay_frame_step`, bodies only, trails in REDUCED_TRAIL_PIECES pieces.
    Transforms are published with the simulation time, so a Meshcat recording
    (``Meshcat.StartRecording``) followed by ``StaticHtml()`` replays the run offline.

    While the run goes on, each robot's trail is a pale line of its hue, redrawn every
    `trail_every` publishes. `record_map()` (after the run, before
    ``StopRecording``) turns the recording into a map that follows the animation time:
    each trail grows with it (its pieces appear as the robot passes), and the
    formation's outline (the convex hull of the slots, `formations.outline_edges`)
    joins the robots at every frame.

    Layers are separate Meshcat paths under `prefix`: robot_i, slot_i, leader,
    obstacles, trail_i (live), trails/robot_i/piece_k (replay), outline/edge_k; a
    further layer (e.g. safety markers) can be added under its own path.

    Ports:
        robot_state (input, 5N): robot-major [x, y, theta, v, w].
        reference (input, 5N): robot-major [x_d, y_d, theta_d, v_d, w_d].
        leader_pose (input, 3): [x_L, y_L, theta_L].

    Args:
        meshcat: the Meshcat to draw in.
        num_robots: N.
        period: publish period [s].
        trail_every: live trails are redrawn every this many publishes.
        prefix: the Meshcat path everything is drawn under.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        num_robots: int,
        period: float,
        trail_every: int = 10,
        prefix: str = "formation",
    ) -> None:
        super().__init__()
        self._meshcat = meshcat
        self.num_robots = n = num_robots
        self._prefix = prefix
        self._state_port = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._ref_port = self.DeclareVectorInputPort("reference", 5 * n)
        self._leader_port = self.DeclareVectorInputPort("leader_pose", 3)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self._trail_every = trail_every
        self._count = 0
        self._trails: list[list[np.ndarray]] = [[] for _ in range(n)]
        # What was published, for record_map: times, (N, 2) positions, (N, 2) slots.
        self._times: list[float] = []
        self._slots: list[np.ndarray] = []
        self._line_width = 0.02  # outline thickness [m], set by frame()
        self.reduced = n > FULL_REPLAY_MAX_ROBOTS
        self.frame_step = replay_frame_step(n, period)
        self._period = period
        self.oblique = False
        self._box = (-6.0, 6.0, -6.0, 6.0)
        self.has_obstacles = False
        self.has_violation = False
        self.has_filter_marks = False
        self._setup_scene()

    def _setup_scene(self) -> None:
        m, p, n = self._meshcat, self._prefix, self.num_robots
        m.Delete(p)
        length, width, height = ROBOT_BODY
        for i in range(n):
            color = robot_color(i, n)
            m.SetObject(f"{p}/robot_{i}/body", Box(length, width, height), color)
            if self.reduced:
                continue
            m.SetObject(f"{p}/robot_{i}/nose", Sphere(width / 4), Rgba(0.05, 0.05, 0.05, 1.0))
            m.SetTransform(f"{p}/robot_{i}/nose", RigidTransform([length / 2, 0, height / 2]))
        self.set_marker_radius(0.3)
        m.SetObject(f"{p}/leader/disc", Cylinder(0.12, 0.02), Rgba(0.25, 0.25, 0.25, 1.0))
        m.SetObject(f"{p}/leader/heading", Box(0.3, 0.04, 0.03), Rgba(0.25, 0.25, 0.25, 1.0))
        m.SetTransform(f"{p}/leader/heading", RigidTransform([0.15, 0.0, 0.0]))
        self.set_view(-6.0, 6.0, -6.0, 6.0)

    def set_marker_radius(self, radius: float) -> None:
        """Radius of the pale halo disc under each robot [m] (0 hides the halos).

        The slot squares get a half side of 0.7 of it (at least the robot's half width),
        so a robot on its slot sits inside its square. A reduced replay has neither.
        """
        m, p, n = self._meshcat, self._prefix, self.num_robots
        if self.reduced:
            return
        half = max(0.7 * radius, 0.6 * ROBOT_BODY[1])
        for i in range(n):
            color = robot_color(i, n)
            m.SetLine(f"{p}/slot_{i}", square_vertices(half), 2.0, marker_color(color))
            path = f"{p}/robot_{i}/halo"
            if radius <= 0:
                m.Delete(path)
                continue
            m.SetObject(path, Cylinder(radius, 0.005), pale(color, 0.45, 0.4))
            m.SetTransform(path, RigidTransform([0.0, 0.0, -ROBOT_BODY[2] / 2]))

    def set_view(self, xmin: float, xmax: float, ymin: float, ymax: float) -> None:
        """Look straight down on the box [xmin, xmax] x [ymin, ymax] [m] (2-D render mode).

        Meshcat keeps the view's left, bottom and top edges and fits the right edge to
        the window's aspect ratio, so the box is centred in a VIEW_ASPECT window and
        shown whole in any wider one (extra room appears on the right).
        """
        m = self._meshcat
        self._box = (xmin, xmax, ymin, ymax)
        if self.oblique:
            self._set_oblique_view()
            return
        cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
        half_h = max(ymax - ymin, (xmax - xmin) / VIEW_ASPECT) / 2.0
        half_w = VIEW_ASPECT * half_h
        m.Set2dRenderMode(
            X_WC=RigidTransform([0.0, 0.0, 10.0]),
            xmin=cx - half_w,
            xmax=cx + half_w,
            ymin=cy - half_h,
            ymax=cy + half_h,
        )
        # Flat, even light for a map seen from above: Meshcat's point and spot lights put
        # position-dependent highlights on the robots that wash their colours out.
        for light, intensity in FLAT_LIGHTS.items():
            m.SetProperty(f"/Lights/{light}/<object>", "intensity", intensity)

    def use_oblique_camera(self) -> None:
        """Look at the box from above at an angle, with a perspective camera that can be
        orbited (for 3-D robots, the multibody plant); lights as Meshcat's default."""
        self.oblique = True
        self._meshcat.ResetRenderMode()
        self._set_oblique_view()

    def _set_oblique_view(self) -> None:
        xmin, xmax, ymin, ymax = self._box
        cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
        size = max(xmax - xmin, ymax - ymin)
        # From the south-south-west, about 35 degrees above the ground, close enough that
        # the 0.36-m robots are seen as 3-D bodies and the box is mostly in view.
        eye = [cx - 0.25 * size, cy - 0.45 * size, 0.36 * size]
        self._meshcat.SetCameraPose(eye, [cx, cy, 0.0])

    def frame(self, points: np.ndarray, min_spacing: float | None = None) -> None:
        """Frame the (K, 2) `points` and size the halos so a robot stays visible.

        Args:
            points: positions the view must show [m], e.g. the logged robot paths.
            min_spacing: smallest distance between two slots [m]; the halo radius stays
                below 0.45 of it so neighbouring halos do not merge.
        """
        xmin, xmax, ymin, ymax = view_box(points)
        self.set_view(xmin, xmax, ymin, ymax)
        # About 1.2 % of the view's larger side: a dozen pixels on a typical screen.
        size = max(xmax - xmin, ymax - ymin)
        radius = max(0.25, 0.012 * size)
        if min_spacing is not None and np.isfinite(min_spacing) and min_spacing > 0:
            radius = min(radius, 0.45 * min_spacing)
        self.set_marker_radius(radius)
        # Two to three pixels on a typical screen.
        self._line_width = max(0.01, 0.0025 * size)

    def draw_obstacles(
        self, obstacles: Sequence[Sequence[float]], margin: float | None = None
    ) -> None:
        """Obstacles [x, y, influence radius] (Sec. 3.1, Eq. (2)) at their true size.

        Each is a grey disc of its influence radius inside a dashed grey ring of radius
        influence radius + `margin`: how close a robot's centre may come (default
        FOOTPRINT_RADIUS, the robot's footprint; a planner margin can be added by the
        caller). The ring also finds a 4-cm obstacle in a wide view.
        """
        m, p = self._meshcat, self._prefix
        margin = FOOTPRINT_RADIUS if margin is None else float(margin)
        self.has_obstacles = len(obstacles) > 0
        self._margin = margin
        m.Delete(f"{p}/obstacles")
        for k, (x, y, r) in enumerate(obstacles):
            path = f"{p}/obstacles/obstacle_{k}"
            m.SetObject(f"{path}/disc", Cylinder(float(r), 0.02), OBSTACLE_COLOR)
            m.SetTransform(f"{path}/disc", RigidTransform([0.0, 0.0, 0.01]))
            if margin > 0:
                start, end = dashed_circle(float(r) + margin, 0.02)
                m.SetLineSegments(f"{path}/margin", start, end, 2.0, OBSTACLE_RING_COLOR)
            m.SetTransform(path, RigidTransform([float(x), float(y), 0.0]))

    def mark_violation(self, index: int, x: float, y: float) -> None:
        """A magenta disc where a safety violation happened (`formation_drake.evaluation.safety`).

        Static for the whole replay, drawn at ``<prefix>/safety/violation_<index>``.
        """
        path = f"{self._prefix}/safety/violation_{index}"
        self.has_violation = True
        self._meshcat.SetObject(path, Cylinder(0.25, 0.03), WORST_CASE_COLOR)
        self._meshcat.SetTransform(path, RigidTransform([float(x), float(y), 0.2]))

    def mark_filter_activity(self, times: np.ndarray, acted: np.ndarray) -> None:
        """Mark each robot while the safety filter changed its torques (call after the
        run, while still recording; docs/safety.md "What a run says").

        A dark translucent disc around robot i (``<prefix>/robot_i/safety_filter``, so it moves
        with it) is visible in the published frames in whose interval the filter acted
        on it at any control sample.

        Args:
            times: (T,) control-log times [s].
            acted: (T, N) true where the filter changed robot i's torque.
        """
        frames = np.asarray(self._times, dtype=float)
        acted = np.asarray(acted, dtype=bool)
        if not frames.size or not acted.size or not acted.any():
            return
        m, p = self._meshcat, self._prefix
        # Frame f shows the samples in (frames[f-1], frames[f]].
        cuts = np.searchsorted(np.asarray(times, dtype=float), frames, side="right")
        starts = np.concatenate([[0], cuts[:-1]])
        cum = np.vstack([np.zeros((1, acted.shape[1]), int), np.cumsum(acted, axis=0)])
        shown = (cum[cuts] - cum[starts]) > 0  # (frames, N)
        radius = 0.3 * max(ROBOT_BODY[0], ROBOT_BODY[1]) + 0.2
        self.has_filter_marks = True
        for i in np.flatnonzero(shown.any(axis=0)):
            path = f"{p}/robot_{i}/safety_filter"
            m.SetObject(path, Cylinder(radius, 0.004), SAFETY_FILTER_COLOR)
            m.SetTransform(path, RigidTransform([0.0, 0.0, -ROBOT_BODY[2] / 2 - 0.004]))
            previous = None
            for f, on in enumerate(shown[:, i]):
                if on != previous:
                    m.SetProperty(path, "visible", bool(on), float(frames[f]))
                    previous = on

    def draw_state(self, state: np.ndarray) -> None:
        """Show the robots at the stacked (5N,) `state` now (before the first publish).

        Not part of a recording: the replay starts from the first published sample.
        """
        m, p = self._meshcat, self._prefix
        x = np.asarray(state, dtype=float).reshape(-1, 5)
        for i in range(self.num_robots):
            pose = RigidTransform(RollPitchYaw(0, 0, x[i, 2]), [x[i, 0], x[i, 1], 0.05])
            m.SetTransform(f"{p}/robot_{i}", pose)
            if not self.reduced:
                m.SetTransform(f"{p}/slot_{i}", RigidTransform([x[i, 0], x[i, 1], Z_SLOT]))

    def _publish(self, context: Context) -> None:
        keep = self._count % self.frame_step == 0
        self._count += 1
        if not keep:
            return
        self._emit(
            context.get_time(),
            self._state_port.Eval(context),
            self._ref_port.Eval(context),
            self._leader_port.Eval(context),
        )

    def finish(
        self, t: float, state: np.ndarray, reference: np.ndarray, leader: np.ndarray
    ) -> bool:
        """Record the run's last instant as the replay's last frame, so the replay ends
        at the run's end (a reduced replay keeps one publish in `frame_step`, and the
        last publish can fall before the end); call it after the run, before
        `record_map`. Returns whether a frame was added.

        Args:
            t: the time of the run's last logged sample [s].
            state: the stacked (5N,) robot states then; reference: their (5N,)
                references; leader: the (3,) leader pose.
        """
        if self._times and t <= self._times[-1] + 1e-9:
            return False
        self._emit(float(t), state, reference, leader)
        return True

    def _emit(self, t: float, state, reference, leader) -> None:
        """One frame of the map at time `t`: robots, slots, leader, trails."""
        x = np.asarray(state, dtype=float).reshape(-1, 5)
        r = np.asarray(reference, dtype=float).reshape(-1, 5)
        leader = np.asarray(leader, dtype=float)
        m, p = self._meshcat, self._prefix
        for i in range(self.num_robots):
            pose = RigidTransform(RollPitchYaw(0, 0, x[i, 2]), [x[i, 0], x[i, 1], 0.05])
            m.SetTransform(f"{p}/robot_{i}", pose, t)
            if not self.reduced:
                m.SetTransform(f"{p}/slot_{i}", RigidTransform([r[i, 0], r[i, 1], Z_SLOT]), t)
            self._trails[i].append(x[i, :2].copy())
        self._times.append(t)
        self._slots.append(r[:, :2].copy())
        m.SetTransform(
            f"{p}/leader",
            RigidTransform(RollPitchYaw(0, 0, leader[2]), [leader[0], leader[1], 0.03]),
            t,
        )
        if len(self._times) % self._trail_every == 0:
            self.draw_trails()
        m.SetSimulationTime(t)

    def draw_trails(self) -> None:
        """(Re)draw each robot's path so far as a pale line of its hue."""
        m, p, n = self._meshcat, self._prefix, self.num_robots
        for i in self.trail_robots():
            pts = self._trails[i]
            if len(pts) < 2:
                continue
            xy = np.asarray(pts).T
            vertices = np.vstack([xy, np.full((1, xy.shape[1]), Z_TRAIL)])
            m.SetLine(f"{p}/trail_{i}", vertices, 2.0, pale(robot_color(i, n), 1.0, 0.35))

    def record_map(self) -> None:
        """Make the recording a map that follows the animation time (call it after the
        run, while still recording).

        The live trails give way to trails cut into pieces (`trail_pieces`) that are
        hidden at t = 0 and appear when the robot has driven them, so a trail always
        ends at most one piece behind its robot; and the formation's outline joins the
        robots at every published frame (a bar per hull edge, moved and stretched).
        """
        m, p, n = self._meshcat, self._prefix, self.num_robots
        times = self._times
        if not times:
            return
        t0 = times[0]
        for i in range(n):
            m.Delete(f"{p}/trail_{i}")
        m.Delete(f"{p}/trails")
        xy = np.stack([np.asarray(tr) for tr in self._trails], axis=1)  # (T, N, 2)
        for i in self.trail_robots():
            color = pale(robot_color(i, n), 1.0, 0.35)
            pieces = trail_pieces(len(times), n)
            if self.reduced and len(pieces) > REDUCED_TRAIL_PIECES:
                step = -(-(len(times) - 1) // REDUCED_TRAIL_PIECES)
                ends = list(range(0, len(times) - 1, step))
                pieces = [(a, min(a + step, len(times) - 1)) for a in ends]
            for k, (a, b) in enumerate(pieces):
                path = f"{p}/trails/robot_{i}/piece_{k}"
                seg = xy[a : b + 1, i, :].T
                m.SetLine(path, np.vstack([seg, np.full((1, seg.shape[1]), Z_TRAIL)]), 2.0, color)
                m.SetProperty(path, "visible", False, t0)
                m.SetProperty(path, "visible", True, times[b])
        self._record_outline(xy)

    def _record_outline(self, xy: np.ndarray) -> None:
        """The outline's bars: unit boxes along x, moved onto each edge at every frame
        and stretched to its length (a `scale` track on the child `bar`)."""
        from formation_drake.laws.formation_shapes import outline_edges

        m, p = self._meshcat, self._prefix
        m.Delete(f"{p}/outline")
        edges = outline_edges(self._slots[-1])
        w = self._line_width
        for k, (i, j) in enumerate(edges):
            path = f"{p}/outline/edge_{k}"
            m.SetObject(f"{path}/bar", Box(1.0, w, 0.005), OUTLINE_COLOR)
            for f, t in enumerate(self._times):
                d = xy[f, j] - xy[f, i]
                mid = (xy[f, i] + xy[f, j]) / 2.0
                yaw = float(np.arctan2(d[1], d[0]))
                m.SetTransform(path, RigidTransform(RollPitchYaw(0, 0, yaw), [*mid, Z_OUTLINE]), t)
                m.SetProperty(
                    f"{path}/bar", "scale", [max(float(np.hypot(*d)), 1e-6), 1.0, 1.0], t
                )

    def trail_robots(self) -> list[int]:
        """Indices of the robots whose trails the replay draws (all unless reduced)."""
        n = self.num_robots
        if not self.reduced or n <= REDUCED_TRAIL_ROBOTS:
            return list(range(n))
        return sorted(set(np.linspace(0, n - 1, REDUCED_TRAIL_ROBOTS).round().astype(int)))

    def reduction_note(self) -> str | None:
        """What a reduced replay leaves out (None when it is complete)."""
        if not self.reduced:
            return None
        return (
            f"replay.html is reduced for {self.num_robots} robots (more than "
            f"{FULL_REPLAY_MAX_ROBOTS}): one frame every {self.frame_step * self._period:g} s "
            f"(of {self._period:g} s published; the animation interpolates between them), "
            "robots drawn as their bodies only (no nose, halo or slot marker), the trails of "
            f"{len(self.trail_robots())} robots in {REDUCED_TRAIL_PIECES} pieces each; "
            "log.npz and the figures have every sample and every robot."
        )

    def legend_html(self) -> str:
        """The replay's legend (HTML, inline style): what each mark is, in its colours."""
        n = self.num_robots

        def swatch(css: str) -> str:
            return f'<span style="display:inline-block;width:14px;height:14px;{css}"></span>'

        if colours.uses_colormap(n):
            ends = (0, n // 2, n - 1)
            stops = ", ".join(colours.hex_colour(colours.robot_colour(i, n)) for i in ends)
            robots = (
                f'<span style="display:inline-block;width:60px;height:10px;'
                f'background:linear-gradient(90deg, {stops})"></span> robots f1 .. f{n}'
            )
        else:
            robots = (
                "".join(
                    swatch(f"background:{colours.hex_colour(colours.robot_colour(i, n))}")
                    for i in range(min(n, colours.QUALITATIVE_ROBOTS))
                )
                + " robots "
                + (f"f1 .. f{n}" if n > 1 else "f1")
            )
        rows = [robots]
        if not self.reduced:
            dark = colours.hex_colour(colours.dark(colours.robot_colour(0, n)))
            rows.append(swatch(f"border:2px solid {dark};box-sizing:border-box") + " its slot")
        rows.append(swatch("background:#404040;border-radius:50%") + " virtual leader")
        if self.has_obstacles:
            grey = colours.hex_colour(colours.OBSTACLE)
            rows.append(swatch(f"background:{grey};border-radius:50%") + " obstacle")
            rows.append(
                swatch(f"border:2px dashed {grey};border-radius:50%;box-sizing:border-box")
                + f" margin (+{self._margin:g} m)"
            )
        if self.has_filter_marks:
            shade = colours.hex_colour(SAFETY_FILTER_RGB)
            rows.append(
                swatch(f"background:{shade};border-radius:50%;opacity:0.3")
                + " safety filter acting"
            )
        if self.has_violation:
            mag = colours.hex_colour(colours.WORST_CASE)
            rows.append(swatch(f"background:{mag};border-radius:50%;opacity:0.6") + " worst case")
        body = "".join(f"<div>{r}</div>" for r in rows)
        return (
            '<div id="formation-legend" style="position:fixed;left:10px;bottom:10px;z-index:10;'
            "font:13px/1.5 system-ui,sans-serif;color:#1d1d1f;background:rgba(255,255,255,0.85);"
            f'padding:4px 9px;border-radius:4px;pointer-events:none">{body}</div>'
        )


# The replay's overlay: the time readout in the corner of `replay.html` (the time of the
# frame shown: while playing, after the animation ended, after a seek or a scrub), and,
# in the 2-D view, a scale bar sized from the orthographic camera. Plain DOM and
# requestAnimationFrame, nothing fetched.
TIME_READOUT = """
<div id="formation-time" style="position:fixed;left:10px;top:10px;z-index:10;
 font:600 16px/1.3 system-ui,sans-serif;color:#1d1d1f;background:rgba(255,255,255,0.85);
 padding:3px 9px;border-radius:4px;pointer-events:none">t = 0.00 s</div>
<div id="formation-scale" style="position:fixed;right:14px;bottom:14px;z-index:10;
 font:13px/1.3 system-ui,sans-serif;color:#1d1d1f;background:rgba(255,255,255,0.85);
 padding:3px 8px;border-radius:4px;pointer-events:none;display:none">
 <div id="formation-scale-bar" style="height:6px;border:2px solid #1d1d1f;border-top:none">
 </div><div id="formation-scale-text" style="text-align:center"></div></div>
<script>
(function () {
  var el = document.getElementById("formation-time");
  var box = document.getElementById("formation-scale");
  var bar = document.getElementById("formation-scale-bar");
  var label = document.getElementById("formation-scale-text");
  var shown = 0, last = null, hooked = null;
  function hook(an) {
    // A seek shows the frame at its time without moving the animator's own clock.
    var seek = an.seek.bind(an);
    an.seek = function (t) { shown = Math.max(0, Math.min(an.duration || 0, t)); seek(t); };
    hooked = an;
  }
  function scale() {
    var cam = viewer.camera, canvas = viewer.renderer && viewer.renderer.domElement;
    if (!cam || !cam.isOrthographicCamera || !canvas || !canvas.clientHeight) {
      box.style.display = "none"; return; }
    var mpp = (cam.top - cam.bottom) / cam.zoom / canvas.clientHeight;
    var want = 120 * mpp, p = Math.pow(10, Math.floor(Math.log10(want))), len = p;
    [1, 2, 5, 10].forEach(function (k) { if (k * p <= want) len = k * p; });
    bar.style.width = (len / mpp).toFixed(0) + "px";
    label.textContent = len + " m";
    box.style.display = "block";
  }
  function tick() {
    var an = window.viewer && viewer.animator;
    if (an && an.actions && an.actions.length) {
      if (hooked !== an) hook(an);
      // The animator's clock while it plays, when it ends and when the scrubber moves;
      // a direct seek sets `shown` itself.
      if (an.playing || an.time !== last) shown = an.time;
      last = an.time;
      el.textContent = "t = " + shown.toFixed(2) + " s";
    }
    if (window.viewer) scale();
    requestAnimationFrame(tick);
  }
  requestAnimationFrame(tick);
})();
</script>
"""


def add_time_readout(static_html: str, overlay: str = "") -> str:
    """`Meshcat.StaticHtml()` with TIME_READOUT (and `overlay`, e.g. the legend of
    `FormationVisualizer.legend_html`) before its closing body tag."""
    extra = overlay + TIME_READOUT
    k = static_html.rfind("</body>")
    if k < 0:
        return static_html + extra
    return static_html[:k] + extra + static_html[k:]
