"""SimulationResult: typed transitions and metrics on disk; load never unpickles,
and each bad file gives one clear error."""

import json
import warnings

import numpy as np
import pinocchio as pin
import pytest
from helpers import pinocchio_model

from lwr_safety import apply_overrides, load_scenario, simulate
from lwr_safety.metrics import Impact, Metrics
from lwr_safety.modes import Mode, Transition
from lwr_safety.plant import arm_model_path
from lwr_safety.results import ResultFileError, SimulationResult
from lwr_safety.scenario import Scenario

pytestmark = pytest.mark.unit

TRANSITIONS = [
    Transition(0.001, Mode.NOMINAL, Mode.REACTING, 3, -2.5, "CD > 1"),
    Transition(0.0125, Mode.REACTING, Mode.ABORTED, 0, 4.25, "r_CD > r_abort"),
]


def _saved(tmp_path, **kwargs):
    n = 4
    logs = {
        "time": np.linspace(0.0, 0.003, n),
        "q": np.ones((n, 7)),
        "gravity_torque": np.zeros((n, 7)),
    }
    result = SimulationResult(
        scenario=Scenario(name="run"),
        logs=logs,
        transitions=list(TRANSITIONS),
        metrics=Metrics.from_dict({"peak_contact_force": 3.0}),
        stats={"steps": 4},
        **kwargs,
    )
    return result, result.save(tmp_path / "run")


@pytest.fixture(scope="module")
def short_run():
    """task_abort for 0.3 s: it reacts to the first impact."""
    scenario = apply_overrides(load_scenario("task_abort"), ["simulator.duration=0.3"])
    return simulate(scenario)


def test_transitions_and_metrics_survive_save_and_load(tmp_path, short_run):
    assert short_run.transitions, "the premise: the run changed mode"
    assert all(isinstance(t, Transition) for t in short_run.transitions)
    folder = short_run.save(tmp_path / "run")
    loaded = SimulationResult.load(folder)
    assert loaded.transitions == short_run.transitions
    assert all(isinstance(t.to_mode, Mode) for t in loaded.transitions)
    # The file holds the JSON form: mode names and 1-based joints.
    payload = json.loads((folder / "result.json").read_text())
    first = payload["transitions"][0]
    assert first["to"] == short_run.transitions[0].to_mode.name
    assert first["joint"] == short_run.transitions[0].joint + 1
    assert isinstance(loaded.metrics, Metrics)
    assert all(isinstance(i, Impact) for i in loaded.metrics.impacts)
    assert loaded.metrics.as_dict() == short_run.metrics.as_dict()
    assert payload["metrics"] == short_run.metrics.as_dict()
    # Read by key, the metrics are their JSON form.
    assert loaded.metrics["impacts"][0]["links"] == list(
        loaded.metrics.impacts[0].links
    )
    assert loaded.metrics["modes_visited"] == [
        m.name for m in loaded.metrics.modes_visited
    ]


def test_an_older_result_json_loads(tmp_path):
    """A result saved before a rename, without a newer metric, still loads:
    the old name under the new one (with a warning when read by it), the
    missing metric listed, other entries kept."""
    _, folder = _saved(tmp_path)
    path = folder / "result.json"
    payload = json.loads(path.read_text())
    payload["metrics"] = {
        "peak_orientation_error_deg": 181.0,
        "num_impacts": 0,
        "an_old_entry": "kept",
    }
    path.write_text(json.dumps(payload))
    metrics = SimulationResult.load(folder).metrics
    assert metrics.peak_orientation_error_rpy_norm_deg == 181.0
    with pytest.warns(DeprecationWarning, match="peak_orientation_geodesic_deg"):
        assert metrics["peak_orientation_error_deg"] == 181.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert metrics["num_impacts"] == 0
    assert "peak_contact_force" in metrics.missing
    assert "peak_contact_force" not in metrics
    assert metrics.as_dict() == {
        "num_impacts": 0,
        "peak_orientation_error_rpy_norm_deg": 181.0,
        "an_old_entry": "kept",
    }


