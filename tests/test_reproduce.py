"""``lwr-safety reproduce``: the files it writes and what they hold."""

import base64
import dataclasses as dc
import json
import re
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from lwr_safety import paper, reproduce
from lwr_safety.metrics import Impact, Metrics
from lwr_safety.results import SimulationResult
from lwr_safety.scenario import Scenario

pytestmark = pytest.mark.integration

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def meshcat_paths(html: str) -> set:
    """The Meshcat scene paths in a StaticHtml page's embedded messages."""
    paths = set()
    for blob in re.findall(
        r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html
    ):
        raw = base64.b64decode(blob)
        paths.update(m.decode() for m in re.findall(rb"/drake/[A-Za-z0-9_/.-]+", raw))
    return paths


def png_size(path):
    """(width, height) read from the PNG's IHDR chunk."""
    data = path.read_bytes()[:24]
    assert data[:8] == PNG_SIGNATURE, path
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_metrics_json_matches_saved_results(folder, names):
    payload = json.loads((folder / reproduce.METRICS_FILE).read_text())
    assert sorted(payload["scenarios"]) == sorted(names)
    for name in names:
        saved = SimulationResult.load(folder / name)
        assert saved.scenario.name == name
        entry = payload["scenarios"][name]
        assert entry["metrics"] == saved.metrics.as_dict()
        assert entry["transitions"] == [t.as_dict() for t in saved.transitions]
        # And the saved metrics are those of the saved logs.
        assert saved.metrics["num_impacts"] == len(saved.metrics["impacts"])
        assert saved.metrics["peak_contact_force"] == pytest.approx(
            float(saved.logs["contact_force"].max())
        )
    return payload


@pytest.fixture(scope="module")
def short_reproduce(tmp_path_factory):
    """One scenario, 50 ms, no animation, and its hydroelastic twin (the
    default): the folder and the results."""
    folder = tmp_path_factory.mktemp("short_reproduce")
    results = reproduce.reproduce(
        folder,
        names=["no_relaxation"],
        overrides=["simulator.duration=0.05"],
        html=False,
        progress=False,
        log=lambda message: None,
        hydroelastic=True,
    )
    return folder, results


def test_short_reproduce_of_one_test(short_reproduce):
    """Figures 2-5 and the tables of the one scenario."""
    tmp_path, results = short_reproduce
    assert list(results) == ["no_relaxation"]
    expected = reproduce.expected_files(["no_relaxation"], html=False)
    assert sorted(expected) == sorted(
        [
            "fig02_no_relaxation_position_errors.png",
            "fig03_no_relaxation_orientation_errors.png",
            "fig04_no_relaxation_residuals.png",
            "fig05_no_relaxation_torques.png",
            "estimate_no_relaxation.png",
            "metrics.json",
            "comparison.md",
        ]
    )
    for name in expected:
        assert (tmp_path / name).is_file(), name
    assert not list(tmp_path.glob("fig06*"))
    assert_metrics_json_matches_saved_results(tmp_path, ["no_relaxation"])
    table = (tmp_path / "comparison.md").read_text()
    # The tests that were not run say so instead of inventing a number.
    rows = [ln for ln in table.splitlines() if ln.startswith("| 2 (")]
    assert rows and all("| not run |" in row for row in rows)


@pytest.mark.slow
def test_reproduce_writes_every_file(reproduce_dir):
    from pydrake.geometry import Meshcat

    empty_viewer = len(Meshcat().StaticHtml())
    for name in reproduce.expected_files():
        path = reproduce_dir / name
        assert path.is_file(), name
        if name.endswith(".png"):
            width, height = png_size(path)
            assert width >= 600 and height >= 400, name
            assert path.stat().st_size > 20_000, name
    for name in reproduce.PAPER_SCENARIOS:
        html = (reproduce_dir / reproduce.animation_file(name)).read_text()
        assert len(html) > 100_000
        # Self-contained: no script or stylesheet is fetched from the web.
        assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
        assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']https?:", html, re.I)
        # Beyond the bare viewer, the scene and the run's recording are embedded.
        assert len(html) > empty_viewer + 10_000
        # The arm, the sphere and the contact forces are in the scene.
        paths = meshcat_paths(html)
        for link in ["lwr_base_link"] + [f"lwr_link_{i}" for i in range(1, 8)]:
            assert any(p.startswith(f"/drake/visualizer/lwr/{link}") for p in paths), (
                link
            )
        assert any("obstacle" in p for p in paths)
        saved = SimulationResult.load(reproduce_dir / name)
        if saved.metrics["num_impacts"] > 0:
            assert any(p.startswith("/drake/contact_forces/") for p in paths)


@pytest.mark.slow
def test_metrics_json_agrees_with_the_saved_results(reproduce_dir):
    payload = assert_metrics_json_matches_saved_results(
        reproduce_dir, reproduce.PAPER_SCENARIOS
    )
    assert len(payload["comparison"]) == len(paper.CLAIMS)


