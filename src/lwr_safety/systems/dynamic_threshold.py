"""DynamicThreshold: detection thresholds that grow with the motion."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def threshold_bound(
    speed, acceleration, torque, velocity_gain, acceleration_gain, torque_gain
) -> np.ndarray:
    """The unfiltered bound k_v |qd| + k_a |qdd| + k_tau |tau| (Nm), per joint."""
    return (
        np.asarray(velocity_gain) * np.abs(speed)
        + np.asarray(acceleration_gain) * np.abs(acceleration)
        + np.asarray(torque_gain) * np.abs(torque)
    )


def coulomb_turn(speed, uncertainty, smoothing) -> np.ndarray:
    """The largest change of tanh(qd / v_eps) for qd off by up to Delta.

    max(|tanh((qd + Delta) / v_eps) - tanh(qd / v_eps)|, |tanh((qd - Delta)
    / v_eps) - tanh(qd / v_eps)|): times F_S, what a velocity error of up to
    Delta does to a smoothed Coulomb friction; at most 2.
    """
    speed, uncertainty = np.asarray(speed), np.asarray(uncertainty)
    at = np.tanh(speed / smoothing)
    return np.maximum(
        np.abs(np.tanh((speed + uncertainty) / smoothing) - at),
        np.abs(np.tanh((speed - uncertainty) / smoothing) - at),
    )


class DynamicThreshold(LeafSystem):
    r"""r_thr = r_low + F[bound] + the late velocity's terms, per joint, sampled.

    Optionally low-passed, with the residual it is compared with shaped to
    match (``detection_residual``).

    In the spirit of De Luca and Mattone's thresholds for residual-based
    fault detection (ICRA 2004): with model error, the residual r of eq. (7)
    is the filter F = K_I / (s + K_I) applied to the collision torque plus
    the model's error Delta: errors of the inertias (reflected ones above
    all) scale with the acceleration, errors of the masses with the torque
    that holds the arm, errors of the friction with the speed. If
    |Delta_i| <= b_i = k_v,i |qd_i| + k_a,i |qdd_i| + k_tau,i |tau_i| at all
    times, then, F having a positive impulse response, |F[Delta_i]| <=
    F[b_i]: a threshold of r_low plus this filtered bound is crossed by the
    collision torque only. r_low keeps what the bound does not cover
    (noise, delays, and Coulomb friction unless the reversal term below
    bounds it). The acceleration is the backward difference of the
    measured velocity over one period (the robot measures no acceleration);
    a context's default state is a robot at rest.

    Three terms cover what a velocity measured late and quantized does to r
    (the last two are two ways to cover the same error). The first two
    bound it, the measured velocity being off by up to Delta = lag |qdd| + e
    (its ``velocity_lag`` and its other ``velocity_error``); the third
    predicts it from the measurement's own filter:

    - through the friction model f(qd) = F_V qd + F_S tanh(qd / v_eps) that
      the observer evaluates at the measured velocity: where the Coulomb
      term turns (a velocity reversal, a start from rest), an error of up
      to F_S max(|tanh((qd + Delta) / v_eps) - tanh(qd / v_eps)|,
      |tanh((qd - Delta) / v_eps) - tanh(qd / v_eps)|) (tanh being
      monotonic), added to b_i with F_S the ``reversal_gain``;
    - through the momentum p = M qd of eq. (7): an error M lag qdd in p
      enters r as K_I lag times the fast part of M qdd, (M qdd) - F[M qdd],
      at once, not filtered: the gain k_l (about K_I lag max M_ii, the
      diagonal's share: the coupling through M's other entries is left to
      r_low) on |qdd - F[qdd]|, added to r_thr directly. A steady
      acceleration adds nothing; a torque that switches sign adds the
      change of qdd;
    - the same momentum error predicted by the model instead, from the
      torque u = tau - C qd - g - f that accelerates the arm, M qdd with no
      collision (the observer's ``inertial_torque``): the velocity's
      measurement (backward difference, then a first-order low-pass of gain
      alpha per sample) applied to a velocity of rate M^-1 u gives M times its
      error, e, and the observer's filter turns e into the residual's error
      K_T (e - F[e]), K_T = (1 - e^{-K_I T}) / T the sampled observer's
      gain: the gain k_p (dimensionless: 1 for the prediction itself, more
      for a margin) on its magnitude, added to r_thr directly. It takes M's
      coupling terms into account, and it holds no collision torque: u
      moves with a collision only as the controller answers it and the
      state changes.

    The same prediction can correct the residual instead of widening the
    threshold (``momentum_lag_compensation``): the block then reads the
    observer's ``residual`` and outputs the ``detection_residual``
    r - K_T (e - F[e]) that the supervisor compares, in which the late
    velocity's error is cancelled rather than covered, the threshold
    keeping r_low and F[b].
    With ``residual_cutoff`` f_c both that residual and the threshold's
    dynamic part pass through a first-order low-pass L of unit gain,
    pole e^{-2 pi f_c T} per sample: L has a positive impulse response,
    so |L[F[Delta]]| <= L[F[b]] and the bound still holds, while the
    quantized velocity's noise, which enters r at high frequencies, is
    cut; a larger K_I pays for the low-pass's lag on the collision torque.

    A discrete system of period T (the supervisor's): the filter is the
    exact discretization of F for inputs held over each period,

    .. math::
        y_{k+1} = e^{-K_I T} y_k + (1 - e^{-K_I T}) b_k,\quad
        a_{k+1} = e^{-K_I T} a_k + (1 - e^{-K_I T}) \ddot q_k,\\
        b_k = k_v |\dot q_k| + k_a |\ddot q_k| + k_\tau |\tau_k|
              + F_S\,c(\dot q_k, \Delta_k),\quad
        \ddot q_k = \frac{\dot q_k - \dot q_{k-1}}{T},\\
        e_{k+1} = (1 - \alpha)\,e_k - (1 - \alpha/2)\,T\,u_k,\quad
        \zeta_{k+1} = e^{-K_I T} \zeta_k + (1 - e^{-K_I T}) e_k,\\
        d_k = y_k + k_l |\ddot q_k - a_k| + k_p K_T |e_k - \zeta_k|,\quad
        \rho_k = r_k - c_l K_T (e_k - \zeta_k),

    with c = :func:`coulomb_turn`, e_k M times the measured velocity's
    error at t_k (the velocity taken as linear over each period, M as
    constant over the lag) and c_l = 1 with ``momentum_lag_compensation``,
    else 0. Without a residual cut-off, r_thr,k = r_low + d_k and the detection
    residual is rho_k; with one, of pole lambda = e^{-2 pi f_c T},

    .. math::
        D_k = \lambda D_{k-1} + (1 - \lambda) d_k,\quad
        S_k = \lambda S_{k-1} + (1 - \lambda) \rho_k,\quad
        r_{thr,k} = r_{low} + D_k,

    and the detection residual is S_k (D and S start at zero, the robot at
    rest). With k_l > 0 the threshold output reads the ``state`` input (the
    current sample's acceleration); the ``inertial_torque`` input is read at
    the updates only, and only with k_p > 0 or ``momentum_lag_compensation``
    and a differentiated velocity (it may be left unconnected otherwise); the
    ``residual`` input is read by the ``detection_residual`` output and, with
    a residual cut-off, by the updates.

    .. pydrake_system::

        name: DynamicThreshold
        input_ports:
        - state
        - actuation
        - inertial_torque
        - residual (optional)
        output_ports:
        - threshold
        - detection_residual (optional)

    - ``state`` (2n): the measured state [q; qd] the observer sees.
    - ``actuation`` (n): the commanded torque the observer integrates.
    - ``inertial_torque`` (n): u (Nm), the observer's ``inertial_torque``.
    - ``residual`` (n): r (Nm), the observer's ``residual``.
    - ``threshold`` (n): r_thr (Nm), for the supervisor's ``threshold``
      input.
    - ``detection_residual`` (n): the residual to compare with r_thr (Nm),
      for the supervisor's ``residual`` input (in place of r).

    The two residual ports exist only with ``momentum_lag_compensation`` or
    ``residual_cutoff``.

    Args:
        r_low: the constant part (Nm), n values > 0.
        velocity_gain: k_v (Nm s/rad), n values >= 0.
        torque_gain: k_tau (dimensionless), n values >= 0.
        K_I: the observer's gain (1/s), scalar or n values > 0.
        period: T (s), > 0.
        acceleration_gain: k_a (kg m^2), n values >= 0; None for zeros.
        reversal_gain: F_S (Nm), the Coulomb friction whose turn the bound
            covers, n values >= 0; None for zeros.
        reversal_velocity: v_eps (rad/s), > 0: the friction model's
            smoothing speed.
        lag_gain: k_l (kg m^2), n values >= 0; None for zeros.
        velocity_lag: how late the measured velocity is (s), >= 0.
        velocity_error: the measured velocity's other error (rad/s), >= 0,
            e.g. a quantization step over the period.
        momentum_lag_gain: k_p (dimensionless), n values >= 0; None for
            zeros.
        velocity_cutoff: the cut-off of the differentiated velocity's
            low-pass (Hz), > 0, alpha = 1 - exp(-2 pi cutoff T) (see
            :class:`~lwr_safety.systems.joint_sensing.JointSensing`); None
            for a velocity that is not differentiated (no lag: the momentum
            term is zero).
        momentum_lag_compensation: subtract the momentum error that the
            velocity's lag predicts from the residual (the
            ``detection_residual``) instead of adding its magnitude to the
            threshold; needs ``velocity_cutoff``, and not with
            ``momentum_lag_gain`` or ``lag_gain`` > 0, which cover the same
            error.
        residual_cutoff: f_c (Hz), > 0: the low-pass of the detection
            residual and of the threshold's dynamic part; None for none.

    Raises:
        ValueError: values of the wrong sign or length, both ways of
            handling the momentum error at once, or the compensation of a
            velocity that is not differentiated.
    """

    def __init__(
        self,
        r_low,
        velocity_gain,
        torque_gain,
        K_I,
        period: float,
        acceleration_gain=None,
        reversal_gain=None,
        reversal_velocity: float = 0.01,
        lag_gain=None,
        velocity_lag: float = 0.0,
        velocity_error: float = 0.0,
        momentum_lag_gain=None,
        velocity_cutoff: float | None = None,
        momentum_lag_compensation: bool = False,
        residual_cutoff: float | None = None,
    ):
        super().__init__()
        r_low = np.asarray(r_low, dtype=float).reshape(-1)
        n = r_low.size
        optional = {
            "acceleration_gain": acceleration_gain,
            "reversal_gain": reversal_gain,
            "lag_gain": lag_gain,
            "momentum_lag_gain": momentum_lag_gain,
        }
        values = {
            "velocity_gain": np.asarray(velocity_gain, dtype=float).reshape(-1),
            "torque_gain": np.asarray(torque_gain, dtype=float).reshape(-1),
            **{
                name: np.zeros(n)
                if value is None
                else np.asarray(value, dtype=float).reshape(-1)
                for name, value in optional.items()
            },
            "K_I": np.broadcast_to(np.asarray(K_I, dtype=float), (n,)).copy(),
        }
        for name, value in values.items():
            if value.shape != (n,):
                raise ValueError(
                    f"DynamicThreshold: {name} has {value.size} values, expected {n}"
                )
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(
                    f"DynamicThreshold: {name} must be >= 0, got {value.tolist()}"
                )
        if np.any(r_low <= 0) or np.any(values["K_I"] <= 0):
            raise ValueError("DynamicThreshold: r_low and K_I must be > 0")
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"DynamicThreshold: period must be > 0, got {period}")
        if not (np.isfinite(reversal_velocity) and reversal_velocity > 0):
            raise ValueError(
                "DynamicThreshold: reversal_velocity must be > 0, got "
                f"{reversal_velocity}"
            )
        for name, value in (
            ("velocity_lag", velocity_lag),
            ("velocity_error", velocity_error),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"DynamicThreshold: {name} must be >= 0, got {value}")
        for name, value in (
            ("velocity_cutoff", velocity_cutoff),
            ("residual_cutoff", residual_cutoff),
        ):
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(
                    f"DynamicThreshold: {name} must be > 0 (Hz) or None, got {value}"
                )
        if not isinstance(momentum_lag_compensation, (bool, np.bool_)):
            raise ValueError(
                "DynamicThreshold: momentum_lag_compensation must be True or "
                f"False, got {momentum_lag_compensation!r}"
            )
        if momentum_lag_compensation:
            for name in ("momentum_lag_gain", "lag_gain"):
                if np.any(values[name] > 0):
                    raise ValueError(
                        f"DynamicThreshold: momentum_lag_compensation and {name} "
                        "> 0 handle the same momentum error (one cancels it, the "
                        "other covers it): give one"
                    )
            if velocity_cutoff is None:
                raise ValueError(
                    "DynamicThreshold: momentum_lag_compensation needs the "
                    "differentiated velocity's velocity_cutoff (a velocity that "
                    "is not differentiated has no lag to cancel)"
                )
        self._n = n
        self._r_low = r_low
        self._k_v = values["velocity_gain"]
        self._k_a = values["acceleration_gain"]
        self._k_tau = values["torque_gain"]
        self._k_c = values["reversal_gain"]
        self._k_l = values["lag_gain"]
        self._k_p = values["momentum_lag_gain"]
        self._v_eps = float(reversal_velocity)
        self._velocity_lag = float(velocity_lag)
        self._velocity_error = float(velocity_error)
        self._period = float(period)
        self._decay = np.exp(-values["K_I"] * period)
        # The velocity low-pass's gain alpha per sample, and k_p K_T.
        self._alpha = (
            None
            if velocity_cutoff is None
            else -math.expm1(-2.0 * math.pi * velocity_cutoff * period)
        )
        self._K_T = (1.0 - self._decay) / period
        # k_p K_T = k_p (1 - e^{-K_I T}) / T.
        self._k_pK = self._k_p * (1.0 - self._decay) / period
        self._compensate = bool(momentum_lag_compensation)
        # The residual low-pass's pole per sample (None: no low-pass).
        self._pole = (
            None
            if residual_cutoff is None
            else math.exp(-2.0 * math.pi * residual_cutoff * period)
        )
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._actuation = self.DeclareVectorInputPort("actuation", n)
        self._inertial_torque = self.DeclareVectorInputPort("inertial_torque", n)
        # [y (n), the previous sample's velocity (n), F[qdd] (n),
        #  the measured momentum's error e (n), F[e] (n),
        #  the low-passed dynamic part D (n) and detection residual S (n)].
        self.DeclareDiscreteState(7 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update
        )
        # Which of the late velocity's terms are on, once for every sample.
        self._has_reversal = bool(np.any(self._k_c > 0))
        self._has_lag = bool(np.any(self._k_l > 0))
        self._has_momentum_lag = bool(np.any(self._k_p > 0)) and self._alpha is not None
        # Whether e and F[e] are needed (the term, or the compensation, which
        # is refused without a differentiated velocity).
        self._predicts = self._has_momentum_lag or self._compensate
        # Whether the detection residual differs from r.
        self._shapes_residual = self._compensate or self._pole is not None
        prerequisites = {self.xd_ticket()}
        if self._has_lag:
            prerequisites.add(self.input_port_ticket(self._state.get_index()))
        self._threshold = self.DeclareVectorOutputPort(
            "threshold",
            BasicVector(n),
            self._calc_threshold,
            prerequisites_of_calc=prerequisites,
        )
        # The residual's ports only when the block shapes it: the block's
        # ports are otherwise those of the threshold alone.
        self._residual = self._detection_residual = None
        if self._shapes_residual:
            self._residual = self.DeclareVectorInputPort("residual", n)
            self._detection_residual = self.DeclareVectorOutputPort(
                "detection_residual",
                BasicVector(n),
                self._calc_detection_residual,
                prerequisites_of_calc={
                    self.xd_ticket(),
                    self.input_port_ticket(self._residual.get_index()),
                },
            )

    def get_state_input_port(self):
        """The ``state`` input port (q, qd; 2n)."""
        return self._state

    def get_actuation_input_port(self):
        """The ``actuation`` input port (tau, n; Nm)."""
        return self._actuation

    def get_inertial_torque_input_port(self):
        """The ``inertial_torque`` input port (u, n; Nm)."""
        return self._inertial_torque

    def get_residual_input_port(self):
        """The ``residual`` input port (r, n; Nm), if :attr:`shapes_residual`."""
        return self._residual

    def get_threshold_output_port(self):
        """The ``threshold`` output port (n; Nm)."""
        return self._threshold

    def get_detection_residual_output_port(self):
        """The ``detection_residual`` port (n; Nm), if :attr:`shapes_residual`."""
        return self._detection_residual

    @property
    def shapes_residual(self) -> bool:
        """Whether the block compensates or low-passes the residual (its ports)."""
        return self._shapes_residual

    def _acceleration(self, context, z) -> tuple[np.ndarray, np.ndarray]:
        """(qd_k, qdd_k): the measured velocity and its backward difference."""
        v = self._state.Eval(context)[self._n :]
        return v, (v - z[self._n : 2 * self._n]) / self._period

    def _dynamic_part(self, context, z) -> np.ndarray:
        """d_k: the threshold's growth before the residual's low-pass."""
        n = self._n
        grown = z[:n]
        if self._has_lag:
            _, qdd = self._acceleration(context, z)
            grown = grown + self._k_l * np.abs(qdd - z[2 * n : 3 * n])
        if self._has_momentum_lag:
            grown = grown + self._k_pK * np.abs(z[3 * n : 4 * n] - z[4 * n : 5 * n])
        return grown

    def _rho(self, context, z) -> np.ndarray:
        """rho_k: the residual, less the predicted momentum error if asked."""
        n = self._n
        r = self._residual.Eval(context)
        if self._compensate:
            r = r - self._K_T * (z[3 * n : 4 * n] - z[4 * n : 5 * n])
        return r

    def _calc_threshold(self, context, output) -> None:
        n = self._n
        z = context.get_discrete_state(0).get_value()
        grown = self._dynamic_part(context, z)
        if self._pole is not None:
            grown = self._pole * z[5 * n : 6 * n] + (1.0 - self._pole) * grown
        output.SetFromVector(self._r_low + grown)

    def _calc_detection_residual(self, context, output) -> None:
        n = self._n
        z = context.get_discrete_state(0).get_value()
        rho = self._rho(context, z)
        if self._pole is not None:
            rho = self._pole * z[6 * n :] + (1.0 - self._pole) * rho
        output.SetFromVector(rho)

    def _update(self, context, discrete_state) -> None:
        n = self._n
        z = context.get_discrete_state(0).get_value()
        v, qdd = self._acceleration(context, z)
        bound = threshold_bound(
            v, qdd, self._actuation.Eval(context), self._k_v, self._k_a, self._k_tau
        )
        if self._has_reversal:
            bound = bound + self._k_c * coulomb_turn(
                v,
                self._velocity_lag * np.abs(qdd) + self._velocity_error,
                self._v_eps,
            )
        gain = 1.0 - self._decay
        e = z[3 * n : 4 * n]
        if self._predicts:
            u = self._inertial_torque.Eval(context)
            e_next = (1.0 - self._alpha) * e - (
                1.0 - self._alpha / 2
            ) * self._period * u
        else:
            e_next = e
        low_passed = z[5 * n :]
        if self._pole is not None:
            # D_k and S_k, the values the outputs give at this sample.
            low_passed = self._pole * low_passed + (1.0 - self._pole) * np.concatenate(
                [self._dynamic_part(context, z), self._rho(context, z)]
            )
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate(
                [
                    self._decay * z[:n] + gain * bound,
                    v,
                    self._decay * z[2 * n : 3 * n] + gain * qdd,
                    e_next,
                    self._decay * z[4 * n : 5 * n] + gain * e,
                    low_passed,
                ]
            )
        )
