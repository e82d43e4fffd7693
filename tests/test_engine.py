"""lwr_safety.engine: studies on Dask distributed.

The runs here go to a real cluster, a ``dask scheduler`` and two ``dask
worker`` processes started on 127.0.0.1 (the ``dask_scheduler`` fixture);
the task functions are in ``study_tasks`` (importable by the workers).
"""

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
import study_tasks
from helpers import TESTS_DIR, run_cli

from lwr_safety import apply_overrides, load_scenario, simulate
from lwr_safety.cli import EXIT_FAILURE, EXIT_USAGE, main
from lwr_safety.engine import (
    ENGINE_COLUMNS,
    RunWarning,
    SchedulerError,
    check_scheduler_address,
    run_tasks,
    task_key,
)
from lwr_safety.output import OutputExistsError
from lwr_safety.scenario import scenario_to_yaml
from lwr_safety.study import ROW_KEYS, row_from_result

pytestmark = pytest.mark.integration

UNTIMED = [k for k in ROW_KEYS if k != "wall_time"]


def workers_of(client) -> set[str]:
    return set(client.scheduler_info(n_workers=-1)["workers"])


def test_task_key_is_the_hash_of_the_canonical_task():
    task = {"b": [1, 2.5, None], "a": {"z": True, "y": "text"}}
    text = json.dumps(task, sort_keys=True, separators=(",", ":"))
    assert task_key(task) == hashlib.sha256(text.encode()).hexdigest()[:16]
    # The order of the keys and numpy's types do not matter; a value does.
    assert task_key({"a": {"y": "text", "z": True}, "b": [1, 2.5, None]}) == (
        task_key(task)
    )
    assert task_key({"b": np.array([1.0, 2.5])}) == task_key({"b": [1.0, 2.5]})
    assert task_key({"x": np.float64(2.5)}) == task_key({"x": 2.5})
    assert task_key({"x": 2.5}) != task_key({"x": 2.5000001})
    scenario = load_scenario("no_relaxation")
    # The YAML the scenario had before estimator.dynamic_threshold and
    # lag_window existed: at their defaults the fields are left out, so
    # older study folders resume. The same for later fields below.
    text = scenario_to_yaml(scenario)
    older = text.replace("  dynamic_threshold: false\n", "")
    older = older.replace("  lag_window: 1\n", "")
    # And before model_error.identified and observer.torque_delay (not
    # sensing.torque_delay, which is older).
    older = older.replace("  identified: false\n", "")
    observer_end = "  friction: false\n  torque_delay: false\ncontroller:"
    assert observer_end in older
    older = older.replace(observer_end, "  friction: false\ncontroller:")
    # And before the supervisor's threshold_reversal_gain, threshold_lag_gain,
    # threshold_momentum_lag_gain and momentum_lag_compensation (a null
    # residual_cutoff, like r_relax, is not written).
    zeros = "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"
    late_terms = (
        f"  threshold_reversal_gain: {zeros}\n  threshold_lag_gain: {zeros}\n"
        f"  threshold_momentum_lag_gain: {zeros}\n"
        "  momentum_lag_compensation: false\n"
    )
    assert late_terms in older
    older = older.replace(late_terms, "")
    assert len(older) < len(text.replace("  dynamic_threshold: false\n", ""))
    digest = hashlib.sha256(older.encode()).hexdigest()[:16]
    assert task_key(scenario) == digest == task_key(load_scenario("no_relaxation"))
    dynamic = apply_overrides(
        scenario, ["supervisor.threshold=dynamic", "estimator.dynamic_threshold=true"]
    )
    # Away from its default a field is in the key text.
    dynamic_text = (
        scenario_to_yaml(dynamic)
        .replace("  lag_window: 1\n", "")
        .replace("  identified: false\n", "")
        .replace(observer_end, "  friction: false\ncontroller:")
        .replace(late_terms, "")
    )
    assert task_key(dynamic) == hashlib.sha256(dynamic_text.encode()).hexdigest()[:16]
    changed = apply_overrides(scenario, ["supervisor.r_relax=3"])
    assert task_key(changed) != digest
    windowed = apply_overrides(scenario, ["estimator.lag_window=10"])
    assert task_key(windowed) != digest
    plain_dynamic = apply_overrides(scenario, ["supervisor.threshold=dynamic"])
    low_passed = apply_overrides(plain_dynamic, ["supervisor.residual_cutoff=100"])
    assert task_key(low_passed) != task_key(plain_dynamic)
    assert task_key({"scenario": changed}) != task_key({"scenario": scenario})
    with pytest.raises(TypeError, match="a task must be a Scenario or a dict"):
        task_key([1, 2])
    with pytest.raises(TypeError, match=r"task\['f'\] holds"):
        task_key({"f": object()})


