"""Model identification: the regressor, the excitation's processing and the
estimate, against Pinocchio, analytic filters and the simulated arm."""

import dataclasses as dc
import math

import numpy as np
import pinocchio as pin
import pytest
from helpers import pinocchio_model
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    JacobianWrtVariable,
    RotationalInertia,
    SpatialInertia,
)

from lwr_safety import identification as ident
from lwr_safety.model_error import ModelErrorConfig, robot_model
from lwr_safety.plant import RobotConfig, add_arm, arm_model_path, make_arm_plant
from lwr_safety.scenario import PAPER_EFFORT_LIMITS, Scenario
from lwr_safety.systems.joint_sensing import SensingConfig

pytestmark = pytest.mark.unit

# Pinocchio's dynamic parameters: m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz.
_FROM_PINOCCHIO = [0, 1, 2, 3, 4, 6, 9, 5, 7, 8]


def _arm_without_rotors():
    return make_arm_plant(dc.replace(RobotConfig(), reflected_inertia=[0.0] * 7))


def _states(count, seed):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-1.5, 1.5, (count, 7)),
        rng.uniform(-2, 2, (count, 7)),
        rng.uniform(-5, 5, (count, 7)),
    )


def test_regressor_is_pinocchios_and_gives_drakes_inverse_dynamics():
    plant = _arm_without_rotors()
    q, v, a = _states(4, 0)
    Y = ident.inertial_regressor(plant, q, v, a)
    model = pinocchio_model(arm_model_path())
    data = model.createData()
    assert model.nv == 7
    for k in range(len(q)):
        expected = pin.computeJointTorqueRegressor(model, data, q[k], v[k], a[k])
        # Drake's columns in Pinocchio's order, link by link.
        ours = Y[k].reshape(7, 7, 10)
        theirs = expected.reshape(7, 7, 10)[:, :, _FROM_PINOCCHIO]
        np.testing.assert_allclose(ours, theirs, atol=1e-7 * np.abs(theirs).max())
    context = plant.CreateDefaultContext()
    pi = np.concatenate(
        [
            ident.standard_parameters(b.CalcSpatialInertiaInBodyFrame(context))
            for b in ident.link_bodies(plant)
        ]
    )
    tau = ident.inverse_dynamics(plant, context, q, v, a)
    np.testing.assert_allclose(np.einsum("kij,j->ki", Y, pi), tau, atol=1e-9)


def test_parallel_axis_and_its_jacobian():
    rng = np.random.default_rng(1)
    M = SpatialInertia.MakeFromCentralInertia(
        2.0, np.array([0.05, -0.02, 0.1]), RotationalInertia(0.03, 0.02, 0.025)
    )
    pi = ident.standard_parameters(M)
    I_o = M.CalcRotationalInertia().CopyToFullMatrix3()
    assert pi[4] == pytest.approx(I_o[0, 0]) and pi[9] == pytest.approx(I_o[1, 2])
    phi = ident.standard_to_central(pi)
    np.testing.assert_allclose(phi[4:7], [0.03, 0.02, 0.025], atol=1e-12)
    np.testing.assert_allclose(ident.central_to_standard(phi)[0], pi, atol=1e-12)
    J = ident.central_to_standard(phi)[1]
    for _ in range(3):
        d = rng.normal(size=10) * 1e-6
        change = ident.central_to_standard(phi + d)[0] - pi
        np.testing.assert_allclose(change, J @ d, atol=1e-10)


def test_physical_central_inertia_projects_only_what_no_body_has():
    valid = np.array([0.02, 0.03, 0.04, 0.001, 0.0, -0.002])
    np.testing.assert_allclose(ident.physical_central_inertia(valid), valid, atol=1e-15)
    # Principal moments 0.01, 0.01, 0.05: no body (0.05 > 0.01 + 0.01).
    fixed = ident.physical_central_inertia([0.01, 0.01, 0.05, 0, 0, 0])
    np.testing.assert_allclose(fixed, [0.01, 0.01, 0.02, 0, 0, 0], atol=1e-15)
    assert ident.spatial_inertia([1.0, 0, 0, 0, *fixed]).IsPhysicallyValid()
    with pytest.raises(ident.IdentificationError, match="not a body"):
        ident.spatial_inertia([1.0, 0, 0, 0, 0.01, 0.01, 0.05, 0, 0, 0])


