"""CartesianTrajectory: a C^2 straight line, length L in time T, trapezoidal accel."""

import dataclasses as dc

import numpy as np
import pytest

from lwr_safety.scenario import TrajectoryConfig
from lwr_safety.systems.cartesian_trajectory import (
    CartesianTrajectory,
    profile_peaks,
    trapezoidal_acceleration_profile,
)

pytestmark = pytest.mark.unit

X_START = np.array([-0.5, -0.445, 0.33, np.pi - 0.01, -0.04, 0.2])


def _outputs(system, context, t):
    context.SetTime(t)
    return tuple(
        system.GetOutputPort(name).Eval(context)
        for name in ("x_desired", "xdot_desired", "xddot_desired")
    )


@pytest.fixture
def trajectory():
    config = TrajectoryConfig(direction=[0.0, 2.0, 0.0])  # normalised inside
    system = CartesianTrajectory(config, X_START)
    return config, system, system.CreateDefaultContext()


def test_derivatives_agree_with_finite_differences(trajectory):
    config, system, context = trajectory
    h = 1e-6
    t_end = config.rest_before + config.duration + config.rest_after
    for t in np.linspace(0.0, t_end, 157):
        x, xd, xdd = _outputs(system, context, t)
        xp, xdp, _ = _outputs(system, context, t + h)
        xm, xdm, _ = _outputs(system, context, t - h)
        np.testing.assert_allclose((xp - xm) / (2 * h), xd, atol=1e-6)
        np.testing.assert_allclose((xdp - xdm) / (2 * h), xdd, atol=1e-4)


def test_path_is_a_line_of_length_L_with_constant_orientation(trajectory):
    config, system, context = trajectory
    t_end = config.rest_before + config.duration + config.rest_after
    xs = np.array(
        [_outputs(system, context, t)[0] for t in np.linspace(0, t_end, 2001)]
    )
    p = xs[:, :3]
    np.testing.assert_allclose(p[0], X_START[:3], atol=0)
    np.testing.assert_allclose(p[-1] - p[0], [0.0, config.length, 0.0], atol=1e-12)
    # On the line, monotonic: the travelled distance equals L.
    np.testing.assert_allclose(p[:, [0, 2]], np.tile(X_START[[0, 2]], (len(p), 1)))
    assert np.all(np.diff(p[:, 1]) >= 0.0)
    assert np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) == pytest.approx(
        config.length, rel=1e-12
    )
    np.testing.assert_array_equal(xs[:, 3:], np.tile(X_START[3:], (len(xs), 1)))


def test_motion_takes_T_with_rests_before_and_after(trajectory):
    config, system, context = trajectory
    t0 = config.rest_before
    t1 = t0 + config.duration
    for t in np.linspace(0.0, t0, 11):
        x, xd, xdd = _outputs(system, context, t)
        np.testing.assert_array_equal(x[:3], X_START[:3])
        assert not np.any(xd) and not np.any(xdd)
    for t in np.linspace(t1, t1 + config.rest_after, 11):
        x, xd, xdd = _outputs(system, context, t)
        np.testing.assert_allclose(x[1], X_START[1] + config.length, atol=1e-12)
        assert not np.any(xd) and not np.any(xdd)
    for t in np.linspace(t0, t1, 101)[1:-1]:
        assert _outputs(system, context, t)[1][1] > 0.0


