"""Identification of the robot's dynamic model from an excitation motion.

The robot's model errs (:mod:`lwr_safety.model_error`): the masses and
inertias of its links, its reflected inertias, its friction, an unknown
payload. What a team deploying collision detection does first is identify
them. This module does it as Gautier's inverse dynamic identification model
with least squares (IDIM-LS; Jubien, Gautier and Janot identified the LWR
this way, 2014), with a Gaussian prior that is the robot's own model:

    tau = Y(q, qd, qdd) pi + B qdd + F_V qd + F_S tanh(qd / v_eps)

is linear in the links' standard inertial parameters pi (10 per link: m,
m c, and the rotational inertia about the link frame's origin), the
reflected inertias B and the friction coefficients. The regressor Y is
Drake's inverse dynamics, by linearity in each link's parameters. The
maximum a posteriori estimate minimizes

    sum_k |W (tau_k - Phi_k theta)|^2 + |(theta - theta_prior) / sigma|^2,

W the inverse of each joint's torque noise: the combinations of parameters
that the motion excites are the data's, the others (which no torque shows)
stay the model's.

The data are those of an excitation motion (:func:`excitation_motion`, a
Fourier series per joint, as Swevers et al. design them) on the simulated
arm, as the robot records them: the torques its motors must apply for that
motion (the simulated plant's inverse dynamics, its payload and friction
included), commanded one sample early when the actuators are late, with the
actuators' noise; the positions quantized by the encoders. The robot
filters both through the same zero-phase low-pass and differentiates the
positions twice (Gautier's parallel filtering), then decimates.
"""

from __future__ import annotations

import dataclasses as dc
import math
import xml.etree.ElementTree as ET

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces, SpatialInertia, UnitInertia

from lwr_safety.model_error import (
    INERTIA_KEYS,
    add_payload,
    friction_coefficients,
    robot_model,
)
from lwr_safety.plant import add_arm, make_arm_plant
from lwr_safety.scenario import Scenario, scenario_to_yaml
from lwr_safety.systems.joint_friction import friction_torque

NUM_LINK_PARAMETERS = 10
"""Standard inertial parameters per link: m, m c_x, m c_y, m c_z, and the
rotational inertia about the link frame's origin, I_xx, I_yy, I_zz, I_xy,
I_xz, I_yz (kg, kg m, kg m^2), in the link frame."""

EXCITATION_CENTER = [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
"""The pose the excitation motion moves about (rad): the elbow bent, away
from the arm's singularities."""

EXCITATION_DURATION = 20.0
"""The excitation motion's length (s): five periods of its Fourier series."""

EXCITATION_AMPLITUDE = 0.8
"""The largest excursion of each joint from the centre pose (rad)."""

EXCITATION_SPEED_FRACTION = 0.8
"""The excitation's joint speeds stay under this fraction of the model's
velocity limits."""

EXCITATION_PERIOD = 4.0
"""The period of the excitation's Fourier series (s)."""

EXCITATION_HARMONICS = 5
"""Harmonics of the excitation's Fourier series (base frequency one over
its period)."""

FILTER_CUTOFF = 20.0
"""Cut-off of the zero-phase low-pass applied to positions and torques (Hz)."""

DECIMATION = 10
"""One sample in this many is kept after filtering."""

SIGN_CUTOFF = 100.0
"""Cut-off of the low-pass on the positions whose velocity forms the Coulomb
friction's regressor (Hz)."""

PRIOR_ERROR = 0.1
"""Default prior standard deviation of every parameter, as a fraction of
the model's value (the campaign's +-10 % model error)."""

PRIOR_FLOORS = {
    "mass": 0.1,
    "first_moment": 0.01,
    "inertia": 1e-4,
    "reflected_inertia": 0.05,
    "viscous": 0.5,
    "coulomb": 0.5,
}
"""Smallest prior standard deviations, by kind of parameter (SI units): a
parameter the model gives as zero (a first moment, a product of inertia,
an absent friction) may still be found."""


class IdentificationError(ValueError):
    """The identified parameters are not those of a physical arm."""


def link_bodies(plant: MultibodyPlant, num_links: int = 7) -> list:
    """The bodies lwr_link_1 .. lwr_link_n of ``plant``."""
    return [plant.GetBodyByName(f"lwr_link_{i + 1}") for i in range(num_links)]


def standard_parameters(spatial_inertia: SpatialInertia) -> np.ndarray:
    """The 10 standard parameters of a SpatialInertia about its body origin."""
    m = spatial_inertia.get_mass()
    h = m * np.asarray(spatial_inertia.get_com())
    I = spatial_inertia.CalcRotationalInertia().CopyToFullMatrix3()  # noqa: E741
    return np.array(
        [m, *h, I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]], dtype=float
    )


