"""lwr_safety.study: sweeps, the comparison of strategies and the sweep verbs.

The runs are short (0.45 s): through the first strike of link 4 on the sphere
at t = 0.40 s, so that every reaction is exercised. They run on the test
session's Dask cluster (the ``dask_client`` fixture), the CLI's on a local
cluster of their own.
"""

import csv

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import run_cli
from matplotlib.figure import Figure

from lwr_safety import apply_overrides, load_scenario, simulate, study
from lwr_safety.cli import EXIT_USAGE
from lwr_safety.metrics import position_error
from lwr_safety.scenario import ScenarioError
from lwr_safety.study import (
    ISO_TS_15066_UPPER_ARM_ELBOW,
    ROW_KEYS,
    STRATEGIES,
    check_jobs,
    compare_strategies,
    format_table,
    plot_sweep,
    row_from_result,
    strategy_scenarios,
    sweep,
    sweep_scenarios,
    write_table,
)

pytestmark = pytest.mark.integration

SHORT = "simulator.duration=0.45"
UNTIMED = [k for k in ROW_KEYS if k != "wall_time"]


def short(name):
    return apply_overrides(load_scenario(name), [SHORT])


def same_metrics(row, result):
    """The row holds exactly the run's metrics."""
    for key in UNTIMED:
        if key in result.metrics:
            assert row[key] == result.metrics[key], key
    impacts = result.metrics["impacts"]
    first = impacts[0]["detection_delay"] if impacts else None
    assert row["first_impact_detection_delay"] == first


@pytest.fixture(scope="module")
def compare_rows(dask_client):
    return compare_strategies(short("no_relaxation"), client=dask_client)


@pytest.fixture(scope="module")
def reflex_run():
    return simulate(short("reflex"))


@pytest.fixture(scope="module")
def relax_sweep(compare_rows, dask_client):
    """orientation_relaxation with r_relax above the peak residual, then 3 Nm."""
    no_relax = compare_rows[0]
    above = 2.0 * no_relax["peak_residual_max"]
    values = [above, 3.0]
    rows = sweep(
        short("orientation_relaxation"),
        "supervisor.r_relax",
        values,
        client=dask_client,
    )
    return values, rows


def test_sweep_scenarios_override_one_field_in_order():
    base = load_scenario("orientation_relaxation")
    values = [2.5, "4", "null", 6]
    copies = sweep_scenarios(base, "supervisor.r_relax", values)
    assert [c.supervisor.r_relax for c in copies] == [2.5, 4.0, None, 6.0]
    for c in copies:
        assert c.obstacle == base.obstacle and c.controller == base.controller
    assert base.supervisor.r_relax == 3.0  # the base is not changed


def test_a_number_sets_every_element_of_a_vector_field():
    copies = sweep_scenarios("no_relaxation", "observer.K_I", ["50", 20.0])
    assert copies[0].observer.K_I == [50.0] * 7
    assert copies[1].observer.K_I == [20.0] * 7
    full = sweep_scenarios("no_relaxation", "observer.K_I", [[1, 2, 3, 4, 5, 6, 7]])
    assert full[0].observer.K_I == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]


@pytest.mark.parametrize(
    "field, values",
    [
        ("supervisor.r_relx", [3.0]),
        ("supervisor.r_abort", [5.0, 2.0]),  # must exceed r_relax = 3 Nm
        ("supervisor.r_relax", ["abc"]),
        ("observer.K_I", [-1.0]),
        ("supervisor.r_relax", []),
    ],
)
def test_bad_field_or_value_names_the_field(field, values):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        sweep("task_abort", field, values)


def test_strategies_share_the_base_and_take_only_their_reaction():
    base = apply_overrides(load_scenario("no_relaxation"), ["obstacle.radius=0.05"])
    copies = strategy_scenarios(base)
    assert [c.name for c in copies] == list(STRATEGIES)
    for copy in copies:
        shipped = load_scenario(copy.name)
        assert copy.obstacle == base.obstacle
        assert copy.trajectory == base.trajectory
        assert copy.supervisor.strategy == shipped.supervisor.strategy
        assert copy.supervisor.r_relax == shipped.supervisor.r_relax
        assert copy.supervisor.r_abort == shipped.supervisor.r_abort


