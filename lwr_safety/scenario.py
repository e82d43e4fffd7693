"""Scenario dataclasses: everything one experiment needs, loaded from YAML.

A scenario is a tree of dataclasses read with Drake's ``yaml_load_typed``. A
named scenario (``no_relaxation``, ``orientation_relaxation``, ``task_abort``,
``reflex``, ...) is a YAML file shipped in ``lwr_safety/scenarios``; a path to
any YAML file works too. A YAML file only needs the fields it changes: the
others keep the defaults below, which are the paper's values (De Luca and
Ferrajoli, IROS 2008, Sect. VI) wherever the paper gives one.

Every field is in SI units (m, rad, s, N, Nm, kg m^2, Pa); the comment beside
it says which. Validation (:func:`validate_scenario`) refuses a bad scenario
with a :class:`ScenarioError` naming the field, the value and what is allowed.
"""

import dataclasses as dc
import math
import os
import types
import typing
from importlib import resources
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_data, yaml_load_typed

NUM_JOINTS = 7
"""The LWR has 7 revolute joints."""

PAPER_EFFORT_LIMITS = [200.0, 200.0, 100.0, 100.0, 100.0, 40.0, 40.0]
"""The paper's maximum joint torques (Nm), Sect. VI."""


REFLECTED_INERTIA = [3.184, 3.281, 2.01, 1.92, 0.776, 0.391, 0.399]
"""The LWR's reflected actuator inertias, link side (kg m^2): Jubien,
Gautier and Janot (2014) for joints 3-7; joints 1 and 2 derived from their
grouped base parameters ZZ1R and ZZ2R and this model's links (the
derivation is in models/README.md)."""


def _vec(*values):
    return dc.field(default_factory=lambda: [float(v) for v in values])


@dc.dataclass
class RobotConfig:
    """The arm: initial state and model options."""

    # Initial joint positions (rad), 7 values. The default is the test-1
    # scene found by the seeded search lwr_safety.scene_search (the commands
    # are in the README): it fixes the line's start, its constant orientation
    # and the elbow's self-motion.
    q0: list[float] = _vec(
        1.500648554575898,
        1.1280712652249842,
        -1.4398560737144588,
        -1.5747846265420082,
        -1.3546139722603545,
        -1.0919066159290782,
        0.254682054508624,
    )
    # Initial joint velocities (rad/s), 7 values.
    v0: list[float] = _vec(0, 0, 0, 0, 0, 0, 0)
    # Reflected actuator (rotor) inertia on each joint, link side (kg m^2),
    # 7 values. Added to the diagonal of M(q) for both the simulated arm and
    # the controller's model, as the paper's M(q) includes them. The default
    # is the LWR's as identified by Jubien, Gautier and Janot (2014), joints
    # 1 and 2 derived from their grouped parameters (models/README.md).
    # Zero = the link-side rigid-body model alone.
    reflected_inertia: list[float] = _vec(*REFLECTED_INERTIA)
    # Actuator torque limits (Nm), 7 values: the commanded torque is
    # saturated at these. The paper's maximum torques by default.
    effort_limits: list[float] = dc.field(
        default_factory=lambda: list(PAPER_EFFORT_LIMITS)
    )


@dc.dataclass
class ObstacleConfig:
    """The elastic sphere, fixed in the world and unknown to the controller."""

    # Whether the sphere is in the scene at all.
    enabled: bool = True
    # Centre of the sphere in the world frame, p_WS (m), 3 values. The default
    # is the test-1 scene of lwr_safety.scene_search: above the line, beside
    # the elbow's path (see the README).
    position: list[float] = _vec(
        -0.23048602239543345, -0.30159053991351636, 0.5725655040332411
    )
    # Sphere radius (m). The paper: 8 cm diameter.
    radius: float = 0.04
    # Contact model of the sphere: "point" (Drake's penalty point contact,
    # linear in penetration with `point_stiffness`: the paper's "uniform
    # stiffness") or "hydroelastic" (a compliant hydroelastic sphere against
    # the arm's rigid geometry; its force grows like d^2, so its secant
    # stiffness varies by +-44 % over 10-60 N: see models/README.md).
    contact_model: str = "point"
    # Hydroelastic modulus of the compliant sphere (Pa); see models/README.md
    # for the calibration against the paper's 1e4 N/m.
    hydroelastic_modulus: float = 1.6e6
    # Resolution hint of the sphere's pressure-field mesh (m).
    mesh_resolution_hint: float = 0.005
    # Penalty stiffness of the point contact model (N/m); the paper's sphere.
    point_stiffness: float = 1.0e4
    # Hunt-Crossley dissipation of the contact (s/m); 0 = purely elastic.
    hunt_crossley_dissipation: float = 0.0
    # Coulomb friction coefficient of the sphere (dimensionless); 0 = the
    # paper's radially elastic sphere, which pushes along its normal only.
    friction: float = 0.0


