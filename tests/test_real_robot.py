"""Real-robot conditions: sensing, actuators, model error, friction, thresholds.

Ground truth: the analytic behaviour of each block (the quantum of a
rounding, the statistics of seeded Gaussian noise, a delay of one sample,
the friction law, the exact discretization of a first-order filter), the
lever arm of a point mass under gravity, and the scenario's own numbers.
"""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety import apply_overrides, build_diagram, load_scenario, simulate
from lwr_safety.model_error import error_factors, friction_coefficients, robot_model
from lwr_safety.modes import Mode
from lwr_safety.plant import LINK_NAMES, make_arm_plant
from lwr_safety.scenario import (
    JUBIEN_COULOMB,
    JUBIEN_VISCOUS,
    ModelErrorConfig,
    Scenario,
    ScenarioError,
    SupervisorConfig,
)
from lwr_safety.simulation import set_initial_state
from lwr_safety.systems import (
    ActuatorModel,
    CollisionSupervisor,
    DynamicThreshold,
    JointFriction,
    JointSensing,
    MomentumObserver,
)

pytestmark = pytest.mark.integration

T = 1e-3
N = 7
SAMPLED = ["controller.period=1e-3", "observer.period=1e-3"]


def _sensing_log(sensing, q_traj, steps, q0=None, v0=None):
    """Runs a JointSensing on a position trajectory; its output at the samples."""
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(q_traj, output_derivative_order=1))
    system = builder.AddSystem(sensing)
    builder.Connect(source.get_output_port(), system.get_input_port())
    logger = LogVectorOutput(system.get_output_port(), builder, T)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if q0 is not None:
        system.set_initial_state(system.GetMyMutableContextFromRoot(context), q0, v0)
    simulator.AdvanceTo(steps * T)
    log = logger.FindLog(simulator.get_context())
    return log.sample_times(), log.data().T


def _line(q0, qdot, duration=5.0):
    """q(t) = q0 + qdot t as a trajectory (its derivative gives qdot)."""
    q0, qdot = np.asarray(q0, float), np.asarray(qdot, float)
    return PiecewisePolynomial.FirstOrderHold(
        [0.0, duration], np.column_stack([q0, q0 + duration * qdot])
    )


# ------------------------------------------------------------ JointSensing


def test_encoder_quantization_rounds_to_the_resolution():
    resolution = 2.4e-6
    rng = np.random.default_rng(3)
    q0, qdot = rng.uniform(-2, 2, N), rng.uniform(-1, 1, N)
    sensing = JointSensing(N, T, encoder_resolution=resolution)
    times, measured = _sensing_log(sensing, _line(q0, qdot), 200, q0, np.zeros(N))
    q_true = q0 + np.outer(times, qdot)
    q_m = measured[:, :N]
    # Every measurement is a whole number of quanta, the nearest to q.
    counts = q_m / resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.max(np.abs(q_m - q_true)) <= resolution / 2 * (1 + 1e-6)
    # The true velocity is passed through untouched (no noise asked for).
    np.testing.assert_array_equal(measured[:, N:], np.tile(qdot, (len(times), 1)))


def test_velocity_noise_has_the_seeded_statistics():
    sigma, samples = 0.02, 4000
    qdot = np.linspace(-0.5, 0.5, N)
    q_traj = _line(np.zeros(N), qdot, duration=10.0)
    sensing = JointSensing(N, T, velocity_noise=sigma, seed=11)
    _, measured = _sensing_log(sensing, q_traj, samples, np.zeros(N), qdot)
    noise = measured[:, N:] - qdot
    # Mean within 4 standard errors of 0, standard deviation within 5 %.
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * sigma / np.sqrt(len(noise)))
    np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.05)
    # Independent from sample to sample and from joint to joint.
    lag1 = np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]
    assert abs(lag1) < 4 / np.sqrt(len(noise))
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 4 / np.sqrt(len(noise))
    # Same seed, same noise; another seed, other noise.
    again = _sensing_log(
        JointSensing(N, T, velocity_noise=sigma, seed=11), q_traj, 50, np.zeros(N), qdot
    )[1]
    other = _sensing_log(
        JointSensing(N, T, velocity_noise=sigma, seed=12), q_traj, 50, np.zeros(N), qdot
    )[1]
    np.testing.assert_array_equal(again, measured[: len(again)])
    assert not np.allclose(other, measured[: len(other)])


def test_differentiated_velocity_is_the_filtered_backward_difference():
    cutoff = 50.0
    qdot = np.linspace(0.2, 1.4, N)
    sensing = JointSensing(N, T, velocity="differentiated", velocity_cutoff=cutoff)
    # History at rest (v0 = 0) while the positions ramp from t = 0: the
    # differences are qdot exactly, and the first-order filter's response
    # at sample k is qdot (1 - (1 - a)^k), a = 1 - exp(-2 pi f_c T).
    times, measured = _sensing_log(
        sensing, _line(np.zeros(N), qdot), 60, np.zeros(N), np.zeros(N)
    )
    a = 1 - np.exp(-2 * np.pi * cutoff * T)
    k = np.round(times / T)
    expected = np.outer(1 - (1 - a) ** k, qdot)
    np.testing.assert_allclose(measured[:, N:], expected, rtol=1e-9, atol=1e-12)
    # Started from a history moving at v0 = qdot, it reads qdot from the start.
    _, moving = _sensing_log(
        JointSensing(N, T, velocity="differentiated", velocity_cutoff=cutoff),
        _line(np.zeros(N), qdot),
        20,
        np.zeros(N),
        qdot,
    )
    np.testing.assert_allclose(
        moving[:, N:], np.tile(qdot, (len(moving), 1)), rtol=1e-9
    )


# ------------------------------------------------------------ ActuatorModel


def _actuator_output(actuator, t_end):
    """The applied torque at t_end for a hold latching the time itself."""
    builder = DiagramBuilder()
    clock = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.tile([0.0, 1.0], (N, 1)))
        )
    )
    hold = builder.AddSystem(ZeroOrderHold(T, N))
    system = builder.AddSystem(actuator)
    builder.Connect(clock.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), system.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    system.set_initial_state(system.GetMyMutableContextFromRoot(context), np.zeros(N))
    simulator.AdvanceTo(t_end)
    return (
        hold.get_output_port().Eval(hold.GetMyContextFromRoot(context)),
        system.get_output_port().Eval(system.GetMyContextFromRoot(context)),
    )


@pytest.mark.parametrize("t_end", [0.0055, 0.0203, 0.0999])
def test_torque_delay_is_exactly_one_sample(t_end):
    commanded, applied = _actuator_output(ActuatorModel(N, T, delay=True), t_end)
    t_k = np.floor(t_end / T + 1e-9) * T
    np.testing.assert_allclose(commanded, t_k, atol=1e-12)  # the hold: t_k
    np.testing.assert_allclose(applied, t_k - T, atol=1e-12)  # one sample late
    _, on_time = _actuator_output(ActuatorModel(N, T, delay=False), t_end)
    np.testing.assert_allclose(on_time, t_k, atol=1e-12)


def test_observer_aligned_with_the_torque_delay_integrates_the_applied_torque():
    # Free motion, exact model, late actuators and no noise: the residual
    # is the observer's error on the torque it integrates, none once it
    # takes the previous sample's (as small as with no delay at all).
    base = SAMPLED + ["simulator.duration=0.2"]
    maxima = {}
    for name, extra in (
        ("none", []),
        ("late", ["sensing.torque_delay=true"]),
        ("aligned", ["sensing.torque_delay=true", "observer.torque_delay=true"]),
    ):
        result = simulate(apply_overrides(load_scenario("no_relaxation"), base + extra))
        assert result.logs["contact_force"].max() == 0.0
        maxima[name] = np.abs(result.logs["residual"]).max()
    assert maxima["none"] < 0.01
    assert maxima["aligned"] < 0.01
    assert maxima["late"] > 10 * maxima["aligned"]


