"""build_diagram: the whole closed loop of the paper as one Drake Diagram.

::

    CartesianTrajectory --x_d, xd_d, xdd_d--> TaskSpaceController --actuation--> plant
                                                ^ residual  ^ mode                  |
                          MomentumObserver -----+--> CollisionSupervisor            |
                          ^ state, actuation                                        |
                          +------------------------- state (q, qdot) <--------------+

The plant (arm + sphere) is simulated; the observer, the controller and the
contact monitor get their own arm-only plant (the robot does not know where
the sphere is). Loggers sample every signal at the scenario's logging period.

Real-robot conditions, each off by default (the diagram is then the one
above): with ``sensing`` options a JointSensing block between the plant's
state and the controller, the observer (and a dynamic threshold) makes them
all see the same measured state; with torque noise or delay an
ActuatorModel between the controller's hold and the plant applies a torque
other than the commanded one, which the observer keeps integrating (as on
the real robot); ``model_error`` puts a payload and JointFriction in the
simulated plant and the errors on the inertias in the robot's model
(:mod:`lwr_safety.model_error`); ``supervisor.threshold: dynamic`` adds a
DynamicThreshold feeding the supervisor's ``threshold`` input.

With ``controller.period`` > 0 the controller is sampled: Drake
ZeroOrderHolds between its ``actuation`` (and ``actuation_unsaturated``)
and the plant (and the loggers) latch the torque computed at each sample
instant t_k and hold it until t_k + period. At t_k the supervisor's
(unrestricted) update runs before the holds' and the observer's (discrete)
updates, so the held torque uses the mode decided at t_k from r_k. A sampled
observer (``observer.period`` = ``controller.period``; the scenario allows no
other sampled observer) then reads the controller's torque at t_k, clamped at
the effort limits as the plant clamps it: the torque the plant applies over
the coming period (the plant's net actuation still holds the previous one).
"""

import dataclasses as dc
import functools

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    LogVectorOutput,
    Saturation,
    VectorLogSink,
    ZeroOrderHold,
)

from lwr_safety.kinematics import task_pose
from lwr_safety.model_error import friction_coefficients, model_friction, robot_model
from lwr_safety.plant import add_scene_plant, make_arm_plant
from lwr_safety.scenario import Scenario, as_scenario, sensing_needs_samples
from lwr_safety.systems.actuator_model import ActuatorModel
from lwr_safety.systems.cartesian_trajectory import CartesianTrajectory
from lwr_safety.systems.collision_supervisor import CollisionSupervisor
from lwr_safety.systems.contact_estimator import ContactEstimator, collision_shapes
from lwr_safety.systems.contact_monitor import ContactMonitor
from lwr_safety.systems.dynamic_threshold import DynamicThreshold
from lwr_safety.systems.joint_friction import JointFriction, friction_torque
from lwr_safety.systems.joint_sensing import JointSensing, velocity_error_bounds
from lwr_safety.systems.momentum_observer import MomentumObserver
from lwr_safety.systems.task_space_controller import TaskSpaceController


@dc.dataclass
class DiagramParts:
    """Handles to the systems inside the diagram built by :func:`build_diagram`.

    Attributes:
        plant: the simulated plant (arm + sphere).
        scene_graph: its SceneGraph.
        arm_instance: the arm's model instance in ``plant``.
        arm_plant: the arm-only model used by the robot's own systems.
        trajectory, observer, controller, supervisor, monitor: the blocks.
        estimator: the ContactEstimator, or None with
            ``estimator.enabled = false``.
        loggers: the VectorLogSinks, by log name (see :data:`LOGGED`).
        meshcat: the Meshcat instance, when visualization was asked for.
        holds: with a sampled controller, the ZeroOrderHolds of its
            ``actuation`` and ``actuation_unsaturated`` outputs, by output
            name; empty otherwise.
        sensing: the JointSensing block, when the scenario measures the
            state with error; None otherwise.
        actuator: the ActuatorModel, with torque noise or delay; else None.
        friction: the plant's JointFriction, with ``model_error.friction``.
        threshold: the DynamicThreshold, with ``supervisor.threshold:
            dynamic``; else None.
    """

    plant: MultibodyPlant
    scene_graph: object
    arm_instance: object
    arm_plant: MultibodyPlant
    trajectory: CartesianTrajectory
    observer: MomentumObserver
    controller: TaskSpaceController
    supervisor: CollisionSupervisor
    monitor: ContactMonitor
    loggers: dict[str, VectorLogSink]
    meshcat: object = None
    holds: dict[str, ZeroOrderHold] = dc.field(default_factory=dict)
    estimator: ContactEstimator | None = None
    sensing: JointSensing | None = None
    actuator: ActuatorModel | None = None
    friction: JointFriction | None = None
    threshold: DynamicThreshold | None = None


