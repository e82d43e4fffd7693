"""Task-space control with dynamically consistent redundancy resolution.

The paper's eqs. (18)-(21), (24) and (26) (De Luca and Ferrajoli, IROS 2008),
on the arm-only plant (the controller does not know the obstacle).
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from lwr_safety.config_fields import PER_JOINT, field
from lwr_safety.damped_svd import DampedSvd, TaskDynamics, dynamically_consistent_terms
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
    task_error,
    task_kinematics_from_frame,
)
from lwr_safety.kinematics import end_effector_frame as flange_frame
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


_MODE_OF_CODE = {float(m): m for m in Mode}
"""The Mode of each exact float code of the ``mode`` input."""


def _all_finite(value: np.ndarray) -> bool:
    """Whether every entry of ``value`` is finite."""
    return math.isfinite(value.sum()) or bool(np.isfinite(value).all())


@dc.dataclass
class _Dynamics:
    """M = L L^T's factors and M^-1 C qdot at one state."""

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


@dc.dataclass
class _KernelTerms:
    """The compiled kernel's terms at one state, for the first ``rows`` task rows.

    Attributes:
        state: the state input they were computed at, as a list (None
            before the first computation).
        q: the positions, n values.
        v: the velocities, n values.
        out: the flat output of ``ArmModel.controller_terms``.
    """

    state: list | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    out: np.ndarray | None = None


