"""JointSensing: the joint positions and velocities the robot measures."""

import dataclasses as dc
import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from lwr_safety.config_fields import PER_JOINT, field

VELOCITY_MODES = ("true", "differentiated")

ENCODER_RESOLUTION_MOTOR_SIDE = 2.0 * math.pi / (2**14 * 160)
"""Assumed link-side resolution of the LWR's motor position sensor (rad):
2^14 counts per motor turn (an assumption; DLR does not publish the count)
through the 160:1 gear, 2.4e-6 rad."""

ENCODER_RESOLUTION_LINK_SIDE = math.radians(0.01)
"""Resolution of the DLR LWR's link-side absolute position sensor (rad):
0.01 deg, as DLR's description of the arm's sensors gives it."""


@dc.dataclass
class SensingConfig:
    """What the robot measures and the torque its motors apply.

    Every option is off by default (the paper's perfect measurements). The
    controller and the observer both see the measured state; the observer
    integrates the commanded torque, as on the real robot. Noise and delay
    need the sampled loop (controller.period = observer.period > 0).
    The measurement is :class:`JointSensing`'s; the torque noise and delay
    are :class:`~lwr_safety.systems.actuator_model.ActuatorModel`'s.
    """

    # Seed of the measurement and actuator noise (integer >= 0): the same
    # seed gives the same noise, sample by sample.
    seed: int = field(0, nonnegative=True)
    # Encoder resolution (rad): measured positions are rounded to multiples
    # of it; 0 = exact. The LWR's motor sensor through its gear: about
    # 2.4e-6 rad (ENCODER_RESOLUTION_MOTOR_SIDE, assumed); its link-side
    # sensor: 1.75e-4 rad (0.01 deg).
    encoder_resolution: float = field(0.0, nonnegative=True)
    # Measured velocity: "true" (the plant's, plus velocity_noise) or
    # "differentiated" (backward difference of the measured positions at
    # each sample, through a first-order low-pass at velocity_cutoff).
    velocity: str = field("true", choices=VELOCITY_MODES)
    # Standard deviation of the white noise added to the true velocity
    # (rad/s), with velocity "true"; one draw per sample.
    velocity_noise: float = field(0.0, nonnegative=True)
    # Cut-off frequency of the differentiated velocity's low-pass (Hz).
    velocity_cutoff: float = field(100.0, positive=True)
    # Standard deviation of the white noise on the torque the motors apply
    # (Nm), 7 values; one draw per sample. The observer does not see it.
    torque_noise: list[float] = field([0.0] * 7, length=PER_JOINT, nonnegative=True)
    # Whether the motors apply the torque one sample late (the commanded
    # torque of t_k acts over [t_k+1, t_k+2)).
    torque_delay: bool = False

    def sampled_option(self) -> str | None:
        """The first option that exists at the samples only, or None.

        Noise, a delay and differentiated velocities need the sampled loop.
        """
        if self.velocity == "differentiated":
            return "velocity"
        if self.velocity_noise > 0:
            return "velocity_noise"
        if any(v > 0 for v in self.torque_noise):
            return "torque_noise"
        if self.torque_delay:
            return "torque_delay"
        return None


def differentiated_velocity_lag(period: float, cutoff: float) -> float:
    """How late a differentiated velocity is (s).

    Half a period for the backward difference plus the first-order
    low-pass's time constant 1 / (2 pi cutoff).
    """
    return period / 2 + 1.0 / (2.0 * math.pi * cutoff)


def velocity_error_bounds(sensing: SensingConfig, period: float):
    """(lag in s, other error in rad/s) of the velocity ``sensing`` measures.

    Differentiated: :func:`differentiated_velocity_lag`, and one encoder
    step over a period (the backward difference of two rounded positions is
    off by at most that; the low-pass, of unit gain, keeps the bound). The
    true velocity plus noise: no lag, three standard deviations.
    """
    if sensing.velocity == "differentiated":
        return (
            differentiated_velocity_lag(period, sensing.velocity_cutoff),
            sensing.encoder_resolution / period,
        )
    return 0.0, 3.0 * sensing.velocity_noise


def sensing_needs_samples(sensing: SensingConfig) -> bool:
    """Whether the sensing options need the sampled loop (noise, delay, differences)."""
    return sensing.sampled_option() is not None


def seeded_normal(seed: int, stream: int, k: int, scale) -> np.ndarray:
    """The k-th draw of a seeded stream of zero-mean Gaussian noise.

    The draw depends on (seed, stream, k) alone, never on how often or in
    which order a system is evaluated: the same seed gives the same noise,
    sample by sample, in every context and every run.

    Args:
        seed: the scenario's seed (integer >= 0).
        stream: which noise this is (one integer per signal).
        k: the sample index (>= 0).
        scale: the standard deviations, one per element.
    """
    scale = np.asarray(scale, dtype=float)
    rng = np.random.default_rng([int(seed), int(stream), int(k)])
    return scale * rng.standard_normal(scale.shape)


def quantize(q: np.ndarray, resolution: float) -> np.ndarray:
    """Rounds q to the nearest multiple of ``resolution`` (q itself for 0)."""
    if resolution <= 0:
        return np.asarray(q, dtype=float)
    return resolution * np.round(np.asarray(q, dtype=float) / resolution)


