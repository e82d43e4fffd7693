"""simulate: run a scenario with an error-controlled integrator."""

import os
import sys
import time as wall_clock
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, EventStatus

from lwr_safety.diagram import DiagramParts, build_diagram, check_meshcat
from lwr_safety.metrics import compute_metrics, gravity_torques
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import Scenario, ScenarioError, as_scenario
from lwr_safety.setup_checks import STRETCHED_ELBOW, check_reach, check_setup

__all__ = [
    "SimulationFailedError",
    "check_reach",
    "finish_progress_line",
    "progress_printer",
    "set_initial_state",
    "simulate",
]


class SimulationFailedError(RuntimeError):
    """A run that stopped before its end; it keeps what was computed.

    Attributes:
        time: the simulated time reached (s).
        result: the partial :class:`SimulationResult` (``partial`` True), its
            logs up to ``time``; None when not even the logs could be read.
        cause: one line: what went wrong and the likely reason.
    """

    def __init__(self, message: str, time: float, result, cause: str):
        super().__init__(message)
        self.time = time
        self.result = result
        self.cause = cause


def set_initial_state(
    diagram: Diagram, parts: DiagramParts, context: Context, scenario
):
    """Puts the arm at (q0, v0) and starts the observer from there (r(0) = 0).

    A sampled controller's holds start at the torque it computes there (the
    torque it latches at t = 0), so that the logs at t = 0 show it too.
    """
    plant_context = parts.plant.GetMyMutableContextFromRoot(context)
    q0 = np.asarray(scenario.robot.q0, dtype=float)
    v0 = np.asarray(scenario.robot.v0, dtype=float)
    parts.plant.SetPositions(plant_context, parts.arm_instance, q0)
    parts.plant.SetVelocities(plant_context, parts.arm_instance, v0)
    observer_context = parts.observer.GetMyMutableContextFromRoot(context)
    parts.observer.set_initial_state(observer_context, q0, v0)
    if parts.sensing is not None:
        parts.sensing.set_initial_state(
            parts.sensing.GetMyMutableContextFromRoot(context), q0, v0
        )
    for hold in parts.holds.values():
        hold_context = hold.GetMyMutableContextFromRoot(context)
        hold_context.SetDiscreteState(0, hold.get_input_port().Eval(hold_context))
    if parts.actuator is not None:
        actuator_context = parts.actuator.GetMyMutableContextFromRoot(context)
        parts.actuator.set_initial_state(
            actuator_context, parts.actuator.get_input_port().Eval(actuator_context)
        )


def _logs(parts: DiagramParts, context: Context) -> dict[str, np.ndarray]:
    data = {
        name: logger.FindLog(context).data().T.copy()
        for name, logger in parts.loggers.items()
    }
    time = parts.loggers["state"].FindLog(context).sample_times().copy()
    n = parts.arm_plant.num_positions()
    logs = {
        "time": time,
        "q": data["state"][:, :n],
        "v": data["state"][:, n:],
        "tau": data["tau"],
        "tau_unsaturated": data["tau_unsaturated"],
        "residual": data["residual"],
        "tau_contact": data["tau_contact"],
        "contact_force": data["contact_force"][:, 0],
        "contact_force_links": data["contact_force_links"],
        "contact_speed": data["contact_speed"][:, 0],
        "contact_approach_speed": data["contact_approach_speed"][:, 0],
        "contact_point": data["contact_point"],
        "x": data["x"],
        "x_desired": data["x_desired"],
        "task_error_rate": data["task_error_rate"],
        "mode": data["mode"][:, 0].astype(int),
        "collision_index": data["collision_index"][:, 0],
        "residual_max": data["residual_max"][:, 0],
        "contact_force_vector": data["contact_force_vector"],
    }
    if parts.estimator is not None:
        logs["contact_link_estimate"] = data["estimate_contact_link"][:, 0].astype(int)
        logs["contact_point_estimate"] = data["estimate_contact_point"]
        logs["contact_force_estimate"] = data["estimate_contact_force"]
        logs["contact_estimate_ambiguous"] = (
            data["estimate_ambiguous"][:, 0] > 0.5
        ).astype(int)
    # The real-robot conditions' signals, when the scenario has them.
    if "measured_state" in data:
        logs["q_measured"] = data["measured_state"][:, :n]
        logs["v_measured"] = data["measured_state"][:, n:]
    for name in ("tau_applied", "threshold", "detection_residual"):
        if name in data:
            logs[name] = data[name]
    # g(q) of the robot's own arm model, for the torque plots and metrics.
    logs["gravity_torque"] = gravity_torques(parts.arm_plant, logs["q"])
    return logs