def spatial_inertia(parameters, check: bool = True) -> SpatialInertia:
    """The SpatialInertia of 10 standard parameters (see standard_parameters).

    Raises:
        IdentificationError: with ``check``, a mass <= 0 or a rotational
            inertia that no body has.
    """
    m, hx, hy, hz, ixx, iyy, izz, ixy, ixz, iyz = (float(p) for p in parameters)
    if check and not m > 0:
        raise IdentificationError(f"mass {m} kg is not > 0")
    G = UnitInertia(ixx / m, iyy / m, izz / m, ixy / m, ixz / m, iyz / m)
    M = SpatialInertia(m, np.array([hx, hy, hz]) / m, G, skip_validity_check=True)
    if check and not M.IsPhysicallyValid():
        raise IdentificationError(
            f"parameters {np.round(parameters, 6).tolist()} are not a body's"
        )
    return M


def inverse_dynamics(plant: MultibodyPlant, context, q, v, vdot) -> np.ndarray:
    """The torques tau = M(q) vdot + C(q, v) v + g(q) (Nm), by rows (N, n).

    Drake's inverse dynamics with the plant's force elements (gravity) on
    the right-hand side, so that tau is the actuation that produces vdot.

    Args:
        plant: a finalized plant.
        context: its context (its parameters are used; the state is set).
        q: positions (rad), (N, n).
        v: velocities (rad/s), (N, n).
        vdot: accelerations (rad/s^2), (N, n).

    Returns:
        tau (Nm), (N, n).
    """
    forces = MultibodyForces(plant)
    tau = np.empty((len(q), plant.num_velocities()))
    for k in range(len(q)):
        plant.SetPositions(context, q[k])
        plant.SetVelocities(context, v[k])
        plant.CalcForceElementsContribution(context, forces)
        tau[k] = plant.CalcInverseDynamics(context, vdot[k], forces)
    return tau


def inertial_regressor(plant: MultibodyPlant, q, v, vdot, bodies=None) -> np.ndarray:
    """Y (N, n, 10 L) with tau = Y pi, pi the links' standard parameters.

    Inverse dynamics is linear in each body's standard parameters, so the
    columns of link i are differences of Drake's inverse dynamics with that
    link's parameters moved along each axis. ``plant`` should have no
    rotor inertias (they are not link parameters).

    Args:
        plant: a finalized plant of the arm.
        q: positions (rad), samples by rows (N, n).
        v: velocities (rad/s), (N, n).
        vdot: accelerations (rad/s^2), (N, n).
        bodies: the L links, in order; None for lwr_link_1 .. lwr_link_7.
    """
    q, v, vdot = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, v, vdot))
    bodies = link_bodies(plant) if bodies is None else bodies
    context = plant.CreateDefaultContext()
    base = inverse_dynamics(plant, context, q, v, vdot)
    Y = np.empty((len(q), plant.num_velocities(), NUM_LINK_PARAMETERS * len(bodies)))
    for i, body in enumerate(bodies):
        nominal = body.CalcSpatialInertiaInBodyFrame(context)
        pi = standard_parameters(nominal)
        for k in range(NUM_LINK_PARAMETERS):
            # A step small against the link's own parameters keeps it a body.
            step = 1e-2 * max(abs(pi[0]), 1e-3) if k == 0 else 1e-4
            moved = pi.copy()
            moved[k] += step
            body.SetSpatialInertiaInBodyFrame(context, spatial_inertia(moved, False))
            column = inverse_dynamics(plant, context, q, v, vdot)
            Y[:, :, NUM_LINK_PARAMETERS * i + k] = (column - base) / step
        body.SetSpatialInertiaInBodyFrame(context, nominal)
    return Y


