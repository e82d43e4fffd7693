"""Tests of lwr_safety.dynamics against Pinocchio, AutoDiff and the plant."""

import hashlib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import (
    ACROBOT,
    BRANCHED_TREE,
    TEST_ROBOT,
    drake_plant,
    pinocchio_model,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteSpring, SpatialInertia

from lwr_safety import dynamics
from lwr_safety.plant import arm_model_path, make_arm_plant

pytestmark = pytest.mark.unit


def _plant(path):
    """The LWR as the project builds it, or another model file's plant."""
    return make_arm_plant() if path == arm_model_path() else drake_plant(path)


def _random_states(n, count, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-3, 3, (count, n))


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


def _velocity_permutation(plant, model):
    """perm with v_drake = v_pinocchio[perm], matched by joint name."""
    perm = np.empty(model.nv, dtype=int)
    for joint_id in range(1, model.njoints):
        name = model.names[joint_id]
        perm[plant.GetJointByName(name).velocity_start()] = model.idx_vs[joint_id]
    return perm


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize(
    "path", [arm_model_path(), ACROBOT, TEST_ROBOT, BRANCHED_TREE], ids=str
)
def test_coriolis_transpose_matches_pinocchio(path, backend):
    plant = _plant(path)
    context = plant.CreateDefaultContext()
    model = pinocchio_model(path, continuous_as_revolute=True)
    data = model.createData()
    assert model.nv == plant.num_velocities()
    perm = _velocity_permutation(plant, model)
    evaluator = dynamics.CoriolisTransposeTimesV(plant, backend=backend)
    assert evaluator.backend == backend
    qs, vs = _random_states(model.nv, 50, seed=3)
    worst = 0.0
    for q, v in zip(qs, vs, strict=True):
        plant.SetPositions(context, q[perm])
        plant.SetVelocities(context, v[perm])
        expected = (pin.computeCoriolisMatrix(model, data, q, v).T @ v)[perm]
        # The Pinocchio and Drake models agree (same file): check M too.
        np.testing.assert_allclose(
            pin.crba(model, data, q)[np.ix_(perm, perm)],
            plant.CalcMassMatrix(context),
            atol=1e-10,
        )
        worst = max(worst, _rel(evaluator(context), expected))
    assert worst < 1e-9


def test_compiled_kernel_is_built_and_used_by_default():
    # The package's install builds the C++ kernel; the default route uses it
    # (a failed build would otherwise pass silently on the numpy route).
    evaluator = dynamics.coriolis_transpose_evaluator(make_arm_plant())
    assert evaluator.backend == "compiled", (
        f"{dynamics.__file__} has no compiled kernel "
        f"({dynamics._KERNELS_IMPORT_ERROR}): run the tests with `pytest` on an "
        f"installed package, or install it editable (pip install -e .)"
    )


def test_backend_errors_name_the_choices():
    with pytest.raises(ValueError, match="'auto', 'compiled', 'numpy'.*'fortran'"):
        dynamics.CoriolisTransposeTimesV(make_arm_plant(), backend="fortran")


def test_kernel_refuses_misshaped_input():
    plant = make_arm_plant()
    evaluator = dynamics.CoriolisTransposeTimesV(plant, backend="compiled")
    with pytest.raises(ValueError, match=r"v must have shape \(7,\), not \(6,\)"):
        evaluator._kernel(np.zeros((7, 3, 4)), np.zeros(6))
    with pytest.raises(ValueError, match=r"poses must have shape \(7, 3, 4\)"):
        evaluator._kernel(np.zeros((7, 4, 4)), np.zeros(7))


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_both_backends_refuse_a_misshaped_velocity(backend):
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    evaluator = dynamics.CoriolisTransposeTimesV(plant, backend=backend)
    with pytest.raises(ValueError, match=r"v must have shape \(7,\), not \(7, 1\)"):
        evaluator(context, np.ones((7, 1)))


def test_compiled_kernel_is_built_from_the_checkout_source():
    # An editable install does not rebuild the kernel when its source changes:
    # the build records the hash of the source it compiled.
    from lwr_safety import _dynamics_kernels

    source = Path(__file__).parents[1] / "src" / "lwr_safety" / "_dynamics_kernels.cpp"
    expected = hashlib.sha256(source.read_bytes()).hexdigest()
    assert _dynamics_kernels.source_sha256 == expected, (
        "the compiled kernel is stale: rebuild it (pip install -e . or pip install .)"
    )


@pytest.mark.parametrize(
    "path", [arm_model_path(), ACROBOT, TEST_ROBOT, BRANCHED_TREE], ids=str
)
def test_fast_equals_autodiff_baseline(path):
    plant = _plant(path)
    context = plant.CreateDefaultContext()
    qs, vs = _random_states(plant.num_velocities(), 50, seed=4)
    for q, v in zip(qs, vs, strict=True):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        fast = dynamics.coriolis_transpose_times_v(plant, context)
        slow = dynamics.coriolis_transpose_times_v_autodiff(plant, context)
        assert _rel(fast, slow) < 1e-9


def test_first_joint_is_cyclic_and_factorization_matches():
    # C^T v = dT/dq: the first joint of a fixed-base arm with a vertical
    # first axis is cyclic. And Pinocchio's C (for which Mdot = C + C^T) gives
    # Drake's C v: the two use the same factorization.
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    model = pinocchio_model(arm_model_path())
    data = model.createData()
    q, v = _random_states(7, 1, seed=5)
    plant.SetPositions(context, q[0])
    plant.SetVelocities(context, v[0])
    ctv = dynamics.coriolis_transpose_times_v(plant, context)
    assert abs(ctv[0]) < 1e-12 * np.linalg.norm(ctv)
    C = pin.computeCoriolisMatrix(model, data, q[0], v[0])
    assert _rel(C @ v[0], plant.CalcBiasTerm(context)) < 1e-9


def test_dissipative_forces_acrobot_damping():
    plant = drake_plant(ACROBOT)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, [0.3, -0.7])
    plant.SetVelocities(context, [1.5, -2.0])
    damping = np.array(
        [plant.GetJointByName(name).default_damping() for name in ("shoulder", "elbow")]
    )
    assert np.all(damping > 0)
    np.testing.assert_allclose(
        dynamics.dissipative_forces(plant, context), damping * [1.5, -2.0], rtol=1e-12
    )
    # Gravity is not double counted: force elements = -(g + f).
    np.testing.assert_allclose(
        dynamics.force_element_forces(plant, context),
        -(dynamics.gravity(plant, context) + damping * [1.5, -2.0]),
        rtol=1e-12,
    )


