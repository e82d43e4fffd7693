"""Test-only helpers shared by several test files (not fixtures)."""

import os
import subprocess
import sys
from pathlib import Path

import pinocchio as pin
import pydrake
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

ACROBOT = Path(pydrake.__file__).parent / "share/drake/examples/acrobot/Acrobot.urdf"
"""Drake's Acrobot (n = 2, joint damping), shipped inside pydrake."""

TEST_ROBOT = Path(__file__).parent / "models" / "three_link_prismatic.urdf"
"""A 3-dof revolute/prismatic/revolute robot with joint damping."""

BRANCHED_TREE = Path(__file__).parent / "models" / "branched_tree.urdf"
"""A 4-dof tree: a trunk with a revolute-revolute and a prismatic branch."""


def drake_plant(path) -> MultibodyPlant:
    """A finalized continuous plant of the model file at ``path``."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    return plant


def pinocchio_model(path, continuous_as_revolute: bool = False):
    """Pinocchio's model of the same file (an independent dynamics library).

    Pinocchio (urdfdom) wants the "world" link that Drake's URDFs only name;
    its "continuous" joints take (cos, sin) positions, so they can be read as
    revolute joints instead.
    """
    xml = Path(path).read_text()
    if '"world"' in xml and 'link name="world"' not in xml:
        head, tail = xml.split("<robot", 1)
        tag, rest = tail.split(">", 1)
        xml = f'{head}<robot{tag}>\n<link name="world"/>{rest}'
    if continuous_as_revolute:
        xml = xml.replace(
            'type="continuous">',
            'type="revolute"><limit lower="-9" upper="9" effort="1" velocity="1"/>',
        )
    return pin.buildModelFromXML(xml)


TESTS_DIR = Path(__file__).parent
"""A folder with no lwr_safety package in it: ``python -m`` from here imports
the installed package (from the checkout's root it would import the sources)."""


def run_cli(*args, cwd=None, env=None):
    """Runs ``python -m lwr_safety ARGS`` and returns the completed process.

    Args:
        args: the command line's arguments.
        cwd: the working folder; by default the tests' folder (see TESTS_DIR).
        env: environment variables to set for it (on top of this process's).
    """
    return subprocess.run(
        [sys.executable, "-m", "lwr_safety", *args],
        capture_output=True,
        text=True,
        cwd=TESTS_DIR if cwd is None else cwd,
        env=None if env is None else {**os.environ, **env},
        timeout=300,
    )