def _stats(simulator: Simulator, wall: float, duration: float) -> dict:
    integrator = simulator.get_integrator()
    return {
        "wall_time": wall,
        "real_time_factor": duration / wall if wall > 0 else None,
        "steps": integrator.get_num_steps_taken(),
        "derivative_evaluations": integrator.get_num_derivative_evaluations(),
        "error_control_shrinkages": (
            integrator.get_num_step_shrinkages_from_error_control()
        ),
        "substep_failure_shrinkages": (
            integrator.get_num_step_shrinkages_from_substep_failures()
        ),
        "largest_step": integrator.get_largest_step_size_taken(),
        "smallest_adapted_step": integrator.get_smallest_adapted_step_size_taken(),
    }


_open_line = {"stream": None}
"""The stream on which a progress bar has drawn an unfinished line, if any."""


def finish_progress_line() -> None:
    """Ends a progress bar's unfinished line, so that a message starts anew."""
    stream = _open_line["stream"]
    if stream is not None:
        stream.write("\n")
        stream.flush()
        _open_line["stream"] = None


def progress_printer(duration: float, stream=None, width: int = 30) -> Callable:
    """A progress callback that draws a bar of simulated time on ``stream``."""
    stream = sys.stderr if stream is None else stream
    state = {"last": -1.0, "start": wall_clock.perf_counter()}

    def report(t: float) -> None:
        if state["last"] >= duration:
            return  # the bar is complete: draw its last line once
        if t - state["last"] < duration / 50 and t < duration:
            return
        state["last"] = t
        filled = int(width * min(t / duration, 1.0))
        elapsed = wall_clock.perf_counter() - state["start"]
        stream.write(
            f"\r  [{'#' * filled}{'.' * (width - filled)}] t = {t:6.3f} / "
            f"{duration:.3f} s  ({elapsed:5.1f} s wall)"
        )
        _open_line["stream"] = stream
        if t >= duration:
            stream.write("\n")
            _open_line["stream"] = None
        stream.flush()

    return report


WATCHDOG_PROGRESS = 1e-3
"""The watchdog's unit of progress (s of simulated time), or one logging
period if shorter."""


class _Watchdog:
    """Stops a run whose simulated time stalls (``simulator.watchdog``).

    Called by the simulator's monitor after every step: progress is the
    simulated time advancing by ``quantum`` s; no progress for ``limit`` s
    of wall time makes :meth:`check` return the failure message.
    """

    def __init__(self, limit: float, quantum: float):
        self.limit = limit
        self.quantum = quantum
        self.t_progress = -np.inf
        self.wall_progress = wall_clock.perf_counter()
        self.t_last = None
        self.step = float("nan")
        self.fired = None

    def check(self, t: float) -> str | None:
        now = wall_clock.perf_counter()
        if self.t_last is not None and t > self.t_last:
            self.step = t - self.t_last
        self.t_last = t
        # One quantum, to rounding (sample times are n * period).
        if t - self.t_progress >= self.quantum * (1.0 - 1e-9):
            self.t_progress, self.wall_progress = t, now
            return None
        if now - self.wall_progress <= self.limit:
            return None
        self.fired = (
            f"no progress for {now - self.wall_progress:.3g} s of wall time "
            f"(simulator.watchdog = {self.limit:g} s): the simulated time "
            f"advanced by less than {self.quantum:g} s, "
            f"the last step {self.step:.3g} s; the loop is probably too stiff "
            "for the integrator (try simulator.integrator=radau3) or a system "
            "too slow"
        )
        return self.fired


