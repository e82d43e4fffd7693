"""The supervisor alone: fixed residual inputs, discrete updates, outputs."""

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

from lwr_safety.modes import Mode, Transition
from lwr_safety.scenario import SupervisorConfig
from lwr_safety.systems.collision_supervisor import (
    CollisionSupervisor,
    collision_index,
    residual_max,
)

pytestmark = pytest.mark.unit

R_LOW = [2, 2, 1, 1, 1, 0.4, 0.4]


def _run(config, times, residuals, t_end):
    """Feeds a zero-order-hold residual profile; returns the supervisor log."""
    builder = DiagramBuilder()
    # A zero-order hold holds each sample until the next break: repeat the
    # last sample past the end so that it is held too.
    times = list(times) + [t_end + 1.0]
    residuals = list(residuals) + [residuals[-1]]
    traj = PiecewisePolynomial.ZeroOrderHold(times, np.asarray(residuals).T)
    source = builder.AddSystem(TrajectorySource(traj))
    sup = builder.AddSystem(CollisionSupervisor(config))
    builder.Connect(source.get_output_port(), sup.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(t_end)
    context = sup.GetMyContextFromRoot(simulator.get_context())
    return sup, context


def _r(joint, value):
    r = np.zeros(7)
    r[joint] = value
    return r


def test_detection_signals_match_eqs_23_25():
    r = np.array([1.0, -3.0, 0.5, 0.2, 0.0, -0.5, 0.1])
    cd, j = collision_index(r, np.array(R_LOW))
    assert cd == pytest.approx(1.5) and j == 1
    r_cd, j = residual_max(r)
    assert r_cd == 3.0 and j == 1
    r[5] = -0.9  # 0.9 / 0.4 = 2.25 beats 3 / 2
    cd, j = collision_index(r, np.array(R_LOW))
    assert cd == pytest.approx(2.25) and j == 5


def test_nominal_when_residual_below_every_threshold():
    config = SupervisorConfig(r_low=R_LOW, r_relax=3.0, r_abort=4.0)
    sup, ctx = _run(config, [0, 0.05, 0.1], [_r(0, 1.99), _r(5, -0.39), _r(5, 0)], 0.1)
    assert sup.mode(ctx) == Mode.NOMINAL
    assert sup.transitions(ctx) == []


def test_levels_up_then_back_down_with_record():
    config = SupervisorConfig(r_low=R_LOW, r_relax=3.0, r_abort=None)
    times = [0.0, 0.010, 0.020, 0.030, 0.040]
    res = [_r(0, 0), _r(3, 1.5), _r(1, -3.5), _r(1, 2.5), _r(1, 0.0)]
    sup, ctx = _run(config, times, res, 0.05)
    got = [(t.from_mode, t.to_mode, t.joint, t.cause) for t in sup.transitions(ctx)]
    assert got == [
        (Mode.NOMINAL, Mode.REACTING, 3, "CD > 1"),
        (Mode.REACTING, Mode.RELAXED, 1, "r_CD > r_relax"),
        (Mode.RELAXED, Mode.REACTING, 1, "r_CD <= r_relax"),
        (Mode.REACTING, Mode.NOMINAL, 0, "CD <= 1"),  # all zero: argmax 0
    ]
    times_seen = [t.time for t in sup.transitions(ctx)]
    np.testing.assert_allclose(times_seen, [0.010, 0.020, 0.030, 0.040], atol=1e-12)
    assert sup.transitions(ctx)[1].value == pytest.approx(-3.5)
    assert sup.mode(ctx) == Mode.NOMINAL


def test_abort_is_latched():
    config = SupervisorConfig(r_low=R_LOW, r_relax=3.0, r_abort=4.0)
    sup, ctx = _run(config, [0, 0.01, 0.02], [_r(0, 0), _r(0, 4.2), _r(0, 0)], 0.1)
    assert sup.mode(ctx) == Mode.ABORTED
    assert [t.to_mode for t in sup.transitions(ctx)] == [Mode.ABORTED]


def test_without_r_relax_large_residual_only_reacts():
    config = SupervisorConfig(r_low=R_LOW)
    sup, ctx = _run(config, [0, 0.01], [_r(0, 0), _r(0, 50.0)], 0.05)
    assert sup.mode(ctx) == Mode.REACTING


def test_hold_time_delays_the_return():
    config = SupervisorConfig(r_low=R_LOW, r_relax=3.0, hold_time=0.02)
    times = [0.0, 0.010, 0.015]
    sup, ctx = _run(config, times, [_r(0, 0), _r(0, 3.5), _r(0, 0.0)], 0.06)
    back = sup.transitions(ctx)[-1]
    assert back.to_mode == Mode.NOMINAL
    # Condition last held at t = 0.014 (the last update before 0.015).
    assert back.time == pytest.approx(0.034, abs=1e-9)


def test_reflex_strategy_latches_on_first_detection():
    config = SupervisorConfig(r_low=R_LOW, strategy="reflex")
    sup, ctx = _run(config, [0, 0.01, 0.02], [_r(0, 0), _r(6, 0.5), _r(6, 0)], 0.05)
    assert sup.mode(ctx) == Mode.REFLEX
    assert sup.transitions(ctx)[0].joint == 6


def test_period_is_configurable():
    config = SupervisorConfig(r_low=R_LOW, period=0.004)
    sup, ctx = _run(config, [0, 0.0101], [_r(0, 0), _r(0, 3.0)], 0.02)
    assert sup.transitions(ctx)[0].time == pytest.approx(0.012)


def test_outputs():
    config = SupervisorConfig(r_low=R_LOW)
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(_r(4, -2.5)))
    sup = builder.AddSystem(CollisionSupervisor(config))
    builder.Connect(source.get_output_port(), sup.get_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sctx = sup.GetMyContextFromRoot(ctx)
    assert sup.GetOutputPort("collision_index").Eval(sctx)[0] == pytest.approx(2.5)
    assert sup.GetOutputPort("residual_max").Eval(sctx)[0] == pytest.approx(2.5)
    assert sup.GetOutputPort("mode").Eval(sctx)[0] == Mode.NOMINAL


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="r_low"):
        CollisionSupervisor(SupervisorConfig(r_low=[1, 1]), num_joints=7)


