"""Task functions for the engine's tests, importable by Dask's workers.

The test fixtures put this folder on the workers' PYTHONPATH (a local
cluster's workers get the test process's sys.path), so that Dask can unpickle
these functions by reference there.
"""

import os
import time
from pathlib import Path


def square(task: dict) -> dict:
    """One row; raises for a task with ``fail``."""
    if task.get("fail"):
        raise RuntimeError(f"task {task['x']} asked to fail\nsecond line")
    return {"x": task["x"], "y": task["x"] ** 2}


def several(task: dict) -> list[dict]:
    """``n`` rows (none for n = 0)."""
    return [{"x": task["x"], "j": j} for j in range(task["n"])]


def not_rows(task: dict):
    """A wrong kind of return value."""
    return task["x"]


def logged_sleep(task: dict) -> dict:
    """Notes each call (its task and process), then sleeps ``sleep`` s.

    ``folder/calls.log`` gets one line per call, ``folder/<x>.pid`` the pid
    of the process running the task, before the sleep: a test can kill that
    process mid-run.
    """
    folder = Path(task["folder"])
    pid = os.getpid()
    with (folder / "calls.log").open("a") as log:
        log.write(f"{task['x']} {pid}\n")
    (folder / f"{task['x']}.pid").write_text(str(pid))
    time.sleep(task["sleep"])
    return {"x": task["x"], "pid": pid}


def calls(folder) -> list[tuple[int, int]]:
    """The (x, pid) of every call of :func:`logged_sleep` noted in ``folder``."""
    path = Path(folder) / "calls.log"
    if not path.exists():
        return []
    return [tuple(map(int, line.split())) for line in path.read_text().splitlines()]


def warns(task: dict) -> dict:
    """Warns (the same text for every task), then gives one row."""
    import warnings

    warnings.warn("the same set-up remark", UserWarning, stacklevel=1)
    return {"x": task["x"]}
