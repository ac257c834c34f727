"""Simulator set-up, logging and the divergence monitor -> a `RunResult`.

README "Architecture" places it; docs/failures.md says what a divergence does.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from formation_drake.builder import BuiltDiagram, randomization, set_initial_state
from formation_drake.errors import DivergenceError, UserError
from formation_drake.evaluation.metrics import (
    compute_metrics,
    min_pairwise_distance,
    tracking_errors,
)
from formation_drake.evaluation.safety import (
    clearance_by_obstacle,
    nearest_neighbours,
    safety_summary,
)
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
    # The verdict's problem lines (formation_drake/evaluation/verdict.py; empty: it worked), set
    # once the results are saved.
    verdict: list[str] = field(default_factory=list)
    safety_filter: str | None = None  # the safety filter block's name, if any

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


def _blame_block(built: BuiltDiagram, context, error: DivergenceError, drain: LogDrain) -> None:
    """Raise NonFiniteOutputError when the controller's torque went non-finite first.

    The control log holds the applied torque at the control rate: a non-finite torque
    at or before the first non-finite state is the controller's output. Otherwise (a
    finite torque that grew until the state overflowed) the caller's DivergenceError
    stands.
    """
    n = built.num_robots
    times, control = drain.get("control")
    torque = control[:, : 2 * n]
    bad = ~np.isfinite(torque).all(axis=1)
    if built.safety_filter_block is not None and bad.any():
        _blame_safety_filter(built, times, control, error)
    placed = built.controller_block
    if bad.any() and times[np.argmax(bad)] <= error.time + 1e-12:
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
        raise NonFiniteOutputError(built.controller_name, port, float(times[k]), robot) from None


def _control_columns(built: BuiltDiagram, control: np.ndarray, key: str) -> np.ndarray:
    """(samples, width) of the control log's signal `key` (`BuiltDiagram.control_layout`),
    from the (samples, columns) control log."""
    start = 0
    for name, width in built.control_layout:
        if name == key:
            return control[:, start : start + width]
        start += width
    raise KeyError(key)


def _blame_safety_filter(
    built: BuiltDiagram, times: np.ndarray, control: np.ndarray, error: DivergenceError
) -> None:
    """Raise NonFiniteOutputError naming the safety filter when its output went non-finite
    while its input, the controller's torque, was finite."""
    nominal = _control_columns(built, control, "nominal_torque")
    filtered = _control_columns(built, control, "filtered_torque")
    bad = ~np.isfinite(filtered).all(axis=1)
    k = int(np.argmax(bad))
    if bad[k] and times[k] <= error.time + 1e-12 and np.isfinite(nominal[: k + 1]).all():
        robot = int(np.argwhere(~np.isfinite(filtered[k]))[0][0] // 2)
        name = built.safety_filter_name or "safety_filter"
        raise NonFiniteOutputError(name, "wheel_torque", float(times[k]), robot) from None


def safety_filter_metrics(built: BuiltDiagram, logs: dict[str, np.ndarray]) -> dict:
    """The "safety_filter" group of metrics.json (docs/safety.md "What a run says").

    Numbers only (the filter's name is `RunResult.safety_filter`). Over the logged
    control samples (``simulation.control_log_period``; every tick at
    the default 1 ms), with u_nom the filter's input and u its output per robot:
    intervened_share, the share of samples in which it changed any robot's torque
    (its ``safety_intervened`` signal where it logs one, else u != u_nom);
    intervened_robot_share, the same per robot and sample; mean_correction and
    max_correction, |u - u_nom| (Euclidean over the two wheels) over robots and samples
    [N m]; min_barrier, the smallest barrier value of its ``safety_min_barrier`` signal
    (NaN for a filter without one); infeasible_samples, samples with any robot's QP
    infeasible (``safety_infeasible``; NaN without); time_per_tick_us, the mean wall time
    of one call of a filter that measures it (the built-in does; NaN otherwise).
    """
    n = built.num_robots
    u_nom = np.asarray(logs["nominal_torque"], dtype=float).reshape(-1, n, 2)
    u = np.asarray(logs["filtered_torque"], dtype=float).reshape(-1, n, 2)
    correction = np.linalg.norm(u - u_nom, axis=2)
    if "safety_intervened" in logs:
        acted = np.asarray(logs["safety_intervened"]) > 0.5
    else:
        acted = np.any(u != u_nom, axis=2)
    nan = float("nan")
    samples = len(correction)
    out = {
        "samples": samples,
        "intervened_share": float(acted.any(axis=1).mean()) if samples else nan,
        "intervened_robot_share": float(acted.mean()) if samples else nan,
        "mean_correction": float(correction.mean()) if samples else nan,
        "max_correction": float(correction.max()) if samples else nan,
        "min_barrier": nan,
        "infeasible_samples": nan,
        "time_per_tick_us": nan,
    }
    barrier = np.asarray(logs.get("safety_min_barrier", []), dtype=float)
    if np.isfinite(barrier).any():  # inf: a robot with no barrier row (nothing near)
        out["min_barrier"] = float(np.min(barrier[np.isfinite(barrier)]))
    if "safety_infeasible" in logs:
        out["infeasible_samples"] = int(
            (np.asarray(logs["safety_infeasible"]) > 0.5).any(axis=1).sum()
        )
    for system in built.safety_filter_block.systems.values():
        per_tick = getattr(system, "time_per_tick", None)
        if callable(per_tick):
            out["time_per_tick_us"] = float(per_tick()) * 1e6
    return out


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
        drain = LogDrain(built, duration)
        n = built.num_robots
        t = 0.0
        checked = 0  # samples of the state log already checked
        while t < duration - 1e-12:
            t = min(t + chunk, duration)
            # A diverging run overflows inside the controllers before the check below sees it;
            # the check reports it with time and robot, so numpy's warnings are not needed.
            with np.errstate(over="ignore", invalid="ignore"), _user_block_errors(built, context):
                simulator.AdvanceTo(t)
            drain.drain(context)
            times, states = drain.get("state")
            fresh = states[checked:].reshape(-1, n, 5)
            try:
                _check_divergence(times[checked:], fresh, sim.divergence_speed)
            except DivergenceError as e:
                if not np.isfinite(fresh).all():
                    _blame_block(built, context, e, drain)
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
    # The simulator's logs are empty (drained); freeing it returns their buffers.
    del simulator, context
    logs = collect_logs(built, drain)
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
        safety_filter=built.safety_filter_name,
    )
    # Each quantity once (docs/performance.md, "A run's outputs"): the nearest neighbours
    # feed the safety summary and the formation's min_distance, the tracking errors the
    # metrics, the steady-state means and log.npz ("errors").
    neighbours = nearest_neighbours(logs["state"][..., :2])
    logs["errors"] = tracking_errors(logs["state"], logs["reference"])
    result.metrics = compute_run_metrics(built, result, neighbours[0])
    result.metrics["safety"] = safety_metrics(s, logs, result.tracking_start, neighbours)
    if built.safety_filter_block is not None:
        result.metrics["safety_filter"] = safety_filter_metrics(built, logs)
    if s.world.obstacles:
        result.metrics["safety_by_obstacle"] = clearance_by_obstacle(
            logs["state"][..., :2], np.asarray(s.world.obstacles), s.robot.footprint_radius
        )
    return result


