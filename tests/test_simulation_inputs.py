"""simulate and build_diagram: argument checks, set-up checks, failed runs."""

import json

import numpy as np
import pytest

from lwr_safety import apply_overrides, build_diagram, cli, load_scenario, simulate
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import ScenarioError
from lwr_safety.simulation import SimulationFailedError
from lwr_safety.systems.task_space_controller import TaskSpaceController

pytestmark = pytest.mark.integration

SHORT = "simulator.duration=0.03"


def short():
    return apply_overrides(load_scenario("no_relaxation"), [SHORT])


def test_simulate_takes_a_name_or_a_path(tmp_path):
    path = tmp_path / "short.yaml"
    path.write_text("name: short\nsimulator: {duration: 0.01}\n")
    result = simulate(path)
    assert result.scenario.name == "short"
    assert result.logs["time"][-1] == pytest.approx(0.01)
    assert not result.partial


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"scenario": 3}, ScenarioError, ["scenario must be a Scenario", "3", "int"]),
        ({"scenario": "no_such"}, ScenarioError, ["unknown scenario 'no_such'"]),
        ({"progress": "yes"}, TypeError, ["progress", "'yes'", "callable"]),
        ({"html_path": 5}, TypeError, ["html_path", "5"]),
        ({"meshcat": "viewer"}, TypeError, ["meshcat", "Meshcat"]),
    ],
)
def test_simulate_refuses_bad_arguments(kwargs, error, words):
    args = {"scenario": short(), **kwargs}
    with pytest.raises(error) as info:
        simulate(**args)
    for word in words:
        assert word in str(info.value)


def test_build_diagram_validates_the_scenario():
    s = short()
    s.robot.q0 = [0.0] * 8
    with pytest.raises(ScenarioError, match=r"robot\.q0.*7 values"):
        build_diagram(s)
    s = short()
    s.obstacle.contact_model = "soft"
    with pytest.raises(ScenarioError, match=r"obstacle\.contact_model.*'soft'"):
        build_diagram(s)
    with pytest.raises(TypeError, match="meshcat"):
        build_diagram(short(), meshcat=object())


def test_simulate_runs_a_checked_copy_and_leaves_the_scenario():
    s = short()
    s.observer.K_I = np.full(7, 100.0)
    s.trajectory.direction = (0.0, 1.0, 0.0)
    s.trajectory.rest_before = 0
    result = simulate(s)
    assert isinstance(s.observer.K_I, np.ndarray)
    assert s.trajectory.direction == (0.0, 1.0, 0.0)
    assert result.scenario.observer.K_I == [100.0] * 7
    assert result.scenario.trajectory.direction == [0.0, 1.0, 0.0]
    # The reference follows the direction it was given: +y, not x or z.
    step = result.logs["x_desired"][-1, :3] - result.logs["x_desired"][0, :3]
    assert step[1] > 1e-4 and abs(step[0]) < 1e-12 and abs(step[2]) < 1e-12


def test_a_line_out_of_reach_is_refused_before_the_run():
    s = apply_overrides(short(), ["trajectory.length=5"])
    with pytest.raises(ScenarioError, match=r"trajectory\.length.*beyond the arm's"):
        simulate(s)


def test_a_progress_callback_error_propagates_as_it_is():
    class StopError(Exception):
        pass

    def progress(t):
        if t > 0.01:
            raise StopError("enough")

    with pytest.raises(StopError, match="enough"):
        simulate(short(), progress=progress)


@pytest.fixture
def failing_controller(monkeypatch):
    """The controller raises, as at a singularity, from t = 0.0123456 s."""
    original = TaskSpaceController._calc_torque

    def calc(self, context, *args):
        if context.get_time() > 0.0123456:
            raise RuntimeError(
                f"TaskSpaceController: boom at t = {context.get_time()}\nmore"
            )
        return original(self, context, *args)

    monkeypatch.setattr(TaskSpaceController, "_calc_torque", calc)


def test_a_failed_run_keeps_its_partial_result(failing_controller, tmp_path):
    with pytest.raises(SimulationFailedError) as info:
        simulate(short())
    error = info.value
    assert isinstance(error, RuntimeError)
    assert 0.0123 <= error.time <= 0.0124 + 1e-3  # within one max step
    message = str(error)
    assert message.startswith(f"at t = {error.time:.4g} s (")
    assert "\n" not in message and "boom" in message
    partial = error.result
    assert partial.partial and partial.error == message
    assert partial.stats["time_reached"] == error.time
    assert 0.011 <= partial.logs["time"][-1] <= error.time
    assert np.isfinite(partial.logs["q"]).all()
    folder = partial.save(tmp_path / "partial")
    assert SimulationResult.load(folder).partial


def test_cli_saves_the_partial_result_of_a_failed_run(
    failing_controller, tmp_path, capsys
):
    out = tmp_path / "run"
    status = cli.main(["simulate", "no_relaxation", "--set", SHORT, "--out", str(out)])
    assert status == cli.EXIT_FAILURE
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("lwr-safety: error: simulation failed at t = 0.01")
    assert "partial result in" in err[-1] and "--debug" in err[-1]
    payload = json.loads((out / "result.json").read_text())
    assert payload["partial"] is True and "boom" in payload["error"]


def test_a_stretched_arm_is_named_as_the_likely_cause(monkeypatch):
    from lwr_safety import simulation

    logs = {"time": np.array([0.0]), "q": np.zeros((1, 7))}
    cause = simulation._likely_cause(None, logs, "orientation singularity")
    assert "stretched" in cause and "trajectory.length" in cause
    logs["q"][0, 3] = -1.5
    assert simulation._likely_cause(None, logs, "x") == "x"


def test_cli_interrupted_is_on_its_own_line(monkeypatch, capsys):
    from lwr_safety import simulation

    def interrupted(scenario, progress=None, **kwargs):
        bar = simulation.progress_printer(1.0)
        bar(0.5)
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation, "simulate", interrupted)
    status = cli.main(["simulate", "no_relaxation", "--out", "unused_out_dir"])
    assert status == 130
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == "lwr-safety: error: interrupted"
    assert "t =  0.500 / 1.000 s" in err.splitlines()[-2]


def test_a_sphere_touching_the_arm_at_the_start_is_refused():
    s = apply_overrides(short(), ["obstacle.position=[0, 0, 0.05]"])
    with pytest.raises(
        ScenarioError, match=r"obstacle\.position.*overlaps lwr_base_link at t = 0"
    ):
        simulate(s)


def test_effort_limits_below_gravity_warn():
    s = apply_overrides(short(), ["robot.effort_limits=" + str([1e-3] * 7)])
    with pytest.warns(RuntimeWarning, match=r"robot\.effort_limits.*joint 2"):
        simulate(s)