def excitation_motion(
    times,
    velocity_limits,
    center=EXCITATION_CENTER,
    amplitude: float = EXCITATION_AMPLITUDE,
    speed_fraction: float = EXCITATION_SPEED_FRACTION,
    harmonics: int = EXCITATION_HARMONICS,
    period: float = EXCITATION_PERIOD,
    seed: int = 0,
):
    """A periodic Fourier-series excitation: (q, qd, qdd) at ``times``.

    q_j(t) = c_j + s_j sum_l (a_jl sin(l w t) + b_jl cos(l w t)), w = 2 pi /
    period, the coefficients seeded, each joint scaled so that its excursion
    stays within ``amplitude`` and its speed within ``speed_fraction`` of
    its limit.

    Args:
        times: the sample times (s), N values.
        velocity_limits: each joint's speed limit (rad/s), n values.
        center: the pose moved about (rad), n values.
        amplitude: the largest excursion from it (rad).
        speed_fraction: the share of the speed limits used.
        harmonics: the number of harmonics.
        period: the series' period (s).
        seed: the coefficients' seed.

    Returns:
        (q, qd, qdd), each (N, n), in rad, rad/s, rad/s^2.
    """
    t = np.asarray(times, dtype=float)[:, None]
    n = len(center)
    rng = np.random.default_rng([int(seed), 7])
    a, b = rng.normal(size=(2, n, harmonics)) / np.arange(1, harmonics + 1)
    w = 2.0 * math.pi / period * np.arange(1, harmonics + 1)
    q = np.empty((len(t), n))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    s, c = np.sin(t * w), np.cos(t * w)
    for j in range(n):
        shape = s @ a[j] + c @ b[j]
        rate = (c * w) @ a[j] - (s * w) @ b[j]
        accel = -(s * w**2) @ a[j] - (c * w**2) @ b[j]
        scale = min(
            amplitude / np.abs(shape).max(),
            speed_fraction * velocity_limits[j] / np.abs(rate).max(),
        )
        q[:, j] = center[j] + scale * shape
        qd[:, j] = scale * rate
        qdd[:, j] = scale * accel
    return q, qd, qdd


def _butterworth2(cutoff: float, period: float):
    """A second-order Butterworth low-pass's (b, a), bilinear transform."""
    k = math.tan(math.pi * cutoff * period)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b = np.array([k * k, 2 * k * k, k * k]) * norm
    a = np.array(
        [1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm]
    )
    return b, a


def _filter(b, a, x):
    y = np.empty_like(x)
    x1 = x2 = x[0]
    y1 = y2 = x[0]  # starts at rest at the first value: unit DC gain
    for k in range(len(x)):
        y[k] = b[0] * x[k] + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2
        x2, x1, y2, y1 = x1, x[k], y1, y[k]
    return y


def zero_phase_lowpass(x, cutoff: float, period: float) -> np.ndarray:
    """The samples x (N, ...) through a 2nd-order Butterworth, both ways.

    Forwards then backwards: no phase, the gain the filter's squared,
    1 / (1 + (f / cutoff)^4) (with the bilinear transform's warping of f).

    Args:
        x: samples by rows.
        cutoff: the cut-off frequency (Hz).
        period: the sampling period (s).
    """
    b, a = _butterworth2(cutoff, period)
    x = np.asarray(x, dtype=float)
    return _filter(b, a, _filter(b, a, x)[::-1])[::-1]


@dc.dataclass
class IdentifiedModel:
    """The robot's identified parameters and how well they fit.

    Attributes:
        link_parameters: (L, 10) standard parameters of the links
            (:data:`NUM_LINK_PARAMETERS`), a payload included in the last.
        reflected_inertia: B (kg m^2), n values.
        viscous: F_V (Nm s/rad), n values.
        coulomb: F_S (Nm), n values.
        rms_prior: per joint, the RMS torque error of the prior model on the
            identification data (Nm).
        rms_identified: the same, of the identified model (Nm), before
            any projection.
        projected_links: the links (1-based) whose identified inertia about
            the COM was no body's and was moved to the nearest one's
            (:func:`physical_central_inertia`): links of almost no inertia,
            which the torques barely show.
    """

    link_parameters: np.ndarray
    reflected_inertia: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    rms_prior: np.ndarray
    rms_identified: np.ndarray
    projected_links: list = dc.field(default_factory=list)

    def model_text(self, text: str) -> str:
        """The URDF ``text`` with the links' inertial elements identified."""
        root = ET.fromstring(text)
        for i, pi in enumerate(self.link_parameters):
            spatial_inertia(pi)  # raises if no body has them
            m, h, I_c = np.split(standard_to_central(pi), [1, 4])
            inertial = root.find(f"link[@name='lwr_link_{i + 1}']").find("inertial")
            inertial.find("origin").set("xyz", " ".join(repr(float(x)) for x in h / m))
            inertial.find("origin").set("rpy", "0 0 0")
            inertial.find("mass").set("value", repr(float(m[0])))
            element = inertial.find("inertia")
            for key, value in zip(INERTIA_KEYS, I_c, strict=True):
                element.set(key, repr(float(value)))
        return ET.tostring(root, encoding="unicode")