def test_torque_noise_has_the_seeded_statistics():
    sigma = np.array([0.5, 0.5, 0.3, 0.3, 0.3, 0.1, 0.1])
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.full(N, 10.0)))
    system = builder.AddSystem(ActuatorModel(N, T, torque_noise=sigma, seed=5))
    builder.Connect(source.get_output_port(), system.get_input_port())
    logger = LogVectorOutput(system.get_output_port(), builder, T)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(3.0)
    noise = logger.FindLog(simulator.get_context()).data().T[1:] - 10.0
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * sigma / np.sqrt(len(noise)))
    np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.06)


# ------------------------------------------------------------ friction


def test_friction_torque_is_the_viscous_and_smoothed_coulomb_law():
    viscous, coulomb, eps = np.array(JUBIEN_VISCOUS), np.array(JUBIEN_COULOMB), 0.01
    friction = JointFriction(viscous, coulomb, eps)
    v = np.array([-2.0, -0.005, 0.0, 0.003, 0.1, 1.0, 5.0])
    context = friction.CreateDefaultContext()
    friction.get_input_port().FixValue(context, np.r_[np.zeros(N), v])
    tau = friction.get_output_port().Eval(context)
    expected = -(viscous * v + coulomb * np.tanh(v / eps))
    np.testing.assert_allclose(tau, expected, rtol=1e-14)
    # It dissipates; far from v = 0 it is the Coulomb law itself.
    assert np.all(tau * v <= 0)
    fast = np.abs(v) > 10 * eps
    np.testing.assert_allclose(
        tau[fast], -(viscous * v + coulomb * np.sign(v))[fast], rtol=1e-6
    )


def test_plant_friction_is_jubiens_times_the_seeded_error():
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        ["model_error.friction=true", "model_error.friction_error=0.2"],
    )
    _, parts = build_diagram(scenario)
    factors = parts.friction.viscous / np.array(JUBIEN_VISCOUS)
    np.testing.assert_allclose(
        parts.friction.coulomb / np.array(JUBIEN_COULOMB), factors, rtol=1e-12
    )
    assert np.all(np.abs(factors - 1) <= 0.2) and np.ptp(factors) > 0
    # The observer's model is the unscaled one.
    viscous, coulomb = friction_coefficients(scenario.model_error, with_error=False)
    np.testing.assert_array_equal(viscous, JUBIEN_VISCOUS)
    np.testing.assert_array_equal(coulomb, JUBIEN_COULOMB)


def test_observer_friction_model_enters_f():
    plant = make_arm_plant()
    viscous, coulomb = np.array(JUBIEN_VISCOUS), np.array(JUBIEN_COULOMB)
    friction = JointFriction(viscous, coulomb)
    with_model = MomentumObserver(plant, 100.0, friction=friction.torque)
    without = MomentumObserver(plant, 100.0)
    x = np.r_[np.linspace(-1, 1, N), np.linspace(-0.8, 0.9, N)]
    derivatives = []
    for observer in (with_model, without):
        context = observer.CreateDefaultContext()
        observer.GetInputPort("state").FixValue(context, x)
        observer.GetInputPort("actuation").FixValue(context, np.ones(N))
        derivatives.append(
            observer.EvalTimeDerivatives(context).get_vector().CopyToVector()
        )
    # dz/dt = tau + C^T qd - g - f + r: the friction's force adds to it.
    np.testing.assert_allclose(
        derivatives[0] - derivatives[1], friction.torque(x[N:]), rtol=1e-12
    )


@pytest.mark.parametrize("backend", ["compiled", "drake"])
def test_inertial_torque_is_the_plants_M_qdd_with_no_collision(backend):
    # The plant's own forward dynamics give qdd for the torque: M qdd is
    # then what accelerates it, tau - C qd - g - f.
    plant = make_arm_plant()
    friction = JointFriction(np.array(JUBIEN_VISCOUS), np.array(JUBIEN_COULOMB))
    rng = np.random.default_rng(8)
    for model_friction in (None, friction.torque):
        observer = MomentumObserver(
            plant, 100.0, backend=backend, period=1e-3, friction=model_friction
        )
        context = observer.CreateDefaultContext()
        plant_context = plant.CreateDefaultContext()
        for _ in range(3):
            q, v, tau = rng.uniform(-1.5, 1.5, (3, N))
            observer.GetInputPort("state").FixValue(context, np.r_[q, v])
            observer.GetInputPort("actuation").FixValue(context, tau)
            plant.SetPositionsAndVelocities(plant_context, np.r_[q, v])
            applied = tau if model_friction is None else tau + model_friction(v)
            plant.get_actuation_input_port().FixValue(plant_context, applied)
            qdd = plant.EvalTimeDerivatives(plant_context).get_vector()
            M = plant.CalcMassMatrix(plant_context)
            np.testing.assert_allclose(
                observer.GetOutputPort("inertial_torque").Eval(context),
                M @ qdd.CopyToVector()[N:],
                rtol=1e-9,
                atol=1e-9,
            )


def _late_velocity_scene(r_low: float, momentum_option: str):
    """Free motion, exact model, a differentiated velocity (200 Hz, K_I 200).

    No other error: the residual is the late velocity's momentum error
    alone. ``momentum_option``: the supervisor's override for it.
    """
    return apply_overrides(
        load_scenario("no_relaxation"),
        SAMPLED
        + [
            "obstacle.enabled=false",
            f"observer.K_I={[200.0] * N}",
            "sensing.velocity=differentiated",
            "sensing.velocity_cutoff=200",
            "supervisor.threshold=dynamic",
            "supervisor.react=false",
            f"supervisor.r_low={[r_low] * N}",
            momentum_option,
        ],
    )


def test_momentum_lag_term_predicts_the_residual_of_a_late_velocity():
    # The residual is the late velocity's momentum error alone, and the
    # term (gain 1) is its prediction from the torque.
    small = 1e-3
    scene = _late_velocity_scene(
        small, f"supervisor.threshold_momentum_lag_gain={[1.0] * N}"
    )
    logs = simulate(scene).logs
    r, term = np.abs(logs["residual"]), logs["threshold"] - small
    # The error is real (over 1 Nm on joint 1), the prediction follows it to
    # within 0.1 Nm at every sample, and its peaks are 0.95-1.25 times the
    # error's (joint 1's within 1 %); what it leaves is mostly the error of
    # C^T qd at the late velocity, which r_low keeps.
    assert r[:, 0].max() > 1.0
    assert np.all(r - term < 0.1)
    # Sample by sample on joint 1 and the wrist, where little else is left
    # (a prediction one sample early or late is off by up to 0.09 Nm).
    np.testing.assert_allclose(term[:, [0, 4, 5, 6]], r[:, [0, 4, 5, 6]], atol=0.01)
    assert term[:, 0].max() == pytest.approx(r[:, 0].max(), rel=0.01)
    assert np.all(term.max(0) >= 0.95 * r.max(0))
    assert np.all(term.max(0) <= 1.25 * r.max(0) + 0.02)
    # With the velocity measured exactly, nothing is predicted.
    exact = simulate(apply_overrides(scene, ["sensing.velocity='true'"])).logs[
        "threshold"
    ]
    np.testing.assert_allclose(exact, small, atol=1e-12)
    # The term replays the measurement at its own rate: another is refused.
    with pytest.raises(ScenarioError, match="'supervisor.period'"):
        apply_overrides(scene, ["supervisor.period=2e-3"])