def _drive(sup, context, steps, t_end):
    """Simulates ``context`` with the residual held at each (t, r) from t on."""
    sup.get_residual_input_port().FixValue(context, steps[0][1])
    simulator = Simulator(sup, context)
    for (t, r), (t_next, _) in zip(steps, [*steps[1:], (t_end, None)], strict=True):
        assert context.get_time() == t
        sup.get_residual_input_port().FixValue(context, r)
        simulator.AdvanceTo(t_next)


def _assert_record(got, expected):
    assert [dc.replace(t, time=0.0) for t in got] == [
        dc.replace(t, time=0.0) for t in expected
    ]
    np.testing.assert_allclose(
        [t.time for t in got], [t.time for t in expected], rtol=0, atol=1e-12
    )


# Updates every 1 ms; a residual set at t_k + 0.5 ms is first read at t_k+1.
_CONFIG = SupervisorConfig(
    r_low=R_LOW, r_relax=3.0, r_abort=4.0, hold_time=0.0015, period=0.001
)
_STEPS_A = [
    (0.0, _r(0, 0.0)),
    (0.0025, _r(2, -1.2)),  # CD = 1.2 / 1
    (0.0045, _r(1, 3.4)),  # r_CD = 3.4 > r_relax
    (0.0055, _r(1, 2.2)),  # r_CD <= r_relax, CD = 1.1: down after the hold
    (0.0075, _r(5, 0.5)),  # CD = 0.5 / 0.4: REACTING's condition holds
    (0.0095, _r(0, 0.0)),  # down after the hold
    (0.0115, _r(0, 4.5)),  # r_CD > r_abort
    (0.0125, _r(0, 0.0)),  # latched
]
# Each from the thresholds: a rise at the first update that sees the new
# residual, a fall at the first update 1.5 ms or more after the last one at
# which the mode's condition held (RELAXED at 5 ms, REACTING at 8 ms).
_EXPECTED_A = [
    Transition(0.003, Mode.NOMINAL, Mode.REACTING, 2, -1.2, "CD > 1"),
    Transition(0.005, Mode.REACTING, Mode.RELAXED, 1, 3.4, "r_CD > r_relax"),
    Transition(0.007, Mode.RELAXED, Mode.REACTING, 1, 2.2, "r_CD <= r_relax"),
    Transition(0.011, Mode.REACTING, Mode.NOMINAL, 0, 0.0, "CD <= 1"),
    Transition(0.012, Mode.NOMINAL, Mode.ABORTED, 0, 4.5, "r_CD > r_abort"),
]
_STEPS_B = [(0.0, _r(6, -0.6)), (0.0035, _r(0, 0.0))]
_EXPECTED_B = [
    Transition(0.0, Mode.NOMINAL, Mode.REACTING, 6, -0.6, "CD > 1"),
    Transition(0.005, Mode.REACTING, Mode.NOMINAL, 0, 0.0, "CD <= 1"),
]


