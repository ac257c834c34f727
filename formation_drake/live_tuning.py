"""Live tuning (`run --interactive`): Meshcat sliders for the gains, a Stop button.

The controllers keep their gains as numeric parameters in their contexts, so a slider
can change them between two simulation chunks without rebuilding the diagram:

* ``C1``: the outer position loop's gain (`PositionLoop.set_gain`; SPEC 5, Fig. 4);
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
from formation_drake.laws.fuzzy import disturbance_bounds
from formation_drake.systems.speed_loops import AngularSpeedLoop, LinearSpeedLoop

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
        built: from `formation_drake.builder.build_diagram`; its systems dict gives the
            loops ("position_loop", "linear_speed_loop", "angular_speed_loop") and, for
            fsmc, the "fuzzy_gain_scheduler".
    """

    def __init__(self, meshcat: Meshcat, built: BuiltDiagram) -> None:
        self._meshcat = meshcat
        self._built = built
        s = built.scenario
        c = s.controller
        self.controller = built.controller_name or c.name
        systems = built.systems
        self._position = systems["position_loop"]
        linear, angular = systems.get("linear_speed_loop"), systems.get("angular_speed_loop")
        self._linear = linear if isinstance(linear, LinearSpeedLoop) else None
        self._angular = angular if isinstance(angular, AngularSpeedLoop) else None
        self._fuzzy = systems.get("fuzzy_gain_scheduler")
        self._const_v = self._const_w = None
        if "constant_linear_switching_gain" in systems:
            self._const_v = built.diagram.GetSubsystemByName("constant_linear_switching_gain")
            self._const_w = built.diagram.GetSubsystemByName("constant_angular_switching_gain")
        self._sliders: dict[str, _Slider] = {}
        self._setters = {}  # slider key -> a block's setter(root_context, value)
        if c.position.law == "smc" and "position_loop" in systems:
            self._add("C1", c.loop_gains[0], 30.0)
        if self._linear is not None:
            self._add("C2", c.loop_gains[1], 30.0)
            self._add("C3", c.loop_gains[2], 30.0)
        if self._fuzzy is not None:
            lin, ang = c.fuzzy.linear, c.fuzzy.angular
            for key, value, top in (
                ("q_min_v", lin.q_min, lin.q_max),
                ("q_max_v", lin.q_max, lin.q_max),
                ("q_min_w", ang.q_min, ang.q_max),
                ("q_max_w", ang.q_max, ang.q_max),
            ):
                self._add(key, value, 3.0 * top)
        if self._const_v is not None:
            from formation_drake.builder import constant_gains

            q_v, q_w = constant_gains(s)
            self._add("q_v", q_v, 3.0)
            self._add("q_w", q_w, 20.0)
        for param, (value, setter) in built.tunables.items():
            self._setters[param] = setter
            self._add(param, value, 1.0)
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
        if "C1" in v:
            self._position.set_gain(
                self._position.GetMyMutableContextFromRoot(root_context), v["C1"]
            )
        if "C2" in v:
            self._linear.set_gain(self._linear.GetMyMutableContextFromRoot(root_context), v["C2"])
            self._angular.set_gain(
                self._angular.GetMyMutableContextFromRoot(root_context), v["C3"]
            )
        if self._fuzzy is not None:
            lin = (v["q_min_v"], max(v["q_max_v"], v["q_min_v"]))
            ang = (v["q_min_w"], max(v["q_max_w"], v["q_min_w"]))
            self._fuzzy.set_gain_bounds(
                self._fuzzy.GetMyMutableContextFromRoot(root_context), lin, ang
            )
        if self._const_v is not None:
            n = self._built.num_robots
            for src, key in ((self._const_v, "q_v"), (self._const_w, "q_w")):
                ctx = src.GetMyMutableContextFromRoot(root_context)
                src.get_mutable_source_value(ctx).SetFromVector(np.full(n, v[key]))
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
        if self._linear is None and self.controller == "fagntsmc":
            lines.append("  (fagntsmc adapts its switching gain itself: only C1 is tunable)")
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