def test_momentum_lag_compensation_cancels_the_residual_of_a_late_velocity():
    # The scene above, the prediction subtracted from the residual that the
    # supervisor compares instead of added to its threshold.
    r_low = 0.5
    scene = _late_velocity_scene(r_low, "supervisor.momentum_lag_compensation=true")
    logs = simulate(scene).logs
    r, compared = logs["residual"], logs["detection_residual"]
    # The observer's residual is the late velocity's error (over 1 Nm on
    # joint 1); what the supervisor compares has it cancelled, to 0.01 Nm
    # on joint 1 and the wrist at every sample. Joints 2-4 keep a little
    # more, the error of C^T qd at the late velocity (as above), less than
    # their residual and 0.15 Nm.
    assert np.abs(r[:, 0]).max() > 1.0
    assert np.abs(compared[:, [0, 4, 5, 6]]).max() < 0.01
    assert np.all(np.abs(compared).max(0) < np.abs(r).max(0))
    assert np.abs(compared).max() < 0.15
    # The threshold does not grow (no gains), and the supervisor's CD is
    # that of the compensated residual.
    np.testing.assert_allclose(logs["threshold"], r_low, atol=1e-12)
    np.testing.assert_allclose(
        logs["collision_index"], np.abs(compared).max(axis=1) / r_low, rtol=1e-12
    )
    # Cancelled and covered at once is refused, as are another period, a
    # velocity with no lag to cancel, and the estimator on thresholds made
    # for the compensated residual.
    for gain in ("threshold_momentum_lag_gain", "threshold_lag_gain"):
        with pytest.raises(
            ScenarioError, match="'supervisor.momentum_lag_compensation'"
        ):
            apply_overrides(scene, [f"supervisor.{gain}={[1] * N}"])
    with pytest.raises(ScenarioError, match="'supervisor.period'"):
        apply_overrides(scene, ["supervisor.period=2e-3"])
    with pytest.raises(ScenarioError, match="needs sensing.velocity = differ"):
        apply_overrides(scene, ["sensing.velocity='true'"])
    with pytest.raises(ScenarioError, match="'estimator.dynamic_threshold'"):
        apply_overrides(scene, ["estimator.dynamic_threshold=true"])


def test_quantized_velocitys_noise_in_the_residual_scales_with_K_I_M():
    # Exact model, quantized positions differentiated, nothing else: the
    # residual's fast part is K_I M times the velocity's noise, so it halves
    # with K_I and is largest where M_ii is (the shoulder).
    base = apply_overrides(
        load_scenario("no_relaxation"),
        SAMPLED
        + [
            "obstacle.enabled=false",
            "sensing.velocity=differentiated",
            "sensing.velocity_cutoff=200",
            "sensing.encoder_resolution=2.4e-6",
            "supervisor.react=false",
        ],
    )
    noise = {}
    for K_I in (100.0, 200.0):
        residual = simulate(apply_overrides(base, [f"observer.K_I={[K_I] * N}"])).logs[
            "residual"
        ]
        # What a 21-sample moving average does not follow.
        smooth = np.array(
            [np.convolve(residual[:, j], np.ones(21) / 21, "same") for j in range(N)]
        ).T
        noise[K_I] = (residual - smooth)[20:-20].std(axis=0)
    np.testing.assert_allclose(noise[100.0] / noise[200.0], 0.5, rtol=0.05)
    assert np.argmax(noise[200.0]) in (0, 1)
    assert noise[200.0][:2].min() > 3 * noise[200.0][4:].max()


# ------------------------------------------------------------ model error


def test_payload_adds_m_g_times_its_lever_arm_to_the_gravity_torque():
    mass, d = 2.5, 0.12
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        [f"model_error.payload_mass={mass}", f"model_error.payload_com=[{d}, 0, 0.03]"],
    )
    _, parts = build_diagram(scenario)
    plant, arm_plant = parts.plant, parts.arm_plant
    # At q = 0 the arm stands straight up and every frame is the world's: the
    # payload hangs d along x beside the vertical line of joints 2, 4 and 6:
    # gravity's extra torque about a joint of axis a is a . (d x_W x (-m g
    # z_W)) = m g d (a . y_W), i.e. -m g d, +m g d, -m g d for their axes
    # -y, +y, -y; joints 1, 3, 5 and 7 turn about the vertical and feel none.
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, parts.arm_instance, np.zeros(N))
    arm_context = arm_plant.CreateDefaultContext()
    g_scene = plant.CalcGravityGeneralizedForces(context)
    g_model = arm_plant.CalcGravityGeneralizedForces(arm_context)
    m_g_d = mass * 9.81 * d
    np.testing.assert_allclose(
        g_scene - g_model, [0, -m_g_d, 0, m_g_d, 0, -m_g_d, 0], atol=1e-9
    )
    # The robot's model knows nothing of it.
    assert not arm_plant.HasBodyNamed("payload")


def test_inertia_errors_go_into_the_robots_model_seeded():
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        [
            "model_error.inertia=0.1",
            "model_error.reflected_inertia=0.05",
            "model_error.seed=4",
        ],
    )
    truth = make_arm_plant(scenario.robot)
    model = make_arm_plant(*robot_model(scenario))
    ctx_t, ctx_m = truth.CreateDefaultContext(), model.CreateDefaultContext()
    mass_factors = error_factors(4, 0, 0.1, 7)
    inertia_factors = error_factors(4, 1, 0.1, 7)
    for i, name in enumerate(LINK_NAMES):
        I_t = truth.GetBodyByName(name).CalcSpatialInertiaInBodyFrame(ctx_t)
        I_m = model.GetBodyByName(name).CalcSpatialInertiaInBodyFrame(ctx_m)
        assert I_m.get_mass() == pytest.approx(mass_factors[i] * I_t.get_mass())
        np.testing.assert_allclose(I_m.get_com(), I_t.get_com(), atol=1e-12)
        # About the centre of mass, the rotational inertia scales by its factor.
        central_t = I_t.Shift(I_t.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        central_m = I_m.Shift(I_m.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(
            central_m, inertia_factors[i] * central_t, rtol=1e-9, atol=1e-12
        )
    assert np.all(np.abs(mass_factors - 1) <= 0.1) and np.ptp(mass_factors) > 0
    reflected = [
        model.get_joint_actuator(i).default_rotor_inertia()
        for i in model.GetJointActuatorIndices()
    ]
    np.testing.assert_allclose(
        reflected,
        np.array(scenario.robot.reflected_inertia) * error_factors(4, 2, 0.05, 7),
    )
    # The simulated plant keeps the true masses.
    _, parts = build_diagram(scenario)
    ctx_p = parts.plant.CreateDefaultContext()
    for name in LINK_NAMES:
        body = parts.plant.GetBodyByName(name)
        assert body.CalcSpatialInertiaInBodyFrame(ctx_p).get_mass() == pytest.approx(
            truth.GetBodyByName(name).CalcSpatialInertiaInBodyFrame(ctx_t).get_mass()
        )


# ------------------------------------------------------------ thresholds


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"momentum_lag_gain": [-1.0] * N}, "momentum_lag_gain must be >= 0"),
        ({"momentum_lag_gain": [1.0] * 3}, "momentum_lag_gain has 3 values"),
        ({"velocity_cutoff": 0.0}, "velocity_cutoff must be > 0"),
        ({"velocity_cutoff": float("nan")}, "velocity_cutoff must be > 0"),
        ({"residual_cutoff": 0.0}, "residual_cutoff must be > 0"),
        ({"residual_cutoff": float("inf")}, "residual_cutoff must be > 0"),
        (
            {"momentum_lag_compensation": 1},
            "momentum_lag_compensation must be True or False",
        ),
        (
            {"momentum_lag_compensation": True, "momentum_lag_gain": [1.0] * N},
            "momentum_lag_compensation and momentum_lag_gain > 0",
        ),
        (
            {
                "momentum_lag_compensation": True,
                "lag_gain": [0.1] * N,
                "velocity_cutoff": 200.0,
            },
            "momentum_lag_compensation and lag_gain > 0",
        ),
        (
            {"momentum_lag_compensation": True},
            "momentum_lag_compensation needs the differentiated",
        ),
    ],
)
def test_dynamic_threshold_refuses_bad_momentum_terms_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DynamicThreshold(np.ones(N), np.zeros(N), np.zeros(N), 100.0, T, **kwargs)


