"""Batches of runs on Dask distributed: a local cluster, or any cluster.

Every study (a sweep, a comparison of strategies, a campaign) is a list of
tasks and one function that turns a task into rows; :func:`run_tasks` runs
them on Dask distributed and gathers one tidy table::

    from lwr_safety.engine import run_tasks
    frame = run_tasks(my_function, tasks, out="results/campaign", name="detection")

Where the runs go:

- by default a ``distributed.LocalCluster`` of one single-threaded worker
  process per usable core (``workers=N`` for N of them);
- ``scheduler="tcp://HOST:PORT"``, or the environment variable
  ``LWR_SAFETY_SCHEDULER`` (:data:`SCHEDULER_ENV`), for any running Dask
  cluster (``dask scheduler`` and ``dask worker`` on a lab's machines, a
  batch system's, a cloud's); its workers must have this package installed;
- ``client=`` for a ``distributed.Client`` the caller already holds (it is
  used as it is and left open).

The table holds, per run, the function's row (or rows) and four columns
added here (:data:`ENGINE_COLUMNS`): ``key`` (:func:`task_key`), ``error``
(``""`` when the run succeeded), ``wall_time`` (s, the function's call in its
worker) and ``worker`` (the worker's address). With ``out`` it is written as
``out/NAME.parquet`` and ``out/NAME.csv`` while the runs finish (each
rewrite atomic, so that a killed study loses only the runs in flight), and a
rerun with the same ``out`` skips the runs already done.

A run's warnings (the set-up checks', for instance) are shown by the
process that runs the study, each once, as a :class:`RunWarning` naming the
run; the workers print none.

Faults: a run that raises gives a row with its error (one line; the
tracebacks go to ``out/NAME_errors.log``) and the other runs go on; a worker
process that dies mid-run (killed, out of memory) has its task run again by
Dask on another worker (up to ``distributed.scheduler.allowed-failures``
times, 3 by default; then the run is recorded as failed); Ctrl-C cancels the
runs in flight and keeps the rows done; a scheduler that cannot be reached
is a :class:`SchedulerError` after :data:`CONNECT_TIMEOUT` seconds.

Dask starts a local cluster's workers with "spawn": a script that runs a
study on the default local cluster needs ``if __name__ == "__main__":``, as
for any multiprocessing.
"""

import contextlib
import errno
import hashlib
import json
import os
import shutil
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from functools import partial
from pathlib import Path

from lwr_safety.formatting import csv_cell
from lwr_safety.output import (
    OutputExistsError,
    atomic_file,
    atomic_write_text,
    folder_lock,
    is_result_folder,
    probe_writable,
    safe_name,
)
from lwr_safety.scenario import Scenario, scenario_to_yaml

SCHEDULER_ENV = "LWR_SAFETY_SCHEDULER"
"""The environment variable naming the scheduler of an existing cluster."""

CONNECT_TIMEOUT = 5.0
"""How long (s) to try to reach a scheduler before giving up."""

ENGINE_COLUMNS = ("key", "error", "wall_time", "worker")
"""The columns :func:`run_tasks` adds to every row."""

RESULT_COLUMN = "result"
"""A row's column that may hold the run's SimulationResult (see
:func:`run_tasks`, ``save_results``)."""

MANIFEST = "study.json"
"""The file that marks a study's folder and lists its tables."""


WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings of a local cluster's workers, for runs that are Python callbacks.

A simulation calls into Python (the LeafSystems) tens of thousands of times
per second, taking the GIL each time. By default a worker's statistical
profiler (every 10 ms), event-loop tick (20 ms) and monitors (100-500 ms)
wake threads that take the GIL too, and the run waits for it hundreds of
times: a run took about twice as long in a worker as in a plain process.
These settings leave those threads idle during a run (the dashboard then
shows no profile). Give a cluster's ``dask worker`` processes the same
through the environment::

    DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False
    DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s
    DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL=2s
    DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL=1s

(:func:`worker_environment` gives them as a dict).
"""


def worker_environment() -> dict[str, str]:
    """:data:`WORKER_CONFIG` as the environment variables Dask reads at start."""
    return {
        "DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
        for key, value in WORKER_CONFIG.items()
    }


class SchedulerError(ConnectionError):
    """The scheduler's address is malformed, or nothing answers there."""


class RunWarning(UserWarning):
    """A warning raised in a run, shown once by the study (not by each run)."""


def usable_cores() -> int:
    """The number of cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def _plain(value):
    """``value`` with numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if type(value).__module__ == "numpy":
        return _plain(value.tolist()) if hasattr(value, "tolist") else value
    return value


