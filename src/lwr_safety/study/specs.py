"""What a study runs: the copies of a scenario, and the ISO reference limits."""

import dataclasses as dc
from collections.abc import Iterable

from lwr_safety.config_fields import get_field
from lwr_safety.formatting import yaml_text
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
        out.append(apply_overrides(base, [f"{field}={text or yaml_text(parsed)}"]))
    return out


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
        overrides = [f"{f}={yaml_text(get_field(shipped, f))}" for f in STRATEGY_FIELDS]
        copy = apply_overrides(scenario, overrides)
        out.append(dc.replace(copy, name=name, description=shipped.description))
    return out
