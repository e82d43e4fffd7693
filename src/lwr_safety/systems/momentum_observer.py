"""The momentum residual observer of eq. (7): :class:`MomentumObserver`.

The scalar detection signals that the supervisor computes from its output,
:func:`collision_detection_index` (eq. (23)) and :func:`residual_max`
(eq. (25)), are those of :mod:`lwr_safety.detection`, importable from here
too.
"""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from lwr_safety import dynamics
from lwr_safety.config_fields import PER_JOINT, field
from lwr_safety.detection import (
    collision_detection_index,
    collision_index,
    residual_max,
)


@dc.dataclass
class ObserverConfig:
    """The momentum residual observer, eq. (7)."""

    # Observer gain K_I (1/s), 7 values. The paper: 100.
    K_I: list[float] = field([100.0] * 7, length=PER_JOINT, positive=True)
    # Sampling period of the observer (s): 0 = the continuous-state observer
    # (the paper's); > 0 = the discrete-time residual updated at this period,
    # e.g. 1e-3 for the real LWR's 1 kHz (see MomentumObserver). It must
    # then equal controller.period, as the observer integrates the torque
    # held over each period.
    period: float = field(0.0, nonnegative=True)
    # Whether f of eq. (7) includes the joint friction model (viscous and
    # Coulomb, Jubien et al.'s values times model_error.friction_scale):
    # the observer then cancels the friction it knows of.
    friction: bool = False
    # Whether the sampled observer integrates the torque commanded one
    # sample earlier: the one the actuators apply when they are a sample
    # late (sensing.torque_delay), a delay the robot's torque interface has
    # and knows. Needs period > 0.
    torque_delay: bool = False


@dc.dataclass
class _ObserverTerms:
    """The observer's dynamic terms at one state.

    Attributes:
        state: the state input they were computed at, as a list (compiled
            backend; None before the first computation).
        p: the momentum M(q) qd (Nm s), n values.
        beta: C^T(q, qd) qd - g(q) - f(q, qd) (Nm), n values.
        bias: -C(q, qd) qd - g(q) - f(q, qd) (Nm), n values.
    """

    state: list | None = None
    p: np.ndarray | None = None
    beta: np.ndarray | None = None
    bias: np.ndarray | None = None


