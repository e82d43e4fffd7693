"""SimulationResult: the logs, transitions and metrics of one run, on disk."""

import dataclasses as dc
import json
import zipfile
from pathlib import Path

import numpy as np

from lwr_safety.metrics import Metrics
from lwr_safety.modes import Mode, Transition
from lwr_safety.output import atomic_folder
from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    _parse,
    scenario_to_yaml,
    validate_scenario,
)

LOGS_FILE = "logs.npz"
SCENARIO_FILE = "scenario.yaml"
RESULT_FILE = "result.json"


class ResultFileError(ValueError):
    """A result folder that cannot be read: the message names the file."""


@dc.dataclass
class SimulationResult:
    """What one simulation produced.

    Attributes:
        scenario: the scenario that was run.
        logs: evenly sampled arrays, shaped (N,) or (N, k); see the README
            for the keys and units (``time`` in s, ``q`` in rad, ``tau`` in
            Nm, ``contact_force`` in N, ``x`` in m and rad, ``mode`` codes...).
        transitions: the supervisor's mode changes
            (:class:`lwr_safety.modes.Transition`), in time order.
        metrics: numbers computed from the logs
            (:class:`lwr_safety.metrics.Metrics`); None for a failed run
            whose metrics could not be computed.
        stats: how the run went: wall time (s), real-time factor, integrator
            steps and derivative evaluations.
        partial: True for a run that stopped before ``simulator.duration``
            (the logs end where it stopped; see ``error``).
        error: for a partial run, why it stopped (one line); None otherwise.
    """

    scenario: Scenario
    logs: dict[str, np.ndarray]
    transitions: list[Transition]
    metrics: Metrics | None
    stats: dict
    partial: bool = False
    error: str | None = None

    def __post_init__(self):
        # Metrics and transitions given in their JSON form are read into
        # their types.
        if isinstance(self.metrics, dict):
            self.metrics = _metrics(self.metrics, "metrics")
        self.transitions = [
            t if isinstance(t, Transition) else transition_from_dict(t)
            for t in self.transitions
        ]

    def save(self, path, force: bool = False) -> Path:
        """Writes the result into the folder ``path``, atomically.

        The folder holds ``logs.npz`` (numpy arrays), ``result.json``
        (metrics, transitions, stats, and ``partial`` and ``error``, in
        their JSON forms :meth:`Metrics.as_dict` and
        :meth:`Transition.as_dict`) and
        ``scenario.yaml`` (the scenario that made it): all readable without
        this package. The files are written into a temporary folder beside
        ``path``, renamed to ``path`` at the end (see
        :func:`lwr_safety.output.atomic_folder`): an interrupted save leaves
        no folder at ``path``.

        Args:
            path: the result folder (its parents are created).
            force: replace a result already at ``path``.

        Returns:
            The folder.

        Raises:
            lwr_safety.output.OutputExistsError: ``path`` holds a result and
                ``force`` is False.
            OSError: ``path`` cannot be written, or is a non-empty folder
                that holds no result; another process is writing it.
        """
        folder = Path(path)
        payload = {
            "scenario": self.scenario.name,
            "partial": bool(self.partial),
            "error": self.error,
            "metrics": {} if self.metrics is None else self.metrics.as_dict(),
            "transitions": [t.as_dict() for t in self.transitions],
            "stats": self.stats,
        }
        with atomic_folder(folder, force=force) as tmp:
            np.savez_compressed(tmp / LOGS_FILE, **self.logs)
            (tmp / SCENARIO_FILE).write_text(scenario_to_yaml(self.scenario))
            (tmp / RESULT_FILE).write_text(json.dumps(payload, indent=2) + "\n")
        return folder

    @classmethod
    def load(cls, path) -> "SimulationResult":
        """Reads a result written by :meth:`save`; never unpickles.

        The logs of a result saved without ``gravity_torque`` get it,
        computed from the saved scenario's arm model
        (:func:`model_gravity_torques`).

        Raises:
            ResultFileError: a missing, truncated or malformed file, or an
                invalid saved scenario, naming the file and the problem.
        """
        folder = Path(path)
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "not found"
            raise ResultFileError(f"result folder '{folder}': {what}")
        logs = _load_logs(folder / LOGS_FILE)
        scenario = _load_scenario_file(folder / SCENARIO_FILE)
        path = folder / RESULT_FILE
        payload = _load_payload(path)
        if "gravity_torque" not in logs and "q" in logs:
            logs["gravity_torque"] = model_gravity_torques(scenario, logs["q"])
        return cls(
            scenario=scenario,
            logs=logs,
            transitions=[
                transition_from_dict(t, f"result file '{path}'")
                for t in payload["transitions"]
            ],
            metrics=_metrics(payload["metrics"], f"result file '{path}'"),
            stats=payload["stats"],
            partial=payload.get("partial", False),
            error=payload.get("error"),
        )


