"""Set-up checks: what :func:`lwr_safety.simulate` verifies before the first step.

Each check refuses a set-up that cannot give a meaningful run with a
:class:`~lwr_safety.scenario.ScenarioError` naming the field, or warns
(``RuntimeWarning``) about one that runs but not as the user probably
meant:

- :func:`check_reach`: the line's ends within the arm's reach (error);
- :func:`check_obstacle_clearance`: no obstacle touching or inside the arm
  or its base at q0, by SceneGraph's signed distance, whatever the contact
  model (error);
- :func:`free_motion_path`, :func:`check_path`: the free-motion path solved
  kinematically, sample by sample: every pose reachable (error), no
  kinematic singularity on the way (error), the task orientation away from
  the roll-pitch-yaw singularity (warning), the effort limits above the
  gravity torques along the path (warning);
- :func:`check_point_stiffness`: a point stiffness that Drake's series
  combination with the arm's own stiffness reduces (warning, with the value
  used);
- :func:`check_integrator_stiffness`: gains whose loop is stiffer than an
  explicit integrator's stable step allows at ``simulator.max_step``
  (warning, with the integrator to use).
"""

from __future__ import annotations

import dataclasses as dc
import math
import warnings

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.tree import JacobianWrtVariable

from lwr_safety import dynamics
from lwr_safety.kinematics import (
    calc_task_kinematics,
    end_effector_frame,
    task_error,
)
from lwr_safety.scenario import Scenario, ScenarioError

REACH_MARGIN = 0.98
"""A line point farther from the shoulder than this fraction of the reach
is refused: there the arm is stretched, at its elbow singularity."""

STRETCHED_ELBOW = 0.05
"""|q_4| below this (rad): the arm is stretched (elbow singularity)."""

PATH_SAMPLE_PERIOD = 0.01
"""Spacing of the samples of the desired path that are checked (s)."""

PATH_TOLERANCE = 1e-6
"""Largest task error (m, rad) at which a path sample counts as reached."""

PATH_ITERATIONS = 50
"""Gauss-Newton iterations allowed per path sample."""

CHARACTERISTIC_LENGTH = 0.4
"""Length (m) that scales the angular rows of the geometric Jacobian for its
singular values (about the LWR's link length): s_min is then in m/rad."""

SINGULAR_VALUE_FLOOR = 0.01
"""A path sample whose scaled Jacobian's smallest singular value is below
this (m/rad) is at a kinematic singularity. The shipped scenes stay above
0.12; a stretched elbow gives 0."""

RPY_COS_PITCH_WARNING = 0.1
"""|cos(pitch)| of the task orientation below this (pitch within about 5.7
degrees of +-90 degrees): the roll-pitch-yaw rates blow up."""

STIFFNESS_REDUCTION_WARNING = 0.01
"""Warn when Drake's series combination lowers the point stiffness by more
than this fraction."""

STEP_RATIO_WARNING = 10.0
"""Warn when the explicit integrator's stable step is this many times
smaller than ``simulator.max_step``."""

EXPLICIT_STABILITY_BOUND = {
    "runge_kutta3": 2.51,
    "bogacki_shampine3": 2.51,
    "runge_kutta5": 3.3,
}
"""|h lambda| on the negative real axis below which each explicit integrator
is stable (the stability polynomial of a 3-stage 3rd-order method,
1 + z + z^2/2 + z^3/6, and of Dormand-Prince 5(4)). The implicit ones
(radau, implicit Euler) have no such bound."""


def _shoulder_and_reach(arm_plant) -> tuple[np.ndarray, float]:
    """The shoulder (joint 2's origin, fixed in W) and the flange's reach (m).

    The reach is the shoulder-to-flange distance with every joint at zero
    (the arm stretched straight up): no flange point lies farther.
    """
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, np.zeros(arm_plant.num_positions()))
    shoulder = arm_plant.GetBodyByName("lwr_link_2").EvalPoseInWorld(context)
    flange = arm_plant.GetBodyByName("lwr_link_7").EvalPoseInWorld(context)
    p_shoulder = shoulder.translation()
    return p_shoulder, float(np.linalg.norm(flange.translation() - p_shoulder))


WRIST_LINK = "lwr_link_6"
"""The body whose origin is the wrist centre (joints 5-7's axes meet there)."""


