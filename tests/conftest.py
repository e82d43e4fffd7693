"""Shared fixtures."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lwr_safety.scenario import load_scenario

TESTS_DIR = Path(__file__).parent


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


LAYERS = ("unit", "integration", "paper")
"""The test layers: one system or function alone; systems wired together
(diagrams, the command line, studies, notebooks); the paper's claims on
full runs. Each test module declares its layer in ``pytestmark``;
``pytest -m unit`` runs one layer, ``-m "not slow"`` leaves out the slow
tests."""


SHARED_FIXTURES = {"dask_scheduler": "dask", "reproduce_dir": "paper_runs"}
"""The session fixtures that are costly to make (a Dask cluster; the
paper's three full runs), with the pytest-xdist group of the tests that use
them. Under xdist each worker has its own session, and so its own session
fixtures: the tests that use one run on one worker (``--dist loadgroup``),
which makes it once."""


def pytest_collection_modifyitems(config, items):
    """Refuses a test in no layer, or in more than one; groups the tests
    that use a costly session fixture (:data:`SHARED_FIXTURES`)."""
    wrong = []
    for item in items:
        layers = sorted({m.name for m in item.iter_markers() if m.name in LAYERS})
        if len(layers) != 1:
            wrong.append(f"{item.nodeid} ({', '.join(layers) or 'none'})")
        # The costly fixture the test uses names its group; a test using two
        # would make both again on a third worker, so it is refused.
        names = getattr(item, "fixturenames", ())
        groups = [g for f, g in SHARED_FIXTURES.items() if f in names]
        if len(groups) > 1:
            raise pytest.UsageError(
                f"{item.nodeid} uses the costly session fixtures of groups "
                f"{groups}: a test may use one (tests/conftest.py, SHARED_FIXTURES)"
            )
        if groups:
            item.add_marker(pytest.mark.xdist_group(groups[0]))
    if wrong:
        raise pytest.UsageError(
            f"every test is in exactly one layer ({', '.join(LAYERS)}), set by "
            "its module's pytestmark: " + "; ".join(wrong[:5])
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


def dask_command(name: str) -> list[str]:
    """The ``dask NAME`` command of this interpreter's environment (not PATH's)."""
    return [str(Path(sys.executable).parent / "dask"), name]


def _stop(processes) -> None:
    """Ends the processes started by a fixture: SIGTERM, then SIGKILL."""
    for process in processes:
        if process.poll() is None:
            process.terminate()
    for process in processes:
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=15)


@pytest.fixture(scope="session")
def dask_scheduler(tmp_path_factory):
    """The address of a real ``dask scheduler`` with two ``dask worker``s.

    All three are processes of their own on 127.0.0.1, started from this
    interpreter's environment and :func:`lwr_safety.engine.worker_environment`,
    the workers with one thread each, a nanny
    (which restarts a killed worker) and this folder on their PYTHONPATH (for
    ``study_tasks``). Their logs are in the fixture's temporary folder.
    """
    from lwr_safety.engine import worker_environment

    folder = tmp_path_factory.mktemp("dask")
    # The worker settings the engine recommends for a cluster's workers.
    env = dict(os.environ) | worker_environment()
    env.pop("LWR_SAFETY_SCHEDULER", None)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(TESTS_DIR), env.get("PYTHONPATH")) if p
    )
    file = folder / "scheduler.json"
    started = []

    def start(args, log):
        started.append(
            subprocess.Popen(
                args,
                cwd=folder,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=(folder / log).open("w"),
                stderr=subprocess.STDOUT,
            )
        )

    try:
        start(
            [
                *dask_command("scheduler"),
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(file),
            ],
            "scheduler.log",
        )
        deadline = time.monotonic() + 120
        while not file.exists() and time.monotonic() < deadline:
            assert started[0].poll() is None, (folder / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        for i in range(2):
            start(
                [
                    *dask_command("worker"),
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                    "--name",
                    f"w{i}",
                    "--local-directory",
                    str(folder),
                ],
                f"worker{i}.log",
            )
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=180)
        yield address
    finally:
        _stop(reversed(started))


@pytest.fixture(scope="session")
def dask_client(dask_scheduler):
    """A client of :func:`dask_scheduler`'s cluster."""
    from distributed import Client

    with Client(dask_scheduler, timeout=60) as client:
        yield client