def transition_from_dict(data, where: str = "transition") -> Transition:
    """A :class:`Transition` from its JSON form (:meth:`Transition.as_dict`).

    Raises:
        ResultFileError: a missing or malformed entry, named with ``where``.
    """
    keys = ("time", "from", "to", "joint", "value", "cause")
    if not isinstance(data, dict) or any(k not in data for k in keys):
        raise ResultFileError(
            f"{where}: a transition must be an object with {', '.join(keys)}; "
            f"got {data!r}"
        )
    try:
        return Transition(
            time=float(data["time"]),
            from_mode=Mode[data["from"]],
            to_mode=Mode[data["to"]],
            joint=int(data["joint"]) - 1,
            value=float(data["value"]),
            cause=str(data["cause"]),
        )
    except (KeyError, TypeError, ValueError):
        names = ", ".join(m.name for m in Mode)
        raise ResultFileError(
            f"{where}: bad transition {data!r} (the modes are {names})"
        ) from None


def _metrics(data: dict, where) -> Metrics | None:
    if not data:
        return None  # a failed run whose metrics could not be computed
    try:
        return Metrics.from_dict(data)
    except (KeyError, TypeError, ValueError) as e:
        raise ResultFileError(
            f"{where}: bad metrics: {type(e).__name__}: {e}"
        ) from None


def model_gravity_torques(scenario: Scenario, q) -> np.ndarray:
    """g(q) (Nm) of the scenario's arm model at each row of ``q``, (N, n).

    The model the robot's own systems use (with the scenario's model error):
    the ``gravity_torque`` that :func:`lwr_safety.simulation.simulate` logs.
    """
    from lwr_safety.metrics import gravity_torques
    from lwr_safety.model_error import robot_model
    from lwr_safety.plant import make_arm_plant

    return gravity_torques(make_arm_plant(*robot_model(scenario)), q)


def _load_logs(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ResultFileError(f"result file '{path}': not found")
    if not zipfile.is_zipfile(path):
        # np.load would try it as a pickle, which is never read.
        raise ResultFileError(
            f"result file '{path}': not a readable .npz archive (truncated or corrupt?)"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            logs = {key: data[key] for key in data.files}
    except ValueError:
        # numpy refuses object arrays without pickling, which is never done:
        # unpickling runs code from the file.
        raise ResultFileError(
            f"result file '{path}': holds Python objects, which are never read "
            "(only plain numeric arrays are)"
        ) from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise ResultFileError(
            f"result file '{path}': not a readable .npz archive (truncated or "
            f"corrupt?): {type(e).__name__}: {e}"
        ) from None
    if not logs or "time" not in logs:
        raise ResultFileError(f"result file '{path}': holds no 'time' array")
    return logs


def _load_scenario_file(path: Path) -> Scenario:
    if not path.is_file():
        raise ResultFileError(f"result file '{path}': not found")
    try:
        return validate_scenario(_parse(path.read_text(), str(path), Scenario()))
    except ScenarioError as e:
        message = " ".join(str(e).split())  # YAML parser errors span lines
        prefix = "" if message.startswith(str(path)) else f"result file '{path}': "
        raise ResultFileError(f"{prefix}{message}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ResultFileError(f"result file '{path}': cannot read: {e}") from None


_PAYLOAD_KEYS = {"metrics": dict, "transitions": list, "stats": dict}


def _load_payload(path: Path) -> dict:
    if not path.is_file():
        raise ResultFileError(f"result file '{path}': not found")
    try:
        payload = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ResultFileError(f"result file '{path}': not valid JSON: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ResultFileError(f"result file '{path}': cannot read: {e}") from None
    if not isinstance(payload, dict):
        raise ResultFileError(
            f"result file '{path}': expected a JSON object, got "
            f"{type(payload).__name__}"
        )
    for key, kind in _PAYLOAD_KEYS.items():
        if key not in payload:
            raise ResultFileError(f"result file '{path}': no '{key}' entry")
        if not isinstance(payload[key], kind):
            raise ResultFileError(
                f"result file '{path}': '{key}' must be a JSON "
                f"{'object' if kind is dict else 'array'}, got "
                f"{type(payload[key]).__name__}"
            )
    if not isinstance(payload.get("partial", False), bool):
        raise ResultFileError(f"result file '{path}': 'partial' must be true or false")
    return payload