class TaskSpaceController(LeafSystem):
    """The paper's task-space controller and reaction laws, by supervisor mode.

    With x the task coordinates of :mod:`lwr_safety.kinematics` (position of
    the task frame E's origin, then its roll-pitch-yaw angles; E is the LWR's
    flange ``lwr_link_7`` unless ``end_effector_frame`` says otherwise),
    e = x_d - x (angles wrapped), edot = xdot_d - J qdot, and (eq. 21)::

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
    :mod:`lwr_safety.damped_svd` (damped near singularities,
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

    The terms are cache entries, as in Drake's InverseDynamics: the robot
    model's context with the measured state set depends on the ``state``
    input, and the kinematics (x, J, Jdot qdot, xdot), g, the dynamics (the
    Cholesky factor of M, M^-1 C qdot), each task's terms (full and
    position-only: Lambda, I - J^T H_M, J M^-1 C qdot - Jdot qdot) and each
    mode's torque depend on it, or on each other, through prerequisite
    tickets; each is computed when first evaluated at a state, and only the
    current mode's torque is. Two backends compute them, with the same
    torques to rounding. With ``"compiled"`` (the default when the kernel was
    built) one call per state and task into
    :class:`lwr_safety.dynamics.ArmDynamics` computes the kinematics, g and
    the task terms from the state input (the damped SVD included), kept per
    task with the state input's value they were computed at (a pure function
    of it; the recursive passes are shared with a MomentumObserver on the
    same plant), and the compiled law the torque; within about 1.1 degrees
    of the roll-pitch-yaw singularity Drake's RollPitchYaw routines and the
    numpy law take over. With ``"drake"`` the terms come from Drake's
    queries on the model's context through pydrake and numpy. The outputs
    ``x``, ``task_error`` and ``task_error_rate`` use the kinematics only
    (compiled: read from the kernel's terms). Inputs are read only when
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
        end_effector_frame: Frame | None = None,
    ):
        """Builds the controller.

        Args:
            plant: the finalized robot-only plant (e.g. from
                :func:`lwr_safety.plant.make_arm_plant`); only read.
            config: the controller's gains and options.
            effort_limits: actuator torque limits (Nm), n values; None for the
                limits of the plant's actuators.
            backend: ``"compiled"``, ``"drake"``, or None: compiled when the
                kernel was built and the plant is supported, drake otherwise
                (a RuntimeWarning says when the kernel is missing); see
                :attr:`backend`.
            end_effector_frame: the task frame E, a frame of ``plant``; None
                for the LWR's flange (the body frame of ``lwr_link_7``).

        Raises:
            ValueError: a plant with nq != nv, a frame of another plant, a
                gain or effort limit of the wrong size or value.
        """
        super().__init__()
        self._plant = plant
        n = plant.num_velocities()
        if plant.num_positions() != n:
            raise ValueError("TaskSpaceController needs a plant with nq == nv")
        if end_effector_frame is None:
            end_effector_frame = flange_frame(plant)
        elif not isinstance(end_effector_frame, Frame):
            raise TypeError(
                "TaskSpaceController: end_effector_frame must be a Frame of the "
                f"plant, not {type(end_effector_frame).__name__}"
            )
        elif end_effector_frame.GetParentPlant() is not plant:
            raise ValueError(
                f"TaskSpaceController: end_effector_frame "
                f"'{end_effector_frame.name()}' is not a frame of the plant given"
            )
        self._frame_E = end_effector_frame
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
        self._declare_cache_entries()
        self._declare_output_ports()

    def _ticket(self, port):
        return self.input_port_ticket(port.get_index())

    def _declare_entry(self, description, prerequisites, calc, *args):
        """A cache entry whose value is ``calc(context, *args)``."""
        return self.DeclareCacheEntry(
            description,
            ValueProducer(
                allocate=lambda: AbstractValue.Make(None),
                calc=lambda context, value: value.set_value(calc(context, *args)),
            ),
            prerequisites,
        )

    def _declare_cache_entries(self):
        state = {self._ticket(self._state_port)}
        self._plant_context_entry = self.DeclareCacheEntry(
            "the robot model's context at the measured state",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(self._plant.CreateDefaultContext()),
                calc=self._calc_plant_context,
            ),
            state,
        )
        if self._model is not None:
            # The kernel's terms with the full task, with the position task
            # and without a task, each a pure function of the state input's
            # value: kept per row count with the state they were computed at
            # (see _kernel_terms), not as cache entries.
            self._kernel_memo = dict.fromkeys((TASK_SIZE, 3, 0))
            terms = dynamics = state
        else:
            terms = dynamics = {self._plant_context_entry.ticket()}
        self._kinematics_entry = self._declare_entry(
            "x, J, Jdot qdot and xdot", terms, self._calc_kinematics
        )
        self._gravity_entry = self._declare_entry("g(q)", terms, self._calc_gravity)
        self._dynamics_entry = self._declare_entry(
            "M's Cholesky factor, its inverse and M^-1 C qdot",
            dynamics,
            self._calc_dynamics,
        )
        task = {self._kinematics_entry.ticket(), self._dynamics_entry.ticket()}
        self._task_entries = {
            relaxed: self._declare_entry(
                f"the {'position' if relaxed else 'full'} task's terms",
                task,
                self._calc_task_terms,
                relaxed,
            )
            for relaxed in (False, True)
        }
        # What each mode's torque reads: g (every law), the task's terms (the
        # task laws; they depend on the kinematics), the kernel's terms of
        # the mode's rows (compiled), and the inputs of the law.
        desired = {self._ticket(port) for port in self._desired_ports}
        residual = {self._ticket(self._residual_port)}
        gravity = {self._gravity_entry.ticket()}
        full, position = (self._task_entries[r].ticket() for r in (False, True))
        reads = {
            Mode.NOMINAL: gravity | {full} | desired,
            Mode.REACTING: gravity | {full} | desired | residual,
            Mode.RELAXED: gravity | {position} | desired | residual,
            Mode.ABORTED: gravity | residual,
            Mode.REFLEX: gravity | residual,
        }
        self._torque_entries = {
            mode: self._declare_entry(
                f"the {mode.name} torque, then it clipped at the effort limits",
                state | reads[mode],
                self._calc_torque,
                mode,
            )
            for mode in Mode
        }

    def _declare_output_ports(self):
        n = self._n
        torque = {self._ticket(self._mode_port)}
        torque |= {entry.ticket() for entry in self._torque_entries.values()}
        # The task outputs: from the kernel's terms (compiled; they depend on
        # the state input only), else from the kinematics entry.
        if self._model is not None:
            kinematics = self._ticket(self._state_port)
            x_of, xdot_of = self._kernel_x, self._kernel_xdot
        else:
            kinematics = self._kinematics_entry.ticket()
            x_of, xdot_of = self._kinematics_x, self._kinematics_xdot
        self._actuation_port = self.DeclareVectorOutputPort(
            "actuation",
            BasicVector(n),
            lambda context, output: output.SetFromVector(
                self._eval_torque(context, self._config.saturate)
            ),
            torque,
        )
        self._actuation_unsaturated_port = self.DeclareVectorOutputPort(
            "actuation_unsaturated",
            BasicVector(n),
            lambda context, output: output.SetFromVector(
                self._eval_torque(context, False)
            ),
            torque,
        )
        self._x_port = self.DeclareVectorOutputPort(
            "x",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(x_of(context)),
            {kinematics},
        )
        self._task_error_port = self.DeclareVectorOutputPort(
            "task_error",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                task_error(self._read(context, self._x_desired_port), x_of(context))
            ),
            {kinematics, self._ticket(self._x_desired_port)},
        )
        self._task_error_rate_port = self.DeclareVectorOutputPort(
            "task_error_rate",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                self._read(context, self._xdot_desired_port) - xdot_of(context)
            ),
            {kinematics, self._ticket(self._xdot_desired_port)},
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

    @property
    def end_effector_frame(self) -> Frame:
        """The task frame E."""
        return self._frame_E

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

    def _velocities(self, context) -> np.ndarray:
        return self._state_port.Eval(context)[self._n :]

    def _calc_plant_context(self, context, value):
        self._plant.SetPositionsAndVelocities(
            value.get_mutable_value(), self._read(context, self._state_port)
        )

    def _kernel_terms(self, context, rows: int) -> _KernelTerms:
        """The kernel's kinematics, g and, for rows 3 or 6, that task's terms.

        They are kept, per row count, with the state input's value they were
        computed at, and computed again only for another value: a pure
        function of that value, whichever context it comes from (a Simulator
        also invalidates the state at every step start, after its publish
        events evaluated the loop at that very state).
        """
        state = self._state_port.Eval(context)
        state_list = state.tolist()
        terms = self._kernel_memo[rows]
        if terms is not None and terms.state == state_list:
            return terms
        if not _all_finite(state):
            self._read(context, self._state_port)  # Raises, naming the port.
        n = self._n
        q, v = state[:n], state[n:]
        terms = _KernelTerms(
            state_list, q, v, self._controller_terms(q, v, rows, self._damping)
        )
        self._kernel_memo[rows] = terms
        return terms

    def _kernel_terms_of_mode(self, context) -> tuple[int, _KernelTerms]:
        """The kernel terms of the current mode's task rows (6 without a mode).

        The kinematics and g are in every one, the same whatever the rows:
        the mode only chooses the kernel call they share with the torque, so
        it is no prerequisite of theirs.
        """
        rows = TASK_SIZE
        if self._mode_port.HasValue(context):
            mode = _MODE_OF_CODE.get(float(self._mode_port.Eval(context)[0]))
            rows = _TASK_ROWS.get(mode, TASK_SIZE)
        return rows, self._kernel_terms(context, rows)

    def _kinematics_x(self, context) -> np.ndarray:
        """The task coordinates x from the kinematics entry (drake backend)."""
        return self._kinematics_entry.Eval(context).x

    def _kinematics_xdot(self, context) -> np.ndarray:
        """The task velocity xdot from the kinematics entry (drake backend)."""
        return self._kinematics_entry.Eval(context).xdot

    def _kernel_x(self, context) -> np.ndarray:
        """The task coordinates x from the kernel's terms (compiled backend)."""
        return self._kernel_terms_of_mode(context)[1].out[:TASK_SIZE]

    def _kernel_xdot(self, context) -> np.ndarray:
        """The task velocity xdot from the kernel's terms (compiled backend).

        Near the roll-pitch-yaw singularity, from the kinematics entry
        (Drake's angle rates).
        """
        rows, terms = self._kernel_terms_of_mode(context)
        layout = self._layout[rows]
        if terms.out[layout[8]][0]:
            return self._kinematics_entry.Eval(context).xdot
        return terms.out[layout[3]]

    def _calc_kinematics(self, context) -> TaskKinematics:
        if self._model is None:
            return calc_task_kinematics(
                self._plant, self._plant_context_entry.Eval(context), self._frame_E
            )
        rows, terms = self._kernel_terms_of_mode(context)
        layout, out, n = self._layout[rows], terms.out, self._n
        x, J, Jdot_qdot = out[layout[0]], out[layout[1]], out[layout[2]]
        if out[layout[8]][0]:
            # Near the roll-pitch-yaw singularity the kernel leaves the angle
            # rates to Drake's routines: J and Jdot qdot hold E's geometric
            # Jacobian and bias acceleration.
            return task_kinematics_from_frame(
                x[:3],
                RollPitchYaw(x[3:]),
                J.reshape(TASK_SIZE, n),
                Jdot_qdot[:3],
                Jdot_qdot[3:],
                terms.v,
            )
        return TaskKinematics(
            x=x, J=J.reshape(TASK_SIZE, n), Jdot_qdot=Jdot_qdot, xdot=out[layout[3]]
        )

    def _calc_gravity(self, context) -> np.ndarray:
        if self._model is None:
            return gravity(self._plant, self._plant_context_entry.Eval(context))
        rows, terms = self._kernel_terms_of_mode(context)
        return terms.out[self._layout[rows][4]]

    def _calc_dynamics(self, context) -> _Dynamics:
        """M's Cholesky factor L, L^-1 and M^-1 C qdot.

        With the compiled backend, only the numpy law needs them (near the
        roll-pitch-yaw singularity).
        """
        if self._model is not None:
            state = self._read(context, self._state_port)
            model_terms = self._model.calc(state[: self._n], state[self._n :])
            M, Cv = model_terms["M"], model_terms["Cv"]
        else:
            plant, plant_context = self._plant, self._plant_context_entry.Eval(context)
            M = mass_matrix(plant, plant_context)
            Cv = coriolis_times_v(plant, plant_context)
        L = np.linalg.cholesky(M)
        L_inv = np.linalg.inv(L)
        return _Dynamics(L=L, L_inv=L_inv, Minv_Cv=L_inv.T @ (L_inv @ Cv))

    def _calc_task_terms(self, context, relaxed: bool) -> _TaskTerms:
        """The full or position-only task's terms."""
        kin = self._kinematics_entry.Eval(context)
        dyn = self._dynamics_entry.Eval(context)
        rows = POSITION_TASK if relaxed else slice(0, TASK_SIZE)
        J = kin.J[rows]
        svd = DampedSvd(J, dyn.L, dyn.L_inv, self._damping)
        return _TaskTerms(
            J=J,
            Lambda=svd.Lambda,
            null_projector=svd.null_projector,
            bias=J @ dyn.Minv_Cv - kin.Jdot_qdot[rows],
        )

    def _eval_torque(self, context, saturated: bool) -> np.ndarray:
        tau = self._torque_entries[self._read_mode(context)].Eval(context)
        return tau[self._n :] if saturated else tau[: self._n]

    def _calc_torque(self, context, mode: Mode) -> np.ndarray:
        """[tau; tau clipped at the effort limits] (2n), by the mode's law."""
        if self._model is not None:
            tau = self._compiled_torque(context, mode)
            if tau is not None:
                return tau
        return self._numpy_torque(context, mode)

    def _compiled_torque(self, context, mode: Mode):
        """The compiled law, or None (a task mode near the rpy singularity).

        Near the roll-pitch-yaw singularity the task modes use the numpy law
        on Drake's angle rates.
        """
        rows = _TASK_ROWS[mode]
        terms = self._kernel_terms(context, rows)
        if rows:
            if terms.out[-2]:
                return None
            x_d, xdot_d, xddot_d = (port.Eval(context) for port in self._desired_ports)
        else:
            x_d = xdot_d = xddot_d = _ZEROS_6
        r = self._zeros_n if mode == Mode.NOMINAL else self._residual_port.Eval(context)
        tau = self._torque_law(
            terms.out, rows, int(mode), x_d, xdot_d, xddot_d, r, terms.v
        )
        if not math.isfinite(tau.sum()):
            # Name the non-finite input, if one is (only those read count).
            ports = [] if mode == Mode.NOMINAL else [self._residual_port]
            if rows:
                ports += self._desired_ports
            for port in ports:
                self._read(context, port)
            self._raise_non_finite(context, mode, tau[: self._n])
        return tau

    def _numpy_torque(self, context, mode: Mode) -> np.ndarray:
        v = self._velocities(context)
        if mode == Mode.ABORTED:
            r = self._read(context, self._residual_port)
            tau = self._K_R * r - self._K_V * v + self._gravity_entry.Eval(context)
        elif mode == Mode.REFLEX:
            r = self._read(context, self._residual_port)
            tau = self._gravity_entry.Eval(context) + self._K_R * r
        else:
            tau_0 = -self._K_V0 * v
            if mode != Mode.NOMINAL:
                tau_0 = tau_0 + self._K_R0 * self._read(context, self._residual_port)
            relaxed = mode == Mode.RELAXED
            kin = self._kinematics_entry.Eval(context)
            if not relaxed and not _all_finite(kin.J):
                self._raise_orientation_singularity(context, mode, kin)
            task = self._task_entries[relaxed].Eval(context)
            x_d, xdot_d, xddot_d = (
                self._read(context, port) for port in self._desired_ports
            )
            # On all six rows (the same values row by row), then the task's.
            accel = (
                xddot_d
                + self._K_P * task_error(x_d, kin.x)
                + self._K_D * (xdot_d - kin.xdot)
            )
            rows = POSITION_TASK if relaxed else slice(0, TASK_SIZE)
            F = task.Lambda @ (accel[rows] + task.bias)
            tau = (
                task.J.T @ F
                + self._gravity_entry.Eval(context)
                + task.null_projector @ tau_0
            )
        if not _all_finite(tau):
            self._raise_non_finite(context, mode, tau)
        clipped = np.minimum(np.maximum(tau, self._lower_limits), self._effort_limits)
        return np.concatenate((tau, clipped))

    def _raise_orientation_singularity(self, context, mode, kin) -> None:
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

    def _raise_non_finite(self, context, mode: Mode, tau) -> None:
        raise RuntimeError(
            f"TaskSpaceController: non-finite torque {tau} in mode {mode.name} "
            f"at t = {context.get_time():.4g} s"
        )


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
