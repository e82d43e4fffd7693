"""Tests of the MomentumObserver (eq. (7)) and the detection signals.

Ground truth: Pinocchio (M, C, g), the URDFs' damping values, the plant's
own generalized contact forces through Drake's FirstOrderLowPassFilter, and
the analytic response of eq. (8) to known applied generalized forces.
"""

import numpy as np
import pinocchio as pin
import pytest
from helpers import ACROBOT, TEST_ROBOT, drake_plant, pinocchio_model
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    FirstOrderLowPassFilter,
    LogVectorOutput,
    MatrixGain,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety.plant import add_scene_plant, arm_model_path, make_arm_plant
from lwr_safety.scenario import Scenario
from lwr_safety.systems.momentum_observer import (
    MomentumObserver,
    collision_detection_index,
    residual_max,
)

pytestmark = pytest.mark.unit

TEST_ROBOT_DAMPING = np.array([0.5, 2.0, 0.3])  # From the URDF.
Q0 = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])
K_I = 100.0


def _spline(rng, rows, amplitude, duration=1.0, knots=11, offset=None):
    times = np.linspace(0.0, duration, knots)
    values = np.asarray(amplitude, float)[:, None] * rng.uniform(-1, 1, (rows, knots))
    if offset is not None:
        values += np.asarray(offset)[:, None]
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, values)


def _simulate(diagram, set_state, duration, accuracy, integrator="runge_kutta5"):
    simulator = Simulator(diagram)
    set_state(simulator.get_mutable_context())
    ResetIntegratorFromFlags(simulator, integrator, 1e-2)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return simulator


# ---------------------------------------------------------------- the system


@pytest.mark.parametrize(
    "bad", [0.0, -1.0, np.nan, np.inf, [100.0] * 6, [[100.0] * 7], [100.0] * 6 + [-1]]
)
def test_rejects_bad_gains(bad):
    with pytest.raises(ValueError, match="K_I"):
        MomentumObserver(make_arm_plant(), bad)


def test_gains_scalar_or_vector():
    np.testing.assert_array_equal(MomentumObserver(make_arm_plant(), 50).K_I, [50] * 7)
    gains = np.arange(1.0, 8.0)
    np.testing.assert_array_equal(MomentumObserver(make_arm_plant(), gains).K_I, gains)


def test_ports_and_feedthrough():
    observer = MomentumObserver(make_arm_plant(), K_I)
    assert observer.num_continuous_states() == 7
    state = observer.GetInputPort("state")
    actuation = observer.GetInputPort("actuation")
    residual = observer.GetOutputPort("residual")
    assert (state.size(), actuation.size(), residual.size()) == (14, 7, 7)
    assert observer.get_state_input_port().get_index() == state.get_index()
    assert observer.get_actuation_input_port().get_index() == actuation.get_index()
    assert observer.get_residual_output_port().get_index() == residual.get_index()
    assert not observer.HasDirectFeedthrough(
        actuation.get_index(), residual.get_index()
    )
    assert observer.HasDirectFeedthrough(state.get_index(), residual.get_index())


def test_output_and_derivatives_with_fixed_inputs():
    # The 3-dof robot with a prismatic joint and joint damping, against
    # Pinocchio's M, C and g and the URDF's damping.
    plant = drake_plant(TEST_ROBOT)
    model = pinocchio_model(TEST_ROBOT)
    data = model.createData()
    gains = np.array([10.0, 20.0, 30.0])
    observer = MomentumObserver(plant, gains)
    context = observer.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v = rng.uniform(-1.5, 1.5, 3), rng.uniform(-2, 2, 3)
        tau, z = rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 3)
        observer.get_state_input_port().FixValue(context, np.r_[q, v])
        observer.get_actuation_input_port().FixValue(context, tau)
        context.SetContinuousState(z)
        p = pin.crba(model, data, q) @ v
        r = gains * (p - z)
        np.testing.assert_allclose(
            observer.get_residual_output_port().Eval(context), r, rtol=1e-12, atol=1e-12
        )
        CTv = pin.computeCoriolisMatrix(model, data, q, v).T @ v
        g = pin.computeGeneralizedGravity(model, data, q)
        f = TEST_ROBOT_DAMPING * v
        zdot = observer.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(zdot, tau + CTv - g - f + r, rtol=1e-10, atol=1e-10)
        # M qdd with no collision: tau - C qd - g - f, Pinocchio's C qd.
        Cv = pin.computeCoriolisMatrix(model, data, q, v) @ v
        np.testing.assert_allclose(
            observer.GetOutputPort("inertial_torque").Eval(context),
            tau - Cv - g - f,
            rtol=1e-10,
            atol=1e-10,
        )