def _likely_cause(parts: DiagramParts, logs, error: str) -> str:
    """What most likely made the run fail, from its last logged state."""
    if logs is None or len(logs["time"]) == 0:
        return error
    q = logs["q"][-1]
    if abs(q[3]) < STRETCHED_ELBOW:
        return (
            f"the arm is stretched (joint 4 at {q[3]:.3g} rad, the elbow "
            "singularity): the task asks for more than the arm reaches; "
            "shorten trajectory.length or move trajectory.start"
        )
    return error


def _check_progress(progress):
    if progress is None or isinstance(progress, bool) or callable(progress):
        return progress
    raise TypeError(
        "simulate: progress must be None, True, False or a callable taking the "
        f"simulated time (s), got {progress!r} ({type(progress).__name__})"
    )


def _check_html_path(html_path):
    if html_path is None:
        return None
    if not isinstance(html_path, (str, os.PathLike)):
        raise TypeError(
            "simulate: html_path must be None or a file path, got "
            f"{html_path!r} ({type(html_path).__name__})"
        )
    path = Path(html_path)
    if path.is_dir():
        raise ScenarioError(f"html_path '{path}': is a folder; give a file name")
    return path


def simulate(
    scenario: Scenario | str | os.PathLike,
    progress: Callable[[float], None] | bool | None = None,
    meshcat=None,
    html_path: str | Path | None = None,
) -> SimulationResult:
    """Runs a scenario and returns its logs, transitions and metrics.

    Before the first step the scenario is validated again and the set-up
    checked (:func:`lwr_safety.setup_checks.check_setup`): an error for a
    line out of reach, a free-motion path through an unreachable pose or a
    kinematic singularity, or an obstacle touching the arm at t = 0; a
    RuntimeWarning for effort limits below gravity along the path, a point
    stiffness that Drake lowers, or gains too stiff for an explicit
    integrator. A run that fails part-way (e.g. the controller at a
    singularity, or no progress for ``simulator.watchdog`` s of wall time)
    raises :class:`SimulationFailedError`, which holds the partial result.

    Args:
        scenario: a :class:`~lwr_safety.scenario.Scenario`, a shipped
            scenario's name or a path to a YAML file (as
            :func:`~lwr_safety.scenario.load_scenario` takes them).
        progress: a callable receiving the simulated time (s) as the run
            advances, True for a progress bar on stderr, or None (or False).
            An exception raised by the callable stops the run and propagates
            as it is.
        meshcat: a Meshcat to animate the run in (live).
        html_path: if given, write a self-contained HTML animation of the run
            there (Meshcat's StaticHtml; a Meshcat is made if none is given).

    Returns:
        The :class:`SimulationResult`.

    Raises:
        ScenarioError: an invalid scenario argument or field, a line or
            path out of reach or through a singularity, or an obstacle
            touching the arm at t = 0.
        TypeError: ``progress``, ``meshcat`` or ``html_path`` of a wrong kind.
        SimulationFailedError: the run stopped before its end (a RuntimeError).
    """
    scenario = as_scenario(scenario)
    progress = _check_progress(progress)
    html_path = _check_html_path(html_path)
    check_meshcat(meshcat, "simulate")
    if html_path is not None and meshcat is None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    diagram, parts = build_diagram(scenario, meshcat=meshcat)
    try:
        return _run(diagram, parts, scenario, progress, meshcat, html_path)
    finally:
        release_python_systems(diagram)


def release_python_systems(diagram: Diagram) -> None:
    """Drops what the diagram's Python-defined systems reference.

    pydrake never frees a LeafSystem defined in Python once it is in a
    Diagram (nor the objects it references: plants, contexts, arrays), so a
    process that builds diagrams in a loop grows by about 5 MB per run of
    ours. Emptying the systems' attributes lets everything they reference
    be freed; the systems themselves stay, as empty shells, so the diagram
    must not be used afterwards. :func:`simulate` calls this on the diagram
    it built once the result is taken.

    Args:
        diagram: a Diagram that will not be simulated or queried again.
    """
    systems = [diagram]
    while systems:
        system = systems.pop()
        if isinstance(system, Diagram):
            systems.extend(system.GetSystems())
        if not type(system).__module__.startswith("pydrake"):
            vars(system).clear()


