"""``lwr-safety reproduce``: the files it writes and what they hold."""

import base64
import json
import re
import struct

import pytest

from lwr_safety import paper, reproduce
from lwr_safety.results import SimulationResult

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
        assert entry["metrics"] == saved.metrics
        assert entry["transitions"] == saved.transitions
        # And the saved metrics are those of the saved logs.
        assert saved.metrics["num_impacts"] == len(saved.metrics["impacts"])
        assert saved.metrics["peak_contact_force"] == pytest.approx(
            float(saved.logs["contact_force"].max())
        )
    return payload


def test_paper_figures_are_2_to_12_once_each():
    assert [f.number for f in paper.FIGURES] == list(range(2, 13))
    assert {f.scenario for f in paper.FIGURES} == set(paper.TEST_SCENARIOS.values())
    names = [f.file_name for f in paper.FIGURES]
    assert len(set(names)) == len(names)
    assert paper.figure(12).joints == (1, 2, 3)
    assert paper.figure(4).time_window == (0.2, 0.8)
    assert paper.figure(11).time_window is None


def test_paper_claims_are_consistent_with_each_other():
    # The ratios the paper states agree with its absolute numbers.
    f1 = paper.claim(1, "peak_force").paper
    f2 = paper.claim(2, "peak_force").paper
    assert f2 / f1 == pytest.approx(paper.claim(0, "force_ratio").paper, rel=0.05)
    keys = [(c.test, c.key) for c in paper.CLAIMS]
    assert len(set(keys)) == len(keys)
    assert all(c.source.startswith("Sect. VI") for c in paper.CLAIMS)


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
    # Every claim with a number has a band; only wordings without one lack it.
    for claim in paper.CLAIMS:
        if isinstance(claim.paper, int | float):
            assert claim.band is not None or claim.key == "rest_time", claim.key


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


def test_a_claim_on_link_4_fails_when_another_link_is_hit():
    """Test 2's "impacts, all on link 4" is a count only if all are."""
    from types import SimpleNamespace

    impact = {"start": 0.3, "end": 0.33, "peak_force": 20.0, "speed_at_peak": 1.0}
    metrics = {
        "impacts": [
            dict(impact, links=["link 4"]),
            dict(impact, start=0.4, links=["link 3"]),
        ],
        "peak_contact_force": 20.0,
        "peak_contact_force_time": 0.31,
        "contact_speed_at_peak_force": 1.0,
        "contact_speed_at_peak_impact": 1.0,
        "max_contact_speed_at_peak_impact": 1.0,
        "approach_speed_at_peak_impact": 0.5,
        "peak_orientation_angle_deg": 10.0,
        "peak_orientation_geodesic_deg": 12.0,
        "final_orientation_geodesic_deg": 0.1,
    }
    rows = reproduce._test2(SimpleNamespace(metrics=metrics))
    value, _ = rows["impacts"]
    assert value == "not only link 4"
    assert paper.verdict(paper.claim(2, "impacts"), value)[0] is False
    metrics["impacts"] = metrics["impacts"][:1] * 3
    value, _ = reproduce._test2(SimpleNamespace(metrics=metrics))["impacts"]
    assert value == 3 and paper.verdict(paper.claim(2, "impacts"), value)[0] is True


def test_a_claim_with_a_malformed_band_is_refused():
    with pytest.raises(ValueError, match="bad band"):
        paper.Claim("k", 1, "what", 1.0, "s", "Sect. VI", "q", band=("near", 1))
    with pytest.raises(ValueError, match="needs a number"):
        paper.Claim("k", 1, "what", "yes", "", "Sect. VI", "q", band=("relative", 1))
