"""lwr_safety: sensorless collision detection and safe reaction on Drake.

Reproduces De Luca and Ferrajoli, "Exploiting Robot Redundancy in Collision
Detection and Reaction" (IROS 2008) on a 7-dof KUKA/DLR lightweight arm.

The public API::

    from lwr_safety import load_scenario, build_diagram, simulate
    scenario = load_scenario("no_relaxation")
    result = simulate(scenario)
"""

from lwr_safety.diagram import DiagramParts, build_diagram
from lwr_safety.modes import Mode
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
    scenario_names,
)
from lwr_safety.simulation import simulate

__all__ = [
    "DiagramParts",
    "Mode",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "apply_overrides",
    "build_diagram",
    "load_scenario",
    "scenario_names",
    "simulate",
]

__version__ = "0.1.0"
