"""Memory a process keeps from one run to the next."""

import dataclasses as dc
import gc
import tracemalloc
import weakref

import numpy as np
import pytest

from lwr_safety import load_scenario, simulate
from lwr_safety.diagram import build_diagram
from lwr_safety.simulation import release_python_systems

pytestmark = pytest.mark.integration


def _short(name: str):
    scenario = load_scenario(name)
    return dc.replace(scenario, simulator=dc.replace(scenario.simulator, duration=0.05))


def test_repeated_runs_do_not_keep_their_python_memory():
    # pydrake never frees a Python LeafSystem in a Diagram; what its systems
    # reference (the contact estimator's candidate grids, the plants' numpy
    # data) would stay, about 1.5 MB of Python allocations per run.
    scenario = _short("task_abort")
    simulate(scenario)
    gc.collect()
    tracemalloc.start()
    try:
        simulate(scenario)
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        runs = 3
        for _ in range(runs):
            simulate(scenario)
        gc.collect()
        growth = (tracemalloc.get_traced_memory()[0] - before) / runs
    finally:
        tracemalloc.stop()
    assert growth < 300e3, f"{growth / 1e3:.0f} kB kept per run"


def test_repeated_runs_do_not_keep_their_plants():
    from pydrake.multibody.plant import MultibodyPlant

    def plants():
        gc.collect()
        return sum(isinstance(o, MultibodyPlant) for o in gc.get_objects())

    scenario = _short("no_relaxation")
    simulate(scenario)
    before = plants()
    for _ in range(3):
        simulate(scenario)
    assert plants() == before


def test_release_frees_what_the_systems_reference():
    diagram, parts = build_diagram(_short("no_relaxation"))
    held = np.ones(10)
    parts.observer.held = held  # referenced by the system only, from here on
    alive = weakref.ref(held)
    del held
    gc.collect()
    assert alive() is not None
    release_python_systems(diagram)
    gc.collect()
    assert alive() is None
