"""Dynamic terms of the arm model, shared by the observer and the controller.

All functions take the arm-only plant and a context of it whose state has
already been set; the sign conventions are the paper's, eq. (1):
M(q) qdd + C(q, qd) qd + g(q) + f(q, qd) = tau.

Drake has no Coriolis matrix. The observer of eq. (7) needs C^T(q, qd) qd,
which for the Christoffel factorization of C is the gradient of the kinetic
energy, C^T qd = dT/dq = Mdot qd - C qd. :class:`CoriolisTransposeTimesV`
computes it exactly, in closed form, from the bodies' poses (one O(n) pass,
compiled; see its docstring for the derivation); :func:`coriolis_transpose_times_v`
is the (plant, context) form with the evaluator cached per plant, and
:func:`coriolis_transpose_times_v_autodiff` the direct baseline (AutoDiff of
M(q) along qd) used by tests and benchmarks.
"""

import warnings
import weakref

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BodyIndex,
    JointIndex,
    MultibodyForces,
    PrismaticJoint,
    RevoluteJoint,
)
from pydrake.systems.framework import Context

try:
    import lwr_safety._dynamics_kernels as _kernels

    _KERNELS_IMPORT_ERROR = None
except ImportError as error:  # A source tree that was not built.
    _kernels = None
    _KERNELS_IMPORT_ERROR = str(error)

BACKENDS = ("auto", "compiled", "numpy")
"""The backends of :class:`CoriolisTransposeTimesV`."""


