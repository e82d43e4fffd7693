"""The paper's Cartesian reference: a straight line with constant orientation."""

import dataclasses as dc
import math

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety.config_fields import field, field_error
from lwr_safety.kinematics import TASK_SIZE


@dc.dataclass
class TrajectoryConfig:
    """The Cartesian reference: a straight line, constant orientation."""

    # Start point of the line in the world frame (m), 3 values; an empty list
    # means the end-effector position at the initial configuration q0.
    start: list[float] = field([], length=(0, 3))
    # Direction of the line in the world frame (unit vector after
    # normalisation), 3 values. The paper's line is horizontal; the default
    # is the test-1 scene of lwr_safety.scene_search.
    direction: list[float] = field(
        [-0.04852620963471837, 0.9988219095406785, 0.0], length=3
    )
    # Path length L (m). The paper: 0.89 m.
    length: float = field(0.89, nonnegative=True)
    # Motion time T (s). The paper: 0.9 s.
    duration: float = field(0.9, positive=True)
    # Rest before the motion starts (s). The paper: 0.1 s.
    rest_before: float = field(0.1, nonnegative=True)
    # Rest after the motion ends (s). The paper: 0.1 s.
    rest_after: float = field(0.1, nonnegative=True)
    # Fraction of each acceleration (and deceleration) phase spent ramping
    # the acceleration up or down (dimensionless, in (0, 0.5]): 0.5 gives a
    # triangular acceleration, smaller values a flatter trapezoid.
    ramp_fraction: float = 0.25
    # Constant orientation, as the task's Euler angles (rad), 3 values; an
    # empty list means the end-effector orientation at q0.
    orientation: list[float] = field([], length=(0, 3))

    def check(self, name: str = "") -> None:
        """Refuses a ramp fraction outside (0, 0.5] or a zero direction."""
        if not 0.0 < self.ramp_fraction <= 0.5:
            raise field_error(
                name, "ramp_fraction", f"must be in (0, 0.5], got {self.ramp_fraction}"
            )
        if math.hypot(*self.direction) < 1e-9:
            raise field_error(
                name, "direction", f"must be a nonzero vector, got {self.direction}"
            )


def trapezoidal_acceleration_profile(
    t: float, length: float, duration: float, ramp_fraction: float
) -> tuple[float, float, float]:
    """The path coordinate s(t) of a trapezoidal-acceleration motion.

    The motion goes from s = 0 at t = 0 to s = ``length`` at t = ``duration``,
    at rest at both ends. The acceleration is a trapezoid over the first half
    (ramp up for a time ``tau = ramp_fraction * duration / 2``, flat at
    ``a_max``, ramp down to zero at ``duration / 2``) and its mirror image,
    negative, over the second half. The jerk is piecewise constant, so s is
    C^2 (acceleration continuous). With h = duration / 2::

        a_max = length / (h (h - tau)),   sdot_max = a_max (h - tau) at t = h.

    ``ramp_fraction = 0.5`` gives a triangular acceleration.

    Args:
        t: time since the motion started (s); before 0 the profile is at
            rest at 0, after ``duration`` at rest at ``length``.
        length: path length L (m), >= 0.
        duration: motion time T (s), > 0.
        ramp_fraction: in (0, 0.5].

    Returns:
        (s, sdot, sddot) in m, m/s, m/s^2.
    """
    if not duration > 0.0:
        raise ValueError(f"duration must be > 0, got {duration}")
    if not 0.0 < ramp_fraction <= 0.5:
        raise ValueError(f"ramp_fraction must be in (0, 0.5], got {ramp_fraction}")
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return float(length), 0.0, 0.0
    h = 0.5 * duration
    if t > h:
        s, sd, sdd = _first_half(duration - t, length, h, ramp_fraction * h)
        return length - s, sd, -sdd
    return _first_half(t, length, h, ramp_fraction * h)