@dc.dataclass
class TrajectoryConfig:
    """The Cartesian reference: a straight line, constant orientation."""

    # Start point of the line in the world frame (m), 3 values; an empty list
    # means the end-effector position at the initial configuration q0.
    start: list[float] = dc.field(default_factory=list)
    # Direction of the line in the world frame (unit vector after
    # normalisation), 3 values. The paper's line is horizontal; the default
    # is the test-1 scene of lwr_safety.scene_search.
    direction: list[float] = _vec(-0.04852620963471837, 0.9988219095406785, 0.0)
    # Path length L (m). The paper: 0.89 m.
    length: float = 0.89
    # Motion time T (s). The paper: 0.9 s.
    duration: float = 0.9
    # Rest before the motion starts (s). The paper: 0.1 s.
    rest_before: float = 0.1
    # Rest after the motion ends (s). The paper: 0.1 s.
    rest_after: float = 0.1
    # Fraction of each acceleration (and deceleration) phase spent ramping
    # the acceleration up or down (dimensionless, in (0, 0.5]): 0.5 gives a
    # triangular acceleration, smaller values a flatter trapezoid.
    ramp_fraction: float = 0.25
    # Constant orientation, as the task's Euler angles (rad), 3 values; an
    # empty list means the end-effector orientation at q0.
    orientation: list[float] = dc.field(default_factory=list)


@dc.dataclass
class ObserverConfig:
    """The momentum residual observer, eq. (7)."""

    # Observer gain K_I (1/s), 7 values. The paper: 100.
    K_I: list[float] = _vec(*[100.0] * NUM_JOINTS)
    # Sampling period of the observer (s): 0 = the continuous-state observer
    # (the paper's); > 0 = the discrete-time residual updated at this period,
    # e.g. 1e-3 for the real LWR's 1 kHz (see MomentumObserver). It must
    # then equal controller.period, as the observer integrates the torque
    # held over each period.
    period: float = 0.0
    # Whether f of eq. (7) includes the joint friction model (viscous and
    # Coulomb, Jubien et al.'s values times model_error.friction_scale):
    # the observer then cancels the friction it knows of.
    friction: bool = False


@dc.dataclass
class ControllerConfig:
    """The task-space controller, eqs. (20), (21), (24), (26)."""

    # Cartesian stiffness K_P (1/s^2), 6 values (x, y, z, then the three Euler
    # angles). The paper: 170.
    K_P: list[float] = _vec(*[170.0] * 6)
    # Cartesian damping K_D (1/s), 6 values. The paper: 20.
    K_D: list[float] = _vec(*[20.0] * 6)
    # Null-space joint damping K_V0 (Nm s/rad), 7 values, eq. (24).
    K_V0: list[float] = _vec(25, 20, 15, 10, 7.5, 6.5, 5)
    # Null-space reflex gain K_R0 (dimensionless), 7 values, eq. (24).
    K_R0: list[float] = _vec(*[50.0] * NUM_JOINTS)
    # Abort reflex gain K_R (dimensionless), 7 values, eq. (26). The paper:
    # 150. Also the gain of the reflex baseline, eq. (9).
    K_R: list[float] = _vec(*[150.0] * NUM_JOINTS)
    # Abort joint damping K_V (Nm s/rad), 7 values, eq. (26). The paper:
    # 2 K_V0.
    K_V: list[float] = _vec(50, 40, 30, 20, 15, 13, 10)
    # Damping of the task-space inverse near singularities (dimensionless):
    # the floor on the eigenvalues of the Jacobi-scaled J M^-1 J^T, relative
    # to its largest; see TaskSpaceController.
    singularity_damping: float = 1.0e-6
    # Whether the commanded torque is clipped at the robot's effort limits.
    saturate: bool = True
    # Sampling period of the controller (s): 0 = continuous (the paper's);
    # > 0 = a zero-order hold, e.g. 1e-3 for the real LWR's 1 kHz: the torque
    # is computed from the state sampled every period and held until the next.
    period: float = 0.0