def test_two_contexts_keep_their_own_terms():
    plant = make_arm_plant()
    observer = MomentumObserver(plant, K_I)
    contexts = [observer.CreateDefaultContext() for _ in range(2)]
    states = [np.r_[Q0, np.ones(7)], np.r_[-Q0, -0.5 * np.ones(7)]]
    for context, x in zip(contexts, states, strict=True):
        observer.get_state_input_port().FixValue(context, x)
        observer.get_actuation_input_port().FixValue(context, np.zeros(7))
    expected = []
    plant_context = plant.CreateDefaultContext()
    for x in states:
        plant.SetPositionsAndVelocities(plant_context, x)
        expected.append(K_I * plant.CalcMassMatrix(plant_context) @ x[7:])
    for _ in range(2):  # Interleaved evaluations.
        for context, r in zip(contexts, expected, strict=True):
            np.testing.assert_allclose(
                observer.get_residual_output_port().Eval(context), r, rtol=1e-12
            )
    clone = contexts[0].Clone()
    np.testing.assert_allclose(
        observer.get_residual_output_port().Eval(clone), expected[0], rtol=1e-12
    )


def test_set_initial_state_zeroes_the_residual():
    observer = MomentumObserver(make_arm_plant(), K_I)
    context = observer.CreateDefaultContext()
    v0 = np.linspace(-1, 1, 7)
    observer.get_state_input_port().FixValue(context, np.r_[Q0, v0])
    assert np.abs(observer.get_residual_output_port().Eval(context)).max() > 1.0
    observer.set_initial_state(context, Q0, v0)
    np.testing.assert_allclose(
        observer.get_residual_output_port().Eval(context), 0.0, atol=1e-12
    )


def test_eq8_holds_instantaneously_whatever_the_torque():
    # With the plant's own dynamics, dr/dt = K_I (tau_ext - r) exactly, for
    # two very different commanded torques and the same external torque.
    plant_for_model = make_arm_plant()
    model = pinocchio_model(arm_model_path())
    data = model.createData()
    rng = np.random.default_rng(11)
    q, v = Q0 + rng.uniform(-0.3, 0.3, 7), rng.uniform(-1, 1, 7)
    tau_ext = rng.uniform(-5, 5, 7)
    z = rng.uniform(-1, 1, 7)
    rdots = []
    for tau in (np.zeros(7), rng.uniform(-50, 50, 7)):
        builder = DiagramBuilder()
        plant = builder.AddSystem(make_arm_plant())
        observer = builder.AddSystem(MomentumObserver(plant_for_model, K_I))
        builder.Connect(plant.get_state_output_port(), observer.get_input_port(0))
        builder.ExportInput(plant.get_actuation_input_port(), "tau")
        builder.ExportInput(observer.get_input_port(1), "tau_observer")
        builder.ExportInput(plant.get_applied_generalized_force_input_port(), "ext")
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        diagram.GetInputPort("tau").FixValue(context, tau)
        diagram.GetInputPort("tau_observer").FixValue(context, tau)
        diagram.GetInputPort("ext").FixValue(context, tau_ext)
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositionsAndVelocities(plant_context, np.r_[q, v])
        observer_context = observer.GetMyMutableContextFromRoot(context)
        observer_context.SetContinuousState(z)
        r = observer.get_residual_output_port().Eval(observer_context)
        vdot = plant.EvalTimeDerivatives(plant_context).CopyToVector()[7:]
        zdot = observer.EvalTimeDerivatives(observer_context).CopyToVector()
        C = pin.computeCoriolisMatrix(model, data, q, v)
        pdot = pin.crba(model, data, q) @ vdot + (C + C.T) @ v  # Mdot = C + C^T.
        rdot = K_I * (pdot - zdot)
        np.testing.assert_allclose(rdot, K_I * (tau_ext - r), rtol=1e-9, atol=1e-7)
        rdots.append(rdot)
    np.testing.assert_allclose(rdots[0], rdots[1], rtol=1e-9, atol=1e-7)


