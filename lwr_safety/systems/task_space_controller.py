"""Task-space control with dynamically consistent redundancy resolution.

The paper's eqs. (18)-(21), (24) and (26) (De Luca and Ferrajoli, IROS 2008),
on the arm-only plant (the controller does not know the obstacle).
"""

import copy
import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from lwr_safety.config_fields import PER_JOINT, field
from lwr_safety.dynamics import (
    compiled_task_space_law,
    coriolis_times_v,
    gravity,
    make_system_backend,
    mass_matrix,
)
from lwr_safety.kinematics import (
    POSITION_TASK,
    TASK_SIZE,
    TaskKinematics,
    calc_task_kinematics,
    end_effector_frame,
    task_error,
    task_kinematics_from_frame,
)
from lwr_safety.modes import Mode
from lwr_safety.plant import effort_limits as plant_effort_limits


@dc.dataclass
class ControllerConfig:
    """The task-space controller, eqs. (20), (21), (24), (26)."""

    # Cartesian stiffness K_P (1/s^2), 6 values (x, y, z, then the three Euler
    # angles). The paper: 170.
    K_P: list[float] = field([170.0] * 6, length=6, positive=True)
    # Cartesian damping K_D (1/s), 6 values. The paper: 20.
    K_D: list[float] = field([20.0] * 6, length=6, positive=True)
    # Null-space joint damping K_V0 (Nm s/rad), 7 values, eq. (24).
    K_V0: list[float] = field(
        [25.0, 20.0, 15.0, 10.0, 7.5, 6.5, 5.0], length=PER_JOINT, positive=True
    )
    # Null-space reflex gain K_R0 (dimensionless), 7 values, eq. (24).
    K_R0: list[float] = field([50.0] * 7, length=PER_JOINT, nonnegative=True)
    # Abort reflex gain K_R (dimensionless), 7 values, eq. (26). The paper:
    # 150. Also the gain of the reflex baseline, eq. (9).
    K_R: list[float] = field([150.0] * 7, length=PER_JOINT, nonnegative=True)
    # Abort joint damping K_V (Nm s/rad), 7 values, eq. (26). The paper:
    # 2 K_V0.
    K_V: list[float] = field(
        [50.0, 40.0, 30.0, 20.0, 15.0, 13.0, 10.0], length=PER_JOINT, positive=True
    )
    # Damping of the task-space inverse near singularities (dimensionless):
    # the floor on the eigenvalues of the Jacobi-scaled J M^-1 J^T, relative
    # to its largest; see TaskSpaceController.
    singularity_damping: float = field(1.0e-6, nonnegative=True)
    # Whether the commanded torque is clipped at the robot's effort limits.
    saturate: bool = True
    # Sampling period of the controller (s): 0 = continuous (the paper's);
    # > 0 = a zero-order hold, e.g. 1e-3 for the real LWR's 1 kHz: the torque
    # is computed from the state sampled every period and held until the next.
    period: float = field(0.0, nonnegative=True)


_EIGEN_FLOOR = 1e-14
"""Relative floor of the damped eigenvalues, used even when the damping is 0."""

_MODE_OF_CODE = {float(m): m for m in Mode}
"""The Mode of each exact float code of the ``mode`` input."""

_IDENTITIES = {}


def _identity(n: int) -> np.ndarray:
    """A shared read-only n x n identity (saves an allocation per call)."""
    eye = _IDENTITIES.get(n)
    if eye is None:
        eye = np.eye(n)
        eye.flags.writeable = False
        _IDENTITIES[n] = eye
    return eye


def _all_finite(value: np.ndarray) -> bool:
    """Whether every entry is finite (a sum first: one reduction when true)."""
    return math.isfinite(value.sum()) or bool(np.isfinite(value).all())


@dc.dataclass
class TaskDynamics:
    """The task-space terms of eq. (18) for one task Jacobian J (m x n).

    Attributes:
        Lambda: the task-space inertia (J M^-1 J^T)^-1, m x m (damped near
            singularities, see :func:`dynamically_consistent_terms`).
        H_M: the dynamically consistent inverse of J^T, Lambda J M^-1, m x n.
        null_projector: I - J^T H_M, n x n: the null-space filter of tau_0.
        damped: whether the damping changed any eigenvalue (J M^-1 J^T nearly
            singular): then dynamic consistency holds only approximately.
    """

    Lambda: np.ndarray
    H_M: np.ndarray
    null_projector: np.ndarray
    damped: bool