def test_dynamic_threshold_is_r_low_plus_the_filtered_bound():
    r_low = np.array([2, 2, 1, 1, 1, 0.4, 0.4])
    k_v, k_tau, K_I = np.full(N, 0.5), np.full(N, 0.1), 100.0
    system = DynamicThreshold(r_low, k_v, k_tau, K_I, T)
    builder = DiagramBuilder()
    qd = np.linspace(-2, 2, N)
    tau = np.linspace(30, -10, N)
    state = builder.AddSystem(ConstantVectorSource(np.r_[np.zeros(N), qd]))
    torque = builder.AddSystem(ConstantVectorSource(tau))
    builder.AddSystem(system)
    builder.Connect(state.get_output_port(), system.GetInputPort("state"))
    builder.Connect(torque.get_output_port(), system.GetInputPort("actuation"))
    simulator = Simulator(builder.Build())
    bound = k_v * np.abs(qd) + k_tau * np.abs(tau)
    for k in (0, 1, 5, 40):
        simulator.AdvanceTo(k * T + T / 2)
        out = system.get_output_port().Eval(
            system.GetMyContextFromRoot(simulator.get_context())
        )
        # Updates at t = 0, T, ..., kT: k + 1 steps of the exact filter.
        expected = r_low + (1 - np.exp(-K_I * T * (k + 1))) * bound
        np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_residual_low_pass_is_the_exact_first_order_filter_of_both():
    # Constant inputs: the bound b = k_v |qd| and a residual r0. The growth
    # before the low-pass is y_k = (1 - mu^k) b (k updates of F, mu =
    # e^{-K_I T}), and the low-pass of pole lam = e^{-2 pi f_c T} gives
    # D_k = (1 - lam) sum_j lam^(k-j) y_j and S_k = (1 - lam^(k+1)) r0.
    r_low, k_v, K_I, cutoff = np.full(N, 0.3), np.full(N, 0.5), 200.0, 100.0
    system = DynamicThreshold(r_low, k_v, np.zeros(N), K_I, T, residual_cutoff=cutoff)
    # The residual's two ports with the option only.
    plain = DynamicThreshold(r_low, k_v, np.zeros(N), K_I, T)
    assert not plain.shapes_residual and system.shapes_residual
    assert (plain.num_input_ports(), plain.num_output_ports()) == (3, 1)
    assert (system.num_input_ports(), system.num_output_ports()) == (4, 2)
    steps = 80
    qd = np.linspace(-2, 2, N)
    r0 = np.linspace(3, -1, N)
    thresholds, compared = _block_samples(
        system, np.tile(qd, (steps, 1)), residuals=np.tile(r0, (steps, 1))
    )
    mu, lam = np.exp(-K_I * T), np.exp(-2 * np.pi * cutoff * T)
    b = k_v * np.abs(qd)
    for k in (0, 1, 7, 79):
        # sum_j lam^(k-j) (1 - mu^j) for j = 0..k, in closed form.
        total = (1 - lam ** (k + 1)) / (1 - lam) - (lam ** (k + 1) - mu ** (k + 1)) / (
            lam - mu
        )
        np.testing.assert_allclose(
            thresholds[k], r_low + (1 - lam) * total * b, rtol=1e-10
        )
        np.testing.assert_allclose(compared[k], (1 - lam ** (k + 1)) * r0, rtol=1e-10)
    # Unit gain: at rest the threshold tends to r_low + b, the residual to r0.
    np.testing.assert_allclose(thresholds[-1], r_low + b, rtol=1e-6)
    np.testing.assert_allclose(compared[-1], r0, rtol=1e-6)


def test_low_passed_residual_stays_within_the_low_passed_bound():
    # A model error |Delta_k| <= b_k through the observer's sampled filter,
    # r_{k+1} = mu r_k + (1 - mu) Delta_k (eq. (8) discretized), low-passed
    # as the block does: it stays within the low-passed bound, and equals it
    # when Delta = b throughout (the two filters aligned to the sample).
    K_I, cutoff = np.linspace(100.0, 400.0, N), 80.0
    k_v = np.full(N, 0.7)
    system = DynamicThreshold(
        np.full(N, 1e-3), k_v, np.zeros(N), K_I, T, residual_cutoff=cutoff
    )
    rng = np.random.default_rng(3)
    steps = 300
    velocities = np.cumsum(rng.normal(0, 0.05, (steps, N)), axis=0)
    bound = k_v * np.abs(velocities)
    mu = np.exp(-K_I * T)
    for share in (np.ones((steps, N)), rng.uniform(-1, 1, (steps, N))):
        residuals = np.zeros((steps, N))
        for k in range(steps - 1):
            residuals[k + 1] = mu * residuals[k] + (1 - mu) * share[k] * bound[k]
        thresholds, compared = _block_samples(system, velocities, residuals=residuals)
        growth = thresholds - 1e-3
        assert np.all(np.abs(compared) <= growth + 1e-12)
        if np.all(share == 1):
            np.testing.assert_allclose(compared, growth, rtol=1e-9, atol=1e-12)
        else:
            assert np.abs(compared).max() < 0.8 * growth.max()


def test_supervisor_reads_the_dynamic_threshold_and_may_only_detect():
    fixed = CollisionSupervisor(SupervisorConfig())
    assert fixed.num_input_ports() == 1  # the paper's ports, unchanged
    config = SupervisorConfig(threshold="dynamic", react=False)
    supervisor = CollisionSupervisor(config)
    assert supervisor.GetInputPort("threshold").size() == N
    context = supervisor.CreateDefaultContext()
    r = np.array([3.0, 0, 0, 0, 0, 0, 0])  # 1.5 r_low on joint 1
    supervisor.GetInputPort("residual").FixValue(context, r)
    supervisor.GetInputPort("threshold").FixValue(context, np.full(N, 4.0))
    cd = supervisor.GetOutputPort("collision_index").Eval(context)[0]
    assert cd == pytest.approx(0.75)
    supervisor.GetInputPort("threshold").FixValue(context, np.full(N, 2.5))
    simulator = Simulator(supervisor, context)
    simulator.AdvanceTo(0.0025)
    context = simulator.get_context()
    assert supervisor.mode(context) == Mode.REACTING  # recorded: 3 > 2.5
    assert [t.to_mode for t in supervisor.transitions(context)] == [Mode.REACTING]
    assert supervisor.GetOutputPort("mode").Eval(context)[0] == 0.0  # no reaction