def excitation_data(
    plant: MultibodyPlant,
    period: float,
    *,
    friction=None,
    encoder_resolution: float = 0.0,
    torque_noise=0.0,
    torque_delay: bool = False,
    duration: float = EXCITATION_DURATION,
    seed: int = 0,
) -> dict:
    """What the robot records of the excitation motion on the arm ``plant``.

    The motor torques are those the plant needs for the motion (its inverse
    dynamics, rotor inertias and welded payload included, plus what
    overcomes ``friction``): a controller that tracks the motion exactly
    commands them, one sample early with ``torque_delay``; the applied
    torque carries the actuators' noise, which the record does not.

    Args:
        plant: the simulated arm (finalized).
        period: the robot's sampling period (s).
        friction: (F_V, F_S, v_eps) of the plant's joint friction, or None.
        encoder_resolution: the positions are rounded to multiples of it
            (rad); 0 = exact.
        torque_noise: standard deviation of the applied torque's noise (Nm),
            scalar or n values.
        torque_delay: whether the actuators apply the torque one sample late.
        duration: the motion's length (s).
        seed: seed of the motion and of the noise.

    Returns:
        ``time`` (N,), ``q`` (N, n) the measured positions, ``tau`` (N, n) the
        commanded torques, ``q_true``, ``v_true``, ``vdot_true``.
    """
    limits = plant.GetVelocityUpperLimits()
    extra = 1 if torque_delay else 0
    time = np.arange(int(round(duration / period)) + extra) * period
    q, v, vdot = excitation_motion(time, limits, seed=seed)
    tau = inverse_dynamics(plant, plant.CreateDefaultContext(), q, v, vdot)
    if friction is not None:
        viscous, coulomb, velocity = friction
        tau -= friction_torque(v, viscous, coulomb, velocity)
    rng = np.random.default_rng([int(seed), 8])
    tau -= rng.normal(size=tau.shape) * np.asarray(torque_noise, dtype=float)
    # Commanded at t_k what is applied at t_k + delay.
    tau = tau[extra:]
    keep = slice(0, len(time) - extra)
    q_measured = q[keep]
    if encoder_resolution > 0:
        q_measured = np.round(q_measured / encoder_resolution) * encoder_resolution
    return {
        "time": time[keep],
        "q": q_measured,
        "tau": tau,
        "q_true": q[keep],
        "v_true": v[keep],
        "vdot_true": vdot[keep],
    }


