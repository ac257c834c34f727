"""A failed run says so: the verdict lines, the applied torque and every limit in force."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from formation_drake.builder import build_diagram
from formation_drake.evaluation.verdict import (
    POSITION_ERROR_BAND,
    applied_torque,
    run_verdict,
    torque_limits,
)
from formation_drake.report.page import _environment_text, torque_text, verdict_html
from formation_drake.scenario import load_scenario

MOTOR = "plant's motor limit 10 N m (plant.params.motor_torque_limit)"


@pytest.fixture(scope="module")
def multibody():
    s = load_scenario("triangle_line")
    s.plant.name = "multibody"
    s.allocation.enabled = False
    return s, build_diagram(s, with_loggers=False)


def test_the_multibody_plants_own_limit_is_in_force_and_named(multibody) -> None:
    s, built = multibody
    assert torque_limits(s, built.plant) == [(MOTOR, 10.0)]
    s.environment.torque_limit = 5.0
    try:
        limits = torque_limits(s, built.plant)
        assert [d for d, _ in limits] == [
            "torque limit 5 N m (environment.torque_limit)",
            MOTOR,
        ]
        torque = applied_torque({"torque": np.zeros((1, 6))}, limits, 0.0)
        assert _environment_text(s, torque) == (
            "torque limit 5 N m (environment.torque_limit), " + MOTOR
        )
    finally:
        s.environment.torque_limit = 0.0
    torque = applied_torque({"torque": np.zeros((1, 6))}, torque_limits(s, built.plant), 0.0)
    assert _environment_text(s, torque) == MOTOR  # not "ideal (no ... torque limit)"


def test_applied_torque_is_the_command_clipped_to_the_plants_limit() -> None:
    t = np.linspace(0.0, 1.0, 11)
    u = np.zeros((11, 6))
    u[:, 0] = 3750.0  # one wheel at the limit the whole time
    u[0, 1] = -20.0
    torque = applied_torque({"t_control": t, "torque": u}, [(MOTOR, 10.0)], 0.0)
    assert torque["max_abs_commanded"] == 3750.0
    assert torque["max_abs_applied"] == 10.0
    assert torque["saturated_share"] == 1.0
    assert torque_text(torque) == (
        "largest commanded 3.75e+03 N m, largest applied 10 N m; at the limit 100 % of the "
        "tracking phase"
    )
    free = applied_torque({"t_control": t, "torque": u}, [], 0.0)
    assert free["max_abs_applied"] == 3750.0 and math.isnan(free["saturated_share"])


def _metrics(settle: float, pos: float) -> dict:
    mean = {"settle_v": settle, "settle_w": settle, "ave_x": pos, "ave_y": pos / 2}
    return {"per_robot": {"ave_x": [pos]}, "mean": mean}


def test_each_reason_of_a_failed_run_is_one_line() -> None:
    band = (0.02, 0.05)
    saturating = {"saturated_share": 0.9, "limits": [MOTOR]}
    assert run_verdict(_metrics(1.2, 0.001), {"saturated_share": 0.1}, band) == []
    lines = run_verdict(_metrics(math.nan, 1.05), saturating, band)
    assert lines == [
        "tracking did not settle: the robots' mean |e_v| never stayed inside 0.02 and |e_w| "
        "never stayed inside 0.05 (the settle band, metrics.settle_band)",
        f"position errors stayed large: mean |e_x|, |e_y| up to 1.05 m over the tracking "
        f"phase (band {POSITION_ERROR_BAND:g} m)",
        f"the controller saturated the torque limit 90 % of the tracking phase ({MOTOR}): "
        "the limit, not the controller, set the torque",
    ]
    assert "Verdict: this run failed." in verdict_html(lines)
    assert verdict_html([]) == ""
    # Nothing tracked: no verdict (the page says there is no tracking phase).
    assert run_verdict({"per_robot": {}, "mean": {}}, saturating, band) == []


def test_a_plant_without_a_limit_adds_none() -> None:
    s = SimpleNamespace(environment=SimpleNamespace(torque_limit=0.0))
    assert torque_limits(s, object()) == []
