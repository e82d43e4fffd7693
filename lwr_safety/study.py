"""Studies beyond the paper: parameter sweeps and a comparison of strategies.

For the researcher who changes a gain or a threshold and wants to see what
happens::

    from lwr_safety.study import sweep, compare_strategies, plot_sweep
    rows = sweep("orientation_relaxation", "supervisor.r_relax", [2.5, 3, 4, 6])
    plot_sweep(rows, "value", ["peak_contact_force", "peak_position_error"])
    rows = compare_strategies("no_relaxation")   # the paper's three + reflex
    rows = sweep("task_abort", "supervisor.r_abort", [4, 5, 6, 8], jobs=2)

Every run is an ordinary :func:`lwr_safety.simulation.simulate` of a copy of
the scenario with one field overridden (through
:func:`lwr_safety.scenario.apply_overrides`, so a bad field or value is a
:class:`~lwr_safety.scenario.ScenarioError` naming the field, raised before
any simulation starts). Each run gives one row: a flat dict of the value and
the run's key metrics (:data:`ROW_KEYS`, units in :data:`ROW_UNITS`), ready
for :func:`write_table` (CSV) and :func:`plot_sweep`.

The rows carry a comparison with the ISO/TS 15066 limit for transient contact
with a person's upper arm or elbow (:data:`ISO_TS_15066_UPPER_ARM_ELBOW`).
It is a reference line only; see the caveat there.
"""

import csv
import dataclasses as dc
import math
import multiprocessing
import pickle
import signal
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from matplotlib.figure import Figure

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
:data:`ISO_TS_15066_UPPER_ARM_ELBOW`)."""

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


def _current(scenario: Scenario, field: str):
    obj = scenario
    for part in field.split("."):
        if not hasattr(obj, part):
            return None
        obj = getattr(obj, part)
    return obj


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


def _check_progress(progress):
    if progress is None or isinstance(progress, bool) or callable(progress):
        return progress
    raise TypeError(
        "progress must be None, True, False or a callable progress(k, n, row), "
        f"got {progress!r}"
    )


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
    current = _current(base, field)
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


def _report(progress, k: int, n: int, row: dict) -> None:
    if progress is True:
        print(
            f"[{k}/{n}] {row['field']} = {_format(row['value'])}: peak force "
            f"{_format(row['peak_contact_force'])} N, "
            f"{_format(row['wall_time'])} s wall",
            file=sys.stderr,
            flush=True,
        )
    elif progress:
        progress(k, n, row)


def check_jobs(jobs) -> int:
    """``jobs`` as a number of worker processes (a whole number >= 1).

    Raises:
        ValueError: for anything else, naming what was given.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a whole number >= 1, not {jobs!r}")
    return jobs


def _row(scenario, field: str, value) -> dict:
    """The row of one run."""
    # Imported here: a bad input is refused before Drake's diagram loads.
    from lwr_safety.simulation import simulate

    return row_from_result(simulate(scenario), field, value)


