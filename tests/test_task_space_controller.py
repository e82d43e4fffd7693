"""TaskSpaceController: dynamic consistency, the laws by mode, closed loop.

Ground truth: the plant's own forward dynamics (accelerations from the
MultibodyPlant given the controller's torque), the analytic solution of
eq. (22), and the plant's gravity.
"""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

import lwr_safety.systems.task_space_controller as tsc_module
from lwr_safety.dynamics import mass_matrix
from lwr_safety.kinematics import (
    analytical_jacobian,
    calc_task_kinematics,
    solve_task_pose,
    task_error,
    task_pose,
)
from lwr_safety.modes import Mode
from lwr_safety.plant import add_arm, add_scene_plant, make_arm_plant
from lwr_safety.scenario import (
    ControllerConfig,
    RobotConfig,
    Scenario,
    SupervisorConfig,
)
from lwr_safety.systems.cartesian_trajectory import CartesianTrajectory
from lwr_safety.systems.task_space_controller import (
    TaskSpaceController,
    dynamically_consistent_terms,
)

pytestmark = pytest.mark.unit

Q0 = np.array(RobotConfig().q0)
N = 7
DESIRED = ("x_desired", "xdot_desired", "xddot_desired")


def _random_states(count, seed):
    """Regular states around the default configuration.

    States whose flange pitch is within 0.57 rad of +-pi/2 (the singularity
    of the roll-pitch-yaw angles, where the analytical Jacobian blows up)
    are skipped.
    """
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    found = 0
    while found < count:
        q, v = Q0 + rng.uniform(-0.7, 0.7, N), rng.uniform(-1.5, 1.5, N)
        plant.SetPositions(context, q)
        if abs(task_pose(plant, context)[4]) < 1.0:
            found += 1
            yield q, v


def _controller(backend=None, **config_changes):
    plant = make_arm_plant()
    config = dc.replace(ControllerConfig(), **config_changes)
    controller = TaskSpaceController(plant, config, backend=backend)
    return plant, controller, controller.CreateDefaultContext()


def _fix(controller, context, q, v, mode, x_d=None, xdot_d=None, xddot_d=None, r=None):
    controller.GetInputPort("state").FixValue(context, np.concatenate([q, v]))
    controller.GetInputPort("mode").FixValue(context, [float(mode)])
    zeros6 = np.zeros(6)
    for name, value in zip(DESIRED, (x_d, xdot_d, xddot_d), strict=True):
        controller.GetInputPort(name).FixValue(
            context, zeros6 if value is None else value
        )
    controller.GetInputPort("residual").FixValue(
        context, np.zeros(N) if r is None else r
    )


def _unlimited_arm_plant():
    """The arm-only plant with infinite effort limits.

    A continuous MultibodyPlant clamps its actuation input at the actuators'
    effort limits; this one applies any torque, so its forward dynamics is a
    ground truth for unsaturated requests.
    """
    plant = MultibodyPlant(time_step=0.0)
    add_arm(plant)
    for index in plant.GetJointActuatorIndices():
        plant.get_mutable_joint_actuator(index).set_effort_limit(np.inf)
    plant.Finalize()
    return plant


def _plant_vdot(plant, plant_context, q, v, tau):
    """Joint accelerations from the plant's own forward dynamics."""
    plant.SetPositions(plant_context, q)
    plant.SetVelocities(plant_context, v)
    plant.get_actuation_input_port().FixValue(plant_context, tau)
    derivatives = plant.EvalTimeDerivatives(plant_context)
    return derivatives.get_generalized_velocity().CopyToVector()


# ---------------------------------------------------------------- algebra