def test_sweep_rows_are_the_direct_runs_in_order(relax_sweep, compare_rows):
    values, rows = relax_sweep
    assert [r["value"] for r in rows] == values
    assert all(r["field"] == "supervisor.r_relax" for r in rows)
    assert all(list(r)[: len(ROW_KEYS) - 1] == UNTIMED for r in rows)
    assert all(r["error"] == "" and r["wall_time"] > 0 for r in rows)
    assert rows[1]["overrides"] == "supervisor.r_relax=3.0"
    # The rows of a sequential run, one simulate after another, here.
    base = short("orientation_relaxation")
    for row, value in zip(rows, values, strict=True):
        direct = simulate(apply_overrides(base, [f"supervisor.r_relax={value}"]))
        same_metrics(row, direct)
        expected = row_from_result(direct, "supervisor.r_relax", value)
        for key in UNTIMED:
            assert row[key] == expected[key], key
    # r_relax = 3 Nm is the shipped orientation_relaxation: the same run.
    for key in UNTIMED[3:]:
        assert rows[1][key] == compare_rows[1][key], key


def test_progress_is_called_once_per_run(relax_sweep, dask_client):
    values, rows = relax_sweep
    finished = []
    again = sweep(
        short("orientation_relaxation"),
        "supervisor.r_relax",
        values,
        progress=lambda k, n, row: finished.append((k, n, row["value"])),
        client=dask_client,
    )
    assert [k for k, _, _ in finished] == [1, 2] and {n for _, n, _ in finished} == {2}
    assert sorted(v for _, _, v in finished) == sorted(values)
    for ours, theirs in zip(again, rows, strict=True):
        for key in UNTIMED:
            assert ours[key] == theirs[key], key


def test_a_failing_run_is_a_row_and_the_others_go_on(dask_client, tmp_path):
    # 3 m of line is out of the arm's reach: simulate refuses it as it starts.
    rows = sweep(
        apply_overrides(load_scenario("no_relaxation"), ["simulator.duration=0.05"]),
        "trajectory.length",
        [0.89, 3.0],
        client=dask_client,
        out=tmp_path / "out",
    )
    assert rows[0]["error"] == "" and rows[0]["peak_contact_force"] == 0.0
    assert rows[1]["error"].startswith("ScenarioError: ")
    assert "trajectory.length" in rows[1]["error"] and "reach" in rows[1]["error"]
    assert rows[1]["value"] == 3.0 and rows[1]["field"] == "trajectory.length"
    labels = ("scenario", "field", "value", "sensing_seed", "model_error_seed")
    assert all(rows[1][k] is None for k in UNTIMED if k not in labels)
    assert rows[1]["sensing_seed"] == 0 and rows[1]["model_error_seed"] == 0
    assert study.failed_rows(rows) == [rows[1]]
    text = format_table(rows)  # a failed run's metrics are "-"
    assert text.splitlines()[2].split()[:3] == ["3", "-", "-"]
    assert plot_sweep(rows).axes  # the failed row left out of each panel
    table = pq.read_table(tmp_path / "out" / "sweep.parquet").to_pylist()
    assert [r["error"] for r in table] == [r["error"] for r in rows]


