"""The Meshcat replay ends where the run ended (docs/visualization.md, "Large formations").

A reduced replay keeps one publish in `replay_frame_step`; its last kept publish can
fall before the run's end (grid_300's stopped at 4.56 of 5 s). The run's last logged
instant is then added as the replay's last frame (`FormationVisualizer.finish`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formation_drake.systems import formation_visualizer as fv


def test_reduced_replay_ends_at_the_duration(tmp_path: Path, monkeypatch) -> None:
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    # Reduce the replay of three robots as one of 300 is reduced: one publish in 7 kept.
    monkeypatch.setattr(fv, "FULL_REPLAY_MAX_ROBOTS", 1)
    monkeypatch.setattr(fv, "REDUCED_ROBOT_FRAMES_PER_S", 11.5)
    seen: dict[str, object] = {}
    record_map = fv.FormationVisualizer.record_map

    def spy(self) -> None:
        seen["times"] = list(self._times)
        seen["step"] = self.frame_step
        record_map(self)

    monkeypatch.setattr(fv.FormationVisualizer, "record_map", spy)
    s = load_scenario("triangle_line")
    s.simulation.duration = 1.0
    execute_run(s, tmp_path, meshcat=True, quiet=True)
    times = seen["times"]
    period = s.simulation.meshcat_period
    assert seen["step"] == 7
    # Every kept publish (0, 0.28, 0.56, 0.84 s), then the run's end.
    kept = np.arange(0.0, 1.0 - 1e-9, 7 * period)
    assert times[:-1] == pytest.approx(kept.tolist())
    assert times[-1] == pytest.approx(1.0)
    assert (tmp_path / "replay.html").is_file()


def test_finish_adds_no_frame_when_the_last_publish_is_the_end() -> None:
    from pydrake.geometry import Meshcat

    viz = fv.FormationVisualizer(Meshcat(), 2, 0.04)
    x = np.zeros(10)
    viz._emit(0.0, x, x, np.zeros(3))
    viz._emit(0.5, x, x, np.zeros(3))
    assert viz.finish(0.5, x, x, np.zeros(3)) is False
    assert viz.finish(0.52, x, x, np.zeros(3)) is True
    assert viz._times == [0.0, 0.5, 0.52]
