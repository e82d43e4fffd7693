"""Studies beyond the paper: parameter sweeps and a comparison of strategies.

For the researcher who changes a gain or a threshold and wants to see what
happens::

    from lwr_safety.study import sweep, compare_strategies, plot_sweep
    rows = sweep("orientation_relaxation", "supervisor.r_relax", [2.5, 3, 4, 6])
    plot_sweep(rows, "value", ["peak_contact_force", "peak_position_error"])
    rows = compare_strategies("no_relaxation")   # the paper's three + reflex
    rows = sweep("task_abort", "supervisor.r_abort", [4, 5, 6, 8],
                 scheduler="tcp://10.0.0.5:8786", out="results/abort")

Every run is an ordinary :func:`lwr_safety.simulation.simulate` of a copy of
the scenario with one field overridden (through
:func:`lwr_safety.scenario.apply_overrides`, so a bad field or value is a
:class:`~lwr_safety.scenario.ScenarioError` naming the field, raised before
any simulation starts). Each run gives one row: a flat dict of the value and
the run's key metrics (:data:`ROW_KEYS`, units in :data:`ROW_UNITS`), ready
for :func:`write_table` (CSV) and :func:`plot_sweep`.

The runs go through :func:`lwr_safety.engine.run_tasks` (re-exported here
with :func:`~lwr_safety.engine.task_key`): on Dask distributed, a local
cluster of one worker process per core by default or any cluster by its
scheduler's address; with ``out``, a table that grows as the runs finish and
a study that resumes where it stopped. A run that fails gives a row with its
``error`` and the others go on.

The rows carry a comparison with the ISO/TS 15066 limit for transient contact
with a person's upper arm or elbow (:data:`ISO_TS_15066_UPPER_ARM_ELBOW`).
It is a reference line only; see the caveat there.
"""

import dataclasses as dc
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from matplotlib.figure import Figure

from lwr_safety.config_fields import get_field
from lwr_safety.engine import (
    ENGINE_COLUMNS,
    RESULT_COLUMN,
    check_progress,
    failed_rows,
    run_records,
    run_tasks,
    task_key,
    write_csv,
)
from lwr_safety.modes import Mode
from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    as_scenario,
    load_scenario,
)

ISO_TS_15066_UPPER_ARM_ELBOW = {
    "quasi_static_force": 150.0,
    "transient_force": 300.0,
}
"""ISO/TS 15066:2016 Annex A, Table A.2, body region "upper arm / elbow" (N).

``quasi_static_force`` is the maximum permissible quasi-static contact force,
``transient_force`` the transient contact limit (twice the quasi-static
value). Provenance: the values as reproduced by several third-party
summaries of ISO/TS 15066:2016 Table A.2 (the primary text was not available
to the project). Caveat, to be stated wherever they are shown: they are
reference limits for reporting only. Behrens et al. (Frontiers in Robotics
and AI, 2022; 112 subjects) argue that most of these limits are preliminary,
and ISO/TS 15066 has been folded into ISO 10218-2:2025. Here, moreover, the
arm strikes an elastic sphere of 1e4 N/m (the paper's), not a person: the
force a human upper arm would feel depends on its own effective stiffness.
"""

ISO_CAVEAT = (
    "ISO/TS 15066 limits as given by third-party summaries of its Table A.2,\n"
    "preliminary (Behrens et al. 2022); the contact here is the paper's\n"
    "1e4 N/m sphere, not a person: reference lines only"
)
"""The caveat of :data:`ISO_TS_15066_UPPER_ARM_ELBOW`, short, for plots."""

STRATEGIES = ("no_relaxation", "orientation_relaxation", "task_abort", "reflex")
"""The reactions :func:`compare_strategies` runs: the paper's redundancy-based
tests 1-3 and the reflex baseline of eq. (9), each a shipped scenario."""

STRATEGY_FIELDS = (
    "supervisor.strategy",
    "supervisor.r_relax",
    "supervisor.r_abort",
    "simulator.integrator",
)
"""What a strategy takes from its shipped scenario; everything else (arm,
sphere, task, gains, duration) comes from the base scenario. The integrator
follows the strategy, so that a strategy file may choose its own (the
shipped ones all use the default runge_kutta3)."""

_METRIC_KEYS = (
    "peak_contact_force",
    "contact_speed_at_peak_impact",
    "num_impacts",
    "links_hit",
    "first_detection_time",
    "max_detection_delay",
    "peak_position_error",
    "final_position_error",
    "peak_orientation_geodesic_deg",
    "final_orientation_geodesic_deg",
    "modes_visited",
    "abort_time",
    "rest_time",
)

