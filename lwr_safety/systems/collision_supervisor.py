"""CollisionSupervisor: the discrete block that decides the reaction mode."""

import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from lwr_safety.config_fields import PER_JOINT, field, field_error
from lwr_safety.modes import Mode, Transition
from lwr_safety.systems.momentum_observer import collision_index, residual_max

STRATEGIES = ("redundancy", "reflex")
"""The reaction strategies (:attr:`SupervisorConfig.strategy`)."""

THRESHOLDS = ("dynamic", "fixed")
"""The detection thresholds (:attr:`SupervisorConfig.threshold`)."""


@dc.dataclass
class SupervisorConfig:
    """The collision supervisor, eqs. (23), (25), (26)."""

    # Reaction strategy: "redundancy" (the paper's method: reflex in the null
    # space, relaxation, abort) or "reflex" (the baseline of eq. (9): on the
    # first detection abandon the task for tau = g + K_R r).
    strategy: str = field("redundancy", choices=STRATEGIES)
    # Update period of the discrete supervisor (s).
    period: float = field(1.0e-3, positive=True)
    # Detection thresholds r_low (Nm), 7 values, eq. (23). The paper: 1 % of
    # the maximum torques.
    r_low: list[float] = field(
        [2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4], length=PER_JOINT, positive=True
    )
    # Relaxation threshold r_relax (Nm), eq. (25); null = never relax.
    r_relax: float | None = field(None, positive=True)
    # Abort threshold r_abort (Nm), eq. (26); null = never abort.
    r_abort: float | None = field(None, positive=True)
    # Hold time (s): the supervisor returns from REACTING or RELAXED to a
    # lower level only after the residual has stayed below that level's
    # threshold for this long. 0 = return at once.
    hold_time: float = field(0.0, nonnegative=True)
    # Detection threshold: "fixed" (r_low, the paper's) or "dynamic" (r_low
    # plus a bound on the residual's model error that grows with the motion:
    # r_thr,i = r_low,i + F[k_v,i |qd_i| + k_a,i |qdd_i| + k_tau,i |tau_i|],
    # F the observer's filter K_I / (s + K_I); see DynamicThreshold).
    threshold: str = field("fixed", choices=THRESHOLDS)
    # Dynamic threshold: gain on the measured joint speed |qd_i| (Nm s/rad),
    # 7 values.
    threshold_velocity_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Dynamic threshold: gain on the measured joint acceleration |qdd_i|
    # (kg m^2), 7 values: inertia errors, above all the reflected inertias'.
    threshold_acceleration_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Dynamic threshold: gain on the commanded torque |tau_i|
    # (dimensionless), 7 values: the residual's share of tau that model
    # error leaves, e.g. 0.1 for +-10 % masses and inertias.
    threshold_torque_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Whether the controller reacts. False = detect only: the supervisor
    # records its modes (transitions, CD) but its mode output stays NOMINAL,
    # so that the motion, and the residual, are those of the free task (what
    # a detection campaign measures).
    react: bool = True

    def check(self, name: str = "") -> None:
        """Refuses thresholds out of order: r_low < r_relax < r_abort."""
        top = max(self.r_low)
        if self.r_relax is not None and self.r_relax <= top:
            raise field_error(
                name,
                "r_relax",
                f"must exceed every r_low (max {top} Nm), got {self.r_relax}",
            )
        if self.r_abort is not None:
            floor = self.r_relax if self.r_relax is not None else top
            which = "r_relax" if self.r_relax is not None else "every r_low"
            if self.r_abort <= floor:
                raise field_error(
                    name,
                    "r_abort",
                    f"must exceed {which} ({floor} Nm), got {self.r_abort}",
                )


@dc.dataclass(frozen=True)
class _State:
    mode: Mode = Mode.NOMINAL
    # Last update time at which the current mode's own condition held (s).
    last_high: float = 0.0
    transitions: tuple = ()

    def __deepcopy__(self, memo):
        # Immutable all the way down: a copy may share it. (Drake copies the
        # abstract state at every update; a deep copy of the growing record
        # of transitions was most of the update's cost.)
        return self