@dc.dataclass
class SupervisorConfig:
    """The collision supervisor, eqs. (23), (25), (26)."""

    # Reaction strategy: "redundancy" (the paper's method: reflex in the null
    # space, relaxation, abort) or "reflex" (the baseline of eq. (9): on the
    # first detection abandon the task for tau = g + K_R r).
    strategy: str = "redundancy"
    # Update period of the discrete supervisor (s).
    period: float = 1.0e-3
    # Detection thresholds r_low (Nm), 7 values, eq. (23). The paper: 1 % of
    # the maximum torques.
    r_low: list[float] = _vec(2, 2, 1, 1, 1, 0.4, 0.4)
    # Relaxation threshold r_relax (Nm), eq. (25); null = never relax.
    r_relax: float | None = None
    # Abort threshold r_abort (Nm), eq. (26); null = never abort.
    r_abort: float | None = None
    # Hold time (s): the supervisor returns from REACTING or RELAXED to a
    # lower level only after the residual has stayed below that level's
    # threshold for this long. 0 = return at once.
    hold_time: float = 0.0
    # Detection threshold: "fixed" (r_low, the paper's) or "dynamic" (r_low
    # plus a bound on the residual's model error that grows with the motion:
    # r_thr,i = r_low,i + F[k_v,i |qd_i| + k_a,i |qdd_i| + k_tau,i |tau_i|],
    # F the observer's filter K_I / (s + K_I); see DynamicThreshold).
    threshold: str = "fixed"
    # Dynamic threshold: gain on the measured joint speed |qd_i| (Nm s/rad),
    # 7 values.
    threshold_velocity_gain: list[float] = _vec(*[0.0] * NUM_JOINTS)
    # Dynamic threshold: gain on the measured joint acceleration |qdd_i|
    # (kg m^2), 7 values: inertia errors, above all the reflected inertias'.
    threshold_acceleration_gain: list[float] = _vec(*[0.0] * NUM_JOINTS)
    # Dynamic threshold: gain on the commanded torque |tau_i|
    # (dimensionless), 7 values: the residual's share of tau that model
    # error leaves, e.g. 0.1 for +-10 % masses and inertias.
    threshold_torque_gain: list[float] = _vec(*[0.0] * NUM_JOINTS)
    # Whether the controller reacts. False = detect only: the supervisor
    # records its modes (transitions, CD) but its mode output stays NOMINAL,
    # so that the motion, and the residual, are those of the free task (what
    # a detection campaign measures).
    react: bool = True


ENCODER_RESOLUTION_MOTOR_SIDE = 2.0 * math.pi / (2**14 * 160)
"""Assumed link-side resolution of the LWR's motor position sensor (rad):
2^14 counts per motor turn (an assumption; DLR does not publish the count)
through the 160:1 gear, 2.4e-6 rad."""

ENCODER_RESOLUTION_LINK_SIDE = math.radians(0.01)
"""Resolution of the DLR LWR's link-side absolute position sensor (rad):
0.01 deg, as DLR's description of the arm's sensors gives it."""


@dc.dataclass
class SensingConfig:
    """What the robot measures and the torque its motors apply.

    Every option is off by default (the paper's perfect measurements). The
    controller and the observer both see the measured state; the observer
    integrates the commanded torque, as on the real robot. Noise and delay
    need the sampled loop (controller.period = observer.period > 0).
    """

    # Seed of the measurement and actuator noise (integer >= 0): the same
    # seed gives the same noise, sample by sample.
    seed: int = 0
    # Encoder resolution (rad): measured positions are rounded to multiples
    # of it; 0 = exact. The LWR's motor sensor through its gear: about
    # 2.4e-6 rad (ENCODER_RESOLUTION_MOTOR_SIDE, assumed); its link-side
    # sensor: 1.75e-4 rad (0.01 deg).
    encoder_resolution: float = 0.0
    # Measured velocity: "true" (the plant's, plus velocity_noise) or
    # "differentiated" (backward difference of the measured positions at
    # each sample, through a first-order low-pass at velocity_cutoff).
    velocity: str = "true"
    # Standard deviation of the white noise added to the true velocity
    # (rad/s), with velocity "true"; one draw per sample.
    velocity_noise: float = 0.0
    # Cut-off frequency of the differentiated velocity's low-pass (Hz).
    velocity_cutoff: float = 100.0
    # Standard deviation of the white noise on the torque the motors apply
    # (Nm), 7 values; one draw per sample. The observer does not see it.
    torque_noise: list[float] = _vec(*[0.0] * NUM_JOINTS)
    # Whether the motors apply the torque one sample late (the commanded
    # torque of t_k acts over [t_k+1, t_k+2)).
    torque_delay: bool = False


JUBIEN_COULOMB = [11.9, 11.5, 8.98, 8.35, 8.31, 4.72, 6.04]
"""The LWR's Coulomb friction F_S per joint (Nm), as identified by Jubien,
Gautier and Janot (2014); taken link side (see ModelErrorConfig)."""

JUBIEN_VISCOUS = [14.4, 15.3, 6.55, 11.0, 4.29, 2.26, 1.6]
"""The LWR's viscous friction F_V per joint (Nm s/rad), Jubien, Gautier and
Janot (2014); taken link side (see ModelErrorConfig)."""


