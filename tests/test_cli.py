"""The ``lwr-safety`` command line: outputs, exit codes and one-line errors."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import run_cli

from lwr_safety import cli
from lwr_safety.formatting import UNITS
from lwr_safety.modes import Mode, Transition
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import scenario_dir

pytestmark = pytest.mark.integration

SHORT = "simulator.duration=0.03"


def assert_one_line_error(proc, *fragments):
    assert proc.returncode == cli.EXIT_USAGE, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("lwr-safety: error: ")
    for fragment in fragments:
        assert fragment in lines[0]
    assert proc.stdout == ""


def test_list_shows_every_shipped_scenario_with_its_description():
    proc = run_cli("list")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    files = sorted(scenario_dir().glob("*.yaml"))
    assert len(lines) == len(files)
    for line, path in zip(lines, files, strict=True):
        # The description as written in the YAML file itself.
        match = re.search(r'^description:\s*"(.*)"\s*$', path.read_text(), re.M)
        assert match, path
        name, description = line.split(None, 1)
        assert name == path.stem
        assert description.strip() == match.group(1)


def test_no_command_is_a_usage_error():
    proc = run_cli()
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr


def test_unknown_scenario():
    proc = run_cli("simulate", "no_such_scenario")
    assert_one_line_error(proc, "unknown scenario 'no_such_scenario'", "no_relaxation")


def test_missing_yaml_file(tmp_path):
    proc = run_cli("simulate", str(tmp_path / "missing.yaml"))
    assert_one_line_error(proc, "scenario file not found", "missing.yaml")


def test_bad_yaml_syntax_is_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("supervisor: {r_relax: [1,\n")
    proc = run_cli("simulate", str(bad))
    assert_one_line_error(proc, "not valid YAML", str(bad))


def test_yaml_with_unknown_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("supervisor:\n  r_relaks: 3\n")
    proc = run_cli("simulate", str(bad))
    assert_one_line_error(proc, "supervisor.r_relaks", "unknown")


@pytest.mark.parametrize(
    "override, fragments",
    [
        ("supervisor.r_relax", ("expected FIELD=VALUE",)),
        ("supervisor.no_such_field=1", ("supervisor.no_such_field", "unknown")),
        ("supervisor.r_relax=abc", ("supervisor.r_relax", "expected a number")),
        ("supervisor.r_relax=0.5", ("supervisor.r_relax", "must exceed every r_low")),
        ("observer.K_I=[1,2]", ("observer.K_I", "expected 7 values")),
        ("simulator.duration=-1", ("simulator.duration",)),
        ("simulator.integrator=euler", ("simulator.integrator", "not one of")),
    ],
)
def test_bad_override(override, fragments, tmp_path):
    proc = run_cli(
        "simulate", "no_relaxation", "--set", override, "--out", str(tmp_path)
    )
    assert_one_line_error(proc, *fragments)
    assert list(tmp_path.iterdir()) == []


def test_output_folder_that_is_a_file(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    proc = run_cli("simulate", "no_relaxation", "--set", SHORT, "--out", str(blocker))
    assert_one_line_error(proc, "a_file", "not a folder")
    assert blocker.read_text() == "not a folder"


def test_output_folder_below_a_file(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = blocker / "results"
    proc = run_cli("simulate", "no_relaxation", "--set", SHORT, "--out", str(out))
    assert_one_line_error(proc, "cannot write to output folder", str(out))


def test_reproduce_into_a_file_is_an_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = run_cli("reproduce", "--out", str(blocker), "--no-html", "--set", SHORT)
    assert_one_line_error(proc, "not a folder")


def test_reproduce_with_unknown_scenario(tmp_path):
    proc = run_cli("reproduce", "--out", str(tmp_path / "out"), "--only", "nope")
    assert_one_line_error(proc, "unknown scenario 'nope'")
    assert not (tmp_path / "out").exists()


def test_simulate_saves_the_result_and_prints_its_metrics(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(
        "simulate",
        "task_abort",
        "--set",
        SHORT,
        "--set",
        "supervisor.r_abort=5",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    result = SimulationResult.load(out)
    # The overrides reached the run.
    assert result.scenario.supervisor.r_abort == 5.0
    assert result.logs["time"][-1] == pytest.approx(0.03)
    # Every metric is printed, with its unit, and the value is the saved one.
    for key, value in result.metrics.items():
        if isinstance(value, float) and not key.startswith("saturated"):
            assert UNITS[key], key  # every float but a fraction has a unit
        if key == "impacts":
            continue
        unit = UNITS[key]
        line = next(ln for ln in proc.stdout.splitlines() if ln.split()[:1] == [key])
        if isinstance(value, float):
            printed = float(line.split()[1])
            assert printed == pytest.approx(value, rel=1e-3, abs=1e-12)
            assert line.rstrip().endswith(f" {unit}" if unit else line.split()[1])
    assert str(out) in proc.stdout
    # Progress in simulated time went to stderr, reaching the end.
    assert "t =  0.030 / 0.030 s" in proc.stderr
    # result.json is plain JSON with the same metrics.
    payload = json.loads((out / "result.json").read_text())
    assert payload["metrics"]["num_impacts"] == result.metrics["num_impacts"]
    assert np.isfinite(result.logs["q"]).all()


def test_simulate_default_folder_is_results_name(tmp_path):
    proc = run_cli("simulate", "no_relaxation", "--set", SHORT, "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "results" / "no_relaxation" / "logs.npz").is_file()
    # --quiet: no progress bar.
    assert "t = " not in proc.stderr


def test_simulate_writes_a_self_contained_html(tmp_path):
    html = tmp_path / "anim" / "run.html"
    proc = run_cli(
        "simulate",
        "no_relaxation",
        "--set",
        SHORT,
        "--out",
        str(tmp_path / "r"),
        "--html",
        str(html),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    text = html.read_text()
    assert len(text) > 100_000  # three.js and the scene are inlined
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']https?:", text, re.I)


def test_format_metrics_lists_impacts():
    metrics = {
        "peak_contact_force": 12.5,
        "num_impacts": 1,
        "abort_time": None,
        "links_hit": ["link 4"],
        "impacts": [
            {
                "start": 0.25,
                "end": 0.3,
                "peak_force": 12.5,
                "speed": 1.5,
                "links": ["link 4"],
            }
        ],
    }
    metrics |= {"peak_residual": [1.5, 0.25], "undetected_impacts": 0, "modes": []}
    text = cli.format_metrics(metrics)
    assert "12.5 N" in text
    assert re.search(r"abort_time\s+-$", text, re.M)
    assert re.search(r"1\s+0.250\s+0.300\s+12.50\s+1.500\s+link 4", text)
    assert re.search(r"peak_residual\s+\[1.5, 0.25\] Nm$", text, re.M)
    assert re.search(r"undetected_impacts\s+0$", text, re.M)
    assert re.search(r"modes\s+-$", text, re.M)  # an empty list


def test_format_transitions_one_line_each():
    transitions = [
        Transition(0.25, Mode.NOMINAL, Mode.REACTING, 3, -2.5, "CD > 1"),
        Transition(0.3125, Mode.REACTING, Mode.ABORTED, 0, 4.75, "r_CD > r_abort"),
    ]
    lines = cli.format_transitions(transitions).splitlines()
    assert lines == [
        "  t = 0.250 s  NOMINAL -> REACTING (r_4 = -2.5 Nm)  CD > 1",
        "  t = 0.312 s  REACTING -> ABORTED (r_1 = 4.75 Nm)  r_CD > r_abort",
    ]
    assert cli.format_transitions([]) == "  (none)"


def test_simulate_with_live_meshcat_does_not_wait_without_a_terminal(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lwr_safety",
            "simulate",
            "no_relaxation",
            "--set",
            SHORT,
            "--out",
            str(tmp_path),
            "--meshcat",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^Meshcat: http://\S+", proc.stderr, re.M)
    assert (tmp_path / "logs.npz").is_file()


def test_html_path_that_is_a_folder_is_refused_before_the_run(tmp_path):
    proc = run_cli(
        "simulate",
        "no_relaxation",
        "--html",
        str(tmp_path),
        "--out",
        str(tmp_path / "r"),
    )
    assert_one_line_error(proc, "--html", "folder")
    assert not (tmp_path / "r").exists()


def test_a_result_folder_named_like_a_scenario_does_not_shadow_it(tmp_path):
    # As after `lwr-safety reproduce --out .`: a task_abort/ result folder.
    (tmp_path / "task_abort").mkdir()
    (tmp_path / "task_abort" / "result.json").write_text("{}")
    proc = run_cli(
        "simulate",
        "task_abort",
        "--set",
        SHORT,
        "--out",
        "run",
        "--quiet",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert SimulationResult.load(tmp_path / "run").scenario.name == "task_abort"
    # Which one was taken is said.
    assert (
        "note: 'task_abort' is the shipped scenario; the local 'task_abort' is "
        "read when written as ./task_abort"
    ) in proc.stderr


def test_debug_is_accepted_after_the_verb():
    proc = run_cli("simulate", "--debug", "no_such_scenario")
    # --debug shows the traceback of the ScenarioError instead of one line.
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "ScenarioError" in proc.stderr
    proc = run_cli("--debug", "list")
    assert proc.returncode == 0, proc.stderr


def test_an_existing_result_is_kept_unless_force(tmp_path):
    out = tmp_path / "run"
    first = run_cli("simulate", "no_relaxation", "--set", SHORT, "--out", str(out))
    assert first.returncode == 0, first.stderr
    before = (out / "result.json").read_text()
    again = run_cli(
        "simulate",
        "no_relaxation",
        "--set",
        "simulator.duration=0.02",
        "--out",
        str(out),
    )
    assert_one_line_error(again, str(out), "holds a result already", "--force")
    assert (out / "result.json").read_text() == before
    forced = run_cli(
        "simulate",
        "no_relaxation",
        "--set",
        "simulator.duration=0.02",
        "--out",
        str(out),
        "--force",
        "--quiet",
    )
    assert forced.returncode == 0, forced.stderr
    assert SimulationResult.load(out).logs["time"][-1] == pytest.approx(0.02)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_folder_of_other_files_is_never_an_output(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    proc = run_cli(
        "simulate",
        "no_relaxation",
        "--set",
        SHORT,
        "--out",
        str(tmp_path),
        "--force",
    )
    assert_one_line_error(proc, "holds no lwr-safety result")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_reproduce_into_an_earlier_output_needs_force_before_any_run(tmp_path):
    out = tmp_path / "paper"
    out.mkdir()
    (out / "comparison.md").write_text("old")
    proc = run_cli("reproduce", "--out", str(out), "--no-html", "--set", SHORT)
    assert_one_line_error(proc, "holds a result already", "--force")
    assert (out / "comparison.md").read_text() == "old"


def test_a_scenario_name_cannot_write_outside_results(tmp_path):
    proc = run_cli(
        "simulate",
        "no_relaxation",
        "--set",
        SHORT,
        "--set",
        "name=../../escaped",
        "--quiet",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "results" / "escaped" / "result.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_a_second_writer_of_the_same_folder_is_refused(tmp_path):
    (tmp_path / ".run.lock").write_text("some-other-host 1\n")
    proc = run_cli(
        "simulate", "no_relaxation", "--set", SHORT, "--out", str(tmp_path / "run")
    )
    assert proc.returncode == cli.EXIT_USAGE, proc.stderr
    assert "being written by another run" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_a_set_up_warning_is_one_line(tmp_path):
    stiff = ["--set", "obstacle.point_stiffness=1e12"]
    out = ["--out", str(tmp_path / "r"), "--quiet"]
    proc = run_cli("simulate", "no_relaxation", "--set", SHORT, *stiff, *out)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "point_stiffness" in line]
    assert len(lines) == 1 and lines[0].startswith("lwr-safety: warning: obstacle.")
    assert "RuntimeWarning" not in proc.stderr and "simulate(" not in proc.stderr