def dynamically_consistent_terms(
    J: np.ndarray,
    M_cholesky: np.ndarray,
    singularity_damping: float,
    M_cholesky_inverse: np.ndarray | None = None,
) -> TaskDynamics:
    """Lambda, H_M and I - J^T H_M (eq. 18), with a damped inverse.

    The computation avoids forming J M^-1 J^T, whose condition number is
    large even far from singularities (the rows mix metres and radians, and
    the wrist's inertia is tiny), so that J M^-1 (I - J^T H_M) = 0 holds to
    rounding. With M = L L^T and B = L^-1 J^T (n x m), the columns of B are
    scaled to unit norm, B_s = B D (Jacobi scaling: it makes the test below
    independent of units), and B_s = U S V^T (thin SVD). Then::

        Lambda = D V S^-2 V^T D,  H_M = D V S^-1 U^T L^-1,
        I - J^T H_M = L (I - U U^T) L^-1.

    Damping: each squared singular value s_i^2 of B_s (an eigenvalue of the
    scaled J M^-1 J^T, whose largest is between 1 and m) is replaced by
    max(s_i^2, delta s_1^2), delta = ``singularity_damping`` (floored at
    1e-14). Far from singularities (all s_i^2 >= delta s_1^2) nothing
    changes and the projection is exactly dynamically consistent; near a
    kinematic singularity Lambda stays bounded (by D^2 / (delta s_1^2)),
    the task is tracked only approximately in the nearly lost direction,
    and the null-space filter leaks a little into the task. Lambda is a
    continuous function of the state and is never NaN.

    Args:
        J: the task Jacobian, m x n, m <= n.
        M_cholesky: L, the lower Cholesky factor of M(q), n x n.
        singularity_damping: delta >= 0, dimensionless.
        M_cholesky_inverse: L^-1, if the caller has it (saves its
            computation); None to compute it here.

    Returns:
        The :class:`TaskDynamics`.
    """
    L = M_cholesky
    L_inv = np.linalg.inv(L) if M_cholesky_inverse is None else M_cholesky_inverse
    svd = _DampedSvd(J, L, L_inv, singularity_damping)
    return TaskDynamics(
        Lambda=svd.Lambda,
        H_M=(svd.DV * (svd.s / svd.s2_damped)) @ svd.Linv_T_U.T,
        null_projector=svd.null_projector,
        damped=svd.damped,
    )


class _DampedSvd:
    """The damped, Jacobi-scaled thin SVD of :func:`dynamically_consistent_terms`.

    B_s = L^-1 J^T D = U S V^T, the squared singular values floored at
    max(delta, 1e-14) s_1^2, and what both that function and the controller
    (which needs no H_M) use.

    Attributes:
        s: the singular values, m values, descending.
        s2_damped: max(s_i^2, floor), m values.
        damped: whether the floor changed any s_i^2.
        DV: D V, m x m.
        Linv_T_U: L^-T U, n x m.
        Lambda: D V diag(1 / s2_damped) V^T D, symmetrized, m x m.
        null_projector: I - J^T H_M = I - L U diag(s^2 / s2_damped) U^T L^-1.
    """

    def __init__(self, J, L, L_inv, singularity_damping: float):
        # The m-vectors are worked out on Python floats (fewer numpy calls).
        B = L_inv @ J.T
        norms = [math.sqrt(x) for x in (B * B).sum(axis=0).tolist()]
        # A task row that is exactly lost (e.g. the stretched arm's radial
        # direction) keeps scale 1: its singular value is then 0 and is damped.
        lost = 1e-12 * max(norms)
        d = np.array([1.0 / x if x > lost else 1.0 for x in norms])
        U, self.s, Vt = np.linalg.svd(B * d, full_matrices=False)
        s = self.s.tolist()  # Descending.
        floor = max(float(singularity_damping), _EIGEN_FLOOR) * (s[0] * s[0])
        s2_damped = [max(x * x, floor) for x in s]
        self.s2_damped = np.array(s2_damped)
        self.damped = s[-1] * s[-1] < floor
        self.DV = d[:, None] * Vt.T
        Lambda = (self.DV / self.s2_damped) @ self.DV.T
        self.Lambda = 0.5 * (Lambda + Lambda.T)
        self.Linv_T_U = L_inv.T @ U  # (L^-T U)^T = U^T L^-1.
        L_U = L @ U
        # s^2 / s2_damped is exactly 1 unless damped.
        if self.damped:
            L_U = L_U * np.array([x * x / y for x, y in zip(s, s2_damped, strict=True)])
        self.null_projector = _identity(L.shape[0]) - L_U @ self.Linv_T_U.T


