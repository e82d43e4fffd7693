"""Every block's ports: its docstring's pydrake_system block and its getters.

Ground truth: the ports the built system declares (names and order).
"""

import inspect

import numpy as np
import pytest
import yaml
from pydrake.geometry import Meshcat

from lwr_safety.plant import make_arm_plant
from lwr_safety.systems.actuator_model import ActuatorModel
from lwr_safety.systems.cartesian_trajectory import (
    CartesianTrajectory,
    TrajectoryConfig,
)
from lwr_safety.systems.contact_estimate_visualizer import ContactEstimateVisualizer
from lwr_safety.systems.contact_estimator import ContactEstimator
from lwr_safety.systems.dynamic_threshold import DynamicThreshold
from lwr_safety.systems.joint_friction import JointFriction
from lwr_safety.systems.joint_sensing import JointSensing
from lwr_safety.systems.momentum_observer import MomentumObserver
from lwr_safety.systems.task_space_controller import (
    ControllerConfig,
    TaskSpaceController,
)

pytestmark = pytest.mark.unit

N = 7


def _systems():
    arm = make_arm_plant()
    yield MomentumObserver(arm, 50.0)
    yield TaskSpaceController(arm, ControllerConfig())
    yield CartesianTrajectory(TrajectoryConfig(), np.zeros(6))
    yield ContactEstimator(arm)
    yield ContactEstimator(arm, threshold_input=True)
    yield ContactEstimateVisualizer(Meshcat())
    yield DynamicThreshold(np.ones(N), np.ones(N), np.ones(N), 50.0, 1e-3)
    yield DynamicThreshold(
        np.ones(N), np.ones(N), np.ones(N), 50.0, 1e-3, residual_cutoff=100.0
    )
    yield JointFriction(np.ones(N), np.ones(N))
    yield JointSensing(N, 1e-3)
    yield ActuatorModel(N, 1e-3)


def _pydrake_system_block(cls) -> dict:
    """The YAML of the ``.. pydrake_system::`` directive in cls's docstring."""
    doc = inspect.getdoc(cls)
    lines = doc.splitlines()
    start = lines.index(".. pydrake_system::") + 1
    block = []
    for line in lines[start:]:
        if line and not line.startswith(" "):
            break
        block.append(line)
    return yaml.safe_load("\n".join(block))


@pytest.fixture(scope="module")
def systems():
    return list(_systems())


def test_docstring_lists_the_ports_in_order(systems):
    for system in systems:
        block = _pydrake_system_block(type(system))
        assert block["name"] == type(system).__name__
        for kind, count, get in (
            ("input_ports", system.num_input_ports(), system.get_input_port),
            ("output_ports", system.num_output_ports(), system.get_output_port),
        ):
            names = [get(i).get_name() for i in range(count)]
            # An "(optional)" port is declared by some constructions only.
            documented = block.get(kind, [])
            required = [p for p in documented if not p.endswith(" (optional)")]
            every = [p.removesuffix(" (optional)") for p in documented]
            assert names in (required, every), (type(system).__name__, kind)


def test_every_port_has_its_getter(systems):
    for system in systems:
        for kind, count, get in (
            ("input", system.num_input_ports(), system.get_input_port),
            ("output", system.num_output_ports(), system.get_output_port),
        ):
            for i in range(count):
                name = get(i).get_name()
                port = getattr(system, f"get_{name}_{kind}_port")()
                assert (port.get_name(), port.get_index()) == (name, i)