def _canonical(value, where: str = "task"):
    """``value`` as JSON data, for :func:`task_key`."""
    if isinstance(value, Scenario):
        return {"__scenario__": _key_yaml(value)}
    value = _plain(value)
    if isinstance(value, dict):
        bad = [k for k in value if not isinstance(k, str)]
        if bad:
            raise TypeError(f"{where}: keys must be text, got {bad[0]!r}")
        return {k: _canonical(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, list):
        return [_canonical(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise TypeError(
        f"{where} holds {value!r} ({type(value).__name__}): a task must be a "
        "Scenario or a dict of Scenarios, text, numbers, None, lists and dicts"
    )


KEY_NEUTRAL_DEFAULTS = {
    ("estimator", "dynamic_threshold"): "false",
    ("estimator", "lag_window"): "1",
    ("model_error", "identified"): "false",
    ("observer", "torque_delay"): "false",
    ("supervisor", "threshold_reversal_gain"): "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    ("supervisor", "threshold_lag_gain"): "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    ("supervisor", "threshold_momentum_lag_gain"): (
        "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"
    ),
    ("supervisor", "momentum_lag_compensation"): "false",
}
"""Scenario fields added after studies were first written, with the YAML of
the default that gives the earlier behaviour: at that default a field is
left out of a scenario's key text, so that a study folder written before
the field existed keeps its keys and resumes."""


def _key_yaml(scenario: Scenario) -> str:
    """The scenario's YAML for its key.

    Without the fields of :data:`KEY_NEUTRAL_DEFAULTS` that hold their
    default.
    """
    lines, section = [], None
    for line in scenario_to_yaml(scenario).splitlines(keepends=True):
        if not line.startswith(" "):
            section = line.split(":", 1)[0]
        else:
            name, _, value = line.strip().partition(":")
            if KEY_NEUTRAL_DEFAULTS.get((section, name)) == value.strip():
                continue
        lines.append(line)
    return "".join(lines)


def task_key(task) -> str:
    """A stable hash of a task: 16 hex digits.

    The same task gives the same key in any process, on any machine: for a
    :class:`~lwr_safety.scenario.Scenario`, the SHA-256 of its YAML
    (:func:`~lwr_safety.scenario.scenario_to_yaml`); for a dict, that of its
    canonical JSON (sorted keys, no spaces, Scenarios as their YAML, numpy
    values as numbers and lists).

    Raises:
        TypeError: the task is neither, or holds something else.
    """
    if isinstance(task, Scenario):
        text = _key_yaml(task)
    elif isinstance(task, dict):
        text = json.dumps(
            _canonical(task), sort_keys=True, separators=(",", ":"), ensure_ascii=False
        )
    else:
        raise TypeError(
            f"a task must be a Scenario or a dict, got {task!r} ({type(task).__name__})"
        )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        import socket

        return f"{socket.gethostname()}:{os.getpid()}"


def _as_rows(output) -> list[dict]:
    if isinstance(output, dict):
        return [dict(output)]
    if isinstance(output, (list, tuple)) and all(isinstance(r, dict) for r in output):
        return [dict(r) for r in output] or [{}]
    raise TypeError(
        f"the task function returned {type(output).__name__}, not a dict or a "
        "list of dicts"
    )


def _execute(function, task, keep_results: bool) -> dict:
    """Runs one task, in a worker: its rows, or its error, and how it went."""
    start = time.perf_counter()
    error, trace, rows = "", "", [{}]
    # The run's warnings go back to the driver, which shows each once, instead
    # of every worker printing them (a worker runs one task at a time).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            rows = _as_rows(function(task))
        except Exception as e:
            error = _one_line(f"{type(e).__name__}: {e}")
            trace = traceback.format_exc()
    wall = time.perf_counter() - start
    said = []
    for w in caught:
        text = _one_line(f"{w.category.__name__}: {w.message}")
        if text not in said:
            said.append(text)
    results = []
    for row in rows:
        result = row.pop(RESULT_COLUMN, None)
        if result is not None and keep_results:
            same = [k for k, r in enumerate(results) if r is result]
            row[RESULT_COLUMN] = same[0] if same else len(results)
            if not same:
                results.append(result)
    return {
        "rows": [_plain(row) for row in rows],
        "results": results,
        "error": error,
        "traceback": trace,
        "wall_time": wall,
        "worker": _worker_name(),
        "warnings": said,
    }


def _failed(error: str) -> dict:
    return {"rows": [{}], "results": [], "error": error, "traceback": ""}


def _outcome(future) -> dict:
    """What a finished future gave: _execute's dict, or the run's failure."""
    if future.cancelled():
        return _failed("CancelledError: the run was cancelled")
    if future.status == "finished":
        try:
            return future.result()
        except Exception as e:  # the result could not be read back
            return _failed(_one_line(f"{type(e).__name__}: {e}"))
    error = future.exception()
    return _failed(_one_line(f"{type(error).__name__}: {error}"))


# --- where the runs go -------------------------------------------------------


def _check_workers(workers):
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1, not {workers!r}")
    return workers


def check_scheduler_address(address) -> str:
    """``address`` as a Dask scheduler address (``tcp://HOST:PORT``).

    Raises:
        SchedulerError: it is not text of the form ``[PROTOCOL://]HOST:PORT``.
    """
    from distributed.comm import parse_address, parse_host_port

    text = address.strip() if isinstance(address, str) else None
    try:
        if not text:
            raise ValueError("empty")
        protocol, location = parse_address(text)
        if protocol in ("tcp", "tls"):
            parse_host_port(location)
    except (ValueError, TypeError) as e:
        raise SchedulerError(
            f"scheduler {address!r} is not a Dask scheduler address "
            f"tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786): {e}"
        ) from None
    return text


@contextlib.contextmanager
def connect(
    client=None, scheduler=None, workers=None, announce: bool = False
) -> Iterator:
    """A ``distributed.Client`` for a batch, closed at the end if made here.

    Args:
        client: a Client to use as it is (left open).
        scheduler: a scheduler's address; if None, :data:`SCHEDULER_ENV`; if
            that is unset or empty, a local cluster is started.
        workers: the local cluster's worker processes (default: one per
            usable core); refused with a client or a scheduler.
        announce: print on stderr where the runs go and the dashboard.

    Raises:
        SchedulerError: the scheduler cannot be reached within
            :data:`CONNECT_TIMEOUT` s, or its address is malformed.
        ValueError: ``workers`` with a client or a scheduler, or not >= 1.
    """
    workers = _check_workers(workers)
    if client is not None:
        if scheduler is not None or workers is not None:
            raise ValueError(
                "client: give either a client, or a scheduler, or a number of "
                "local workers"
            )
        _announce(announce, client, "the given client")
        yield client
        return
    source = "the scheduler given"
    if scheduler is None and os.environ.get(SCHEDULER_ENV, "").strip():
        scheduler, source = os.environ[SCHEDULER_ENV], SCHEDULER_ENV
    from distributed import Client

    if scheduler is not None:
        if workers is not None:
            raise ValueError(
                "workers sets the size of a local cluster; the cluster at "
                f"{scheduler} runs the study on its own workers"
            )
        address = check_scheduler_address(scheduler)
        try:
            remote = Client(address, timeout=CONNECT_TIMEOUT)
        except OSError as e:
            raise SchedulerError(
                f"cannot reach a Dask scheduler at {address} ({source}) within "
                f"{CONNECT_TIMEOUT:g} s: is it running, and is its port open "
                f"from here? ({_one_line(e)})"
            ) from None
        try:
            _announce(announce, remote, f"the cluster at {address}")
            yield remote
        finally:
            remote.close()
        return
    local = local_client(workers)
    try:
        n = len(local.cluster.workers)
        where = f"a local cluster of {n} worker process{'es' if n > 1 else ''}"
        _announce(announce, local, where)
        yield local
    finally:
        local.close()
        local.cluster.close()


def local_client(workers: int | None = None):
    """A ``distributed.Client`` of a new local cluster, as studies use it.

    One single-threaded worker process per usable core (or ``workers``),
    with the settings of :data:`WORKER_CONFIG`, which ignore Ctrl-C (this
    process handles it), the dashboard on port 8787
    or, if that is taken, another (``client.dashboard_link``). For a notebook
    or a script that runs several studies on one cluster::

        client = local_client()
        rows = sweep(..., client=client)

    Close it with ``client.close(); client.cluster.close()`` (or let the
    interpreter end).
    """
    import dask
    from distributed import Client, LocalCluster

    workers = _check_workers(workers)
    # The workers take the settings the cluster is started with.
    with warnings.catch_warnings(), _sigint_ignored(), dask.config.set(WORKER_CONFIG):
        # A busy 8787 moves the dashboard to another port, which is printed.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(
            n_workers=workers or usable_cores(),
            threads_per_worker=1,
            processes=True,
            dashboard_address=":8787",
            preload=["lwr_safety.engine"],  # dask_setup: Ctrl-C is ours
        )
    try:
        return Client(cluster)
    except BaseException:
        cluster.close()
        raise


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignores Ctrl-C while a local cluster starts: its workers inherit that.

    Ctrl-C in a terminal reaches every process of the foreground group: the
    local cluster's workers would each print a traceback. This process
    handles it (cancels the runs, closes the cluster) and the workers, which
    keep the ignored signal from their start, stay quiet. A Ctrl-C during the
    cluster's start (seconds) is lost: press it again once the runs go.
    (Blocking the signal instead would not do: the threads that distributed
    has started by then would still take it.)
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def dask_setup(worker) -> None:
    """Worker preload of the local cluster: its workers ignore Ctrl-C.

    Run by Dask in each worker process as it starts, restarted ones (after a
    worker was killed) included, which do not inherit
    :func:`_sigint_ignored`'s setting.
    """
    import logging
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The runs cancelled by Ctrl-C are expected: no warning for each.
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)


def _announce(announce: bool, client, where: str) -> None:
    if not announce:
        return
    workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    link = (
        client.dashboard_link
        if "dashboard" in client.scheduler_info().get("services", {})
        else "none (the scheduler has no dashboard)"
    )
    now = f"{workers} worker{'s' if workers != 1 else ''} now"
    if workers == 0:
        now += ": the runs wait for one to join"
    print(
        f"runs on {where} ({now}); Dask dashboard: {link}",
        file=sys.stderr,
        flush=True,
    )


# --- the table ---------------------------------------------------------------


def write_csv(records: Sequence[dict], path, columns: Sequence[str], units=None):
    """Writes records as CSV: a header of the columns (with units), one line each.

    Args:
        records: the rows.
        path: the CSV file (rewritten atomically).
        columns: the columns, in order.
        units: the unit of some columns, shown in the header as
            ``name [unit]``.
    """
    import csv
    import io

    units = units or {}
    records = [
        {c: v for c, v in r.items() if not _is_result_object(c, v)} for r in records
    ]
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow([f"{c} [{units[c]}]" if c in units else c for c in columns])
    for record in records:
        writer.writerow([csv_cell(record.get(c)) for c in columns])
    with atomic_file(path) as tmp:
        tmp.write_text(text.getvalue(), newline="")
    return Path(path)


def _arrow_table(records: Sequence[dict], columns: Sequence[str]):
    """The records as an Arrow table; a column mixing kinds is stored as text."""
    import pyarrow as pa

    arrays = {}
    for column in columns:
        values = [record.get(column) for record in records]
        try:
            arrays[column] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
            arrays[column] = pa.array(
                [
                    v if v is None or isinstance(v, str) else json.dumps(v)
                    for v in values
                ]
            )
    return pa.table(arrays)


def _columns(records: Iterable[dict], leading: Sequence[str]) -> list[str]:
    columns = list(leading)
    for record in records:
        columns += [c for c in record if c not in columns]
    rest = [c for c in columns if c not in ENGINE_COLUMNS]
    return rest + [c for c in ENGINE_COLUMNS if c not in rest]


class _Table:
    """A study's table in ``out``: loaded, rewritten as runs finish."""

    def __init__(self, out, name: str, units, leading, force: bool):
        self.shown = Path(out)
        self.folder = self.shown.absolute()
        self.name = name
        self.units = {"wall_time": "s", **(units or {})}
        self.leading = list(leading or ())
        self.force = force
        self.parquet = self.folder / f"{name}.parquet"
        self.csv = self.folder / f"{name}.csv"
        self.runs = self.folder / f"{name}_runs"
        self.errors = self.folder / f"{name}_errors.log"

    def check(self) -> None:
        """Refuses a file, a non-empty folder that is not a study's, no access.

        Creates the missing parents, not the folder itself.
        """
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise OSError(
                errno.ENOTDIR,
                f"output folder '{self.shown}' exists and is not a folder",
            )
        if folder.is_dir() and any(folder.iterdir()) and not is_result_folder(folder):
            raise OSError(
                errno.ENOTEMPTY,
                f"output folder '{self.shown}' is not empty and holds no "
                "lwr-safety result: it is never written into; choose a new or "
                "empty folder",
            )
        probe_writable(folder if folder.is_dir() else folder.parent, self.shown)

    def load(self, keys: Sequence[str], clear: bool = False) -> dict[str, list[dict]]:
        """The rows of the runs done already (failed ones are run again).

        With ``force``, none; ``clear`` then removes the old table.
        """
        if self.force:
            if clear:
                for path in (self.parquet, self.csv, self.errors):
                    path.unlink(missing_ok=True)
                shutil.rmtree(self.runs, ignore_errors=True)
            return {}
        if not self.parquet.exists():
            if self.csv.exists():
                raise OutputExistsError(
                    errno.EEXIST,
                    f"output folder '{self.shown}' holds {self.csv.name} without "
                    f"{self.parquet.name} (an earlier kind of table): give "
                    "--force (Python: force=True) to replace it, or choose "
                    "another folder",
                )
            return {}
        import pyarrow.parquet as pq

        done: dict[str, list[dict]] = {}
        for record in pq.read_table(self.parquet).to_pylist():
            done.setdefault(record.get("key"), []).append(record)
        wanted = set(keys)
        foreign = [k for k in done if k not in wanted]
        if foreign:
            raise OutputExistsError(
                errno.EEXIST,
                f"output folder '{self.shown}' holds {len(foreign)} run(s) of "
                f"another study in {self.parquet.name}: give --force (Python: "
                "force=True) to replace them, or choose another folder",
            )
        return {k: rows for k, rows in done.items() if not rows[0].get("error")}

    def write(self, records: list[dict]) -> None:
        import pyarrow.parquet as pq

        columns = _columns(records, self.leading)
        stored = [
            {c: v for c, v in r.items() if not _is_result_object(c, v)} for r in records
        ]
        with atomic_file(self.parquet) as tmp:
            pq.write_table(_arrow_table(stored, columns), tmp)
        write_csv(stored, self.csv, columns, self.units)

    def save_results(self, key: str, results: list) -> list[str]:
        """Saves a run's results; their folders, relative to ``out``."""
        names = (
            [key] if len(results) == 1 else [f"{key}-{i}" for i in range(len(results))]
        )
        for name, result in zip(names, results, strict=True):
            result.save(self.runs / name, force=True)
        return [f"{self.runs.name}/{name}" for name in names]

    def write_manifest(self, function, n_tasks: int, counts: dict) -> None:
        path = self.folder / MANIFEST
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError):
            manifest = {}
        tables = manifest.setdefault("tables", {})
        from lwr_safety import __version__

        tables[self.name] = {
            "function": f"{getattr(function, '__module__', '?')}."
            f"{getattr(function, '__qualname__', repr(function))}",
            "tasks": n_tasks,
            **counts,
            "files": [self.parquet.name, self.csv.name],
            "lwr_safety": __version__,
            "updated": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        atomic_write_text(path, json.dumps(manifest, indent=2) + "\n")

    def write_errors(self, failures: list[tuple[str, str, str, str]]) -> None:
        if not failures:
            self.errors.unlink(missing_ok=True)
            return
        text = "".join(
            f"=== run {key}: {what}\n{trace or '(no traceback: ' + error + ')'}\n"
            for key, what, error, trace in failures
        )
        atomic_write_text(self.errors, text)


def _is_result_object(column, value) -> bool:
    return column == RESULT_COLUMN and value is not None and not isinstance(value, str)


# --- progress ----------------------------------------------------------------


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    return (
        f"{h}:{rest // 60:02d}:{rest % 60:02d}"
        if h
        else f"{rest // 60}:{rest % 60:02d}"
    )


class _Progress:
    """One bar (a terminal) or one line per finished run (a log), on stderr."""

    def __init__(self, progress, total: int, done: int, stream=None):
        self.progress = progress
        self.total = total
        self.done = done
        self.first = done
        self.failed = 0
        self.start = time.perf_counter()
        self.stream = sys.stderr if stream is None else stream
        self.bar = progress is True and self.stream.isatty()
        self.open = False

    def _left(self) -> str:
        finished = self.done - self.first
        if finished == 0:
            return "?"
        elapsed = time.perf_counter() - self.start
        return "~" + _clock(elapsed / finished * (self.total - self.done))

    def started(self) -> None:
        self.start = time.perf_counter()  # the runs' clock, not the cluster's
        if self.progress is True and self.first:
            print(
                f"{self.first} of {self.total} runs done already (kept); "
                f"{self.total - self.first} to run",
                file=self.stream,
                flush=True,
            )
        if self.bar:
            self._draw()

    def _draw(self) -> None:
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        failed = f", {self.failed} failed" if self.failed else ""
        self.stream.write(
            f"\r  [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
            f"runs{failed}, {_clock(time.perf_counter() - self.start)} elapsed, "
            f"{self._left()} left "
        )
        self.stream.flush()
        self.open = True

    def update(self, what: str, outcome: dict, rows: list[dict]) -> None:
        self.done += 1
        self.failed += bool(outcome["error"])
        if self.progress is True:
            if self.bar:
                self._draw()
                return
            status = f"FAILED: {outcome['error']}" if outcome["error"] else "done"
            wall = outcome.get("wall_time")
            on = f" in {wall:.2f} s on {outcome.get('worker')}" if wall else ""
            print(
                f"[{self.done}/{self.total}] {what}: {status}{on}; {self._left()} left",
                file=self.stream,
                flush=True,
            )
        elif self.progress:
            self.progress(self.done, self.total, rows)

    def close(self) -> None:
        if self.open:
            self.stream.write("\n")
            self.stream.flush()
            self.open = False


def check_progress(progress, call: str = "progress(k, n, rows)"):
    """``progress`` if it is None, a bool or a callable; else a TypeError.

    Args:
        progress: the argument to check.
        call: how the callable is called, for the message.
    """
    if progress is None or isinstance(progress, bool) or callable(progress):
        return progress
    raise TypeError(
        f"progress must be None, True, False or a callable {call}, got {progress!r}"
    )


def _describe(labels: dict, key: str) -> str:
    if labels.get("overrides"):
        return str(labels["overrides"])
    shown = [f"{k}={v}" for k, v in labels.items() if not isinstance(v, (dict, list))]
    return ", ".join(shown) if shown else f"run {key}"


# --- the batch ---------------------------------------------------------------


def _check_tasks(tasks) -> list:
    if isinstance(tasks, (str, bytes, dict)) or not isinstance(tasks, Iterable):
        raise TypeError(
            f"tasks must be a list of tasks (Scenarios or dicts), got {tasks!r}"
        )
    return list(tasks)


def _unique_keys(tasks: list) -> list[str]:
    keys = [task_key(t) for t in tasks]
    first = {}
    for i, key in enumerate(keys):
        if key in first:
            raise ValueError(
                f"tasks {first[key]} and {i} are the same task (key {key}): "
                "each run must differ"
            )
        first[key] = i
    return keys


def run_tasks(
    function: Callable,
    tasks: Sequence,
    *,
    out=None,
    name: str = "study",
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, list], None] | bool | None = True,
    save_results: bool = False,
    labels: Callable[[object], dict] | None = None,
    columns: Sequence[str] = (),
    units: dict | None = None,
    force: bool = False,
):
    """Runs ``function`` on every task on Dask distributed; one tidy table.

    Args:
        function: a module-level (picklable) callable; ``function(task)``
            returns a dict (one row) or a list of dicts (several rows, e.g.
            one per impact; an empty list counts as one row of only the
            added columns). A row may hold the run's
            :class:`~lwr_safety.results.SimulationResult` in the column
            ``result`` (:data:`RESULT_COLUMN`); see ``save_results``. The
            added columns (:data:`ENGINE_COLUMNS`) replace any of the same
            name.
        tasks: picklable tasks, Scenarios or dicts, all different (keyed
            by :func:`task_key`).
        out: a folder for ``NAME.parquet``, ``NAME.csv`` and ``study.json``,
            rewritten atomically as the runs finish; a rerun with the same
            ``out`` and tasks skips the runs done already (those that
            failed run again). None: nothing is written.
        name: the table's file name (a safe name: letters, digits, ``._-``).
        client: a ``distributed.Client`` to run on (left open).
        scheduler: the address of a running Dask scheduler
            (``tcp://HOST:PORT``); default the environment variable
            ``LWR_SAFETY_SCHEDULER``; if neither, a local cluster.
        workers: the local cluster's worker processes (default one per
            usable core; never more than the runs to do).
        progress: True for a progress bar (runs done of the total, time
            left; one line per run when stderr is not a terminal), where the
            runs go and the dashboard's address, and a summary of the
            failures at the end, all on stderr; a callable
            ``progress(k, n, rows)`` called as run k of n finishes; None or
            False for silence.
        save_results: keep each run's SimulationResult (the rows' ``result``
            column): with ``out``, saved in ``out/NAME_runs/KEY`` (a folder
            of :meth:`~lwr_safety.results.SimulationResult.save`) and the
            column holds that folder relative to ``out``; without ``out``,
            the column holds the result itself. Otherwise the result is
            dropped in the worker.
        labels: a callable giving, in this process, columns for every row of
            a task (the failed run's row included), e.g. its overrides.
        columns: the columns to put first, in this order.
        units: the unit of some columns, for the CSV header
            (``peak_contact_force [N]``); ``wall_time`` is in s.
        force: start afresh: remove the table, the saved results and the
            error log already in ``out``.

    Returns:
        A ``pandas.DataFrame`` of the rows, in the order of the tasks (a
        task's rows in the order its function gave them), with the columns
        ``key``, ``error`` (``""`` for a run that succeeded; a failed run
        gives one row with its labels, ``key``, ``error``, ``wall_time`` and
        ``worker``), ``wall_time`` (s) and ``worker``.

    Raises:
        TypeError: ``function`` is not callable, a task is neither a Scenario
            nor a dict, ``progress`` of a wrong kind.
        ValueError: two tasks are the same; a bad ``name`` or ``workers``.
        SchedulerError: the scheduler cannot be reached.
        OSError: ``out`` is a file, a folder of something else, cannot be
            written, is being written by another study, or holds runs of
            another study (without ``force``).
        KeyboardInterrupt: Ctrl-C; the rows done are in ``out``.
    """
    import pandas as pd

    records = run_records(
        function,
        tasks,
        out=out,
        name=name,
        client=client,
        scheduler=scheduler,
        workers=workers,
        progress=progress,
        save_results=save_results,
        labels=labels,
        units=units,
        columns=columns,
        force=force,
    )
    return pd.DataFrame.from_records(records, columns=_columns(records, columns))


