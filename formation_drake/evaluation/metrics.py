"""Indices of Table 2, Table 3 and Fig. 8-11 from logged signals. Pure numpy.

The definitions, with the choices the paper leaves open: docs/equations.md, "Metrics".

Definitions (all over the tracking phase t >= t0, t0 = end of initialization plus
`skip_transient`; "time mean" is the mean over the uniformly logged samples):

* ave_x, ave_y, ave_theta: time mean of |e_x|, |e_y|, |e_theta| (Eq. (10) errors) per robot.
* ave_v, ave_w: time mean of |v_d - v|, |w_d - w|: velocity tracking errors of each robot
  against its slot's admissible reference speeds (docs/equations.md, "Virtual leader and
  formation").
* ave_sv, ave_sw: time mean of |v_c - v|, |w_c - w|: the speed loops' own sliding variables.
* ave_c_pos = (ave_x + ave_y + ave_theta) / 3, ave_c_vel = (ave_v + ave_w) / 2 and
  ave_c = (ave_x + ave_y + ave_theta + ave_v + ave_w) / 5: the combined indices, adding
  metres and radians (and m/s and rad/s) as the paper's unit "m/rad" implies. The paper
  does not state its formula and its Ave_c values cannot be recomputed from its own
  Ave_x, Ave_y, Ave_theta, so these are ours (docs/equations.md).
* settle_v, settle_w: the first time after t0 from which the robot's |v_d - v|
  (|w_d - w|) stays inside the band for good; the formation-level settle times use the
  mean over robots, as the paper's Fig. 8 plots the average error. NaN if never.
* tv_torque: total variation of the wheel torques per second, sum |u_k+1 - u_k| / T,
  averaged over the robot's two wheels [N m/s].
* hf_share: share of the wheel-torque signal energy (mean removed) above the chattering
  cut-off (5 Hz), averaged over the two wheels [-].
* min_distance: smallest distance between any two robot centres over the tracking phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_drake.laws.formation import follower_errors

PER_ROBOT_METRICS = (
    "ave_x",
    "ave_y",
    "ave_theta",
    "ave_v",
    "ave_w",
    "ave_sv",
    "ave_sw",
    "ave_c_pos",
    "ave_c_vel",
    "ave_c",
    "settle_v",
    "settle_w",
    "tv_torque",
    "hf_share",
)


@dataclass(frozen=True)
class MetricDisplay:
    """How a metric is printed: paper unit and the scale from SI into it."""

    name: str
    label: str
    unit: str  # SI unit
    scale: float  # value in paper units = SI value * scale
    paper_unit: str


# Metrics whose formation value f is that of the robot-averaged error (the paper's Fig. 8
# curve), not the mean of f1..fN; tables label it "f (of the mean error)".
OF_MEAN_ERROR = frozenset({"settle_v", "settle_w"})
# How tables name the formation value f of a metric.
F_ROBOT_MEAN = "f (robot mean)"
F_OF_MEAN_ERROR = "f (of the mean error)"


def f_label(metric: str) -> str:
    """ "f (robot mean)", or "f (of the mean error)" for the settling times."""
    return F_OF_MEAN_ERROR if metric in OF_MEAN_ERROR else F_ROBOT_MEAN


# SI units: radians count as 1, so the position combination is in metres and the
# velocity combination in m/s; Ave_c adds metres to metres per second as the paper
# does, so its unit is written "m + m/s" (docs/equations.md); fractions have unit 1.
DISPLAY = (
    MetricDisplay("ave_x", "Ave_x", "m", 1e3, "10^-3 m"),
    MetricDisplay("ave_y", "Ave_y", "m", 1e4, "10^-4 m"),
    MetricDisplay("ave_theta", "Ave_theta", "rad", 1e4, "10^-4 rad"),
    MetricDisplay("ave_c_pos", "Ave_c (position)", "m", 1e4, "10^-4 m"),
    MetricDisplay("ave_v", "Ave_v", "m/s", 1e3, "10^-3 m/s"),
    MetricDisplay("ave_w", "Ave_w", "rad/s", 1e3, "10^-3 rad/s"),
    MetricDisplay("ave_c_vel", "Ave_c (velocity)", "m/s", 1e3, "10^-3 m/s"),
    MetricDisplay("ave_c", "Ave_c (position+velocity)", "m + m/s", 1e3, "10^-3 (m + m/s)"),
    MetricDisplay("ave_sv", "Ave |v_c - v|", "m/s", 1e3, "10^-3 m/s"),
    MetricDisplay("ave_sw", "Ave |w_c - w|", "rad/s", 1e3, "10^-3 rad/s"),
    MetricDisplay("settle_v", "Settling time v", "s", 1.0, "s"),
    MetricDisplay("settle_w", "Settling time w", "s", 1.0, "s"),
    MetricDisplay("tv_torque", "Torque total variation", "N m/s", 1.0, "N m/s"),
    MetricDisplay("hf_share", "Torque energy > 5 Hz", "1", 100.0, "%"),
)


def tracking_errors(state: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(T, N, 5) follower-frame errors [e_x, e_y, e_theta, e_v, e_w] (Eq. (10)).

    Args:
        state: (T, N, 5) logged [x, y, theta, v, w].
        reference: (T, N, 5) logged [x_d, y_d, theta_d, v_d, w_d].
    """
    e = np.empty_like(state, dtype=float)
    e[..., 0], e[..., 1], e[..., 2] = follower_errors(
        state[..., 0],
        state[..., 1],
        state[..., 2],
        reference[..., 0],
        reference[..., 1],
        reference[..., 2],
    )
    e[..., 3] = reference[..., 3] - state[..., 3]
    e[..., 4] = reference[..., 4] - state[..., 4]
    return e


