"""Tests of lwr_safety.dynamics.ArmDynamics (the compiled model) against Drake."""

import numpy as np
import pytest
from helpers import ACROBOT, BRANCHED_TREE, TEST_ROBOT, drake_plant
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    RevoluteSpring,
    SpatialInertia,
)

from lwr_safety import dynamics
from lwr_safety.plant import make_arm_plant
from lwr_safety.scenario import RobotConfig

pytestmark = pytest.mark.unit

LWR_REFLECTED_INERTIA = [3.18, 3.28, 2.01, 1.92, 0.776, 0.391, 0.399]


def _lwr_reflected():
    return make_arm_plant(RobotConfig(reflected_inertia=LWR_REFLECTED_INERTIA))


# (plant factory, task frame body) for each model.
MODELS = {
    "lwr": (make_arm_plant, "lwr_link_7"),
    "lwr_reflected": (_lwr_reflected, "lwr_link_7"),
    "acrobot": (lambda: drake_plant(ACROBOT), "lower_link"),
    "three_link_prismatic": (lambda: drake_plant(TEST_ROBOT), "link3"),
    # The frame on a body welded to a moving one.
    "branched_tree": (lambda: drake_plant(BRANCHED_TREE), "tool_a"),
    "branched_tree_slider": (lambda: drake_plant(BRANCHED_TREE), "slider_b"),
}


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


@pytest.mark.parametrize("name", MODELS)
def test_every_term_matches_drake(name):
    make, body_name = MODELS[name]
    plant = make()
    frame_E = plant.GetBodyByName(body_name).body_frame()
    model = dynamics.ArmDynamics(plant, frame_E)
    reference_ctv = dynamics.CoriolisTransposeTimesV(plant, backend="numpy")
    context = plant.CreateDefaultContext()
    frame_W = plant.world_frame()
    n = plant.num_velocities()
    rng = np.random.default_rng(11)
    worst = {}
    for _ in range(30):
        q, v = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        terms = model.calc(q, v)
        expected = {
            "M": plant.CalcMassMatrix(context),
            "g": -plant.CalcGravityGeneralizedForces(context),
            "Cv": plant.CalcBiasTerm(context),
            "CTv": reference_ctv(context),
            "f": dynamics.dissipative_forces(plant, context),
            "X_WE": frame_E.CalcPoseInWorld(context).GetAsMatrix34(),
            "J": plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kV, frame_E, np.zeros(3), frame_W, frame_W
            ),
            "A_bias": plant.CalcBiasSpatialAcceleration(
                context, JacobianWrtVariable.kV, frame_E, np.zeros(3), frame_W, frame_W
            ).get_coeffs(),
        }
        for key, value in expected.items():
            if np.linalg.norm(value) == 0:
                np.testing.assert_array_equal(terms[key], 0.0)
                continue
            worst[key] = max(worst.get(key, 0.0), _rel(terms[key], value))
    assert max(worst.values()) < 1e-12, worst


def test_reflected_inertia_is_on_the_diagonal():
    q = np.linspace(-1, 1, 7)
    M0 = dynamics.ArmDynamics(make_arm_plant()).calc(q, np.zeros(7))["M"]
    M1 = dynamics.ArmDynamics(_lwr_reflected()).calc(q, np.zeros(7))["M"]
    np.testing.assert_allclose(M1 - M0, np.diag(LWR_REFLECTED_INERTIA), atol=1e-12)