def _run(diagram, parts, scenario, progress, meshcat, html_path) -> SimulationResult:
    """The body of :func:`simulate`, on its built diagram."""
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_state(diagram, parts, context, scenario)
    check_setup(scenario, parts, context)
    sim = scenario.simulator
    ApplySimulatorConfig(sim.drake_config(), simulator)
    if progress is True:
        progress = progress_printer(sim.duration)
    callback_errors = []
    progress_unit = min(sim.logging_period, WATCHDOG_PROGRESS)
    watchdog = _Watchdog(sim.watchdog, progress_unit) if sim.watchdog > 0 else None
    if progress or watchdog is not None:

        def monitor(root_context):
            t = root_context.get_time()
            if progress:
                try:
                    progress(t)
                except BaseException as e:
                    callback_errors.append(e)
                    raise
            if watchdog is not None and watchdog.check(t) is not None:
                return EventStatus.Failed(diagram, watchdog.fired)
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
    if html_path is not None:
        meshcat.StartRecording(frames_per_second=100.0)
    start = wall_clock.perf_counter()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(sim.duration)
    except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError) as e:
        if callback_errors:
            raise callback_errors[0] from None
        wall = wall_clock.perf_counter() - start
        finish_progress_line()
        cause = None if watchdog is None else watchdog.fired
        raise _failure(e, simulator, parts, context, scenario, wall, cause) from e
    wall = wall_clock.perf_counter() - start
    if progress:
        progress(sim.duration)
    if html_path is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        from lwr_safety.output import atomic_write_text

        atomic_write_text(html_path, meshcat.StaticHtml())
    return _result(simulator, parts, context, scenario, wall)


def _result(simulator, parts, context, scenario, wall, error=None):
    """The result of the run so far (partial when ``error`` is given)."""
    sim = scenario.simulator
    logs = _logs(parts, context)
    transitions = list(
        parts.supervisor.transitions(parts.supervisor.GetMyContextFromRoot(context))
    )
    metrics = compute_metrics(logs, transitions, r_low=scenario.supervisor.r_low)
    stats = _stats(simulator, wall, sim.duration)
    if error is not None:
        reached = float(context.get_time())
        stats["time_reached"] = reached
        stats["real_time_factor"] = reached / wall if wall > 0 else None
    return SimulationResult(
        scenario=scenario,
        logs=logs,
        transitions=transitions,
        metrics=metrics,
        stats=stats,
        partial=error is not None,
        error=error,
    )


def _failure(
    error, simulator, parts, context, scenario, wall, cause=None
) -> SimulationFailedError:
    """The :class:`SimulationFailedError` of a run stopped by ``error``.

    ``cause``, when given, replaces the likely cause read from the logs
    (the watchdog knows why it stopped the run).
    """
    t = float(context.get_time())
    first = str(error).strip().splitlines()[0] if str(error).strip() else ""
    detail = first or type(error).__name__
    try:
        logs = _logs(parts, context)
    except Exception:  # noqa: BLE001 - the logs may be unreadable: keep going.
        logs = None
    if cause is None:
        cause = _likely_cause(parts, logs, detail)
    integrator = simulator.get_integrator()
    steps = integrator.get_num_steps_taken()
    smallest = integrator.get_smallest_adapted_step_size_taken()
    where = f"{steps} steps"
    if np.isfinite(smallest):
        where += f", smallest {smallest:.3g} s"
    message = f"at t = {t:.4g} s ({where}): {cause}"
    result = None
    if logs is not None and len(logs["time"]) > 0:
        try:
            result = _result(simulator, parts, context, scenario, wall, error=message)
        except Exception:  # noqa: BLE001 - metrics of odd partial logs.
            result = SimulationResult(
                scenario=scenario,
                logs=logs,
                transitions=[],
                metrics=None,
                stats={"wall_time": wall, "time_reached": t},
                partial=True,
                error=message,
            )
    return SimulationFailedError(message, t, result, cause)