def test_save_results_keeps_each_runs_result(dask_client, tmp_path):
    from lwr_safety.results import SimulationResult

    base = apply_overrides(load_scenario("no_relaxation"), ["simulator.duration=0.05"])
    values = [0.0, 0.002]
    rows = sweep(
        base,
        "supervisor.hold_time",
        values,
        client=dask_client,
        out=tmp_path / "out",
        save_results=True,
    )
    for row, value in zip(rows, values, strict=True):
        assert row["result"] == f"sweep_runs/{row['key']}"
        saved = SimulationResult.load(tmp_path / "out" / row["result"])
        assert saved.scenario.supervisor.hold_time == value
        assert saved.metrics["peak_position_error"] == row["peak_position_error"]
    # Without out, the rows hold the results themselves.
    rows = sweep(
        base, "supervisor.hold_time", values[:1], client=dask_client, save_results=True
    )
    assert isinstance(rows[0]["result"], SimulationResult)
    assert rows[0]["result"].scenario.supervisor.hold_time == 0.0


def test_the_same_run_twice_is_refused():
    with pytest.raises(ScenarioError, match="give the same run"):
        sweep("orientation_relaxation", "supervisor.r_relax", [3.0, "3.0"])


def test_no_strategies_is_no_rows():
    assert compare_strategies("no_relaxation", strategies=[]) == []
    assert compare_strategies("no_relaxation", strategies=[], jobs=2) == []


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True, "2", None])
def test_jobs_must_be_a_whole_number_of_at_least_one(jobs):
    with pytest.raises(
        ValueError, match=f"jobs must be a whole number >= 1, not {jobs!r}"
    ):
        check_jobs(jobs)
    if jobs is not None:  # None: the default, one worker per core
        with pytest.raises(ValueError, match="jobs"):
            sweep("orientation_relaxation", "supervisor.r_relax", [3.0], jobs=jobs)


def test_jobs_with_a_client_is_refused(dask_client):
    with pytest.raises(ValueError, match="either a client"):
        sweep(
            "orientation_relaxation",
            "supervisor.r_relax",
            [3.0],
            jobs=2,
            client=dask_client,
        )


def test_relaxation_happens_only_below_the_peak_residual(relax_sweep, compare_rows):
    (above, low), (row_above, row_low) = relax_sweep
    no_relax = compare_rows[0]
    assert above > no_relax["peak_residual_max"] > low
    # Never crossed, the threshold changes nothing: test 1's run.
    assert "RELAXED" not in row_above["modes_visited"]
    for key in UNTIMED[3:]:
        assert row_above[key] == no_relax[key], key
    # Crossed, the orientation task is dropped: its error grows.
    assert "RELAXED" in row_low["modes_visited"]
    assert row_low["peak_residual_max"] > low
    assert (
        row_low["peak_orientation_geodesic_deg"]
        > no_relax["peak_orientation_geodesic_deg"]
    )


def test_compare_rows_follow_the_strategies(compare_rows, reflex_run):
    assert [r["value"] for r in compare_rows] == list(STRATEGIES)
    assert [r["scenario"] for r in compare_rows] == list(STRATEGIES)
    # The reflex strategy on no_relaxation's geometry is the shipped reflex.
    same_metrics(compare_rows[3], reflex_run)
    by_name = {r["value"]: r for r in compare_rows}
    assert "ABORTED" in by_name["task_abort"]["modes_visited"]
    assert not by_name["no_relaxation"]["task_abandoned"]
    assert not by_name["orientation_relaxation"]["task_abandoned"]
    assert by_name["task_abort"]["task_abandoned"]


def test_reflex_abandons_the_task_at_the_first_detection(compare_rows, reflex_run):
    row = compare_rows[3]
    assert "REFLEX" in row["modes_visited"] and "RELAXED" not in row["modes_visited"]
    assert row["task_abandoned"]
    assert row["abort_time"] == row["first_detection_time"]
    logs = reflex_run.logs
    e_p = np.linalg.norm(position_error(logs), axis=1)
    k_abort = int(np.searchsorted(logs["time"], row["abort_time"]))
    # The reference moves on, the arm does not follow: the error grows.
    assert e_p[-1] > 3.0 * e_p[k_abort]
    assert row["final_position_error"] > compare_rows[0]["final_position_error"]