def test_zero_phase_lowpass_keeps_slow_signals_in_phase_and_stops_fast_ones():
    T = 1e-3
    t = np.arange(4000) * T
    slow = np.sin(2 * math.pi * 2.0 * t)
    fast = np.sin(2 * math.pi * 150.0 * t)
    out = ident.zero_phase_lowpass(np.c_[slow, fast], 20.0, T)
    middle = slice(1000, 3000)
    # Butterworth, twice: gain 1 / (1 + (f / fc)^4) at 2 Hz, no phase.
    np.testing.assert_allclose(out[middle, 0], slow[middle] / (1 + 0.1**4), atol=2e-3)
    assert np.abs(out[middle, 1]).max() < 1e-3


def test_excitation_motion_stays_within_its_bounds():
    limits = np.array([1.92, 1.92, 2.23, 2.23, 3.56, 3.21, 3.21])
    t = np.arange(0, ident.EXCITATION_DURATION, 1e-3)
    q, qd, qdd = ident.excitation_motion(t, limits, seed=4)
    center = np.asarray(ident.EXCITATION_CENTER)
    assert np.all(np.abs(q - center) <= ident.EXCITATION_AMPLITUDE + 1e-12)
    assert np.all(np.abs(qd) <= ident.EXCITATION_SPEED_FRACTION * limits + 1e-12)
    # The derivatives are those of q.
    np.testing.assert_allclose(np.gradient(q, 1e-3, axis=0)[1:-1], qd[1:-1], atol=1e-4)
    np.testing.assert_allclose(
        np.gradient(qd, 1e-3, axis=0)[1:-1], qdd[1:-1], atol=1e-3
    )


def _real_robot(seed, payload=0.0):
    return Scenario(
        robot=RobotConfig(),
        sensing=SensingConfig(
            seed=seed,
            encoder_resolution=2.4e-6,
            torque_noise=[0.0025 * lim for lim in PAPER_EFFORT_LIMITS],
            torque_delay=True,
        ),
        model_error=ModelErrorConfig(
            seed=seed,
            inertia=0.1,
            reflected_inertia=0.1,
            friction=True,
            friction_error=0.1,
            payload_mass=payload,
            payload_com=[0.02, -0.01, 0.04],
        ),
    )


def test_identification_recovers_the_simulated_arms_torques():
    scenario = _real_robot(3, payload=0.5)
    model = ident.identify(scenario)
    assert model is ident.identify(scenario)  # identified once per arm
    # Ground truth: the simulated plant (its payload, rotor inertias and
    # friction), on a motion other than the one identified from.
    plant = ident._simulated_arm(scenario)
    t = np.arange(0, 6.0, 0.01)
    limits = plant.GetVelocityUpperLimits()
    q, v, a = ident.excitation_motion(t, limits, seed=99)
    from lwr_safety.model_error import friction_coefficients
    from lwr_safety.systems.joint_friction import friction_torque

    true_viscous, true_coulomb = friction_coefficients(scenario.model_error)
    velocity = scenario.model_error.friction_velocity
    expected = ident.inverse_dynamics(plant, plant.CreateDefaultContext(), q, v, a)
    expected -= friction_torque(v, true_viscous, true_coulomb, velocity)

    def error(robot, text, viscous, coulomb):
        arm = make_arm_plant(robot, text)
        tau = ident.inverse_dynamics(arm, arm.CreateDefaultContext(), q, v, a)
        tau -= friction_torque(v, viscous, coulomb, velocity)
        return np.sqrt(np.mean((tau - expected) ** 2, axis=0))

    prior_scenario = dc.replace(
        scenario, model_error=dc.replace(scenario.model_error, identified=False)
    )
    prior = error(
        *robot_model(prior_scenario),
        *friction_coefficients(scenario.model_error, with_error=False),
    )
    identified_scenario = dc.replace(
        scenario, model_error=dc.replace(scenario.model_error, identified=True)
    )
    after = error(*robot_model(identified_scenario), model.viscous, model.coulomb)
    # The prior knows of no payload. The torque error falls tenfold, and on
    # every joint fivefold or under 0.05 Nm (a tenth of the torque noise).
    assert np.linalg.norm(after) < np.linalg.norm(prior) / 10, (prior, after)
    assert np.all(after < np.maximum(prior / 5, 0.05)), (prior, after)
    np.testing.assert_allclose(model.viscous, true_viscous, rtol=0.05)
    np.testing.assert_allclose(model.coulomb, true_coulomb, rtol=0.05)
    np.testing.assert_allclose(
        model.reflected_inertia, RobotConfig().reflected_inertia, rtol=0.05
    )
    for pi in model.link_parameters:
        assert ident.spatial_inertia(pi).IsPhysicallyValid()


