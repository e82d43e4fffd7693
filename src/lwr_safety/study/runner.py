"""Running a study: its runs on Dask, one row each."""

from collections.abc import Callable, Iterable, Sequence

from lwr_safety import simulation
from lwr_safety.engine import RESULT_COLUMN, check_progress, run_records, task_key
from lwr_safety.formatting import yaml_text
from lwr_safety.scenario import ScenarioError
from lwr_safety.study.specs import (
    STRATEGIES,
    _check_list,
    _parse_value,
    strategy_scenarios,
    sweep_scenarios,
)
from lwr_safety.study.tables import ROW_KEYS, ROW_UNITS, row_from_result


def check_jobs(jobs) -> int:
    """``jobs`` as a number of worker processes (a whole number >= 1).

    Raises:
        ValueError: for anything else, naming what was given.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a whole number >= 1, not {jobs!r}")
    return jobs


def run_scenario(task: dict) -> dict:
    """One run of a study, in a worker: the row (:data:`ROW_KEYS`) of a task.

    Args:
        task: ``{"scenario": Scenario, "field": ..., "value": ...}``.

    Returns:
        The row, with the run's SimulationResult in ``result`` (kept only
        when the study saves results).
    """
    result = simulation.simulate(task["scenario"])
    row = row_from_result(result, task["field"], task["value"])
    row[RESULT_COLUMN] = result
    return row


def _labels(task: dict) -> dict:
    """The columns of a run known before it runs (a failed run's row too)."""
    value = task["value"]
    scenario = task["scenario"]
    return {
        "scenario": scenario.name,
        "field": task["field"],
        "value": value,
        "sensing_seed": scenario.sensing.seed,
        "model_error_seed": scenario.model_error.seed,
        "overrides": f"{task['field']}={yaml_text(value)}",
    }


def _row_progress(progress):
    """A study's ``progress`` for :func:`run_tasks`: rows -> the task's row."""
    if callable(progress) and not isinstance(progress, bool):
        return lambda k, n, rows: progress(k, n, rows[0])
    return bool(progress)


def _run(scenarios, field, values, progress, jobs, name, options) -> list[dict]:
    """Runs the copies on Dask; the rows, in the order of the values."""
    tasks = [
        {"scenario": s, "field": field, "value": _parse_value(v)}
        for s, v in zip(scenarios, values, strict=True)
    ]
    seen = {}
    for task, value in zip(tasks, values, strict=True):
        key = task_key(task)
        if key in seen:
            raise ScenarioError(
                f"{field}: the values {seen[key]!r} and {value!r} give the same "
                "run; give each value once"
            )
        seen[key] = value
    if not tasks:
        return []
    return run_records(
        run_scenario,
        tasks,
        name=name,
        workers=jobs,
        progress=_row_progress(progress),
        labels=_labels,
        columns=(*ROW_KEYS, "overrides"),
        units=ROW_UNITS,
        **options,
    )


def _options(out, client, scheduler, save_results, force) -> dict:
    return {
        "out": out,
        "client": client,
        "scheduler": scheduler,
        "save_results": save_results,
        "force": force,
    }


def sweep(
    scenario,
    field: str,
    values: Iterable,
    progress: Callable[[int, int, dict], None] | bool | None = None,
    jobs: int | None = None,
    *,
    out=None,
    client=None,
    scheduler: str | None = None,
    save_results: bool = False,
    force: bool = False,
) -> list[dict]:
    """Runs ``scenario`` once per value of ``field``; one row per run.

    Every value is validated before the first run starts. The runs go
    through :func:`lwr_safety.engine.run_tasks` on Dask distributed.

    Args:
        scenario: a :class:`~lwr_safety.scenario.Scenario`, a shipped
            scenario's name or a YAML path.
        field: a dotted field name, e.g. ``"supervisor.r_relax"``.
        values: the values, as for :func:`sweep_scenarios`.
        progress: True for a progress bar on stderr (runs done, time left,
            where the runs go and the Dask dashboard), a callable
            ``progress(k, n, row)`` called as run k of n finishes (in the
            order they finish), or None.
        jobs: the worker processes of the local cluster (default one per
            usable core); each row's ``wall_time`` is measured while the
            other runs share the machine. Refused with ``client`` or
            ``scheduler``.
        out: a folder for ``sweep.parquet`` and ``sweep.csv``, written as
            the runs finish; a rerun with the same ``out`` runs only what is
            not done (see :func:`lwr_safety.engine.run_tasks`).
        client: a ``distributed.Client`` to run on.
        scheduler: a Dask scheduler's address, ``tcp://HOST:PORT`` (default:
            the environment variable ``LWR_SAFETY_SCHEDULER``; if unset, a
            local cluster).
        save_results: keep each run's SimulationResult: in
            ``out/sweep_runs/KEY`` (the row's ``result`` names the folder),
            or without ``out`` in the row's ``result``.
        force: with ``out``, discard the runs already there.

    Returns:
        The rows (:data:`ROW_KEYS`, then ``overrides`` and the engine's
        columns), in the order of ``values``; a failed run's row has its
        ``error`` and None metrics.

    Raises:
        ScenarioError: as :func:`sweep_scenarios`; two values that give the
            same run.
        ValueError: ``jobs`` is not a whole number >= 1, or is given with a
            client or a scheduler.
        lwr_safety.engine.SchedulerError: the scheduler cannot be reached.
        OSError: ``out`` cannot be used (see
            :func:`lwr_safety.engine.run_tasks`).
    """
    if jobs is not None:
        check_jobs(jobs)
    check_progress(progress, "progress(k, n, row)")
    values = _check_list(values, "values", "values (one per run)")
    scenarios = sweep_scenarios(scenario, field, values)
    options = _options(out, client, scheduler, save_results, force)
    return _run(scenarios, field, values, progress, jobs, "sweep", options)


def compare_strategies(
    base="no_relaxation",
    strategies: Sequence[str] = STRATEGIES,
    progress: Callable[[int, int, dict], None] | bool | None = None,
    jobs: int | None = None,
    *,
    out=None,
    client=None,
    scheduler: str | None = None,
    save_results: bool = False,
    force: bool = False,
) -> list[dict]:
    """Runs the paper's reactions and the reflex baseline on one geometry.

    Args:
        base: the scenario (or its name or path) giving the arm, the sphere,
            the task, the gains and the duration.
        strategies: shipped scenario names whose reaction to use
            (:data:`STRATEGY_FIELDS`); by default :data:`STRATEGIES`.
        progress: as for :func:`sweep`.
        jobs: as for :func:`sweep`.
        out: as for :func:`sweep`; the files are ``compare.parquet`` and
            ``compare.csv`` (and ``compare_runs/``).
        client: as for :func:`sweep`.
        scheduler: as for :func:`sweep`.
        save_results: as for :func:`sweep`.
        force: as for :func:`sweep`.

    Returns:
        One row per strategy, in order, with ``field`` = ``"strategy"`` and
        ``value`` the strategy's name.
    """
    if jobs is not None:
        check_jobs(jobs)
    check_progress(progress, "progress(k, n, row)")
    strategies = _check_list(strategies, "strategies", "shipped scenario names")
    scenarios = strategy_scenarios(base, strategies)
    options = _options(out, client, scheduler, save_results, force)
    return _run(scenarios, "strategy", strategies, progress, jobs, "compare", options)