# ---------------------------------------------------------- LWR simulations


def _finish_diagram(builder, plant, observer, external):
    """Observer reads the plant's state; the optional external generalized
    force; a residual logger at 1 ms. Returns (diagram, plant, logger)."""
    builder.Connect(plant.get_state_output_port(), observer.get_state_input_port())
    if external is not None:
        builder.Connect(
            builder.AddSystem(external).get_output_port(0),
            plant.get_applied_generalized_force_input_port(),
        )
    log = LogVectorOutput(observer.get_residual_output_port(), builder, 1e-3)
    return builder.Build(), plant, log


def _lwr_diagram(rng, external=None, accel_amplitude=5.0):
    """The arm-only plant under an inverse-dynamics law with random smooth
    reference accelerations, the observer, an optional applied force."""
    n = 7
    model = make_arm_plant()
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_arm_plant())
    observer = builder.AddSystem(MomentumObserver(model, K_I))
    law = builder.AddSystem(
        InverseDynamicsController(model, [25.0] * n, [0.0] * n, [10.0] * n, True)
    )
    accel = builder.AddSystem(TrajectorySource(_spline(rng, n, [accel_amplitude] * n)))
    target = builder.AddSystem(ConstantVectorSource(np.r_[Q0, np.zeros(n)]))
    builder.Connect(plant.get_state_output_port(), law.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), law.get_input_port_desired_state())
    builder.Connect(accel.get_output_port(), law.get_input_port_desired_acceleration())
    tau = law.get_output_port_generalized_force()
    builder.Connect(tau, plant.get_actuation_input_port())
    builder.Connect(tau, observer.get_actuation_input_port())
    return _finish_diagram(builder, plant, observer, external)


@pytest.mark.parametrize("speed", [0.0, 1.0, 3.0])
def test_lwr_free_motion_residual_stays_zero(speed):
    rng = np.random.default_rng(int(10 * speed))
    diagram, plant, log = _lwr_diagram(rng)
    v0 = speed * rng.uniform(-1, 1, 7)

    def set_state(context):
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositionsAndVelocities(plant_context, np.r_[Q0, v0])

    simulator = _simulate(diagram, set_state, 1.0, 1e-12)
    r = log.FindLog(simulator.get_context()).data()
    assert r.shape[1] > 900
    assert np.abs(r).max() < 1e-6


def _step_and_sine(times, K, step, sine, omega):
    """Eq. (8) from zero: a step on one joint and A sin(w t) on another."""
    step_response = step * (1.0 - np.exp(-K * times))
    sine_response = (
        sine
        * K
        / (K**2 + omega**2)
        * (
            K * np.sin(omega * times)
            - omega * np.cos(omega * times)
            + omega * np.exp(-K * times)
        )
    )
    return step_response, sine_response


def _sine_source(n, step_joint, step, sine_joint, sine, omega, duration):
    times = np.linspace(0.0, duration, 2001)
    values = np.zeros((n, times.size))
    values[step_joint] = step
    values[sine_joint] = sine * np.sin(omega * times)
    derivatives = np.zeros_like(values)
    derivatives[sine_joint] = sine * omega * np.cos(omega * times)
    # Hermite cubic through exact values and slopes: error ~ (w dt)^4 / 384.
    return TrajectorySource(
        PiecewisePolynomial.CubicHermite(times, values, derivatives)
    )


def test_lwr_applied_force_follows_eq8():
    step, sine, omega, duration = 5.0, 3.0, 20.0, 0.5
    rng = np.random.default_rng(5)
    source = _sine_source(7, 1, step, 3, sine, omega, duration)
    diagram, plant, log = _lwr_diagram(rng, external=source)

    def set_state(context):
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), Q0)

    simulator = _simulate(diagram, set_state, duration, 1e-12)
    data = log.FindLog(simulator.get_context())
    times, r = data.sample_times(), data.data()
    step_response, sine_response = _step_and_sine(times, K_I, step, sine, omega)
    assert np.abs(r[1] - step_response).max() < 1e-4 * step
    assert np.abs(r[3] - sine_response).max() < 1e-4 * sine
    others = np.delete(r, [1, 3], axis=0)
    assert np.abs(others).max() < 1e-4 * min(step, sine)


