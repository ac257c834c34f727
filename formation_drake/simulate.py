"""Simulator set-up, logging and the divergence monitor -> a `RunResult`.

README "Architecture" places it; docs/failures.md says what a divergence does.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from formation_drake import randomization
from formation_drake.builder import BuiltDiagram, set_initial_state
from formation_drake.errors import DivergenceError, UserError
from formation_drake.metrics import compute_metrics
from formation_drake.safety import clearance_by_obstacle, safety_summary
from formation_drake.scenario import MetricsConfig, Scenario
from formation_drake.systems.drake_views import trusted_views

INTEGRATORS = ("runge_kutta2", "runge_kutta3", "explicit_euler", "runge_kutta5", "fused_rk2")
# fused_rk2: the wheeled plant takes its RK2 step itself (a discrete system), so Drake's
# integrator has no continuous state of it to walk; any other continuous state gets RK2.
FUSED_SCHEME = {"fused_rk2": "runge_kutta2"}


@dataclass
class RunResult:
    """Everything a run produced: logged signals, allocation, metrics, timing."""

    scenario_name: str
    controller: str
    num_robots: int
    seed: int
    duration: float
    logs: dict[str, np.ndarray]
    allocation: object
    tracking_start: float
    wall_time: float
    metrics: dict = field(default_factory=dict)
    plant: str = "wheeled"  # the plant block's name
    gain_scheduler: str | None = None  # the speed loops' gain scheduler block, if any
    gain_scheduler_config: object = None  # its config dataclass instance
    controller_config: object = None  # the controller block's config (params over defaults)
    plant_config: object = None  # the plant block's config

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time if self.wall_time > 0 else float("inf")


def _check_divergence(t: np.ndarray, x: np.ndarray, speed_bound: float) -> None:
    """Raise DivergenceError at the first logged sample with a non-finite or runaway state.

    Args:
        t: (T,) times; x: (T, N, 5) states.
        speed_bound: |v| beyond this [m/s] counts as diverged (|w| beyond 20x it).
    """
    bad = ~np.isfinite(x).all(axis=2)
    bad |= np.abs(x[..., 3]) > speed_bound
    bad |= np.abs(x[..., 4]) > 20.0 * speed_bound
    if not bad.any():
        return
    k, robot = np.argwhere(bad)[0]
    sample = x[k, robot]
    if not np.isfinite(sample).all():
        detail = "non-finite state"
    else:
        detail = f"|v| = {abs(sample[3]):.3g} m/s, |w| = {abs(sample[4]):.3g} rad/s"
    raise DivergenceError(float(t[k]), int(robot), detail)


class NonFiniteOutputError(DivergenceError):
    """A block's output went non-finite (NaN or inf): names the block and its port.

    A `DivergenceError` (exit status 3); the message reads
    ``block 'X': output 'wheel_torque' is not finite at t = 1.2340 s``.
    """

    def __init__(self, block: str, port: str, time: float, robot: int) -> None:
        super().__init__(time, robot, f"output {port!r} of block {block!r} is not finite")
        self.block, self.port = block, port
        self.args = (f"block {block!r}: output {port!r} is not finite at t = {time:.4f} s",)

    def __str__(self) -> str:
        return str(self.args[0])


def _blame_block(built: BuiltDiagram, context, error: DivergenceError) -> None:
    """Raise NonFiniteOutputError when the controller's torque went non-finite first.

    The control log holds the applied torque at the control rate: a non-finite torque
    at or before the first non-finite state is the controller's output. Otherwise (a
    finite torque that grew until the state overflowed) the caller's DivergenceError
    stands.
    """
    n = built.num_robots
    log = built.loggers["control"].FindLog(context)
    torque = log.data()[: 2 * n].T
    bad = ~np.isfinite(torque).all(axis=1)
    placed = built.controller_block
    if bad.any() and log.sample_times()[np.argmax(bad)] <= error.time + 1e-12:
        k = int(np.argmax(bad))
        robot = int(np.argwhere(~np.isfinite(torque[k]))[0][0] // 2)
        port = "wheel_torque"
        outputs = getattr(placed, "outputs", {})
        if "wheel_torque" not in outputs:
            port = "torque_sum"
            for name in ("torque_sum", "torque_difference"):
                if name in outputs:
                    port_ctx = outputs[name].get_system().GetMyContextFromRoot(context)
                    if not np.isfinite(outputs[name].Eval(port_ctx)).all():
                        port = name
                        break
        raise NonFiniteOutputError(
            built.controller_name, port, float(log.sample_times()[k]), robot
        ) from None


def make_simulator(built: BuiltDiagram, realtime: bool = False) -> Simulator:
    """The Simulator of a run, not yet initialized: its seeded sensor-noise generator,
    the start state, the fixed-step integrator of ``simulation`` (`simulate`; the
    learning environments step the same Simulator, docs/learning.md)."""
    s = built.scenario
    sim = s.simulation
    if sim.integrator not in INTEGRATORS:
        raise UserError(
            f"simulation.integrator: unknown {sim.integrator!r} (known: {', '.join(INTEGRATORS)})"
        )
    diagram = built.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    # Random sources (sensor noise) draw from the context's generator, seeded per run.
    diagram.SetRandomContext(context, RandomGenerator(randomization.noise_seed(s)))
    set_initial_state(built, context)
    config = SimulatorConfig(
        integration_scheme=FUSED_SCHEME.get(sim.integrator, sim.integrator),
        max_step_size=sim.max_step,
        use_error_control=False,
        target_realtime_rate=1.0 if realtime else 0.0,
        publish_every_time_step=False,
    )
    ApplySimulatorConfig(config, simulator)
    return simulator


def simulate(
    built: BuiltDiagram,
    duration: float | None = None,
    realtime: bool = False,
    progress: Callable[[float, float], None] | None = None,
    chunk: float = 1.0,
    stop_requested: Callable[[], bool] | None = None,
    on_chunk: Callable[[object], None] | None = None,
) -> RunResult:
    """Run the diagram for `duration` simulated seconds (default: the scenario's).

    The plant is integrated with a fixed-step explicit scheme (`simulation.integrator`,
    step `simulation.max_step`), the controllers are periodic discrete systems, so the
    result is deterministic for a seed. Every `chunk` seconds the logged state is checked
    for divergence and `progress(t, duration)` is called.

    Args:
        built: from `formation_drake.builder.build_diagram`.
        duration: simulated time [s].
        realtime: pace the simulation at real time (for watching in Meshcat).
        progress: optional callback.
        chunk: the check period [s].
        stop_requested: optional callback; a True return ends the run early (live tuning).
        on_chunk: optional callback given the root context between chunks, e.g. to write
            slider values into the controllers' numeric parameters (live tuning).
    """
    s = built.scenario
    sim = s.simulation
    duration = float(sim.duration if duration is None else duration)
    if not duration > 0:
        raise UserError(f"--duration: must be positive, got {duration}")
    diagram = built.diagram
    simulator = make_simulator(built, realtime)
    context = simulator.get_mutable_context()
    wall0 = time.perf_counter()
    # Kept views are valid while this Simulator owns the contexts (drake_views.py).
    with trusted_views(diagram):
        with _user_block_errors(built, context):
            simulator.Initialize()
        allocation = built.allocator.get_allocation(built.allocator.GetMyContextFromRoot(context))
        state_log = built.loggers["state"]
        n = built.num_robots
        t = 0.0
        checked = 0  # samples of the state log already checked
        while t < duration - 1e-12:
            t = min(t + chunk, duration)
            # A diverging run overflows inside the controllers before the check below sees it;
            # the check reports it with time and robot, so numpy's warnings are not needed.
            with np.errstate(over="ignore", invalid="ignore"), _user_block_errors(built, context):
                simulator.AdvanceTo(t)
            log = state_log.FindLog(context)
            fresh = log.data()[:, checked:].T.reshape(-1, n, 5)
            try:
                _check_divergence(log.sample_times()[checked:], fresh, sim.divergence_speed)
            except DivergenceError as e:
                if not np.isfinite(fresh).all():
                    _blame_block(built, context, e)
                raise
            checked += len(fresh)
            if progress is not None:
                progress(t, duration)
            if on_chunk is not None:
                on_chunk(context)
            if stop_requested is not None and stop_requested():
                duration = t
                break
    wall = time.perf_counter() - wall0
    logs = collect_logs(built, context)
    result = RunResult(
        scenario_name=s.name,
        controller=built.controller_name,
        num_robots=n,
        seed=sim.seed,
        duration=duration,
        logs=logs,
        allocation=allocation,
        tracking_start=float(allocation.init_time),
        wall_time=wall,
        plant=built.plant_name,
        gain_scheduler=built.gain_scheduler,
        gain_scheduler_config=built.gain_scheduler_config,
        controller_config=built.controller_config,
        plant_config=built.plant_config,
    )
    result.metrics = compute_run_metrics(built, result)
    result.metrics["safety"] = safety_metrics(s, logs, result.tracking_start)
    if s.allocation.obstacles:
        result.metrics["safety_by_obstacle"] = clearance_by_obstacle(
            logs["state"][..., :2], np.asarray(s.allocation.obstacles), s.robot.footprint_radius
        )
    return result


def safety_metrics(s: Scenario, logs: dict[str, np.ndarray], tracking_start: float) -> dict:
    """The "safety" group of a run's metrics: clearance and separation over the whole run.

    Obstacles count in both phases, whether or not the allocation plans around them
    (`formation_drake.safety.safety_summary`).
    """
    return safety_summary(
        logs["t"],
        logs["state"][..., :2],
        np.asarray(s.allocation.obstacles, dtype=float).reshape(-1, 3),
        s.robot.footprint_radius,
        s.allocation.safety_distance,
        tracking_start,
    )


@contextlib.contextmanager
def _user_block_errors(built: BuiltDiagram, context) -> Iterator[None]:
    """An exception a user's block raises mid-run -> one UserError line naming it.

    A built-in block's exception is a bug of formation_drake and keeps its traceback.
    """
    try:
        yield
    except (UserError, DivergenceError, KeyboardInterrupt):
        raise
    except Exception as e:
        if not built.user_blocks:
            raise
        where = ""
        tb = e.__traceback__
        while tb is not None:
            name = tb.tb_frame.f_code.co_filename
            if "formation_drake" not in Path(name).parts[-2:-1] and "pydrake" not in name:
                where = f" in {Path(name).name}:{tb.tb_lineno}"
            tb = tb.tb_next
        text = " ".join(str(e).split())
        raise UserError(
            f"block {' or '.join(map(repr, built.user_blocks))}: raised {type(e).__name__} "
            f"at t = {context.get_time():.4f} s{where}: {text}"
        ) from None


def collect_logs(built: BuiltDiagram, context) -> dict[str, np.ndarray]:
    """The logged signals as arrays shaped by robot, saved as log.npz.

    docs/equations.md "Metrics" names what each signal feeds.
    """
    n = built.num_robots
    out: dict[str, np.ndarray] = {}

    def get(key: str) -> tuple[np.ndarray, np.ndarray]:
        log = built.loggers[key].FindLog(context)
        return log.sample_times().copy(), log.data().T.copy()

    t, state = get("state")
    out["t"] = t
    out["state"] = state.reshape(-1, n, 5)
    out["reference"] = get("reference")[1].reshape(-1, n, 5)
    out["leader"] = get("leader")[1]
    keys = ["t", "state", "reference", "leader"]
    if "commands" in built.loggers:  # v_c, w_c: absent for a controller without them
        commands = get("commands")[1]
        out["v_c"], out["w_c"] = commands[:, :n], commands[:, n:]
        keys += ["v_c", "w_c"]
    tc, control = get("control")
    out["t_control"] = tc
    start = 0
    for key, width in built.control_layout:
        out[key] = control[:, start : start + width]
        start += width
    for key in ("s_v", "s_w"):  # [s (N), s' (N)]
        if key in out:
            out[key], out[f"{key}_dot"] = out[key][:, :n], out[key][:, n:]
    # Every log starts at t = 0 and shares its period, so sizes agree; trim defensively.
    k = min(len(out[key]) for key in keys)
    for key in keys:
        out[key] = out[key][:k]
    return out


def logged_metrics(
    logs: dict[str, np.ndarray], tracking_start: float, config: MetricsConfig, skip: float
) -> dict:
    """`compute_metrics` on the logs of `collect_logs` with a scenario's metrics settings."""
    return compute_metrics(
        logs["t"],
        logs["state"],
        logs["reference"],
        logs.get("v_c"),
        logs.get("w_c"),
        logs["t_control"],
        logs["torque"],
        tracking_start,
        settle_band=tuple(config.settle_band),
        chatter_cutoff_hz=config.chatter_cutoff_hz,
        skip_transient=skip,
    )


def compute_run_metrics(built: BuiltDiagram, result: RunResult) -> dict:
    """The metrics (docs/equations.md "Metrics") of a finished run, plus the steady-state means.

    "steady" holds the robot means of the indices averaged from
    `metrics.steady_after` seconds after the tracking start, when the run lasts that long.
    """
    lg = result.logs
    m = built.scenario.metrics
    if lg["t"][-1] < result.tracking_start:
        return {
            "per_robot": {},
            "mean": {},
            "formation": {"tracking_start": result.tracking_start},
        }

    def indices(skip: float) -> dict:
        return logged_metrics(lg, result.tracking_start, m, skip)

    out = indices(m.skip_transient)
    if lg["t"][-1] > result.tracking_start + m.steady_after + 1.0:
        steady = indices(m.steady_after)["mean"]
        out["steady"] = {k: v for k, v in steady.items() if not k.startswith("settle")}
        out["formation"]["steady_from"] = result.tracking_start + m.steady_after
    return out