@pytest.mark.parametrize("rows", [slice(0, 6), slice(0, 3)], ids=["full", "position"])
def test_dynamic_consistency_and_generalized_inverses(rows):
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    damping = ControllerConfig().singularity_damping
    eye = np.eye(N)
    for q, v in _random_states(50, seed=1):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        J = analytical_jacobian(plant, context)[rows]
        M = mass_matrix(plant, context)
        Minv = np.linalg.inv(M)
        terms = dynamically_consistent_terms(J, np.linalg.cholesky(M), damping)
        assert not terms.damped
        H_M = terms.H_M
        # Dynamic consistency: J M^-1 (I - J^T H_M) = 0.
        assert np.abs(J @ Minv @ (eye - J.T @ H_M)).max() < 1e-9
        assert np.abs(J @ Minv @ terms.null_projector).max() < 1e-9
        np.testing.assert_allclose(terms.null_projector, eye - J.T @ H_M, atol=1e-9)
        # (12) with G = H_M^T, and (16).
        G = H_M.T
        assert np.abs(J @ G @ J - J).max() < 1e-9
        assert np.abs(J.T @ H_M @ J.T - J.T).max() < 1e-9
        # Lambda is (J M^-1 J^T)^-1, symmetric, and H_M = Lambda J M^-1.
        Lambda = terms.Lambda
        np.testing.assert_allclose(Lambda, Lambda.T, atol=0)
        np.testing.assert_allclose(
            Lambda @ (J @ Minv @ J.T), np.eye(J.shape[0]), atol=1e-7
        )
        np.testing.assert_allclose(
            H_M, Lambda @ J @ Minv, atol=1e-9 * np.abs(H_M).max()
        )


def test_damped_inverse_near_singularity_is_finite_and_bounded():
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    # Elbow (joint 4) straight: the wrist centre cannot move along the arm.
    for q4 in (0.0, 1e-6, 1e-4):
        q = np.array([0.1, 0.3, 0.2, q4, 0.4, 0.8, 0.1])
        plant.SetPositions(context, q)
        J = analytical_jacobian(plant, context)
        M = mass_matrix(plant, context)
        A = J @ np.linalg.solve(M, J.T)
        terms = dynamically_consistent_terms(J, np.linalg.cholesky(M), 1e-6)
        assert np.all(np.isfinite(terms.Lambda))
        assert np.all(np.isfinite(terms.H_M))
        # Bounded: the largest eigenvalue of Lambda is at most 1e6 / (the
        # smallest Jacobi scale of A) -- far below the undamped inverse.
        bound = 1.0 / (1e-6 * np.min(np.diag(A)))
        assert np.max(np.linalg.eigvalsh(terms.Lambda)) <= 1.01 * bound
        assert terms.damped
    assert np.linalg.matrix_rank(J @ J.T, tol=1e-9) <= 6


# ---------------------------------------------------------- system outputs


def test_null_space_torque_never_changes_task_acceleration():
    """Any tau_0 (here K_R0 r, r random) leaves xddot unchanged (plant FD)."""
    _, controller, context = _controller(saturate=False)
    plant = _unlimited_arm_plant()
    plant_context = plant.CreateDefaultContext()
    rng = np.random.default_rng(2)
    changed = worst = 0.0
    for q, v in _random_states(50, seed=3):
        plant.SetPositions(plant_context, q)
        plant.SetVelocities(plant_context, v)
        J = analytical_jacobian(plant, plant_context)
        x = task_pose(plant, plant_context)
        x_d = x + rng.uniform(-0.05, 0.05, 6)
        xdot_d, xddot_d = rng.uniform(-1, 1, 6), rng.uniform(-5, 5, 6)
        # Residuals up to twice the paper's detection thresholds.
        r = rng.uniform(-2, 2, N) * np.array(SupervisorConfig().r_low)
        for base, other, rows in (
            (Mode.NOMINAL, Mode.REACTING, slice(0, 6)),
            (Mode.RELAXED, Mode.RELAXED, slice(0, 3)),
        ):
            _fix(controller, context, q, v, base, x_d, xdot_d, xddot_d)
            tau_a = controller.GetOutputPort("actuation").Eval(context).copy()
            _fix(controller, context, q, v, other, x_d, xdot_d, xddot_d, r)
            tau_b = controller.GetOutputPort("actuation").Eval(context).copy()
            vdot_a = _plant_vdot(plant, plant_context, q, v, tau_a)
            vdot_b = _plant_vdot(plant, plant_context, q, v, tau_b)
            worst = max(worst, np.abs(J[rows] @ (vdot_b - vdot_a)).max())
            changed = max(changed, np.abs(vdot_b - vdot_a).max())
    assert worst < 1e-9, worst
    # The null-space torques did move the joints.
    assert changed > 1.0


