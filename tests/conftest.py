"""Shared fixtures."""

import pytest

from lwr_safety.scenario import load_scenario


@pytest.fixture
def default_scenario():
    """The shipped ``no_relaxation`` scenario, freshly loaded."""
    return load_scenario("no_relaxation")