def _first_half(t, length, h, tau):
    a = length / (h * (h - tau))
    j = a / tau
    if t <= tau:
        return j * t**3 / 6.0, 0.5 * j * t**2, j * t
    # End of the ramp up.
    s1, v1 = j * tau**3 / 6.0, 0.5 * j * tau**2
    t2 = h - tau
    if t <= t2:
        u = t - tau
        return s1 + v1 * u + 0.5 * a * u**2, v1 + a * u, a
    u2 = t2 - tau
    s2, v2 = s1 + v1 * u2 + 0.5 * a * u2**2, v1 + a * u2
    u = t - t2
    return (
        s2 + v2 * u + 0.5 * a * u**2 - j * u**3 / 6.0,
        v2 + a * u - 0.5 * j * u**2,
        a - j * u,
    )


class CartesianTrajectory(Diagram):
    """The desired task x_d(t): a straight line, constant orientation.

    The position moves along ``config.direction`` (normalised) from the start
    point by s(t) of :func:`trapezoidal_acceleration_profile`, with s = 0
    for t < ``rest_before`` and s = L after ``rest_before + duration``. The
    orientation (the task's roll-pitch-yaw angles, see
    :mod:`lwr_safety.kinematics`) is constant. The outputs depend on time
    only.

    s(t) is piecewise cubic (the jerk is piecewise constant), so x_d(t) is
    exactly a ``PiecewisePolynomial`` of cubic pieces: the outputs come from
    Drake's ``TrajectorySource`` (and a ``Demultiplexer``), in C++, with no
    Python call per evaluation. :meth:`desired` evaluates the closed form.

    .. pydrake_system::

        name: CartesianTrajectory
        output_ports:
        - x_desired
        - xdot_desired
        - xddot_desired

    Output ports (6 each: position in m, then Euler angles in rad, and their
    first and second time derivatives):

    - ``x_desired``: x_d.
    - ``xdot_desired``: xdot_d.
    - ``xddot_desired``: xddot_d.
    """

    def __init__(self, config: TrajectoryConfig, x_start):
        """Builds the reference.

        Args:
            config: the scenario's trajectory. An empty ``start`` (or
                ``orientation``) means the position (or the angles) of
                ``x_start``.
            x_start: the task coordinates at the initial configuration,
                6 values.
        """
        super().__init__()
        x_start = np.asarray(x_start, dtype=float)
        if x_start.shape != (TASK_SIZE,) or not np.all(np.isfinite(x_start)):
            raise ValueError(f"x_start must be 6 finite values, got {x_start}")
        direction = np.asarray(config.direction, dtype=float)
        norm = np.linalg.norm(direction)
        if direction.shape != (3,) or not norm > 0.0:
            raise ValueError(
                f"trajectory.direction must be a nonzero 3-vector, got {direction}"
            )
        self._config = config
        self._direction = direction / norm
        self._p_start = (
            np.asarray(config.start, dtype=float) if config.start else x_start[:3]
        )
        self._rpy = (
            np.asarray(config.orientation, dtype=float)
            if config.orientation
            else x_start[3:]
        )
        # Validate once now, so a bad config fails at construction.
        self.profile(0.0)
        # desired(t) = _at_rest + (s, sdot, sddot)^T (direction, 0, 0, 0).
        self._at_rest = np.zeros((3, TASK_SIZE))
        self._at_rest[0] = np.concatenate([self._p_start, self._rpy])
        self._task_direction = np.concatenate([self._direction, np.zeros(3)])

        builder = DiagramBuilder()
        source = builder.AddNamedSystem(
            "x_desired(t)",
            TrajectorySource(self._polynomial(), output_derivative_order=2),
        )
        split = builder.AddNamedSystem("split", Demultiplexer(3 * TASK_SIZE, TASK_SIZE))
        builder.Connect(source.get_output_port(), split.get_input_port())
        for i, name in enumerate(("x_desired", "xdot_desired", "xddot_desired")):
            builder.ExportOutput(split.get_output_port(i), name)
        builder.BuildInto(self)

    def _polynomial(self) -> PiecewisePolynomial:
        """x_d(t) as a PiecewisePolynomial, one cubic per piece of s(t).

        The pieces are those of the profile (where the jerk changes), with a
        constant piece before the motion and one after it, so that the
        polynomial's extrapolation beyond its ends stays at rest. Each
        piece's coefficients are the profile's s, sdot and sddot at the
        piece's start and its constant jerk, so the rests are exact.
        """
        c = self._config
        h = 0.5 * c.duration
        tau = c.ramp_fraction * h
        t0 = c.rest_before
        motion = (0.0, tau, h - tau, h, h + tau, c.duration - tau, c.duration)
        breaks = []
        for t in sorted([t0 - 1.0, *(t0 + t for t in motion), t0 + c.duration + 1.0]):
            if not breaks or t > breaks[-1] + 1e-12:  # a triangle: tau = h - tau.
                breaks.append(t)
        x_rest = self._at_rest[0]
        pieces = []
        for start, end in zip(breaks[:-1], breaks[1:], strict=True):
            s, sd, sdd = self.profile(start)
            jerk = (self.profile(end)[2] - sdd) / (end - start)
            coefficients = np.array([s, sd, 0.5 * sdd, jerk / 6.0])  # in t - start
            pieces.append(
                np.array(
                    [
                        [Polynomial(d * coefficients + [x_rest[k], 0.0, 0.0, 0.0])]
                        if d != 0.0
                        else [Polynomial([x_rest[k]])]
                        for k, d in enumerate(self._task_direction)
                    ]
                )
            )
        return PiecewisePolynomial(pieces, breaks)

    def get_x_desired_output_port(self):
        """The ``x_desired`` output port (6)."""
        return self.GetOutputPort("x_desired")

    def get_xdot_desired_output_port(self):
        """The ``xdot_desired`` output port (6)."""
        return self.GetOutputPort("xdot_desired")

    def get_xddot_desired_output_port(self):
        """The ``xddot_desired`` output port (6)."""
        return self.GetOutputPort("xddot_desired")

    @property
    def start_position(self) -> np.ndarray:
        """The start point of the line in W (m)."""
        return self._p_start.copy()

    @property
    def end_position(self) -> np.ndarray:
        """The end point of the line in W (m)."""
        return self._p_start + self._config.length * self._direction

    @property
    def direction(self) -> np.ndarray:
        """The unit direction of the line in W."""
        return self._direction.copy()

    @property
    def orientation(self) -> np.ndarray:
        """The constant roll-pitch-yaw angles (rad)."""
        return self._rpy.copy()

    @property
    def end_time(self) -> float:
        """The time at which the motion ends (s): rest_before + duration."""
        return self._config.rest_before + self._config.duration

    def profile(self, t: float) -> tuple[float, float, float]:
        """(s, sdot, sddot) at simulation time t (s)."""
        c = self._config
        return trapezoidal_acceleration_profile(
            t - c.rest_before, c.length, c.duration, c.ramp_fraction
        )

    def desired(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_d, xdot_d, xddot_d) at simulation time t, 6 values each."""
        x, xd, xdd = self._desired_rows(t)
        return x, xd, xdd

    def _desired_rows(self, t: float) -> np.ndarray:
        """x_d, xdot_d, xddot_d as the rows of one 3 x 6 array."""
        return self._at_rest + np.array([self.profile(t)]).T * self._task_direction


def profile_peaks(config: TrajectoryConfig) -> tuple[float, float]:
    """The largest path speed (m/s) and acceleration (m/s^2) of the motion.

    The speed peaks at mid-motion: sdot_max = 2 L / T, whatever the ramps;
    the acceleration is a_max = L / (h (h - tau)), h = T / 2,
    tau = ramp_fraction h.
    """
    h = 0.5 * config.duration
    tau = config.ramp_fraction * h
    return config.length / h, config.length / (h * (h - tau))


__all__ = [
    "CartesianTrajectory",
    "profile_peaks",
    "trapezoidal_acceleration_profile",
]