@pytest.mark.parametrize("mode", [Mode.NOMINAL, Mode.REACTING, Mode.RELAXED])
def test_task_acceleration_is_the_commanded_one(mode):
    """xddot (plant FD) = xddot_d + K_P e + K_D edot on the active task rows."""
    _, controller, context = _controller(saturate=False)
    plant = _unlimited_arm_plant()
    plant_context = plant.CreateDefaultContext()
    config = ControllerConfig()
    rows = slice(0, 3) if mode == Mode.RELAXED else slice(0, 6)
    rng = np.random.default_rng(4)
    for q, v in _random_states(20, seed=5):
        plant.SetPositions(plant_context, q)
        plant.SetVelocities(plant_context, v)
        kin = calc_task_kinematics(plant, plant_context)
        x_d = kin.x + rng.uniform(-0.05, 0.05, 6)
        xdot_d, xddot_d = rng.uniform(-1, 1, 6), rng.uniform(-5, 5, 6)
        _fix(controller, context, q, v, mode, x_d, xdot_d, xddot_d, rng.normal(size=N))
        tau = controller.GetOutputPort("actuation").Eval(context)
        vdot = _plant_vdot(plant, plant_context, q, v, tau)
        xddot = kin.J @ vdot + kin.Jdot_qdot
        e = task_error(x_d, kin.x)
        edot = xdot_d - kin.J @ v
        wanted = xddot_d + np.array(config.K_P) * e + np.array(config.K_D) * edot
        np.testing.assert_allclose(xddot[rows], wanted[rows], atol=1e-8)
        # The outputs report the same e and edot.
        np.testing.assert_allclose(
            controller.GetOutputPort("task_error").Eval(context), e, atol=1e-15
        )
        np.testing.assert_allclose(
            controller.GetOutputPort("task_error_rate").Eval(context), edot, atol=1e-12
        )
        np.testing.assert_allclose(controller.GetOutputPort("x").Eval(context), kin.x)


@pytest.mark.parametrize("mode", [Mode.NOMINAL, Mode.REACTING, Mode.RELAXED])
def test_torque_is_eq_20_from_the_task_terms(mode):
    """The torque is eq. (20) assembled from dynamically_consistent_terms.

    tau = J^T Lambda (a + J M^-1 C qdot - Jdot qdot) + g + (I - J^T H_M) tau_0
    with a = xddot_d + K_P e + K_D edot, at regular states and at states
    where the inverse is damped (elbow straight, arm stretched).
    """
    plant, controller, context = _controller(saturate=False)
    plant_context = plant.CreateDefaultContext()
    config = ControllerConfig()
    rows = slice(0, 3) if mode == Mode.RELAXED else slice(0, 6)
    rng = np.random.default_rng(8)
    states = list(_random_states(10, seed=9))
    states += [
        (np.array([0.1, 0.3, 0.2, q4, 0.4, 0.8, 0.1]), rng.uniform(-1, 1, N))
        for q4 in (0.0, 1e-4)
    ]
    if mode == Mode.RELAXED:
        states.append((np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(N)))
    damped = 0
    for q, v in states:
        plant.SetPositions(plant_context, q)
        plant.SetVelocities(plant_context, v)
        kin = calc_task_kinematics(plant, plant_context)
        x_d = kin.x + rng.uniform(-0.05, 0.05, 6)
        xdot_d, xddot_d = rng.uniform(-1, 1, 6), rng.uniform(-5, 5, 6)
        r = rng.normal(size=N)
        _fix(controller, context, q, v, mode, x_d, xdot_d, xddot_d, r)
        tau = controller.GetOutputPort("actuation").Eval(context)

        M = mass_matrix(plant, plant_context)
        J = kin.J[rows]
        terms = dynamically_consistent_terms(
            J, np.linalg.cholesky(M), config.singularity_damping
        )
        damped += terms.damped
        a = (
            xddot_d
            + np.array(config.K_P) * task_error(x_d, kin.x)
            + np.array(config.K_D) * (xdot_d - kin.xdot)
        )[rows]
        Cv = plant.CalcBiasTerm(plant_context)
        F = terms.Lambda @ (a + J @ np.linalg.solve(M, Cv) - kin.Jdot_qdot[rows])
        tau_0 = -np.array(config.K_V0) * v
        if mode != Mode.NOMINAL:
            tau_0 += np.array(config.K_R0) * r
        g = -plant.CalcGravityGeneralizedForces(plant_context)
        expected = J.T @ F + g + terms.null_projector @ tau_0
        np.testing.assert_allclose(
            tau, expected, rtol=0, atol=1e-9 * np.abs(expected).max()
        )
    assert damped >= 1


