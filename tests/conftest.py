"""Shared fixtures."""

import pytest

from lwr_safety.scenario import load_scenario


def _backend_line() -> str:
    """Which lwr_safety is tested, and the backend its systems use by default."""
    from lwr_safety import dynamics

    if dynamics._kernels is None:
        kernel = f"missing ({dynamics._KERNELS_IMPORT_ERROR})"
        backend = "drake"
    else:
        kernel = f"built from source sha256 {dynamics._kernels.source_sha256[:12]}"
        backend = "compiled"
    return (
        f"lwr_safety: {dynamics.__file__}; compiled kernel {kernel}; default "
        f"backend of the observer and the controller: {backend}"
    )


def pytest_report_header(config):
    """The backend line at the top of the report (hidden by -q)."""
    return _backend_line()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The backend line at the end of the report, -q included."""
    terminalreporter.write_line(_backend_line())


@pytest.fixture
def default_scenario():
    """The shipped ``no_relaxation`` scenario, freshly loaded."""
    return load_scenario("no_relaxation")


PAPER_SCENARIOS = ("no_relaxation", "orientation_relaxation", "task_abort")


@pytest.fixture(scope="session")
def reproduce_dir(tmp_path_factory):
    """A folder where ``lwr_safety.reproduce.reproduce`` ran once this session.

    The paper's three full runs are the slowest part of the suite: every test
    of the paper's claims and of the reproduce command reads them from here.
    """
    from lwr_safety.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce")
    reproduce(out, hydroelastic=False)
    return out


@pytest.fixture(scope="session")
def paper_results(reproduce_dir):
    """The three saved results of the paper's tests, by scenario name."""
    from lwr_safety.results import SimulationResult

    return {
        name: SimulationResult.load(reproduce_dir / name) for name in PAPER_SCENARIOS
    }