def filtered_samples(
    data: dict,
    period: float,
    friction_velocity: float,
    cutoff: float = FILTER_CUTOFF,
    torque_delay: bool = False,
) -> dict:
    """The samples of ``data`` that identification fits, filtered.

    Positions and torques through the same zero-phase low-pass at
    ``cutoff``, the velocity and acceleration central differences of the
    filtered positions; the Coulomb friction's regressor tanh(qd /
    ``friction_velocity``) is formed at the full rate (from positions
    filtered at :data:`SIGN_CUTOFF`) and filtered as the torques are, so
    that its step at a velocity reversal is smeared as theirs. One sample
    in :data:`DECIMATION` is kept, the filter's first and last 0.5 s
    dropped. With ``torque_delay`` (the actuators apply the torque one
    sample late, as the robot knows) each recorded torque is paired with
    the next sample's positions, those of the instant it acts at.

    Args:
        data: what :func:`excitation_data` gives (``q``, ``tau``).
        period: the sampling period (s).
        friction_velocity: v_eps of the Coulomb term (rad/s).
        cutoff: the low-pass's cut-off (Hz).
        torque_delay: whether the torque acts one sample after its record.

    Returns:
        ``q``, ``qd``, ``qdd``, ``tau`` and ``sign`` (the filtered Coulomb
        regressor), (N, n) each.
    """
    positions, torques = data["q"], data["tau"]
    if torque_delay:
        positions, torques = positions[1:], torques[:-1]
    q = zero_phase_lowpass(positions, cutoff, period)
    qd = np.gradient(q, period, axis=0)
    fast = np.gradient(
        zero_phase_lowpass(positions, SIGN_CUTOFF, period), period, axis=0
    )
    edge = int(round(0.5 / period))
    keep = slice(edge, len(q) - edge, DECIMATION)
    return {
        "q": q[keep],
        "qd": qd[keep],
        "qdd": np.gradient(qd, period, axis=0)[keep],
        "tau": zero_phase_lowpass(torques, cutoff, period)[keep],
        "sign": zero_phase_lowpass(np.tanh(fast / friction_velocity), cutoff, period)[
            keep
        ],
    }


_TRIU = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _skew_square(h) -> np.ndarray:
    """The 6 entries (xx yy zz xy xz yz) of |h|^2 1 - h h^T.

    Over m, they shift a central inertia to the link frame's origin.
    """
    h = np.asarray(h, dtype=float)
    S = np.dot(h, h) * np.eye(3) - np.outer(h, h)
    return np.array([S[r, c] for r, c in _TRIU])


def central_to_standard(phi) -> tuple[np.ndarray, np.ndarray]:
    """Standard parameters pi of (m, h = m c, I about the COM), and d pi / d phi.

    phi and pi are 10 values each, inertias as xx yy zz xy xz yz; I_o = I_c +
    (|h|^2 1 - h h^T) / m (the parallel-axis theorem).
    """
    m, h, I_c = phi[0], np.asarray(phi[1:4]), np.asarray(phi[4:])
    pi = np.concatenate([[m], h, I_c + _skew_square(h) / m])
    J = np.eye(NUM_LINK_PARAMETERS)
    J[4:, 0] = -_skew_square(h) / m**2
    # d(|h|^2 1 - h h^T)/dh_a, entry by entry.
    for a in range(3):
        e = np.zeros(3)
        e[a] = 1.0
        D = 2 * h[a] * np.eye(3) - np.outer(e, h) - np.outer(h, e)
        J[4:, 1 + a] = np.array([D[r, c] for r, c in _TRIU]) / m
    return pi, J


def standard_to_central(pi) -> np.ndarray:
    """(m, h, I about the COM) of standard parameters.

    The inverse of :func:`central_to_standard`.
    """
    pi = np.asarray(pi, dtype=float)
    return np.concatenate([pi[:4], pi[4:] - _skew_square(pi[1:4]) / pi[0]])


def physical_central_inertia(entries) -> np.ndarray:
    """The nearest inertia about a COM that a body has, as 6 entries.

    Principal moments are kept >= 0 and the largest no more than the sum of
    the other two (the triangle inequality); the principal axes stay.
    """
    e = np.asarray(entries, dtype=float)
    I = np.array([[e[0], e[3], e[4]], [e[3], e[1], e[5]], [e[4], e[5], e[2]]])  # noqa: E741
    moments, axes = np.linalg.eigh(I)
    moments = np.maximum(moments, 0.0)
    moments[2] = min(moments[2], moments[0] + moments[1])
    I = (axes * moments) @ axes.T  # noqa: E741
    return np.array([I[r, c] for r, c in _TRIU])


def _prior_sigma(values, fraction, floor):
    return np.maximum(fraction * np.abs(np.asarray(values, dtype=float)), floor)


