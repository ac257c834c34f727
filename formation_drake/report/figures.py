"""Figures of a run and of a comparison, in the paper's look (Fig. 7-11). Matplotlib, Agg."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation_drake import colours  # noqa: E402
from formation_drake.evaluation.metrics import tracking_errors  # noqa: E402
from formation_drake.report.figure_file import save_figure  # noqa: E402

# Resolution of the run's and a comparison's figures [dots per inch].
DPI = 130
# Up to this many robots the trajectory legend names each one (f1..fN).
MAX_LEGEND_ROBOTS = 8
# Up to this many robots the trajectory shows the formation at a few instants; beyond,
# the formation where the run ended.
MAX_SNAPSHOT_ROBOTS = 30
# Up to this many robots the torque figure draws one line per robot; beyond, a band.
MAX_TORQUE_LINES = 8


def robot_colors(n: int) -> list:
    """One colour per robot, the same as the Meshcat replay's (`colours.robot_colours`)."""
    return colours.robot_colours(n)


def plot_trajectory(
    logs: dict[str, np.ndarray],
    allocation: object,
    obstacles: list[list[float]],
    path: str | Path,
    title: str = "",
    snapshots: int = 5,
    obstacle_margin: float | None = None,
    violations: Sequence[tuple[float, float, str]] = (),
) -> Path:
    """Fig. 7: robot paths (f1..fN), the leader's path, the formation at a few instants,
    the initialization paths and the obstacles.

    Obstacles are drawn to scale: a filled disc of the influence radius (with a dot at
    its centre, so a 4-cm obstacle is found) inside a ring at influence radius +
    `obstacle_margin` (default: the robot's footprint radius, as in the replay), and
    the legend (beside the plot) shows the same two marks. The snapshots join the robots
    along the formation's outline (the replay's convex hull), each labelled with its
    time just outside it on a white box. `violations` are (x, y, label) of the worst
    safety violations (`formation_drake.evaluation.safety.worst_cases`), marked with
        a magenta ring and
    their label.
    """
    t, x, leader = logs["t"], logs["state"], logs["leader"]
    n = x.shape[1]
    colors = robot_colors(n)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    many = n > MAX_SNAPSHOT_ROBOTS
    listed = n <= MAX_LEGEND_ROBOTS
    if many:  # one collection, at the figure's resolution (docs/performance.md)
        per_px = data_per_pixel(fig, x[..., :2], leader[:, :2])
        stride = pixel_stride(x[..., :2], per_px)
        _add_paths(ax, decimated(x[..., :2], stride), colors=colors, lw=0.6)
    else:
        for i in range(n):
            ax.plot(
                x[:, i, 0],
                x[:, i, 1],
                color=colors[i],
                lw=1.4,
                label=f"f{i + 1}" if listed else None,
            )
    if not listed:
        from matplotlib.lines import Line2D

        proxy = Line2D([], [], color=colors[n // 2], lw=1.4)
        how = "colour bar" if colours.uses_colormap(n) else "palette"
        proxy.set_label(f"robot paths f1..f{n} (colour by index: {how})")
    ax.plot(leader[:, 0], leader[:, 1], "--", color=colours.LEADER, lw=1.0, label="virtual leader")
    t0 = float(getattr(allocation, "init_time", 0.0))
    if t0 > 0:
        from formation_drake.allocation import path_point

        # The allocated paths as the reference follows them (with Eq. (2) detours); for
        # many robots at the figure's resolution: the longest path in chords of at most
        # DECIMATE_CHORD_PX (the reference moves at a constant speed along each path).
        samples = 400
        if many:
            longest = float(getattr(allocation, "longest_path", np.inf)) / per_px
            if np.isfinite(longest):
                samples = int(np.clip(np.ceil(longest / DECIMATE_CHORD_PX) + 1, 16, 400))
        times = np.linspace(0.0, t0, samples)
        pts = np.stack([path_point(allocation, float(tt))[0] for tt in times])
        starts = np.asarray(allocation.starts)
        if many:
            stride = pixel_stride(pts, per_px)
            _add_paths(
                ax,
                decimated(pts, stride),
                colors=colours.INIT_PATH,
                lw=1.0,
                ls=":",
                label="allocated initialization path",
            )
        else:
            for i in range(n):
                ax.plot(
                    pts[:, i, 0],
                    pts[:, i, 1],
                    ":",
                    color=colours.INIT_PATH,
                    lw=1.0,
                    label="allocated initialization path" if i == 0 else None,
                )
        ax.scatter(
            starts[:, 0],
            starts[:, 1],
            marker="o",
            facecolors="none",
            edgecolors="0.2",
            s=30 if n <= 30 else 4,  # 1000 start circles would hide the paths
            linewidths=1.0 if n <= 30 else 0.4,
            label="start",
        )
    obstacle_handles = _draw_obstacles(ax, obstacles, obstacle_margin)
    track = np.flatnonzero(t >= t0)
    # The outline the replay draws: the convex hull of the slots (the last references).
    from formation_drake.laws.formation_shapes import outline_edges

    edges = outline_edges(logs["reference"][-1, :, :2]) if n >= 2 else []
    if track.size and edges:
        if many:  # too dense for snapshots: the formation where the run ended
            _draw_formation(ax, x[-1, :, :2], edges, colors, f"formation at {t[-1]:.0f} s")
        else:
            _draw_snapshots(ax, t, x, track, snapshots, colors, edges)
    for k, (vx, vy, label) in enumerate(violations):
        ax.scatter(
            [vx],
            [vy],
            s=160,
            facecolors="none",
            edgecolors=colours.WORST_CASE,
            linewidths=2.0,
            zorder=6,
            label="worst safety violation" if k == 0 else None,
        )
        ax.annotate(
            label,
            (vx, vy),
            fontsize=9,
            color=colours.WORST_CASE,
            xytext=(8, -10),
            textcoords="offset points",
            bbox={"fc": "white", "alpha": 0.8, "ec": "none"},
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    if not listed:
        handles.insert(0, proxy)
    handles += obstacle_handles
    # Beside the plot, never over it: paths, detours and obstacles fill any corner.
    cmap = colours.robot_colormap(n)
    if cmap is not None:
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        bar = fig.colorbar(
            ScalarMappable(Normalize(1, n), cmap),
            ax=ax,
            location="bottom",
            shrink=0.6,
            pad=0.1,
        )
        bar.set_label("robot f1 .. fN (path colour)")
    ax.legend(handles=handles, fontsize=9, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title(title or "Formation trajectories (paper Fig. 7)")
    return save_figure(fig, path, dpi=DPI, close=True)


# Above MANY_ROBOTS the paths are drawn as one collection each, with the samples thinned
# so that a drawn chord is at most this long [px] at the figure's resolution: shorter
# than the width of the thinnest line, so the figure looks the same (docs/performance.md,
# "A run's outputs"; tests/test_figure_decimation.py compares the pixels).
DECIMATE_CHORD_PX = 0.5


def data_per_pixel(fig, *points: np.ndarray) -> float:
    """A lower bound of the figure's scale [data units per pixel] with equal aspect.

    The axes show at least every point of `points` (arrays of (..., 2) x, y) and are
    smaller than the figure, so their scale is at least the larger of the points' x span
    over the figure's width and y span over its height, in pixels.
    """
    w_px, h_px = fig.get_size_inches() * fig.dpi
    lo = np.min([[p[..., 0].min(), p[..., 1].min()] for p in points if p.size], axis=0)
    hi = np.max([[p[..., 0].max(), p[..., 1].max()] for p in points if p.size], axis=0)
    return float(max((hi[0] - lo[0]) / w_px, (hi[1] - lo[1]) / h_px))


def pixel_stride(paths: np.ndarray, per_px: float) -> int:
    """Every how many samples the (T, N, 2) `paths` need drawing at `per_px` data units
    per pixel (`data_per_pixel`): the largest stride whose chords stay under
    DECIMATE_CHORD_PX pixels.

    A chord of k samples is at most k times the longest step, and a step at most
    hypot(largest |dx|, largest |dy|) of one sample: the stride errs on the short side.
    """
    if len(paths) < 3 or not (per_px > 0 and np.isfinite(per_px)):
        return 1
    dx = float(np.abs(np.diff(paths[..., 0], axis=0)).max())
    dy = float(np.abs(np.diff(paths[..., 1], axis=0)).max())
    step = float(np.hypot(dx, dy))
    if not (step > 0 and np.isfinite(step)):
        return 1
    return max(1, int(DECIMATE_CHORD_PX * per_px / step))


def decimated(paths: np.ndarray, stride: int) -> np.ndarray:
    """(T', N, 2) every `stride`-th sample of `paths`, the last one always kept."""
    if stride <= 1:
        return paths
    keep = np.arange(0, len(paths), stride)
    if keep[-1] != len(paths) - 1:
        keep = np.append(keep, len(paths) - 1)
    return paths[keep]


def _add_paths(ax, paths: np.ndarray, colors, lw: float, ls: str = "-", label=None) -> None:
    """The N paths of (T, N, 2) `paths` as one LineCollection, drawn as N lines would be
    (zorder of a line, autoscaled)."""
    from matplotlib.collections import LineCollection

    lines = LineCollection(
        np.ascontiguousarray(paths.transpose(1, 0, 2)),
        colors=colors,
        linewidths=lw,
        linestyles=ls,
        zorder=2,
        label=label,
    )
    ax.add_collection(lines, autolim=True)
    ax.autoscale_view()


def _draw_obstacles(ax, obstacles: list[list[float]], margin: float | None) -> list:
    """Obstacles to scale with a centre dot, and their margin ring; returns the legend
    handles, drawn like the marks on the plot."""
    from matplotlib.lines import Line2D

    if not obstacles:
        return []
    if margin is None:
        # The visualizer's module imports pydrake.geometry (about 0.25 s); a run always
        # passes its robot's margin, so only a caller without one pays for it.
        from formation_drake.systems.formation_visualizer import FOOTPRINT_RADIUS

        margin = FOOTPRINT_RADIUS
    margin = float(margin)
    color = colours.OBSTACLE
    ob = np.asarray(obstacles, dtype=float)
    for x, y, r in ob:
        ax.add_patch(plt.Circle((x, y), r, color=color, alpha=0.6, lw=0, zorder=4))
        if margin > 0:
            ring = plt.Circle(
                (x, y), r + margin, fill=False, ec=color, lw=0.8, ls=colours.MARGIN_STYLE
            )
            ax.add_patch(ring)
    ax.plot(ob[:, 0], ob[:, 1], "o", color=color, ms=3, zorder=5)
    radii = ", ".join(f"{r:g}" for r in sorted(set(ob[:, 2].tolist())))
    handles = [
        Line2D([], [], ls="", marker="o", ms=4, color=color,
               label=f"obstacle: disc of influence radius {radii} m, to scale"),
    ]  # fmt: skip
    if margin > 0:
        handles.append(
            Line2D([], [], ls=colours.MARGIN_STYLE, color=color, lw=0.8,
                   label=f"obstacle margin ring (+{margin:g} m robot footprint)")
        )  # fmt: skip
    return handles


def _draw_formation(ax, pts: np.ndarray, edges, colors, label: str | None = None) -> None:
    """The robots at `pts` joined along the formation's outline `edges`."""
    for k, (i, j) in enumerate(edges):
        ax.plot(
            [pts[i, 0], pts[j, 0]],
            [pts[i, 1], pts[j, 1]],
            "-",
            color=colours.OUTLINE,
            lw=0.8,
            label=label if k == 0 else None,
        )
    ax.scatter(pts[:, 0], pts[:, 1], c=colors, s=18 if len(pts) <= 30 else 4, zorder=3)


def _draw_snapshots(ax, t, x, track, snapshots: int, colors, edges) -> None:
    """The formation at a few instants of the tracking phase, each labelled with its
    time on a white box just outside the snapshot: beyond its outermost robot, away
    from the middle of all snapshots (outside a circular path, ahead on a straight one),
    so a label sits on neither the outline nor the paths inside it."""
    ks = np.unique(np.linspace(track[0], track[-1], snapshots).astype(int))
    middle = np.mean([x[k, :, :2].mean(axis=0) for k in ks], axis=0)
    for k in ks:
        pts = x[k, :, :2]
        _draw_formation(
            ax, pts, edges, colors, "formation outline (snapshots)" if k == ks[0] else None
        )
        u = pts.mean(axis=0) - middle
        norm = float(np.hypot(*u))
        u = u / norm if norm > 1e-9 else np.array([0.0, 1.0])
        tip = pts[int(np.argmax(pts @ u))]
        ax.annotate(
            f"{t[k]:.0f} s",
            tip,
            fontsize=9,
            xytext=(9 * u[0], 9 * u[1]),
            textcoords="offset points",
            ha="left" if u[0] > 0.3 else "right" if u[0] < -0.3 else "center",
            va="bottom" if u[1] > 0.3 else "top" if u[1] < -0.3 else "center",
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85},
            zorder=6,
        )


def mean_velocity_errors(logs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Robot-averaged |v_d - v| and |w_d - w| over time (the curves of Fig. 8, 9).

    The logs' "errors" (a run's, and log.npz's) when there, else computed."""
    e = logs["errors"] if "errors" in logs else tracking_errors(logs["state"], logs["reference"])
    return np.abs(e[..., 3]).mean(axis=1), np.abs(e[..., 4]).mean(axis=1)


def plot_velocity_errors(
    runs: dict[str, dict[str, np.ndarray]],
    tracking_start: float,
    path: str | Path,
    settle: dict[str, tuple[float, float]] | None = None,
    title: str = "",
    bands: tuple[float, float] | None = None,
) -> Path:
    """Fig. 8/9: average linear and angular velocity tracking errors against time.

    Args:
        runs: label -> logs (one curve per label; several labels for a comparison).
        tracking_start: end of initialization [s]; the time axis starts there.
        settle: label -> (settle_v, settle_w) drawn as vertical lines.
        bands: the settling bands (m/s, rad/s), drawn as dotted horizontal lines.
    """
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    if not any(np.any(logs["t"] >= tracking_start) for logs in runs.values()):
        for ax in axes:
            ax.text(
                0.5,
                0.5,
                f"no tracking phase: the run ended before the\n"
                f"initialization finished at t = {tracking_start:.2f} s",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        axes[0].set_ylabel("mean |v_d - v| [m/s]")
        axes[1].set_ylabel("mean |w_d - w| [rad/s]")
        axes[1].set_xlabel("time since tracking start [s]")
        return save_figure(fig, path, dpi=DPI, close=True)
    if bands is not None:
        for ax, band, unit in zip(axes, bands, ("m/s", "rad/s"), strict=True):
            ax.axhline(
                band,
                color=colours.BAND,
                ls=colours.BAND_STYLE,
                lw=0.9,
                label=f"settling band {band:g} {unit}",
            )
    palette = colours.controller_colours(list(runs))
    for label, logs in runs.items():
        ev, ew = mean_velocity_errors(logs)
        tt = logs["t"] - tracking_start
        keep = tt >= 0
        # Floor at 1e-6 so the log axis shows exact zeros instead of dropping them.
        (line,) = axes[0].plot(
            tt[keep], np.maximum(ev[keep], 1e-6), lw=1.0, color=palette[label], label=label
        )
        axes[1].plot(
            tt[keep], np.maximum(ew[keep], 1e-6), lw=1.0, color=line.get_color(), label=label
        )
        if settle and label in settle:
            for ax, ts in zip(axes, settle[label], strict=True):
                if np.isfinite(ts):
                    ax.axvline(
                        ts,
                        color=line.get_color(),
                        ls="--",
                        lw=0.8,
                        label=f"{label}: settled at {ts:.2f} s",
                    )
    axes[0].set_ylabel("mean |v_d - v| [m/s]")
    axes[1].set_ylabel("mean |w_d - w| [rad/s]")
    axes[1].set_xlabel("time since tracking start [s]")
    axes[0].set_title(title or "Average velocity tracking errors (paper Fig. 8)")
    for ax in axes:
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path, dpi=DPI, close=True)


def plot_index_bars(
    table: dict[str, dict[str, list[float]]],
    metrics: list[tuple[str, str, float]],
    path: str | Path,
    title: str,
) -> Path:
    """Fig. 10/11: grouped bars of indices per detection point for several controllers.

    Args:
        table: controller -> metric -> [f1..fN, f] values (means over seeds).
        metrics: (name, axis label with paper unit, scale into paper units).
    """
    controllers = list(table)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8), squeeze=False)
    for ax, (name, label, scale) in zip(axes[0], metrics, strict=True):
        first = table[controllers[0]].get(name, [])
        points = [f"f{i + 1}" for i in range(len(first) - 1)] + ["f"]
        width = 0.8 / max(len(controllers), 1)
        xs = np.arange(len(points))
        for k, c in enumerate(controllers):
            vals = np.asarray(table[c].get(name, [np.nan] * len(points)), dtype=float) * scale
            ax.bar(
                xs + (k - (len(controllers) - 1) / 2) * width,
                vals,
                width,
                color=colours.controller_colour(k),
                label=c,
            )
        ax.set_xticks(xs, points)
        ax.set_ylabel(label)
        ax.set_xlabel("detection point")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=DPI, close=True)


def plot_wheel_torque(
    t: np.ndarray,
    torque: np.ndarray,
    path: str | Path,
    limit: float | None = None,
    title: str = "",
    tracking_start: float | None = None,
) -> Path:
    """The applied wheel torque per robot over time, with the binding limit.

    The applied torque is the logged command u clipped to `limit` (the tightest limit in
    force, `verdict.torque_limits`): what the plant applied. Right wheel on top, left
    wheel below, one line per robot in its colour (colours.py) up to
    MAX_TORQUE_LINES robots, beyond that the 5-95 % band over robots and the largest |u|
    of any robot; ± `limit` as dashed grey lines.

    Args:
        t: control-rate times, shape (T,) [s].
        torque: the logged wheel torques, robot-major (u_R0, u_L0, u_R1, ...), (T, 2N).
        path: the image file.
        limit: the binding limit on u [N m], or None without one.
        title: the figure's title.
        tracking_start: end of the initialization [s], marked by a dotted line.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(torque, dtype=float)
    if limit is not None and np.isfinite(limit):
        u = np.clip(u, -limit, limit)
    n = u.shape[1] // 2
    colors = robot_colors(n)
    # Short spikes (a path switch on the ideal plant reaches thousands of N m) would
    # flatten the rest: when they exceed 20 x the 95th percentile of |u|, the axis turns
    # logarithmic beyond the power of ten above that percentile.
    mag = np.abs(u[np.isfinite(u)])
    typical = float(np.percentile(mag, 95)) if mag.size else 0.0
    linear_up_to = None
    if typical > 0 and float(mag.max()) > 20 * typical:
        linear_up_to = float(10.0 ** np.ceil(np.log10(typical)))  # a power of ten
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, wheel, name in ((axes[0], 0, "right"), (axes[1], 1, "left")):
        w = u[:, wheel::2]
        if n <= MAX_TORQUE_LINES:
            for i in range(n):
                ax.plot(t, w[:, i], lw=0.8, color=colors[i], label=f"f{i + 1}")
        else:
            lo, hi = np.percentile(w, [5, 95], axis=1)
            ax.fill_between(t, lo, hi, color=colours.BAND, alpha=0.5, lw=0,
                            label=f"5-95 % of {n} robots")  # fmt: skip
            big = np.abs(w).max(axis=1)
            ax.plot(t, big, color=colours.LEADER, lw=0.7, label="largest |u| of any robot")
        if limit is not None and np.isfinite(limit):
            for sign in (1, -1):
                ax.axhline(sign * limit, color=colours.BOUND, ls=colours.BOUND_STYLE, lw=1.0,
                           label=f"limit ±{limit:g} N m" if sign > 0 else None)  # fmt: skip
        if tracking_start is not None and 0 < tracking_start < t[-1]:
            ax.axvline(tracking_start, color=colours.BAND, ls=":", lw=1.0,
                       label="tracking starts" if wheel == 0 else None)  # fmt: skip
        ax.set_ylabel(f"{name}-wheel torque [N m]")
        if linear_up_to is not None:
            ax.set_yscale("symlog", linthresh=linear_up_to, linscale=1.5)
            ax.set_ylabel(f"{name}-wheel torque [N m]\n(log beyond ±{linear_up_to:g})")
            # 0, ± the end of the linear part and the decades beyond it: no ticks
            # crowded inside the linear part.
            top = float(np.nanmax(np.abs(w))) if w.size else linear_up_to
            first = round(float(np.log10(linear_up_to)))
            last = max(first, int(np.ceil(np.log10(max(top, linear_up_to)))))
            ticks = [0.0, *(10.0 ** np.arange(first, last + 1))]
            ax.set_yticks(
                [-v for v in ticks[:0:-1]] + ticks,
                [f"{-v:g}" for v in ticks[:0:-1]] + [f"{v:g}" for v in ticks],
            )
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("time t [s]")
    axes[0].set_title(title or "Applied wheel torque")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[0].legend(handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save_figure(fig, path, dpi=DPI, close=True)
