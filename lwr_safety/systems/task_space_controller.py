"""Task-space control with dynamically consistent redundancy resolution.

The paper's eqs. (18)-(21), (24) and (26) (De Luca and Ferrajoli, IROS 2008),
on the arm-only plant (the controller does not know the obstacle).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from lwr_safety.dynamics import coriolis_times_v, gravity, mass_matrix
from lwr_safety.kinematics import (
    POSITION_TASK,
    TASK_SIZE,
    calc_task_kinematics,
    end_effector_frame,
    task_error,
)
from lwr_safety.modes import Mode
from lwr_safety.plant import effort_limits as plant_effort_limits
from lwr_safety.scenario import ControllerConfig

_EIGEN_FLOOR = 1e-14
"""Relative floor of the damped eigenvalues, used even when the damping is 0."""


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
    J: np.ndarray, M_cholesky: np.ndarray, singularity_damping: float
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

    Returns:
        The :class:`TaskDynamics`.
    """
    L = M_cholesky
    n = L.shape[0]
    B = np.linalg.solve(L, J.T)
    norms = np.linalg.norm(B, axis=0)
    # A task row that is exactly lost (e.g. the stretched arm's radial
    # direction) keeps scale 1: its singular value is then 0 and is damped.
    d = np.where(norms > 1e-12 * np.max(norms), 1.0 / np.maximum(norms, 1e-300), 1.0)
    U, s, Vt = np.linalg.svd(B * d, full_matrices=False)
    s2 = s**2
    floor = max(float(singularity_damping), _EIGEN_FLOOR) * s2[0]
    s2_damped = np.maximum(s2, floor)
    DV = d[:, None] * Vt.T
    Lambda = (DV / s2_damped) @ DV.T
    Linv_T_U = np.linalg.solve(L.T, U)  # L^-T U, so (L^-T U)^T = U^T L^-1.
    H_M = (DV * (s / s2_damped)) @ Linv_T_U.T
    null_projector = np.eye(n) - ((L @ U) * (s2 / s2_damped)) @ Linv_T_U.T
    return TaskDynamics(
        Lambda=0.5 * (Lambda + Lambda.T),
        H_M=H_M,
        null_projector=null_projector,
        damped=bool(np.any(s2 < floor)),
    )


@dc.dataclass
class _Dynamics:
    M: np.ndarray
    L: np.ndarray
    g: np.ndarray
    Cv: np.ndarray
    Minv_Cv: np.ndarray