def identify_parameters(
    model: MultibodyPlant,
    samples,
    *,
    reflected_inertia,
    viscous,
    coulomb,
    torque_sigma,
    prior_error: float = PRIOR_ERROR,
    iterations: int = 5,
) -> IdentifiedModel:
    """The MAP estimate of the model's parameters from filtered samples.

    The links are parametrized by mass, first moment and inertia about the
    COM, on which the prior is natural (each off by about ``prior_error``);
    torques are linear in the standard parameters, which are smooth in
    these, so Gauss-Newton from the prior converges in a few iterations.

    Args:
        model: the robot's model of the arm, without rotor inertias: its
            links' parameters are the prior.
        samples: what :func:`filtered_samples` gives.
        reflected_inertia: the prior's B (kg m^2), n values.
        viscous: the prior's F_V (Nm s/rad), n values.
        coulomb: the prior's F_S (Nm), n values.
        torque_sigma: each joint's torque noise on the samples (Nm), > 0.
        prior_error: the prior's standard deviation as a fraction of each
            value, floored by :data:`PRIOR_FLOORS`.
        iterations: Gauss-Newton iterations.

    Raises:
        IdentificationError: the estimate is not a physical arm.
    """
    q, qd, qdd, tau = (samples[k] for k in ("q", "qd", "qdd", "tau"))
    bodies = link_bodies(model)
    context = model.CreateDefaultContext()
    links = np.array(
        [
            standard_to_central(
                standard_parameters(b.CalcSpatialInertiaInBodyFrame(context))
            )
            for b in bodies
        ]
    )
    n, N, L = model.num_velocities(), len(q), len(bodies)
    Y = inertial_regressor(model, q, qd, qdd, bodies).reshape(N * n, -1)
    eye = np.eye(n)
    # B qdd, F_V qd, F_S sign: one column per joint each.
    rest = np.concatenate(
        [
            eye[None] * qdd[:, None, :],
            eye[None] * qd[:, None, :],
            eye[None] * samples["sign"][:, None, :],
        ],
        axis=2,
    ).reshape(N * n, -1)
    prior = np.concatenate([links.ravel(), reflected_inertia, viscous, coulomb])
    floors = PRIOR_FLOORS
    link_floor = np.tile(
        [floors["mass"]] + [floors["first_moment"]] * 3 + [floors["inertia"]] * 6, L
    )
    sigma = np.concatenate(
        [
            _prior_sigma(links.ravel(), prior_error, link_floor),
            _prior_sigma(reflected_inertia, prior_error, floors["reflected_inertia"]),
            _prior_sigma(viscous, prior_error, floors["viscous"]),
            _prior_sigma(coulomb, prior_error, floors["coulomb"]),
        ]
    )
    weight = np.tile(1.0 / np.asarray(torque_sigma, dtype=float), N)
    y = tau.ravel()
    K = NUM_LINK_PARAMETERS * L

    def torques(theta):
        pis, jacobians = zip(
            *(central_to_standard(phi) for phi in theta[:K].reshape(L, -1)),
            strict=True,
        )
        pi = np.concatenate(pis)
        J = np.zeros((K, K))
        for i, Ji in enumerate(jacobians):
            J[10 * i : 10 * i + 10, 10 * i : 10 * i + 10] = Ji
        return Y @ pi + rest @ theta[K:], np.concatenate([Y @ J, rest], axis=1)

    theta = prior.astype(float)
    for _ in range(iterations):
        predicted, jacobian = torques(theta)
        A = np.concatenate([jacobian * weight[:, None], np.diag(1.0 / sigma)])
        b = np.concatenate([(y - predicted) * weight, (prior - theta) / sigma])
        theta = theta + np.linalg.lstsq(A, b, rcond=None)[0]
    central = theta[:K].reshape(L, -1).copy()
    projected = []
    for i, phi in enumerate(central):
        if not phi[0] > 0:
            raise IdentificationError(f"link {i + 1}: mass {phi[0]} kg is not > 0")
        valid = physical_central_inertia(phi[4:])
        if not np.allclose(valid, phi[4:], rtol=0.0, atol=1e-12):
            projected.append(i + 1)
            phi[4:] = valid
    identified = np.array([central_to_standard(phi)[0] for phi in central])

    others = theta[K:]
    if np.any(others < 0):
        names = ("reflected inertia", "viscous friction", "Coulomb friction")
        kind, joint = divmod(int(np.flatnonzero(others < 0)[0]), n)
        raise IdentificationError(
            f"{names[kind]} of joint {joint + 1} came out negative "
            f"({others[kind * n + joint]:.3g}): the excitation does not show it"
        )

    def rms(theta):
        error = (y - torques(theta)[0]).reshape(N, n)
        return np.sqrt(np.mean(error**2, axis=0))

    return IdentifiedModel(
        link_parameters=identified,
        reflected_inertia=theta[K : K + n],
        viscous=theta[K + n : K + 2 * n],
        coulomb=theta[K + 2 * n :],
        rms_prior=rms(prior),
        rms_identified=rms(theta),
        projected_links=projected,
    )


