"""simulate: run a scenario with an error-controlled integrator."""

import sys
import time as wall_clock
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import Context, Diagram, EventStatus

from lwr_safety import dynamics
from lwr_safety.diagram import DiagramParts, build_diagram
from lwr_safety.metrics import compute_metrics
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import Scenario, validate_scenario
from lwr_safety.systems import contact_monitor as cm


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
    for hold in parts.holds.values():
        hold_context = hold.GetMyMutableContextFromRoot(context)
        hold_context.SetDiscreteState(0, hold.get_input_port().Eval(hold_context))


def _logs(parts: DiagramParts, context: Context) -> dict[str, np.ndarray]:
    data = {
        name: logger.FindLog(context).data().T.copy()
        for name, logger in parts.loggers.items()
    }
    time = parts.loggers["state"].FindLog(context).sample_times().copy()
    n = parts.arm_plant.num_positions()
    contact = data.pop("contact")
    logs = {
        "time": time,
        "q": data["state"][:, :n],
        "v": data["state"][:, n:],
        "tau": data["tau"],
        "tau_unsaturated": data["tau_unsaturated"],
        "residual": data["residual"],
        "tau_contact": data["tau_contact"],
        "contact_force": contact[:, cm.FORCE],
        "contact_force_links": contact[:, cm.LINK_FORCES],
        "contact_speed": contact[:, cm.SPEED],
        "contact_approach_speed": contact[:, cm.APPROACH_SPEED],
        "contact_point": contact[:, cm.POINT],
        "x": data["x"],
        "x_desired": data["x_desired"],
        "task_error_rate": data["task_error_rate"],
        "mode": data["mode"][:, 0].astype(int),
        "collision_index": data["collision_index"][:, 0],
        "residual_max": data["residual_max"][:, 0],
    }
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
        if t >= duration:
            stream.write("\n")
        stream.flush()

    return report


def simulate(
    scenario: Scenario,
    progress: Callable[[float], None] | bool | None = None,
    meshcat=None,
    html_path: str | Path | None = None,
) -> SimulationResult:
    """Runs a scenario and returns its logs, transitions and metrics.

    Args:
        scenario: the scenario (validated again here).
        progress: a callable receiving the simulated time (s) as the run
            advances, True for a progress bar on stderr, or None.
        meshcat: a Meshcat to animate the run in (live).
        html_path: if given, write a self-contained HTML animation of the run
            there (Meshcat's StaticHtml; a Meshcat is made if none is given).

    Returns:
        The :class:`SimulationResult`.
    """
    validate_scenario(scenario)
    if html_path is not None and meshcat is None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    diagram, parts = build_diagram(scenario, meshcat=meshcat)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_state(diagram, parts, context, scenario)
    sim = scenario.simulator
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    integrator = simulator.get_mutable_integrator()
    integrator.set_target_accuracy(sim.accuracy)
    if progress is True:
        progress = progress_printer(sim.duration)
    if progress:

        def monitor(root_context):
            progress(root_context.get_time())
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
    if html_path is not None:
        meshcat.StartRecording(frames_per_second=100.0)
    start = wall_clock.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(sim.duration)
    wall = wall_clock.perf_counter() - start
    if progress:
        progress(sim.duration)
    if html_path is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        Path(html_path).write_text(meshcat.StaticHtml())
    logs = _logs(parts, context)
    transitions = [
        t.as_dict()
        for t in parts.supervisor.transitions(
            parts.supervisor.GetMyContextFromRoot(context)
        )
    ]
    metrics = compute_metrics(logs, transitions, r_low=scenario.supervisor.r_low)
    # The steady torque against gravity at the final configuration (Nm).
    arm_context = parts.arm_plant.CreateDefaultContext()
    parts.arm_plant.SetPositions(arm_context, logs["q"][-1])
    g_final = dynamics.gravity(parts.arm_plant, arm_context)
    metrics["final_torque_minus_gravity"] = float(
        np.max(np.abs(logs["tau"][-1] - g_final))
    )
    return SimulationResult(
        scenario=scenario,
        logs=logs,
        transitions=transitions,
        metrics=metrics,
        stats=_stats(simulator, wall, sim.duration),
    )
