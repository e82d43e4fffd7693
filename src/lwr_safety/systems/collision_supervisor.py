"""CollisionSupervisor: the discrete block that decides the reaction mode."""

import dataclasses as dc
import math
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector,
    EventStatus,
    LeafSystem,
    ValueProducer,
)

from lwr_safety.config_fields import PER_JOINT, field, field_error
from lwr_safety.detection import collision_index, residual_max
from lwr_safety.modes import Mode, Transition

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
    # F the observer's filter K_I / (s + K_I), plus the late velocity's terms
    # of the gains below; see DynamicThreshold).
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
    # Dynamic threshold: the Coulomb friction F_S (Nm), 7 values, whose turn
    # at a velocity reversal the bound covers: the observer's friction model
    # (smoothed over model_error.friction_velocity) at a measured velocity
    # off by the sensing's lag times |qdd| plus its quantization step.
    threshold_reversal_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Dynamic threshold: gain on the fast part of the acceleration,
    # |qdd_i - F[qdd_i]| (kg m^2), 7 values, added unfiltered: the momentum
    # error of a late velocity, about K_I lag max M_ii.
    threshold_lag_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Dynamic threshold: gain (dimensionless; 1 = the prediction itself) on
    # the residual's error that a differentiated velocity's lag predicts,
    # from the torque tau - C qd - g - f that accelerates the arm, added
    # unfiltered: the momentum error of a late velocity, from the model
    # instead of the measured acceleration (it holds no collision torque).
    threshold_momentum_lag_gain: list[float] = field(
        [0.0] * 7, length=PER_JOINT, nonnegative=True
    )
    # Dynamic threshold: cancel that predicted error in the residual the
    # supervisor compares instead of covering it (then
    # threshold_momentum_lag_gain and threshold_lag_gain stay 0):
    # r - K_T (e - F[e]). Needs sensing.velocity: differentiated.
    momentum_lag_compensation: bool = False
    # Dynamic threshold: cut-off (Hz) of a first-order low-pass on the
    # residual the supervisor compares and on the threshold's growth, which
    # cuts the quantized velocity's noise; null = none. With either option
    # every comparison of the supervisor (r_low, r_relax, r_abort) reads
    # that residual; the controller's reaction keeps the observer's.
    residual_cutoff: float | None = field(None, positive=True)
    # Whether the controller reacts. False = detect only: the supervisor
    # records its modes (transitions, CD) but its mode output stays NOMINAL,
    # so that the motion, and the residual, are those of the free task (what
    # a detection campaign measures).
    react: bool = True

    def residual_options(self) -> list[str]:
        """The fields set that shape the residual the supervisor compares.

        ``momentum_lag_compensation`` and ``residual_cutoff``, those on: with
        any, the dynamic threshold's ``detection_residual`` is compared.
        """
        return [
            option
            for option, on in (
                ("momentum_lag_compensation", self.momentum_lag_compensation),
                ("residual_cutoff", self.residual_cutoff is not None),
            )
            if on
        ]

    def check(self, name: str = "") -> None:
        """Refuses thresholds out of order: r_low < r_relax < r_abort.

        Also the dynamic threshold's residual options without it, and the
        late velocity's momentum error both cancelled and covered.
        """
        for option in self.residual_options():
            if self.threshold != "dynamic":
                raise field_error(
                    name,
                    option,
                    "is an option of the dynamic threshold: it needs "
                    f"threshold = dynamic, got {self.threshold!r} (for fixed "
                    "thresholds set momentum_lag_compensation to false and "
                    "residual_cutoff to null)",
                )
        for gain in ("threshold_momentum_lag_gain", "threshold_lag_gain"):
            if self.momentum_lag_compensation and any(
                k > 0 for k in getattr(self, gain)
            ):
                raise field_error(
                    name,
                    "momentum_lag_compensation",
                    f"cancels the momentum error that {gain} covers: set that "
                    "gain to 0, or momentum_lag_compensation to false",
                )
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


_MODES = tuple(sorted(Mode))
"""The modes by integer code (the codes are 0, 1, ...)."""

_DID_NOTHING = EventStatus.DidNothing()
"""The status of an update that leaves the state as it is (copied by Drake)."""