def test_rows_in_task_order_with_failures_recorded(dask_client):
    tasks = [{"x": x, "fail": x == 3} for x in range(5)]
    frame = run_tasks(study_tasks.square, tasks, client=dask_client, progress=False)
    assert list(frame.columns[-4:]) == list(ENGINE_COLUMNS)
    assert list(frame["key"]) == [task_key(t) for t in tasks]
    ok = frame[frame["error"] == ""]
    assert list(ok["x"]) == [0, 1, 2, 4]
    assert list(ok["y"]) == [0, 1, 4, 16]
    failed = frame[frame["error"] != ""]
    assert len(failed) == 1
    assert failed["error"].iloc[0] == ("RuntimeError: task 3 asked to fail second line")
    assert np.isnan(failed["y"].iloc[0])  # only the key and the error
    assert set(frame["worker"]) <= workers_of(dask_client)
    assert (frame["wall_time"] >= 0).all()


def test_several_rows_per_task_and_wrong_returns(dask_client):
    tasks = [{"x": 1, "n": 3}, {"x": 2, "n": 0}, {"x": 3, "n": 2}]
    frame = run_tasks(study_tasks.several, tasks, client=dask_client, progress=False)
    assert list(frame["x"][:3]) == [1, 1, 1] and list(frame["j"][:3]) == [0, 1, 2]
    assert np.isnan(frame["x"].iloc[3])  # n = 0: one row of the added columns
    assert frame["key"].iloc[3] == task_key(tasks[1])
    assert list(frame["x"][4:]) == [3, 3]
    assert (frame["error"] == "").all()
    wrong = run_tasks(
        study_tasks.not_rows, [{"x": 1}], client=dask_client, progress=None
    )
    assert wrong["error"].iloc[0].startswith("TypeError: the task function returned")


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"tasks": [{"x": 1}, {"x": 1}]}, ValueError, ["tasks 0 and 1 are the same"]),
        ({"tasks": "abc"}, TypeError, ["tasks must be a list"]),
        ({"name": "../up"}, ValueError, ["name must be a file name", "'../up'"]),
        ({"workers": 0}, ValueError, ["workers must be a whole number", "0"]),
        ({"progress": "yes"}, TypeError, ["progress must be"]),
        ({"scheduler": "nohost"}, SchedulerError, ["'nohost'", "tcp://HOST:PORT"]),
    ],
)
def test_bad_arguments_are_refused_before_any_run(kwargs, error, words, tmp_path):
    arguments = {"tasks": [{"x": 1}], "out": tmp_path / "out", **kwargs}
    with pytest.raises(error) as info:
        run_tasks(study_tasks.square, **arguments)
    for word in words:
        assert word in str(info.value)
    assert not (tmp_path / "out").exists()


def test_a_client_and_workers_are_refused_together(dask_client):
    with pytest.raises(ValueError, match="either a client"):
        run_tasks(study_tasks.square, [{"x": 1}], client=dask_client, workers=2)


def test_scheduler_addresses():
    assert check_scheduler_address(" tcp://127.0.0.1:8786 ") == "tcp://127.0.0.1:8786"
    for bad in ["", "tcp://host", "127.0.0.1", None]:
        with pytest.raises(SchedulerError, match="not a Dask scheduler address"):
            check_scheduler_address(bad)


def test_table_is_written_and_a_rerun_runs_only_what_is_missing(dask_client, tmp_path):
    out = tmp_path / "study"
    folder = tmp_path / "calls"
    folder.mkdir()
    tasks = [{"x": x, "sleep": 0.0, "folder": str(folder)} for x in range(3)]
    first = run_tasks(
        study_tasks.logged_sleep, tasks, out=out, name="t", client=dask_client
    )
    stored = pq.read_table(out / "t.parquet").to_pandas()
    assert list(stored["key"]) == list(first["key"])
    assert list(stored["x"]) == [0, 1, 2] and list(stored["pid"]) == list(first["pid"])
    csv = (out / "t.csv").read_text().splitlines()
    assert csv[0] == "x,pid,key,error,wall_time [s],worker"
    assert len(csv) == 4
    assert json.loads((out / "study.json").read_text())["tables"]["t"]["done"] == 3
    # Two more tasks: only they run; the rows done are kept as they were.
    more = [*tasks, *({"x": x, "sleep": 0.0, "folder": str(folder)} for x in (3, 4))]
    second = run_tasks(
        study_tasks.logged_sleep, more, out=out, name="t", client=dask_client
    )
    assert sorted(x for x, _ in study_tasks.calls(folder)) == [0, 1, 2, 3, 4]
    assert list(second["x"]) == [0, 1, 2, 3, 4]
    assert list(second["wall_time"][:3]) == list(first["wall_time"])
    assert len(pq.read_table(out / "t.parquet")) == 5
    # Runs of another study in the same table are not mixed with these.
    with pytest.raises(OutputExistsError, match="holds 4 run"):
        run_tasks(
            study_tasks.logged_sleep, tasks[:1], out=out, name="t", client=dask_client
        )
    again = run_tasks(
        study_tasks.logged_sleep,
        tasks[:1],
        out=out,
        name="t",
        client=dask_client,
        force=True,
    )
    assert len(again) == 1 and len(pq.read_table(out / "t.parquet")) == 1