@pytest.mark.slow
def test_comparison_table_puts_every_paper_number_beside_ours(reproduce_dir):
    table = (reproduce_dir / reproduce.COMPARISON_FILE).read_text()
    rows = [ln for ln in table.splitlines() if ln.startswith("| ") and "---" not in ln]
    claim_rows = [r for r in rows if re.match(r"\| (\d \(|1 vs 2)", r)]
    assert len(claim_rows) == len(paper.CLAIMS)
    for claim in paper.CLAIMS:
        prefix = "| 1 vs 2 |" if claim.test == 0 else f"| {claim.test} ("
        matching = [
            r for r in claim_rows if r.startswith(prefix) and f"| {claim.what} |" in r
        ]
        assert len(matching) == 1, claim.what
        cells = [c.strip() for c in matching[0].strip("|").split(" | ")]
        paper_cell, ours_cell = cells[2], cells[3]
        if isinstance(claim.paper, (int, float)):
            assert paper_cell.split()[0] == f"{claim.paper:.3g}"
        assert ours_cell not in ("", "not run")
    saved = SimulationResult.load(reproduce_dir / "no_relaxation")
    (peak_row,) = [
        r for r in claim_rows if r.startswith("| 1 (") and "peak contact force" in r
    ]
    ours = float(peak_row.split(" | ")[3].split()[0])
    assert ours == pytest.approx(saved.metrics["peak_contact_force"], rel=1e-2)


def test_verdicts_follow_each_band():
    peak = paper.claim(1, "peak_force")  # 55 N, +-25 %
    assert paper.verdict(peak, 68.0) == (True, "within +-25 %")
    met, text = paper.verdict(peak, 130.0)
    assert met is False and "2.36x" in text and "+-25 %" in text
    ratio = paper.claim(0, "position_ratio")  # >= 5
    assert paper.verdict(ratio, 5.0)[0] is True
    assert paper.verdict(ratio, 2.2)[0] is False
    orientation = paper.claim(0, "orientation_ratio")  # 3-8
    assert [paper.verdict(orientation, v)[0] for v in (2.9, 3.0, 8.0, 8.1)] == [
        False,
        True,
        True,
        False,
    ]
    first = paper.claim(1, "first_contact")  # 0.25 +- 0.05 s
    assert paper.verdict(first, 0.299)[0] is True
    met, text = paper.verdict(first, 0.4)
    assert met is False and "+0.15 s" in text
    impacts = paper.claim(3, "impacts")  # exactly 2
    assert paper.verdict(impacts, 2)[0] is True
    assert paper.verdict(impacts, 1) == (False, "differs (1 vs 2)")
    assert paper.verdict(peak, None)[0] is None
    assert paper.verdict(paper.claim(1, "link5_residual"), "x")[0] is None
    # An event that did not happen misses its band; a test not run is unknown.
    assert paper.verdict(paper.claim(1, "link5_impact"), "none")[0] is False
    assert paper.verdict(paper.claim(1, "link5_impact"), "not run")[0] is None


def test_short_reproduce_with_the_hydroelastic_sphere_adds_its_columns(
    short_reproduce,
):
    """The hydroelastic runs are the same scenarios with the other contact
    model, saved apart, and the table gains their value and verdict."""
    tmp_path, results = short_reproduce
    saved = SimulationResult.load(tmp_path / "hydroelastic" / "no_relaxation")
    assert saved.scenario.obstacle.contact_model == "hydroelastic"
    assert results["no_relaxation"].scenario.obstacle.contact_model == "point"
    table = (tmp_path / "comparison.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| test |"))
    assert "ours, hydroelastic" in header and "verdict, hydroelastic" in header
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert set(payload["hydroelastic"]) == {"no_relaxation"}
    assert all("second_verdict" in row for row in payload["comparison"])


def test_the_second_process_draws_the_figures_drawn_here(short_reproduce, tmp_path):
    """On two or more cores reproduce draws the figures in a second process
    from the saved results, while it runs the hydroelastic set: the same
    files, byte for byte, as this process draws from the results in memory."""
    import shutil

    from lwr_safety.reproduce import run

    folder, results = short_reproduce
    here = tmp_path / "here"
    here.mkdir()
    written = reproduce.write_figures(results, here)
    assert len(written) == 5
    for path in written:
        assert (folder / path.name).read_bytes() == path.read_bytes(), path.name
    # The second process itself, whatever the cores here: the saved results
    # alone, the figures into their folder.
    other = tmp_path / "other"
    shutil.copytree(folder / "no_relaxation", other / "no_relaxation")
    with run._FigureProcess() as drawer:
        drawer.submit(results, other)
        drawn = drawer.figures()
    assert sorted(p.name for p in drawn) == sorted(p.name for p in written)
    for path in written:
        assert (other / path.name).read_bytes() == path.read_bytes(), path.name


