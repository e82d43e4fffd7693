"""The compiled and the drake backends of the observer and the controller agree.

The drake backend is Drake's own queries through pydrake (the reference);
the compiled one is lwr_safety.dynamics.ArmDynamics and its torque laws.
"""

import dataclasses as dc

import numpy as np
import pytest
from helpers import ACROBOT, BRANCHED_TREE, TEST_ROBOT, drake_plant
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteSpring
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from lwr_safety import apply_overrides, dynamics, load_scenario, simulate
from lwr_safety.diagram import build_diagram
from lwr_safety.kinematics import task_pose
from lwr_safety.modes import Mode
from lwr_safety.plant import make_arm_plant
from lwr_safety.scenario import ControllerConfig, RobotConfig
from lwr_safety.simulation import _logs, set_initial_state
from lwr_safety.systems import MomentumObserver, TaskSpaceController

pytestmark = pytest.mark.integration

REFLECTED_INERTIA = [3.18, 3.28, 2.01, 1.92, 0.776, 0.391, 0.399]
REFLECTED = f"robot.reflected_inertia={REFLECTED_INERTIA}"
PAPER_SCENARIOS = ("no_relaxation", "orientation_relaxation", "task_abort")
BACKENDS = ("compiled", "drake")


def _rel(a, b):
    """|a - b| / |b|, over the entries that are not NaN in both (NaN-free
    elsewhere: a NaN in one only is infinitely wrong)."""
    a, b = np.asarray(a), np.asarray(b)
    both = np.isnan(a) & np.isnan(b)
    if np.any(np.isnan(a) != np.isnan(b)):
        return np.inf
    a, b = a[~both], b[~both]
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


OBSERVER_PLANTS = {
    "lwr": make_arm_plant,
    "lwr_reflected": lambda: make_arm_plant(
        RobotConfig(reflected_inertia=REFLECTED_INERTIA)
    ),
    "acrobot": lambda: drake_plant(ACROBOT),
    "three_link_prismatic": lambda: drake_plant(TEST_ROBOT),
    "branched_tree": lambda: drake_plant(BRANCHED_TREE),
}


@pytest.mark.parametrize("name", OBSERVER_PLANTS)
def test_observer_backends_agree(name):
    plant = OBSERVER_PLANTS[name]()
    n = plant.num_velocities()
    observers = {b: MomentumObserver(plant, 50.0, backend=b) for b in BACKENDS}
    assert {b: o.backend for b, o in observers.items()} == {b: b for b in BACKENDS}
    contexts = {b: o.CreateDefaultContext() for b, o in observers.items()}
    rng = np.random.default_rng(5)
    for _ in range(10):
        x = np.r_[rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)]
        tau, z = rng.uniform(-5, 5, n), rng.uniform(-2, 2, n)
        values = {}
        for b, observer in observers.items():
            context = contexts[b]
            observer.get_state_input_port().FixValue(context, x)
            observer.get_actuation_input_port().FixValue(context, tau)
            context.SetContinuousState(z)
            values[b] = (
                observer.get_residual_output_port().Eval(context),
                observer.EvalTimeDerivatives(context).CopyToVector(),
            )
        for compiled, drake in zip(values["compiled"], values["drake"], strict=True):
            assert _rel(compiled, drake) < 1e-10


def test_observer_default_backend():
    assert MomentumObserver(make_arm_plant(), 100.0).backend == "compiled"
    # A force element the compiled model does not have: Drake's queries.
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ACROBOT))
    plant.AddForceElement(
        RevoluteSpring(plant.GetJointByName("elbow"), nominal_angle=0.2, stiffness=3.0)
    )
    plant.Finalize()
    assert MomentumObserver(plant, 100.0).backend == "drake"
    with pytest.raises(ValueError, match="other force element"):
        MomentumObserver(plant, 100.0, backend="compiled")
    with pytest.raises(ValueError, match="'compiled', 'drake' or None, not 'cuda'"):
        MomentumObserver(plant, 100.0, backend="cuda")


def test_missing_kernel_falls_back_to_drake_with_a_warning(monkeypatch):
    monkeypatch.setattr(dynamics, "_kernels", None)
    monkeypatch.setattr(dynamics, "_KERNELS_IMPORT_ERROR", "No module named x")
    plant = make_arm_plant()
    with pytest.warns(RuntimeWarning, match="kernel is missing.*No module named x"):
        observer = MomentumObserver(plant, 100.0)
    assert observer.backend == "drake"
    with pytest.warns(RuntimeWarning, match="TaskSpaceController uses Drake"):
        controller = TaskSpaceController(plant, ControllerConfig())
    assert controller.backend == "drake"
    with pytest.raises(ImportError, match="No module named x"):
        TaskSpaceController(plant, ControllerConfig(), backend="compiled")


OUTPUTS = ("actuation", "actuation_unsaturated", "x", "task_error", "task_error_rate")


def _controller_outputs(controller, context, x, inputs, mode):
    controller.GetInputPort("state").FixValue(context, x)
    for name, value in inputs.items():
        controller.GetInputPort(name).FixValue(context, value)
    controller.GetInputPort("mode").FixValue(context, [float(mode)])
    return {name: controller.GetOutputPort(name).Eval(context) for name in OUTPUTS}