def test_a_failed_run_is_run_again_by_a_rerun(dask_client, tmp_path):
    out = tmp_path / "study"
    tasks = [{"x": 1}, {"x": 2, "fail": True}]
    first, rerun = (
        run_tasks(
            study_tasks.square, tasks, out=out, client=dask_client, progress=False
        )
        for _ in range(2)
    )
    assert list(first["error"] != "") == [False, True]
    log = (out / "study_errors.log").read_text()
    assert "RuntimeError: task 2 asked to fail" in log and "Traceback" in log
    # The failed task, run again (still failing: one row); the other kept.
    assert len(rerun) == 2 and rerun["error"].iloc[1].startswith("RuntimeError")
    assert rerun["wall_time"].iloc[0] == first["wall_time"].iloc[0]
    assert rerun["wall_time"].iloc[1] != first["wall_time"].iloc[1]


@pytest.mark.slow
def test_a_worker_killed_mid_run_has_its_run_done_again(dask_client, tmp_path):
    tasks = [{"x": x, "sleep": 3.0, "folder": str(tmp_path)} for x in range(4)]
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(
            frame=run_tasks(
                study_tasks.logged_sleep, tasks, client=dask_client, progress=False
            )
        )
    )
    thread.start()
    pid_file = tmp_path / "0.pid"
    deadline = time.monotonic() + 120
    while not pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    killed = int(pid_file.read_text())
    os.kill(killed, signal.SIGKILL)  # a worker process, mid-run of task 0
    thread.join(timeout=300)
    assert not thread.is_alive()
    frame = result["frame"]
    assert list(frame["x"]) == [0, 1, 2, 3]  # every row, once each
    assert (frame["error"] == "").all()
    assert frame["key"].is_unique
    assert frame["pid"].iloc[0] != killed
    runs_of_0 = [pid for x, pid in study_tasks.calls(tmp_path) if x == 0]
    assert runs_of_0[0] == killed and len(runs_of_0) == 2


@pytest.mark.slow
def test_ctrl_c_keeps_the_rows_done_and_the_study_resumes(dask_scheduler, tmp_path):
    out = tmp_path / "study"
    folder = tmp_path / "calls"
    folder.mkdir()
    script = (
        "import sys, study_tasks\n"
        "from lwr_safety.engine import run_tasks\n"
        f"folder = {str(folder)!r}\n"
        "tasks = [{'x': x, 'sleep': 0.5, 'folder': folder} for x in range(8)]\n"
        "try:\n"
        f"    run_tasks(study_tasks.logged_sleep, tasks, out={str(out)!r}, "
        f"scheduler={dask_scheduler!r})\n"
        "except KeyboardInterrupt:\n"
        "    sys.exit(130)\n"
    )
    driver = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=TESTS_DIR,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if pq.read_table(out / "study.parquet").num_rows >= 2:
                break
        except OSError:
            pass
        time.sleep(0.05)
    driver.send_signal(signal.SIGINT)
    _, stderr = driver.communicate(timeout=120)
    assert driver.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    kept = pq.read_table(out / "study.parquet").to_pandas()
    assert 2 <= len(kept) < 8
    assert (kept["error"] == "").all() and kept["key"].is_unique
    from distributed import Client

    tasks = [{"x": x, "sleep": 0.5, "folder": str(folder)} for x in range(8)]
    with Client(dask_scheduler) as client:
        frame = run_tasks(
            study_tasks.logged_sleep, tasks, out=out, client=client, progress=False
        )
    assert list(frame["x"]) == list(range(8))
    assert (frame["error"] == "").all()
    called = [x for x, _ in study_tasks.calls(folder)]
    for x in kept["x"]:
        assert called.count(x) == 1  # done before Ctrl-C: not run again
    assert sorted(set(called)) == list(range(8))


def short(name):
    return apply_overrides(load_scenario(name), ["simulator.duration=0.45"])