# ------------------------------------------------- the second robot(s)


def _acrobot_diagram(rng, external=None):
    n = 2
    model = drake_plant(ACROBOT)
    builder = DiagramBuilder()
    plant = builder.AddSystem(drake_plant(ACROBOT))
    observer = builder.AddSystem(MomentumObserver(model, [K_I, 2 * K_I]))
    u = builder.AddSystem(TrajectorySource(_spline(rng, 1, [3.0])))
    B = builder.AddSystem(MatrixGain(plant.MakeActuationMatrix()))
    builder.Connect(u.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(u.get_output_port(), B.get_input_port())
    builder.Connect(B.get_output_port(), observer.get_actuation_input_port())
    assert model.num_velocities() == n
    return _finish_diagram(builder, plant, observer, external)


@pytest.mark.parametrize("speed", [0.0, 2.0])
def test_acrobot_free_motion(speed):
    rng = np.random.default_rng(3)
    plant_check = drake_plant(ACROBOT)
    damping = [
        plant_check.GetJointByName(j).default_damping() for j in ("shoulder", "elbow")
    ]
    assert min(damping) > 0
    diagram, plant, log = _acrobot_diagram(rng)

    def set_state(context):
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositionsAndVelocities(plant_context, [0.5, -0.3, speed, -speed])

    simulator = _simulate(diagram, set_state, 1.0, 1e-12)
    r = log.FindLog(simulator.get_context()).data()
    assert np.abs(r).max() < 1e-6


def test_acrobot_applied_force_follows_eq8():
    step, sine, omega, duration = 2.0, 1.0, 20.0, 0.5
    rng = np.random.default_rng(4)
    source = _sine_source(2, 0, step, 1, sine, omega, duration)
    diagram, plant, log = _acrobot_diagram(rng, external=source)

    def set_state(context):
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), [0.5, -0.3])

    simulator = _simulate(diagram, set_state, duration, 1e-12)
    data = log.FindLog(simulator.get_context())
    times, r = data.sample_times(), data.data()
    step_response, _ = _step_and_sine(times, K_I, step, sine, omega)
    _, sine_response = _step_and_sine(times, 2 * K_I, step, sine, omega)
    assert np.abs(r[0] - step_response).max() < 1e-4 * step
    assert np.abs(r[1] - sine_response).max() < 1e-4 * sine