def test_the_estimator_can_read_the_supervisors_dynamic_threshold():
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        [
            "supervisor.threshold=dynamic",
            "supervisor.threshold_velocity_gain=[2, 2, 1, 1, 1, 0.5, 0.5]",
            "estimator.dynamic_threshold=true",
            "simulator.duration=0.3",
        ],
    )
    diagram, parts = build_diagram(scenario)
    simulator = Simulator(diagram)
    set_initial_state(diagram, parts, simulator.get_mutable_context(), scenario)
    simulator.AdvanceTo(0.3)  # moving: the threshold is above r_low
    context = simulator.get_context()
    supervisor_threshold = parts.supervisor.get_threshold_input_port().Eval(
        parts.supervisor.GetMyContextFromRoot(context)
    )
    estimator_threshold = parts.estimator.get_threshold_input_port().Eval(
        parts.estimator.GetMyContextFromRoot(context)
    )
    assert np.all(supervisor_threshold > np.asarray(scenario.supervisor.r_low))
    assert np.array_equal(estimator_threshold, supervisor_threshold)


# ------------------------------------------------------------ the scenario


def test_every_option_is_off_by_default():
    diagram, parts = build_diagram(load_scenario("no_relaxation"))
    names = {
        diagram.GetSubsystemByName(s.get_name()).get_name()
        for s in diagram.GetSystems()
    }
    for block in (
        "joint_sensing",
        "actuator_model",
        "joint_friction",
        "dynamic_threshold",
    ):
        assert block not in names
    assert parts.sensing is parts.actuator is parts.friction is parts.threshold is None
    assert not parts.arm_plant.HasModelInstanceNamed("payload")
    assert not parts.plant.HasModelInstanceNamed("payload")


@pytest.mark.parametrize(
    "override, field",
    [
        ("sensing.velocity=differentiated", "sensing.velocity"),
        ("sensing.velocity_noise=0.01", "sensing.velocity_noise"),
        ("sensing.torque_delay=true", "sensing.torque_delay"),
        ("observer.torque_delay=true", "observer.torque_delay"),
        ("sensing.velocity=numeric", "sensing.velocity"),
        ("sensing.seed=-1", "sensing.seed"),
        ("sensing.seed=0.5", "sensing.seed"),
        ("model_error.inertia=-0.1", "model_error.inertia"),
        ("model_error.payload_com=[0, 0]", "model_error.payload_com"),
        ("supervisor.threshold=adaptive", "supervisor.threshold"),
        ("supervisor.threshold_torque_gain=[1,1]", "supervisor.threshold_torque_gain"),
        # The estimator's dynamic thresholds are the supervisor's: fixed here.
        ("estimator.dynamic_threshold=true", "estimator.dynamic_threshold"),
        # The residual's options are the dynamic threshold's: fixed here.
        (
            "supervisor.momentum_lag_compensation=true",
            "supervisor.momentum_lag_compensation",
        ),
        ("supervisor.residual_cutoff=100", "supervisor.residual_cutoff"),
        ("supervisor.residual_cutoff=0", "supervisor.residual_cutoff"),
    ],
)
def test_bad_fields_are_refused_by_name(override, field):
    with pytest.raises(ScenarioError, match=f"'{field}'"):
        apply_overrides(load_scenario("no_relaxation"), [override])


def test_same_seed_same_logs_other_seed_other_logs():
    base = apply_overrides(
        load_scenario("no_relaxation"),
        SAMPLED
        + [
            "simulator.duration=0.05",
            "sensing.velocity=differentiated",
            "sensing.encoder_resolution=2.4e-6",
            "sensing.torque_noise=[0.2,0.2,0.1,0.1,0.1,0.05,0.05]",
            "sensing.torque_delay=true",
        ],
    )
    first, second = simulate(base), simulate(base)
    other = simulate(dc.replace(base, sensing=dc.replace(base.sensing, seed=1)))
    for key in ("q", "v", "residual", "tau_applied", "v_measured"):
        np.testing.assert_array_equal(first.logs[key], second.logs[key])
    assert not np.array_equal(first.logs["tau_applied"], other.logs["tau_applied"])
    # The controller and the observer read the measured state: the
    # measured positions are whole quanta, and the commanded torque differs
    # from the applied one by the delay and the noise.
    counts = first.logs["q_measured"] / 2.4e-6
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.max(np.abs(first.logs["tau_applied"] - first.logs["tau"])) > 0
    assert isinstance(Scenario().model_error, ModelErrorConfig)


def test_dynamic_threshold_acceleration_term_uses_the_velocity_difference():
    r_low, k_a, K_I = np.full(N, 0.5), np.linspace(0.1, 0.7, N), 100.0
    system = DynamicThreshold(
        r_low, np.zeros(N), np.zeros(N), K_I, T, acceleration_gain=k_a
    )
    builder = DiagramBuilder()
    qdd = np.linspace(-3, 3, N)
    # qd(t) = qdd t: the backward difference of the velocity samples is qdd
    # from the second sample on (the default history is at rest: the first
    # sample's difference is qd(0) / T = 0 too).
    velocity = PiecewisePolynomial.FirstOrderHold(
        [0.0, 1.0], np.column_stack([np.zeros(2 * N), np.r_[np.zeros(N), qdd]])
    )
    state = builder.AddSystem(TrajectorySource(velocity))
    torque = builder.AddSystem(ConstantVectorSource(np.zeros(N)))
    builder.AddSystem(system)
    builder.Connect(state.get_output_port(), system.GetInputPort("state"))
    builder.Connect(torque.get_output_port(), system.GetInputPort("actuation"))
    simulator = Simulator(builder.Build())
    k = 30
    simulator.AdvanceTo(k * T + T / 2)
    out = system.get_output_port().Eval(
        system.GetMyContextFromRoot(simulator.get_context())
    )
    # Updates at 0 (difference 0), then T..kT (difference qdd): k steps.
    decay = np.exp(-K_I * T)
    expected = r_low + decay * 0 + (1 - decay**k) * k_a * np.abs(qdd)
    np.testing.assert_allclose(out, expected, rtol=1e-9)


def _block_samples(system, velocities, inertial_torques=None, residuals=None):
    """The block's outputs at each sample, then the update, as in the loop.

    Returns the thresholds and, for a block that shapes the residual (fed
    ``residuals``, zeros if None), its detection residuals (else None).
    """
    context = system.CreateDefaultContext()
    system.GetInputPort("actuation").FixValue(context, np.zeros(N))
    zeros = np.zeros((len(velocities), N))
    inertial_torques = zeros if inertial_torques is None else inertial_torques
    residuals = zeros if residuals is None else residuals
    thresholds, detection = [], []
    for v, u, r in zip(velocities, inertial_torques, residuals, strict=True):
        system.GetInputPort("inertial_torque").FixValue(context, u)
        system.GetInputPort("state").FixValue(context, np.r_[np.zeros(N), v])
        thresholds.append(system.GetOutputPort("threshold").Eval(context).copy())
        if system.shapes_residual:
            system.GetInputPort("residual").FixValue(context, r)
            detection.append(
                system.GetOutputPort("detection_residual").Eval(context).copy()
            )
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.get_mutable_discrete_state().SetFrom(update)
    return np.array(thresholds), (np.array(detection) if detection else None)


def _threshold_samples(system, velocities, inertial_torques=None):
    """The threshold output at each sample (see :func:`_block_samples`)."""
    return _block_samples(system, velocities, inertial_torques)[0]


