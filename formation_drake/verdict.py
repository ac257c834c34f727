"""Whether a run worked: the verdict lines of a run and the torque its plant applied.

A run can end without an error and still have failed: the robots never settle, their
position errors stay large, or the controller spends most of the time against a torque
limit so that the plant, not the controller, decides the torque. `run_verdict` names
each of these in one line (docs/failures.md "A failed run says so"); `run` prints each
as a ``warning:`` line and its page shows them first.

Torque limits in force (`torque_limits`): the scenario's ``environment.torque_limit``
(on the controller's wheel torque u) and a plant's own limit (the multibody plant's
``plant.params.motor_torque_limit`` on k u, k = robot.motor_gain). The logged torque
is the controller's command after the environment's limit; the torque the plant applied
is that clipped to the plant's own limit.
"""

from __future__ import annotations

import math

import numpy as np

# Position errors above this (time mean of |e_x| or |e_y| over the tracking phase, mean
# over the robots) mean the formation was not held [m]. The paper's runs are near 1e-3 m.
POSITION_ERROR_BAND = 0.2
# A controller at a torque limit for more than this share of the tracking phase's control
# samples (any wheel of any robot) is saturating, not controlling.
SATURATION_SHARE = 0.5


def torque_limits(s: object, plant_system: object) -> list[tuple[str, float]]:
    """(description, limit on the logged wheel torque u [N m]) of every limit in force."""
    limits = []
    env = float(getattr(s.environment, "torque_limit", 0.0) or 0.0)
    if env > 0:
        limits.append((f"torque limit {env:g} N m (environment.torque_limit)", env))
    params = getattr(plant_system, "params", None)
    motor = float(getattr(params, "motor_torque_limit", 0.0) or 0.0)
    if motor > 0:
        gain = float(getattr(getattr(plant_system, "robot", None), "motor_gain", 1.0) or 1.0)
        limits.append(
            (f"plant's motor limit {motor:g} N m (plant.params.motor_torque_limit)", motor / gain)
        )
    return limits


def applied_torque(
    logs: dict[str, np.ndarray], limits: list[tuple[str, float]], tracking_start: float
) -> dict:
    """The commanded and the applied wheel torque of a run, for metrics.json.

    Returns:
        {"limits": [descriptions], "max_abs_commanded", "max_abs_applied" [N m, whole
        run], "saturated_share": share of the tracking phase's control samples with
        any wheel at the tightest limit (NaN without a limit or a tracking phase)}.
    """
    u = np.asarray(logs.get("torque", np.zeros((0, 0))), dtype=float)
    t = np.asarray(logs.get("t_control", np.zeros(len(u))), dtype=float)
    tightest = min((lim for _, lim in limits), default=math.inf)
    # max |clip(u, -L, L)| = min(max |u|, L): no clipped copy of the run's torques.
    commanded = float(np.abs(u).max()) if u.size else math.nan
    share = math.nan
    track = t >= tracking_start - 1e-12
    if u.size and math.isfinite(tightest) and np.any(track):
        at_limit = np.abs(u[track]) >= tightest * (1.0 - 1e-9)
        share = float(np.mean(at_limit.any(axis=1)))
    return {
        "limits": [d for d, _ in limits],
        "max_abs_commanded": commanded,
        "max_abs_applied": float(np.minimum(commanded, tightest)),
        "saturated_share": share,
    }


def run_verdict(metrics: dict, torque: dict, settle_band: tuple[float, float]) -> list[str]:
    """One line per reason the run failed (empty: it worked, or nothing was tracked)."""
    mean = metrics.get("mean") or {}
    if not metrics.get("per_robot"):
        return []
    lines = []
    unsettled = [
        f"|e_{k}| never stayed inside {band:g}"
        for k, band in zip(("v", "w"), settle_band, strict=True)
        if not _finite(mean.get(f"settle_{k}"))
    ]
    if unsettled:
        lines.append(
            "tracking did not settle: the robots' mean " + " and ".join(unsettled) + " (the "
            "settle band, metrics.settle_band)"
        )
    pos = max((mean.get(k) for k in ("ave_x", "ave_y") if _finite(mean.get(k))), default=None)
    if pos is not None and pos > POSITION_ERROR_BAND:
        lines.append(
            f"position errors stayed large: mean |e_x|, |e_y| up to {pos:.3g} m over the "
            f"tracking phase (band {POSITION_ERROR_BAND:g} m)"
        )
    share = torque.get("saturated_share")
    if _finite(share) and share > SATURATION_SHARE:
        lines.append(
            f"the controller saturated the torque limit {100 * share:.0f} % of the tracking "
            f"phase ({'; '.join(torque.get('limits', []))}): the limit, not the controller, "
            "set the torque"
        )
    return lines


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)
