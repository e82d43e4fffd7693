"""The units of the reported quantities and their text.

:data:`UNITS` gives the unit of every metric of a run
(:class:`lwr_safety.metrics.Metrics`) and of every quantity of a study's row
(:data:`lwr_safety.study.ROW_KEYS`); :data:`IMPACT_UNITS` that of every
field of an :class:`lwr_safety.metrics.Impact`. An empty unit marks a count,
a name, a flag or a dimensionless fraction.

Four renderings of a value, one per kind of output:

- :func:`format_value`: text for people (the command line, the study table,
  the comparison);
- :func:`csv_cell`: a CSV cell that reads back exactly;
- :func:`yaml_text`: a YAML value for a ``FIELD=VALUE`` override;
- :func:`format_metrics` and :func:`format_transitions`: the metrics and
  the mode changes of one run, as printed by ``lwr-safety simulate``.
"""

from collections.abc import Iterable, Mapping

UNITS = {
    # The metrics, in the order of lwr_safety.metrics.Metrics.
    "peak_contact_force": "N",
    "peak_contact_force_time": "s",
    "contact_speed_at_peak_impact": "m/s",
    "contact_speed_at_peak_force": "m/s",
    "max_contact_speed_at_peak_impact": "m/s",
    "max_contact_speed": "m/s",
    "approach_speed_at_peak_impact": "m/s",
    "num_impacts": "",
    "impacts": "",
    "links_hit": "",
    "first_detection_time": "s",
    "max_detection_delay": "s",
    "max_detection_delay_from_threshold": "s",
    "undetected_impacts": "",
    "peak_position_error": "m",
    "final_position_error": "m",
    "peak_orientation_error_rpy_norm_deg": "deg",
    "peak_orientation_angle_deg": "deg",
    "final_orientation_error_rpy_norm_deg": "deg",
    "peak_orientation_geodesic_deg": "deg",
    "final_orientation_geodesic_deg": "deg",
    "peak_residual": "Nm",
    "peak_contact_torque": "Nm",
    "modes_visited": "",
    "abort_time": "s",
    "abort_joint": "",
    "abort_residual": "Nm",
    "abort_impact": "",
    "rest_time": "s",
    "rest_time_relative": "s",
    "final_joint_speed": "rad/s",
    "saturated_fraction": "",
    "final_torque_minus_gravity": "Nm",
    # A study's row, beside the metrics it copies.
    "first_impact_detection_delay": "s",
    "peak_residual_max": "Nm",
    "task_abandoned": "",
    "within_iso_transient_elbow": "",
    "wall_time": "s",
}
"""The unit of each metric and study-row quantity ("" for none)."""

IMPACT_UNITS = {
    "start": "s",
    "end": "s",
    "peak_force": "N",
    "peak_time": "s",
    "links": "",
    "speed": "m/s",
    "approach_speed": "m/s",
    "speed_at_peak": "m/s",
    "max_speed": "m/s",
    "detection_delay": "s",
    "torque_above_threshold": "",
    "detection_delay_from_threshold": "s",
}
"""The unit of each field of one impact ("" for none)."""


def units_of(keys: Iterable[str]) -> dict[str, str]:
    """The keys among ``keys`` that have a unit, with it (for CSV headers)."""
    return {key: UNITS[key] for key in keys if UNITS.get(key)}


def _is_list(value) -> bool:
    return isinstance(value, list | tuple)


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def format_value(
    value,
    unit: str = "",
    digits: int = 4,
    missing: str = "-",
    separator: str = ", ",
    brackets: bool = True,
) -> str:
    """A value as text for people, with its unit.

    None (and an empty list) is ``missing``, a flag ``yes`` or ``no``, a
    whole number as it is, a float with ``digits`` significant digits, a list
    joined with ``separator`` (a list of numbers in brackets, if
    ``brackets``). The unit follows every value but a missing one.

    Args:
        value: a number, text, flag, None, or a list of them.
        unit: the unit (e.g. ``"N"``), or "" for none.
        digits: the significant digits of a float.
        missing: the text of None.
        separator: what joins the items of a list.
        brackets: put a list of numbers in brackets.
    """
    if value is None or (isinstance(value, list | tuple) and not value):
        return missing
    if isinstance(value, bool):
        text = "yes" if value else "no"
    elif isinstance(value, float):
        text = f"{value:.{digits}g}"
    elif isinstance(value, list | tuple):
        items = separator.join(format_value(v, "", digits, missing) for v in value)
        numbers = all(_is_number(v) for v in value)
        text = f"[{items}]" if brackets and numbers else items
    else:
        text = str(value)
    return f"{text} {unit}" if unit else text


def csv_cell(value) -> str:
    """A CSV cell: lists joined with ``;``, None empty, flags true/false.

    Floats are written with every digit (``repr``), so that a cell reads
    back to the same number.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ";".join(csv_cell(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def yaml_text(value) -> str:
    """A Python value as YAML text, for a ``FIELD=VALUE`` override."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(yaml_text(v) for v in value) + "]"
    return str(value)


def format_metrics(metrics: Mapping) -> str:
    """The metrics of one run as a two-column table, with units, then the impacts.

    Args:
        metrics: a :class:`lwr_safety.metrics.Metrics` (or a dict of its
            JSON form, as in ``result.json``).
    """
    # Vectors (per joint) with 3 significant digits, to keep the lines short.
    rows = [
        (key, format_value(value, UNITS.get(key, ""), 3 if _is_list(value) else 4))
        for key, value in metrics.items()
        if key != "impacts"
    ]
    width = max(len(k) for k, _ in rows) if rows else 0
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    impacts = metrics.get("impacts") or []
    if impacts:
        lines.append("")
        lines.append("  impacts:")
        lines.append(
            f"  {'#':>3}  {'start [s]':>9}  {'end [s]':>8}  {'peak [N]':>8}  "
            f"{'speed [m/s]':>11}  links"
        )
        for k, i in enumerate(impacts, start=1):
            lines.append(
                f"  {k:>3}  {i['start']:>9.3f}  {i['end']:>8.3f}  "
                f"{i['peak_force']:>8.2f}  {i['speed']:>11.3f}  {', '.join(i['links'])}"
            )
    return "\n".join(lines)


def format_transitions(transitions) -> str:
    """The supervisor's mode changes, one line each.

    Args:
        transitions: :class:`lwr_safety.modes.Transition` objects (as in
            ``result.transitions``).
    """
    if not transitions:
        return "  (none)"
    return "\n".join(
        f"  t = {t.time:.3f} s  {t.from_mode.name} -> {t.to_mode.name} "
        f"(r_{t.joint + 1} = {t.value:.3g} Nm)  {t.cause}"
        for t in transitions
    )