@dc.dataclass
class ModelErrorConfig:
    """What the robot's model gets wrong, seeded. Off by default.

    The payload and the friction are in the simulated plant only (the robot
    does not know of them); the errors on the links and the reflected
    inertias are in the robot's model (controller and observer), so that the
    simulated arm, its contact geometry and the scene stay the same.

    Friction: Jubien et al.'s F_S and F_V are used as link-side torques. As
    motor-side values they would be 160x larger at the joint (1,900 Nm of
    Coulomb friction on joint 1, ten times the arm's torque limits), which
    no arm that moves could have; they are the joint-space coefficients of
    the same identified model whose reflected inertias this project uses
    link side.
    """

    # Seed of the random errors (integer >= 0).
    seed: int = 0
    # Payload at the flange (kg), in the simulated plant only; 0 = none.
    payload_mass: float = 0.0
    # The payload's centre of mass in the flange frame E, p_EP (m), 3 values.
    payload_com: list[float] = _vec(0, 0, 0)
    # Error on every link's mass and rotational inertia in the robot's model
    # (fraction): each is scaled by 1 + u, u uniform in [-x, x], drawn per
    # link and per quantity. 0.1 = +-10 %.
    inertia: float = 0.0
    # Error on the reflected actuator inertias in the robot's model
    # (fraction): each joint's scaled by 1 + u, u uniform in [-x, x].
    reflected_inertia: float = 0.0
    # Whether the simulated plant has joint friction, viscous and Coulomb:
    # tau_f,i = -(F_V,i qd_i + F_S,i tanh(qd_i / friction_velocity)).
    friction: bool = False
    # The plant's (and observer.friction's) friction as a multiple of
    # Jubien et al.'s coefficients (dimensionless).
    friction_scale: float = 1.0
    # Error of the friction the plant has against the model of it
    # (fraction): each joint's F_S and F_V in the plant are scaled by 1 + u,
    # u uniform in [-x, x]; observer.friction keeps the unscaled model.
    friction_error: float = 0.0
    # Smoothing speed of the Coulomb term (rad/s): tanh(qd / friction_velocity)
    # replaces sign(qd), so that the error-controlled integrator copes.
    friction_velocity: float = 0.01


@dc.dataclass
class EstimatorConfig:
    """The contact estimator (lwr_safety.systems.ContactEstimator)."""

    # Whether the diagram holds the estimator (its logs are absent without it).
    enabled: bool = True
    # Update period (s): one estimate per period while the residual is above
    # threshold. The default is the logging period.
    period: float = 1.0e-3
    # Per-joint thresholds of |r_j| (Nm), 7 values: the estimator runs when
    # one is exceeded; the last joint above threshold bounds the contact link
    # from below. The default is the supervisor's r_low.
    threshold: list[float] = _vec(2, 2, 1, 1, 1, 0.4, 0.4)
    # Friction coefficient of the cone the estimated force must lie in
    # (dimensionless); 0 = a normal push only (the paper's sphere).
    friction: float = 0.0
    # Spacing of the candidate contact points on the links' surfaces (m).
    spacing: float = 0.01
    # Whether to undo the observer's first-order lag (eq. (8), with
    # observer.K_I) before the fit: the fitted torque is the external torque
    # over the last period rather than the lagging residual.
    lag_compensation: bool = True


@dc.dataclass
class SimulatorConfig:
    """Integration and logging."""

    # Simulated time (s). The paper: 0.1 + 0.9 + 0.1 s.
    duration: float = 1.1
    # Drake integrator scheme, error-controlled: "runge_kutta3",
    # "runge_kutta5", "bogacki_shampine3", "radau1", "radau3",
    # "implicit_euler" or "velocity_implicit_euler".
    integrator: str = "runge_kutta3"
    # Target accuracy of the error-controlled integrator (dimensionless).
    accuracy: float = 1.0e-4
    # Largest step the integrator may take (s). It also stops exactly at
    # every sample time (supervisor, loggers, a sampled controller or
    # observer), where the held torque may jump.
    max_step: float = 1.0e-3
    # Period of the evenly sampled logs (s).
    logging_period: float = 1.0e-3
    # How the observer and the controller compute their dynamics: "compiled"
    # (one compiled call per state), "drake" (Drake's queries through
    # pydrake), or "auto" (compiled when the kernel was built). Same values.
    backend: str = "auto"
    # No-progress watchdog (s of wall time): a run whose simulated time has
    # not advanced by 1 ms (or one logging_period, if shorter) for this long
    # stops with an error that gives the time reached and the step size,
    # keeping the partial result. 0 = off.
    watchdog: float = 60.0