def _init_worker() -> None:
    """Worker start-up: Ctrl-C is the parent's, SIGTERM ends the worker.

    The parent handles Ctrl-C and ends the workers; SIGTERM, with which it
    ends them, takes effect at once whatever handler the parent had.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _worker_row(scenario, field: str, value) -> dict:
    """The row of one run, in a worker process.

    An exception that would not survive the trip back to the parent (one
    whose class cannot be rebuilt from its pickle) comes back as a
    RuntimeError with its type and message.
    """
    try:
        return _row(scenario, field, value)
    except Exception as error:
        try:
            pickle.loads(pickle.dumps(error))
        except Exception:
            raise RuntimeError(f"{type(error).__name__}: {error}") from None
        raise


def _process_context():
    """Fork where there is fork (Linux): scripts need no ``__main__`` guard.

    Elsewhere (macOS, Windows) the platform's default, "spawn", with which a
    script that calls a parallel sweep needs ``if __name__ == "__main__":``
    as for any multiprocessing.
    """
    if sys.platform.startswith("linux"):
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context()


def _run(scenarios, field, values, progress, jobs: int = 1) -> list[dict]:
    jobs = min(jobs, len(scenarios))  # jobs was checked by the caller
    runs = list(zip(scenarios, values, strict=True))
    if jobs <= 1:
        rows = []
        for k, (scenario, value) in enumerate(runs, 1):
            rows.append(_row(scenario, field, value))
            _report(progress, k, len(runs), rows[-1])
        return rows
    rows = [None] * len(runs)
    pool = ProcessPoolExecutor(
        max_workers=jobs, mp_context=_process_context(), initializer=_init_worker
    )
    try:
        futures = {
            pool.submit(_worker_row, scenario, field, value): i
            for i, (scenario, value) in enumerate(runs)
        }
        # A worker that dies (killed, crashed) raises BrokenProcessPool here.
        for k, future in enumerate(as_completed(futures), 1):
            rows[futures[future]] = future.result()
            _report(progress, k, len(runs), rows[futures[future]])
    except BaseException:
        # An error, Ctrl-C or SystemExit: stop now, not after the runs going
        # on (the executor has no public way to end its workers before 3.14).
        workers = list((getattr(pool, "_processes", None) or {}).values())
        for process in workers:
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return rows


def sweep(
    scenario,
    field: str,
    values: Iterable,
    progress: Callable[[int, int, dict], None] | bool | None = None,
    jobs: int = 1,
) -> list[dict]:
    """Runs ``scenario`` once per value of ``field``; one row per run.

    Every value is validated before the first run starts.

    Args:
        scenario: a :class:`~lwr_safety.scenario.Scenario`, a shipped
            scenario's name or a YAML path.
        field: a dotted field name, e.g. ``"supervisor.r_relax"``.
        values: the values, as for :func:`sweep_scenarios`.
        progress: True to print one line per finished run on stderr, a
            callable ``progress(k, n, row)`` called after run k of n, or None.
        jobs: how many runs at a time, each in its own process (1: one
            after another in this process). With more than one, k counts
            the runs finished, in the order they finish, and each row's
            ``wall_time`` is measured while the other runs share the
            machine.

    Returns:
        The rows (:data:`ROW_KEYS`), in the order of ``values``.

    Raises:
        ScenarioError: as :func:`sweep_scenarios`.
        ValueError: ``jobs`` is not a whole number >= 1.
    """
    check_jobs(jobs)
    _check_progress(progress)
    values = _check_list(values, "values", "values (one per run)")
    scenarios = sweep_scenarios(scenario, field, values)
    return _run(scenarios, field, values, progress, jobs)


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
        overrides = [f"{f}={_yaml_text(_current(shipped, f))}" for f in STRATEGY_FIELDS]
        copy = apply_overrides(scenario, overrides)
        out.append(dc.replace(copy, name=name, description=shipped.description))
    return out


def compare_strategies(
    base="no_relaxation",
    strategies: Sequence[str] = STRATEGIES,
    progress: Callable[[int, int, dict], None] | bool | None = None,
    jobs: int = 1,
) -> list[dict]:
    """Runs the paper's reactions and the reflex baseline on one geometry.

    Args:
        base: the scenario (or its name or path) giving the arm, the sphere,
            the task, the gains and the duration.
        strategies: shipped scenario names whose reaction to use
            (:data:`STRATEGY_FIELDS`); by default :data:`STRATEGIES`.
        progress: as for :func:`sweep`.
        jobs: as for :func:`sweep`.

    Returns:
        One row per strategy, in order, with ``field`` = ``"strategy"`` and
        ``value`` the strategy's name.
    """
    check_jobs(jobs)
    _check_progress(progress)
    strategies = _check_list(strategies, "strategies", "shipped scenario names")
    scenarios = strategy_scenarios(base, strategies)
    return _run(scenarios, "strategy", strategies, progress, jobs)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ";".join(_cell(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_table(rows: Sequence[dict], path) -> Path:
    """Writes the rows as CSV (a header of the keys, then one line per row).

    Lists (links hit, modes visited, vector values) are joined with ``;``,
    None is an empty cell, flags are ``true``/``false``. The header names the
    unit of each numeric column, e.g. ``peak_contact_force [N]``.

    Returns:
        The path written.
    """
    rows = _check_rows(rows)
    path = Path(path)
    keys = list(ROW_KEYS)
    for row in rows:
        keys += [k for k in row if k not in keys]
    header = [f"{k} [{ROW_UNITS[k]}]" if k in ROW_UNITS else k for k in keys]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([_cell(row.get(k)) for k in keys])
    return path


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