def test_dynamic_threshold_lag_term_ignores_a_steady_acceleration_not_a_switch():
    r_low, k_l, K_I = np.full(N, 0.5), np.linspace(0.05, 0.8, N), 100.0
    system = DynamicThreshold(r_low, np.zeros(N), np.zeros(N), K_I, T, lag_gain=k_l)
    qdd = np.linspace(-3, 3, N)
    steps = 60
    # From rest, qdd for 40 samples, then -qdd.
    accelerations = [qdd if k < 40 else -qdd for k in range(1, steps)]
    velocities = np.cumsum([np.zeros(N)] + [a * T for a in accelerations], axis=0)
    out = _threshold_samples(system, velocities)
    decay = np.exp(-K_I * T)
    # F[qdd] before sample k (k >= 1) is (1 - decay^(k-1)) qdd: the term is
    # k_l decay^(k-1) |qdd| while the acceleration holds...
    for k in (1, 5, 39):
        np.testing.assert_allclose(
            out[k], r_low + k_l * decay ** (k - 1) * np.abs(qdd), rtol=1e-9
        )
    # ...and nearly 2 k_l |qdd| when it switches sign.
    switch = 1 - decay**39
    np.testing.assert_allclose(
        out[40], r_low + k_l * (1 + switch) * np.abs(qdd), rtol=1e-9
    )


def test_coulomb_turn_bounds_the_friction_models_error_for_any_smaller_error():
    from lwr_safety.systems.dynamic_threshold import coulomb_turn

    rng = np.random.default_rng(3)
    speed = rng.uniform(-0.05, 0.05, 2000)
    bound = rng.uniform(0, 0.02, 2000)
    error = bound * rng.uniform(-1, 1, 2000)
    turn = coulomb_turn(speed, bound, 0.01)
    change = np.abs(np.tanh((speed + error) / 0.01) - np.tanh(speed / 0.01))
    assert np.all(change <= turn + 1e-15)
    # Reached at the ends of the interval, at most 2, nothing far from 0.
    np.testing.assert_allclose(coulomb_turn(0.0, 1.0, 0.01), np.tanh(100.0))
    assert coulomb_turn(-0.005, 0.02, 0.01) > 1.0
    assert coulomb_turn(1.0, 0.01, 0.01) < 1e-12


def test_dynamic_threshold_reversal_term_is_filtered_where_the_velocity_turns():
    from lwr_safety.systems.dynamic_threshold import coulomb_turn

    r_low, K_I, v_eps = np.full(N, 0.5), 100.0, 0.01
    coulomb, lag, error = np.linspace(0.2, 1.5, N) * 8, 1.3e-3, 2.4e-3
    system = DynamicThreshold(
        r_low,
        np.zeros(N),
        np.zeros(N),
        K_I,
        T,
        reversal_gain=coulomb,
        reversal_velocity=v_eps,
        velocity_lag=lag,
        velocity_error=error,
    )
    qdd = 5.0
    # 40 samples at -0.05 rad/s (the first, from the default rest, is a
    # jump), then a steady acceleration through 0 at sample 50.
    velocities = [np.full(N, -0.05)] * 40 + [
        np.full(N, -0.05 + qdd * T * k) for k in range(1, 25)
    ]
    out = _threshold_samples(system, velocities)
    decay, y, previous = np.exp(-K_I * T), np.zeros(N), np.zeros(N)
    for k, v in enumerate(velocities):
        np.testing.assert_allclose(out[k], r_low + y, rtol=1e-12, atol=1e-15)
        a = (v - previous) / T
        y = decay * y + (1 - decay) * coulomb * coulomb_turn(
            v, lag * np.abs(a) + error, v_eps
        )
        previous = v
    # Far from the reversal the term is small; the filtered term peaks once
    # |qd| has grown past v_eps again, a few samples after qd crosses 0.
    peak = int(np.argmax(out[30:, -1])) + 30
    assert 50 < peak <= 54
    assert out[peak, -1] - r_low[-1] > 20 * (out[40, -1] - r_low[-1])


def test_the_diagrams_dynamic_threshold_has_the_scenarios_gains_and_bounds():
    from lwr_safety.campaigns.detection import (
        RECOMMENDED_IDENTIFIED,
        real_robot_conditions,
    )

    scene = real_robot_conditions(
        load_scenario("no_relaxation"), 2, thresholds=RECOMMENDED_IDENTIFIED
    )
    diagram, parts = build_diagram(scene)
    sup = scene.supervisor
    expected = DynamicThreshold(
        sup.r_low,
        sup.threshold_velocity_gain,
        sup.threshold_torque_gain,
        # Half the gain on the shoulder's two joints.
        [200.0, 200.0, 400.0, 400.0, 400.0, 400.0, 400.0],
        1e-3,
        acceleration_gain=sup.threshold_acceleration_gain,
        reversal_gain=RECOMMENDED_IDENTIFIED["threshold_reversal_gain"],
        reversal_velocity=0.01,
        # The differentiated velocity at 1 kHz through 200 Hz: half a period
        # and the low-pass's time constant late, off by an encoder step (2^14
        # counts a motor turn through the 160:1 gear) over the period.
        velocity_lag=0.5e-3 + 1 / (2 * np.pi * 200.0),
        velocity_error=2 * np.pi / (2**14 * 160) / 1e-3,
        velocity_cutoff=200.0,
        # The late velocity's momentum error cancelled, the residual
        # low-passed at 100 Hz.
        momentum_lag_compensation=True,
        residual_cutoff=100.0,
    )
    rng = np.random.default_rng(5)
    velocities = np.cumsum(rng.normal(0, 0.004, (40, N)), axis=0)
    torques = rng.normal(0, 20.0, (40, N))
    residuals = rng.normal(0, 2.0, (40, N))
    ours = _block_samples(parts.threshold, velocities, torques, residuals)
    theirs = _block_samples(expected, velocities, torques, residuals)
    for got, want in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12)
    # The block reads the observer's inertial torque and residual; the
    # supervisor compares the block's detection residual, the controller
    # and the estimator keep the observer's.
    context = diagram.CreateDefaultContext()
    observer_context = parts.observer.GetMyContextFromRoot(context)
    threshold_context = parts.threshold.GetMyContextFromRoot(context)
    for name in ("inertial_torque", "residual"):
        np.testing.assert_array_equal(
            parts.threshold.GetInputPort(name).Eval(threshold_context),
            parts.observer.GetOutputPort(name).Eval(observer_context),
        )
    residual_source = {
        system.get_name(): diagram.connection_map()[
            (system, system.GetInputPort("residual").get_index())
        ][0].get_name()
        for system in (parts.supervisor, parts.controller, parts.estimator)
    }
    assert residual_source == {
        parts.supervisor.get_name(): "dynamic_threshold",
        parts.controller.get_name(): "observer",
        parts.estimator.get_name(): "observer",
    }