def test_frame_offset_from_its_body():
    # A task frame that is not a body frame: X_BE is carried into the kernel.
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    body = plant.GetBodyByName("lower_link")
    X_BE = RigidTransform(RollPitchYaw(0.3, -0.2, 0.9), [0.1, -0.05, 0.4])
    frame_E = plant.AddFrame(FixedOffsetFrame("tip", body.body_frame(), X_BE))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    q, v = np.array([0.4, -1.1]), np.array([2.0, -0.5])
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    terms = dynamics.ArmDynamics(plant, frame_E).calc(q, v)
    frame_W = plant.world_frame()
    np.testing.assert_allclose(
        terms["X_WE"], frame_E.CalcPoseInWorld(context).GetAsMatrix34(), atol=1e-14
    )
    J = plant.CalcJacobianSpatialVelocity(
        context, JacobianWrtVariable.kV, frame_E, np.zeros(3), frame_W, frame_W
    )
    np.testing.assert_allclose(terms["J"], J, atol=1e-14)
    A = plant.CalcBiasSpatialAcceleration(
        context, JacobianWrtVariable.kV, frame_E, np.zeros(3), frame_W, frame_W
    ).get_coeffs()
    np.testing.assert_allclose(terms["A_bias"], A, atol=1e-13)


def test_refuses_other_force_elements_and_joints():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    plant.AddForceElement(
        RevoluteSpring(plant.GetJointByName("elbow"), nominal_angle=0.2, stiffness=3.0)
    )
    plant.Finalize()
    with pytest.raises(dynamics.UnsupportedPlantError, match="other force element"):
        dynamics.ArmDynamics(plant)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    instance = plant.AddModelInstance("free")
    plant.AddRigidBody("free", instance, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.Finalize()
    with pytest.raises(dynamics.UnsupportedPlantError, match="qdot = v|revolute"):
        dynamics.ArmDynamics(plant)


def test_kernel_refuses_misshaped_state():
    model = dynamics.ArmDynamics(make_arm_plant())
    with pytest.raises(ValueError, match=r"q must have shape \(7,\), not \(6,\)"):
        model.calc(np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match=r"v must have shape \(7,\), not \(7, 1\)"):
        model.calc(np.zeros(7), np.zeros((7, 1)))


def test_shared_passes_serve_only_their_own_state():
    # Two models of one plant sharing their passes (the observer's, without a
    # task frame, and the controller's), called in turns at alternating and
    # repeated states: every term is the plant's at the state asked for.
    plant = _lwr_reflected()
    frame_E = plant.GetBodyByName("lwr_link_7").body_frame()
    observer, controller = (
        dynamics.ArmDynamics(plant),
        dynamics.ArmDynamics(plant, frame_E),
    )
    controller.kernel.share_dynamics(observer.kernel)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    states = [(rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7)) for _ in range(3)]
    # The second state again with one velocity's sign flipped on a zero.
    states.append((states[1][0], np.where(np.arange(7) == 2, 0.0, states[1][1])))
    states.append((states[3][0], np.where(np.arange(7) == 2, -0.0, states[3][1])))
    sequence = [0, 0, 1, 0, 2, 2, 1, 3, 4, 3]
    for k, i in enumerate(sequence):
        q, v = states[i]
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        M = plant.CalcMassMatrix(context)
        g = plant.CalcGravityGeneralizedForces(context)
        p_beta = (observer if k % 2 else controller).kernel.observer_terms(q, v)
        np.testing.assert_allclose(p_beta[:7], M @ v, rtol=1e-12, atol=1e-12)
        terms = (controller if k % 2 else observer).calc(q, v)
        np.testing.assert_allclose(terms["M"], M, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(terms["g"], -g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            terms["Cv"], plant.CalcBiasTerm(context), rtol=1e-12, atol=1e-12
        )
    X_WE = controller.calc(*states[2])["X_WE"]
    plant.SetPositions(context, states[2][0])
    np.testing.assert_allclose(
        X_WE, frame_E.CalcPoseInWorld(context).GetAsMatrix34(), atol=1e-14
    )


def test_shared_passes_need_the_same_tree():
    lwr = dynamics.ArmDynamics(make_arm_plant())
    with pytest.raises(ValueError, match="trees differ"):
        lwr.kernel.share_dynamics(dynamics.ArmDynamics(_lwr_reflected()).kernel)
    with pytest.raises(ValueError, match="trees differ"):
        lwr.kernel.share_dynamics(dynamics.ArmDynamics(drake_plant(ACROBOT)).kernel)
