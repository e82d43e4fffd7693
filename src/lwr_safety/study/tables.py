"""A study's rows: one per run, as CSV and as an aligned text table."""

from collections.abc import Sequence
from pathlib import Path

from lwr_safety.engine import write_csv
from lwr_safety.formatting import format_value, units_of
from lwr_safety.modes import Mode
from lwr_safety.study.specs import (
    ISO_TS_15066_UPPER_ARM_ELBOW,
    _check_list,
    _parse_value,
)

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
    "sensing_seed",
    "model_error_seed",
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
a run that failed has its ``error`` and None for every metric.
``sensing_seed`` and ``model_error_seed`` are the run's scenario's
``sensing.seed`` and ``model_error.seed``, the only random inputs of a run:
the same scenario and seeds give the same row."""

ROW_UNITS = units_of(ROW_KEYS)
"""The unit of each numeric row key (the others are counts, names or flags),
from :data:`lwr_safety.formatting.UNITS`."""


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
        "sensing_seed": result.scenario.sensing.seed,
        "model_error_seed": result.scenario.model_error.seed,
    }
    # The metrics in their JSON form: plain lists and mode names, for the table.
    plain = metrics.as_dict()
    for key in _METRIC_KEYS:
        row[key] = plain.get(key)
    impacts = metrics.impacts
    row["first_impact_detection_delay"] = (
        impacts[0].detection_delay if impacts else None
    )
    residual = metrics.peak_residual
    row["peak_residual_max"] = max(residual) if residual else None
    row["task_abandoned"] = any(
        m in (Mode.ABORTED, Mode.REFLEX) for m in metrics.modes_visited
    )
    limit = ISO_TS_15066_UPPER_ARM_ELBOW["transient_force"]
    row["within_iso_transient_elbow"] = bool(metrics.peak_contact_force <= limit)
    row["wall_time"] = result.stats.get("wall_time")
    return row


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
    """A table cell: lists joined with "," to keep the columns narrow."""
    return format_value(value, separator=",", brackets=False)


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
