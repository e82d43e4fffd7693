"""SimulationResult: the logs, transitions and metrics of one run, on disk."""

import dataclasses as dc
import json
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from lwr_safety.scenario import Scenario, scenario_to_yaml

LOGS_FILE = "logs.npz"
SCENARIO_FILE = "scenario.yaml"
RESULT_FILE = "result.json"


@dc.dataclass
class SimulationResult:
    """What one simulation produced.

    Attributes:
        scenario: the scenario that was run.
        logs: evenly sampled arrays, shaped (N,) or (N, k); see the README
            for the keys and units (``time`` in s, ``q`` in rad, ``tau`` in
            Nm, ``contact_force`` in N, ``x`` in m and rad, ``mode`` codes...).
        transitions: the supervisor's mode changes, as dicts with ``time``
            (s), ``from``, ``to`` (mode names), ``joint`` (1-based), ``value``
            (Nm) and ``cause``.
        metrics: numbers computed from the logs (see
            :func:`lwr_safety.metrics.compute_metrics`).
        stats: how the run went: wall time (s), real-time factor, integrator
            steps and derivative evaluations.
    """

    scenario: Scenario
    logs: dict[str, np.ndarray]
    transitions: list[dict]
    metrics: dict
    stats: dict

    def save(self, path) -> Path:
        """Writes the result into the folder ``path`` (created if needed).

        The folder holds ``logs.npz`` (numpy arrays), ``result.json``
        (metrics, transitions, stats) and ``scenario.yaml`` (the scenario that
        made it): all readable without this package.

        Returns:
            The folder.
        """
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(folder / LOGS_FILE, **self.logs)
        (folder / SCENARIO_FILE).write_text(scenario_to_yaml(self.scenario))
        payload = {
            "scenario": self.scenario.name,
            "metrics": self.metrics,
            "transitions": self.transitions,
            "stats": self.stats,
        }
        (folder / RESULT_FILE).write_text(json.dumps(payload, indent=2) + "\n")
        return folder

    @classmethod
    def load(cls, path) -> "SimulationResult":
        """Reads a result written by :meth:`save`."""
        folder = Path(path)
        with np.load(folder / LOGS_FILE) as data:
            logs = {key: data[key] for key in data.files}
        scenario = yaml_load_typed(
            schema=Scenario, data=(folder / SCENARIO_FILE).read_text()
        )
        payload = json.loads((folder / RESULT_FILE).read_text())
        return cls(
            scenario=scenario,
            logs=logs,
            transitions=payload["transitions"],
            metrics=payload["metrics"],
            stats=payload["stats"],
        )