def _compare_controllers(states, modes, config=None, robot=None, rtol=1e-10):
    plant = make_arm_plant(robot)
    config = ControllerConfig() if config is None else config
    controllers = {b: TaskSpaceController(plant, config, backend=b) for b in BACKENDS}
    contexts = {b: c.CreateDefaultContext() for b, c in controllers.items()}
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(9)
    for q, v in states:
        plant.SetPositions(context, q)
        x_task = task_pose(plant, context)
        inputs = {
            "x_desired": x_task + rng.uniform(-0.05, 0.05, 6),
            "xdot_desired": rng.uniform(-0.3, 0.3, 6),
            "xddot_desired": rng.uniform(-1, 1, 6),
            "residual": rng.uniform(-10, 10, 7),
        }
        for mode in modes:
            out = {
                b: _controller_outputs(c, contexts[b], np.r_[q, v], inputs, mode)
                for b, c in controllers.items()
            }
            for name in OUTPUTS:
                assert _rel(out["compiled"][name], out["drake"][name]) < rtol, (
                    mode,
                    name,
                )


def _regular_states(count, seed):
    rng = np.random.default_rng(seed)
    q0 = np.array(RobotConfig().q0)
    return [
        (q0 + rng.uniform(-0.7, 0.7, 7), rng.uniform(-1.5, 1.5, 7))
        for _ in range(count)
    ]


@pytest.mark.parametrize("reflected", [False, True], ids=["rigid", "reflected"])
def test_controller_backends_agree_in_every_mode(reflected):
    robot = RobotConfig(reflected_inertia=REFLECTED_INERTIA) if reflected else None
    _compare_controllers(_regular_states(8, seed=1), list(Mode), robot=robot)


def test_controller_backends_agree_when_damped_and_unsaturated():
    # Damping that changes singular values, and no clipping.
    config = dc.replace(ControllerConfig(), singularity_damping=0.05, saturate=False)
    _compare_controllers(_regular_states(4, seed=2), list(Mode), config=config)


def test_controller_backends_agree_near_the_rpy_singularity():
    # |cos(pitch)| below 0.02 (Drake's angle-rate routines) but above the
    # gimbal-lock tolerance; then at the singularity itself (NaN rates).
    v = np.full(7, 0.1)
    states = []
    for offset in (0.015, -0.012, 0.0):
        q = np.array([0.0, 0.5, 0.0, -1.0, 0.0, np.pi / 2 - 1.5 + offset, 0.0])
        states.append((q, v))
    _compare_controllers(states[:2], list(Mode))
    _compare_controllers(states[2:], [Mode.RELAXED, Mode.ABORTED, Mode.REFLEX])


def _metrics_close(a, b, rtol, path="metrics"):
    """Every number in the (nested) metrics a equals b's to rtol."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            _metrics_close(a[key], b[key], rtol, f"{path}.{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _metrics_close(x, y, rtol, f"{path}[{i}]")
    elif isinstance(a, float | np.floating) and not np.isnan(b):
        assert abs(a - b) <= rtol * max(abs(b), 1e-12), (path, a, b)
    elif isinstance(a, np.ndarray):
        np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-12, err_msg=path)
    else:
        assert a == b or (a != a and b != b), (path, a, b)


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_paper_scenarios_same_metrics_on_both_backends(name, paper_results):
    # The compiled run is the session's run of the shipped scenario, whose
    # default backend ("auto") must then be the compiled one.
    compiled = paper_results[name]
    assert compiled.scenario == load_scenario(name)
    _, parts = build_diagram(compiled.scenario)
    assert parts.observer.backend == parts.controller.backend == "compiled"
    drake = apply_overrides(load_scenario(name), ["simulator.backend=drake"])
    results = {"compiled": compiled, "drake": simulate(drake)}
    _metrics_close(
        results["compiled"].metrics.as_dict(),
        results["drake"].metrics.as_dict(),
        rtol=1e-4,
    )
    modes = [
        [(t.from_mode, t.to_mode) for t in r.transitions] for r in results.values()
    ]
    assert modes[0] == modes[1]


def _fixed_step_run(scenario, step):
    diagram, parts = build_diagram(scenario)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_state(diagram, parts, context, scenario)
    # runge_kutta2 has no error estimate: it takes fixed steps of max_step.
    ResetIntegratorFromFlags(simulator, "runge_kutta2", step)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.simulator.duration)
    supervisor_context = parts.supervisor.GetMyContextFromRoot(context)
    return _logs(parts, context), parts.supervisor.transitions(supervisor_context)


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_fixed_step_runs_agree_to_rounding(name):
    # Through the first impact (at about 0.4 s) and the reaction, with the
    # reflected inertias (without them the reaction is too stiff for an
    # explicit fixed step).
    overrides = ["simulator.duration=0.48", REFLECTED]
    runs = {}
    for b in BACKENDS:
        scenario = apply_overrides(
            load_scenario(name), [*overrides, f"simulator.backend={b}"]
        )
        runs[b] = _fixed_step_run(scenario, 2e-4)
    (logs_c, transitions_c), (logs_d, transitions_d) = runs["compiled"], runs["drake"]
    assert [(t.to_mode, t.time) for t in transitions_c] == [
        (t.to_mode, t.time) for t in transitions_d
    ]
    assert len(transitions_c) >= 1 and logs_c["contact_force"].max() > 10
    for key, value in logs_d.items():
        scale = max(np.max(np.abs(value)), 1e-300)
        assert np.max(np.abs(logs_c[key] - value)) <= 1e-9 * scale, key