@dc.dataclass
class _Dynamics:
    L: np.ndarray
    L_inv: np.ndarray
    Minv_Cv: np.ndarray


@dc.dataclass
class _TaskTerms:
    """One task's terms at one state (see :func:`dynamically_consistent_terms`).

    Attributes:
        J: the task's rows of the analytical Jacobian, m x n.
        Lambda: the (damped) task-space inertia, m x m.
        null_projector: I - J^T H_M, n x n.
        bias: J M^-1 C qdot - Jdot qdot, m values, so that
            F = Lambda (xddot_d + K_P e + K_D edot + bias).
    """

    J: np.ndarray
    Lambda: np.ndarray
    null_projector: np.ndarray
    bias: np.ndarray


class _StateTerms:
    """Per-context scratch: everything the controller computes from the state.

    The value of the controller's one state-dependent cache entry: the
    internal plant context, the state it holds (as a list) and, each
    filled when first asked for, the kinematics, g, the other dynamics and
    the task terms of the full and of the position-only task. The cache
    entry's calculation leaves it as is when the state input has not
    changed value (a Simulator invalidates the state at every step start,
    after the publish events have evaluated the controller at that very
    state).
    """

    def __init__(self, plant: MultibodyPlant):
        self.plant = plant
        self.plant_context = plant.CreateDefaultContext()
        self.state = None
        self.q = None
        self.v = None
        # The compiled backend's guess of the task rows a new state needs:
        # those of the last mode (6, 3, or 0 for the joint-space laws).
        self.rows_hint = TASK_SIZE
        self.compiled = {}  # The kernel's terms at the state, by task rows.
        self.kinematics = None
        self.gravity = None
        self.dynamics = None
        self.full_task = None
        self.relaxed_task = None

    def __deepcopy__(self, memo):
        # Every cache entry value gets its own plant context.
        other = copy.copy(self)
        other.plant_context = self.plant_context.Clone()
        other.compiled = dict(self.compiled)
        return other