def test_iso_column_is_the_transient_limit(compare_rows, relax_sweep):
    limits = ISO_TS_15066_UPPER_ARM_ELBOW
    for row in compare_rows + relax_sweep[1]:
        assert row["within_iso_transient_elbow"] == (
            row["peak_contact_force"] <= limits["transient_force"]
        )


def test_write_table_reads_back(compare_rows, tmp_path):
    path = write_table(compare_rows, tmp_path / "t.csv")
    with path.open(newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(compare_rows)
    assert [r["value"] for r in table] == list(STRATEGIES)
    for line, row in zip(table, compare_rows, strict=True):
        assert float(line["peak_contact_force [N]"]) == row["peak_contact_force"]
        assert line["modes_visited"].split(";") == row["modes_visited"]
    text = format_table(compare_rows)
    assert len(text.splitlines()) == 1 + len(compare_rows)


def test_plot_sweep_draws_the_iso_limits(relax_sweep, compare_rows):
    values, rows = relax_sweep
    fig = plot_sweep(rows, "value", ["peak_contact_force", "peak_position_error"])
    assert isinstance(fig, Figure)
    force_ax, error_ax = fig.axes[:2]
    lines = {ln.get_gid(): ln for ln in force_ax.get_lines()}
    assert lines["iso_transient"].get_ydata()[0] == 300.0
    assert lines["iso_quasi_static"].get_ydata()[0] == 150.0
    x, y = lines["metric"].get_data()
    assert list(x) == values
    assert list(y) == [r["peak_contact_force"] for r in rows]
    assert not any(ln.get_gid() == "iso_transient" for ln in error_ax.get_lines())
    fig = plot_sweep(compare_rows)  # categorical x: one tick per strategy
    labels = [t.get_text() for t in fig.axes[-1].get_xticklabels()]
    assert labels == list(STRATEGIES)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["orientation_relaxation", "supervisor.r_relx", "3"], "'supervisor.r_relx'"),
        (["task_abort", "supervisor.r_abort", "5", "2"], "'supervisor.r_abort'"),
        (["orientation_relaxation", "supervisor.r_relax", "abc"], "'abc'"),
    ],
)
def test_cli_sweep_bad_input_is_one_line_exit_2(args, fragment, tmp_path):
    proc = run_cli("sweep", *args, "--out", str(tmp_path / "out"))
    assert proc.returncode == EXIT_USAGE, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("lwr-safety: error: ")
    assert fragment in lines[0]
    assert proc.stdout == ""
    assert not (tmp_path / "out").exists()  # refused before any run


@pytest.mark.parametrize("jobs", ["0", "x", "1.5"])
def test_cli_bad_jobs_is_a_usage_error(jobs, tmp_path):
    proc = run_cli("sweep", "no_relaxation", "observer.K_I", "50", "--jobs", jobs)
    assert proc.returncode == EXIT_USAGE, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1].endswith(
        f"error: argument --jobs: must be a whole number >= 1, not '{jobs}'"
    )