class _State(NamedTuple):
    """What the hysteresis needs of the supervisor's discrete state."""

    mode: Mode
    # Last update time at which the current mode's own condition held (s).
    last_high: float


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

    .. pydrake_system::

        name: CollisionSupervisor
        input_ports:
        - residual
        - threshold (optional)
        output_ports:
        - mode
        - collision_index
        - residual_max

    Input ports: ``residual`` (r, n, Nm); ``threshold`` (r_thr, n, Nm), only
    with ``config.threshold == "dynamic"``: the thresholds r_low,i of eq.
    (23) are then read from it at each update (e.g. from a
    :class:`~lwr_safety.systems.dynamic_threshold.DynamicThreshold`) instead
    of ``config.r_low``.

    Output ports: ``mode`` (1: the :class:`Mode` integer code as a float;
    NOMINAL whatever the state with ``config.react`` false, which makes the
    supervisor detect only), ``collision_index`` (1: CD of eq. (23),
    dimensionless), ``residual_max`` (1: r_CD of eq. (25), Nm). The last two
    are direct feedthrough of the inputs.

    State: the discrete vector [mode code, last_high, count]: last_high the
    last update time (s) at which the current mode's own condition held,
    above NOMINAL (the hold time counts from it); count the number of
    transitions so far. It changes in a periodic unrestricted update: Drake
    handles the unrestricted updates at t_k before the discrete ones, so a
    discrete block updated at t_k (e.g. the ZeroOrderHold of a sampled
    controller's torque) reads the mode chosen at t_k.

    Timing: Drake's Simulator handles the publish events at t_k (a
    VectorLogSink's, say) at the end of the step that reaches t_k, and the
    update events at t_k at the start of the next step. A logger therefore
    logs at t_k the mode of the last update strictly before t_k (the initial
    mode at t = 0): a mode change at t_k shows in a log of period
    ``config.period`` at t_k + ``config.period``.

    Record: each change of mode is stored, as a :class:`Transition`, in a
    record kept in the context (a cache entry with storage of its own, as
    Drake's VectorLogSink keeps its log), so that each context has its own
    and a cloned context a copy; read it with :meth:`transitions`. The
    state's count says how many of its entries are the context's history:
    a context reset to its default state has none, and an update after a
    reset overwrites the entries beyond the count.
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
        self._last_indices = None
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        self._threshold_port = None
        if getattr(config, "threshold", "fixed") == "dynamic":
            self._threshold_port = self.DeclareVectorInputPort("threshold", n)
        self._react = getattr(config, "react", True)
        self._state_index = self.DeclareDiscreteState(
            [float(Mode.NOMINAL), 0.0, 0.0]  # [mode code, last_high, count]
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=config.period, offset_sec=0.0, update=self._update
        )
        # Storage only: written by the update, never computed (no calc, no
        # prerequisites, so never invalidated).
        self._record_entry = self.DeclareCacheEntry(
            description="transitions",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make([]).Clone,
                calc=lambda context, value: None,
            ),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self._mode_port = self.DeclareVectorOutputPort(
            "mode",
            1,
            self._calc_mode,
            prerequisites_of_calc={self.discrete_state_ticket(self._state_index)},
        )
        # The inputs: the residual, and the dynamic thresholds if any.
        inputs = {self.input_port_ticket(self._residual_port.get_index())}
        if self._threshold_port is not None:
            inputs.add(self.input_port_ticket(self._threshold_port.get_index()))
        self._collision_index_port = self.DeclareVectorOutputPort(
            "collision_index",
            1,
            lambda context, out: out.SetAtIndex(
                0, self._indices(self._residual(context), self._thresholds(context))[0]
            ),
            prerequisites_of_calc=inputs,
        )
        self._residual_max_port = self.DeclareVectorOutputPort(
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

    def get_residual_input_port(self):
        """The ``residual`` input port (n, Nm)."""
        return self._residual_port

    def get_threshold_input_port(self):
        """The ``threshold`` input port (n, Nm), with dynamic thresholds only.

        Raises:
            RuntimeError: the supervisor has fixed thresholds (no such port).
        """
        if self._threshold_port is None:
            raise RuntimeError(
                "CollisionSupervisor has no threshold input port: it exists "
                "only with config.threshold == 'dynamic' (this one is "
                f"{getattr(self._config, 'threshold', 'fixed')!r})"
            )
        return self._threshold_port

    def get_mode_output_port(self):
        """The ``mode`` output port (1: the Mode code as a float)."""
        return self._mode_port

    def get_collision_index_output_port(self):
        """The ``collision_index`` output port (1: CD of eq. (23))."""
        return self._collision_index_port

    def get_residual_max_output_port(self):
        """The ``residual_max`` output port (1: r_CD of eq. (25), Nm)."""
        return self._residual_max_port

    def mode(self, context) -> Mode:
        """The current mode held in ``context``."""
        return self._state(context)[0].mode

    def transitions(self, context) -> list[Transition]:
        """Every transition so far in ``context``, oldest first."""
        return self._record(context)[: self._state(context)[1]]

    def _residual(self, context) -> np.ndarray:
        return self._residual_port.Eval(context)

    def _state(self, context) -> tuple[_State, int]:
        """The state held in ``context``, and the count of transitions."""
        mode, last_high, count = context.get_discrete_state_vector().value().tolist()
        return _State(_MODES[int(mode)], last_high), int(count)

    def _record(self, context) -> list[Transition]:
        # The storage of ``context`` itself (no copy).
        value = self._record_entry.get_mutable_cache_entry_value(context)
        return value.GetMutableValueOrThrow()

    def _calc_mode(self, context, output: BasicVector) -> None:
        mode = context.get_discrete_state_vector().GetAtIndex(0)
        output.SetAtIndex(0, mode if self._react else 0.0)

    def _thresholds(self, context) -> list[float]:
        """r_low (fixed), or the ``threshold`` input's values (dynamic)."""
        if self._threshold_port is None:
            return self._r_low_list
        return self._threshold_port.Eval(context).tolist()

    def _indices(self, r: np.ndarray, r_low=None) -> tuple[float, int, float, int]:
        """CD and its joint (eq. 23), r_CD and its joint (eq. 25).

        As :func:`collision_index` and :func:`residual_max` give them; with
        the fixed thresholds (checked once) on Python floats. The last
        result is kept with the residual it was computed from: the outputs
        and the update at one sample instant read the same residual.
        """
        values = r.tolist()
        if self._threshold_port is None:
            r_low = None  # the fixed thresholds
        elif r_low is None:
            r_low = self._r_low_list
        last = self._last_indices
        if last is not None and last[0] == values and last[1] == r_low:
            return last[2]
        if r_low is None:
            magnitudes = [abs(x) for x in values]
            if math.isfinite(sum(magnitudes)):
                ratios = [
                    x / low for x, low in zip(magnitudes, self._r_low_list, strict=True)
                ]
                cd = max(ratios)
                r_cd = max(magnitudes)
                result = cd, ratios.index(cd), r_cd, magnitudes.index(r_cd)
            else:
                result = (*collision_index(r, self._r_low_list), *residual_max(r))
        else:
            result = (*collision_index(r, r_low), *residual_max(r))
        self._last_indices = (values, r_low, result)
        return result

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

    def _next(
        self, state: _State, t: float, r: np.ndarray, r_low=None
    ) -> tuple[_State, Transition | None] | None:
        """The state after an update at ``t``, and the transition if any.

        None when the update leaves the state as it is.
        """
        if state.mode in (Mode.ABORTED, Mode.REFLEX):
            return None  # latched
        level, joint, cause = self._level(r, r_low)
        if level == state.mode == Mode.NOMINAL:
            return None  # last_high matters only above NOMINAL
        if level >= state.mode:
            new_mode, last_high = level, t
        elif t - state.last_high >= self._config.hold_time:
            new_mode, last_high = level, t
            cause = {
                Mode.REACTING: "r_CD <= r_relax",
                Mode.NOMINAL: "CD <= 1",
            }[level]
        else:
            return None
        transition = None
        if new_mode != state.mode:
            transition = Transition(
                t, state.mode, new_mode, joint, float(r[joint]), cause
            )
        return _State(new_mode, last_high), transition

    def _update(self, context, state) -> EventStatus | None:
        current, count = self._state(context)
        r = self._residual(context)
        if self._threshold_port is None:
            step = self._next(current, context.get_time(), r)
        else:
            step = self._next(current, context.get_time(), r, self._thresholds(context))
        if step is None:
            # The Simulator then keeps the state as it is (nothing to copy
            # back, nothing downstream invalidated).
            return _DID_NOTHING
        new_state, transition = step
        if transition is not None:
            record = self._record(context)
            del record[count:]  # what a reset context no longer holds
            record.append(transition)
            count += 1
        state.get_mutable_discrete_state(self._state_index).SetFromVector(
            [float(new_state.mode), new_state.last_high, float(count)]
        )
        return None  # succeeded
