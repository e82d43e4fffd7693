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

:class:`ArmDynamics` is the compiled model of the plant's own tree that the
observer and the controller use by default: every term above, and the task
frame's pose, Jacobian and bias acceleration, from (q, qd) in one call.
"""

import warnings
import weakref

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BodyIndex,
    JointIndex,
    ModelInstanceIndex,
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
        forces: optional MultibodyForces of ``plant`` to fill (overwritten);
            None for a new one.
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


def one_dof_joints(plant: MultibodyPlant, who: str) -> list:
    """The plant's joints with degrees of freedom, in the order of the velocities.

    Args:
        plant: a finalized plant.
        who: the caller's name, for the messages.

    Raises:
        ValueError: a joint with degrees of freedom that is neither revolute
            nor prismatic, or velocities that are not one per such joint.
    """
    joints = []
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.num_velocities() == 0:
            continue
        if not isinstance(joint, RevoluteJoint | PrismaticJoint):
            raise ValueError(
                f"{who} supports revolute and prismatic joints only; joint "
                f"'{joint.name()}' is a {joint.type_name()} joint"
            )
        joints.append(joint)
    joints.sort(key=lambda jt: jt.velocity_start())
    if [jt.velocity_start() for jt in joints] != list(range(plant.num_velocities())):
        raise ValueError("the plant's velocities are not one per 1-dof joint")
    return joints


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
        joints = one_dof_joints(plant, "CoriolisTransposeTimesV")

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


def _pose_array(X) -> np.ndarray:
    """A RigidTransform as its 3 x 4 matrix [R | p]."""
    return X.GetAsMatrix34()


def _motion_transform(X_AB) -> np.ndarray:
    """The 6 x 6 map of a motion vector from A's to B's coordinates.

    Spatial vectors are [angular; linear], about each frame's origin:
    w_B = R_BA w_A, v_B = R_BA (v_A - p_AB x w_A).
    """
    R_BA = X_AB.rotation().matrix().T
    p = X_AB.translation()
    p_cross = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    X = np.zeros((6, 6))
    X[:3, :3] = R_BA
    X[3:, 3:] = R_BA
    X[3:, :3] = -R_BA @ p_cross
    return X


class UnsupportedPlantError(ValueError):
    """The plant has something :class:`ArmDynamics` does not model."""


class ArmDynamics:
    """The arm's dynamics and task-frame kinematics in one compiled call.

    The constants of the plant's own tree are read once, from the finalized
    plant and its default context: for each body moved by a 1-dof joint its
    parent, the joint's type, axis, X_PF (frame F on the parent) and X_BM
    (frame M on the child), its spatial inertia (with the bodies welded to
    it folded in), the reflected inertia of its actuator (rotor inertia x
    gear ratio^2, which Drake adds to M's diagonal) and its damping; and
    gravity. They go to the C++ kernel ``lwr_safety._dynamics_kernels``
    (``ArmModel``), which then computes from (q, v) alone, with no query to
    the plant: M(q), g(q) (the paper's sign, the torque that holds the arm:
    -CalcGravityGeneralizedForces), C(q, v) v (CalcBiasTerm), C^T(q, v) v
    (= dT/dq, see :class:`CoriolisTransposeTimesV`), the joint damping
    forces f = d v, the pose X_WE of a frame E, its geometric Jacobian
    (JacobianWrtVariable.kV, about Eo, in W, angular rows first) and its
    bias acceleration (CalcBiasSpatialAcceleration, the same frames).

    Like Drake's own queries, the values are those of the plant's default
    parameters: a context whose mass or frame parameters were changed later
    is not supported.

    Models of one tree can share their recursive passes
    (``kernel.share_dynamics(other.kernel)``): each then reuses the last
    passes (M, g, C v, C^T v and the bodies' motion) that either computed,
    at the same (q, v) bit for bit. The MomentumObserver's and the
    TaskSpaceController's models of one plant do, so that a state evaluated
    by both is computed once.

    Args:
        plant: a finalized MultibodyPlant whose joints with degrees of
            freedom are revolute or prismatic, with gravity as its only
            force element (joint damping allowed).
        frame_E: the task frame; None for the world frame.

    Raises:
        UnsupportedPlantError: for another kind of mobile joint (floating
            bases, ball joints...), another force element (springs,
            bushings...), or gravity disabled for some model instance.
        ImportError: the compiled kernel was not built.
    """

    def __init__(self, plant: MultibodyPlant, frame_E=None):
        if _kernels is None:
            raise ImportError(
                "the compiled kernel lwr_safety._dynamics_kernels was not built "
                f"({_KERNELS_IMPORT_ERROR}); reinstall the package with a C++ "
                "compiler (pip install .)"
            )
        if not plant.is_finalized():
            raise ValueError("ArmDynamics needs a finalized plant")
        n = plant.num_velocities()
        if plant.num_positions() != n:
            raise UnsupportedPlantError(
                f"ArmDynamics needs qdot = v: the plant has "
                f"{plant.num_positions()} positions and {n} velocities"
            )
        if plant.num_force_elements() != 1:
            raise UnsupportedPlantError(
                "ArmDynamics models gravity and joint damping only; the plant "
                f"has {plant.num_force_elements() - 1} other force element(s)"
            )
        field = plant.gravity_field()
        for i in range(plant.num_model_instances()):
            if not field.is_enabled(ModelInstanceIndex(i)):
                raise UnsupportedPlantError(
                    "ArmDynamics needs gravity enabled for every model instance"
                )
        context = plant.CreateDefaultContext()
        inboard = {}
        for j in plant.GetJointIndices():
            joint = plant.get_joint(j)
            inboard[int(joint.child_body().index())] = joint
        parents = np.full(n, -1, dtype=np.int64)
        prismatic = np.zeros(n, dtype=np.int64)
        axes = np.zeros((n, 3))
        X_PF = np.zeros((n, 3, 4))
        X_MB = np.zeros((n, 3, 4))
        inertias = np.zeros((n, 6, 6))
        damping = np.zeros(n)
        seen = [False] * n
        anchors = {0: (-1, RigidTransform())}  # body -> (slot, X_SB).

        def anchor(index):
            """(slot, X_SB): the moving body S that body B is welded to."""
            found = anchors.get(index)
            if found is not None:
                return found
            body = plant.get_body(BodyIndex(index))
            joint = inboard.get(index)
            if joint is None:
                raise UnsupportedPlantError(f"body '{body.name()}' has no joint")
            parent_slot, X_SP = anchor(int(joint.parent_body().index()))
            X_PF_joint = joint.frame_on_parent().CalcPoseInBodyFrame(context)
            X_BM_joint = joint.frame_on_child().CalcPoseInBodyFrame(context)
            if joint.num_velocities() == 0:
                # A weld: X_PB is fixed; read it at the default state.
                X_PB = plant.CalcRelativeTransform(
                    context, joint.parent_body().body_frame(), body.body_frame()
                )
                found = (parent_slot, X_SP @ X_PB)
            elif isinstance(joint, RevoluteJoint | PrismaticJoint):
                k = joint.velocity_start()
                if parent_slot >= k:
                    raise UnsupportedPlantError(
                        "the plant's velocities are not in topological order"
                    )
                parents[k] = parent_slot
                if isinstance(joint, PrismaticJoint):
                    prismatic[k] = 1
                    axes[k] = joint.translation_axis()
                else:
                    axes[k] = joint.revolute_axis()
                X_PF[k] = _pose_array(X_SP @ X_PF_joint)
                X_MB[k] = _pose_array(X_BM_joint.inverse())
                damping[k] = joint.default_damping()
                seen[k] = True
                found = (k, RigidTransform())
            else:
                raise UnsupportedPlantError(
                    f"ArmDynamics supports revolute and prismatic joints only; "
                    f"joint '{joint.name()}' is a {joint.type_name()} joint"
                )
            anchors[index] = found
            return found

        for i in range(1, plant.num_bodies()):
            slot, X_SB = anchor(i)
            if slot < 0:
                continue  # Fixed to the world: no kinetic or potential energy.
            body = plant.get_body(BodyIndex(i))
            I_B = body.CalcSpatialInertiaInBodyFrame(context).CopyToFullMatrix6()
            X = _motion_transform(X_SB)  # From S's to B's coordinates.
            inertias[slot] += X.T @ I_B @ X
        if not all(seen):
            raise UnsupportedPlantError("the plant's velocities are not one per joint")
        reflected = np.zeros(n)
        for index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(index)
            reflected[actuator.joint().velocity_start()] += (
                actuator.calc_reflected_inertia(context)
            )
        frame_body, X_BE = -1, RigidTransform()
        if frame_E is not None:
            slot, X_SB = anchor(int(frame_E.body().index()))
            frame_body = slot
            X_BE = X_SB @ frame_E.CalcPoseInBodyFrame(context)
            if slot < 0:
                X_BE = frame_E.CalcPoseInWorld(context)
        self._n = n
        self._kernel = _kernels.ArmModel(
            parents,
            prismatic,
            axes,
            X_PF,
            X_MB,
            inertias,
            reflected,
            damping,
            np.asarray(field.gravity_vector(), dtype=float),
            frame_body,
            _pose_array(X_BE),
        )
        self.kernel = self._kernel
        """The compiled ``ArmModel`` (its ``observer_terms`` and
        ``controller_terms`` serve the observer and the controller)."""
        nn = n * n
        offsets = np.cumsum([0, nn, n, n, n, n, 12, 6 * n, 6])
        self._slices = [
            slice(a, b) for a, b in zip(offsets[:-1], offsets[1:], strict=True)
        ]

    @property
    def num_velocities(self) -> int:
        """The number of velocities n."""
        return self._n

    def calc(self, q, v) -> dict[str, np.ndarray]:
        """Every term at (q, v), by name.

        Returns:
            ``M`` (n x n, kg m^2), ``g`` (n, Nm, the torque that holds the
            arm), ``Cv`` (C(q, v) v, Nm), ``CTv`` (C^T(q, v) v = dT/dq, Nm),
            ``f`` (the joint damping forces d v, Nm), ``X_WE`` (3 x 4,
            [R_WE | p_WE]), ``J`` (6 x n, E's geometric Jacobian about Eo
            in W, angular rows first) and ``A_bias`` (6, E's bias spatial
            acceleration, angular first; m/s^2, rad/s^2).
        """
        out = self._kernel.calc(q, v)
        n = self._n
        M, g, Cv, CTv, f, X, J, A = (out[s] for s in self._slices)
        return {
            "M": M.reshape(n, n),
            "g": g,
            "Cv": Cv,
            "CTv": CTv,
            "f": f,
            "X_WE": X.reshape(3, 4),
            "J": J.reshape(6, n),
            "A_bias": A,
        }


SYSTEM_BACKENDS = ("compiled", "drake")
"""The backends of the observer and the controller."""


def make_system_backend(
    plant: MultibodyPlant, frame_E, backend: str | None, system: str
) -> tuple[str, "ArmDynamics | None"]:
    """Resolves a system's ``backend`` argument: its name and compiled model.

    Args:
        plant: the system's plant.
        frame_E: the task frame, or None.
        backend: ``"compiled"`` (the compiled :class:`ArmDynamics`),
            ``"drake"`` (Drake's queries through pydrake), or None: compiled
            when the kernel was built and the plant is supported, otherwise
            drake (with a RuntimeWarning when the kernel is missing).
        system: the system's name, for messages.

    Returns:
        (``"compiled"``, the model) or (``"drake"``, None).

    Raises:
        ValueError: an unknown backend, or ``"compiled"`` on a plant that
            :class:`ArmDynamics` does not support.
        ImportError: ``"compiled"`` and the kernel was not built.
    """
    if backend is not None and backend not in SYSTEM_BACKENDS:
        raise ValueError(
            f"{system}: backend must be one of "
            f"{', '.join(map(repr, SYSTEM_BACKENDS))} or None, not {backend!r}"
        )
    if backend == "drake":
        return "drake", None
    if backend is None:
        if _kernels is None:
            warnings.warn(
                f"lwr_safety's compiled kernel is missing ({_KERNELS_IMPORT_ERROR}): "
                f"{system} uses Drake's queries through pydrake, several times "
                f"slower, same values. Importing a checkout that was not built? "
                f"Install it (pip install -e .) or run from another folder.",
                RuntimeWarning,
                stacklevel=3,
            )
            return "drake", None
        try:
            return "compiled", _system_model(plant, frame_E)
        except UnsupportedPlantError:
            return "drake", None  # Drake's queries handle any plant.
    return "compiled", _system_model(plant, frame_E)


_system_kernels: "weakref.WeakKeyDictionary[MultibodyPlant, object]" = (
    weakref.WeakKeyDictionary()
)


def _system_model(plant: MultibodyPlant, frame_E) -> ArmDynamics:
    """An ArmDynamics of ``plant`` for a system, sharing the recursive passes.

    Every system's model of one plant (the observer's and the controller's,
    whatever their task frames) keeps the last passes in common
    (``ArmModel.share_dynamics``): a state that one of them computed is not
    computed again by the other.
    """
    model = ArmDynamics(plant, frame_E)
    first = _system_kernels.get(plant)
    if first is None:
        _system_kernels[plant] = model.kernel
    else:
        model.kernel.share_dynamics(first)
    return model


def compiled_task_space_law(K_P, K_D, K_V0, K_R0, K_R, K_V, effort_limits):
    """The compiled torque laws of the task-space controller, for its gains.

    Its ``torque(terms, rows, mode, x_d, xdot_d, xddot_d, r, v)`` returns
    [tau; tau clipped at the effort limits] from the terms of
    ``ArmDynamics.kernel.controller_terms`` (see
    :class:`lwr_safety.systems.TaskSpaceController` for the laws).
    """
    return _kernels.TaskSpaceLaw(K_P, K_D, K_V0, K_R0, K_R, K_V, effort_limits)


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