ROW_KEYS = (
    "scenario",
    "field",
    "value",
    *_METRIC_KEYS,
    "first_impact_detection_delay",
    "peak_residual_max",
    "task_abandoned",
    "within_iso_transient_elbow",
    "wall_time",
)
"""The keys of a row, in order. The metrics are those of
:func:`lwr_safety.metrics.compute_metrics`; besides them ``peak_residual_max``
is the largest |r_i| over the joints and the run,
``first_impact_detection_delay`` the first impact's detection delay (from its
first contact to CD > 1), ``task_abandoned`` whether
the supervisor gave the task up (ABORTED or REFLEX), and
``within_iso_transient_elbow`` whether the peak contact force is at most the
ISO/TS 15066 transient limit for the upper arm / elbow (see
:data:`ISO_TS_15066_UPPER_ARM_ELBOW`), ``wall_time`` the run's time in its
worker (building the diagram included).

The rows of :func:`sweep` and :func:`compare_strategies` hold, after these,
``overrides`` (the run's ``FIELD=VALUE``) and the columns of
:data:`lwr_safety.engine.ENGINE_COLUMNS` (``key``, ``error``, ``worker``);
a run that failed has its ``error`` and None for every metric. The runs are
deterministic (there is no random input), so a row has no seed."""

ROW_UNITS = {
    "peak_contact_force": "N",
    "contact_speed_at_peak_impact": "m/s",
    "first_detection_time": "s",
    "max_detection_delay": "s",
    "first_impact_detection_delay": "s",
    "peak_position_error": "m",
    "final_position_error": "m",
    "peak_orientation_geodesic_deg": "deg",
    "final_orientation_geodesic_deg": "deg",
    "abort_time": "s",
    "rest_time": "s",
    "peak_residual_max": "Nm",
    "wall_time": "s",
}
"""The unit of each numeric row key (the others are counts, names or flags)."""

DEFAULT_PLOT_KEYS = (
    "peak_contact_force",
    "peak_position_error",
    "peak_orientation_geodesic_deg",
    "final_position_error",
)
"""The metrics :func:`plot_sweep` draws when none are given."""

_FORCE_KEYS = ("peak_contact_force",)


def _yaml_text(value) -> str:
    """A Python value as YAML text for an override."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_text(v) for v in value) + "]"
    return str(value)


def _parse_value(value):
    """A command-line value (text) as a number, None or bool where it is one."""
    if not isinstance(value, str):
        return value
    text = value.strip()
    if text in ("null", "~", ""):
        return None
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _is_scalar_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_scenario(scenario, argument: str = "scenario") -> Scenario:
    return as_scenario(scenario, argument)


def _check_field(field) -> str:
    if not isinstance(field, str) or not field.strip():
        raise ScenarioError(
            f"field must be a dotted field name such as 'supervisor.r_relax', "
            f"got {field!r}"
        )
    return field


def _check_list(value, argument: str, what: str) -> list:
    """``value`` as a list; text and non-iterables are refused."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ScenarioError(
            f"{argument} must be a list of {what}, got {value!r} "
            f"({type(value).__name__})"
        )
    return list(value)


def sweep_scenarios(scenario, field: str, values: Iterable) -> list[Scenario]:
    """The copies of ``scenario`` that :func:`sweep` runs, all validated.

    Args:
        scenario: a :class:`~lwr_safety.scenario.Scenario`, a shipped
            scenario's name or a YAML path.
        field: a dotted field name, e.g. ``"supervisor.r_relax"``.
        values: one value per copy: Python values (numbers, None, lists) or
            YAML text as on the command line (``"3"``, ``"null"``,
            ``"[50, 50, 50, 50, 50, 50, 50]"``). A single number for a vector
            field (``observer.K_I=50``) is repeated for every element.

    Returns:
        One scenario per value, in order.

    Raises:
        ScenarioError: no values, an unknown field or a value that fails
            validation; the message names the field.
    """
    base = _as_scenario(scenario)
    _check_field(field)
    values = _check_list(values, "values", "values (one per run)")
    if not values:
        raise ScenarioError(f"sweep of '{field}': no values given")
    current = get_field(base, field)
    out = []
    for value in values:
        parsed = _parse_value(value)
        if isinstance(current, list) and current and _is_scalar_number(parsed):
            parsed = [parsed] * len(current)
        text = value if isinstance(value, str) and parsed is value else None
        out.append(apply_overrides(base, [f"{field}={text or _yaml_text(parsed)}"]))
    return out