def test_prismatic_robot_free_motion():
    # Three joints, one prismatic, all damped; torques through the applied
    # generalized force port (the model has no actuators).
    rng = np.random.default_rng(9)
    model = drake_plant(TEST_ROBOT)
    builder = DiagramBuilder()
    plant = builder.AddSystem(drake_plant(TEST_ROBOT))
    observer = builder.AddSystem(MomentumObserver(model, K_I))
    g0 = [0.0, 20.0, 0.0]
    tau = builder.AddSystem(
        TrajectorySource(_spline(rng, 3, [2.0, 5.0, 1.0], offset=g0))
    )
    builder.Connect(
        tau.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(tau.get_output_port(), observer.get_actuation_input_port())
    builder.Connect(plant.get_state_output_port(), observer.get_state_input_port())
    log = LogVectorOutput(observer.get_residual_output_port(), builder, 1e-3)
    diagram = builder.Build()

    def set_state(context):
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositionsAndVelocities(plant_context, [0.2, 0.1, -0.4, 1.0, -0.5, 2.0])

    simulator = _simulate(diagram, set_state, 1.0, 1e-12)
    assert np.abs(log.FindLog(simulator.get_context()).data()).max() < 1e-6


# ------------------------------------------------------ against the contact


def _contact_run(law):
    """The LWR driven into the scenario's sphere by a joint-space law.

    Returns (residual, filtered tau_K, tau_K), each n x samples.
    """
    n = 7
    scenario = Scenario()  # The default contact model of the sphere.
    # The robot's model is the simulated arm's (reflected inertias included).
    model = make_arm_plant(scenario.robot)
    # Place the sphere between links 4 and 5 halfway along joint 1's swing.
    context = model.CreateDefaultContext()
    q_mid = Q0.copy()
    q_mid[0] = 0.3
    model.SetPositions(context, q_mid)
    p_W4 = model.EvalBodyPoseInWorld(
        context, model.GetBodyByName("lwr_link_4")
    ).translation()
    p_W5 = model.EvalBodyPoseInWorld(
        context, model.GetBodyByName("lwr_link_5")
    ).translation()
    scenario.obstacle.position = list(0.5 * (p_W4 + p_W5))
    q_goal = Q0.copy()
    q_goal[0] = 0.6

    builder = DiagramBuilder()
    plant, _, arm = add_scene_plant(builder, scenario)
    observer = builder.AddSystem(MomentumObserver(model, K_I))
    kp, kd, accel = law
    controller = builder.AddSystem(
        InverseDynamicsController(model, [kp] * n, [0.0] * n, [kd] * n, True)
    )
    rng = np.random.default_rng(int(kp))
    reference = builder.AddSystem(TrajectorySource(_spline(rng, n, [accel] * n)))
    target = builder.AddSystem(ConstantVectorSource(np.r_[q_goal, np.zeros(n)]))
    state = plant.get_state_output_port(arm)
    builder.Connect(state, controller.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(
        reference.get_output_port(), controller.get_input_port_desired_acceleration()
    )
    tau = controller.get_output_port_generalized_force()
    builder.Connect(tau, plant.get_actuation_input_port(arm))
    # The continuous plant clamps the actuation at the effort limits: the
    # observer gets the torque the plant applies.
    builder.Connect(
        plant.get_net_actuation_output_port(arm), observer.get_actuation_input_port()
    )
    builder.Connect(state, observer.get_state_input_port())
    tau_K = plant.get_generalized_contact_forces_output_port(arm)
    # Eq. (8)'s filter K_I / (s + K_I), Drake's own block.
    filtered = builder.AddSystem(FirstOrderLowPassFilter(1.0 / K_I, n))
    builder.Connect(tau_K, filtered.get_input_port())
    logs = [
        LogVectorOutput(port, builder, 1e-3)
        for port in (
            observer.get_residual_output_port(),
            filtered.get_output_port(),
            tau_K,
        )
    ]
    diagram = builder.Build()

    def set_state(context):
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), arm, Q0)

    simulator = _simulate(diagram, set_state, 1.0, 1e-6, "runge_kutta3")
    return [log.FindLog(simulator.get_context()).data() for log in logs]


@pytest.mark.parametrize(
    "law", [(100.0, 20.0, 0.0), (400.0, 10.0, 20.0)], ids=["soft_pd", "stiff_noisy"]
)
def test_residual_matches_filtered_contact_torque(law):
    # Two different torque laws: each run's residual equals its own filtered
    # contact torque, within 2 % of the peak |tau_K| on every joint.
    r, filtered, tau_K = _contact_run(law)
    peak = np.abs(tau_K).max(axis=1)
    assert peak.max() > 10.0  # A real contact (Nm).
    error = np.abs(r - filtered).max(axis=1)
    # Joints outboard of the contact see no contact torque: their residual
    # error is measured against the largest peak.
    bound = 0.02 * np.maximum(peak, 0.05 * peak.max())
    assert np.all(error < bound), (error, peak)


# ------------------------------------------------------ detection signals


def test_collision_detection_index():
    r = np.array([0.5, -3.0, 0.2, 0.0, 0.1, 0.3, -0.1])
    r_low = np.array([2, 2, 1, 1, 1, 0.4, 0.4])
    assert collision_detection_index(r, r_low) == pytest.approx(1.5)
    assert collision_detection_index(r, 10.0) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="r_low"):
        collision_detection_index(r, np.r_[r_low[:-1], 0.0])


def test_residual_max():
    assert residual_max([0.5, -3.0, 0.2, 3.0]) == (3.0, 1)
    assert residual_max(np.zeros(3)) == (0.0, 0)
