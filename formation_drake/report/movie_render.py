"""A run's movie for papers and slides: the top-down view from log.npz as MP4 (and GIF).

Drawn with matplotlib's animation module and written by an ffmpeg binary, the one the
imageio-ffmpeg package carries (else an `ffmpeg` on the PATH); no browser, no Meshcat.
Each frame shows the robots (oriented triangles in their colours, colours.py),
their trails so far, their slots (dark squares, up to MAX_SLOT_ROBOTS robots), the
formation's outline, the virtual leader and its path, the obstacles (grey disc, dashed
margin ring), the time of the frame and a scale bar (docs/visualization.md, "Movies").
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from formation_drake import colours  # noqa: E402
from formation_drake.atomic_io import atomic_path  # noqa: E402
from formation_drake.errors import UserError  # noqa: E402

MOVIE_NAME, GIF_NAME = "movie.mp4", "movie.gif"
# Frames per second of the MP4, and at most this many frames (a long run plays faster
# than real time, by the factor the movie's caption says).
FPS = 20
MAX_FRAMES = 400
# Size of the MP4 [px] (even numbers, as H.264's 4:2:0 needs) and of the GIF's width.
SIZE = (960, 720)
GIF_WIDTH = 720
GIF_FPS = 10
# Slot squares are drawn up to this many robots (beyond, the outline shows the shape).
MAX_SLOT_ROBOTS = 100
INSTALL_HINT = "pip install imageio-ffmpeg (or install ffmpeg, e.g. apt-get install ffmpeg)"


def ffmpeg_exe() -> str:
    """Path of an ffmpeg binary: imageio-ffmpeg's, else `ffmpeg` on the PATH.

    Raises:
        UserError: neither is installed (the message says what to install).
    """
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        pass
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise UserError(f"movie: no ffmpeg found; {INSTALL_HINT}")
    return exe


def frame_times(t: np.ndarray, fps: int = FPS, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Times of the movie's frames: real time at `fps`, or faster so that the run fits
    in `max_frames` frames; the first and the last logged time are always frames."""
    t0, t1 = float(t[0]), float(t[-1])
    count = int(np.floor((t1 - t0) * fps)) + 1
    count = max(2, min(count, max_frames))
    return np.linspace(t0, t1, count)


def _scale_length(span: float) -> float:
    """A round length (1, 2 or 5 x 10^k m) near a fifth of `span` [m]."""
    want = span / 5.0
    p = 10.0 ** np.floor(np.log10(want))
    return float(max(k * p for k in (1, 2, 5) if k * p <= want))


def _triangle(x: float, y: float, th: float, size: float) -> np.ndarray:
    pts = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    c, s = np.cos(th), np.sin(th)
    return pts @ np.array([[c, s], [-s, c]]) + [x, y]