def test_logged_gravity_torque_is_pinocchios(tmp_path, short_run):
    """g(q) of the logs against Pinocchio's, on the same URDF, at every
    sample; and the same from an older result that lacks the key."""
    model = pinocchio_model(arm_model_path())
    data = model.createData()
    q = short_run.logs["q"]
    expected = np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q])
    assert np.ptp(q, axis=0).max() > 0.1  # the arm moved: g(q) varied
    np.testing.assert_allclose(
        short_run.logs["gravity_torque"], expected, rtol=1e-9, atol=1e-9
    )
    # At rest at t = 0 the controller commands g(q) alone.
    np.testing.assert_allclose(short_run.logs["tau"][0], expected[0], atol=1e-6)
    folder = short_run.save(tmp_path / "run")
    logs = dict(np.load(folder / "logs.npz"))
    del logs["gravity_torque"]
    np.savez_compressed(folder / "logs.npz", **logs)
    loaded = SimulationResult.load(folder)
    np.testing.assert_allclose(
        loaded.logs["gravity_torque"], expected, rtol=1e-9, atol=1e-9
    )


def test_partial_result_round_trips(tmp_path):
    result, folder = _saved(tmp_path, partial=True, error="at t = 0.1234 s: x")
    payload = json.loads((folder / "result.json").read_text())
    assert payload["partial"] is True and payload["error"] == "at t = 0.1234 s: x"
    loaded = SimulationResult.load(folder)
    assert loaded.partial and loaded.error == result.error
    assert loaded.scenario == result.scenario
    np.testing.assert_array_equal(loaded.logs["q"], result.logs["q"])


def _damage(folder, name, data):
    path = folder / name
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)


BAD = [
    ("logs.npz", "truncate", ["logs.npz", "truncated or corrupt"]),
    ("logs.npz", "pickle", ["logs.npz", "Python objects"]),
    ("logs.npz", b"not a zip", ["logs.npz", "not a readable .npz"]),
    ("result.json", "{not json", ["result.json", "not valid JSON"]),
    ("result.json", "[1, 2]", ["result.json", "JSON object"]),
    ("result.json", '{"metrics": {}, "stats": {}}', ["result.json", "'transitions'"]),
    (
        "result.json",
        '{"metrics": [], "transitions": [], "stats": {}}',
        ["result.json", "'metrics' must be a JSON object"],
    ),
    ("scenario.yaml", "observer: {K_I: [1, 2]}\n", ["scenario.yaml", "observer.K_I"]),
    ("scenario.yaml", "robots: {}\n", ["scenario.yaml", "robots", "unknown"]),
    ("scenario.yaml", "a: [1,\n", ["scenario.yaml", "not valid YAML"]),
    (
        "result.json",
        '{"metrics": {}, "stats": {}, "transitions": [{"time": 0.1, "to": "X"}]}',
        ["result.json", "a transition must be an object with time"],
    ),
    (
        "result.json",
        '{"metrics": {}, "stats": {}, "transitions": [{"time": 0.1, "from": '
        '"NOMINAL", "to": "PANIC", "joint": 1, "value": 1.0, "cause": ""}]}',
        ["result.json", "bad transition", "NOMINAL, REACTING"],
    ),
]


@pytest.mark.parametrize("name, damage, words", BAD, ids=[b[2][1] for b in BAD])
def test_a_bad_file_is_one_error_naming_it(tmp_path, name, damage, words):
    _, folder = _saved(tmp_path)
    if damage == "truncate":
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])
    elif damage == "pickle":
        np.savez(folder / name, time=np.array([{"evil": 1}], dtype=object))
    else:
        _damage(folder, name, damage)
    with pytest.raises(ResultFileError) as info:
        SimulationResult.load(folder)
    message = str(info.value)
    assert "\n" not in message
    assert "allow_pickle" not in message
    for word in words:
        assert word in message, message


@pytest.mark.parametrize("name", ["logs.npz", "result.json", "scenario.yaml"])
def test_a_missing_file_is_named(tmp_path, name):
    _, folder = _saved(tmp_path)
    (folder / name).unlink()
    with pytest.raises(ResultFileError, match=f"{name}': not found"):
        SimulationResult.load(folder)


def test_a_missing_folder_is_named(tmp_path):
    with pytest.raises(ResultFileError, match="nowhere': not found"):
        SimulationResult.load(tmp_path / "nowhere")