class MomentumObserver(LeafSystem):
    r"""The momentum-based residual r of eq. (7), continuous or sampled.

    .. math::
        r(t) = K_I \left[p(t) - p(0) - \int_0^t (\tau + C^T(q, \dot q)\dot q
               - g(q) - f(q, \dot q) + r)\, ds\right],\quad p = M(q)\dot q.

    Its dynamics are eq. (8), dr/dt = K_I (tau_K - r): r is the external
    (collision) joint torque tau_K passed through K_I / (s + K_I), whatever
    the commanded torque.

    The n continuous states are z = p(0) + integral(...), so that
    r = K_I (p - z) and dz/dt = tau + C^T qd - g - f + r. The residual is zero
    at t = 0 when z(0) = p(0), whatever the initial velocity: an
    initialization event sets z = p(q, qd) from the ``state`` input when a
    Simulator is initialized, and :meth:`set_initial_state` does the same by
    hand (for a context that is not run by a Simulator, or to restart). A
    context's default state is z = 0, correct only for a robot at rest.

    With ``period`` T > 0 the observer is the discrete-time residual that a
    1 kHz robot controller runs: n discrete states z_k, updated at t_k = k T
    (periodic discrete update) by

    .. math::
        z_{k+1} = z_k + T\,(\tau_k + C^T \dot q_k - g_k - f_k + r_k),\quad
        r_k = K_T\,(p_k - z_k),\quad K_T = (1 - e^{-K_I T}) / T,

    the terms at the state and torque sampled at t_k. Since p_{k+1} - p_k is
    the integral of tau + C^T qd - g - f + tau_K over the period, this gives

    .. math::
        r_{k+1} = e^{-K_I T} r_k + (1 - e^{-K_I T})\,\bar\tau_{K,k}
                  + (1 - e^{-K_I T})\,(\bar\tau_k - \tau_k
                  + \bar\beta_k - \beta_k),

    bars denoting means over [t_k, t_{k+1}] and beta = C^T qd - g - f: the
    exact discretization of eq. (8)'s filter K_I / (s + K_I) for a
    piecewise-constant tau_K (its step response at the samples is the
    continuous one, 1 - e^{-K_I t_k}), stable for any K_I T, with the error
    of the rectangle rule on beta (and on tau, unless tau is held over the
    period, as by a sampled controller). The gain K_T replaces K_I of the
    standard Euler discretization (K_I T = 0.1 at 1 kHz: K_T = 0.952 K_I).
    The ``residual`` output is K_T (p - z) with p from the ``state`` input:
    at each sample instant it is r_k, which systems updated at t_k (the
    supervisor, a sampled controller) read before z moves on to z_{k+1};
    between samples it follows p(t) (log it at the period to see r_k only).
    The ``actuation`` input is read at the sample instants only and must then
    be the torque applied over the coming period: in a closed loop, that of a
    controller sampled at the same instants (a continuous controller reacting
    to r would feed the rectangle rule's error on tau back into r).

    The dynamic terms come from the plant it is given (the arm-only model,
    never the simulated scene): M(q), g(q) = gravity, f = joint damping and
    every other force element (:func:`lwr_safety.dynamics.dissipative_forces`)
    and C^T qd (:class:`lwr_safety.dynamics.CoriolisTransposeTimesV`, exact).
    Two backends compute them, with the same values to rounding:
    ``"compiled"``, one call per state into
    :class:`lwr_safety.dynamics.ArmDynamics` (the plant's tree, compiled;
    gravity and joint damping are the only force elements it models), the
    terms kept with the state input's value they were computed at and
    computed again only for another value (they are a pure function of it;
    the recursive passes are shared with a TaskSpaceController on the same
    plant, see :class:`~lwr_safety.dynamics.ArmDynamics`), and ``"drake"``,
    Drake's queries on the model's context through pydrake (any force
    element), as cache entries as in Drake's InverseDynamics: the robot
    model's context with the measured state set depends on the ``state``
    input, and p = M qd, C^T qd - g - f and -C qd - g - f on it.

    .. pydrake_system::

        name: MomentumObserver
        input_ports:
        - state
        - actuation
        output_ports:
        - residual
        - inertial_torque

    - ``state`` (2n): the robot state [q; qd] (rad, rad/s), the plant's
      state output.
    - ``actuation`` (n): the commanded generalized torque tau (Nm), in the
      plant's velocity order. For the LWR (one actuator per joint, B = I) it
      is the plant's actuation input; for an underactuated plant pass B u.
    - ``residual`` (n): r (Nm). It has no direct feedthrough from
      ``actuation`` (only from ``state``), so a controller may read the
      residual and drive the observer's actuation without an algebraic loop.
    - ``inertial_torque`` (n): tau - C(q, qd) qd - g - f (Nm), M(q) qdd as
      the model predicts it with no collision (M qdd - tau_K), at the state
      and torque inputs.

    Args:
        plant: a finalized MultibodyPlant with revolute or prismatic joints
            (num_positions == num_velocities == n), the robot model.
        K_I: the observer gain (1/s), a positive scalar or n positive values.
        period: the sampling period T (s); 0 (the default) for the
            continuous-state observer.
        backend: ``"compiled"``, ``"drake"``, or None: compiled when the
            kernel was built and the plant has no force element other than
            gravity and joint damping, drake otherwise (a RuntimeWarning says
            when the kernel is missing). The backend used is
            :attr:`backend`.
        friction: None, or a callable v -> the generalized force (Nm, n
            values) that a friction the plant does not model applies at
            joint velocities v, e.g. :func:`lwr_safety.systems.joint_friction.
            friction_torque` with identified coefficients: it is added to
            the plant's force elements in f.

    Raises:
        ValueError: if K_I is not positive and finite, or has the wrong length,
            the period is negative or not finite, or the plant is not
            supported (by the backend asked for).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        K_I,
        backend: str | None = None,
        period: float = 0.0,
        friction=None,
    ):
        super().__init__()
        self._friction = friction
        if not plant.is_finalized():
            raise ValueError("MomentumObserver needs a finalized plant")
        n = plant.num_velocities()
        if plant.num_positions() != n:
            raise ValueError(
                f"MomentumObserver needs qdot = v: the plant has "
                f"{plant.num_positions()} positions and {n} velocities"
            )
        K = np.asarray(K_I, dtype=float)
        if K.ndim == 0:
            K = np.full(n, float(K))
        if K.shape != (n,):
            raise ValueError(
                f"K_I must be a scalar or {n} values (one per joint), got shape "
                f"{np.shape(K_I)}"
            )
        if not np.all(np.isfinite(K)) or np.any(K <= 0):
            raise ValueError(f"K_I must be positive and finite, got {K.tolist()}")
        period = float(period)
        if not np.isfinite(period) or period < 0:
            raise ValueError(f"period must be >= 0 and finite, got {period}")
        self._plant = plant
        self._n = n
        self._K_I = K
        self._period = period
        # The gain of the residual: K_I, or K_T of the exact discretization.
        self._K = K if period == 0 else -np.expm1(-K * period) / period
        self._backend, self._model = dynamics.make_system_backend(
            plant, None, backend, "MomentumObserver"
        )
        self._observer_terms = (
            None if self._model is None else self._model.kernel.observer_terms
        )
        if self._model is None:
            self._coriolis_transpose = dynamics.coriolis_transpose_evaluator(plant)

        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._actuation_port = self.DeclareVectorInputPort("actuation", n)
        if period == 0:
            self.DeclareContinuousState(n)
            z_ticket = self.xc_ticket()
        else:
            self.DeclareDiscreteState(n)
            self.DeclarePeriodicDiscreteUpdateEvent(
                period_sec=period, offset_sec=0.0, update=self._discrete_update
            )
            z_ticket = self.xd_ticket()
        state_ticket = self.input_port_ticket(self._state_port.get_index())
        if self._model is not None:
            # Compiled: the terms are a pure function of the state input's
            # value, kept with the value they were computed at (_terms).
            self._last_terms = None
            self._eval_terms = self._terms
            terms_tickets = {state_ticket}
        else:
            self._plant_context_entry = self.DeclareCacheEntry(
                "the robot model's context at the measured state",
                ValueProducer(
                    allocate=self._new_plant_context,
                    calc=self._calc_plant_context,
                ),
                {state_ticket},
            )
            self._terms_entry = self.DeclareCacheEntry(
                "p = M qd, C^T qd - g - f and -C qd - g - f",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(_ObserverTerms()),
                    calc=self._calc_terms,
                ),
                {self._plant_context_entry.ticket()},
            )
            self._eval_terms = self._terms_entry.Eval
            terms_tickets = {self._terms_entry.ticket()}
        self._residual_port = self.DeclareVectorOutputPort(
            "residual",
            BasicVector(n),
            self._calc_residual,
            prerequisites_of_calc=terms_tickets | {z_ticket},
        )
        self._inertial_torque_port = self.DeclareVectorOutputPort(
            "inertial_torque",
            BasicVector(n),
            self._calc_inertial_torque,
            prerequisites_of_calc=terms_tickets
            | {self.input_port_ticket(self._actuation_port.get_index())},
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)

    @property
    def backend(self) -> str:
        """How the dynamic terms are computed: ``"compiled"`` or ``"drake"``."""
        return self._backend

    @property
    def period(self) -> float:
        """The sampling period T (s); 0 for the continuous-state observer."""
        return self._period

    @property
    def K_I(self) -> np.ndarray:
        """The observer gains (1/s), n values."""
        return self._K_I.copy()

    def get_state_input_port(self):
        """The ``state`` input port (2n)."""
        return self._state_port

    def get_actuation_input_port(self):
        """The ``actuation`` input port (n)."""
        return self._actuation_port

    def get_residual_output_port(self):
        """The ``residual`` output port (n)."""
        return self._residual_port

    def get_inertial_torque_output_port(self):
        """The ``inertial_torque`` output port (n)."""
        return self._inertial_torque_port

    def _new_plant_context(self):
        # Through self, not a closure over the plant, so that
        # simulation.release_python_systems can free the plant.
        return AbstractValue.Make(self._plant.CreateDefaultContext())

    def _calc_plant_context(self, context, value):
        self._plant.SetPositionsAndVelocities(
            value.get_mutable_value(), self._state_port.Eval(context)
        )

    def _terms(self, context) -> _ObserverTerms:
        """The compiled terms at the state input's value.

        Computed in one kernel call for a value other than the last one's
        (a Simulator evaluates a state again at its step start).
        """
        x = self._state_port.Eval(context)
        state = x.tolist()
        terms = self._last_terms
        if terms is not None and terms.state == state:
            return terms
        n = self._n
        # p = M v, C^T v - g - f and -C v - g - f, one compiled call.
        out = self._observer_terms(x[:n], x[n:])
        beta, bias = out[n : 2 * n], out[2 * n :]
        if self._friction is not None:
            friction = self._friction(x[n:])
            beta, bias = beta + friction, bias + friction
        terms = _ObserverTerms(state=state, p=out[:n], beta=beta, bias=bias)
        self._last_terms = terms
        return terms

    def _calc_terms(self, context, value):
        """The terms from Drake's queries (drake backend)."""
        n = self._n
        x = self._state_port.Eval(context)
        terms = value.get_mutable_value()
        plant = self._plant
        plant_context = self._plant_context_entry.Eval(context)
        v = x[n:]
        terms.p = plant.CalcMassMatrix(plant_context) @ v
        # -g - f: every force element (gravity, damping, ...), Drake's sign.
        forces = dynamics.force_element_forces(plant, plant_context)
        terms.beta = self._coriolis_transpose(plant_context, v) + forces
        terms.bias = forces - plant.CalcBiasTerm(plant_context)
        if self._friction is not None:
            friction = self._friction(x[n:])
            terms.beta = terms.beta + friction
            terms.bias = terms.bias + friction

    def _z(self, context) -> np.ndarray:
        if self._period == 0:
            return context.get_continuous_state_vector().CopyToVector()
        return context.get_discrete_state(0).CopyToVector()

    def _residual(self, context) -> np.ndarray:
        return self._K * (self._eval_terms(context).p - self._z(context))

    def _calc_residual(self, context, output):
        output.SetFromVector(self._residual(context))

    def _calc_inertial_torque(self, context, output):
        output.SetFromVector(
            self._actuation_port.Eval(context) + self._eval_terms(context).bias
        )

    def DoCalcTimeDerivatives(self, context, derivatives):
        """dz/dt = tau + C^T qd - g - f + r (continuous-state observer only)."""
        if self._period > 0:
            return  # No continuous state: nothing to evaluate.
        terms = self._eval_terms(context)
        z = context.get_continuous_state_vector().CopyToVector()
        r = self._K_I * (terms.p - z)
        tau = self._actuation_port.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(tau + terms.beta + r)

    def _discrete_update(self, context, discrete_state):
        """z_{k+1} = z_k + T (tau_k + C^T qd_k - g_k - f_k + r_k)."""
        terms = self._eval_terms(context)
        z = context.get_discrete_state(0).CopyToVector()
        r = self._K * (terms.p - z)
        tau = self._actuation_port.Eval(context)
        discrete_state.get_mutable_vector(0).SetFromVector(
            z + self._period * (tau + terms.beta + r)
        )

    def _initialize(self, context, state):
        p = self._eval_terms(context).p
        if self._period == 0:
            state.get_mutable_continuous_state().get_mutable_vector().SetFromVector(p)
        else:
            state.get_mutable_discrete_state(0).SetFromVector(p)

    def set_initial_state(self, context, q0, v0) -> None:
        """Sets z = p(q0, v0) in ``context``, so that r = 0 at q0, v0.

        Args:
            context: a context of this system (not of the plant).
            q0: the robot's initial positions (n).
            v0: the robot's initial velocities (n).
        """
        plant = self._plant
        plant_context = plant.CreateDefaultContext()
        plant.SetPositionsAndVelocities(plant_context, np.r_[q0, v0])
        p0 = plant.CalcMassMatrix(plant_context) @ np.asarray(v0, float)
        if self._period == 0:
            context.SetContinuousState(p0)
        else:
            context.SetDiscreteState(0, p0)


__all__ = [
    "MomentumObserver",
    "collision_detection_index",
    "collision_index",
    "residual_max",
]