def row_from_result(result, field: str, value) -> dict:
    """One row (:data:`ROW_KEYS`) from a run's result.

    Args:
        result: a :class:`~lwr_safety.results.SimulationResult`.
        field: the swept field (or ``"strategy"``).
        value: the value of the field in this run.
    """
    metrics = result.metrics
    row = {
        "scenario": result.scenario.name,
        "field": field,
        "value": _parse_value(value),
    }
    for key in _METRIC_KEYS:
        row[key] = metrics.get(key)
    impacts = metrics.get("impacts") or []
    row["first_impact_detection_delay"] = (
        impacts[0].get("detection_delay") if impacts else None
    )
    residual = metrics.get("peak_residual") or []
    row["peak_residual_max"] = max(residual) if residual else None
    row["task_abandoned"] = any(
        m in (Mode.ABORTED.name, Mode.REFLEX.name) for m in metrics["modes_visited"]
    )
    row["within_iso_transient_elbow"] = bool(
        metrics["peak_contact_force"] <= ISO_TS_15066_UPPER_ARM_ELBOW["transient_force"]
    )
    row["wall_time"] = result.stats.get("wall_time")
    return row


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
    # Imported here: a bad input is refused before Drake's diagram loads.
    from lwr_safety.simulation import simulate

    result = simulate(task["scenario"])
    row = row_from_result(result, task["field"], task["value"])
    row[RESULT_COLUMN] = result
    return row