def write_movie(
    run_dir: str | Path,
    fps: int = FPS,
    max_frames: int = MAX_FRAMES,
    gif: bool = True,
    obstacles: list[list[float]] | None = None,
) -> list[Path]:
    """Write movie.mp4 (and movie.gif) of the run in `run_dir` from its log.npz.

    Args:
        run_dir: a run folder (log.npz; metrics.json for the title and the obstacles).
        fps: frames per second of the MP4.
        max_frames: at most this many frames (a long run plays faster than real time).
        gif: also write movie.gif (GIF_WIDTH px wide, GIF_FPS frames per second).
        obstacles: [x, y, radius] rows; default: the scenario's named in metrics.json.

    Returns:
        The paths written.

    Raises:
        UserError: no log.npz in `run_dir`, a truncated or damaged one
            (`run_log.DamagedLogError`), or no ffmpeg (naming what to install).
    """
    from matplotlib import animation
    from matplotlib.collections import LineCollection, PolyCollection

    from formation_drake.laws.formation_shapes import outline_edges
    from formation_drake.systems.formation_visualizer import FOOTPRINT_RADIUS, view_box

    run_dir = Path(run_dir)
    log_path = run_dir / "log.npz"
    if not log_path.is_file():
        raise UserError(f"movie: {run_dir}: no log.npz (is it a run folder of `run`?)")
    exe = ffmpeg_exe()
    from formation_drake.formats.run_log import read_log

    log = read_log(log_path, ("t", "state", "reference", "leader"))
    t, x, ref, leader = log["t"], log["state"], log["reference"], log["leader"]
    info = {}
    if (run_dir / "metrics.json").is_file():
        info = json.loads((run_dir / "metrics.json").read_text())
    if obstacles is None:
        obstacles = _scenario_obstacles(info.get("scenario"))
    n = x.shape[1]
    cols = colours.robot_colours(n)
    times = frame_times(t, fps, max_frames)
    index = np.searchsorted(t, times - 1e-9).clip(0, len(t) - 1)
    speedup = (times[-1] - times[0]) / max(len(times) - 1, 1) * fps

    w, h = SIZE
    fig = Figure(figsize=(w / 100, h / 100), dpi=100)
    # Beyond the palette's robots a colour bar above the map says which colour is which
    # robot; the map gives it room.
    cmap = colours.robot_colormap(n)
    top = 0.86 if cmap is None else 0.82
    ax = fig.add_axes((0.08, 0.07, 0.9, top))
    pts = [x[..., :2].reshape(-1, 2), ref[..., :2].reshape(-1, 2), leader[:, :2]]
    if obstacles:
        pts.append(np.asarray(obstacles, dtype=float)[:, :2])
    xmin, xmax, ymin, ymax = view_box(np.vstack(pts))
    # Fit the box into the axes' aspect so that x and y share one scale.
    aspect = (top * h) / (0.9 * w)
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    half_w = max((xmax - xmin) / 2, (ymax - ymin) / 2 / aspect)
    ax.set_xlim(cx - half_w, cx + half_w)
    ax.set_ylim(cy - half_w * aspect, cy + half_w * aspect)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.25)
    title = info.get("scenario", run_dir.name)
    if info.get("controller"):
        title += f": {info['controller']}"
    if info.get("plant"):
        title += f", {info['plant']} plant"
    ax.set_title(f"{title} ({n} robots)", fontsize=11, loc="center" if cmap is None else "left")

    import matplotlib.patches as mpatches

    for ox, oy, r in obstacles or []:
        ax.add_patch(mpatches.Circle((ox, oy), r, color=colours.OBSTACLE, alpha=0.7, lw=0))
        ax.add_patch(
            mpatches.Circle(
                (ox, oy),
                r + FOOTPRINT_RADIUS,
                fill=False,
                ec=colours.OBSTACLE,
                ls=colours.MARGIN_STYLE,
                lw=0.8,
            )
        )
    ax.plot(leader[:, 0], leader[:, 1], "--", color=colours.LEADER, lw=0.6, alpha=0.35)
    size = max(0.25, 0.012 * 2 * half_w)
    trails = LineCollection([], colors=[colours.pale(c, 0.45) for c in cols], lw=1.0)
    ax.add_collection(trails)
    edges = outline_edges(ref[-1, :, :2]) if n >= 2 else []
    outline = LineCollection([], colors=[colours.OUTLINE], lw=1.0, zorder=3)
    ax.add_collection(outline)
    slots = None
    if n <= MAX_SLOT_ROBOTS:
        slots = ax.scatter(
            ref[0, :, 0],
            ref[0, :, 1],
            s=60,
            marker="s",
            facecolors="none",
            edgecolors=[colours.dark(c) for c in cols],
            linewidths=1.0,
            zorder=4,
        )
    bodies = PolyCollection([], facecolors=cols, edgecolors="k", linewidths=0.4, zorder=5)
    ax.add_collection(bodies)
    (lead,) = ax.plot([], [], "o", color="0.25", ms=6, zorder=6)
    clock = ax.text(
        0.015,
        0.975,
        "",
        transform=ax.transAxes,
        va="top",
        fontsize=13,
        fontweight="bold",
        bbox={"fc": "white", "ec": "none", "alpha": 0.85},
    )
    if abs(speedup - 1.0) > 0.05:
        ax.text(
            0.985, 0.975, f"{speedup:.2g}x real time", transform=ax.transAxes,
            ha="right", va="top", fontsize=10, color="0.3",
        )  # fmt: skip
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    length = _scale_length(2 * half_w)
    ax.add_artist(
        AnchoredSizeBar(
            ax.transData,
            length,
            f"{length:g} m",
            "lower right",
            size_vertical=length / 25,
            color="k",
            label_top=True,
            frameon=False,
        )
    )
    legend = [
        mpatches.Patch(color=cols[0], label="robot f1" if n == 1 else f"robots f1..f{n}"),
        mpatches.Patch(fc="none", ec=colours.dark(cols[0]), label="slot"),
        mpatches.Patch(color=colours.OBSTACLE, label="obstacle (+ dashed margin)"),
    ]
    ax.legend(handles=legend if obstacles else legend[:2], fontsize=10, loc="lower left")
    if cmap is not None:  # colour is the robot's index: say which colour is which
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        # Top right, above the map (the title moves left), ticks above the bar.
        bar_ax = fig.add_axes((0.72, 0.07 + top + 0.03, 0.24, 0.018))
        bar = fig.colorbar(
            ScalarMappable(Normalize(1, n), cmap),
            cax=bar_ax,
            orientation="horizontal",
            ticks=sorted({1, (n + 1) // 2, n}),
        )
        bar.ax.set_xticklabels([f"f{i}" for i in sorted({1, (n + 1) // 2, n})])
        bar.ax.xaxis.set_ticks_position("top")
        bar.ax.tick_params(labelsize=10)
        fig.text(0.71, 0.07 + top + 0.039, "robot colour", ha="right", va="center", fontsize=10)

    def draw(k: int) -> None:
        i = int(index[k])
        trails.set_segments([x[: i + 1, r, :2] for r in range(n)])
        bodies.set_verts([_triangle(*x[i, r, :3], size) for r in range(n)])
        if slots is not None:
            slots.set_offsets(ref[i, :, :2])
        outline.set_segments([[x[i, a, :2], x[i, b, :2]] for a, b in edges])
        lead.set_data([leader[i, 0]], [leader[i, 1]])
        clock.set_text(f"t = {times[k]:.2f} s")

    anim = animation.FuncAnimation(fig, draw, frames=len(times), interval=1000 / fps)
    matplotlib.rcParams["animation.ffmpeg_path"] = exe
    writer = animation.FFMpegWriter(
        fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-preset", "veryfast"]
    )
    out = run_dir / MOVIE_NAME
    with atomic_path(out) as tmp:
        anim.save(str(tmp), writer=writer, dpi=100)
    paths = [out]
    if gif:
        gif_path = run_dir / GIF_NAME
        with atomic_path(gif_path) as tmp:
            _to_gif(exe, out, tmp)
        paths.append(gif_path)
    return paths


def _to_gif(exe: str, mp4: Path, gif: Path) -> None:
    """Convert the MP4 into a GIF with one palette for the whole clip."""
    graph = (
        f"fps={GIF_FPS},scale={GIF_WIDTH}:-1:flags=lanczos,split[a][b];"
        "[a]palettegen=max_colors=128[p];[b][p]paletteuse=dither=bayer"
    )
    subprocess.run(
        [exe, "-y", "-loglevel", "error", "-i", str(mp4), "-vf", graph, "-f", "gif", str(gif)],
        check=True,
    )


def _scenario_obstacles(name: object) -> list[list[float]]:
    """The obstacles of the shipped scenario `name` ([] if unknown)."""
    if not isinstance(name, str):
        return []
    from formation_drake.scenario import load_scenario

    try:
        return [list(map(float, o)) for o in load_scenario(name).world.obstacles]
    except (UserError, OSError, ValueError):
        return []