@pytest.mark.parametrize("mode", [Mode.ABORTED, Mode.REFLEX])
def test_abort_and_reflex_laws(mode):
    plant, controller, context = _controller()
    plant_context = plant.CreateDefaultContext()
    config = ControllerConfig()
    rng = np.random.default_rng(6)
    for q, v in _random_states(5, seed=7):
        r = rng.uniform(-0.1, 0.1, N)
        _fix(controller, context, q, v, mode, r=r)
        plant.SetPositions(plant_context, q)
        g = -plant.CalcGravityGeneralizedForces(plant_context)
        expected = g + np.array(config.K_R) * r
        if mode == Mode.ABORTED:
            expected = expected - np.array(config.K_V) * v
        tau = controller.GetOutputPort("actuation_unsaturated").Eval(context)
        np.testing.assert_allclose(tau, expected, atol=1e-10)


def test_saturation_clips_at_effort_limits():
    plant, controller, context = _controller()
    limits = np.array(RobotConfig().effort_limits)
    np.testing.assert_array_equal(controller.effort_limits, limits)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, Q0)
    x_d = task_pose(plant, plant_context) + np.array([0.5, -0.5, 0.5, 1.0, 1.0, 1.0])
    _fix(controller, context, Q0, np.zeros(N), Mode.NOMINAL, x_d)
    raw = controller.GetOutputPort("actuation_unsaturated").Eval(context)
    tau = controller.GetOutputPort("actuation").Eval(context)
    over = np.abs(raw) > limits
    assert np.any(over) and not np.all(over)
    np.testing.assert_array_equal(tau[over], np.sign(raw[over]) * limits[over])
    np.testing.assert_array_equal(tau[~over], raw[~over])
    # Without saturation the request passes through.
    _, free, free_context = _controller(saturate=False)
    _fix(free, free_context, Q0, np.zeros(N), Mode.NOMINAL, x_d)
    np.testing.assert_array_equal(
        free.GetOutputPort("actuation").Eval(free_context), raw
    )


@pytest.mark.parametrize(
    "port", ["state", "x_desired", "xdot_desired", "xddot_desired"]
)
def test_non_finite_input_raises_naming_the_port(port):
    _, controller, context = _controller()
    _fix(controller, context, Q0, np.zeros(N), Mode.NOMINAL)
    value = controller.GetInputPort(port).Eval(context).copy()
    value[1] = np.nan
    controller.GetInputPort(port).FixValue(context, value)
    with pytest.raises(RuntimeError, match=f"'{port}'"):
        controller.GetOutputPort("actuation").Eval(context)


def test_bad_residual_and_mode_raise():
    _, controller, context = _controller()
    _fix(controller, context, Q0, np.zeros(N), Mode.REACTING, r=np.full(N, np.inf))
    with pytest.raises(RuntimeError, match="'residual'"):
        controller.GetOutputPort("actuation").Eval(context)
    for code in (7.0, 0.5, np.nan):
        controller.GetInputPort("mode").FixValue(context, [code])
        with pytest.raises((ValueError, RuntimeError), match="'mode'"):
            controller.GetOutputPort("actuation").Eval(context)


def test_cache_computes_mass_matrix_once_per_state(monkeypatch):
    calls = []
    original = tsc_module.mass_matrix

    def counting(plant, context):
        calls.append(1)
        return original(plant, context)

    monkeypatch.setattr(tsc_module, "mass_matrix", counting)
    _, controller, context = _controller(backend="drake")
    _fix(controller, context, Q0, np.full(N, 0.1), Mode.NOMINAL)
    for name in ("x", "task_error", "task_error_rate"):
        controller.GetOutputPort(name).Eval(context)
    assert len(calls) == 0
    controller.GetOutputPort("actuation").Eval(context)
    controller.GetOutputPort("actuation_unsaturated").Eval(context)
    controller.GetInputPort("mode").FixValue(context, [float(Mode.RELAXED)])
    controller.GetOutputPort("actuation").Eval(context)
    assert len(calls) == 1
    _fix(controller, context, Q0 + 0.01, np.full(N, 0.1), Mode.NOMINAL)
    controller.GetOutputPort("actuation").Eval(context)
    assert len(calls) == 2