@dc.dataclass
class Scenario:
    """One experiment: robot, obstacle, task, observer, controller, ..."""

    # Short name of the scenario (free text, used in file names and plots).
    name: str = "default"
    # One line saying what the scenario shows.
    description: str = ""
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    obstacle: ObstacleConfig = dc.field(default_factory=ObstacleConfig)
    trajectory: TrajectoryConfig = dc.field(default_factory=TrajectoryConfig)
    observer: ObserverConfig = dc.field(default_factory=ObserverConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    supervisor: SupervisorConfig = dc.field(default_factory=SupervisorConfig)
    estimator: EstimatorConfig = dc.field(default_factory=EstimatorConfig)
    simulator: SimulatorConfig = dc.field(default_factory=SimulatorConfig)
    sensing: SensingConfig = dc.field(default_factory=SensingConfig)
    model_error: ModelErrorConfig = dc.field(default_factory=ModelErrorConfig)


class ScenarioError(ValueError):
    """A scenario that cannot be run: the message names the field."""


# Lengths of the vector fields, by dotted name.
_LENGTHS = {
    "robot.q0": NUM_JOINTS,
    "robot.v0": NUM_JOINTS,
    "robot.reflected_inertia": NUM_JOINTS,
    "robot.effort_limits": NUM_JOINTS,
    "obstacle.position": 3,
    "trajectory.start": (0, 3),
    "trajectory.direction": 3,
    "trajectory.orientation": (0, 3),
    "observer.K_I": NUM_JOINTS,
    "controller.K_P": 6,
    "controller.K_D": 6,
    "controller.K_V0": NUM_JOINTS,
    "controller.K_R0": NUM_JOINTS,
    "controller.K_R": NUM_JOINTS,
    "controller.K_V": NUM_JOINTS,
    "supervisor.r_low": NUM_JOINTS,
    "estimator.threshold": NUM_JOINTS,
    "supervisor.threshold_velocity_gain": NUM_JOINTS,
    "supervisor.threshold_torque_gain": NUM_JOINTS,
    "supervisor.threshold_acceleration_gain": NUM_JOINTS,
    "sensing.torque_noise": NUM_JOINTS,
    "model_error.payload_com": 3,
}
# Fields that must be > 0 (every element for vectors).
_POSITIVE = {
    "observer.K_I",
    "controller.K_P",
    "controller.K_D",
    "controller.K_V0",
    "controller.K_V",
    "robot.effort_limits",
    "supervisor.r_low",
    "supervisor.period",
    "obstacle.radius",
    "obstacle.hydroelastic_modulus",
    "obstacle.mesh_resolution_hint",
    "obstacle.point_stiffness",
    "trajectory.duration",
    "simulator.duration",
    "simulator.accuracy",
    "simulator.max_step",
    "simulator.logging_period",
    "supervisor.r_relax",
    "supervisor.r_abort",
    "estimator.period",
    "estimator.threshold",
    "estimator.spacing",
    "sensing.velocity_cutoff",
    "model_error.friction_velocity",
}
# Fields that must be >= 0.
_NONNEGATIVE = {
    "controller.K_R0",
    "controller.K_R",
    "controller.singularity_damping",
    "robot.reflected_inertia",
    "obstacle.hunt_crossley_dissipation",
    "obstacle.friction",
    "trajectory.length",
    "trajectory.rest_before",
    "trajectory.rest_after",
    "supervisor.hold_time",
    "observer.period",
    "controller.period",
    "estimator.friction",
    "supervisor.threshold_velocity_gain",
    "supervisor.threshold_torque_gain",
    "supervisor.threshold_acceleration_gain",
    "sensing.seed",
    "sensing.encoder_resolution",
    "sensing.velocity_noise",
    "sensing.torque_noise",
    "model_error.seed",
    "model_error.payload_mass",
    "model_error.inertia",
    "model_error.reflected_inertia",
    "model_error.friction_scale",
    "model_error.friction_error",
    "simulator.watchdog",
}
_CHOICES = {
    "obstacle.contact_model": ("hydroelastic", "point"),
    "supervisor.strategy": ("redundancy", "reflex"),
    "supervisor.threshold": ("dynamic", "fixed"),
    "sensing.velocity": ("differentiated", "true"),
    "simulator.backend": ("auto", "compiled", "drake"),
    "simulator.integrator": (
        "runge_kutta3",
        "runge_kutta5",
        "bogacki_shampine3",
        "radau1",
        "radau3",
        "implicit_euler",
        "velocity_implicit_euler",
    ),
}


def _type_name(tp) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if typing.get_origin(tp) is list:
        return "a list of numbers"
    if dc.is_dataclass(tp):
        return "a mapping of fields"
    return str(tp)


def _check_raw(schema, data, prefix: str) -> None:
    """Checks raw YAML data against a dataclass schema, naming the field."""
    if not isinstance(data, dict):
        raise ScenarioError(
            f"scenario field '{prefix or '<top>'}': expected a mapping of "
            f"fields, got {data!r}"
        )
    hints = typing.get_type_hints(schema)
    known = {f.name for f in dc.fields(schema)}
    for key, value in data.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if key not in known:
            raise ScenarioError(
                f"scenario field '{name}' is unknown; allowed here: "
                f"{', '.join(sorted(known))}"
            )
        _check_value(hints[key], value, name)


def _is_number(value) -> bool:
    """Whether ``value`` is a YAML number.

    YAML 1.1 reads ``1e-5`` (no dot) as text, which Drake's loader then
    converts: such text counts as a number too.
    """
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return False
        return True
    return False


def _check_value(tp, value, name: str) -> None:
    optional = False
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        tp = args[0]
    if value is None:
        if optional:
            return
        raise ScenarioError(
            f"scenario field '{name}': null is not allowed; expected {_type_name(tp)}"
        )
    if dc.is_dataclass(tp):
        _check_raw(tp, value, name)
    elif typing.get_origin(tp) is list:
        ok = isinstance(value, list) and all(_is_number(v) for v in value)
        if not ok:
            raise ScenarioError(
                f"scenario field '{name}': expected a list of numbers, got {value!r}"
            )
    elif tp is float:
        if not _is_number(value):
            raise ScenarioError(
                f"scenario field '{name}': expected a number, got {value!r}"
            )
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(
                f"scenario field '{name}': expected an integer, got {value!r}"
            )
    elif tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(
                f"scenario field '{name}': expected true or false, got {value!r}"
            )
    elif tp is str:
        if not isinstance(value, str):
            raise ScenarioError(
                f"scenario field '{name}': expected a string, got {value!r}"
            )


def _get(scenario: Scenario, dotted: str):
    obj = scenario
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _finite_list(value) -> bool:
    return all(math.isfinite(v) for v in value)


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_python_types(obj, schema, prefix: str) -> None:
    """Checks (and normalises) the types of a scenario built in Python.

    YAML input is checked before it is parsed (:func:`_check_raw`); a
    scenario edited in Python may hold a numpy array, a tuple, a bare number
    or a string where the schema says otherwise. Vectors given as tuples or
    numpy arrays are turned into lists of floats in place.
    """
    hints = typing.get_type_hints(schema)
    for field in dc.fields(schema):
        name = f"{prefix}.{field.name}" if prefix else field.name
        value = getattr(obj, field.name)
        tp = hints[field.name]
        optional = False
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            optional, tp = True, args[0]
        if value is None and optional:
            continue
        if dc.is_dataclass(tp):
            if not isinstance(value, tp):
                raise ScenarioError(
                    f"scenario field '{name}': expected a {tp.__name__}, got {value!r}"
                )
            _check_python_types(value, tp, name)
        elif typing.get_origin(tp) is list:
            if isinstance(value, (tuple, np.ndarray)):
                value = list(np.asarray(value).reshape(-1))
            if not isinstance(value, list) or not all(_is_real(v) for v in value):
                raise ScenarioError(
                    f"scenario field '{name}': expected a list of numbers, got "
                    f"{value!r}"
                )
            setattr(obj, field.name, [float(v) for v in value])
        elif tp is float:
            if not _is_real(value):
                raise ScenarioError(
                    f"scenario field '{name}': expected a number, got {value!r}"
                )
        elif tp is int:
            if isinstance(value, (bool, np.bool_)) or not isinstance(
                value, (int, np.integer)
            ):
                raise ScenarioError(
                    f"scenario field '{name}': expected an integer, got {value!r}"
                )
            setattr(obj, field.name, int(value))
        elif tp is bool:
            if not isinstance(value, (bool, np.bool_)):
                raise ScenarioError(
                    f"scenario field '{name}': expected true or false, got {value!r}"
                )
        elif tp is str and not isinstance(value, str):
            raise ScenarioError(
                f"scenario field '{name}': expected a string, got {value!r}"
            )


def validate_scenario(scenario: Scenario) -> Scenario:
    """Checks a scenario's lengths, signs, choices and threshold order.

    Args:
        scenario: the scenario to check.

    Returns:
        The same scenario, when it is valid.

    Raises:
        ScenarioError: naming the first bad field, its value and what is
            allowed.
    """
    _check_python_types(scenario, Scenario, "")
    for name, length in _LENGTHS.items():
        value = _get(scenario, name)
        allowed = length if isinstance(length, tuple) else (length,)
        if len(value) not in allowed:
            want = " or ".join(str(n) for n in allowed)
            raise ScenarioError(
                f"scenario field '{name}': expected {want} values, got "
                f"{len(value)} ({value})"
            )
        if not _finite_list(value):
            raise ScenarioError(
                f"scenario field '{name}': every value must be finite, got {value}"
            )
    for name in sorted(_POSITIVE | _NONNEGATIVE):
        value = _get(scenario, name)
        if value is None:
            continue
        values = value if isinstance(value, list) else [value]
        strict = name in _POSITIVE
        bad = [
            v for v in values if not math.isfinite(v) or (v <= 0 if strict else v < 0)
        ]
        if bad:
            rule = "> 0" if strict else ">= 0"
            raise ScenarioError(
                f"scenario field '{name}': every value must be {rule} and "
                f"finite, got {value}"
            )
    for name, choices in _CHOICES.items():
        value = _get(scenario, name)
        if value not in choices:
            raise ScenarioError(
                f"scenario field '{name}': {value!r} is not one of {', '.join(choices)}"
            )
    traj = scenario.trajectory
    if not 0.0 < traj.ramp_fraction <= 0.5:
        raise ScenarioError(
            "scenario field 'trajectory.ramp_fraction': must be in (0, 0.5], "
            f"got {traj.ramp_fraction}"
        )
    if math.hypot(*traj.direction) < 1e-9:
        raise ScenarioError(
            "scenario field 'trajectory.direction': must be a nonzero vector, "
            f"got {traj.direction}"
        )
    sup = scenario.supervisor
    if sup.r_relax is not None and sup.r_relax <= max(sup.r_low):
        raise ScenarioError(
            f"scenario field 'supervisor.r_relax': must exceed every r_low "
            f"(max {max(sup.r_low)} Nm), got {sup.r_relax}"
        )
    if sup.r_abort is not None:
        floor = sup.r_relax if sup.r_relax is not None else max(sup.r_low)
        which = "r_relax" if sup.r_relax is not None else "every r_low"
        if sup.r_abort <= floor:
            raise ScenarioError(
                f"scenario field 'supervisor.r_abort': must exceed {which} "
                f"({floor} Nm), got {sup.r_abort}"
            )
    sim = scenario.simulator
    if sup.period > sim.duration:
        raise ScenarioError(
            "scenario field 'supervisor.period': must not exceed "
            f"simulator.duration ({sim.duration} s), got {sup.period}"
        )
    for name in ("controller.period", "observer.period"):
        if _get(scenario, name) > sim.duration:
            raise ScenarioError(
                f"scenario field '{name}': must not exceed simulator.duration "
                f"({sim.duration} s), got {_get(scenario, name)}"
            )
    sampled = (scenario.controller.period, scenario.observer.period)
    if sampled[1] > 0 and sampled[0] != sampled[1]:
        # The discrete observer integrates the torque of each period as held
        # at its start: a continuous controller's is not.
        raise ScenarioError(
            "scenario field 'observer.period': must be 0 or equal "
            f"controller.period ({sampled[0]} s), the discrete observer needing "
            f"the torque held over its period; got {sampled[1]}"
        )
    _check_sensing(scenario)
    if sim.logging_period > sim.duration:
        raise ScenarioError(
            "scenario field 'simulator.logging_period': must not exceed "
            f"simulator.duration ({sim.duration} s), got {sim.logging_period}"
        )
    return scenario


def sensing_needs_samples(sensing: SensingConfig) -> bool:
    """Whether the sensing options need the sampled loop (noise, delay, differences)."""
    return (
        sensing.velocity == "differentiated"
        or sensing.velocity_noise > 0
        or any(v > 0 for v in sensing.torque_noise)
        or sensing.torque_delay
    )


def _check_sensing(scenario: Scenario) -> None:
    """Noise, delays and differentiated velocities exist at the samples only."""
    sensing = scenario.sensing
    if not sensing_needs_samples(sensing):
        return
    periods = (scenario.controller.period, scenario.observer.period)
    if periods[0] > 0 and periods[1] == periods[0]:
        return
    name = (
        "sensing.velocity"
        if sensing.velocity == "differentiated"
        else "sensing.velocity_noise"
        if sensing.velocity_noise > 0
        else "sensing.torque_noise"
        if any(v > 0 for v in sensing.torque_noise)
        else "sensing.torque_delay"
    )
    raise ScenarioError(
        f"scenario field '{name}': needs the sampled loop, controller.period = "
        f"observer.period > 0 (e.g. 1e-3, the LWR's 1 kHz); got controller."
        f"period {periods[0]}, observer.period {periods[1]}"
    )


def scenario_dir() -> Path:
    """The folder of the named scenarios shipped in the package."""
    return Path(str(resources.files("lwr_safety") / "scenarios"))


def scenario_names() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def _parse(text: str, source: str, defaults: Scenario) -> Scenario:
    try:
        raw = yaml_load_data(data=text) if text.strip() else {}
    except Exception as e:  # noqa: BLE001 - Drake raises RuntimeError.
        raise ScenarioError(f"{source}: not valid YAML: {e}") from None
    if raw is None:
        raw = {}
    _check_raw(Scenario, raw, "")
    try:
        scenario = yaml_load_typed(
            schema=Scenario, data=text or "{}", defaults=defaults
        )
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(f"{source}: {e}") from None
    return scenario


def is_scenario_path(name_or_path) -> bool:
    """Whether ``name_or_path`` is taken as a path rather than a shipped name.

    A ``pathlib.Path`` (any ``os.PathLike``) is a path; text is a path when
    it contains a folder separator or ends in ``.yaml`` or ``.yml``. Any
    other text is a shipped scenario's name, whatever files the current
    folder holds: ``task_abort`` is the shipped scenario even beside a
    ``task_abort/`` result folder, and ``./task_abort.yaml`` is the file.
    """
    if isinstance(name_or_path, os.PathLike):
        return True
    text = str(name_or_path)
    separators = [os.sep] + ([os.altsep] if os.altsep else [])
    return any(s in text for s in separators) or text.endswith((".yaml", ".yml"))


def load_scenario(name_or_path: str | os.PathLike = "no_relaxation") -> Scenario:
    """Loads a shipped scenario by name, or a YAML file by path.

    A YAML file holds only the fields it changes; the others keep the
    defaults of the dataclasses (the paper's values). To vary a named
    scenario, copy its file (``lwr-safety list`` shows where they are) or
    use :func:`apply_overrides`.

    Names and paths never shadow each other (:func:`is_scenario_path`): a
    ``Path``, or text with a folder separator or ending in ``.yaml``/``.yml``,
    is a file; other text is a shipped name. To load a local file named
    like a shipped scenario, write it as a path (``./task_abort.yaml``).

    Args:
        name_or_path: a name from :func:`scenario_names`, or a path to a
            YAML file (text or ``os.PathLike``).

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: an argument that is neither text nor a path, an
            unknown name, a missing file, or an invalid field.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ScenarioError(
            "load_scenario: name_or_path must be a shipped scenario's name or "
            f"a path to a YAML file, got {name_or_path!r} "
            f"({type(name_or_path).__name__})"
        )
    if is_scenario_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "not found"
            raise ScenarioError(f"scenario file {what}: {path}")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            raise ScenarioError(
                f"scenario file {path}: cannot read: {reason}"
            ) from None
        source = str(path)
    else:
        name = str(name_or_path)
        candidate = scenario_dir() / f"{name}.yaml"
        if not name or not candidate.is_file():
            local = Path(name) if name else None
            hint = (
                f"; the file '{name}' here is read as a path when written ./{name}"
                if local is not None and local.is_file()
                else ""
            )
            raise ScenarioError(
                f"unknown scenario {name!r}; shipped scenarios: "
                f"{', '.join(scenario_names())} (or give a path to a .yaml "
                f"file){hint}"
            )
        text = candidate.read_text()
        source = f"scenario {name!r}"
    scenario = _parse(text, source, Scenario())
    try:
        return validate_scenario(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None


def as_scenario(scenario, argument: str = "scenario") -> Scenario:
    """``scenario`` as a validated :class:`Scenario`.

    Args:
        scenario: a :class:`Scenario` (validated, in place), a shipped
            scenario's name or a path to a YAML file (:func:`load_scenario`).
        argument: the argument's name, for the error message.

    Raises:
        ScenarioError: anything else (naming ``argument``, the value and
            what is allowed), or an invalid scenario.
    """
    if isinstance(scenario, Scenario):
        return validate_scenario(scenario)
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    raise ScenarioError(
        f"{argument} must be a Scenario, a shipped scenario's name or a path to "
        f"a YAML file, got {scenario!r} ({type(scenario).__name__})"
    )


def apply_overrides(scenario: Scenario, overrides: list[str]) -> Scenario:
    """Returns a copy of ``scenario`` with ``field=value`` overrides applied.

    Each override is a dotted field name and a YAML value, e.g.
    ``supervisor.r_relax=3`` or ``observer.K_I=[50,50,50,50,50,50,50]``.

    Raises:
        ScenarioError: a malformed override or an invalid resulting field.
    """
    result = yaml_load_typed(schema=Scenario, data="{}", defaults=scenario)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(
                f"override {item!r}: expected FIELD=VALUE, e.g. supervisor.r_relax=3"
            )
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ScenarioError(f"override {item!r}: empty field name")
        text = value.strip() or "null"
        for part in reversed(parts):
            text = f"{{{part}: {text}}}"
        result = _parse(text, f"override {item!r}", result)
    return validate_scenario(result)


def scenario_to_yaml(scenario: Scenario) -> str:
    """Serialises a scenario to YAML text that :func:`load_scenario` reads."""
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(scenario)
