"""The sampled mode: a zero-order-hold controller and the discrete observer.

Ground truth: the analytic step response of the exact discretization of
eq. (8)'s filter, the plant's own generalized contact forces, the
controller's law evaluated alone at the sampled state, and the continuous
loop's metrics within a bound from the contact's stiffness and speed.
"""

import numpy as np
import pinocchio as pin
import pytest
from helpers import pinocchio_model
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, RotationalInertia, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from lwr_safety import apply_overrides, build_diagram, load_scenario, simulate
from lwr_safety.dynamics import gravity
from lwr_safety.plant import arm_model_path, make_arm_plant
from lwr_safety.scenario import ScenarioError
from lwr_safety.systems.momentum_observer import MomentumObserver

pytestmark = pytest.mark.integration

PERIOD = 1e-3
SAMPLED = [f"controller.period={PERIOD}", f"observer.period={PERIOD}"]


# ------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "overrides, words",
    [
        (["controller.period=-1e-3"], ["controller.period", ">= 0"]),
        (["observer.period=-1e-3"], ["observer.period", ">= 0"]),
        (["controller.period=.nan"], ["controller.period", "finite"]),
        (["controller.period=2.0"], ["controller.period", "simulator.duration"]),
        (["observer.period=1e-3"], ["observer.period", "controller.period (0.0 s)"]),
        (
            ["controller.period=1e-3", "observer.period=2e-3"],
            ["observer.period", "controller.period (0.001 s)", "got 0.002"],
        ),
    ],
)
def test_bad_periods_are_refused_naming_the_field(overrides, words):
    with pytest.raises(ScenarioError) as info:
        apply_overrides(load_scenario("no_relaxation"), overrides)
    for word in words:
        assert word in str(info.value)


def test_periods_default_to_the_continuous_loop():
    scenario = load_scenario("no_relaxation")
    assert scenario.controller.period == 0.0
    assert scenario.observer.period == 0.0
    diagram, parts = build_diagram(scenario)
    assert parts.holds == {}
    observer_context = parts.observer.CreateDefaultContext()
    assert observer_context.num_continuous_states() == 7
    assert observer_context.num_discrete_state_groups() == 0


def test_observer_period_is_checked():
    with pytest.raises(ValueError, match="period"):
        MomentumObserver(make_arm_plant(), 100.0, period=-1e-3)


# ------------------------------------------------- the discrete observer


def _turntable():
    """One revolute joint about the vertical: M constant, C = 0, g = 0, f = 0."""
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia.MakeFromCentralInertia(
        2.0, [0.3, 0.1, 0.0], RotationalInertia(0.01, 0.02, 0.03)
    )
    body = plant.AddRigidBody("arm", inertia)
    joint = plant.AddJoint(
        RevoluteJoint(
            "joint", plant.world_frame(), body.body_frame(), [0.0, 0.0, 1.0], 0.0
        )
    )
    plant.AddJointActuator("motor", joint)
    plant.Finalize()
    return plant