@pytest.mark.parametrize("ramp_fraction", [0.1, 0.25, 0.5])
def test_acceleration_is_trapezoidal(ramp_fraction):
    L, T = 0.89, 0.9
    h = T / 2
    tau = ramp_fraction * h
    # Independent construction: the trapezoid of the first half, mirrored.
    a_max = L / (h * (h - tau))

    def trapezoid(t):
        if t <= h:
            return a_max * min(t / tau, 1.0, (h - t) / tau)
        return -trapezoid(T - t)

    ts = np.linspace(0.0, T, 9001)
    sdd = np.array(
        [trapezoidal_acceleration_profile(t, L, T, ramp_fraction)[2] for t in ts]
    )
    expected = np.array([trapezoid(t) for t in ts])
    np.testing.assert_allclose(sdd, expected, atol=1e-9 * a_max)
    assert np.max(sdd) == pytest.approx(a_max, rel=1e-12)
    # Integrating the acceleration twice gives back sdot and s, ending at L.
    dt = ts[1] - ts[0]
    sd_int = np.concatenate([[0.0], np.cumsum(0.5 * (sdd[1:] + sdd[:-1]) * dt)])
    prof = np.array(
        [trapezoidal_acceleration_profile(t, L, T, ramp_fraction) for t in ts]
    )
    np.testing.assert_allclose(sd_int, prof[:, 1], atol=1e-6)
    s_int = np.concatenate([[0.0], np.cumsum(0.5 * (sd_int[1:] + sd_int[:-1]) * dt)])
    np.testing.assert_allclose(s_int, prof[:, 0], atol=1e-6)
    assert prof[-1, 0] == pytest.approx(L, abs=1e-12)
    speed, accel = profile_peaks(TrajectoryConfig(ramp_fraction=ramp_fraction))
    assert np.max(prof[:, 1]) == pytest.approx(speed, rel=1e-9)
    assert speed == pytest.approx(2 * L / T)
    assert accel == pytest.approx(a_max)


def test_start_and_orientation_from_config():
    config = TrajectoryConfig(
        start=[0.1, 0.2, 0.3], orientation=[0.5, 0.4, 0.3], direction=[1, 1, 0]
    )
    system = CartesianTrajectory(config, X_START)
    context = system.CreateDefaultContext()
    x_end = _outputs(system, context, 5.0)[0]
    np.testing.assert_allclose(
        x_end[:3], np.array([0.1, 0.2, 0.3]) + 0.89 * np.array([1, 1, 0]) / np.sqrt(2)
    )
    np.testing.assert_allclose(x_end[3:], [0.5, 0.4, 0.3])


def test_outputs_depend_on_time_only(trajectory):
    _, system, _ = trajectory
    for name in ("x_desired", "xdot_desired", "xddot_desired"):
        assert system.GetOutputPort(name).size() == 6
    assert system.num_input_ports() == 0
    assert system.num_continuous_states() == 0


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="direction"):
        CartesianTrajectory(TrajectoryConfig(direction=[0, 0, 0]), X_START)
    with pytest.raises(ValueError, match="x_start"):
        CartesianTrajectory(TrajectoryConfig(), [0.0] * 5)
    with pytest.raises(ValueError, match="ramp_fraction"):
        CartesianTrajectory(dc.replace(TrajectoryConfig(), ramp_fraction=0.7), X_START)


@pytest.mark.parametrize(
    "ramp_fraction, rest_before", [(0.25, 0.1), (0.5, 0.1), (0.1, 0.0)]
)
def test_outputs_are_the_closed_form_profile(ramp_fraction, rest_before):
    # The ports come from Drake's TrajectorySource on polynomial pieces; the
    # closed form of trapezoidal_acceleration_profile is the reference,
    # between the pieces' breaks and on them.
    config = dc.replace(
        TrajectoryConfig(direction=[1.0, -2.0, 0.5]),
        ramp_fraction=ramp_fraction,
        rest_before=rest_before,
    )
    system = CartesianTrajectory(config, X_START)
    context = system.CreateDefaultContext()
    h = 0.5 * config.duration
    tau = ramp_fraction * h
    breaks = rest_before + np.array([0, tau, h - tau, h, h + tau, 2 * h - tau, 2 * h])
    times = np.concatenate([np.linspace(0.0, 1.3, 401), breaks, [5.0]])
    for t in times:
        outputs = zip(_outputs(system, context, t), system.desired(t), strict=True)
        for got, want in outputs:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_every_port_has_its_getter(trajectory):
    _, system, _ = trajectory
    for i in range(system.num_output_ports()):
        name = system.get_output_port(i).get_name()
        port = getattr(system, f"get_{name}_output_port")()
        assert (port.get_name(), port.get_index()) == (name, i)