def run_records(function, tasks, **options) -> list[dict]:
    """:func:`run_tasks`, giving the rows as a list of dicts (Python values).

    Every row has every column (None where a run gave no value).
    """
    records = _Batch(function, tasks, **options).run()
    columns = _columns(records, options.get("columns", ()))
    return [{c: record.get(c) for c in columns} for record in records]


class _Batch:
    def __init__(
        self,
        function,
        tasks,
        *,
        out=None,
        name="study",
        client=None,
        scheduler=None,
        workers=None,
        progress=True,
        save_results=False,
        labels=None,
        columns=(),
        units=None,
        force=False,
    ):
        if not callable(function):
            raise TypeError(f"function must be callable, got {function!r}")
        if not isinstance(name, str) or safe_name(name, "") != name:
            raise ValueError(
                f"name must be a file name of letters, digits, '.', '_' and '-', "
                f"got {name!r}"
            )
        self.function = function
        self.tasks = _check_tasks(tasks)
        self.keys = _unique_keys(self.tasks)
        self.progress = check_progress(progress)
        self.options = {"client": client, "scheduler": scheduler}
        self.workers = _check_workers(workers)
        address = scheduler
        if client is None and address is None:
            address = os.environ.get(SCHEDULER_ENV, "").strip() or None
        if address is not None:  # refused before any file is touched
            check_scheduler_address(address)
        self.save_results = bool(save_results)
        self.labels = [dict(labels(t)) if labels else {} for t in self.tasks]
        self.table = (
            _Table(out, name, units, columns, force) if out is not None else None
        )
        self.rows: dict[str, list[dict]] = {}
        self.failures: list[tuple] = []
        self.warned: set[str] = set()
        self.bar: _Progress | None = None

    def _kept(self, rows: dict) -> dict:
        """Rows kept from an earlier run, given the labels they lack.

        A table written before a label column existed has none: the label
        is known from the task, as for a new row.
        """
        index = {key: i for i, key in enumerate(self.keys)}
        for key, kept in rows.items():  # keys of this batch only
            labels = self.labels[index[key]]
            for row in kept:
                for name, value in labels.items():
                    if row.get(name) is None:
                        row[name] = value
        return rows

    def run(self) -> list[dict]:
        table = self.table
        if table is not None:
            table.check()
            # read only: what is left to do
            self.rows = self._kept(table.load(self.keys))
        todo = [i for i, key in enumerate(self.keys) if key not in self.rows]
        self.bar = bar = _Progress(
            self.progress, len(self.tasks), len(self.tasks) - len(todo)
        )
        if not todo:
            bar.started()
            self._summary()
            return self._ordered()
        # The cluster first: an unreachable scheduler leaves ``out`` untouched.
        with self._client(len(todo)) as client:
            if table is None:
                self._on(client, todo, bar)
            else:
                with folder_lock(table.folder):
                    # under the lock
                    self.rows = self._kept(table.load(self.keys, clear=True))
                    todo = [i for i, k in enumerate(self.keys) if k not in self.rows]
                    self._write(final=False)
                    try:
                        self._on(client, todo, bar)
                    except KeyboardInterrupt:
                        self._interrupted()
                        raise
                    finally:
                        self._write(final=True)
        self._summary()
        return self._ordered()

    def _client(self, n_todo: int):
        workers = self.workers
        local = (
            self.options["client"] is None
            and self.options["scheduler"] is None
            and not os.environ.get(SCHEDULER_ENV, "").strip()
        )
        if local:  # no more workers than runs to do: each costs a start-up
            workers = min(workers or usable_cores(), n_todo)
        return connect(workers=workers, announce=self.progress is True, **self.options)

    def _interrupted(self) -> None:
        if self.progress is True:
            print(
                f"interrupted: the {len(self.rows)} runs done are kept in "
                f"{self.table.shown / self.table.parquet.name}; the same call "
                "(command) again runs the others",
                file=sys.stderr,
                flush=True,
            )

    def _ordered(self) -> list[dict]:
        return [r for key in self.keys if key in self.rows for r in self.rows[key]]

    def _write(self, final: bool) -> None:
        table = self.table
        table.folder.mkdir(exist_ok=True)
        records = self._ordered()
        if self.rows or final:
            table.write(records)
        failed = sum(1 for key in self.rows if self.rows[key][0].get("error"))
        table.write_manifest(
            self.function,
            len(self.tasks),
            {"done": len(self.rows) - failed, "failed": failed},
        )
        if final:
            table.write_errors(self.failures)

    def _record(self, i: int, outcome: dict) -> list[dict]:
        key = self.keys[i]
        extra = {
            "key": key,
            "error": outcome["error"],
            "wall_time": outcome.get("wall_time"),
            "worker": outcome.get("worker"),
        }
        results = outcome.get("results") or []
        if results and self.table is not None:
            results = self.table.save_results(key, results)
        rows = []
        for row in outcome["rows"]:
            index = row.pop(RESULT_COLUMN, None)
            record = {**self.labels[i], **row, **extra}
            if self.save_results and index is not None:
                record[RESULT_COLUMN] = results[index]
            rows.append(record)
        if outcome["error"]:
            what = _describe(self.labels[i], key)
            self.failures.append((key, what, outcome["error"], outcome["traceback"]))
        for text in outcome.get("warnings", ()):
            if text not in self.warned:
                self.warned.add(text)
                if self.bar is not None:
                    self.bar.close()  # the warning on a line of its own
                what = _describe(self.labels[i], key)
                warnings.warn(f"{what}: {text}", RunWarning, stacklevel=2)
        return rows

    def _on(self, client, todo: list[int], bar: _Progress) -> None:
        from distributed import as_completed

        token = os.urandom(4).hex()
        run = partial(_execute, self.function, keep_results=self.save_results)
        futures = client.map(
            run,
            [self.tasks[i] for i in todo],
            key=[f"lwr-{self.keys[i]}-{token}" for i in todo],
            pure=False,
        )
        index = {f.key: i for f, i in zip(futures, todo, strict=True)}
        finished = set()
        bar.started()
        try:
            for batch in as_completed(futures).batches():
                for future in batch:
                    finished.add(future.key)
                    i = index[future.key]
                    outcome = _outcome(future)
                    future.release()  # the workers may forget the result
                    self.rows[self.keys[i]] = rows = self._record(i, outcome)
                    bar.update(_describe(self.labels[i], self.keys[i]), outcome, rows)
                if self.table is not None:
                    self._write(final=False)
        finally:
            bar.close()
            pending = [f for f in futures if f.key not in finished]
            if pending:
                with contextlib.suppress(Exception):
                    client.cancel(pending)

    def _summary(self) -> None:
        if self.progress is not True:
            return
        failed = [(k, w, e) for k, w, e, _ in self.failures]
        ok = sum(1 for rows in self.rows.values() if not rows[0].get("error"))
        where = ""
        if self.table is not None:
            where = f"; table in {self.table.shown / self.table.parquet.name} and .csv"
        print(
            f"{len(self.tasks)} runs: {ok} done, {len(failed)} failed{where}",
            file=sys.stderr,
            flush=True,
        )
        for key, what, error in failed:
            print(f"  failed {what} (key {key}): {error}", file=sys.stderr)
        if failed and self.table is not None:
            print(
                f"  tracebacks in {self.table.shown / self.table.errors.name}",
                file=sys.stderr,
            )


def failed_rows(rows: Iterable[dict]) -> list[dict]:
    """The rows of runs that failed (a non-empty ``error``)."""
    return [row for row in rows if row.get("error")]


__all__ = [
    "CONNECT_TIMEOUT",
    "ENGINE_COLUMNS",
    "RESULT_COLUMN",
    "SCHEDULER_ENV",
    "WORKER_CONFIG",
    "RunWarning",
    "SchedulerError",
    "check_progress",
    "check_scheduler_address",
    "connect",
    "failed_rows",
    "local_client",
    "run_records",
    "run_tasks",
    "task_key",
    "usable_cores",
    "worker_environment",
    "write_csv",
]