@pytest.mark.parametrize(
    "code, why", [("raise SystemExit('no fonts')", "no fonts"), ("pass", "no list")]
)
def test_a_failed_figure_process_leaves_the_figures_to_this_one(
    tmp_path, monkeypatch, code, why
):
    from lwr_safety.reproduce import run

    monkeypatch.setattr(run, "usable_cores", lambda: 2)
    monkeypatch.setattr(run, "_FIGURE_PROCESS_CODE", code)
    out = tmp_path / "out"
    messages = []
    reproduce.reproduce(
        out,
        names=["no_relaxation"],
        overrides=["simulator.duration=0.01"],
        html=False,
        progress=False,
        log=messages.append,
    )
    assert any("second process" in m and why in m for m in messages), messages
    assert (out / "metrics.json").exists()
    assert sorted(p.name for p in out.glob("*.png"))  # drawn here
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder
    # On one core the figures are drawn here, with no second process.
    monkeypatch.setattr(run, "usable_cores", lambda: 1)
    assert run._figure_process() is None


def _metrics(**values) -> Metrics:
    """Metrics with every field present (None unless given)."""
    return Metrics.from_dict({f.name: None for f in dc.fields(Metrics)} | values)


def _impact(start, links):
    return Impact(start, start + 0.03, 20.0, start + 0.01, links, 1.0, 0.5, 1.0, 1.0)


def _runs(metrics, name="orientation_relaxation") -> paper.Runs:
    result = SimpleNamespace(
        metrics=metrics, scenario=Scenario(name=name), error="at t = 0.1 s: x"
    )
    return paper.Runs({name: result})


def test_a_claim_on_link_4_fails_when_another_link_is_hit():
    """Test 2's "impacts, all on link 4" is a count only if all are."""
    claim = paper.claim(2, "impacts")
    both = _metrics(impacts=[_impact(0.3, ["link 4"]), _impact(0.4, ["link 3"])])
    value, _ = paper.measure(claim, _runs(both))
    assert value == "not only link 4"
    assert paper.verdict(claim, value)[0] is False
    three = _metrics(impacts=[_impact(t, ["link 4"]) for t in (0.3, 0.35, 0.4)])
    value, _ = paper.measure(claim, _runs(three))
    assert value == 3 and paper.verdict(claim, value)[0] is True


def test_a_claim_whose_measurement_is_missing_raises():
    """Only a test that was not run is "not run"; a run without the metric
    a claim reads, a failed run without metrics, or a claim without a
    measure is an error."""
    claim = paper.claim(2, "peak_force")
    assert paper.measure(claim, paper.Runs({})) == (paper.NOT_RUN, "")
    measured = _metrics(peak_contact_force=27.5, peak_contact_force_time=0.31)
    assert paper.measure(claim, _runs(measured)) == (27.5, "at t = 0.310 s")
    older = Metrics.from_dict({"peak_contact_force_time": 0.31})
    with pytest.raises(paper.MeasurementError, match="without the metrics.*peak"):
        paper.measure(claim, _runs(older))
    with pytest.raises(paper.MeasurementError, match="no metrics.*at t = 0.1 s"):
        reproduce.comparison_rows(_runs(None).results)
    bare = paper.Claim("k", 2, "what", 1.0, "s", "Sect. VI", "q")
    with pytest.raises(paper.MeasurementError, match="'k' of test 2 has no measure"):
        paper.measure(bare, _runs(measured))


def test_every_claim_of_the_paper_carries_its_measure():
    """On runs of tests 1-3 with no impact every claim is measured: a value
    that is not "not run" (the runs are there), or an error."""
    none = _metrics(
        peak_contact_force=0.0,
        peak_contact_force_time=0.0,
        impacts=[],
        modes_visited=["NOMINAL"],
        final_position_error=1e-3,
        peak_position_error=2e-3,
        peak_orientation_geodesic_deg=1.0,
        peak_orientation_angle_deg=1.0,
        final_orientation_geodesic_deg=0.5,
        final_joint_speed=0.0,
        final_torque_minus_gravity=0.0,
    )
    n = 3
    logs = {"time": np.arange(n) * 1e-3, "q": np.zeros((n, 7))}
    results = {
        name: SimpleNamespace(metrics=none, scenario=Scenario(name=name), logs=logs)
        for name in paper.TEST_SCENARIOS.values()
    }
    rows = reproduce.comparison_rows(results)
    assert len(rows) == len(paper.CLAIMS)
    assert all(row["ours"] != paper.NOT_RUN for row in rows)
    by_key = {(row["test"], row["key"]): row for row in rows}
    assert by_key[(1, "first_contact")]["ours"] == "no impact"
    assert by_key[(3, "same_as_test2_until")]["ours"] == "never diverges"
    assert by_key[(1, "full_task")]["ours"] == "yes"


def test_a_claim_with_a_malformed_band_is_refused():
    with pytest.raises(ValueError, match="bad band"):
        paper.Claim("k", 1, "what", 1.0, "s", "Sect. VI", "q", band=("near", 1))
    with pytest.raises(ValueError, match="needs a number"):
        paper.Claim("k", 1, "what", "yes", "", "Sect. VI", "q", band=("relative", 1))