def settling_time(t: np.ndarray, err: np.ndarray, band: float, t0: float) -> np.ndarray:
    """First time (relative to t0) after which |err| stays within `band`; NaN if never.

    Args:
        t: (T,) sample times, already restricted to t >= t0.
        err: (T,) or (T, N) errors.
        band: tolerance.
        t0: start of the tracking phase.
    """
    a = np.abs(np.asarray(err, dtype=float))
    squeeze = a.ndim == 1
    if squeeze:
        a = a[:, None]
    outside = a > band
    out = np.full(a.shape[1], np.nan)
    for j in range(a.shape[1]):
        idx = np.flatnonzero(outside[:, j])
        if idx.size == 0:
            out[j] = 0.0
        elif idx[-1] < len(t) - 1:
            out[j] = t[idx[-1] + 1] - t0
    return out[0] if squeeze else out


def chattering(
    t: np.ndarray, torque: np.ndarray, cutoff_hz: float, overwrite: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(tv per second, high-frequency energy share) per robot from (T, 2N) wheel torques.

    `overwrite`: `torque` is a copy the caller no longer needs, used as a buffer.
    """
    # In place where numpy allows (the same numbers): at N = 1000 each temporary is a
    # run's worth of torques (48 MB), and this is the peak of a run's memory.
    duration = t[-1] - t[0] if len(t) > 1 else np.nan
    steps = np.diff(torque, axis=0)
    tv = np.abs(steps, out=steps).sum(axis=0) / duration
    del steps
    if overwrite:
        x = torque
        x -= torque.mean(axis=0)
    else:
        x = torque - torque.mean(axis=0)
    transform = np.fft.rfft(x, axis=0)
    del x
    spectrum = np.abs(transform)
    del transform
    spectrum **= 2
    dt = (t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else np.nan
    freqs = np.fft.rfftfreq(len(t), d=dt)
    total = spectrum.sum(axis=0)
    high = spectrum[freqs > cutoff_hz].sum(axis=0)
    share = np.divide(high, total, out=np.zeros_like(total), where=total > 0)
    return tv.reshape(-1, 2).mean(axis=1), share.reshape(-1, 2).mean(axis=1)


# Above this many robots the minimum distance comes from the compiled cell list
# (`safety.nearest_neighbours`); up to it every pair is compared (T N^2 / 2 numbers).
DENSE_MAX_ROBOTS = 64


def min_pairwise_distance(
    xy: np.ndarray, nearest: np.ndarray | None = None, samples: np.ndarray | None = None
) -> float:
    """Smallest distance between two robots over all samples; xy is (T, N, 2).

    Up to DENSE_MAX_ROBOTS robots every pair's ``sqrt(dx^2 + dy^2)``; beyond, the minimum
    of each robot's nearest-neighbour distance (`safety.nearest_neighbours`, the same
    arithmetic as the k-d tree this replaced, so the same number to the last digit).

    Args:
        xy: (T, N, 2) robot centres [m].
        nearest: beyond DENSE_MAX_ROBOTS robots, the (T, N) nearest-neighbour distances
            of these samples if already computed (the run's safety summary has them);
            None: computed here.
        samples: (T,) mask of the samples to take (of `xy` and `nearest`); None: all.
    """
    n = xy.shape[1]
    if n < 2:
        return float("nan")
    if samples is not None:  # a copy of only what is used
        if n > DENSE_MAX_ROBOTS and nearest is not None:
            nearest = nearest[samples]
        else:
            xy = xy[samples]
    if n > DENSE_MAX_ROBOTS:
        if nearest is None:
            from formation_drake.evaluation.safety import nearest_neighbours

            nearest = nearest_neighbours(xy)[0]
        return float(nearest.min()) if nearest.size else float("inf")
    i, j = np.triu_indices(n, 1)
    d = xy[:, i, :] - xy[:, j, :]
    return float(np.sqrt((d**2).sum(axis=-1)).min())


def compute_metrics(
    t: np.ndarray,
    state: np.ndarray,
    reference: np.ndarray,
    v_c: np.ndarray | None,
    w_c: np.ndarray | None,
    t_control: np.ndarray,
    torque: np.ndarray,
    tracking_start: float,
    settle_band: tuple[float, float] = (0.02, 0.05),
    chatter_cutoff_hz: float = 5.0,
    skip_transient: float = 0.0,
    errors: np.ndarray | None = None,
    min_distance: float | None = None,
) -> dict:
    """All indices of docs/equations.md, "Metrics", for one run.

    Args:
        t: (T,) log times; state, reference: (T, N, 5); v_c, w_c: (T, N) commands, or
            None for a controller block without velocity commands (ave_sv, ave_sw are
            then left out, not faked).
        t_control: (Tc,) control-rate log times; torque: (Tc, 2N) applied wheel torques.
        tracking_start: end of the initialization phase [s].
        settle_band: bands of |e_v| and |e_w| for the settling times.
        chatter_cutoff_hz: cut-off of hf_share.
        skip_transient: seconds after tracking_start excluded from the averages.
        errors: `tracking_errors(state, reference)` if already computed (a run computes
            them once for its metrics, its steady-state means and its log).
        min_distance: the formation's "min_distance" if already computed
            (`min_pairwise_distance` of the tracking samples); None: computed here.

    Returns:
        {"per_robot": {name: [N]}, "mean": {name: float}, "formation": {...}}; the
        "mean" of each index is over robots (the paper's detection point f), except the
        settling times, which are those of the robot-averaged error (Fig. 8).
    """
    t0 = tracking_start
    keep = t >= t0 - 1e-12
    if not np.any(keep):
        raise ValueError(f"no logged samples after the tracking start {t0:.3f} s")
    avg = t >= t0 + skip_transient - 1e-12
    e = tracking_errors(state, reference) if errors is None else errors
    ae = e[avg]  # a copy: made absolute in place (one array of the run less in memory)
    np.abs(ae, out=ae)
    per: dict[str, np.ndarray] = {
        "ave_x": ae[..., 0].mean(axis=0),
        "ave_y": ae[..., 1].mean(axis=0),
        "ave_theta": ae[..., 2].mean(axis=0),
        "ave_v": ae[..., 3].mean(axis=0),
        "ave_w": ae[..., 4].mean(axis=0),
    }
    del ae
    if v_c is not None and w_c is not None:
        per["ave_sv"] = np.abs(v_c[avg] - state[avg, :, 3]).mean(axis=0)
        per["ave_sw"] = np.abs(w_c[avg] - state[avg, :, 4]).mean(axis=0)
    per["ave_c_pos"] = (per["ave_x"] + per["ave_y"] + per["ave_theta"]) / 3.0
    per["ave_c_vel"] = (per["ave_v"] + per["ave_w"]) / 2.0
    per["ave_c"] = (3.0 * per["ave_c_pos"] + 2.0 * per["ave_c_vel"]) / 5.0
    tk = t[keep]
    per["settle_v"] = settling_time(tk, e[keep, :, 3], settle_band[0], t0)
    per["settle_w"] = settling_time(tk, e[keep, :, 4], settle_band[1], t0)
    ck = t_control >= t0 + skip_transient - 1e-12
    averaged = torque[ck]  # one copy of the averaged torques, the buffer of chattering
    # max |u| = max(max u, -min u), without an array of |u|.
    max_abs = float(np.maximum(averaged.max(), -averaged.min())) if np.any(ck) else math.nan
    if np.count_nonzero(ck) > 2:
        per["tv_torque"], per["hf_share"] = chattering(
            t_control[ck], averaged, chatter_cutoff_hz, overwrite=True
        )
    del averaged
    mean = {k: float(np.mean(v)) for k, v in per.items()}
    mean["settle_v"] = float(
        settling_time(tk, np.abs(e[keep, :, 3]).mean(axis=1), settle_band[0], t0)
    )
    mean["settle_w"] = float(
        settling_time(tk, np.abs(e[keep, :, 4]).mean(axis=1), settle_band[1], t0)
    )
    formation = {
        "min_distance": (
            min_pairwise_distance(state[keep][..., :2]) if min_distance is None else min_distance
        ),
        "max_abs_torque": max_abs,
        "tracking_start": float(t0),
        "averaged_from": float(t0 + skip_transient),
        "duration": float(t[-1] - t0),
    }
    return {
        "per_robot": {k: [float(x) for x in v] for k, v in per.items()},
        "mean": mean,
        "formation": formation,
    }