def _labels(task: dict) -> dict:
    """The columns of a run known before it runs (a failed run's row too)."""
    value = task["value"]
    return {
        "scenario": task["scenario"].name,
        "field": task["field"],
        "value": value,
        "overrides": f"{task['field']}={_yaml_text(value)}",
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


def strategy_scenarios(base="no_relaxation", strategies=STRATEGIES) -> list[Scenario]:
    """The copies of ``base`` that :func:`compare_strategies` runs.

    Each copy takes :data:`STRATEGY_FIELDS` from the strategy's shipped
    scenario and is named after the strategy; all else is ``base``'s.
    """
    scenario = _as_scenario(base, "base")
    strategies = _check_list(strategies, "strategies", "shipped scenario names")
    out = []
    for name in strategies:
        shipped = load_scenario(name)
        overrides = [
            f"{f}={_yaml_text(get_field(shipped, f))}" for f in STRATEGY_FIELDS
        ]
        copy = apply_overrides(scenario, overrides)
        out.append(dc.replace(copy, name=name, description=shipped.description))
    return out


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


def write_table(rows: Sequence[dict], path) -> Path:
    """Writes the rows as CSV (a header of the keys, then one line per row).

    Lists (links hit, modes visited, vector values) are joined with ``;``,
    None is an empty cell, flags are ``true``/``false``. The header names the
    unit of each numeric column, e.g. ``peak_contact_force [N]``.

    Returns:
        The path written.
    """
    rows = _check_rows(rows)
    keys = list(ROW_KEYS)
    for row in rows:
        keys += [k for k in row if k not in keys]
    return write_csv(rows, path, keys, ROW_UNITS)


def _check_rows(rows) -> list[dict]:
    rows = _check_list(rows, "rows", "dicts (from sweep or compare_strategies)")
    bad = [row for row in rows if not isinstance(row, dict)]
    if bad:
        raise TypeError(
            "rows must be dicts (from sweep or compare_strategies), got "
            f"{bad[0]!r} ({type(bad[0]).__name__})"
        )
    return rows


def _format(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ",".join(_format(v) for v in value) if value else "-"
    return str(value)


_TABLE_COLUMNS = (
    ("value", "value"),
    ("peak_contact_force", "F_peak [N]"),
    ("contact_speed_at_peak_impact", "v [m/s]"),
    ("num_impacts", "impacts"),
    ("links_hit", "links"),
    ("peak_position_error", "e_p peak [m]"),
    ("final_position_error", "e_p end [m]"),
    ("peak_orientation_geodesic_deg", "e_o peak [deg]"),
    ("final_orientation_geodesic_deg", "e_o end [deg]"),
    ("modes_visited", "modes"),
    ("abort_time", "abort [s]"),
    ("rest_time", "rest [s]"),
    ("within_iso_transient_elbow", "ISO elbow"),
    ("wall_time", "wall [s]"),
)


def format_table(rows: Sequence[dict]) -> str:
    """The rows as an aligned text table (the key columns, with units)."""
    if not rows:
        return "(no rows)"
    header = [title for _, title in _TABLE_COLUMNS]
    header[0] = rows[0]["field"]
    cells = [[_format(row.get(key)) for key, _ in _TABLE_COLUMNS] for row in rows]
    for line in cells:
        line[4] = line[4].replace("link ", "")
    widths = [max(len(r[i]) for r in [header, *cells]) for i in range(len(header))]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    for line in cells:
        lines.append("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
    return "\n".join(lines)


def _numeric(values) -> bool:
    return all(
        _is_scalar_number(v) and math.isfinite(v) for v in values if v is not None
    ) and any(v is not None for v in values)


def _label(key: str) -> str:
    unit = ROW_UNITS.get(key)
    return f"{key} [{unit}]" if unit else key


def plot_sweep(
    rows: Sequence[dict], x_key: str = "value", y_keys: Sequence[str] | None = None
) -> Figure:
    """One panel per metric against the swept value (or the strategy).

    A numeric x gives lines with markers; any other x (strategy names, null
    or list values) gives one labelled position per row. Force panels
    (``peak_contact_force``) carry the ISO/TS 15066 upper arm / elbow limits
    as horizontal lines (``gid`` ``"iso_transient"`` and
    ``"iso_quasi_static"``), with the caveat of
    :data:`ISO_TS_15066_UPPER_ARM_ELBOW` in their legend. Rows where a metric
    is None are left out of that panel.

    Args:
        rows: rows from :func:`sweep` or :func:`compare_strategies`.
        x_key: the row key on the x axis.
        y_keys: the row keys to plot; :data:`DEFAULT_PLOT_KEYS` if None.

    Returns:
        A matplotlib Figure (made without pyplot).
    """
    rows = _check_rows(rows)
    if not rows:
        raise ValueError("plot_sweep: no rows")
    if y_keys is None:
        y_keys = list(DEFAULT_PLOT_KEYS)
    y_keys = _check_list(y_keys, "y_keys", "row keys")
    known = set().union(*(row.keys() for row in rows))
    for argument, keys in (("x_key", [x_key]), ("y_keys", y_keys)):
        unknown = [k for k in keys if k not in known]
        if unknown:
            raise ValueError(
                f"plot_sweep: {argument} {unknown[0]!r} is not a row key; the "
                f"rows have: {', '.join(sorted(map(str, known)))}"
            )
    if not y_keys:
        raise ValueError("plot_sweep: y_keys is empty")
    xs = [row.get(x_key) for row in rows]
    numeric = _numeric(xs)
    if numeric:
        positions = [float(x) if x is not None else None for x in xs]
    else:
        positions = list(range(len(rows)))
    fig = Figure(figsize=(7.0, 1.9 * len(y_keys) + 1.0), layout="constrained")
    axes = fig.subplots(len(y_keys), 1, sharex=True, squeeze=False)[:, 0]
    for ax, key in zip(axes, y_keys, strict=True):
        pts = [
            (p, row.get(key))
            for p, row in zip(positions, rows, strict=True)
            if p is not None and _is_scalar_number(row.get(key))
        ]
        if pts:
            px, py = zip(*pts, strict=True)
            ax.plot(px, py, "o-" if numeric else "o", color="tab:blue", gid="metric")
        if key in _FORCE_KEYS:
            limits = ISO_TS_15066_UPPER_ARM_ELBOW
            ax.axhline(
                limits["transient_force"],
                color="tab:red",
                ls="--",
                gid="iso_transient",
                label=f"transient {limits['transient_force']:.0f} N",
            )
            ax.axhline(
                limits["quasi_static_force"],
                color="tab:orange",
                ls=":",
                gid="iso_quasi_static",
                label=f"quasi-static {limits['quasi_static_force']:.0f} N",
            )
            ax.set_ylim(bottom=0.0)
            ax.legend(
                title="ISO/TS 15066 upper arm/elbow",
                fontsize="x-small",
                title_fontsize="x-small",
                loc="best",
            )
        ax.set_ylabel(_label(key), fontsize="small")
        ax.grid(True, alpha=0.3)
    if not numeric:
        axes[-1].set_xticks(positions, [_format(x) for x in xs], rotation=15)
    field = rows[0].get("field", x_key) if x_key == "value" else x_key
    axes[-1].set_xlabel(field)
    scenario = rows[0].get("scenario", "")
    title = (
        "reaction strategies on one geometry"
        if field == "strategy"
        else f"{scenario}: sweep of {field}"
    )
    if any(k in _FORCE_KEYS for k in y_keys):
        title += "\n" + ISO_CAVEAT
    fig.suptitle(title, fontsize="small")
    return fig


__all__ = [
    "DEFAULT_PLOT_KEYS",
    "ENGINE_COLUMNS",
    "ISO_CAVEAT",
    "ISO_TS_15066_UPPER_ARM_ELBOW",
    "ROW_KEYS",
    "ROW_UNITS",
    "STRATEGIES",
    "STRATEGY_FIELDS",
    "check_jobs",
    "compare_strategies",
    "failed_rows",
    "format_table",
    "plot_sweep",
    "row_from_result",
    "run_scenario",
    "run_tasks",
    "strategy_scenarios",
    "sweep",
    "sweep_scenarios",
    "task_key",
    "write_table",
]