def test_identified_field_gives_the_robots_model_and_the_observers_friction():
    from lwr_safety.diagram import build_diagram
    from lwr_safety.model_error import friction_coefficients, model_friction

    scenario = _real_robot(5)
    scenario = dc.replace(
        scenario,
        model_error=dc.replace(scenario.model_error, identified=True),
        observer=dc.replace(scenario.observer, period=1e-3, friction=True),
        controller=dc.replace(scenario.controller, period=1e-3),
    )
    model = ident.identify(scenario)
    robot, text = robot_model(scenario)
    # The reflected inertias and the links' parameters are the identified
    # ones, not the erroneous model's.
    prior, _ = robot_model(
        dc.replace(
            scenario, model_error=dc.replace(scenario.model_error, identified=False)
        )
    )
    assert robot.reflected_inertia != prior.reflected_inertia
    np.testing.assert_allclose(robot.reflected_inertia, model.reflected_inertia)
    plant = make_arm_plant(robot, text)
    context = plant.CreateDefaultContext()
    for body, pi in zip(ident.link_bodies(plant), model.link_parameters, strict=True):
        np.testing.assert_allclose(
            ident.standard_parameters(body.CalcSpatialInertiaInBodyFrame(context)),
            pi,
            atol=1e-12,
        )
    # The observer's friction model: identified, not Jubien's.
    viscous, coulomb = model_friction(scenario)
    np.testing.assert_array_equal(coulomb, model.coulomb)
    assert not np.allclose(
        coulomb, friction_coefficients(scenario.model_error, with_error=False)[1]
    )
    _, parts = build_diagram(scenario)
    np.testing.assert_array_equal(parts.observer._friction.keywords["coulomb"], coulomb)


@pytest.mark.parametrize("delay", [False, True])
def test_identification_pairs_a_late_torque_with_its_instant(delay):
    # Noise-free records, late actuators or not: the reflected inertias
    # come out within 0.5 % (pairing a late torque with the positions of
    # its record, not of its action, biases them by 1-2 %).
    scenario = _real_robot(3)
    scenario = dc.replace(
        scenario,
        sensing=dc.replace(
            scenario.sensing,
            encoder_resolution=0.0,
            torque_noise=[0.0] * 7,
            torque_delay=delay,
        ),
    )
    model = ident.identify(scenario)
    np.testing.assert_allclose(
        model.reflected_inertia, RobotConfig().reflected_inertia, rtol=5e-3
    )


def test_simulated_arm_is_the_scenes_arm_with_its_payload():
    scenario = _real_robot(2, payload=1.0)
    p_EP = np.array([0.02, -0.01, 0.04])
    plant = ident._simulated_arm(scenario)
    reference = MultibodyPlant(0.0)
    add_arm(reference, scenario.robot)
    reference.Finalize()
    context, ref_context = (
        plant.CreateDefaultContext(),
        reference.CreateDefaultContext(),
    )
    q = np.linspace(-1, 1, 7)
    plant.SetPositions(context, q)
    reference.SetPositions(ref_context, q)
    # The payload adds the generalized force J_P^T m g of its weight.
    J = reference.CalcJacobianTranslationalVelocity(
        ref_context,
        JacobianWrtVariable.kV,
        reference.GetFrameByName("lwr_link_7"),
        p_EP,
        reference.world_frame(),
        reference.world_frame(),
    )
    weight = J.T @ np.array([0.0, 0.0, -1.0 * 9.81])
    np.testing.assert_allclose(
        plant.CalcGravityGeneralizedForces(context)
        - reference.CalcGravityGeneralizedForces(ref_context),
        weight,
        atol=1e-9,
    )