@pytest.mark.slow
def test_cli_sweep_writes_table_and_figure(tmp_path):
    out = tmp_path / "sweep"
    proc = run_cli(
        "sweep",
        "no_relaxation",
        "observer.K_I",
        "50",
        "100",
        "--set",
        "simulator.duration=0.03",
        "--out",
        str(out),
        "--jobs",
        "1",
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    with (out / "sweep.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["value"] for r in table] == ["50", "100"]
    assert all(r["field"] == "observer.K_I" for r in table)
    assert (out / "sweep.png").stat().st_size > 0
    assert "observer.K_I" in proc.stdout.splitlines()[0]
    stored = pq.read_table(out / "sweep.parquet").to_pylist()
    assert [r["key"] for r in stored] == [r["key"] for r in table]
    assert [repr(r["peak_residual_max"]) for r in stored] == [
        r["peak_residual_max [Nm]"] for r in table
    ]
    # The same command again: nothing to run, the same table.
    again = run_cli(*proc.args[3:-3])  # no --jobs 1 --quiet
    assert again.returncode == 0, again.stderr
    assert "2 of 2 runs done already" in again.stderr
    assert pq.read_table(out / "sweep.parquet").to_pylist() == stored


@pytest.mark.slow
def test_cli_compare_writes_one_row_per_strategy(tmp_path, dask_scheduler):
    proc = run_cli(
        "compare",
        "--set",
        "simulator.duration=0.03",
        "--out",
        str(tmp_path),
        env={"LWR_SAFETY_SCHEDULER": dask_scheduler},
    )
    assert proc.returncode == 0, proc.stderr
    assert f"runs on the cluster at {dask_scheduler}" in proc.stderr
    with (tmp_path / "compare.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["value"] for r in table] == list(STRATEGIES)
    assert (tmp_path / "compare.png").stat().st_size > 0


@pytest.mark.parametrize(
    "call, error, words",
    [
        (
            lambda: sweep("task_abort", "supervisor.r_abort", "5"),
            ScenarioError,
            ["values must be a list", "'5'"],
        ),
        (lambda: sweep("task_abort", 3, [5.0]), ScenarioError, ["field must be", "3"]),
        (
            lambda: sweep(42, "supervisor.r_abort", [5.0]),
            ScenarioError,
            ["scenario must be a Scenario", "42"],
        ),
        (
            lambda: sweep("task_abort", "supervisor.r_abort", [5.0], progress="x"),
            TypeError,
            ["progress must be", "'x'"],
        ),
        (
            lambda: compare_strategies("no_relaxation", strategies="reflex"),
            ScenarioError,
            ["strategies must be a list", "'reflex'"],
        ),
        (lambda: compare_strategies(None), ScenarioError, ["base must be", "None"]),
        (
            lambda: plot_sweep([{"value": 1.0}], "value", ["no_such_metric"]),
            ValueError,
            ["y_keys", "'no_such_metric'", "value"],
        ),
        (lambda: plot_sweep([{"value": 1.0}], "nope"), ValueError, ["x_key", "'nope'"]),
        (lambda: write_table(["row"], "unused.csv"), TypeError, ["rows must be dicts"]),
    ],
)
def test_study_functions_refuse_bad_arguments(call, error, words):
    with pytest.raises(error) as info:
        call()
    for word in words:
        assert word in str(info.value), str(info.value)


def test_rows_hold_the_seeds_of_their_runs(dask_client):
    # Two model-error draws of the same scene: the rows name the seed that
    # drew each, and the draws differ (the residual's peak with them).
    base = apply_overrides(
        load_scenario("no_relaxation"),
        [SHORT, "model_error.inertia=0.1", "sensing.seed=4"],
    )
    rows = sweep(base, "model_error.seed", [3, 8], client=dask_client)
    assert [r["model_error_seed"] for r in rows] == [3, 8]
    assert [r["sensing_seed"] for r in rows] == [4, 4]
    assert rows[0]["peak_residual_max"] != rows[1]["peak_residual_max"]


def test_a_resumed_study_gives_its_kept_rows_the_seed_columns(dask_client, tmp_path):
    # A folder whose kept rows lack the seed columns.
    import pyarrow as pa

    base = apply_overrides(load_scenario("no_relaxation"), ["simulator.duration=0.05"])
    out = tmp_path / "out"
    sweep(base, "supervisor.r_relax", [3.0], client=dask_client, out=out)
    path = out / "sweep.parquet"
    table = pq.read_table(path)
    table = table.drop_columns(["sensing_seed", "model_error_seed"])
    pq.write_table(pa.Table.from_pylist(table.to_pylist()), path)
    rows = sweep(base, "supervisor.r_relax", [3.0, 4.0], client=dask_client, out=out)
    assert [r["sensing_seed"] for r in rows] == [0, 0]
    assert [r["model_error_seed"] for r in rows] == [0, 0]
    assert [r["value"] for r in rows] == [3.0, 4.0]
    with open(out / "sweep.csv") as f:
        assert all(r["sensing_seed"] == "0" for r in csv.DictReader(f))
