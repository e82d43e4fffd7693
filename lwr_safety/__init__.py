"""lwr_safety: sensorless collision detection and safe reaction on Drake.

Reproduces De Luca and Ferrajoli, "Exploiting Robot Redundancy in Collision
Detection and Reaction" (IROS 2008) on a 7-dof KUKA/DLR lightweight arm.

The public API::

    from lwr_safety import load_scenario, build_diagram, simulate
    scenario = load_scenario("no_relaxation")
    result = simulate(scenario)
"""

from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
    scenario_names,
)

__all__ = [
    "Scenario",
    "ScenarioError",
    "apply_overrides",
    "load_scenario",
    "scenario_names",
]

__version__ = "0.1.0"