def mass_matrix(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """M(q) (kg m^2), n x n, reflected rotor inertias included."""
    return plant.CalcMassMatrix(context)


def gravity(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """g(q) (Nm) in the paper's sign: the torque that holds the arm still."""
    return -plant.CalcGravityGeneralizedForces(context)


def coriolis_times_v(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """C(q, qd) qd (Nm): Coriolis, centrifugal and gyroscopic terms."""
    return plant.CalcBiasTerm(context)


def momentum(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """The generalized momentum p = M(q) qd (Nm s), eq. (5)."""
    return mass_matrix(plant, context) @ plant.GetVelocities(context)


def force_element_forces(
    plant: MultibodyPlant, context: Context, forces: MultibodyForces | None = None
) -> np.ndarray:
    """Generalized forces of all the plant's force elements (Nm), Drake's sign.

    This is the sum, as generalized forces acting on the arm, of gravity,
    joint damping and every other ForceElement the plant models (springs,
    bushings, ...): ``CalcForceElementsContribution`` fills a MultibodyForces
    (gravity is Drake's UniformGravityFieldElement, joint damping is added by
    the joints, -d qd) and ``CalcGeneralizedForces`` maps its body spatial
    forces with J^T. In the paper's sign this is -(g(q) + f(q, qd)). Applied
    input ports and contact are not included.

    Args:
        plant: the finalized plant.
        context: its context, state set.
        forces: optional scratch MultibodyForces of ``plant`` (overwritten),
            to save an allocation.
    """
    if forces is None:
        forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)
    return plant.CalcGeneralizedForces(context, forces)


def dissipative_forces(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """f(q, qd) of eq. (1) (Nm), the paper's sign (on the left-hand side).

    Every non-gravity force element the plant models and the joint damping:
    f = -(force_element_forces - gravity forces), so that for a joint with
    viscous damping d, f = d qd. Gravity is subtracted exactly once (it is a
    force element in Drake). The LWR model has none of these: f = 0.
    """
    return -(
        force_element_forces(plant, context)
        - plant.CalcGravityGeneralizedForces(context)
    )


def _skew_basis() -> np.ndarray:
    """E (3, 9) such that (p @ E).reshape(3, 3) is the skew matrix [p]x."""
    E = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        # [p]x[i, j] = -eps_ijk p_k.
        E[k, i, j] = -1.0
        E[k, j, i] = 1.0
    return E.reshape(3, 9)


def _motion_cross_basis() -> np.ndarray:
    """E (6, 36) with (x @ E).reshape(6, 6) = crf-like map: see below.

    For spatial motion vectors V, S = [w; v] and a spatial force H = [n; f],
    (V x S) . H = sum_jm B[j, m] V_j S_m with B = (H @ E).reshape(6, 6).
    """
    E = np.zeros((6, 6, 6))  # E[i, j, m]: (V x S)_i = sum E[i, j, m] V_j S_m.
    eps = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[i, j, k] = 1.0
        eps[i, k, j] = -1.0
    # (V x S) = [w_V x w_S; w_V x v_S + v_V x w_S].
    E[:3, :3, :3] = eps
    E[3:, :3, 3:] = eps
    E[3:, 3:, :3] = eps
    return E.reshape(6, 36)


_SKEW = _skew_basis()
_MOTION_CROSS = _motion_cross_basis()
_SWAP = np.r_[3:6, 0:3]
_MOTION_CROSS_SWAPPED = _MOTION_CROSS[_SWAP]


class CoriolisTransposeTimesV:
    r"""Exact C^T(q, qd) qd = dT/dq for a tree of 1-dof joints, in one pass.

    Derivation. Express every spatial quantity in the world frame W, about
    the world origin Wo (Plücker coordinates, angular part first). Let S_k be
    the twist of the 1-dof joint k (a revolute axis [a; p x a] through point
    p, or a prismatic direction [0; a]), V_b = sum_{k in anc(b)} S_k qd_k the
    spatial velocity of body b, and I_b its spatial inertia about Wo, so that
    T = 1/2 sum_b V_b^T I_b V_b. Moving joint k rigidly moves the subtree
    sub(k) outboard of it, so for every body b in sub(k)

        dS_j/dq_k = S_k x S_j  (j outboard of k),
        dI_b/dq_k = -(S_k x)^T I_b - I_b (S_k x),

    hence dV_b/dq_k = S_k x (V_b - V_k) with V_k the velocity of joint k's
    child body, and with h_b = I_b V_b

        dT/dq_k = sum_{b in sub(k)} h_b^T (S_k x (V_b - V_k)) - h_b^T (S_k x V_b)
                = (V_k x S_k)^T H_k,   H_k = sum_{b in sub(k)} h_b,

    i.e. the time derivative of the joint twist (V_k x S_k = V_parent x S_k)
    dotted with the spatial momentum of the subtree. This is the "modified
    Newton-Euler" evaluation: a forward pass for the V_b, a backward sum for
    H_k.

    The kinematics are Drake's: a call reads the bodies' poses X_WB from the
    plant (its body-poses output port, cached in the context), and only the
    two passes above are done here. Two backends do them, with the same
    constants and the same formula:

    - ``"compiled"`` (the default): the C++ kernel
      ``lwr_safety._dynamics_kernels``, built when the package is installed;
      plain loops over the bodies, about 1 us for the LWR, so that a call
      costs mostly the pose query.
    - ``"numpy"``: the passes as dense products with constant ancestor
      matrices, vectorised over the bodies (about twenty numpy operations,
      whatever n). Used when the compiled kernel is missing (a source tree
      that was not built), and kept as a second, independent implementation
      for the tests.

    Rotor (reflected) inertias add a constant to M(q) and nothing to dT/dq.
    The bodies' mass properties are read from the plant's default context
    when the evaluator is built: a context whose mass parameters were changed
    afterwards is not supported.

    Args:
        plant: a finalized MultibodyPlant whose joints with degrees of freedom
            are all revolute or prismatic (any tree, welds allowed).
        backend: ``"compiled"``, ``"numpy"``, or ``"auto"`` (compiled if the
            kernel was built, numpy otherwise).

    Raises:
        ValueError: for a plant with another kind of mobile joint (floating
            bases, ball joints, ...) or a free body, or an unknown backend.
        ImportError: ``backend="compiled"`` and the kernel was not built.
    """

    def __init__(self, plant: MultibodyPlant, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(
                f"backend must be one of {', '.join(map(repr, BACKENDS))}, "
                f"not {backend!r}"
            )
        if backend == "auto":
            backend = "compiled" if _kernels is not None else "numpy"
            if _kernels is None:
                warnings.warn(
                    f"lwr_safety's compiled kernel is missing "
                    f"({_KERNELS_IMPORT_ERROR}): C^T qd uses the numpy route, "
                    f"2-3x slower, same values. Importing a checkout that was "
                    f"not built? Install it (pip install -e .) or run from "
                    f"another folder.",
                    RuntimeWarning,
                    stacklevel=2,
                )
        if backend == "compiled" and _kernels is None:
            raise ImportError(
                "the compiled kernel lwr_safety._dynamics_kernels was not built "
                f"({_KERNELS_IMPORT_ERROR}); reinstall the package with a C++ "
                "compiler (pip install .), or use backend='numpy'"
            )
        if not plant.is_finalized():
            raise ValueError("CoriolisTransposeTimesV needs a finalized plant")
        self._plant = weakref.proxy(plant)
        context = plant.CreateDefaultContext()
        nv = plant.num_velocities()
        # Inboard joint of every body (child -> joint).
        inboard = {}
        for j in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(j))
            inboard[int(joint.child_body().index())] = joint
        # Joints with dofs, in velocity order.
        joints = []
        for j in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(j))
            if joint.num_velocities() == 0:
                continue
            if not isinstance(joint, RevoluteJoint | PrismaticJoint):
                raise ValueError(
                    f"CoriolisTransposeTimesV supports revolute and prismatic "
                    f"joints only; joint '{joint.name()}' is a "
                    f"{joint.type_name()} joint"
                )
            joints.append(joint)
        joints.sort(key=lambda jt: jt.velocity_start())
        if [jt.velocity_start() for jt in joints] != list(range(nv)):
            raise ValueError("the plant's velocities are not one per 1-dof joint")

        def ancestors(body):
            row = np.zeros(nv)
            index = int(body.index())
            while index != 0:
                if index not in inboard:
                    raise ValueError(f"body '{body.name()}' has no inboard joint")
                joint = inboard[index]
                if joint.num_velocities() == 1:
                    row[joint.velocity_start()] = 1.0
                index = int(joint.parent_body().index())
            return row

        # Bodies: the child of each joint in velocity order first, then the
        # other moving bodies (welded to a moving body); bodies fixed to the
        # world carry no kinetic energy and are left out.
        bodies = [jt.child_body() for jt in joints]
        for i in range(1, plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            if any(body.index() == b.index() for b in bodies):
                continue
            if ancestors(body).any():
                bodies.append(body)
        self._anc = np.array([ancestors(b) for b in bodies]).reshape(len(bodies), nv)
        self._desc = self._anc.T.copy()  # desc[k, b] = 1 if b is in sub(k).
        # Joint twist in the child body frame C, about Co.
        S_C = np.zeros((nv, 6))
        for k, jt in enumerate(joints):
            X_CM = jt.frame_on_child().CalcPoseInBodyFrame(context)
            if isinstance(jt, RevoluteJoint):
                a_C = X_CM.rotation().multiply(jt.revolute_axis())
                S_C[k, :3] = a_C
                S_C[k, 3:] = np.cross(X_CM.translation(), a_C)
            else:
                S_C[k, 3:] = X_CM.rotation().multiply(jt.translation_axis())
        self._S_C = S_C[:, :, None]
        # Spatial inertias about Bo, in B (6 x 6, angular first).
        self._I_B = np.array(
            [
                b.CalcSpatialInertiaInBodyFrame(context).CopyToFullMatrix6()
                for b in bodies
            ]
        ).reshape(len(bodies), 6, 6)
        self._I_B_swapped = self._I_B[:, _SWAP][:, :, _SWAP]
        self._body_indices = [int(b.index()) for b in bodies]
        self._nv = nv
        self._nb = len(bodies)
        self.backend = backend
        self._kernel = None
        if backend == "compiled" and nv > 0:
            self._kernel = _kernels.KineticEnergyGradient(self._anc, S_C, self._I_B)

    def __call__(self, context: Context, v: np.ndarray | None = None) -> np.ndarray:
        """C^T(q, qd) qd (Nm) at the state stored in ``context``.

        Args:
            context: a context of the plant.
            v: the plant's velocities, if the caller has them already (saves
                a query); None reads them from ``context``.
        """
        nv, nb = self._nv, self._nb
        if nv == 0:
            return np.zeros(0)
        plant = self._plant
        if v is None:
            v = plant.GetVelocities(context)
        elif np.shape(v) != (nv,):
            raise ValueError(f"v must have shape ({nv},), not {np.shape(v)}")
        X_WB = plant.get_body_poses_output_port().Eval(context)
        A = np.array([X_WB[i].GetAsMatrix34() for i in self._body_indices])
        if self._kernel is not None:
            return self._kernel(A, v)
        R_WB = A[:, :, :3]
        P = (A[:, :, 3] @ _SKEW).reshape(nb, 3, 3)
        # X_b maps a motion [w; v] of body b, in B about Bo, to W about Wo.
        # Its inverse transpose, which maps forces the same way, is
        # Xf_b = Pi X_b Pi with Pi the swap of the angular and linear halves.
        X = np.zeros((nb, 6, 6))
        X[:, :3, :3] = R_WB
        X[:, 3:, 3:] = R_WB
        X[:, 3:, :3] = P @ R_WB
        # Joint twists and the body velocities V_b (forward pass).
        S = (X[:nv] @ self._S_C)[:, :, 0]
        V = (self._anc * v) @ S
        # Momenta h_b = Xf I_B Xf^T V_b = Pi X (Pi I_B Pi) X^T Pi V_b; the
        # outer Pi is folded into _MOTION_CROSS_SWAPPED.
        h = X @ (self._I_B_swapped @ (X.transpose(0, 2, 1) @ V[:, _SWAP, None]))
        H = self._desc @ h[:, :, 0]  # Subtree momenta (backward pass), swapped.
        # (V_k x S_k) . H_k.
        B = (H @ _MOTION_CROSS_SWAPPED).reshape(nv, 6, 6)
        return ((V[:nv, None, :] @ B) @ S[:, :, None]).reshape(nv)


_evaluators: "weakref.WeakKeyDictionary[MultibodyPlant, CoriolisTransposeTimesV]" = (
    weakref.WeakKeyDictionary()
)


def _once_per_plant(cache: weakref.WeakKeyDictionary, plant: MultibodyPlant, make):
    """``cache[plant]``, made by ``make(plant)`` the first time it is asked for."""
    value = cache.get(plant)
    if value is None:
        value = make(plant)
        cache[plant] = value
    return value


def coriolis_transpose_evaluator(plant: MultibodyPlant) -> CoriolisTransposeTimesV:
    """The :class:`CoriolisTransposeTimesV` of ``plant``, built once and cached."""
    return _once_per_plant(_evaluators, plant, CoriolisTransposeTimesV)


def coriolis_transpose_times_v(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """C^T(q, qd) qd (Nm), exact, the fast route (see CoriolisTransposeTimesV).

    C is the Christoffel factorization (the one for which Mdot - 2C is skew),
    so C^T qd = dT/dq = Mdot qd - C qd, the term of the residual, eq. (7).
    """
    return coriolis_transpose_evaluator(plant)(context)


class _AutoDiffBaseline:
    """AutoDiff copy of a plant and a context of it, built once per plant."""

    def __init__(self, plant: MultibodyPlant):
        self.plant = plant.ToAutoDiffXd()
        self.context = self.plant.CreateDefaultContext()


_autodiff: "weakref.WeakKeyDictionary[MultibodyPlant, _AutoDiffBaseline]" = (
    weakref.WeakKeyDictionary()
)


def _autodiff_baseline(plant: MultibodyPlant) -> _AutoDiffBaseline:
    """The AutoDiff copy of ``plant``, made once per plant."""
    return _once_per_plant(_autodiff, plant, _AutoDiffBaseline)


def coriolis_transpose_times_v_autodiff(
    plant: MultibodyPlant, context: Context
) -> np.ndarray:
    """C^T(q, qd) qd (Nm), the direct baseline: AutoDiff of M(q) along qd.

    q is seeded with the single derivative direction qd, so the derivative of
    M(q) is Mdot; then C^T qd = Mdot qd - C qd with C qd from CalcBiasTerm.
    Exact to rounding; slow (an AutoDiff mass matrix). For tests and
    benchmarks. Assumes qdot = v (revolute and prismatic joints).
    """
    baseline = _autodiff_baseline(plant)
    q = plant.GetPositions(context)
    v = plant.GetVelocities(context)
    baseline.plant.SetPositions(baseline.context, InitializeAutoDiff(q, v[:, None]))
    M = baseline.plant.CalcMassMatrix(baseline.context)
    n = v.size
    Mdot = ExtractGradient(M.reshape(-1)).reshape(n, n)
    return Mdot @ v - plant.CalcBiasTerm(context)


def coriolis_matrix_christoffel(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """C(q, qd) (Nm s/rad) from the Christoffel symbols of M(q), n x n.

    The explicit route: dM/dq by AutoDiff (n derivative directions), then
    C_ij = sum_k c_ijk qd_k with c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2.
    It satisfies Mdot = C + C^T, eq. (2), so C^T qd is the term of eq. (7).
    The "direct" evaluation that the paper's modified Newton-Euler beats; for
    tests and benchmarks. Assumes qdot = v (revolute and prismatic joints).
    """
    baseline = _autodiff_baseline(plant)
    q = plant.GetPositions(context)
    v = plant.GetVelocities(context)
    n = v.size
    baseline.plant.SetPositions(baseline.context, InitializeAutoDiff(q))
    M = baseline.plant.CalcMassMatrix(baseline.context)
    dM = ExtractGradient(M.reshape(-1)).reshape(n, n, n)  # dM[i, j, k] = dM_ij/dq_k
    christoffel = 0.5 * (dM + dM.transpose(0, 2, 1) - dM.transpose(2, 1, 0))
    return christoffel @ v