def _wrist(arm_plant) -> tuple[float, np.ndarray]:
    """The shoulder-to-wrist reach (m) and the wrist centre in E, p_EW_E (m).

    The reach is the shoulder-to-wrist distance, arm stretched (q = 0); the
    wrist centre lies on joint 7's axis, so p_EW_E does not depend on q.
    """
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, np.zeros(arm_plant.num_positions()))
    p_shoulder = arm_plant.GetBodyByName("lwr_link_2").EvalPoseInWorld(context)
    X_WW6 = arm_plant.GetBodyByName(WRIST_LINK).EvalPoseInWorld(context)
    X_WE = end_effector_frame(arm_plant).CalcPoseInWorld(context)
    reach = float(np.linalg.norm(X_WW6.translation() - p_shoulder.translation()))
    return reach, X_WE.inverse() @ X_WW6.translation()


def check_reach(scenario: Scenario, parts) -> None:
    """Refuses a line that leaves the arm's reachable workspace.

    The distance from the fixed shoulder is largest at one end of a straight
    line, so checking both ends checks the whole line.

    Raises:
        ScenarioError: naming the end, its distance and the reach.
    """
    p_shoulder, reach = _shoulder_and_reach(parts.arm_plant)
    trajectory = parts.trajectory
    for which, point in (
        ("start", trajectory.start_position),
        ("end", trajectory.end_position),
    ):
        distance = float(np.linalg.norm(point - p_shoulder))
        if distance > REACH_MARGIN * reach and which == "start":
            if not scenario.trajectory.start:
                raise ScenarioError(
                    "scenario field 'robot.q0': the start pose puts the flange "
                    f"{distance:.3f} m from the shoulder, at the arm's reach "
                    f"({reach:.3f} m): the arm is stretched (the elbow "
                    "singularity); bend the elbow (joint 4)"
                )
        if distance > REACH_MARGIN * reach:
            raise ScenarioError(
                f"scenario field 'trajectory.length': the line's {which} "
                f"{np.round(point, 3).tolist()} m is {distance:.3f} m from the "
                f"shoulder, beyond the arm's reach ({reach:.3f} m, stretched); "
                "shorten trajectory.length or move trajectory.start"
            )


def _body_name(inspector, plant, geometry_id) -> str:
    body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
    if body.index() == plant.world_body().index():
        return inspector.GetName(geometry_id)
    return body.name()


def check_obstacle_clearance(scenario: Scenario, parts, context) -> None:
    """Refuses an obstacle that touches, or lies inside, the arm at t = 0.

    Every collision geometry welded to the world (the sphere) is measured
    against every geometry of the arm, its base included, with SceneGraph's
    signed distance (``ComputeSignedDistancePairClosestPoints``, which
    ignores collision filters: the base, welded to the world, never touches
    the sphere in the dynamics). The contact model plays no part: a
    hydroelastic sphere overlapping a capsule is refused as a point one is.

    Raises:
        ScenarioError: naming the body, the overlap depth and what to change.
    """
    if not scenario.obstacle.enabled:
        return
    plant = parts.plant
    inspector = parts.scene_graph.model_inspector()
    query = plant.get_geometry_query_input_port().Eval(
        plant.GetMyContextFromRoot(context)
    )
    obstacles = plant.GetCollisionGeometriesForBody(plant.world_body())
    arm = [
        g
        for index in plant.GetBodyIndices(parts.arm_instance)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(index))
    ]
    worst = None
    for obstacle in obstacles:
        for link in arm:
            distance = query.ComputeSignedDistancePairClosestPoints(
                obstacle, link
            ).distance
            if distance <= 0.0 and (worst is None or distance < worst[0]):
                worst = (distance, obstacle, link)
    if worst is not None:
        distance, obstacle, link = worst
        raise ScenarioError(
            "scenario field 'obstacle.position': the "
            f"{_body_name(inspector, plant, obstacle)} overlaps "
            f"{_body_name(inspector, plant, link)} at t = 0 "
            f"({-distance * 1e3:.3g} mm deep); move it clear of the start "
            "pose, or change robot.q0"
        )


@dc.dataclass
class PathSamples:
    """The free-motion path solved kinematically (see :func:`free_motion_path`).

    Attributes:
        time: the sample times (s), (N,).
        q: the joint positions that put E on the desired pose (rad), (N, n).
        singular_value: the smallest singular value of E's geometric
            Jacobian, angular rows scaled by :data:`CHARACTERISTIC_LENGTH`
            (m/rad), (N,).
        failure: None if every sample was reached; else (time, task error
            norm, last q) of the first sample that was not, and the samples
            stop before it.
    """

    time: np.ndarray
    q: np.ndarray
    singular_value: np.ndarray
    failure: tuple | None = None