def test_lag_gains_are_the_late_velocitys_bounds():
    from lwr_safety.campaigns.detection import (
        dynamic_gains,
        largest_joint_inertias,
        velocity_lag,
    )
    from lwr_safety.scenario import JUBIEN_COULOMB, REFLECTED_INERTIA

    lag = 0.5e-3 + 1 / (2 * np.pi * 200.0)
    assert velocity_lag(1e-3, 200.0) == pytest.approx(lag)
    plain = dynamic_gains(0.02, K_I=200.0)
    gains = dynamic_gains(0.02, K_I=200.0, lag_terms=True)
    assert "threshold_momentum_lag_gain" not in plain
    np.testing.assert_allclose(
        plain["threshold_acceleration_gain"],
        (0.02 + 200.0 * lag) * np.asarray(REFLECTED_INERTIA),
    )
    np.testing.assert_allclose(
        gains["threshold_acceleration_gain"], 0.02 * np.asarray(REFLECTED_INERTIA)
    )
    # The Coulomb friction of any arm whose friction is off by up to 10 %
    # (the default spread), or by what is given.
    np.testing.assert_allclose(
        gains["threshold_reversal_gain"], 1.1 * np.asarray(JUBIEN_COULOMB)
    )
    narrow = dynamic_gains(0.02, lag_terms=True, friction_spread=0.05)
    np.testing.assert_allclose(
        narrow["threshold_reversal_gain"], 1.05 * np.asarray(JUBIEN_COULOMB)
    )
    # The momentum's error as predicted, with no margin of its own; or
    # cancelled in the residual instead, the same gains otherwise.
    assert gains["threshold_momentum_lag_gain"] == [1.0] * N
    cancelled = dynamic_gains(0.02, lag_terms=True, momentum_lag_compensation=True)
    assert cancelled.pop("momentum_lag_compensation") is True
    assert "threshold_momentum_lag_gain" not in cancelled
    assert cancelled == {
        k: v for k, v in gains.items() if k != "threshold_momentum_lag_gain"
    }
    with pytest.raises(ValueError, match="needs lag_terms=True"):
        dynamic_gains(0.02, momentum_lag_compensation=True)
    largest = np.asarray(largest_joint_inertias())
    # The largest M_ii bounds the mass matrix's diagonal over the joint ranges
    # (sampled: within 2 %), and is at least the rotor's own inertia.
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    low, high = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for _ in range(200):
        plant.SetPositions(context, rng.uniform(low, high))
        assert np.all(np.diag(plant.CalcMassMatrix(context)) <= 1.02 * largest)
    assert np.all(largest > np.asarray(REFLECTED_INERTIA))


# ------------------------------------------------------------ the campaign


def test_detection_outcome_scores_alarms_contacts_and_delays():
    from lwr_safety.campaigns.detection import detection_outcome

    time = np.arange(0, 0.2, T)
    force = np.zeros_like(time)
    cd = np.full_like(time, 0.5)
    cd[20:23] = 1.5  # a false alarm at 20 ms, no contact yet
    force[100:130] = np.linspace(1, 30, 30)  # contact from 100 ms, 30 N peak
    cd[104:140] = 2.0  # detected 4 ms after the first contact
    outcome = detection_outcome(time, force, cd)
    assert outcome["false_alarm"] and outcome["false_alarms"] == 1
    assert outcome["peak_force"] == pytest.approx(30.0)
    assert outcome["detected"] and outcome["delay"] == pytest.approx(4e-3)
    assert outcome["force_at_detection"] == pytest.approx(5.0)  # 1 + 4 N
    assert outcome["first_contact"] == pytest.approx(0.1)
    assert outcome["motion_time"] == pytest.approx(0.1)
    assert outcome["ratio_free"] == 1.5 and outcome["ratio_contact"] == 2.0
    # A contact below 10 N is not one to detect; no contact, no delay.
    weak = detection_outcome(time, np.minimum(force, 9.0), cd)
    assert not weak["detected"] and weak["delay"] is None
    free = detection_outcome(time, np.zeros_like(time), np.full_like(time, 0.9))
    assert not free["false_alarm"] and free["peak_force"] == 0.0
    assert free["first_contact"] is None and free["ratio_contact"] == 0.0


def test_the_ideal_delay_is_the_exact_contact_torques_crossing():
    """A contact torque ramping at 1 Nm/ms on joint 2 from 100 ms crosses a
    dynamic threshold of 2.5 Nm at its third sample (3 Nm): 2 ms after the
    first contact; through a fixed r_low of 4.2 Nm (no threshold logged),
    at 4 ms. The residual, lagging behind, detects at 9 ms."""
    from types import SimpleNamespace

    from lwr_safety.campaigns.detection import score_run

    time = np.arange(0, 0.2, T)
    n = len(time)
    force = np.zeros(n)
    force[100:140] = 10.0 * np.arange(1, 41)  # 10 N at the first contact sample
    tau = np.zeros((n, 7))
    tau[100:140, 1] = np.arange(1, 41)  # 1 Nm per ms
    cd = np.full(n, 0.2)
    cd[109:150] = 1.5
    logs = {
        "time": time,
        "contact_force": force,
        "collision_index": cd,
        "residual": np.zeros((n, 7)),
        "tau_contact": tau,
        "threshold": np.full((n, 7), 2.5),
        "v": np.zeros((n, 7)),
    }
    scenario = SimpleNamespace(supervisor=SimpleNamespace(r_low=[4.2] * 7))
    metrics = {"saturated_fraction": 0.0, "peak_position_error": 0.0}
    result = SimpleNamespace(logs=logs, scenario=scenario, metrics=metrics)
    row = score_run(result)
    assert row["delay"] == pytest.approx(9e-3)
    assert row["ideal_delay"] == pytest.approx(2e-3)
    del logs["threshold"]
    assert score_run(result)["ideal_delay"] == pytest.approx(4e-3)


def test_the_summary_counts_alarms_detections_and_both_delays():
    from lwr_safety.campaigns.detection import summarize

    def row(kind, peak, detected, delay, ideal, alarm=False, saturated=0.0):
        paper = {
            f"paper_{k}": v
            for k, v in (
                ("false_alarm", True),
                ("false_alarms", 1),
                ("detected", detected),
                ("delay", 0.0 if detected else None),
                ("force_at_detection", 1.0 if detected else None),
            )
        }
        return {
            "kind": kind,
            "peak_force": peak,
            "detected": detected,
            "delay": delay,
            "ideal_delay": ideal,
            "force_at_detection": 50.0 if detected else None,
            "false_alarm": alarm,
            "false_alarms": int(alarm),
            "motion_time": 0.5,
            "saturated_fraction": saturated,
            **paper,
        }

    rows = [
        row("free", 0.0, False, None, None),
        row("free", 0.0, False, None, None, alarm=True, saturated=0.1),
        row("collision", 100.0, True, 0.012, 0.003),
        row("collision", 60.0, True, 0.020, 0.005),
        row("collision", 15.0, False, None, 0.004),  # under 20 N: not counted
        # A row kept from a table written before ideal_delay.
        {**row("collision", 80.0, True, 0.010, None), "ideal_delay": None},
    ]
    summary = summarize(rows)
    ours = summary["campaign"]
    assert ours["free_runs_with_false_alarm"] == 1
    assert ours["false_alarms_per_hour"] == pytest.approx(1 / (6 * 0.5 / 3600))
    assert ours["impacts_at_least_20N"] == 3 and ours["detected_at_least_20N"] == 3
    assert ours["median_delay"] == pytest.approx(0.012)
    assert ours["median_ideal_delay"] == pytest.approx(0.004)  # of 3 and 5 ms
    assert not ours["targets_met"]["median_delay_at_most_5ms"]
    assert "median_ideal_delay" not in summary["paper"]
    unsaturated = summary["campaign_unsaturated"]
    assert unsaturated["free_runs"] == 1
    assert unsaturated["free_runs_with_false_alarm"] == 0


def test_free_maxima_read_the_compared_residual_and_the_observers():
    # Synthetic logs over 4 free samples: the excess that r_low must cover is
    # that of the residual the supervisor compared (the shaped one) less
    # the threshold's growth; the plain maximum is the observer's residual,
    # which a fixed r_low would compare.
    from lwr_safety.campaigns.detection import _joint_maxima

    r_low = np.full(N, 0.5)
    residual = np.zeros((4, N))
    residual[:, 0] = [0.1, -3.0, 0.2, 0.0]  # the observer's, with a lag error
    compared = np.zeros((4, N))
    compared[:, 0] = [0.1, -0.9, 0.6, 0.0]  # the error cancelled
    threshold = np.tile(r_low, (4, 1))
    threshold[:, 0] += [0.0, 0.4, 0.1, 0.0]  # growth 0.4 at sample 1
    logs = {
        "residual": residual,
        "detection_residual": compared,
        "threshold": threshold,
    }
    free = np.ones(4, dtype=bool)
    row = _joint_maxima(logs, free, r_low)
    # max(|compared| - growth) = max(0.1, 0.5, 0.5, 0) on joint 1.
    assert row["free_excess_1"] == pytest.approx(0.5)
    assert row["free_residual_1"] == pytest.approx(3.0)
    # Without a shaped residual both read the observer's.
    del logs["detection_residual"]
    row = _joint_maxima(logs, free, r_low)
    assert row["free_excess_1"] == pytest.approx(2.6)
    assert row["free_residual_1"] == pytest.approx(3.0)
    # Only the free part counts.
    row = _joint_maxima(logs, np.array([True, False, True, True]), r_low)
    assert row["free_residual_1"] == pytest.approx(0.2)