class CollisionSupervisor(LeafSystem):
    """Chooses the controller's mode from the residual, eqs. (23), (25), (26).

    A discrete system updated every ``config.period`` seconds. With the
    paper's strategy ("redundancy"):

    - NOMINAL while CD <= 1;
    - REACTING while CD > 1 (the reflex goes into the task's null space);
    - RELAXED while r_CD > r_relax (position-only task), if r_relax is set;
    - ABORTED once r_CD > r_abort, if r_abort is set: latched, the task is
      never resumed.

    Going up a level is immediate. Going down (RELAXED to REACTING, REACTING
    to NOMINAL, possibly two levels at once) happens once the current mode's
    condition has not held for ``config.hold_time`` seconds (0 = at the next
    update): this is how the paper's test 2 recovers its orientation after
    the contact. With strategy "reflex" (the baseline of eq. (9)) the first
    detection switches to REFLEX, latched.

    Every change is recorded as a :class:`Transition` in the system's state
    (so each context has its own record); read it with :meth:`transitions`.

    With ``config.threshold == "dynamic"`` the thresholds r_low,i of eq. (23)
    are read, at each update, from a second input ``threshold`` (n, Nm,
    e.g. a :class:`~lwr_safety.systems.dynamic_threshold.DynamicThreshold`)
    instead of ``config.r_low``. With ``config.react`` false the supervisor
    only detects: it records its modes as above, but its ``mode`` output
    stays NOMINAL.

    Input ports:
        residual: r (Nm), n.
        threshold: r_thr (Nm), n; only with ``config.threshold == "dynamic"``.

    Output ports:
        mode: the Mode code as a 1-vector.
        collision_index: CD of eq. (23), 1-vector (dimensionless).
        residual_max: r_CD of eq. (25), 1-vector (Nm).
    """

    def __init__(self, config: SupervisorConfig, num_joints: int | None = None):
        """Builds the supervisor.

        Args:
            config: thresholds, period, hold time and strategy.
            num_joints: n; defaults to ``len(config.r_low)``.
        """
        super().__init__()
        self._config = config
        self._r_low = np.asarray(config.r_low, dtype=float)
        n = len(self._r_low) if num_joints is None else num_joints
        if len(self._r_low) != n:
            raise ValueError(
                f"CollisionSupervisor: r_low has {len(self._r_low)} values, "
                f"expected {n}"
            )
        if np.any(self._r_low <= 0) or config.period <= 0:
            raise ValueError("CollisionSupervisor: r_low and period must be > 0")
        self._r_low_list = self._r_low.tolist()
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        self._threshold_port = None
        if getattr(config, "threshold", "fixed") == "dynamic":
            self._threshold_port = self.DeclareVectorInputPort("threshold", n)
        self._react = getattr(config, "react", True)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=config.period, offset_sec=0.0, update=self._update
        )
        state_ticket = {self.abstract_state_ticket(self._state_index)}
        self._mode_port = self.DeclareVectorOutputPort(
            "mode", 1, self._calc_mode, prerequisites_of_calc=state_ticket
        )
        # The inputs: the residual, and the dynamic thresholds if any.
        inputs = {self.input_port_ticket(self._residual_port.get_index())}
        if self._threshold_port is not None:
            inputs.add(self.input_port_ticket(self._threshold_port.get_index()))
        self.DeclareVectorOutputPort(
            "collision_index",
            1,
            lambda context, out: out.SetAtIndex(
                0, self._indices(self._residual(context), self._thresholds(context))[0]
            ),
            prerequisites_of_calc=inputs,
        )
        self.DeclareVectorOutputPort(
            "residual_max",
            1,
            lambda context, out: out.SetAtIndex(
                0, self._indices(self._residual(context), self._thresholds(context))[2]
            ),
            prerequisites_of_calc=inputs,
        )

    @property
    def config(self) -> SupervisorConfig:
        """The supervisor's configuration."""
        return self._config

    def _residual(self, context) -> np.ndarray:
        return self._residual_port.Eval(context)

    def _calc_mode(self, context, output: BasicVector) -> None:
        state = context.get_abstract_state(self._state_index).get_value()
        output.SetAtIndex(0, float(state.mode) if self._react else 0.0)

    def mode(self, context) -> Mode:
        """The current mode held in ``context``."""
        return context.get_abstract_state(self._state_index).get_value().mode

    def transitions(self, context) -> list[Transition]:
        """Every transition so far in ``context``, oldest first."""
        return list(
            context.get_abstract_state(self._state_index).get_value().transitions
        )

    def _thresholds(self, context) -> list[float]:
        """r_low (fixed), or the ``threshold`` input's values (dynamic)."""
        if self._threshold_port is None:
            return self._r_low_list
        return self._threshold_port.Eval(context).tolist()

    def _indices(self, r: np.ndarray, r_low=None) -> tuple[float, int, float, int]:
        """CD and its joint (eq. 23), r_CD and its joint (eq. 25).

        collision_index and residual_max on Python floats (fixed thresholds
        were checked once): a few microseconds per update.
        """
        r_low = self._r_low_list if r_low is None else r_low
        magnitudes = [abs(x) for x in r.tolist()]
        if not math.isfinite(sum(magnitudes)) or self._threshold_port is not None:
            return (*collision_index(r, r_low), *residual_max(r))
        ratios = [x / low for x, low in zip(magnitudes, r_low, strict=True)]
        cd = max(ratios)
        r_cd = max(magnitudes)
        return cd, ratios.index(cd), r_cd, magnitudes.index(r_cd)

    def _level(self, r: np.ndarray, r_low=None) -> tuple[Mode, int, str]:
        """The mode that the residual alone asks for, its joint and cause."""
        config = self._config
        cd, cd_joint, r_cd, r_joint = self._indices(r, r_low)
        if config.strategy == "reflex":
            if cd > 1.0:
                return Mode.REFLEX, cd_joint, "CD > 1"
            return Mode.NOMINAL, cd_joint, "CD <= 1"
        if config.r_abort is not None and r_cd > config.r_abort:
            return Mode.ABORTED, r_joint, "r_CD > r_abort"
        if config.r_relax is not None and r_cd > config.r_relax:
            return Mode.RELAXED, r_joint, "r_CD > r_relax"
        if cd > 1.0:
            return Mode.REACTING, cd_joint, "CD > 1"
        return Mode.NOMINAL, cd_joint, "CD <= 1"

    def _next(self, state: _State, t: float, r: np.ndarray, r_low=None) -> _State:
        if state.mode in (Mode.ABORTED, Mode.REFLEX):
            return state  # latched
        level, joint, cause = self._level(r, r_low)
        if level >= state.mode:
            new_mode, last_high = level, t
        elif t - state.last_high >= self._config.hold_time:
            new_mode, last_high = level, t
            cause = {
                Mode.REACTING: "r_CD <= r_relax",
                Mode.NOMINAL: "CD <= 1",
            }[level]
        else:
            return state
        transitions = state.transitions
        if new_mode != state.mode:
            transitions = transitions + (
                Transition(t, state.mode, new_mode, joint, float(r[joint]), cause),
            )
        return _State(new_mode, last_high, transitions)

    def _update(self, context, discrete_state) -> None:
        state = context.get_abstract_state(self._state_index).get_value()
        r = self._residual(context)
        if self._threshold_port is None:
            new_state = self._next(state, context.get_time(), r)
        else:
            new_state = self._next(
                state, context.get_time(), r, self._thresholds(context)
            )
        if new_state is not state:
            discrete_state.get_mutable_abstract_state(self._state_index).set_value(
                new_state
            )