class JointSensing(LeafSystem):
    r"""The measured state [q_m; v_m] of an n-joint arm, from its true state.

    - Positions: the true q rounded to the encoder resolution
      (:func:`quantize`), at every instant.
    - Velocities, with ``velocity="true"``: the true qd plus white Gaussian
      noise of standard deviation ``velocity_noise``, one draw per sample,
      held over the period. With ``velocity="differentiated"``: the backward
      difference of the measured positions over one period, through a
      first-order low-pass of cut-off f_c (exactly discretized),

      .. math::
          v_{m,k} = v_{m,k-1} + a\,\left(\frac{q_{m,k} - q_{m,k-1}}{T}
                    - v_{m,k-1}\right),\quad a = 1 - e^{-2\pi f_c T}.

    The output at a sample instant t_k is the measurement of t_k (it reads
    the true state at t_k directly), so that a controller and an observer
    sampled at the same instants see it without delay; the discrete state
    (q_m,k-1, v_m,k-1, the current noise draw, k) moves on at t_k, after
    they read it. Between samples the output of a differentiated velocity
    is not a measurement: use it at the samples only, as a sampled loop
    does (the scenario requires one for noise and differences).

    The noise of sample k is :func:`seeded_normal` (seed, 0, k): the same
    seed gives the same measurements.

    .. pydrake_system::

        name: JointSensing
        input_ports:
        - state
        output_ports:
        - measured_state

    Args:
        num_joints: n.
        period: the sampling period T (s), > 0.
        encoder_resolution: the position quantum (rad); 0 = exact.
        velocity: ``"true"`` or ``"differentiated"``.
        velocity_noise: standard deviation of the velocity noise (rad/s),
            with ``velocity="true"``.
        velocity_cutoff: cut-off frequency f_c of the differentiated
            velocity's low-pass (Hz), > 0.
        seed: the noise seed (integer >= 0).

    Raises:
        ValueError: a period, resolution, noise or cut-off out of range, or
            an unknown velocity mode.
    """

    def __init__(
        self,
        num_joints: int,
        period: float,
        encoder_resolution: float = 0.0,
        velocity: str = "true",
        velocity_noise: float = 0.0,
        velocity_cutoff: float = 100.0,
        seed: int = 0,
    ):
        super().__init__()
        n = int(num_joints)
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"JointSensing: period must be > 0, got {period}")
        if not (np.isfinite(encoder_resolution) and encoder_resolution >= 0):
            raise ValueError(
                "JointSensing: encoder_resolution must be >= 0, got "
                f"{encoder_resolution}"
            )
        if velocity not in VELOCITY_MODES:
            raise ValueError(
                f"JointSensing: velocity must be one of {', '.join(VELOCITY_MODES)}, "
                f"got {velocity!r}"
            )
        if not (np.isfinite(velocity_noise) and velocity_noise >= 0):
            raise ValueError(
                f"JointSensing: velocity_noise must be >= 0, got {velocity_noise}"
            )
        if not (np.isfinite(velocity_cutoff) and velocity_cutoff > 0):
            raise ValueError(
                f"JointSensing: velocity_cutoff must be > 0, got {velocity_cutoff}"
            )
        self._n = n
        self._period = float(period)
        self._resolution = float(encoder_resolution)
        self._velocity = velocity
        self._noise = np.full(n, float(velocity_noise))
        self._alpha = -np.expm1(-2.0 * np.pi * velocity_cutoff * period)
        self._seed = int(seed)
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        # [q_m,k-1 (n), v_m,k-1 (n), noise (n), k (1)].
        self.DeclareDiscreteState(3 * n + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update
        )
        self._measured_state_port = self.DeclareVectorOutputPort(
            "measured_state",
            BasicVector(2 * n),
            self._calc_output,
            {
                self.input_port_ticket(self._state_port.get_index()),
                self.xd_ticket(),
            },
        )

    def get_state_input_port(self):
        """The ``state`` input port (q, qd; 2n)."""
        return self._state_port

    def get_measured_state_output_port(self):
        """The ``measured_state`` output port (2n)."""
        return self._measured_state_port

    @property
    def period(self) -> float:
        """The sampling period T (s)."""
        return self._period

    def _measure(self, context) -> tuple[np.ndarray, np.ndarray]:
        n = self._n
        x = self._state_port.Eval(context)
        z = context.get_discrete_state(0).get_value()
        q_m = quantize(x[:n], self._resolution)
        if self._velocity == "true":
            return q_m, x[n:] + z[2 * n : 3 * n]
        raw = (q_m - z[:n]) / self._period
        v_prev = z[n : 2 * n]
        return q_m, v_prev + self._alpha * (raw - v_prev)

    def _calc_output(self, context, output) -> None:
        q_m, v_m = self._measure(context)
        output.SetFromVector(np.concatenate([q_m, v_m]))

    def _update(self, context, discrete_state) -> None:
        q_m, v_m = self._measure(context)
        k = int(round(context.get_discrete_state(0).get_value()[-1])) + 1
        noise = seeded_normal(self._seed, 0, k, self._noise)
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate([q_m, v_m, noise, [k]])
        )

    def set_initial_state(self, context, q0, v0) -> None:
        """Starts from a history moving at v0: q_m,-1 = q_m(0) - T v0, v_m,-1 = v0.

        The measured velocity at t = 0 is then v0 (differentiated) or v0
        plus the first noise draw (``true``).
        """
        v0 = np.asarray(v0, dtype=float)
        q_m = quantize(np.asarray(q0, dtype=float), self._resolution)
        noise = seeded_normal(self._seed, 0, 0, self._noise)
        context.SetDiscreteState(
            0, np.concatenate([q_m - self._period * v0, v0, noise, [0.0]])
        )
