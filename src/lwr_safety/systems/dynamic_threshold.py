"""DynamicThreshold: detection thresholds that grow with the motion."""

from __future__ import annotations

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


class DynamicThreshold(LeafSystem):
    r"""r_thr = r_low + F[k_v |qd| + k_a |qdd| + k_tau |tau|], per joint, sampled.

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
    (noise, Coulomb friction, delays). The acceleration is the backward
    difference of the measured velocity over one period (the robot measures
    no acceleration); a context's default state is a robot at rest.

    A discrete system of period T (the supervisor's): the filter is the
    exact discretization of F for inputs held over each period,

    .. math::
        y_{k+1} = e^{-K_I T} y_k + (1 - e^{-K_I T})
                  \left(k_v |\dot q_k| + k_a \left|\frac{\dot q_k -
                  \dot q_{k-1}}{T}\right| + k_\tau |\tau_k|\right),\quad
        r_{thr,k} = r_{low} + y_k.

    .. pydrake_system::

        name: DynamicThreshold
        input_ports:
        - state
        - actuation
        output_ports:
        - threshold

    - ``state`` (2n): the measured state [q; qd] the observer sees.
    - ``actuation`` (n): the commanded torque the observer integrates.
    - ``threshold`` (n): r_thr (Nm), for the supervisor's ``threshold``
      input.

    Args:
        r_low: the constant part (Nm), n values > 0.
        velocity_gain: k_v (Nm s/rad), n values >= 0.
        torque_gain: k_tau (dimensionless), n values >= 0.
        acceleration_gain: k_a (kg m^2), n values >= 0; None for zeros.
        K_I: the observer's gain (1/s), scalar or n values > 0.
        period: T (s), > 0.

    Raises:
        ValueError: values of the wrong sign or length.
    """

    def __init__(
        self,
        r_low,
        velocity_gain,
        torque_gain,
        K_I,
        period: float,
        acceleration_gain=None,
    ):
        super().__init__()
        r_low = np.asarray(r_low, dtype=float).reshape(-1)
        n = r_low.size
        if acceleration_gain is None:
            acceleration_gain = np.zeros(n)
        values = {
            "velocity_gain": np.asarray(velocity_gain, dtype=float).reshape(-1),
            "acceleration_gain": np.asarray(acceleration_gain, dtype=float).reshape(-1),
            "torque_gain": np.asarray(torque_gain, dtype=float).reshape(-1),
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
        self._n = n
        self._r_low = r_low
        self._k_v = values["velocity_gain"]
        self._k_a = values["acceleration_gain"]
        self._k_tau = values["torque_gain"]
        self._period = float(period)
        self._decay = np.exp(-values["K_I"] * period)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._actuation = self.DeclareVectorInputPort("actuation", n)
        # [y (n), the previous sample's velocity (n)].
        self.DeclareDiscreteState(2 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update
        )
        self._threshold = self.DeclareVectorOutputPort(
            "threshold",
            BasicVector(n),
            lambda context, out: out.SetFromVector(
                self._r_low + context.get_discrete_state(0).get_value()[:n]
            ),
            prerequisites_of_calc={self.xd_ticket()},
        )

    def get_state_input_port(self):
        """The ``state`` input port (q, qd; 2n)."""
        return self._state

    def get_actuation_input_port(self):
        """The ``actuation`` input port (tau, n; Nm)."""
        return self._actuation

    def get_threshold_output_port(self):
        """The ``threshold`` output port (n; Nm)."""
        return self._threshold

    def _update(self, context, discrete_state) -> None:
        n = self._n
        z = context.get_discrete_state(0).get_value()
        v = self._state.Eval(context)[n:]
        bound = threshold_bound(
            v,
            (v - z[n:]) / self._period,
            self._actuation.Eval(context),
            self._k_v,
            self._k_a,
            self._k_tau,
        )
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate([self._decay * z[:n] + (1.0 - self._decay) * bound, v])
        )
