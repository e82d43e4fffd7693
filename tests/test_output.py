"""Output folders: atomic writes, --force, the lock and safe names."""

import json
import os

import numpy as np
import pytest

from lwr_safety import output
from lwr_safety.metrics import Metrics
from lwr_safety.output import (
    OutputExistsError,
    OutputLockedError,
    atomic_folder,
    ensure_writable_dir,
    folder_lock,
    safe_name,
    write_figure,
)
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import Scenario

pytestmark = pytest.mark.unit


@pytest.mark.parametrize(
    "name, expected",
    [
        ("no_relaxation", "no_relaxation"),
        ("../../escaped", "escaped"),
        ("/etc/passwd", "etc_passwd"),
        ("..", "unnamed"),
        (".hidden", "hidden"),
        ("a b/c", "a_b_c"),
        ("", "unnamed"),
    ],
)
def test_safe_name_is_one_harmless_component(name, expected):
    assert safe_name(name) == expected
    assert os.sep not in safe_name(name)


def _hidden_siblings(parent):
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_atomic_folder_appears_only_at_the_end(tmp_path):
    target = tmp_path / "out"
    with atomic_folder(target) as tmp:
        (tmp / "result.json").write_text("{}")
        assert not target.exists()
        assert tmp.parent == target.parent.absolute()
        assert (tmp_path / ".out.lock").is_file()
    assert (target / "result.json").read_text() == "{}"
    assert _hidden_siblings(tmp_path) == []  # no lock, no temporary left


def test_an_error_inside_the_write_leaves_nothing(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError, match="disk on fire"):
        with atomic_folder(target) as tmp:
            (tmp / "logs.npz").write_text("half")
            raise RuntimeError("disk on fire")
    assert not target.exists()
    assert _hidden_siblings(tmp_path) == []


def test_an_interrupted_write_keeps_the_old_result(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "result.json").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_folder(target, force=True) as tmp:
            (tmp / "result.json").write_text("new")
            raise KeyboardInterrupt
    assert (target / "result.json").read_text() == "old"


def test_an_existing_result_needs_force(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "comparison.md").write_text("old")
    with pytest.raises(OutputExistsError, match="--force"):
        with atomic_folder(target):
            pass
    assert (target / "comparison.md").read_text() == "old"
    with atomic_folder(target, force=True) as tmp:
        (tmp / "comparison.md").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["comparison.md"]
    assert (target / "comparison.md").read_text() == "new"


def test_a_replaced_result_keeps_its_hidden_files(tmp_path):
    """A .gitignore beside a committed output survives its regeneration;
    the old output's other files do not, and the new one wins on a name."""
    target = tmp_path / "out"
    target.mkdir()
    (target / "comparison.md").write_text("old")
    (target / "stale.png").write_text("old")
    (target / ".gitignore").write_text("*.html\n")
    (target / ".keep").write_text("old")
    with atomic_folder(target, force=True) as tmp:
        (tmp / "comparison.md").write_text("new")
        (tmp / ".keep").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == [
        ".gitignore",
        ".keep",
        "comparison.md",
    ]
    assert (target / ".gitignore").read_text() == "*.html\n"
    assert (target / ".keep").read_text() == "new"


def test_a_folder_of_other_files_is_never_replaced(tmp_path):
    target = tmp_path / "home"
    target.mkdir()
    (target / "thesis.tex").write_text("precious")
    for force in (False, True):
        with pytest.raises(OSError, match="holds no lwr-safety result"):
            with atomic_folder(target, force=force):
                pass
    assert (target / "thesis.tex").read_text() == "precious"


def test_an_empty_folder_is_written(tmp_path):
    target = tmp_path / "empty"
    target.mkdir()
    with atomic_folder(target) as tmp:
        (tmp / "sweep.csv").write_text("x")
    assert (target / "sweep.csv").is_file()


def test_a_second_writer_is_refused(tmp_path):
    target = tmp_path / "out"
    with folder_lock(target):
        with pytest.raises(OutputLockedError, match="another run"):
            with atomic_folder(target):
                pass
    assert not target.exists()


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path, monkeypatch):
    target = tmp_path / "out"
    (tmp_path / ".out.lock").write_text(f"{output.socket.gethostname()} 999999\n")
    monkeypatch.setattr(output, "_pid_alive", lambda pid: pid == os.getpid())
    stale = tmp_path / ".out.tmp-999999-abcd0123"
    stale.mkdir()
    with atomic_folder(target) as tmp:
        (tmp / "result.json").write_text("{}")
    assert (target / "result.json").is_file()
    assert not stale.exists()  # the dead run's temporary folder is cleaned


def _result():
    n = 5
    logs = {"time": np.linspace(0.0, 0.004, n), "q": np.zeros((n, 7))}
    return SimulationResult(
        scenario=Scenario(),
        logs=logs,
        transitions=[],
        metrics=Metrics.from_dict({"peak_contact_force": 1.0}),
        stats={},
    )


def test_save_interrupted_mid_write_leaves_no_result(tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("lwr_safety.results.scenario_to_yaml", fail)
    with pytest.raises(KeyboardInterrupt):
        _result().save(tmp_path / "run")
    assert list(tmp_path.iterdir()) == []


def test_save_refuses_to_overwrite_without_force(tmp_path):
    folder = _result().save(tmp_path / "run")
    with pytest.raises(OutputExistsError, match="force"):
        _result().save(folder)
    again = _result()
    again.metrics = Metrics.from_dict({"peak_contact_force": 2.0})
    again.save(folder, force=True)
    payload = json.loads((folder / "result.json").read_text())
    assert payload["metrics"] == {"peak_contact_force": 2.0}
    assert payload["partial"] is False


def test_write_figure_writes_a_png_or_nothing(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    path = write_figure(fig, tmp_path / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    class Broken(Figure):
        def savefig(self, *args, **kwargs):
            raise RuntimeError("no disk")

    with pytest.raises(RuntimeError):
        write_figure(Broken(), tmp_path / "g.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]


def test_ensure_writable_dir_creates_the_folder_and_refuses_a_file(tmp_path):
    folder = ensure_writable_dir(tmp_path / "a" / "b")
    assert folder.is_dir() and list(folder.iterdir()) == []  # the probe is gone
    (tmp_path / "file").write_text("x")
    with pytest.raises(OSError, match="'.*file' exists and is not a folder"):
        ensure_writable_dir(tmp_path / "file")
