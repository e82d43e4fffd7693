"""Task kinematics x = f(q), J, Jdot qdot: vs Pinocchio and finite differences."""

import numpy as np
import pinocchio as pin
import pytest
from pydrake.math import RollPitchYaw
from pydrake.multibody.tree import JacobianWrtVariable

from lwr_safety.kinematics import (
    analytical_jacobian,
    calc_task_kinematics,
    end_effector_frame,
    jdot_qdot,
    rpy_rate_matrix,
    solve_task_pose,
    task_error,
    task_pose,
    wrap_angle,
)
from lwr_safety.plant import END_EFFECTOR_LINK, arm_model_path, make_arm_plant
from lwr_safety.scenario import RobotConfig

pytestmark = pytest.mark.unit

Q0 = np.array(RobotConfig().q0)


@pytest.fixture(scope="module")
def arm():
    plant = make_arm_plant()
    return plant, plant.CreateDefaultContext()


@pytest.fixture(scope="module")
def pin_model():
    model = pin.buildModelFromUrdf(str(arm_model_path()))
    return model, model.createData(), model.getFrameId(END_EFFECTOR_LINK)


def _random_states(count, seed=7):
    """States around the working configuration, pitch far from +-pi/2."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield Q0 + rng.uniform(-0.7, 0.7, 7), rng.uniform(-1.5, 1.5, 7)


def _rpy_rate_to_w(rpy):
    """E(rpy): w = E rpydot for R = Rz(y) Ry(p) Rx(r), written out by hand."""
    _, p, y = rpy
    return np.array(
        [
            [np.cos(y) * np.cos(p), -np.sin(y), 0.0],
            [np.sin(y) * np.cos(p), np.cos(y), 0.0],
            [-np.sin(p), 0.0, 1.0],
        ]
    )


def _set(plant, context, q, v):
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)


def test_task_pose_matches_pinocchio(arm, pin_model):
    plant, context = arm
    model, data, fid = pin_model
    for q, v in _random_states(20):
        _set(plant, context, q, v)
        x = task_pose(plant, context)
        pin.framesForwardKinematics(model, data, q)
        X = data.oMf[fid]
        np.testing.assert_allclose(x[:3], X.translation, atol=1e-12)
        rpy_pin = pin.rpy.matrixToRpy(X.rotation)
        np.testing.assert_allclose(task_error(rpy_pin, x[3:]), 0.0, atol=1e-10)


def test_analytical_jacobian_matches_pinocchio(arm, pin_model):
    plant, context = arm
    model, data, fid = pin_model
    for q, v in _random_states(20):
        _set(plant, context, q, v)
        J = analytical_jacobian(plant, context)
        J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        rpy = task_pose(plant, context)[3:]
        np.testing.assert_allclose(J[:3], J6[:3], atol=1e-12)
        # Angle rows: E(rpy) J_rpy = J_w.
        np.testing.assert_allclose(_rpy_rate_to_w(rpy) @ J[3:], J6[3:], atol=1e-11)


def test_analytical_jacobian_is_derivative_of_task_pose(arm):
    plant, context = arm
    h = 1e-6
    for q, v in _random_states(10, seed=3):
        _set(plant, context, q, v)
        J = analytical_jacobian(plant, context)
        J_fd = np.zeros_like(J)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            plant.SetPositions(context, q + dq)
            x_plus = task_pose(plant, context)
            plant.SetPositions(context, q - dq)
            x_minus = task_pose(plant, context)
            J_fd[:, i] = -task_error(x_minus, x_plus) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-7)


def test_jdot_qdot_matches_finite_difference_along_motion(arm, pin_model):
    plant, context = arm
    model, data, fid = pin_model
    h = 1e-6
    for q, v in _random_states(10, seed=5):
        _set(plant, context, q, v)
        Jdqd = jdot_qdot(plant, context)
        plant.SetPositions(context, q + h * v)
        J_plus = analytical_jacobian(plant, context)
        plant.SetPositions(context, q - h * v)
        J_minus = analytical_jacobian(plant, context)
        Jdot_fd = (J_plus - J_minus) / (2 * h)
        np.testing.assert_allclose(Jdqd, Jdot_fd @ v, rtol=1e-6, atol=1e-6)
        # The position rows are the classical acceleration of E's origin at
        # qddot = 0, an independent value from Pinocchio.
        pin.forwardKinematics(model, data, q, v, np.zeros(7))
        pin.updateFramePlacements(model, data)
        a = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(Jdqd[:3], a.linear, atol=1e-10)


def test_angle_rows_are_drakes_rpy_rates(arm):
    """The closed-form angle rows equal Drake's RollPitchYaw routines.

    rpydot = N(rpy) w and rpyddot (at qddot = 0) from E's angular velocity
    and bias acceleration, by RollPitchYaw's own methods.
    """
    plant, context = arm
    frame_E, frame_W = end_effector_frame(plant), plant.world_frame()
    origin = np.zeros(3)
    for q, v in _random_states(20, seed=13):
        _set(plant, context, q, v)
        kin = calc_task_kinematics(plant, context)
        Jw = plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame_E, origin, frame_W, frame_W
        )[:3]
        alpha = plant.CalcBiasSpatialAcceleration(
            context, JacobianWrtVariable.kV, frame_E, origin, frame_W, frame_W
        ).rotational()
        rpy = RollPitchYaw(kin.x[3:])
        rpydot = rpy.CalcRpyDtFromAngularVelocityInParent(Jw @ v)
        np.testing.assert_allclose(
            kin.J[3:], rpy_rate_matrix(kin.x[3:]) @ Jw, rtol=1e-13, atol=1e-14
        )
        np.testing.assert_allclose(kin.xdot[3:], rpydot, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(
            kin.Jdot_qdot[3:],
            rpy.CalcRpyDDtFromRpyDtAndAngularAccelInParent(rpydot, alpha),
            rtol=1e-12,
            atol=1e-13,
        )


def test_calc_task_kinematics_is_consistent(arm):
    plant, context = arm
    q, v = next(_random_states(1, seed=11))
    _set(plant, context, q, v)
    kin = calc_task_kinematics(plant, context)
    np.testing.assert_allclose(kin.x, task_pose(plant, context), atol=0)
    np.testing.assert_allclose(kin.xdot, kin.J @ v, atol=1e-14)
    # xdot's angle rows equal a finite difference of the angles in time.
    h = 1e-7
    plant.SetPositions(context, q + h * v)
    x_plus = task_pose(plant, context)
    plant.SetPositions(context, q - h * v)
    x_minus = task_pose(plant, context)
    np.testing.assert_allclose(
        kin.xdot, -task_error(x_minus, x_plus) / (2 * h), atol=1e-6
    )


def test_task_error_wraps_angles():
    x_d = np.array([0.1, 0.2, 0.3, np.pi - 0.01, 0.0, -np.pi + 0.02])
    x = np.array([0.0, 0.0, 0.0, -np.pi + 0.01, 0.1, np.pi - 0.02])
    e = task_error(x_d, x)
    np.testing.assert_allclose(e, [0.1, 0.2, 0.3, -0.02, -0.1, 0.04], atol=1e-12)
    # Positions never wrap.
    np.testing.assert_allclose(task_error([7.0, 0, 0], [0.0, 0, 0]), [7.0, 0, 0])
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_solve_task_pose_reaches_target(arm):
    plant, context = arm
    plant.SetPositions(context, Q0)
    x0 = task_pose(plant, context)
    target = x0 + np.array([0.0, 0.3, 0.05, 0.0, 0.0, 0.0])
    q = solve_task_pose(plant, target, Q0)
    plant.SetPositions(context, q)
    np.testing.assert_allclose(
        task_error(target, task_pose(plant, context)), 0, atol=1e-9
    )


def test_representation_singularity_is_a_clear_error(arm):
    """At pitch = -pi/2 (E's x axis vertical) Drake refuses the angle rates."""
    plant, context = arm
    plant.SetPositions(context, [0.0, np.pi / 2 - 0.05, 0, 0, 0, 0, 0])
    assert abs(task_pose(plant, context)[4] + np.pi / 2) == pytest.approx(0.05)
    assert np.isfinite(analytical_jacobian(plant, context)).all()
    plant.SetPositions(context, [0.0, np.pi / 2, 0, 0, 0, 0, 0])
    # At the singularity the angle rows do not exist: NaN, position rows kept.
    J = analytical_jacobian(plant, context)
    assert np.isnan(J[3:]).all()
    assert np.isfinite(J[:3]).all()