def free_motion_path(scenario: Scenario, parts) -> PathSamples:
    """Solves q(t) for the desired pose x_d(t), every :data:`PATH_SAMPLE_PERIOD`.

    From q0, each sample is reached by damped Gauss-Newton steps (the
    minimum-norm step, so the elbow's self-motion stays near the previous
    sample's) from the previous sample's solution: the kinematic image of
    the free motion, before any contact. Samples run from 0 to the end of
    the motion or of the run, whichever is first.
    """
    arm_plant = parts.arm_plant
    context = arm_plant.CreateDefaultContext()
    frame_E = end_effector_frame(arm_plant)
    frame_W = arm_plant.world_frame()
    trajectory = parts.trajectory
    end = min(scenario.simulator.duration, trajectory.end_time)
    times = np.append(np.arange(0.0, end, PATH_SAMPLE_PERIOD), end)
    q = np.asarray(scenario.robot.q0, dtype=float)
    qs, singular = [], []
    scale = np.concatenate(([CHARACTERISTIC_LENGTH] * 3, [1.0] * 3))
    for t in times:
        x_d = trajectory.desired(float(t))[0]
        for _ in range(PATH_ITERATIONS):
            arm_plant.SetPositions(context, q)
            kin = calc_task_kinematics(arm_plant, context, frame_E)
            e = task_error(x_d, kin.x)
            if np.max(np.abs(e)) < PATH_TOLERANCE or not np.all(np.isfinite(kin.J)):
                break
            J = kin.J
            step = J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(len(e)), e)
            q = q + min(1.0, 0.3 / max(np.max(np.abs(step)), 1e-300)) * step
        if not np.max(np.abs(e)) < PATH_TOLERANCE:
            return PathSamples(
                np.asarray(times[: len(qs)]),
                np.asarray(qs).reshape(-1, len(q)),
                np.asarray(singular),
                failure=(float(t), float(np.linalg.norm(e)), q.copy()),
            )
        J_V_WE = arm_plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame_E, np.zeros(3), frame_W, frame_W
        )
        sv = np.linalg.svd(scale[:, None] * J_V_WE, compute_uv=False)
        qs.append(q.copy())
        singular.append(float(sv[-1]))
    return PathSamples(np.asarray(times), np.asarray(qs), np.asarray(singular))


def _why(q, distance: float, reach: float) -> str:
    if abs(q[3]) < STRETCHED_ELBOW or distance > REACH_MARGIN * reach:
        return (
            f"the arm is stretched (joint 4 at {q[3]:.3g} rad; flange "
            f"{distance:.3f} m from the shoulder, reach {reach:.3f} m)"
        )
    return "the pose asks for more than the arm's joints can give there"


def check_path(scenario: Scenario, parts, path: PathSamples | None = None):
    """Checks the free-motion path kinematically (see :func:`free_motion_path`).

    Raises:
        ScenarioError: the first sample that the arm cannot reach, or that
            lies at a kinematic singularity, with its time (4 digits) and why.

    Warns:
        RuntimeWarning: the task orientation near the roll-pitch-yaw
            singularity; an effort limit below the gravity torque at a path
            sample (the first one, naming the joint and the time).

    Returns:
        The :class:`PathSamples` checked.
    """
    if path is None:
        path = free_motion_path(scenario, parts)
    p_shoulder, reach = _shoulder_and_reach(parts.arm_plant)
    context = parts.arm_plant.CreateDefaultContext()

    def flange_distance(q) -> float:
        parts.arm_plant.SetPositions(context, q)
        p = end_effector_frame(parts.arm_plant).CalcPoseInWorld(context)
        return float(np.linalg.norm(p.translation() - p_shoulder))

    if path.failure is not None:
        t, error, q = path.failure
        x_d = parts.trajectory.desired(t)[0]
        wrist_reach, p_EW_E = _wrist(parts.arm_plant)
        R_WE = RollPitchYaw(x_d[3:]).ToRotationMatrix().matrix()
        wrist = float(np.linalg.norm(x_d[:3] + R_WE @ p_EW_E - p_shoulder))
        why = (
            f"the desired pose puts the wrist centre {wrist:.3f} m from the "
            f"shoulder, beyond the arm's reach to it ({wrist_reach:.3f} m)"
            if wrist > REACH_MARGIN * wrist_reach
            else _why(q, flange_distance(q), reach)
        )
        raise ScenarioError(
            "scenario field 'trajectory.length': the free-motion path leaves "
            f"the reachable workspace at t = {t:.4g} s (the desired pose missed "
            f"by {error * 1e3:.3g} mm/mrad: {why}); "
            "shorten trajectory.length, or move trajectory.start or robot.q0"
        )
    singular = np.flatnonzero(path.singular_value < SINGULAR_VALUE_FLOOR)
    if singular.size:
        k = int(singular[0])
        q = path.q[k]
        raise ScenarioError(
            "scenario field 'trajectory.length': the free-motion path passes a "
            f"kinematic singularity at t = {path.time[k]:.4g} s (smallest "
            f"singular value of the Jacobian {path.singular_value[k]:.2g} m/rad, "
            f"below {SINGULAR_VALUE_FLOOR:g}: "
            f"{_why(q, flange_distance(q), reach)}); shorten trajectory.length, "
            "or move trajectory.start or robot.q0"
        )
    pitch = float(parts.trajectory.orientation[1])
    if abs(math.cos(pitch)) < RPY_COS_PITCH_WARNING:
        field = (
            "trajectory.orientation" if scenario.trajectory.orientation else "robot.q0"
        )
        warnings.warn(
            f"{field}: the task's pitch {pitch:.4g} rad is within "
            f"{math.degrees(math.asin(abs(math.cos(pitch)))):.2g} deg of the "
            "roll-pitch-yaw singularity (+-90 deg), where the orientation "
            "rows blow up; choose an orientation with |pitch| < 1 rad",
            RuntimeWarning,
            stacklevel=4,
        )
    check_gravity_along_path(scenario, parts, path)
    return path


