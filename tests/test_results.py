"""SimulationResult.load: never unpickles; each bad file gives one clear error."""

import json

import numpy as np
import pytest

from lwr_safety.results import ResultFileError, SimulationResult
from lwr_safety.scenario import Scenario


def _saved(tmp_path, **kwargs):
    n = 4
    logs = {"time": np.linspace(0.0, 0.003, n), "q": np.ones((n, 7))}
    result = SimulationResult(
        scenario=Scenario(name="run"),
        logs=logs,
        transitions=[{"time": 0.001, "from": "NOMINAL", "to": "REACTING"}],
        metrics={"peak_contact_force": 3.0},
        stats={"steps": 4},
        **kwargs,
    )
    return result, result.save(tmp_path / "run")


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