def test_each_context_records_its_own_transitions():
    sup = CollisionSupervisor(_CONFIG)
    context_a, context_b = sup.CreateDefaultContext(), sup.CreateDefaultContext()
    assert sup.transitions(context_a) == []
    _drive(sup, context_a, _STEPS_A[:4], _STEPS_A[4][0])
    _drive(sup, context_b, _STEPS_B, 0.0065)
    _drive(sup, context_a, _STEPS_A[4:], 0.0145)
    _assert_record(sup.transitions(context_a), _EXPECTED_A)
    _assert_record(sup.transitions(context_b), _EXPECTED_B)
    assert sup.mode(context_a) == Mode.ABORTED
    assert sup.mode(context_b) == Mode.NOMINAL
    assert sup.transitions(sup.CreateDefaultContext()) == []


def test_a_cloned_context_continues_its_own_copy_of_the_record():
    sup = CollisionSupervisor(_CONFIG)
    context = sup.CreateDefaultContext()
    _drive(sup, context, _STEPS_A[:5], 0.0085)
    clone = context.Clone()
    _assert_record(sup.transitions(clone), _EXPECTED_A[:3])
    # The clone aborts at the next update; the original goes on as before.
    _drive(sup, clone, [(0.0085, _r(0, 4.5))], 0.0095)
    _drive(sup, context, [(0.0085, _STEPS_A[4][1]), *_STEPS_A[5:]], 0.0145)
    _assert_record(sup.transitions(context), _EXPECTED_A)
    aborted = Transition(0.009, Mode.REACTING, Mode.ABORTED, 0, 4.5, "r_CD > r_abort")
    _assert_record(sup.transitions(clone), [*_EXPECTED_A[:3], aborted])


def test_a_reset_context_starts_a_new_record():
    sup = CollisionSupervisor(_CONFIG)
    context = sup.CreateDefaultContext()
    _drive(sup, context, _STEPS_A, 0.0145)
    sup.SetDefaultContext(context)
    context.SetTime(0.0)
    assert sup.mode(context) == Mode.NOMINAL
    assert sup.transitions(context) == []
    _drive(sup, context, _STEPS_B, 0.0065)
    _assert_record(sup.transitions(context), _EXPECTED_B)


@pytest.mark.parametrize("t_cross", [0.0, 0.0105])
def test_the_logged_mode_lags_the_update_by_one_sample(t_cross):
    # Drake publishes at t_k (the loggers) before it updates at t_k: a log
    # at t_k holds the mode of the last update strictly before t_k. A
    # discrete block updated at t_k (here a ZeroOrderHold of the mode) reads
    # the mode chosen at t_k, the unrestricted update coming first.
    period = 0.001
    config = SupervisorConfig(r_low=R_LOW, period=period)
    builder = DiagramBuilder()
    # CD = 1.5 from t_cross on (0 before).
    if t_cross == 0.0:
        times, values = [0.0, 1.0], [_r(3, 1.5)] * 2
    else:
        times, values = [0.0, t_cross, 1.0], [_r(3, 0.0), _r(3, 1.5), _r(3, 1.5)]
    source = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, np.asarray(values).T))
    )
    sup = builder.AddSystem(CollisionSupervisor(config))
    hold = builder.AddSystem(ZeroOrderHold(period, 1))
    builder.Connect(source.get_output_port(), sup.get_residual_input_port())
    builder.Connect(sup.get_mode_output_port(), hold.get_input_port())
    mode_log = LogVectorOutput(sup.get_mode_output_port(), builder, period)
    hold_log = LogVectorOutput(hold.get_output_port(), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.015)
    context = simulator.get_context()
    # The first update at or after the crossing.
    t_update = np.ceil(t_cross / period - 1e-9) * period
    (transition,) = sup.transitions(sup.GetMyContextFromRoot(context))
    assert transition.time == pytest.approx(t_update, abs=1e-12)
    assert transition.to_mode == Mode.REACTING
    t = mode_log.FindLog(context).sample_times()
    expected = np.where(t > t_update + period / 2, float(Mode.REACTING), 0.0)
    np.testing.assert_array_equal(mode_log.FindLog(context).data()[0], expected)
    np.testing.assert_array_equal(hold_log.FindLog(context).data()[0], expected)


def test_port_getters():
    fixed = CollisionSupervisor(SupervisorConfig(r_low=R_LOW))
    for name in ("residual",):
        port = getattr(fixed, f"get_{name}_input_port")()
        assert port.get_name() == name and port.size() == len(R_LOW)
    for name in ("mode", "collision_index", "residual_max"):
        port = getattr(fixed, f"get_{name}_output_port")()
        assert port.get_name() == name and port.size() == 1
    with pytest.raises(RuntimeError, match="config.threshold == 'dynamic'"):
        fixed.get_threshold_input_port()
    dynamic = CollisionSupervisor(SupervisorConfig(r_low=R_LOW, threshold="dynamic"))
    assert dynamic.get_threshold_input_port().get_name() == "threshold"