@pytest.mark.parametrize("K_I, period", [(100.0, 1e-3), (500.0, 5e-3)])
def test_discrete_observer_is_the_exact_sampled_filter(K_I, period):
    # Only tau (held) and a step tau_K act on the turntable, so p_{k+1} - p_k
    # = T (tau + tau_K) exactly: r_k = (1 - exp(-K_I t_k)) tau_K, the
    # continuous filter's step response at the samples, to rounding. (The
    # Euler discretization would give 1 - (1 - K_I T)^k, 0.90^k against
    # 0.905^k, and diverge for K_I T = 2.5.)
    tau, tau_K = 0.3, 2.0
    builder = DiagramBuilder()
    plant = builder.AddSystem(_turntable())
    observer = builder.AddSystem(MomentumObserver(_turntable(), K_I, period=period))
    torque = builder.AddSystem(ConstantVectorSource([tau]))
    step = builder.AddSystem(ConstantVectorSource([tau_K]))
    builder.Connect(torque.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(torque.get_output_port(), observer.get_actuation_input_port())
    builder.Connect(
        step.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(plant.get_state_output_port(), observer.get_state_input_port())
    log = LogVectorOutput(observer.get_residual_output_port(), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(40 * period)
    data = log.FindLog(simulator.get_context())
    t, r = data.sample_times(), data.data()[0]
    np.testing.assert_allclose(t, period * np.arange(41), atol=1e-12)
    expected = (1.0 - np.exp(-K_I * t)) * tau_K
    np.testing.assert_allclose(r, expected, rtol=0, atol=1e-9 * tau_K)


def test_discrete_observer_on_the_lwr_follows_the_applied_step():
    # The LWR held at g(q0) by a constant torque, a generalized force step
    # on joints 2 and 4. The arm moves, so the rectangle rule on
    # beta = C^T qd - g - f leaves an error of at most T/2 max |dbeta/dt|
    # (the filter's gains sum to 1), beta by Pinocchio on the logged states
    # (the LWR model has no joint damping: f = 0). Measured: 4.8e-3 Nm, the
    # bound 6.0e-3 Nm.
    q0 = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])
    step = np.array([0.0, 5.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    K_I = 100.0
    model = make_arm_plant()
    context = model.CreateDefaultContext()
    model.SetPositions(context, q0)
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_arm_plant())
    observer = builder.AddSystem(MomentumObserver(model, K_I, period=PERIOD))
    torque = builder.AddSystem(ConstantVectorSource(gravity(model, context)))
    external = builder.AddSystem(ConstantVectorSource(step))
    builder.Connect(torque.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(torque.get_output_port(), observer.get_actuation_input_port())
    builder.Connect(
        external.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(plant.get_state_output_port(), observer.get_state_input_port())
    log = LogVectorOutput(observer.get_residual_output_port(), builder, PERIOD)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, PERIOD)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, q0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.Initialize()
    simulator.AdvanceTo(0.05)
    data = log.FindLog(simulator.get_context())
    t, r = data.sample_times(), data.data()
    expected = (1.0 - np.exp(-K_I * t))[None, :] * step[:, None]
    states = state_log.FindLog(simulator.get_context()).data().T
    pin_model = pinocchio_model(arm_model_path())
    data = pin_model.createData()
    beta = []
    for q, v in zip(states[:, :7], states[:, 7:], strict=True):
        C = pin.computeCoriolisMatrix(pin_model, data, q, v)
        beta.append(C.T @ v - pin.computeGeneralizedGravity(pin_model, data, q))
    beta_rate = np.abs(np.diff(beta, axis=0)).max() / PERIOD
    error = np.abs(r - expected).max()
    assert 0 < error < 1.2 * (PERIOD / 2) * beta_rate
    assert error < 2e-3 * step.max()


# ------------------------------------------------------------ the closed loop


@pytest.fixture(scope="module")
def fine_run():
    """no_relaxation sampled at 1 kHz through the first contact, logged at 0.1 ms."""
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        [*SAMPLED, "simulator.logging_period=1e-4", "simulator.duration=0.45"],
    )
    return scenario, simulate(scenario)


def _is_sample_time(t):
    k = np.round(t / PERIOD)
    return np.abs(t - k * PERIOD) < 1e-9


@pytest.mark.parametrize("key", ["tau", "tau_unsaturated"])
def test_zero_order_hold_changes_only_at_sample_times(fine_run, key):
    _, result = fine_run
    t, tau = result.logs["time"], result.logs[key]
    changed = np.any(tau[1:] != tau[:-1], axis=1)
    # Between two logs that straddle no sample instant t_k = k T the torque
    # is bit for bit the same. (A log at t_k shows the torque of the period
    # before or, its time rounded past t_k, the new one.)
    straddles = _is_sample_time(t[:-1]) | _is_sample_time(t[1:])
    assert straddles.sum() < 0.25 * straddles.size
    assert not np.any(changed & ~straddles)
    # And it does change at (almost) every sample while the arm moves.
    moving = (t[:-1] > 0.1) & _is_sample_time(t[:-1])
    periods_changed = changed[moving] | changed[np.flatnonzero(moving) - 1]
    assert periods_changed.mean() > 0.95


def test_held_torque_is_the_law_at_the_sampled_state(fine_run):
    # The controller alone, its inputs fixed at the values sampled at t_k
    # (state, desired task, r_k, the mode decided at t_k), gives the torque
    # held over [t_k, t_k + T), in free motion and while reacting.
    scenario, result = fine_run
    logs = result.logs
    diagram, parts = build_diagram(scenario)
    controller, trajectory = parts.controller, parts.trajectory
    controller_context = controller.CreateDefaultContext()
    trajectory_context = trajectory.CreateDefaultContext()
    reacting = np.flatnonzero(logs["mode"] == 1)
    assert reacting.size > 0
    t_react = logs["time"][reacting[0]]
    for t_k in (0.2, 0.3, round(t_react, 3) + 0.002, 0.44):
        j = int(np.argmin(np.abs(logs["time"] - t_k)))
        assert abs(logs["time"][j] - t_k) < 1e-9
        trajectory_context.SetTime(t_k)
        for name in ("x_desired", "xdot_desired", "xddot_desired"):
            controller.GetInputPort(name).FixValue(
                controller_context,
                trajectory.GetOutputPort(name).Eval(trajectory_context),
            )
        controller.GetInputPort("state").FixValue(
            controller_context, np.r_[logs["q"][j], logs["v"][j]]
        )
        controller.GetInputPort("residual").FixValue(
            controller_context, logs["residual"][j]
        )
        controller.GetInputPort("mode").FixValue(
            controller_context, [float(logs["mode"][j + 1])]
        )
        tau = controller.GetOutputPort("actuation").Eval(controller_context)
        np.testing.assert_allclose(logs["tau"][j + 1], tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(logs["tau"][j + 9], tau, rtol=0, atol=0)


@pytest.fixture(scope="module")
def paper_runs(paper_results):
    """The paper's three tests, continuous (the session's runs of the shipped
    scenarios) and sampled at 1 kHz."""
    runs = {}
    for name in ("no_relaxation", "orientation_relaxation", "task_abort"):
        scenario = load_scenario(name)
        continuous = paper_results[name]
        assert continuous.scenario == scenario
        runs[name] = (
            scenario,
            continuous,
            simulate(apply_overrides(scenario, SAMPLED)),
        )
    return runs


@pytest.mark.parametrize(
    "name", ["no_relaxation", "orientation_relaxation", "task_abort"]
)
def test_paper_tests_keep_their_outcome_when_sampled(paper_runs, name):
    scenario, continuous, sampled = paper_runs[name]
    c, s = continuous.metrics, sampled.metrics
    assert s["num_impacts"] == c["num_impacts"]
    assert s["links_hit"] == c["links_hit"]
    assert s["modes_visited"] == c["modes_visited"]
    # The hold delays the torque by T/2 on average: over that delay the arm
    # sinks at most v T / 2 further into the sphere, k v T / 2 more force
    # (k = 1e4 N/m, v the fastest contact speed: about 7 N, 2.5-5 %).
    k = scenario.obstacle.point_stiffness
    bound = k * c["max_contact_speed"] * PERIOD / 2
    assert abs(s["peak_contact_force"] - c["peak_contact_force"]) < bound
    # The hold changes the path a little (the position error by a few
    # percent), so a later impact starts a few ms apart, at a speed a few
    # percent apart (measured: 3 ms and 2.4 % on the second impact).
    assert s["contact_speed_at_peak_impact"] == pytest.approx(
        c["contact_speed_at_peak_impact"], rel=0.05
    )
    # The same transitions: the first detection within one supervisor
    # period, the later ones within five.
    assert [t.to_mode for t in sampled.transitions] == [
        t.to_mode for t in continuous.transitions
    ]
    period = scenario.supervisor.period
    a, b = sampled.transitions[0], continuous.transitions[0]
    assert abs(a.time - b.time) <= period + 1e-9
    for a, b in zip(sampled.transitions, continuous.transitions, strict=True):
        assert abs(a.time - b.time) <= 5 * period + 1e-9
    if c["abort_time"] is not None:
        assert abs(s["abort_time"] - c["abort_time"]) <= scenario.supervisor.period


def test_sampled_residual_against_the_plants_contact_torque(paper_runs):
    # In the sampled loop the residual at t_k follows the exact discrete
    # filter of eq. (8) applied to the plant's own contact torque (mean over
    # each period by the trapezoid rule), within 1.5 % of the peak (measured
    # 0.4 %): the trapezoid's and the observer's rectangle rule on
    # C^T qd - g - f during the fast bounce are the rest.
    scenario, _, sampled = paper_runs["no_relaxation"]
    logs = sampled.logs
    K_I = np.asarray(scenario.observer.K_I)
    a = np.exp(-K_I * PERIOD)
    tau_K, r = logs["tau_contact"], logs["residual"]
    filtered = np.zeros_like(r)
    for k in range(len(r) - 1):
        mean = 0.5 * (tau_K[k] + tau_K[k + 1])
        filtered[k + 1] = a * filtered[k] + (1 - a) * mean
    peak = np.abs(tau_K).max()
    assert peak > 10.0
    assert np.abs(r - filtered).max() < 0.015 * peak