def gravity_along_path(parts, path: PathSamples) -> np.ndarray:
    """g(q) at every path sample (Nm), (N, n), from the arm's own plant."""
    context = parts.arm_plant.CreateDefaultContext()
    out = []
    for q in path.q:
        parts.arm_plant.SetPositions(context, q)
        out.append(dynamics.gravity(parts.arm_plant, context))
    return np.asarray(out).reshape(len(path.q), -1)


def check_gravity_along_path(scenario: Scenario, parts, path: PathSamples) -> None:
    """Warns if gravity exceeds an effort limit at q0 or along the path.

    The first pose (q0, then the path's samples) where it does is named,
    with the joint and the time.
    """
    q0 = np.asarray(scenario.robot.q0, dtype=float)
    samples = PathSamples(
        np.concatenate(([0.0], path.time)),
        np.vstack([q0[None, :], path.q.reshape(-1, len(q0))]),
        np.zeros(len(path.time) + 1),
    )
    g = np.abs(gravity_along_path(parts, samples))
    limits = np.asarray(scenario.robot.effort_limits, dtype=float)
    weak = np.argwhere(g > limits)
    if weak.size:
        k, j = (int(v) for v in weak[0])
        where = (
            "at q0: the arm cannot hold its start pose"
            if k == 0
            else f"at t = {samples.time[k]:.4g} s of the free motion: the arm "
            "cannot hold that pose"
        )
        warnings.warn(
            f"robot.effort_limits: joint {j + 1}'s limit {limits[j]:.3g} Nm is "
            f"below the gravity torque ({g[k, j]:.3g} Nm) {where}",
            RuntimeWarning,
            stacklevel=5,
        )


def effective_point_stiffness(parts) -> float | None:
    """The point stiffness Drake applies between the sphere and the arm (N/m).

    Drake combines the two geometries' ``point_contact_stiffness`` in series,
    k = k_1 k_2 / (k_1 + k_2) (``GetCombinedPointContactStiffness`` in
    multibody/plant/contact_properties.cc); the arm's capsules have their
    own (models/lwr.urdf). The smallest over the arm's geometries; None
    without an obstacle, or when the arm's stiffness is not set.
    """
    plant = parts.plant
    inspector = parts.scene_graph.model_inspector()
    obstacles = plant.GetCollisionGeometriesForBody(plant.world_body())
    if not obstacles:
        return None

    def stiffness(geometry_id):
        props = inspector.GetProximityProperties(geometry_id)
        if props is None or not props.HasProperty(
            "material", "point_contact_stiffness"
        ):
            return None
        return float(props.GetProperty("material", "point_contact_stiffness"))

    k_sphere = stiffness(obstacles[0])
    arm = [
        stiffness(g)
        for index in plant.GetBodyIndices(parts.arm_instance)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(index))
    ]
    if k_sphere is None or not arm or any(k is None for k in arm):
        return None
    return min(k_sphere * k / (k_sphere + k) for k in arm)