def test_compiled_backend_calls_the_kernel_once_per_state_and_task():
    _, controller, context = _controller(backend="compiled")
    calls = []
    kernel_call = controller._controller_terms

    def counting(q, v, rows, damping):
        calls.append(rows)
        return kernel_call(q, v, rows, damping)

    controller._controller_terms = counting
    _fix(controller, context, Q0, np.full(N, 0.1), Mode.NOMINAL)
    for name in ("x", "task_error", "task_error_rate", "actuation"):
        controller.GetOutputPort(name).Eval(context)
    assert calls == [6]
    controller.GetInputPort("mode").FixValue(context, [float(Mode.RELAXED)])
    controller.GetOutputPort("actuation").Eval(context)
    assert calls == [6, 3]
    # A new state: the last mode's task first, with the kinematics.
    _fix(controller, context, Q0 + 0.01, np.full(N, 0.1), Mode.RELAXED)
    controller.GetOutputPort("x").Eval(context)
    controller.GetOutputPort("actuation").Eval(context)
    assert calls == [6, 3, 3]
    _fix(controller, context, Q0 + 0.02, np.full(N, 0.1), Mode.ABORTED)
    controller.GetOutputPort("actuation").Eval(context)
    controller.GetOutputPort("x").Eval(context)
    assert calls == [6, 3, 3, 0]


def test_direct_feedthrough():
    _, controller, _ = _controller()
    ports = {controller.get_input_port(i).get_name(): i for i in range(6)}
    outputs = {controller.get_output_port(i).get_name(): i for i in range(5)}

    def feeds(i, o):
        return controller.HasDirectFeedthrough(ports[i], outputs[o])

    assert feeds("residual", "actuation") and feeds("mode", "actuation")
    for o in ("x", "task_error", "task_error_rate"):
        assert not feeds("residual", o) and not feeds("mode", o)
    assert not feeds("xddot_desired", "task_error")


# ------------------------------------------------------------ closed loop


def _start_configuration():
    """A q0 whose flange starts the paper's 0.89 m line along +y.

    The line runs at x = -0.544 m, z = 0.333 m (the flange height of the
    default q0), from y = -0.445 m to +0.445 m, flange pointing down.
    """
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q0)
    x_start = task_pose(plant, context)
    x_start[1] = -0.445
    q_guess = Q0 + np.array([0.6, 0, 0, 0, 0, 0, 0])
    return solve_task_pose(plant, x_start, q_guess), x_start