def _simulated_arm(scenario: Scenario) -> MultibodyPlant:
    """The simulated arm of ``scenario``, without contact geometry.

    The model file's links, the scenario's reflected inertias, its payload.
    """
    plant = MultibodyPlant(time_step=0.0)
    instance = add_arm(plant, scenario.robot, hydroelastic=False)
    config = scenario.model_error
    if config.payload_mass > 0:
        add_payload(plant, instance, config.payload_mass, config.payload_com)
    plant.Finalize()
    return plant


def identify(scenario: Scenario, prior_error: float = PRIOR_ERROR) -> IdentifiedModel:
    """The robot's model of ``scenario``'s arm, identified.

    The excitation motion (:func:`excitation_motion`, seeded by
    ``model_error.seed``) on the simulated arm (its payload and friction),
    recorded as ``scenario.sensing`` says (encoders, torque noise and delay)
    at the controller's period (1 ms when continuous); the prior is the
    robot's erroneous model (``model_error`` without ``identified``). The
    result is kept per scenario's arm, sensing and errors: runs that share
    them identify once.

    Args:
        scenario: the scenario whose arm and robot's model to identify.
        prior_error: the prior's relative standard deviation (see
            :func:`identify_parameters`).

    Returns:
        The identified model.

    Raises:
        IdentificationError: the estimate is not a physical arm (naming the
            link or joint).
    """
    key = scenario_to_yaml(
        dc.replace(
            type(scenario)(),
            robot=scenario.robot,
            sensing=scenario.sensing,
            model_error=scenario.model_error,
            controller=dc.replace(
                type(scenario)().controller, period=scenario.controller.period
            ),
        )
    )
    key = (key, float(prior_error))
    if key not in _CACHE:
        if len(_CACHE) >= 64:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _identify(scenario, float(prior_error))
    return _CACHE[key]


_CACHE: dict = {}
"""Identified models by (arm, sensing and errors as YAML, prior error)."""


def _identify(scenario: Scenario, prior_error: float) -> IdentifiedModel:
    """:func:`identify`'s work, not cached."""
    config = scenario.model_error
    sensing = scenario.sensing
    period = scenario.controller.period or 1e-3
    plant = _simulated_arm(scenario)
    friction = None
    if config.friction:
        viscous, coulomb = friction_coefficients(config, with_error=True)
        friction = (viscous, coulomb, config.friction_velocity)
    data = excitation_data(
        plant,
        period,
        friction=friction,
        encoder_resolution=sensing.encoder_resolution,
        torque_noise=sensing.torque_noise,
        torque_delay=sensing.torque_delay,
        seed=config.seed,
    )
    prior_scenario = dc.replace(
        scenario, model_error=dc.replace(config, identified=False)
    )
    robot, text = robot_model(prior_scenario)
    model = make_arm_plant(
        dc.replace(robot, reflected_inertia=[0.0] * len(robot.q0)), text
    )
    viscous, coulomb = friction_coefficients(config, with_error=False)
    limits = np.asarray(scenario.robot.effort_limits, dtype=float)
    noise = np.asarray(sensing.torque_noise, dtype=float)
    try:
        result = identify_parameters(
            model,
            filtered_samples(
                data,
                period,
                config.friction_velocity,
                torque_delay=sensing.torque_delay,
            ),
            reflected_inertia=np.asarray(robot.reflected_inertia, dtype=float),
            viscous=viscous,
            coulomb=coulomb,
            # The torque noise's standard deviation as recorded (the filtered
            # samples carry less of it, alike on every joint: the data then weigh
            # less against the prior than they could), floored at a thousandth of
            # the limits for a noise-free record.
            torque_sigma=np.maximum(noise, 1e-3 * limits),
            prior_error=prior_error,
        )
    except IdentificationError as error:
        raise IdentificationError(f"model identification: {error}") from None
    return result