def check_point_stiffness(scenario: Scenario, parts) -> None:
    """Warns when Drake's series combination lowers ``obstacle.point_stiffness``."""
    if not scenario.obstacle.enabled or scenario.obstacle.contact_model != "point":
        return
    k_eff = effective_point_stiffness(parts)
    k = scenario.obstacle.point_stiffness
    if k_eff is not None and k_eff < (1.0 - STIFFNESS_REDUCTION_WARNING) * k:
        k_arm = k * k_eff / (k - k_eff)
        warnings.warn(
            f"obstacle.point_stiffness: {k:.3g} N/m acts in series with the "
            f"arm's own point stiffness ({k_arm:.3g} N/m), so Drake applies "
            f"{k_eff:.4g} N/m ({k_eff / k:.3g} of it); stay well below "
            f"{k_arm:.3g} N/m for the stiffness to be the sphere's",
            RuntimeWarning,
            stacklevel=4,
        )


def loop_rates(scenario: Scenario, parts) -> list[tuple[float, str]]:
    """The fastest rates (1/s) of the closed loop's continuous dynamics.

    (rate, what) for: the continuous observer (its residual is a first-order
    filter with pole -K_I), the continuous Cartesian loop (e'' + K_D e' +
    K_P e = 0 per task row), and the abort's joint damping (the largest
    eigenvalue of M(q0)^-1 K_V, when the supervisor can abort).
    """
    rates = []
    if scenario.observer.period == 0.0:
        K_I = np.asarray(scenario.observer.K_I)
        rates.append((float(np.max(K_I)), f"observer.K_I = {np.max(K_I):.3g} 1/s"))
    if scenario.controller.period == 0.0:
        for k, (kp, kd) in enumerate(
            zip(scenario.controller.K_P, scenario.controller.K_D, strict=True)
        ):
            disc = kd * kd - 4.0 * kp
            rate = (kd + math.sqrt(disc)) / 2.0 if disc > 0 else math.sqrt(kp)
            rates.append(
                (rate, f"controller.K_P, K_D = {kp:.3g}, {kd:.3g} (task row {k + 1})")
            )
        if scenario.supervisor.r_abort is not None:
            context = parts.arm_plant.CreateDefaultContext()
            parts.arm_plant.SetPositions(context, np.asarray(scenario.robot.q0))
            L = np.linalg.cholesky(dynamics.mass_matrix(parts.arm_plant, context))
            L_inv = np.linalg.inv(L)
            K_V = np.diag(scenario.controller.K_V)
            rate = float(np.max(np.linalg.eigvalsh(L_inv @ K_V @ L_inv.T)))
            rates.append((rate, "the abort's damping controller.K_V on M(q0)"))
    return rates


def check_integrator_stiffness(scenario: Scenario, parts) -> None:
    """Warns when an explicit integrator cannot take ``max_step`` stably.

    An explicit method is stable only for |h lambda| below its bound
    (:data:`EXPLICIT_STABILITY_BOUND`): the error control then shrinks the
    step to about bound / lambda, whatever the accuracy, and a run takes
    duration * lambda / bound steps.
    """
    sim = scenario.simulator
    bound = EXPLICIT_STABILITY_BOUND.get(sim.integrator)
    if bound is None:
        return
    rates = loop_rates(scenario, parts)
    if not rates:
        return
    rate, what = max(rates)
    h_stable = bound / rate
    if h_stable * STEP_RATIO_WARNING < sim.max_step:
        steps = sim.duration / h_stable
        warnings.warn(
            f"simulator.integrator: {sim.integrator} is explicit and the loop "
            f"is stiff ({what}: a rate of {rate:.3g} 1/s): its stable step is "
            f"about {h_stable:.2g} s, "
            f"{sim.max_step / h_stable:.3g}x below simulator.max_step "
            f"({sim.max_step:g} s), so the run takes about {steps:.2g} steps; "
            "use simulator.integrator=radau3 (or implicit_euler), or lower the "
            "gain",
            RuntimeWarning,
            stacklevel=4,
        )


def check_setup(scenario: Scenario, parts, context) -> PathSamples:
    """Every set-up check, in order (see the module's docstring).

    Args:
        scenario: the validated scenario.
        parts: the :class:`~lwr_safety.diagram.DiagramParts` of its diagram.
        context: the diagram's root context, at the initial state.

    Returns:
        The free-motion path that was checked.
    """
    check_reach(scenario, parts)
    check_obstacle_clearance(scenario, parts, context)
    path = check_path(scenario, parts)
    check_point_stiffness(scenario, parts)
    check_integrator_stiffness(scenario, parts)
    return path