def _closed_loop(q0, mode, desired, *, v0=None, robot_changes=None):
    """The arm-only scene, the controller, constant residual 0 and mode."""
    scenario = Scenario()
    scenario.obstacle.enabled = False
    scenario.robot.q0 = list(q0)
    if robot_changes:
        scenario.robot = dc.replace(scenario.robot, **robot_changes)
    builder = DiagramBuilder()
    plant, _, instance = add_scene_plant(builder, scenario)
    controller = builder.AddSystem(
        TaskSpaceController(make_arm_plant(scenario.robot), scenario.controller)
    )
    builder.Connect(
        plant.get_state_output_port(instance), controller.GetInputPort("state")
    )
    builder.Connect(
        controller.GetOutputPort("actuation"), plant.get_actuation_input_port(instance)
    )
    for name, value in (("residual", np.zeros(N)), ("mode", [float(mode)])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), controller.GetInputPort(name))
    if isinstance(desired, CartesianTrajectory):
        builder.AddSystem(desired)
        for name in DESIRED:
            builder.Connect(desired.GetOutputPort(name), controller.GetInputPort(name))
    else:
        for name, value in zip(DESIRED, desired, strict=True):
            source = builder.AddSystem(ConstantVectorSource(value))
            builder.Connect(source.get_output_port(), controller.GetInputPort(name))
    period = 1e-3
    logs = {
        "e": LogVectorOutput(controller.GetOutputPort("task_error"), builder, period),
        "tau": LogVectorOutput(controller.GetOutputPort("actuation"), builder, period),
        "tau_raw": LogVectorOutput(
            controller.GetOutputPort("actuation_unsaturated"), builder, period
        ),
        "state": LogVectorOutput(
            plant.get_state_output_port(instance), builder, period
        ),
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(plant_context, q0)
    if v0 is not None:
        plant.SetVelocities(plant_context, v0)
    return simulator, plant, logs


def _run(simulator, logs, duration, integrator="runge_kutta3", accuracy=1e-7):
    ResetIntegratorFromFlags(simulator, integrator, 1e-3)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    out = {name: log.FindLog(root).data().T for name, log in logs.items()}
    out["time"] = logs["e"].FindLog(root).sample_times()
    return out


def test_closed_loop_error_follows_eq_22():
    """e(t) = the analytic solution of edd + K_D ed + K_P e = 0."""
    q0 = Q0
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    e0 = np.array([0.02, -0.03, 0.015, 0.05, -0.04, 0.06])
    x_d = task_pose(plant, context) + e0
    simulator, _, logs = _closed_loop(q0, Mode.NOMINAL, (x_d, np.zeros(6), np.zeros(6)))
    out = _run(simulator, logs, 1.5, accuracy=1e-8)
    t = out["time"][:, None]
    config = ControllerConfig()
    K_P, K_D = np.array(config.K_P), np.array(config.K_D)
    zeta = K_D / 2
    omega = np.sqrt(K_P - zeta**2)  # underdamped for the paper's gains
    e_exact = np.exp(-zeta * t) * (
        e0 * np.cos(omega * t) + zeta * e0 / omega * np.sin(omega * t)
    )
    assert np.abs(out["e"] - e_exact).max() < 1e-4
    np.testing.assert_allclose(out["e"][0], e0, atol=1e-12)
    # The null-space damping brings the self-motion to rest.
    qdot = out["state"][:, N:]
    assert np.abs(qdot).max() > 0.1
    assert np.abs(qdot[-1]).max() < 1e-3
    assert np.all(np.abs(out["tau"] - out["tau_raw"]) == 0)


def test_paper_trajectory_tracked_in_free_motion():
    q0, x_start = _start_configuration()
    scenario = Scenario()
    trajectory = CartesianTrajectory(scenario.trajectory, x_start)
    simulator, _, logs = _closed_loop(q0, Mode.NOMINAL, trajectory)
    t_end = (
        scenario.trajectory.rest_before
        + scenario.trajectory.duration
        + scenario.trajectory.rest_after
    )
    out = _run(simulator, logs, t_end, accuracy=1e-5)
    peak_position = np.linalg.norm(out["e"][:, :3], axis=1).max()
    peak_angle = np.abs(out["e"][:, 3:]).max()
    assert peak_position < 1e-3
    assert np.degrees(peak_angle) < 0.1
    # The arm did travel the line (the flange moved 0.89 m along +y).
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, out["state"][-1, :N])
    np.testing.assert_allclose(
        task_pose(plant, context)[:3], trajectory.end_position, atol=1e-3
    )
    # No torque was clipped on the way.
    np.testing.assert_array_equal(out["tau"], out["tau_raw"])


@pytest.mark.parametrize(
    "robot_changes",
    [None, {"reflected_inertia": [0.0, 0.0, 2.01, 1.92, 0.776, 0.391, 0.399]}],
    ids=["link_side", "reflected_inertia"],
)
def test_abort_law_brings_arm_to_rest_on_gravity(robot_changes):
    """ABORTED: tau = -K_V qdot + g (r = 0) stops the arm; tau -> g(q)."""
    v0 = np.array([0.5, -0.4, 0.6, 0.5, -0.8, 0.7, -1.0])
    simulator, plant, logs = _closed_loop(
        Q0, Mode.ABORTED, [np.zeros(6)] * 3, v0=v0, robot_changes=robot_changes
    )
    # The wrist's tiny inertia under K_V is stiff: an implicit integrator.
    out = _run(simulator, logs, 1.0, integrator="radau3", accuracy=1e-6)
    qdot = out["state"][:, N:]
    assert np.abs(qdot[-1]).max() < 1e-3
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, out["state"][-1, :N])
    g = -plant.CalcGravityGeneralizedForces(context)
    np.testing.assert_allclose(out["tau"][-1], g, atol=0.05)


@pytest.mark.parametrize("mode", [Mode.RELAXED, Mode.ABORTED, Mode.REFLEX])
def test_orientation_singularity_does_not_stop_laws_that_ignore_orientation(mode):
    """At pitch = -pi/2 the angle rates do not exist: the position-only task
    and the joint-space laws still give the torque of their own equations."""
    plant, controller, context = _controller()
    # E's x axis vertical (-q2 + q4 - q6 = -pi/2) with a bent arm.
    q = np.array([0.0, 0.5, 0.0, -1.0, 0.0, np.pi / 2 - 1.5, 0.0])
    v = np.full(N, 0.1)
    _fix(controller, context, q, v, mode)
    tau = controller.GetOutputPort("actuation_unsaturated").Eval(context)
    assert np.all(np.isfinite(tau))
    if mode == Mode.RELAXED:
        # The position task's acceleration is still the commanded one: with
        # x_d = 0 and zero rates the law must still be finite and differ from
        # pure gravity compensation.
        plant_context = plant.CreateDefaultContext()
        plant.SetPositions(plant_context, q)
        g = -plant.CalcGravityGeneralizedForces(plant_context)
        assert np.linalg.norm(tau - g) > 1.0