def initial_task_pose(arm_plant: MultibodyPlant, q0) -> np.ndarray:
    """The task coordinates x = f(q0) (m, rad) at the initial configuration."""
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, np.asarray(q0, dtype=float))
    return task_pose(arm_plant, context)


def check_meshcat(meshcat, caller: str) -> None:
    """Raises TypeError naming ``caller`` unless ``meshcat`` is None or a Meshcat."""
    if meshcat is not None:
        from pydrake.geometry import Meshcat

        if not isinstance(meshcat, Meshcat):
            raise TypeError(
                f"{caller}: meshcat must be None or a pydrake.geometry.Meshcat, "
                f"got {meshcat!r}"
            )


def build_diagram(scenario: Scenario, meshcat=None) -> tuple[Diagram, DiagramParts]:
    """Builds the closed loop of the scenario.

    Args:
        scenario: a :class:`lwr_safety.scenario.Scenario` (validated here), a
            shipped scenario's name or a path to a YAML file.
        meshcat: a ``pydrake.geometry.Meshcat`` to draw the arm, the sphere
            and the contact forces in; None for no visualization.

    Returns:
        (diagram, parts). Set the initial state with
        :func:`lwr_safety.simulation.set_initial_state`.

    Raises:
        ScenarioError: an invalid scenario (naming the field).
        TypeError: ``meshcat`` is not a Meshcat.
    """
    scenario = as_scenario(scenario)
    check_meshcat(meshcat, "build_diagram")
    builder = DiagramBuilder()
    plant, scene_graph, arm = add_scene_plant(builder, scenario)
    arm_plant = make_arm_plant(*robot_model(scenario))
    n = arm_plant.num_velocities()
    model_error = scenario.model_error

    x_start = initial_task_pose(arm_plant, scenario.robot.q0)
    backend = scenario.simulator.backend
    backend = None if backend == "auto" else backend
    trajectory = builder.AddNamedSystem(
        "trajectory", CartesianTrajectory(scenario.trajectory, x_start)
    )
    observer_friction = None
    if scenario.observer.friction:
        viscous, coulomb = model_friction(scenario)
        observer_friction = functools.partial(
            friction_torque,
            viscous=viscous,
            coulomb=coulomb,
            velocity=model_error.friction_velocity,
        )
    observer = builder.AddNamedSystem(
        "observer",
        MomentumObserver(
            arm_plant,
            np.asarray(scenario.observer.K_I),
            backend=backend,
            period=scenario.observer.period,
            friction=observer_friction,
        ),
    )
    controller = builder.AddNamedSystem(
        "controller",
        TaskSpaceController(
            arm_plant,
            scenario.controller,
            effort_limits=np.asarray(scenario.robot.effort_limits),
            backend=backend,
        ),
    )
    supervisor = builder.AddNamedSystem(
        "supervisor", CollisionSupervisor(scenario.supervisor, num_joints=n)
    )
    monitor = builder.AddNamedSystem(
        "contact_monitor",
        ContactMonitor(plant, scene_graph.model_inspector(), arm_plant),
    )

    estimator = None
    if scenario.estimator.enabled:
        config = scenario.estimator
        estimator = builder.AddNamedSystem(
            "contact_estimator",
            ContactEstimator(
                arm_plant,
                collision_shapes(plant, scene_graph.model_inspector()),
                threshold=config.threshold,
                period=config.period,
                friction=config.friction,
                spacing=config.spacing,
                observer_gain=(
                    np.asarray(scenario.observer.K_I)
                    if config.lag_compensation
                    else None
                ),
                lag_window=config.lag_window,
                backend=backend,
                threshold_input=config.dynamic_threshold,
            ),
        )

    state = plant.get_state_output_port(arm)
    # What the robot measures: the controller, the observer and the dynamic
    # threshold read the same measured state.
    measured = state
    sensing_config = scenario.sensing
    sensing = None
    if sensing_config.encoder_resolution > 0 or sensing_needs_samples(sensing_config):
        sensing = builder.AddNamedSystem(
            "joint_sensing",
            JointSensing(
                n,
                scenario.controller.period or scenario.supervisor.period,
                encoder_resolution=sensing_config.encoder_resolution,
                velocity=sensing_config.velocity,
                velocity_noise=sensing_config.velocity_noise,
                velocity_cutoff=sensing_config.velocity_cutoff,
                seed=sensing_config.seed,
            ),
        )
        builder.Connect(state, sensing.get_input_port())
        measured = sensing.GetOutputPort("measured_state")
    friction = None
    if model_error.friction:
        viscous, coulomb = friction_coefficients(model_error, with_error=True)
        friction = builder.AddNamedSystem(
            "joint_friction",
            JointFriction(viscous, coulomb, model_error.friction_velocity),
        )
        builder.Connect(state, friction.get_input_port())
        builder.Connect(
            friction.get_output_port(),
            plant.get_applied_generalized_force_input_port(),
        )
    actuation = controller.GetOutputPort("actuation")
    actuation_unsaturated = controller.GetOutputPort("actuation_unsaturated")
    residual = observer.GetOutputPort("residual")
    # The observer reads the torque the plant actually applies (the plant
    # clamps its input at the effort limits too), so the residual stays right
    # even with controller.saturate = false.
    applied = plant.get_net_actuation_output_port(arm)
    holds = {}
    period = scenario.controller.period
    if period > 0:
        for name, port in (
            ("actuation", actuation),
            ("actuation_unsaturated", actuation_unsaturated),
        ):
            hold = builder.AddNamedSystem(f"{name}_hold", ZeroOrderHold(period, n))
            builder.Connect(port, hold.get_input_port())
            holds[name] = hold
        if scenario.observer.period > 0:
            # The plant's net actuation still holds the previous sample's
            # torque at t_k: the observer takes the new one, clamped as the
            # plant clamps it.
            limits = np.asarray(scenario.robot.effort_limits, dtype=float)
            clamp = builder.AddNamedSystem(
                "applied_actuation", Saturation(-limits, limits)
            )
            # With observer.torque_delay, the hold's output before it moves
            # on at t_k: the previous sample's torque, which late actuators
            # apply over the coming period.
            commanded = (
                holds["actuation"].get_output_port()
                if scenario.observer.torque_delay
                else actuation
            )
            builder.Connect(commanded, clamp.get_input_port())
            applied = clamp.get_output_port()
        actuation = holds["actuation"].get_output_port()
        actuation_unsaturated = holds["actuation_unsaturated"].get_output_port()
    for port_name in ("x_desired", "xdot_desired", "xddot_desired"):
        builder.Connect(
            trajectory.GetOutputPort(port_name), controller.GetInputPort(port_name)
        )
    builder.Connect(measured, controller.GetInputPort("state"))
    builder.Connect(measured, observer.GetInputPort("state"))
    builder.Connect(state, monitor.GetInputPort("state"))
    actuator = None
    if any(v > 0 for v in sensing_config.torque_noise) or sensing_config.torque_delay:
        # Between the hold and the plant: the observer keeps the commanded
        # torque (``applied`` above), as the real robot's does.
        actuator = builder.AddNamedSystem(
            "actuator_model",
            ActuatorModel(
                n,
                scenario.controller.period,
                torque_noise=sensing_config.torque_noise,
                delay=sensing_config.torque_delay,
                seed=sensing_config.seed,
            ),
        )
        builder.Connect(actuation, actuator.get_input_port())
        builder.Connect(actuator.get_output_port(), plant.get_actuation_input_port(arm))
    else:
        builder.Connect(actuation, plant.get_actuation_input_port(arm))
    builder.Connect(applied, observer.GetInputPort("actuation"))
    builder.Connect(residual, controller.GetInputPort("residual"))
    if estimator is not None:
        # The estimator reads what the robot measures, as the observer does.
        builder.Connect(measured, estimator.GetInputPort("state"))
        builder.Connect(residual, estimator.GetInputPort("residual"))
    threshold = None
    compared = residual  # what the supervisor compares with its thresholds
    sup_config = scenario.supervisor
    if sup_config.threshold == "dynamic":
        # The measured velocity's lag and error, for the late velocity's terms.
        velocity_lag, velocity_error = velocity_error_bounds(
            sensing_config, scenario.controller.period or sup_config.period
        )
        threshold = builder.AddNamedSystem(
            "dynamic_threshold",
            DynamicThreshold(
                sup_config.r_low,
                sup_config.threshold_velocity_gain,
                sup_config.threshold_torque_gain,
                scenario.observer.K_I,
                sup_config.period,
                acceleration_gain=sup_config.threshold_acceleration_gain,
                reversal_gain=sup_config.threshold_reversal_gain,
                reversal_velocity=scenario.model_error.friction_velocity,
                lag_gain=sup_config.threshold_lag_gain,
                velocity_lag=velocity_lag,
                velocity_error=velocity_error,
                momentum_lag_gain=sup_config.threshold_momentum_lag_gain,
                velocity_cutoff=(
                    sensing_config.velocity_cutoff
                    if sensing_config.velocity == "differentiated"
                    else None
                ),
                momentum_lag_compensation=sup_config.momentum_lag_compensation,
                residual_cutoff=sup_config.residual_cutoff,
            ),
        )
        builder.Connect(measured, threshold.GetInputPort("state"))
        builder.Connect(applied, threshold.GetInputPort("actuation"))
        builder.Connect(
            observer.GetOutputPort("inertial_torque"),
            threshold.GetInputPort("inertial_torque"),
        )
        builder.Connect(
            threshold.GetOutputPort("threshold"), supervisor.GetInputPort("threshold")
        )
        if threshold.shapes_residual:
            # The supervisor compares the compensated or low-passed residual;
            # the controller and the estimator keep the observer's.
            builder.Connect(residual, threshold.GetInputPort("residual"))
            compared = threshold.GetOutputPort("detection_residual")
        if estimator is not None and scenario.estimator.dynamic_threshold:
            builder.Connect(
                threshold.GetOutputPort("threshold"),
                estimator.GetInputPort("threshold"),
            )
    builder.Connect(compared, supervisor.GetInputPort("residual"))
    builder.Connect(supervisor.GetOutputPort("mode"), controller.GetInputPort("mode"))
    builder.Connect(
        plant.get_contact_results_output_port(),
        monitor.GetInputPort("contact_results"),
    )

    period = scenario.simulator.logging_period
    sources = {
        "state": state,
        "tau": actuation,
        "tau_unsaturated": actuation_unsaturated,
        "residual": residual,
        "tau_contact": plant.get_generalized_contact_forces_output_port(arm),
        "contact_force": monitor.get_contact_force_output_port(),
        "contact_force_links": monitor.get_contact_force_links_output_port(),
        "contact_speed": monitor.get_contact_speed_output_port(),
        "contact_approach_speed": monitor.get_contact_approach_speed_output_port(),
        "contact_point": monitor.get_contact_point_output_port(),
        "contact_force_vector": monitor.get_contact_force_vector_output_port(),
        "x": controller.GetOutputPort("x"),
        "x_desired": trajectory.GetOutputPort("x_desired"),
        "task_error_rate": controller.GetOutputPort("task_error_rate"),
        "mode": supervisor.GetOutputPort("mode"),
        "collision_index": supervisor.GetOutputPort("collision_index"),
        "residual_max": supervisor.GetOutputPort("residual_max"),
    }
    if estimator is not None:
        for name in ("contact_link", "contact_point", "contact_force", "ambiguous"):
            sources[f"estimate_{name}"] = estimator.GetOutputPort(name)
    # Logged only when they differ from the signals above.
    if sensing is not None:
        sources["measured_state"] = measured
    if actuator is not None:
        sources["tau_applied"] = actuator.get_output_port()
    if threshold is not None:
        sources["threshold"] = threshold.GetOutputPort("threshold")
        if threshold.shapes_residual:
            sources["detection_residual"] = threshold.GetOutputPort(
                "detection_residual"
            )
    loggers = {}
    for name, port in sources.items():
        logger = LogVectorOutput(port, builder, period)
        logger.set_name(f"log_{name}")
        loggers[name] = logger

    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
        from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams

        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(publish_period=period * 10),
        )
        ContactVisualizer.AddToBuilder(
            builder,
            plant,
            meshcat,
            ContactVisualizerParams(
                publish_period=period * 10, newtons_per_meter=200.0
            ),
        )
        if estimator is not None:
            from lwr_safety.systems.contact_estimate_visualizer import (
                ContactEstimateVisualizer,
            )

            drawing = builder.AddNamedSystem(
                "contact_estimate_visualizer",
                ContactEstimateVisualizer(
                    meshcat, publish_period=period * 10, newtons_per_meter=200.0
                ),
            )
            for name in ("contact_point", "contact_force", "ambiguous"):
                builder.Connect(
                    estimator.GetOutputPort(name), drawing.GetInputPort(name)
                )

    diagram = builder.Build()
    diagram.set_name(f"lwr_safety_{scenario.name}")
    parts = DiagramParts(
        plant=plant,
        scene_graph=scene_graph,
        arm_instance=arm,
        arm_plant=arm_plant,
        trajectory=trajectory,
        observer=observer,
        controller=controller,
        supervisor=supervisor,
        monitor=monitor,
        loggers=loggers,
        meshcat=meshcat,
        holds=holds,
        estimator=estimator,
        sensing=sensing,
        actuator=actuator,
        friction=friction,
        threshold=threshold,
    )
    return diagram, parts