def test_propose_r_low_is_the_largest_free_residual_times_the_margin():
    from lwr_safety.campaigns.detection import propose_r_low

    rows = [
        {"kind": "free", **{f"free_excess_{j}": 0.1 * j for j in range(1, 8)}},
        {"kind": "free", **{f"free_excess_{j}": 0.2 for j in range(1, 8)}},
        {"kind": "collision", **{f"free_excess_{j}": 9.0 for j in range(1, 8)}},
        {"kind": "free", "error": "failed"},
    ]
    proposed = propose_r_low(rows, margin=2.0)
    expected = [2 * max(0.1 * j, 0.2) for j in range(1, 8)]
    np.testing.assert_allclose(proposed, expected, atol=0.01 + 1e-12)
    assert all(p >= e - 1e-12 for p, e in zip(proposed, expected, strict=True))
    with pytest.raises(ValueError, match="no free-motion run"):
        propose_r_low(rows[2:])


@pytest.mark.slow
def test_tiny_campaign_writes_the_documented_columns(tmp_path, dask_client):
    # On the session's cluster (a new local one would cost more than the
    # two runs); the engine's local cluster is tested with the studies.
    import csv

    from lwr_safety.campaigns.detection import (
        COLUMNS,
        detection_campaign,
        read_campaign_csv,
        summarize,
    )

    summary = detection_campaign(
        2, 3, tmp_path / "c", progress=False, client=dask_client
    )
    with (tmp_path / "c" / "campaign.csv").open() as f:
        rows = list(csv.DictReader(f))
    # Read back typed, the rows give the same summary.
    typed = read_campaign_csv(tmp_path / "c" / "campaign.csv")
    again = summarize(typed)
    assert again["paper"] == summary["paper"] and again["free_runs"] == 1
    assert list(rows[0]) == COLUMNS
    free, collision = rows
    assert (free["kind"], collision["kind"]) == ("free", "collision")
    # No sphere in the free run: no force, nothing detected, no delay.
    assert float(free["peak_force"]) == 0.0
    assert free["detected"] == "false" and free["delay"] == ""
    assert free["first_contact"] == "" and free["sphere_link"] == ""
    # The collision run touched its sphere; a detection has a delay >= 0.
    assert float(collision["peak_force"]) > 0 and collision["first_contact"] != ""
    if collision["detected"] == "true":
        assert float(collision["delay"]) >= 0
    else:
        assert collision["delay"] == ""
    # Each row's scenario is saved beside it, and reloads.
    free_scene = load_scenario(str(tmp_path / "c" / "scenarios" / "run_0000.yaml"))
    hit_scene = load_scenario(str(tmp_path / "c" / "scenarios" / "run_0001.yaml"))
    assert not free_scene.obstacle.enabled and hit_scene.obstacle.enabled
    assert not hit_scene.supervisor.react and hit_scene.model_error.friction
    assert summary["free_runs"] == 1 and summary["collision_runs"] == 1
    # The summary names the thresholds the runs used, and no overrides.
    used = summary["campaign"]["thresholds"]
    assert used["r_low"] == hit_scene.supervisor.r_low
    assert used["threshold"] == hit_scene.supervisor.threshold == "dynamic"
    assert summary["overrides"] == []
    assert (tmp_path / "c" / "roc.png").stat().st_size > 0


def test_campaign_overrides_apply_to_every_run_after_the_conditions(tmp_path):
    from lwr_safety.campaigns.detection import detection_run, make_tasks

    plain = make_tasks(1, 4)[0]
    assert "overrides" not in plain  # no overrides: the key has no such entry
    gain = "observer.K_I=[200, 200, 200, 200, 200, 200, 200]"
    (task,) = make_tasks(1, 4, overrides=[gain])
    assert task["overrides"] == [gain] and task["seed"] == plain["seed"]
    rows = [detection_run(t) for t in (plain, task)]
    scenes = []
    for k, row in enumerate(rows):
        (tmp_path / f"{k}.yaml").write_text(row["scenario_yaml"])
        scenes.append(load_scenario(str(tmp_path / f"{k}.yaml")))
    assert scenes[0].observer.K_I == [100.0] * N
    assert scenes[1].observer.K_I == [200.0] * N
    # The rest is the same run under the same conditions...
    assert scenes[1].sensing == scenes[0].sensing
    assert scenes[1].robot.q0 == scenes[0].robot.q0
    # ...whose residual the gain changes: the free-motion maxima differ.
    maxima = [[row[f"free_residual_{j}"] for j in range(1, N + 1)] for row in rows]
    assert maxima[0] != maxima[1]


def test_identified_robot_leaves_a_smaller_free_motion_residual(tmp_path):
    from lwr_safety.campaigns.detection import (
        RECOMMENDED_IDENTIFIED,
        detection_run,
        make_tasks,
    )

    (plain,) = make_tasks(1, 4, collision_fraction=0.0)
    # The observer's gain as in the plain run: the model's effect alone.
    thresholds = {k: v for k, v in RECOMMENDED_IDENTIFIED.items() if k != "K_I"}
    known = dict(plain, conditions={"identified": True, "thresholds": thresholds})
    rows = [detection_run(t) for t in (plain, known)]
    (tmp_path / "known.yaml").write_text(rows[1]["scenario_yaml"])
    scene = load_scenario(str(tmp_path / "known.yaml"))
    assert scene.model_error.identified and scene.observer.torque_delay
    maxima = np.array(
        [[row[f"free_residual_{j}"] for j in range(1, N + 1)] for row in rows]
    )
    # Same motion, same errors drawn; identified and aligned, the largest
    # free-motion residual is less than half the erroneous model's.
    assert maxima[1].max() < 0.5 * maxima[0].max(), maxima


@pytest.mark.parametrize(
    "args, message",
    [
        (["--runs", "0", "--seed", "1"], "--runs: must be a whole number >= 1"),
        (["--runs", "2", "--seed", "-1"], "--seed: must be a whole number >= 0"),
        (
            ["--runs", "2", "--seed", "1", "--collision-fraction", "2"],
            "collision_fraction must be in [0, 1]",
        ),
        (["--runs", "2", "--seed", "1", "--model-error", "x"], "--model-error"),
        (["--runs", "2", "--seed", "1", "--set", "observer.K_I=x"], "observer.K_I"),
        (["--runs", "2", "--seed", "1", "--set", "observer.gain=1"], "observer.gain"),
    ],
)
def test_campaign_command_refuses_bad_arguments_in_one_line(
    args, message, tmp_path, capsys
):
    from lwr_safety.cli import main

    argv = ["campaign", "detection", *args, "--out", str(tmp_path / "c")]
    try:
        status = main(argv)
    except SystemExit as e:  # argparse's own refusals
        status = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and message in err[-1]
    assert not (tmp_path / "c").exists()