def test_stretched_arm_position_singularity_is_finite():
    """Fully stretched (a task row of J exactly zero): damped, never NaN."""
    plant, controller, context = _controller()
    q = np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    _fix(controller, context, q, np.zeros(N), Mode.RELAXED)
    assert np.all(np.isfinite(controller.GetOutputPort("actuation").Eval(context)))


def test_full_task_at_orientation_singularity_is_a_clear_error():
    plant, controller, context = _controller()
    q = np.array([0.0, 0.5, 0.0, -1.0, 0.0, np.pi / 2 - 1.5, 0.0])
    _fix(controller, context, q, np.zeros(N), Mode.NOMINAL)
    with pytest.raises(RuntimeError, match="roll-pitch-yaw singularity"):
        controller.GetOutputPort("actuation").Eval(context)


def test_every_port_has_its_getter():
    # get_<name>_<kind>_port returns the port of that name, for every port.
    from lwr_safety.plant import make_arm_plant
    from lwr_safety.scenario import ControllerConfig

    controller = TaskSpaceController(make_arm_plant(), ControllerConfig())
    for kind, count, get in (
        ("input", controller.num_input_ports(), controller.get_input_port),
        ("output", controller.num_output_ports(), controller.get_output_port),
    ):
        assert count == {"input": 6, "output": 5}[kind]  # The README's table.
        for i in range(count):
            name = get(i).get_name()
            port = getattr(controller, f"get_{name}_{kind}_port")()
            assert (port.get_name(), port.get_index()) == (name, i)


@pytest.mark.parametrize("backend", ["compiled", "drake"])
def test_end_effector_frame_is_the_task_frame(backend):
    # The pose of another frame, from the plant's own kinematics.
    plant = make_arm_plant()
    frame = plant.GetBodyByName("lwr_link_5").body_frame()
    controller = TaskSpaceController(
        plant, ControllerConfig(), backend=backend, end_effector_frame=frame
    )
    assert controller.end_effector_frame is frame
    context = controller.CreateDefaultContext()
    q = Q0 + 0.1
    _fix(controller, context, q, np.zeros(N), Mode.NOMINAL)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    X_WE = frame.CalcPoseInWorld(plant_context)
    np.testing.assert_allclose(
        controller.get_x_output_port().Eval(context)[:3],
        X_WE.translation(),
        atol=1e-14,
    )


def test_end_effector_frame_of_another_plant_is_refused():
    plant, other = make_arm_plant(), make_arm_plant()
    frame = other.GetBodyByName("lwr_link_7").body_frame()
    with pytest.raises(ValueError, match="end_effector_frame 'lwr_link_7'"):
        TaskSpaceController(plant, ControllerConfig(), end_effector_frame=frame)
    with pytest.raises(TypeError, match="end_effector_frame must be a Frame"):
        TaskSpaceController(plant, ControllerConfig(), end_effector_frame="tool")


def test_two_contexts_keep_their_own_terms():
    # Interleaved evaluations and a clone: each context's cache entries.
    plant, controller, _ = _controller(backend="drake")
    contexts = [controller.CreateDefaultContext() for _ in range(2)]
    states = [Q0, Q0 + 0.2]
    expected = []
    plant_context = plant.CreateDefaultContext()
    for context, q in zip(contexts, states, strict=True):
        _fix(controller, context, q, np.zeros(N), Mode.ABORTED)
        plant.SetPositions(plant_context, q)
        expected.append(-plant.CalcGravityGeneralizedForces(plant_context))
    for _ in range(2):
        for context, g in zip(contexts, expected, strict=True):
            np.testing.assert_allclose(
                controller.get_actuation_unsaturated_output_port().Eval(context),
                g,
                rtol=1e-12,
            )
    clone = contexts[0].Clone()
    np.testing.assert_allclose(
        controller.get_actuation_unsaturated_output_port().Eval(clone),
        expected[0],
        rtol=1e-12,
    )