@pytest.mark.slow
def test_cli_sweep_on_an_external_cluster_equals_a_sequential_run(
    dask_scheduler, dask_client, tmp_path
):
    out = tmp_path / "sweep"
    values = ["2.5", "4"]
    proc = run_cli(
        "sweep",
        "orientation_relaxation",
        "supervisor.r_relax",
        *values,
        "--set",
        "simulator.duration=0.45",
        "--scheduler",
        dask_scheduler,
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert f"the cluster at {dask_scheduler}" in proc.stderr
    assert "2 runs: 2 done, 0 failed" in proc.stderr
    rows = pq.read_table(out / "sweep.parquet").to_pylist()
    assert [r["value"] for r in rows] == [2.5, 4.0]
    assert {r["worker"] for r in rows} <= workers_of(dask_client)
    base = short("orientation_relaxation")
    for row, value in zip(rows, values, strict=True):
        direct = simulate(apply_overrides(base, [f"supervisor.r_relax={value}"]))
        expected = row_from_result(direct, "supervisor.r_relax", float(value))
        for key in UNTIMED:
            assert row[key] == expected[key], key
    assert "RELAXED" in rows[0]["modes_visited"]  # a run that did something
    assert (out / "sweep.png").stat().st_size > 0
    assert load_scenario(out / "scenario.yaml") == base


def test_cli_failed_run_is_a_row_and_exit_1(dask_scheduler, tmp_path, capsys):
    out = tmp_path / "sweep"
    status = main(
        [
            "sweep",
            "no_relaxation",
            "trajectory.length",
            "0.89",
            "3",  # out of the arm's reach: refused when the run starts
            "--set",
            "simulator.duration=0.05",
            "--scheduler",
            dask_scheduler,
            "--out",
            str(out),
        ]
    )
    stderr = capsys.readouterr().err
    assert status == EXIT_FAILURE, stderr
    assert "Traceback" not in stderr
    assert "2 runs: 1 done, 1 failed" in stderr
    last = stderr.splitlines()[-1]
    assert last.startswith("lwr-safety: error: 1 of 2 runs failed")
    assert "trajectory.length=3" in last and "reach" in last
    rows = pq.read_table(out / "sweep.parquet").to_pylist()
    assert [r["value"] for r in rows] == [0.89, 3.0]
    assert rows[0]["error"] == "" and rows[0]["peak_contact_force"] is not None
    assert "reach" in rows[1]["error"] and rows[1]["peak_contact_force"] is None
    assert "Traceback" in (out / "sweep_errors.log").read_text()


@pytest.mark.parametrize(
    "args, env, words",
    [
        (["--scheduler", "tcp://127.0.0.1:1"], {}, ["cannot reach", "127.0.0.1:1"]),
        ([], {"LWR_SAFETY_SCHEDULER": "nohost"}, ["'nohost'", "tcp://HOST:PORT"]),
        (["--scheduler", "tcp://127.0.0.1:1", "--jobs", "2"], {}, ["--jobs"]),
    ],
)
def test_cli_scheduler_errors_are_one_line_exit_2(
    args, env, words, tmp_path, monkeypatch, capsys
):
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    out = tmp_path / "out"
    status = main(
        ["sweep", "no_relaxation", "supervisor.hold_time", "0", "--out", str(out)]
        + args
    )
    assert status == EXIT_USAGE
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("lwr-safety: error: "), lines
    for word in words:
        assert word in lines[0]
    assert not out.exists()  # nothing written


def test_a_runs_warnings_are_shown_once_by_the_driver(dask_client):
    tasks = [{"x": x} for x in range(3)]
    with pytest.warns(RunWarning) as caught:
        frame = run_tasks(study_tasks.warns, tasks, client=dask_client, progress=False)
    assert list(frame["x"]) == [0, 1, 2]
    texts = [str(w.message) for w in caught if w.category is RunWarning]
    assert len(texts) == 1
    assert texts[0].endswith("UserWarning: the same set-up remark")


def _worker_settings():
    import dask

    from lwr_safety.engine import WORKER_CONFIG

    return {key: dask.config.get(key) for key in WORKER_CONFIG}


def test_workers_run_without_the_threads_that_take_the_gil(dask_client):
    """The variables of worker_environment reach a ``dask worker``'s config,
    and a local cluster's workers start with WORKER_CONFIG: no profiler,
    slow ticks and monitors."""
    import dask

    from lwr_safety.engine import WORKER_CONFIG, local_client

    expected = dict(WORKER_CONFIG)
    assert expected["distributed.worker.profile.enabled"] is False
    for settings in dask_client.run(_worker_settings).values():
        assert settings == expected
    # The defaults of this process differ: the settings came from the variables.
    assert dask.config.get("distributed.worker.profile.enabled") is True
    client = local_client(1)
    try:
        (settings,) = client.run(_worker_settings).values()
        assert settings == expected
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