@dc.dataclass
class _TaskTerms:
    terms: TaskDynamics
    J: np.ndarray
    # J M^-1 C qdot - Jdot qdot: F = Lambda (xdd_d + K_P e + K_D ed + bias).
    bias: np.ndarray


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
    ``actuation`` either way.

    Every heavy term is computed once per state in a cache entry that
    depends on the ``state`` input only: the internal plant context, the
    kinematics (x, J, Jdot qdot), the dynamics (M, its Cholesky factor, g,
    C qdot) and the task terms (full and position-only, each computed only
    when a mode needs it). The outputs ``x``, ``task_error`` and
    ``task_error_rate`` use the kinematics only. Inputs are read only when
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
    ):
        """Builds the controller.

        Args:
            plant: the finalized arm-only plant (e.g. from
                :func:`lwr_safety.plant.make_arm_plant`); only read.
            config: the scenario's controller gains and options.
            effort_limits: actuator torque limits (Nm), n values; None for the
                limits of the plant's actuators.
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

        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._x_desired_port = self.DeclareVectorInputPort("x_desired", TASK_SIZE)
        self._xdot_desired_port = self.DeclareVectorInputPort("xdot_desired", TASK_SIZE)
        self._xddot_desired_port = self.DeclareVectorInputPort(
            "xddot_desired", TASK_SIZE
        )
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        self._mode_port = self.DeclareVectorInputPort("mode", 1)

        def ticket(port):
            return self.input_port_ticket(port.get_index())

        self._plant_context_cache = self.DeclareCacheEntry(
            "plant context at the input state",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(plant.CreateDefaultContext()),
                calc=self._calc_plant_context,
            ),
            {ticket(self._state_port)},
        )
        context_ticket = {self._plant_context_cache.ticket()}
        self._kinematics_cache = self.DeclareCacheEntry(
            "task kinematics x, J, Jdot qdot",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(object()),
                calc=self._calc_kinematics,
            ),
            context_ticket,
        )
        self._dynamics_cache = self.DeclareCacheEntry(
            "M, chol(M), g, C qdot",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(object()),
                calc=self._calc_dynamics,
            ),
            context_ticket,
        )
        kin_dyn = {self._kinematics_cache.ticket(), self._dynamics_cache.ticket()}
        self._full_task_cache = self.DeclareCacheEntry(
            "Lambda, H_M of the full task",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(object()),
                calc=lambda context, value: value.set_value(
                    self._calc_task_terms(context, slice(0, TASK_SIZE))
                ),
            ),
            kin_dyn,
        )
        self._relaxed_task_cache = self.DeclareCacheEntry(
            "Lambda, H_M of the position-only task",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(object()),
                calc=lambda context, value: value.set_value(
                    self._calc_task_terms(context, POSITION_TASK)
                ),
            ),
            kin_dyn,
        )
        self._torque_cache = self.DeclareCacheEntry(
            "unsaturated torque",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(n)),
                calc=lambda context, value: value.set_value(self._calc_torque(context)),
            ),
            kin_dyn
            | {self._full_task_cache.ticket(), self._relaxed_task_cache.ticket()}
            | {
                ticket(p)
                for p in (
                    self._x_desired_port,
                    self._xdot_desired_port,
                    self._xddot_desired_port,
                    self._residual_port,
                    self._mode_port,
                )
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
                self._torque_cache.Eval(context)
            ),
            {self._torque_cache.ticket()},
        )
        self._x_port = self.DeclareVectorOutputPort(
            "x",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                self._kinematics_cache.Eval(context).x
            ),
            {self._kinematics_cache.ticket()},
        )
        self._task_error_port = self.DeclareVectorOutputPort(
            "task_error",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                task_error(
                    self._read(context, self._x_desired_port),
                    self._kinematics_cache.Eval(context).x,
                )
            ),
            {self._kinematics_cache.ticket(), ticket(self._x_desired_port)},
        )
        self._task_error_rate_port = self.DeclareVectorOutputPort(
            "task_error_rate",
            BasicVector(TASK_SIZE),
            lambda context, output: output.SetFromVector(
                self._read(context, self._xdot_desired_port)
                - self._kinematics_cache.Eval(context).xdot
            ),
            {self._kinematics_cache.ticket(), ticket(self._xdot_desired_port)},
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

    def get_actuation_output_port(self):
        """The ``actuation`` output port (saturated torque)."""
        return self._actuation_port

    @property
    def effort_limits(self) -> np.ndarray:
        """The torque limits (Nm) applied when ``config.saturate``."""
        return self._effort_limits.copy()

    # Calculations.
    def _read(self, context, port) -> np.ndarray:
        value = port.Eval(context)
        if not np.all(np.isfinite(value)):
            raise RuntimeError(
                f"TaskSpaceController: input port '{port.get_name()}' has a "
                f"non-finite value at t = {context.get_time()}: {value}"
            )
        return value

    def _read_mode(self, context) -> Mode:
        code = self._read(context, self._mode_port)[0]
        try:
            if code != round(code):
                raise ValueError
            return Mode(int(round(code)))
        except ValueError:
            raise ValueError(
                f"TaskSpaceController: input port 'mode' has {code}, which is "
                f"not a Mode code ({', '.join(f'{m.name}={m.value}' for m in Mode)})"
            ) from None

    def _calc_plant_context(self, context, value):
        state = self._read(context, self._state_port)
        plant_context = value.get_mutable_value()
        self._plant.SetPositionsAndVelocities(plant_context, state)

    def _calc_kinematics(self, context, value):
        plant_context = self._plant_context_cache.Eval(context)
        value.set_value(calc_task_kinematics(self._plant, plant_context, self._frame_E))

    def _calc_dynamics(self, context, value):
        plant_context = self._plant_context_cache.Eval(context)
        M = mass_matrix(self._plant, plant_context)
        L = np.linalg.cholesky(M)
        Cv = coriolis_times_v(self._plant, plant_context)
        Minv_Cv = np.linalg.solve(L.T, np.linalg.solve(L, Cv))
        value.set_value(
            _Dynamics(
                M=M, L=L, g=gravity(self._plant, plant_context), Cv=Cv, Minv_Cv=Minv_Cv
            )
        )

    def _calc_task_terms(self, context, rows) -> _TaskTerms:
        kin = self._kinematics_cache.Eval(context)
        dyn = self._dynamics_cache.Eval(context)
        J = kin.J[rows]
        return _TaskTerms(
            terms=dynamically_consistent_terms(J, dyn.L, self._damping),
            J=J,
            bias=J @ dyn.Minv_Cv - kin.Jdot_qdot[rows],
        )

    def _calc_torque(self, context) -> np.ndarray:
        mode = self._read_mode(context)
        dyn = self._dynamics_cache.Eval(context)
        v = self._read(context, self._state_port)[self._n :]
        if mode == Mode.ABORTED:
            r = self._read(context, self._residual_port)
            tau = self._K_R * r - self._K_V * v + dyn.g
        elif mode == Mode.REFLEX:
            r = self._read(context, self._residual_port)
            tau = dyn.g + self._K_R * r
        else:
            tau_0 = -self._K_V0 * v
            if mode in (Mode.REACTING, Mode.RELAXED):
                tau_0 = tau_0 + self._K_R0 * self._read(context, self._residual_port)
            kin = self._kinematics_cache.Eval(context)
            if mode != Mode.RELAXED and not np.all(np.isfinite(kin.J)):
                raise RuntimeError(
                    "TaskSpaceController: the task orientation is at the "
                    f"roll-pitch-yaw singularity (pitch = {kin.x[4]:.4f} rad) at "
                    f"t = {context.get_time()} in mode {mode.name}: the full "
                    "task is undefined there; choose an orientation with "
                    "|pitch| < 1 rad"
                )
            if mode == Mode.RELAXED:
                rows, task = POSITION_TASK, self._relaxed_task_cache.Eval(context)
            else:
                rows, task = slice(0, TASK_SIZE), self._full_task_cache.Eval(context)
            x_d = self._read(context, self._x_desired_port)
            xdot_d = self._read(context, self._xdot_desired_port)
            xddot_d = self._read(context, self._xddot_desired_port)
            e = task_error(x_d, kin.x)[rows]
            edot = (xdot_d - kin.xdot)[rows]
            F = task.terms.Lambda @ (
                xddot_d[rows] + self._K_P[rows] * e + self._K_D[rows] * edot + task.bias
            )
            tau = task.J.T @ F + dyn.g + task.terms.null_projector @ tau_0
        if not np.all(np.isfinite(tau)):
            raise RuntimeError(
                f"TaskSpaceController: non-finite torque {tau} in mode {mode.name} "
                f"at t = {context.get_time()}"
            )
        return tau

    def _calc_actuation(self, context, output):
        tau = self._torque_cache.Eval(context)
        if self._config.saturate:
            tau = np.clip(tau, -self._effort_limits, self._effort_limits)
        output.SetFromVector(tau)


__all__ = ["TaskDynamics", "TaskSpaceController", "dynamically_consistent_terms"]
