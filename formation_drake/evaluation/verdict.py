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

One definition of a failed run (docs/failures.md "What counts as a failed run"), used by
`run`, `compare`, `sweep`, `tune` and the batch executor: a run failed when it crashed
(raised before it produced results), diverged (a non-finite or runaway state, a
block's non-finite output, the plant's solver stopping on a NaN) or failed its verdict
(`run_verdict`). `run_failure` tells which from a results-table row, `failure_summary`
and `failure_lines` count and list them for a study.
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


# The kinds of failed run (`run_failure`), in the order the summaries list them.
CRASHED = "crashed"
DIVERGED = "diverged"
VERDICT_FAILED = "failed its verdict"
FAILURE_KINDS = (CRASHED, DIVERGED, VERDICT_FAILED)
# The `verdict` column of a results-table row: "ok" or "failed" (empty: no result).
VERDICT_OK = "ok"
VERDICT_FAILED_CELL = "failed"
# The prefix of a verdict failure's `error` cell, before its problem lines.
VERDICT_ERROR_PREFIX = "verdict failed: "
# Exception types (the start of a row's `error`) that mean the simulation diverged.
DIVERGENCE_ERRORS = ("DivergenceError", "NonFiniteOutputError")


def torque_limits(s: object, plant_system: object) -> list[tuple[str, float]]:
    """(description, limit on the logged wheel torque u [N m]) of every limit in force.

    Args:
        s: the scenario (its ``environment.torque_limit``).
        plant_system: the plant, or anything with its ``params`` (``motor_torque_limit``)
            and ``robot`` (``motor_gain``), e.g. a config's view (compare's settings line).
    """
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


def limits_text(limits: list[tuple[str, float]]) -> str:
    """The torque limits in force as one phrase: "none" or their descriptions.

    Args:
        limits: `torque_limits`' (description, limit) pairs.
    """
    return "; ".join(d for d, _ in limits) or "none"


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


def run_verdict(
    metrics: dict,
    torque: dict,
    settle_band: tuple[float, float],
    safety_filter: str | None = None,
) -> list[str]:
    """One line per reason the run failed (empty: it worked, or nothing was tracked).

    `safety_filter` names the run's safety filter block, if any (`safety_filter_verdict`).
    """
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
    lines += safety_filter_verdict(metrics, safety_filter)
    return lines


def safety_filter_verdict(metrics: dict, name: str | None = None) -> list[str]:
    """A collision with a safety filter on is the filter's failure (docs/safety.md).

    Without a filter a collision is a warning of the safety metrics; with one, the
    filter promised to prevent it, so the run failed. Empty when no filter ran or the
    run was safe.
    """
    sf = metrics.get("safety_filter") or {}
    safety = metrics.get("safety") or {}
    if not sf or not safety.get("violation"):
        return []
    what = []
    depth = safety.get("obstacle_violation_depth")
    if _finite(depth) and depth > 0:
        what.append(f"a robot overlapped an obstacle by {depth:.3g} m")
    distance, allowed = safety.get("min_robot_distance"), safety.get("safety_distance")
    if _finite(distance) and _finite(allowed) and distance < allowed:
        what.append(f"two robots came within {distance:.3g} m (safety distance {allowed:g} m)")
    infeasible = sf.get("infeasible_samples")
    note = (
        f"; its QP was infeasible in {int(infeasible)} control samples"
        if _finite(infeasible) and infeasible > 0
        else ""
    )
    return [
        f"safety filter {name!r} failed: "
        + (" and ".join(what) or "a collision")
        + f" with the filter on{note}"
    ]


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def verdict_cells(problems: list[str]) -> dict:
    """The ``verdict`` and ``error`` cells of a results-table row of a finished run
    (docs/failures.md "What counts as a failed run").

    Args:
        problems: `run_verdict`'s lines (empty: the run worked).
    """
    if not problems:
        return {"verdict": VERDICT_OK, "error": ""}
    return {"verdict": VERDICT_FAILED_CELL, "error": VERDICT_ERROR_PREFIX + "; ".join(problems)}


def run_failure(row: dict) -> str | None:
    """How the run of a results-table row failed (`FAILURE_KINDS`), or None if it did not.

    docs/failures.md "What counts as a failed run": crashed (status "failed", any error
    but a divergence), diverged (status "failed" with a DivergenceError), or failed its
    verdict (status "ok", verdict "failed").

    Args:
        row: a results-table row (`formation_drake.batch.run_one`).
    """
    if row.get("status") != "ok":
        error = str(row.get("error") or "")
        return DIVERGED if error.startswith(DIVERGENCE_ERRORS) else CRASHED
    if row.get("verdict") == VERDICT_FAILED_CELL:
        return VERDICT_FAILED
    return None


def failed_rows(rows: list[dict]) -> list[dict]:
    """The rows of `rows` whose run failed (`run_failure`).

    Args:
        rows: results-table rows.
    """
    return [r for r in rows if run_failure(r) is not None]


def failure_summary(rows: list[dict]) -> str:
    """How many runs of a study failed and how, in one phrase.

    ``"4 of 4 runs ok"`` or ``"1 of 4 runs ok, 3 failed (1 diverged, 2 failed their
    verdict)"`` (docs/failures.md "What counts as a failed run").

    Args:
        rows: results-table rows.
    """
    kinds = [run_failure(r) for r in rows]
    failed = [k for k in kinds if k is not None]
    text = f"{len(rows) - len(failed)} of {len(rows)} runs ok"
    if not failed:
        return text
    parts = []
    for kind in FAILURE_KINDS:
        n = failed.count(kind)
        if n:
            parts.append(f"{n} {kind.replace('its', 'their') if n > 1 else kind}")
    return f"{text}, {len(failed)} failed ({', '.join(parts)})"


def failure_reason(row: dict) -> str | None:
    """``<kind>: <why>`` of a failed run's row (None if it did not fail).

    Args:
        row: a results-table row.
    """
    kind = run_failure(row)
    if kind is None:
        return None
    why = str(row.get("error") or "")
    if kind == VERDICT_FAILED:
        why = why.removeprefix(VERDICT_ERROR_PREFIX)
    return f"{kind}: {why}"


def failure_lines(rows: list[dict]) -> list[str]:
    """One line per failed run: ``<label> seed <k>: <kind>: <why>`` (`failure_reason`).

    Args:
        rows: results-table rows.
    """
    return [
        f"{r.get('controller')} seed {r.get('seed')}: {failure_reason(r)}"
        for r in rows
        if run_failure(r) is not None
    ]
