"""The supervisor alone: fixed residual inputs, discrete updates, outputs."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety.modes import Mode
from lwr_safety.scenario import SupervisorConfig
from lwr_safety.systems.collision_supervisor import (
    CollisionSupervisor,
    collision_index,
    residual_max,
)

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