def safety_metrics(
    s: Scenario,
    logs: dict[str, np.ndarray],
    tracking_start: float,
    neighbours: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """The "safety" group of a run's metrics: clearance and separation over the whole run.

    Obstacles count in both phases, whether or not the allocation plans around them
    (`formation_drake.evaluation.safety.safety_summary`); `neighbours` is
    `safety.nearest_neighbours` of the logged positions if already computed.
    """
    return safety_summary(
        logs["t"],
        logs["state"][..., :2],
        np.asarray(s.world.obstacles, dtype=float).reshape(-1, 3),
        s.robot.footprint_radius,
        s.allocation.safety_distance,
        tracking_start,
        neighbours,
    )


# What Drake says when the numbers of a run blow up inside its C++ systems: a NaN the
# MultibodyPlant finds on its actuation port, a contact solver that does not converge.
DRAKE_DIVERGENCE = re.compile(
    r"\bNaN\b|not finite|non-finite|infinit|failed to converge|did not converge|solver",
    re.IGNORECASE,
)


def drake_divergence(built: BuiltDiagram, context, error: BaseException) -> DivergenceError | None:
    """The `DivergenceError` a numerical failure Drake raised stands for, or None.

    A RuntimeError raised in Drake's C++ (no Python frame below the simulator call)
    whose message is one of `DRAKE_DIVERGENCE` (a NaN on a port, a solver that failed)
    is a diverged run, like a runaway state (docs/failures.md "What counts as a failed
    run"): exit status 3 in `run`, a "diverged" row in a study. The robot named is the
    first with a non-finite torque or state in the last logged samples, else the
    fastest one.

    Args:
        built: the diagram.
        context: its root context at the failure.
        error: what the simulator raised.
    """
    if not isinstance(error, RuntimeError) or not DRAKE_DIVERGENCE.search(str(error)):
        return None
    tb = error.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    innermost = Path(tb.tb_frame.f_code.co_filename) if tb is not None else None
    if innermost is not None and innermost.resolve() != Path(__file__).resolve():
        return None  # raised by Python code (a block's own RuntimeError), not by Drake
    n = built.num_robots
    robot = 0
    state = built.loggers["state"].FindLog(context).data()
    torque = built.loggers["control"].FindLog(context).data()[: 2 * n]
    if torque.shape[1] and not np.isfinite(torque[:, -1]).all():
        robot = int(np.argwhere(~np.isfinite(torque[:, -1]))[0][0] // 2)
    elif state.shape[1]:
        last = state[:, -1].reshape(n, 5)
        bad = ~np.isfinite(last).all(axis=1)
        speed = np.where(np.isfinite(last[:, 3]), np.abs(last[:, 3]), np.inf)
        robot = int(np.argmax(bad)) if bad.any() else int(np.argmax(speed))
    text = " ".join(str(error).split())
    return DivergenceError(
        float(context.get_time()), robot, f"Drake stopped the plant ({built.plant_name}): {text}"
    )


@contextlib.contextmanager
def _user_block_errors(built: BuiltDiagram, context) -> Iterator[None]:
    """An exception a user's block raises mid-run -> one UserError line naming it.

    A numerical failure Drake raises (`drake_divergence`) is a `DivergenceError`, with or
    without user blocks. A built-in block's exception is a bug of formation_drake and
    keeps its traceback.
    """
    try:
        yield
    except (UserError, DivergenceError, KeyboardInterrupt):
        raise
    except Exception as e:
        diverged = drake_divergence(built, context, e)
        if diverged is not None:
            raise diverged from None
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


class LogDrain:
    """The logged samples, moved out of Drake's VectorLogs after every chunk of the run.

    A VectorLog keeps its samples in a buffer that doubles when full (holding both while
    it copies) and never shrinks; copied out at the end, the run would be in memory
    twice. Here each logger's samples go after every chunk into arrays sized for the
    whole run at the start (one row per sample, the layout of log.npz), and the Drake log
    is cleared, so it never grows beyond its initial capacity (1000 samples) or one
    chunk (docs/performance.md, "A run's outputs"). The values are Drake's, copied bit
    for bit.

    Args:
        built: the diagram (its `loggers`).
        duration: the simulated time the arrays are sized for [s]; they grow if more
            samples come (never in a run of `simulate`).
    """

    def __init__(self, built: BuiltDiagram, duration: float) -> None:
        sim = built.scenario.simulation
        self.loggers = built.loggers
        self.times: dict[str, np.ndarray] = {}
        self.data: dict[str, np.ndarray] = {}
        self.count: dict[str, int] = {}
        for key, logger in self.loggers.items():
            period = sim.control_log_period if key == "control" else sim.log_period
            rows = int(duration / period + 1e-9) + 2  # samples at 0, period, ..., duration
            self.times[key] = np.empty(rows)
            self.data[key] = np.empty((rows, logger.get_input_port().size()))
            self.count[key] = 0

    def drain(self, context, clear: bool = True) -> None:
        """Move every logger's new samples into the arrays and clear the Drake logs
        (``clear=False``: copy them and leave the Drake logs as they are, for a reader
        in the middle of a simulation such as the learning env)."""
        for key, logger in self.loggers.items():
            log = logger.FindMutableLog(context)
            k = log.num_samples()
            if k == 0:
                continue
            c = self.count[key]
            if c + k > len(self.times[key]):  # more samples than planned: grow
                grow = max(c + k, 2 * len(self.times[key]))
                self.times[key] = np.resize(self.times[key], grow)
                self.data[key] = np.resize(self.data[key], (grow, self.data[key].shape[1]))
            self.times[key][c : c + k] = log.sample_times()
            self.data[key][c : c + k] = log.data().T
            self.count[key] = c + k
            if clear:
                log.Clear()

    def get(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(times (T,), samples (T, width)) of one logger so far (views)."""
        c = self.count[key]
        return self.times[key][:c], self.data[key][:c]


def collect_logs(built: BuiltDiagram, drain: LogDrain) -> dict[str, np.ndarray]:
    """The logged signals as arrays shaped by robot, saved as log.npz (views of the
    drained arrays, no copy).

    docs/equations.md "Metrics" names what each signal feeds.
    """
    n = built.num_robots
    out: dict[str, np.ndarray] = {}
    get = drain.get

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
    logs: dict[str, np.ndarray],
    tracking_start: float,
    config: MetricsConfig,
    skip: float,
    min_distance: float | None = None,
) -> dict:
    """`compute_metrics` on the logs of `collect_logs` with a scenario's metrics settings
    (their "errors" and the given `min_distance` when there, computed once per run)."""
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
        errors=logs.get("errors"),
        min_distance=min_distance,
    )


def compute_run_metrics(
    built: BuiltDiagram, result: RunResult, nearest: np.ndarray | None = None
) -> dict:
    """The metrics (docs/equations.md "Metrics") of a finished run, plus the steady-state means.

    "steady" holds the robot means of the indices averaged from
    `metrics.steady_after` seconds after the tracking start, when the run lasts that long.
    `nearest`: the (T, N) nearest-neighbour distances of the logged positions
    (`safety.nearest_neighbours`) if already computed, for the formation's min_distance.
    """
    lg = result.logs
    m = built.scenario.metrics
    if lg["t"][-1] < result.tracking_start:
        return {
            "per_robot": {},
            "mean": {},
            "formation": {"tracking_start": result.tracking_start},
        }

    keep = lg["t"] >= result.tracking_start - 1e-12  # compute_metrics' tracking samples
    min_distance = min_pairwise_distance(lg["state"][..., :2], nearest, samples=keep)

    def indices(skip: float) -> dict:
        return logged_metrics(lg, result.tracking_start, m, skip, min_distance)

    out = indices(m.skip_transient)
    if lg["t"][-1] > result.tracking_start + m.steady_after + 1.0:
        steady = indices(m.steady_after)["mean"]
        out["steady"] = {k: v for k, v in steady.items() if not k.startswith("settle")}
        out["formation"]["steady_from"] = result.tracking_start + m.steady_after
    return out