def test_dissipative_forces_include_other_force_elements():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    elbow = plant.GetJointByName("elbow")
    plant.AddForceElement(RevoluteSpring(elbow, nominal_angle=0.2, stiffness=3.0))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, [0.1, 0.5])
    plant.SetVelocities(context, [0.0, 0.0])
    f = dynamics.dissipative_forces(plant, context)
    np.testing.assert_allclose(f, [0.0, 3.0 * (0.5 - 0.2)], atol=1e-12)


def test_lwr_has_no_dissipative_forces():
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    plant.SetVelocities(context, np.ones(7))
    np.testing.assert_array_equal(dynamics.dissipative_forces(plant, context), 0.0)


def test_rejects_floating_body():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    instance = plant.AddModelInstance("free")
    plant.AddRigidBody("free", instance, SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.Finalize()
    with pytest.raises(ValueError, match="revolute and prismatic"):
        dynamics.CoriolisTransposeTimesV(plant)


@pytest.mark.parametrize("path", [arm_model_path(), ACROBOT, TEST_ROBOT], ids=str)
def test_christoffel_matrix_is_a_valid_factorization(path):
    """The explicit C: C qd is Drake's bias term, Mdot = C + C^T (eq. 2), and
    C^T qd equals Pinocchio's."""
    plant = _plant(path)
    context = plant.CreateDefaultContext()
    model = pinocchio_model(path, continuous_as_revolute=True)
    data = model.createData()
    qs, vs = _random_states(plant.num_velocities(), 10, seed=8)
    for q, v in zip(qs, vs, strict=True):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        C = dynamics.coriolis_matrix_christoffel(plant, context)
        assert _rel(C @ v, plant.CalcBiasTerm(context)) < 1e-9
        pin.computeAllTerms(model, data, q, v)
        Mdot = pin.computeCoriolisMatrix(model, data, q, v)
        Mdot = Mdot + Mdot.T  # Pinocchio's C also satisfies Mdot = C + C^T
        assert _rel(C + C.T, Mdot) < 1e-9
        expected = pin.computeCoriolisMatrix(model, data, q, v).T @ v
        assert _rel(C.T @ v, expected) < 1e-9


def test_missing_kernel_falls_back_to_numpy_with_a_warning(monkeypatch):
    monkeypatch.setattr(dynamics, "_kernels", None)
    monkeypatch.setattr(dynamics, "_KERNELS_IMPORT_ERROR", "No module named x")
    plant = make_arm_plant()
    with pytest.warns(RuntimeWarning, match="compiled kernel is missing.*numpy"):
        evaluator = dynamics.CoriolisTransposeTimesV(plant)
    assert evaluator.backend == "numpy"
    with pytest.raises(ImportError, match="No module named x.*backend='numpy'"):
        dynamics.CoriolisTransposeTimesV(plant, backend="compiled")
