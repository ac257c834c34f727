"""The logs are moved out of Drake during the run (simulate.LogDrain), bit for bit."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from pydrake.systems.primitives import VectorLog

from formation_drake.batch import RunSpec, prepare_scenario
from formation_drake.builder import build_diagram
from formation_drake.simulate import LogDrain, simulate


def _bits(logs: dict) -> dict:
    return {k: (v.dtype.str, v.shape, np.ascontiguousarray(v).tobytes()) for k, v in logs.items()}


def test_drained_every_chunk_or_once_at_the_end_the_logs_are_the_same_bits() -> None:
    # Chunks of 0.25 s and 2 s end on the same integration steps (0.05 s would not: an
    # AdvanceTo boundary off the 1 ms grid changes the run by 1e-13, drained or not).
    s = prepare_scenario(RunSpec("triangle_curve", (), 0, "fsmc", 2.0))
    often = simulate(build_diagram(s), chunk=0.25)  # 8 drains
    once = simulate(build_diagram(s), chunk=2.0)  # one drain: Drake's whole log
    assert list(often.logs) == list(once.logs)
    assert _bits(often.logs) == _bits(once.logs)
    assert often.logs["t"].size == 201 and often.logs["t_control"].size == 2001


class _Logger:
    """A stand-in for a VectorLogSink: its log is a real Drake VectorLog."""

    def __init__(self, width: int) -> None:
        self.log = VectorLog(width)
        self.width = width

    def get_input_port(self):
        return SimpleNamespace(size=lambda: self.width)

    def FindMutableLog(self, context):  # noqa: N802 - Drake's name
        return self.log


def test_the_arrays_grow_when_more_samples_come_than_planned() -> None:
    sim = SimpleNamespace(log_period=0.5, control_log_period=0.25)
    logger = _Logger(3)
    built = SimpleNamespace(scenario=SimpleNamespace(simulation=sim), loggers={"state": logger})
    drain = LogDrain(built, duration=1.0)  # planned: 0, 0.5, 1.0 (+1 spare)
    assert drain.times["state"].shape == (4,)
    rows = np.arange(30.0).reshape(10, 3)
    for chunk in (rows[:3], rows[3:]):  # 3, then 7 samples
        for row in chunk:
            logger.log.AddData(float(row[0]), row)
        drain.drain(None)
        assert logger.log.num_samples() == 0  # the Drake log is emptied
    t, data = drain.get("state")
    assert np.array_equal(data, rows) and np.array_equal(t, rows[:, 0])
