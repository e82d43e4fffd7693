"""Task kinematics: x = f(q), the analytical Jacobian and Jdot qdot.

The task coordinates are the paper's eq. (11), m = 6::

    x = (p_WE_W, rpy_WE)

- ``p_WE_W`` (m): the position of the end-effector frame E in the world
  frame W. For the LWR, E is the frame of the link ``lwr_link_7`` (the
  flange; its origin lies on the axis of joint 7, 0.078 m past the wrist;
  no tool offset), :func:`end_effector_frame`; every function takes another
  frame of another arm as ``frame_E``.
- ``rpy_WE`` (rad): the orientation of E in W as Drake's roll-pitch-yaw
  angles (:class:`pydrake.math.RollPitchYaw`): R_WE = R_z(yaw) R_y(pitch)
  R_x(roll), i.e. extrinsic rotations about the world x, y, z axes in that
  order. Drake returns roll and yaw in [-pi, pi] and pitch in
  [-pi/2, pi/2].

The angle set is singular at pitch = +-pi/2, i.e. whenever E's x axis is
vertical (R_WE[2, 0] = -sin(pitch) = -+1): there the angle rates cannot be
recovered from the angular velocity and the analytical Jacobian blows up.
Within 0.46 degrees of it Drake's RollPitchYaw refuses the angle rates
("gimbal-lock"); there the orientation rows of J and Jdot qdot are NaN while
the position rows stay valid, so the position-only task of the RELAXED mode
and the joint-space laws carry on, and the controller refuses the full task
with a clear error rather than use huge numbers. Keep the task orientation
well away from it: |pitch| < 1 rad (E's x axis at least about 30 degrees
from the vertical) is comfortable. The LWR with its
flange pointing down (E's z axis along -z_W, the orientation of the default
q0) has pitch near 0 and roll near +-pi: that is far from the singularity,
but roll sits at the wrap, so x jumps by 2 pi there; :func:`task_error`
wraps the angle errors into [-pi, pi), so the error and the controller are
continuous across it (the analytical Jacobian and Jdot qdot are smooth).

The analytical Jacobian, eq. (11): xdot = J(q) qdot with::

    J = [ Jv_WE_W          ]   (translational Jacobian of E's origin)
        [ N(rpy) Jw_WE_W   ]   (rpydot = N(rpy) w_WE_W)

and Jdot qdot = (Jdot_v qdot, rpyddot evaluated with qddot = 0).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import Context

from lwr_safety.plant import END_EFFECTOR_LINK

TASK_SIZE = 6
"""m: three position coordinates, then three Euler angles."""

POSITION_TASK = slice(0, 3)
"""The rows of x that are the position of E (the relaxed task, m_r = 3)."""

ORIENTATION_TASK = slice(3, 6)
"""The rows of x that are the roll-pitch-yaw angles of E."""

EULER_ANGLES = "roll-pitch-yaw (Drake RollPitchYaw: R = Rz(yaw) Ry(pitch) Rx(roll))"
"""The Euler angle set of the task orientation."""

_ORIGIN = np.zeros(3)


def end_effector_frame(plant: MultibodyPlant) -> Frame:
    """The task frame E: the body frame of ``lwr_link_7``."""
    return plant.GetBodyByName(END_EFFECTOR_LINK).body_frame()


def wrap_angle(angle):
    """Wraps angles (rad) into [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def task_error(x_d, x) -> np.ndarray:
    """The task error e = x_d - x, the angle rows wrapped into [-pi, pi).

    Args:
        x_d: desired task coordinates, 6 values (or only the first 3 for the
            position-only task).
        x: actual task coordinates, same length.

    Returns:
        e: x_d - x, with the Euler-angle rows (3..5) wrapped, so that two
        angles that differ by 2 pi give a zero error.
    """
    e = np.subtract(x_d, x, dtype=float)
    if e.shape[0] > 3:
        e[ORIENTATION_TASK] = wrap_angle(e[ORIENTATION_TASK])
    return e


def rpy_rate_matrix(rpy) -> np.ndarray:
    """N(rpy), 3 x 3, with rpydot = N(rpy) w_WE_W.

    Raises:
        RuntimeError: at the representation singularity pitch = +-pi/2
            (from Drake).
    """
    rpy = RollPitchYaw(np.asarray(rpy, dtype=float))
    return np.column_stack(
        [rpy.CalcRpyDtFromAngularVelocityInParent(e) for e in np.eye(3)]
    )


@dc.dataclass
class TaskKinematics:
    """Everything the controller needs from the task kinematics, one pass.

    Attributes:
        x: task coordinates (p_WE_W in m, rpy in rad), 6 values.
        J: analytical Jacobian, 6 x n.
        Jdot_qdot: Jdot(q, qdot) qdot, 6 values (m/s^2, rad/s^2).
        xdot: J qdot, 6 values.
    """

    x: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray
    xdot: np.ndarray


_ANALYTIC_COS_PITCH = 0.02
"""Above this |cos(pitch)| the angle rates use the closed forms of
:func:`_rpy_rates`; below it (within about 1.1 degrees of the singularity),
Drake's RollPitchYaw routines, which refuse |cos(pitch)| < 0.008."""


def _rpy_rates(pitch, yaw, w, alpha):
    """N(rpy) and rpyddot = N alpha + Ndot w, Drake's formulas in closed form.

    The same as RollPitchYaw.CalcRpyDtFromAngularVelocityInParent (column by
    column) and CalcRpyDDtFromRpyDtAndAngularAccelInParent; w and alpha are
    E's angular velocity and acceleration in W, as sequences of 3 floats.

    Returns:
        N as a 3 x 3 array, rpyddot as a list of 3 floats.
    """
    sp, cp = math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    cy_cp, sy_cp, tp = cy / cp, sy / cp, sp / cp
    N = np.array([[cy_cp, sy_cp, 0.0], [-sy, cy, 0.0], [tp * cy, tp * sy, 1.0]])
    wx, wy, wz = w
    ax, ay, az = alpha
    r_dt = cy_cp * wx + sy_cp * wy
    p_dt = -sy * wx + cy * wy
    y_dt = sp * r_dt + wz
    r_ddt = cy_cp * ax + sy_cp * ay + (p_dt * y_dt + r_dt * sp * p_dt) / cp
    p_ddt = -sy * ax + cy * ay - cp * r_dt * y_dt
    y_ddt = sp * r_ddt + cp * p_dt * r_dt + az
    return N, [r_ddt, p_ddt, y_ddt]


def calc_task_kinematics(
    plant: MultibodyPlant, context: Context, frame_E: Frame | None = None
) -> TaskKinematics:
    """Computes x, J, Jdot qdot and xdot at the state held in ``context``.

    Args:
        plant: the arm-only plant.
        context: a context of ``plant`` whose state has been set.
        frame_E: the task frame; None for :func:`end_effector_frame`.
    """
    if frame_E is None:
        frame_E = end_effector_frame(plant)
    frame_W = plant.world_frame()
    X_WE = frame_E.CalcPoseInWorld(context)
    # Rows 0-2 angular, 3-5 translational.
    J_V_WE = plant.CalcJacobianSpatialVelocity(
        context, JacobianWrtVariable.kV, frame_E, _ORIGIN, frame_W, frame_W
    )
    # With qddot = 0 the spatial acceleration of E is the bias term.
    A_bias = plant.CalcBiasSpatialAcceleration(
        context, JacobianWrtVariable.kV, frame_E, _ORIGIN, frame_W, frame_W
    )
    return task_kinematics_from_frame(
        X_WE.translation(),
        RollPitchYaw(X_WE.rotation()),
        J_V_WE,
        A_bias.rotational(),
        A_bias.translational(),
        plant.GetVelocities(context),
    )


def task_kinematics_from_frame(
    p_WE_W, rpy: RollPitchYaw, J_V_WE, alpha_bias, a_bias, qdot
) -> TaskKinematics:
    """x, J, Jdot qdot and xdot from the task frame's pose and velocity terms.

    Args:
        p_WE_W: E's position in W (m), 3 values.
        rpy: E's orientation in W.
        J_V_WE: E's geometric Jacobian about Eo in W, 6 x n, angular rows
            first (Drake's JacobianWrtVariable.kV).
        alpha_bias: E's bias angular acceleration in W (rad/s^2), 3 values.
        a_bias: the bias acceleration of Eo in W (m/s^2), 3 values.
        qdot: the joint velocities, n values.
    """
    rpy_vector = rpy.vector()
    x = np.concatenate((p_WE_W, rpy_vector))
    _, pitch, yaw = rpy_vector.tolist()
    Jw = J_V_WE[:3]
    w = Jw @ qdot
    if abs(math.cos(pitch)) > _ANALYTIC_COS_PITCH:
        N, rpyddot = _rpy_rates(pitch, yaw, w.tolist(), alpha_bias.tolist())
    else:
        # Near the representation singularity: Drake's own routines decide
        # (they refuse within 0.46 degrees of it).
        try:
            N = np.column_stack(
                [rpy.CalcRpyDtFromAngularVelocityInParent(e) for e in np.eye(3)]
            )
            rpyddot = rpy.CalcRpyDDtFromRpyDtAndAngularAccelInParent(N @ w, alpha_bias)
        except RuntimeError:
            # At the representation singularity (pitch = +-pi/2) the angle
            # rates do not exist: the orientation rows are NaN. The position
            # rows stay valid, so a position-only task (or a joint-space law)
            # carries on; a controller that needs the orientation rows must
            # refuse them.
            N = np.full((3, 3), np.nan)
            rpyddot = np.full(3, np.nan)
    J = np.concatenate((J_V_WE[3:], N @ Jw))
    Jdot_qdot = np.concatenate((a_bias, rpyddot))
    return TaskKinematics(x=x, J=J, Jdot_qdot=Jdot_qdot, xdot=J @ qdot)


def task_pose(
    plant: MultibodyPlant, context: Context, frame_E: Frame | None = None
) -> np.ndarray:
    """The task coordinates x = f(q): p_WE_W (m), then roll, pitch, yaw (rad).

    ``frame_E``: the task frame; None for :func:`end_effector_frame`.
    """
    if frame_E is None:
        frame_E = end_effector_frame(plant)
    X_WE = frame_E.CalcPoseInWorld(context)
    return np.concatenate([X_WE.translation(), RollPitchYaw(X_WE.rotation()).vector()])


def analytical_jacobian(
    plant: MultibodyPlant, context: Context, frame_E: Frame | None = None
) -> np.ndarray:
    """J(q), 6 x n: xdot = J qdot (eq. 11), angle rows N(rpy) Jw.

    ``frame_E``: the task frame; None for :func:`end_effector_frame`.
    """
    return calc_task_kinematics(plant, context, frame_E).J


def jdot_qdot(
    plant: MultibodyPlant, context: Context, frame_E: Frame | None = None
) -> np.ndarray:
    """Jdot(q, qdot) qdot, 6 values: xddot - J qddot (eq. 11).

    ``frame_E``: the task frame; None for :func:`end_effector_frame`.
    """
    return calc_task_kinematics(plant, context, frame_E).Jdot_qdot


def solve_task_pose(
    plant: MultibodyPlant,
    x_target,
    q_guess,
    *,
    tolerance: float = 1e-10,
    max_iterations: int = 200,
    frame_E: Frame | None = None,
) -> np.ndarray:
    """Joint positions q with f(q) = x_target, near q_guess (a helper for setup).

    Damped Gauss-Newton on the task error with the minimum-norm step, so the
    solution stays near ``q_guess`` in the self-motion direction. Joint
    limits are not enforced.

    Args:
        plant: the arm-only plant.
        x_target: the task coordinates to reach, 6 values.
        q_guess: the starting joint positions, n values.
        tolerance: largest task error accepted (m and rad).
        max_iterations: iteration cap.
        frame_E: the task frame; None for :func:`end_effector_frame`.

    Raises:
        RuntimeError: no convergence (unreachable target).
    """
    context = plant.CreateDefaultContext()
    q = np.array(q_guess, dtype=float)
    for _ in range(max_iterations):
        plant.SetPositions(context, q)
        kin = calc_task_kinematics(plant, context, frame_E)
        e = task_error(x_target, kin.x)
        if np.max(np.abs(e)) < tolerance:
            return q
        J = kin.J
        step = J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(TASK_SIZE), e)
        scale = min(1.0, 0.3 / max(np.max(np.abs(step)), 1e-300))
        q = q + scale * step
    raise RuntimeError(
        f"solve_task_pose: no convergence to x_target = {np.asarray(x_target)} "
        f"from q_guess = {np.asarray(q_guess)} (last error {e})"
    )


__all__ = [
    "EULER_ANGLES",
    "ORIENTATION_TASK",
    "POSITION_TASK",
    "TASK_SIZE",
    "TaskKinematics",
    "analytical_jacobian",
    "calc_task_kinematics",
    "end_effector_frame",
    "jdot_qdot",
    "rpy_rate_matrix",
    "solve_task_pose",
    "task_error",
    "task_kinematics_from_frame",
    "task_pose",
    "wrap_angle",
]