class TaskSpaceController(LeafSystem):
    """The paper's task-space controller and reaction laws, by supervisor mode.

    With x the task coordinates of :mod:`lwr_safety.kinematics` (position of
    ``lwr_link_7``'s origin, then its roll-pitch-yaw angles), e = x_d - x
    (angles wrapped), edot = xdot_d - J qdot, and (eq. 21)::

        F = Lambda (xddot_d + K_P e + K_D edot - Jdot qdot + J M^-1 C qdot),

    the commanded torque is, by the ``mode`` input (:class:`Mode`):

    - NOMINAL (20): tau = J^T F + g + (I - J^T H_M) tau_0, tau_0 = -K_V0 qdot.
    - REACTING (24): the same, tau_0 = K_R0 r - K_V0 qdot.
    - RELAXED (26): the same with the position-only task (J_rel = the first 3
      rows of J, Lambda_rel, H_M,rel, F_rel with the first 3 gains) and the
      tau_0 of (24).
    - ABORTED (26): tau = K_R r - K_V qdot + g.
    - REFLEX (9), the baseline: tau = g + K_R r.

    Lambda = (J M^-1 J^T)^-1 and H_M = Lambda J M^-1 (18) come from
    :func:`dynamically_consistent_terms` (damped near singularities,
    ``config.singularity_damping``). Friction is not modelled (f = 0). The
    ``actuation`` output is clipped at the effort limits when
    ``config.saturate``; ``actuation_unsaturated`` is the torque before
    clipping (log both to see the saturation). Note that Drake's continuous
    MultibodyPlant itself clamps its actuation input at the actuators' effort
    limits, so with the default limits the plant applies exactly
    ``actuation`` either way. The block itself is continuous (its outputs
    follow its inputs): ``config.period`` is applied by
    :func:`lwr_safety.diagram.build_diagram`, which holds ``actuation`` and
    ``actuation_unsaturated`` with Drake ZeroOrderHolds.

    Every heavy term is computed once per state, in one cache entry that
    depends on the ``state`` input only and holds the internal plant
    context and, each when first needed, the kinematics (x, J, Jdot qdot),
    g, the other dynamics (the Cholesky factor of M, M^-1 C qdot; not for the
    joint-space laws) and the task terms (full and position-only, each only
    when a mode needs it: Lambda, I - J^T H_M, J M^-1 C qdot - Jdot qdot);
    when the state input is re-evaluated to the same value (a Simulator's
    next step starts where its publish events evaluated the loop) nothing is
    recomputed. With the ``"compiled"`` backend (the default when the
    kernel was built) one call per state into
    :class:`lwr_safety.dynamics.ArmDynamics` computes all of these, the
    roll-pitch-yaw rates, the damped SVD and the task terms included (the
    mode's task; Drake's RollPitchYaw routines take over within about 1.1
    degrees of the roll-pitch-yaw singularity); with ``"drake"`` they come
    from Drake's queries through pydrake and numpy. Both give the same
    torques to rounding. The outputs ``x``, ``task_error`` and ``task_error_rate``
    use the kinematics only. Inputs are read only when
    the mode needs them (``residual`` is not read in NOMINAL; the desired
    task is not read in ABORTED or REFLEX); a non-finite value read raises a
    RuntimeError naming the port.

    .. pydrake_system::

        name: TaskSpaceController
        input_ports:
        - state
        - x_desired
        - xdot_desired
        - xddot_desired
        - residual
        - mode
        output_ports:
        - actuation
        - actuation_unsaturated
        - x
        - task_error
        - task_error_rate

    Input ports: ``state`` (q, qdot; 2n), ``x_desired``, ``xdot_desired``,
    ``xddot_desired`` (6 each), ``residual`` (r, n), ``mode`` (1: the
    :class:`Mode` integer code as a float).

    Output ports: ``actuation`` (n, Nm, saturated), ``actuation_unsaturated``
    (n, Nm), ``x`` (6), ``task_error`` (6, e = x_d - x), ``task_error_rate``
    (6, edot = xdot_d - J qdot).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: ControllerConfig,
        effort_limits=None,
        backend: str | None = None,
    ):
        """Builds the controller.

        Args:
            plant: the finalized arm-only plant (e.g. from
                :func:`lwr_safety.plant.make_arm_plant`); only read.
            config: the scenario's controller gains and options.
            effort_limits: actuator torque limits (Nm), n values; None for the
                limits of the plant's actuators.
            backend: ``"compiled"``, ``"drake"``, or None: compiled when the
                kernel was built and the plant is supported, drake otherwise
                (a RuntimeWarning says when the kernel is missing); see
                :attr:`backend`.
        """
        super().__init__()
        self._plant = plant
        self._frame_E = end_effector_frame(plant)
        n = plant.num_velocities()
        if plant.num_positions() != n:
            raise ValueError("TaskSpaceController needs a plant with nq == nv")
        self._n = n
        self._config = config

        def vec(name, size):
            value = np.asarray(getattr(config, name), dtype=float)
            if value.shape != (size,) or not np.all(np.isfinite(value)):
                raise ValueError(
                    f"controller.{name}: expected {size} finite values, got {value}"
                )
            return value

        self._K_P = vec("K_P", TASK_SIZE)
        self._K_D = vec("K_D", TASK_SIZE)
        self._K_V0 = vec("K_V0", n)
        self._K_R0 = vec("K_R0", n)
        self._K_R = vec("K_R", n)
        self._K_V = vec("K_V", n)
        self._damping = float(config.singularity_damping)
        if effort_limits is None:
            effort_limits = plant_effort_limits(plant)
        self._effort_limits = np.asarray(effort_limits, dtype=float)
        if self._effort_limits.shape != (n,) or np.any(self._effort_limits <= 0):
            raise ValueError(
                f"effort_limits: expected {n} positive values, got {effort_limits}"
            )
        self._lower_limits = -self._effort_limits
        self._backend, self._model = make_system_backend(
            plant, self._frame_E, backend, "TaskSpaceController"
        )
        self._zeros_n = np.zeros(n)
        self._zeros_n.flags.writeable = False
        if self._model is not None:
            self._controller_terms = self._model.kernel.controller_terms
            self._torque_law = compiled_task_space_law(
                self._K_P,
                self._K_D,
                self._K_V0,
                self._K_R0,
                self._K_R,
                self._K_V,
                self._effort_limits,
            ).torque
            # Where each term sits in the kernel's flat output, by task rows.
            self._layout = {}
            for m in (0, 3, TASK_SIZE):
                sizes = [6, 6 * n, 6, 6, n, m * m, n * n, m, 1, 1]
                ends = np.cumsum(sizes).tolist()
                self._layout[m] = [
                    slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True)
                ]

        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._x_desired_port = self.DeclareVectorInputPort("x_desired", TASK_SIZE)
        self._xdot_desired_port = self.DeclareVectorInputPort("xdot_desired", TASK_SIZE)
        self._xddot_desired_port = self.DeclareVectorInputPort(
            "xddot_desired", TASK_SIZE
        )
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        self._mode_port = self.DeclareVectorInputPort("mode", 1)
        self._desired_ports = (
            self._x_desired_port,
            self._xdot_desired_port,
            self._xddot_desired_port,
        )

        def ticket(port):
            return self.input_port_ticket(port.get_index())

        self._terms_cache = self.DeclareCacheEntry(
            "plant context, kinematics, dynamics and task terms at the input state",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(_StateTerms(plant)),
                calc=self._calc_state_terms,
            ),
            {ticket(self._state_port)},
        )
        terms_ticket = self._terms_cache.ticket()
        self._torque_cache = self.DeclareCacheEntry(
            "the torque, then the torque clipped at the effort limits",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(2 * n)),
                calc=lambda context, value: value.set_value(self._calc_torque(context)),
            ),
            {terms_ticket}
            | {
                ticket(p)
                for p in (*self._desired_ports, self._residual_port, self._mode_port)
            },
        )
        self._actuation_port = self.DeclareVectorOutputPort(
            "actuation",
            BasicVector(n),
            self._calc_actuation,
            {self._torque_cache.ticket()},
        )
        self._actuation_unsaturated_port = self.DeclareVectorOutputPort(
            "actuation_unsaturated",
            BasicVector(n),
            lambda context, output: output.SetFromVector(
                self._torque_cache.Eval(context)[:n]
            ),
            {self._torque_cache.ticket()},
        )
        self._x_port = self.DeclareVectorOutputPort(
            "x",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                self._kinematics(self._terms_cache.Eval(context)).x
            ),
            {terms_ticket},
        )
        self._task_error_port = self.DeclareVectorOutputPort(
            "task_error",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                task_error(
                    self._read(context, self._x_desired_port),
                    self._kinematics(self._terms_cache.Eval(context)).x,
                )
            ),
            {terms_ticket, ticket(self._x_desired_port)},
        )
        self._task_error_rate_port = self.DeclareVectorOutputPort(
            "task_error_rate",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                self._read(context, self._xdot_desired_port)
                - self._kinematics(self._terms_cache.Eval(context)).xdot
            ),
            {terms_ticket, ticket(self._xdot_desired_port)},
        )

    # Port accessors.
    def get_state_input_port(self):
        """The ``state`` input port (q, qdot)."""
        return self._state_port

    def get_mode_input_port(self):
        """The ``mode`` input port."""
        return self._mode_port

    def get_residual_input_port(self):
        """The ``residual`` input port."""
        return self._residual_port

    def get_x_desired_input_port(self):
        """The ``x_desired`` input port (6)."""
        return self._x_desired_port

    def get_xdot_desired_input_port(self):
        """The ``xdot_desired`` input port (6)."""
        return self._xdot_desired_port

    def get_xddot_desired_input_port(self):
        """The ``xddot_desired`` input port (6)."""
        return self._xddot_desired_port

    def get_actuation_output_port(self):
        """The ``actuation`` output port (saturated torque)."""
        return self._actuation_port

    def get_actuation_unsaturated_output_port(self):
        """The ``actuation_unsaturated`` output port (the law's torque)."""
        return self._actuation_unsaturated_port

    def get_x_output_port(self):
        """The ``x`` output port: the task coordinates at the state (6)."""
        return self._x_port

    def get_task_error_output_port(self):
        """The ``task_error`` output port: x_d - x, angles wrapped (6)."""
        return self._task_error_port

    def get_task_error_rate_output_port(self):
        """The ``task_error_rate`` output port: xdot_d - xdot (6)."""
        return self._task_error_rate_port

    @property
    def backend(self) -> str:
        """How the state terms are computed: ``"compiled"`` or ``"drake"``."""
        return self._backend

    @property
    def effort_limits(self) -> np.ndarray:
        """The torque limits (Nm) applied when ``config.saturate``."""
        return self._effort_limits.copy()

    # Calculations.
    def _read(self, context, port) -> np.ndarray:
        value = port.Eval(context)
        if not _all_finite(value):
            raise RuntimeError(
                f"TaskSpaceController: input port '{port.get_name()}' has a "
                f"non-finite value at t = {context.get_time():.4g} s: {value}"
            )
        return value

    def _read_mode(self, context) -> Mode:
        code = self._mode_port.Eval(context)[0]
        mode = _MODE_OF_CODE.get(float(code))
        if mode is None:
            self._read(context, self._mode_port)  # Raises if not finite.
            raise ValueError(
                f"TaskSpaceController: input port 'mode' has {code}, which is "
                f"not a Mode code ({', '.join(f'{m.name}={m.value}' for m in Mode)})"
            )
        return mode

    def _calc_state_terms(self, context, value):
        state = self._read(context, self._state_port)
        terms = value.get_mutable_value()
        # A list compares faster than an array, with the same value semantics.
        state_list = state.tolist()
        if state_list == terms.state:
            return  # The same state as last computed in this context.
        if self._model is None:
            self._plant.SetPositionsAndVelocities(terms.plant_context, state)
        terms.state = state_list
        terms.q = state[: self._n]
        terms.v = state[self._n :]
        terms.compiled = {}
        terms.kinematics = None
        terms.gravity = None
        terms.dynamics = None
        terms.full_task = None
        terms.relaxed_task = None

    def _kinematics(self, terms: _StateTerms) -> TaskKinematics:
        """x, J, Jdot qdot, xdot at the state, once per state, when first asked."""
        kin = terms.kinematics
        if kin is None:
            if self._model is not None:
                rows, out = self._any_compiled_terms(terms)
                layout = self._layout[rows]
                n = self._n
                x, J, Jdot_qdot = out[layout[0]], out[layout[1]], out[layout[2]]
                if out[layout[8]][0]:
                    # Near the roll-pitch-yaw singularity the kernel leaves the
                    # angle rates to Drake's routines: J and Jdot qdot hold
                    # E's geometric Jacobian and bias acceleration.
                    kin = task_kinematics_from_frame(
                        x[:3],
                        RollPitchYaw(x[3:]),
                        J.reshape(TASK_SIZE, n),
                        Jdot_qdot[:3],
                        Jdot_qdot[3:],
                        terms.v,
                    )
                else:
                    kin = TaskKinematics(
                        x=x,
                        J=J.reshape(TASK_SIZE, n),
                        Jdot_qdot=Jdot_qdot,
                        xdot=out[layout[3]],
                    )
                terms.kinematics = kin
                return kin
            kin = terms.kinematics = calc_task_kinematics(
                self._plant, terms.plant_context, self._frame_E
            )
        return kin

    def _gravity(self, terms: _StateTerms) -> np.ndarray:
        """g(q), once per state, when first asked (every law needs it)."""
        g = terms.gravity
        if g is None:
            if self._model is not None:
                rows, out = self._any_compiled_terms(terms)
                g = terms.gravity = out[self._layout[rows][4]]
                return g
            g = terms.gravity = gravity(self._plant, terms.plant_context)
        return g

    def _compiled_terms(self, terms: _StateTerms, rows: int) -> np.ndarray:
        """The kernel's terms for the first ``rows`` task rows, once per state.

        One call computes the kinematics, g and, for rows 3 or 6, that
        task's Lambda, I - J^T H_M and bias (see ArmModel.controller_terms).
        """
        out = terms.compiled.get(rows)
        if out is None:
            out = self._controller_terms(terms.q, terms.v, rows, self._damping)
            terms.compiled[rows] = out
            terms.rows_hint = rows
        return out

    def _any_compiled_terms(self, terms: _StateTerms) -> tuple[int, np.ndarray]:
        """Any terms already computed at the state, else the likeliest ones.

        The kinematic outputs and g are in every one; a new state gets the
        rows of the last law computed in this context.
        """
        for rows, out in terms.compiled.items():
            return rows, out
        rows = terms.rows_hint
        return rows, self._compiled_terms(terms, rows)

    def _dynamics(self, terms: _StateTerms) -> _Dynamics:
        """M's Cholesky factor L, L^-1 and M^-1 C qdot, once per state.

        Computed when a task torque first needs them (the joint-space laws
        and the kinematic outputs do not).
        """
        dyn = terms.dynamics
        if dyn is None:
            if self._model is not None:
                # Only near the roll-pitch-yaw singularity (see _kinematics).
                model_terms = self._model.calc(terms.q, terms.v)
                M, Cv = model_terms["M"], model_terms["Cv"]
            else:
                plant, plant_context = self._plant, terms.plant_context
                M = mass_matrix(plant, plant_context)
                Cv = coriolis_times_v(plant, plant_context)
            L = np.linalg.cholesky(M)
            L_inv = np.linalg.inv(L)
            dyn = terms.dynamics = _Dynamics(
                L=L,
                L_inv=L_inv,
                Minv_Cv=L_inv.T @ (L_inv @ Cv),
            )
        return dyn

    def _task_terms(self, context, terms: _StateTerms, mode: Mode) -> _TaskTerms:
        """The mode's (full or position-only) task terms, once per state."""
        relaxed = mode == Mode.RELAXED
        task = terms.relaxed_task if relaxed else terms.full_task
        if task is None:
            kin, dyn = self._kinematics(terms), self._dynamics(terms)
            if not relaxed and not _all_finite(kin.J):
                pitch_d = self._read(context, self._x_desired_port)[4]
                if abs(pitch_d) < 1.0:
                    # The reference is regular: the arm was pulled there.
                    advice = (
                        f"the desired pitch is {pitch_d:.3g} rad, so the arm "
                        "was driven away from the reference (a line out of "
                        "reach, a stretched pose, a hard impact); check "
                        "trajectory.length, trajectory.start and robot.q0"
                    )
                else:
                    advice = (
                        f"the desired pitch is {pitch_d:.3g} rad; choose an "
                        "orientation with |pitch| < 1 rad"
                    )
                raise RuntimeError(
                    "TaskSpaceController: the arm's orientation is at the "
                    f"roll-pitch-yaw singularity (pitch = {kin.x[4]:.4f} rad) at "
                    f"t = {context.get_time():.4g} s in mode {mode.name}, where "
                    f"the full task is undefined; {advice}"
                )
            rows = POSITION_TASK if relaxed else slice(0, TASK_SIZE)
            J = kin.J[rows]
            svd = _DampedSvd(J, dyn.L, dyn.L_inv, self._damping)
            task = _TaskTerms(
                J=J,
                Lambda=svd.Lambda,
                null_projector=svd.null_projector,
                bias=J @ dyn.Minv_Cv - kin.Jdot_qdot[rows],
            )
            if relaxed:
                terms.relaxed_task = task
            else:
                terms.full_task = task
        return task

    def _calc_torque(self, context) -> np.ndarray:
        """[tau; tau clipped at the effort limits] (2n), by the mode's law."""
        mode = self._read_mode(context)
        terms = self._terms_cache.Eval(context)
        if self._model is not None:
            tau = self._compiled_torque(context, mode, terms)
            if tau is not None:
                return tau
        return self._numpy_torque(context, mode, terms)

    def _compiled_torque(self, context, mode: Mode, terms: _StateTerms):
        """The compiled law, or None (a task mode near the rpy singularity).

        Near the roll-pitch-yaw singularity the task modes use the numpy law
        on Drake's angle rates.
        """
        rows = _TASK_ROWS[mode]
        if rows:
            out = self._compiled_terms(terms, rows)
            if out[-2]:
                return None  # Near the singularity: Drake's angle rates.
            x_d, xdot_d, xddot_d = (port.Eval(context) for port in self._desired_ports)
        else:
            # A joint-space law needs only g: any terms at the state, else
            # those without a task.
            rows, out = next(iter(terms.compiled.items()), (0, None))
            if out is None:
                out = self._compiled_terms(terms, 0)
            x_d = xdot_d = xddot_d = _ZEROS_6
        r = self._zeros_n if mode == Mode.NOMINAL else self._residual_port.Eval(context)
        tau = self._torque_law(out, rows, int(mode), x_d, xdot_d, xddot_d, r, terms.v)
        if not math.isfinite(tau.sum()):
            # Name the non-finite input, if one is (only those read count).
            ports = [] if mode == Mode.NOMINAL else [self._residual_port]
            if _TASK_ROWS[mode]:
                ports += self._desired_ports
            for port in ports:
                self._read(context, port)
            self._raise_non_finite(context, mode, tau[: self._n])
        return tau

    def _numpy_torque(self, context, mode: Mode, terms: _StateTerms) -> np.ndarray:
        if mode == Mode.ABORTED:
            r = self._read(context, self._residual_port)
            tau = self._K_R * r - self._K_V * terms.v + self._gravity(terms)
        elif mode == Mode.REFLEX:
            r = self._read(context, self._residual_port)
            tau = self._gravity(terms) + self._K_R * r
        else:
            tau_0 = -self._K_V0 * terms.v
            if mode != Mode.NOMINAL:
                tau_0 = tau_0 + self._K_R0 * self._read(context, self._residual_port)
            task = self._task_terms(context, terms, mode)
            kin = terms.kinematics
            x_d, xdot_d, xddot_d = (
                self._read(context, port) for port in self._desired_ports
            )
            # On all six rows (the same values row by row), then the task's.
            accel = (
                xddot_d
                + self._K_P * task_error(x_d, kin.x)
                + self._K_D * (xdot_d - kin.xdot)
            )
            rows = POSITION_TASK if mode == Mode.RELAXED else slice(0, TASK_SIZE)
            F = task.Lambda @ (accel[rows] + task.bias)
            tau = task.J.T @ F + self._gravity(terms) + task.null_projector @ tau_0
        if not _all_finite(tau):
            self._raise_non_finite(context, mode, tau)
        # np.clip's values, with less call overhead.
        clipped = np.minimum(np.maximum(tau, self._lower_limits), self._effort_limits)
        return np.concatenate((tau, clipped))

    def _raise_non_finite(self, context, mode: Mode, tau) -> None:
        raise RuntimeError(
            f"TaskSpaceController: non-finite torque {tau} in mode {mode.name} "
            f"at t = {context.get_time():.4g} s"
        )

    def _calc_actuation(self, context, output):
        tau = self._torque_cache.Eval(context)
        n = self._n
        output.SetFromVector(tau[n:] if self._config.saturate else tau[:n])


_TASK_ROWS = {
    Mode.NOMINAL: TASK_SIZE,
    Mode.REACTING: TASK_SIZE,
    Mode.RELAXED: 3,
    Mode.ABORTED: 0,
    Mode.REFLEX: 0,
}
"""The task rows each mode's law uses (0: a joint-space law)."""

_ZEROS_6 = np.zeros(TASK_SIZE)
_ZEROS_6.flags.writeable = False


__all__ = ["TaskDynamics", "TaskSpaceController", "dynamically_consistent_terms"]
