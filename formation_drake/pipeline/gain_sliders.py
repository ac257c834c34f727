"""Live tuning (`run --interactive`): Meshcat sliders for the gains, a Stop button.

The controllers keep their gains as numeric parameters in their contexts, so a slider
can change them between two simulation chunks without rebuilding the diagram:

* ``C1``: the outer position loop's gain (`PositionLoop.set_gain`; Fig. 4, docs/equations.md);
* ``C2``, ``C3``: the middle (linear) and inner (angular) speed loops' gain C of the
  reaching law s' = -C s - q sgn(s) (`LinearSpeedLoop` / `AngularSpeedLoop.set_gain`;
  Eq. (13)-(16));
* ``q_min``, ``q_max`` of each channel: the range of the fuzzy switching gain q(t)
  (`FuzzyGainScheduler.set_gain_bounds`; Eq. (16), Fig. 6), for ``fsmc``;
* ``q``: the constant switching gain of each channel, for ``smc`` and ``smc_sat``.

``fagntsmc`` adapts its own switching gain and has no loop gain C, so only C1 is offered.
A user's block offers a slider for each of its `Block.tunables` (named after the
parameter), written through the block's own setter.
`simulate(..., on_chunk=tuner.apply, stop_requested=tuner.stop_requested)` reads the
sliders after every chunk; a change acts at the next control step.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat

from formation_drake.builder import BuiltDiagram
from formation_drake.laws.fuzzy_rules import disturbance_bounds

STOP_BUTTON = "Stop"
# Slider names as shown in Meshcat's control panel (and used by SetSliderValue); the
# panel shows about 15 characters of a name.
SLIDER_NAMES = {
    "C1": "C1 position",
    "C2": "C2 linear",
    "C3": "C3 angular",
    "q_min_v": "q_min linear",
    "q_max_v": "q_max linear",
    "q_min_w": "q_min angular",
    "q_max_w": "q_max angular",
    "q_v": "q linear",
    "q_w": "q angular",
}
# Units of the sliders, for the terminal (Meshcat's panel has no room for them).
SLIDER_UNITS = {
    "C1": "1/s",
    "C2": "1/s",
    "C3": "1/s",
    "q_min_v": "m/s^2",
    "q_max_v": "m/s^2",
    "q_min_w": "rad/s^2",
    "q_max_w": "rad/s^2",
    "q_v": "m/s^2",
    "q_w": "rad/s^2",
}
# Sliders have this many steps over their range.
SLIDER_STEPS = 1000
# The smallest top of a slider's range, by tunable (default 1): [0, max(3 value, floor)].
SLIDER_FLOORS = {
    "C1": 30.0,
    "C2": 30.0,
    "C3": 30.0,
    "q_min_v": 9.0,
    "q_max_v": 9.0,
    "q_min_w": 60.0,
    "q_max_w": 60.0,
    "q_v": 3.0,
    "q_w": 20.0,
}


@dataclass
class _Slider:
    key: str
    name: str
    value: float  # the value last written into the controllers
    shown: float  # the slider's value when last read (Meshcat rounds to its step)


def _slider_range(value: float, floor: float) -> tuple[float, float, float]:
    """[0, max(3 value, floor)] with a round step: (min, max, step)."""
    hi = max(3.0 * abs(value), floor)
    step = 10.0 ** np.floor(np.log10(hi / SLIDER_STEPS))
    hi = float(np.ceil(hi / step) * step)
    return 0.0, hi, float(step)


class LiveTuner:
    """Meshcat sliders and a Stop button that write into a built diagram's controllers.

    Args:
        meshcat: the Meshcat the run is shown in (sliders appear in its control panel).
        built: from `formation_drake.builder.build_diagram`; its `tunables` (what the
            blocks declare in `Block.tunables`, the built-ins' C2, C3 and q bounds like a
            user's, and the position loop's C1) become the sliders.
    """

    def __init__(self, meshcat: Meshcat, built: BuiltDiagram) -> None:
        self._meshcat = meshcat
        self._built = built
        self.controller = built.controller_name or built.scenario.controller.name
        self._sliders: dict[str, _Slider] = {}
        self._setters = {}  # slider key -> a block's setter(root_context, value)
        # Every slider is a tunable a block declares (`Block.tunables`): the built-ins'
        # C1 (the position loop), C2, C3, q bounds or constant gains like a user's.
        for param, (value, setter) in built.tunables.items():
            self._setters[param] = setter
            self._add(param, value, SLIDER_FLOORS.get(param, 1.0))
        meshcat.AddButton(STOP_BUTTON)
        self._clicks0 = meshcat.GetButtonClicks(STOP_BUTTON)

    def _add(self, key: str, value: float, floor: float) -> None:
        lo, hi, step = _slider_range(value, floor)
        name = SLIDER_NAMES.get(key, key)
        self._meshcat.AddSlider(name, lo, hi, step, float(value))
        shown = self._meshcat.GetSliderValue(name)
        self._sliders[key] = _Slider(key, name, float(value), shown)

    @property
    def slider_names(self) -> dict[str, str]:
        """key ("C1", "q_min_v", ...) -> Meshcat slider name, for the sliders offered."""
        return {k: s.name for k, s in self._sliders.items()}

    def values(self) -> dict[str, float]:
        """The gains last written into the controllers, by key."""
        return {k: s.value for k, s in self._sliders.items()}

    def _read(self) -> bool:
        """Take slider moves since the last read into `value`; True if any moved.

        A slider that was not moved keeps the exact configured value, not Meshcat's
        value rounded to the slider step.
        """
        changed = False
        for sl in self._sliders.values():
            now = self._meshcat.GetSliderValue(sl.name)
            if now != sl.shown:
                sl.shown, sl.value = now, float(now)
                changed = True
        return changed

    def apply(self, root_context: object) -> bool:
        """Write the slider values into the controllers' parameters in `root_context`.

        Returns True if a value changed. q_max is kept >= q_min of its channel.
        """
        if not self._read():
            return False
        v = self.values()
        for key, setter in self._setters.items():
            setter(root_context, v[key])
        return True

    def stop_requested(self) -> bool:
        """True once the Stop button has been pressed."""
        return self._meshcat.GetButtonClicks(STOP_BUTTON) > self._clicks0

    def close(self) -> None:
        """Remove the sliders and the button from Meshcat."""
        for sl in self._sliders.values():
            self._meshcat.DeleteSlider(sl.name)
        self._meshcat.DeleteButton(STOP_BUTTON)

    def instructions(self) -> str:
        """What the sliders do, for the terminal."""
        s = self._built.scenario
        p = s.robot
        peak = 2.0 * s.disturbance.scale
        bound_v, bound_w = disturbance_bounds(
            p.mass, p.inertia, p.wheel_inertia, p.wheel_radius, p.half_wheelbase, peak, peak
        )
        what = {
            "C1": "outer position loop gain (s' = -C1 s - eps sat(s/phi)): faster "
            "position convergence, larger speed commands",
            "C2": "middle loop gain C of s_v' = -C s_v - q_v sgn(s_v)",
            "C3": "inner loop gain C of s_w' = -C s_w - q_w sgn(s_w)",
            "q_min_v": f"smallest fuzzy gain of the linear loop; keep it above the "
            f"disturbance bound {bound_v:.3g} m/s^2 or sliding is lost",
            "q_max_v": "largest fuzzy gain of the linear loop; bounds the chattering",
            "q_min_w": f"smallest fuzzy gain of the angular loop; keep it above "
            f"{bound_w:.3g} rad/s^2",
            "q_max_w": "largest fuzzy gain of the angular loop; bounds the chattering",
            "q_v": f"constant switching gain of the linear loop (disturbance bound "
            f"{bound_v:.3g} m/s^2)",
            "q_w": f"constant switching gain of the angular loop (disturbance bound "
            f"{bound_w:.3g} rad/s^2)",
        }
        lines = [
            f"Live tuning ({self.controller}): open {self._meshcat.web_url()} in a browser "
            "(localhost only) and click 'Open Controls': the sliders and the Stop button "
            "are at the bottom of the panel (type a value in a slider's box for precision).",
        ]
        for key, sl in self._sliders.items():
            unit = SLIDER_UNITS.get(key, "")
            info = what.get(key, f"parameter of the block {self.controller}")
            unit = f" {unit}" if unit else ""
            lines.append(f"  {sl.name} = {sl.value:g}{unit}: {info}")
        if set(self._sliders) == {"C1"}:
            lines.append(f"  ({self.controller} declares no tunables of its own: only C1)")
        lines.append(
            "A change acts at the next control step. Press the 'Stop' button (or Ctrl-C) "
            "to end the run early; all results are still written for the simulated time."
        )
        return "\n".join(lines)


@contextlib.contextmanager
def interrupt_flag() -> Iterator[Callable[[], bool]]:
    """While active, Ctrl-C sets a flag (read by the yielded callable) instead of raising.

    A second Ctrl-C raises KeyboardInterrupt as usual. Outside the main thread (where no
    signal handler can be set) the flag simply never rises.
    """
    hit = {"count": 0}

    def handler(signum: int, frame: object) -> None:
        hit["count"] += 1
        if hit["count"] > 1:
            raise KeyboardInterrupt
        print("\nCtrl-C: stopping after this chunk (press again to abort)", flush=True)

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread
        yield lambda: False
        return
    try:
        yield lambda: hit["count"] > 0
    finally:
        signal.signal(signal.SIGINT, previous)
