"""The scene search: its geometry against Drake's, its objective, its output."""

import json
import math

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from lwr_safety import load_scenario
from lwr_safety import scene_search as ss
from lwr_safety.plant import add_scene_plant, make_arm_plant

pytestmark = pytest.mark.integration


def test_segment_distance_is_the_distance_to_the_closest_point():
    a, b = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    points = np.array([[0.5, 2.0, 0.0], [-3.0, 4.0, 0.0], [1.0, 0.0, 0.5]])
    np.testing.assert_allclose(ss.segment_distance(points, a, b), [2.0, 5.0, 0.5])
    # A zero-length segment is a point.
    assert ss.segment_distance(points[0], a, a) == pytest.approx(math.hypot(0.5, 2))


def test_swept_shapes_give_drakes_signed_distances():
    """The screening's capsule distances equal the scene plant's own query
    for every capsule and sphere of the arm (a cylinder is over-estimated at
    its ends, by design, so only its side is compared)."""
    scenario = load_scenario("no_relaxation")
    geometry = ss.ArmGeometry.from_scenario(scenario)
    arm = make_arm_plant(scenario.robot)
    q = np.array(scenario.robot.q0)
    segments = geometry.world_segments(arm, q[None, :])[0]
    builder = DiagramBuilder()
    plant, scene_graph, _ = add_scene_plant(builder, scenario)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, q)
    query = plant.get_geometry_query_input_port().Eval(plant_context)
    inspector = query.inspector()
    rng = np.random.default_rng(0)
    checked = 0
    for k, slot in enumerate(geometry.slot):
        body = plant.GetBodyByName(ss.BODY_NAMES[slot])
        (geometry_id,) = plant.GetCollisionGeometriesForBody(body)
        if type(inspector.GetShape(geometry_id)).__name__ == "Cylinder":
            continue
        a, b = segments[k]
        for _ in range(5):
            p = a + rng.uniform(0, 1) * (b - a) + rng.normal(scale=0.2, size=3)
            d_drake = query.ComputeSignedDistanceToPoint(p, threshold=10.0)
            (hit,) = [d for d in d_drake if d.id_G == geometry_id]
            d_ours = ss.segment_distance(p, a, b) - geometry.radius[k]
            assert d_ours == pytest.approx(hit.distance, abs=1e-9)
            checked += 1
    assert checked >= 25  # five capsules and the wrist sphere


def test_self_contact_pairs_finds_a_folded_arm():
    scenario = load_scenario("no_relaxation")
    geometry = ss.ArmGeometry.from_scenario(scenario)
    arm = make_arm_plant(scenario.robot)
    straight = geometry.world_segments(arm, np.zeros((1, 7)))[0]
    assert ss.self_contact_pairs(geometry, straight) == []
    # The elbow folded back (q4 = 2.8 rad, past its limit) brings the wrist
    # down onto the upper arm.
    folded = geometry.world_segments(arm, np.array([[0, 0, 0, 2.8, 0, 0, 0]]))[0]
    pairs = ss.self_contact_pairs(geometry, folded)
    assert pairs and all(abs(i - j) >= 3 and overlap > 0 for i, j, overlap in pairs)


def _metrics(impacts, speed):
    return {
        "impacts": impacts,
        "peak_contact_force": max(i["peak_force"] for i in impacts),
        "contact_speed_at_peak_force": speed,
    }


def _impact(start, force=30.0, links=("link 4",)):
    return {"start": start, "peak_force": force, "links": list(links)}


def test_objective_is_small_for_the_papers_test_1_and_grows_off_it():
    papers = _metrics(
        [
            _impact(0.25),
            _impact(0.35, 55.0),
            _impact(0.45),
            _impact(0.7, 5.0, ["link 5"]),
        ],
        2.3,
    )
    score, terms = ss.objective(papers)
    assert score == pytest.approx(-0.5)  # every term zero but the bonus
    assert terms["link5_bonus"] == -0.5
    # At the edge of every band each term is 1.
    edge = _metrics(
        [_impact(0.30), _impact(0.35, 55 * 1.25), _impact(0.45)], 2.3 / 1.25
    )
    score, terms = ss.objective(edge)
    assert terms["first_contact"] == pytest.approx(1.0)
    assert terms["peak_force"] == pytest.approx(1.0)
    assert terms["contact_speed"] == pytest.approx(1.0)
    assert score == pytest.approx(3.0)
    # Twice the band: linear growth with slope 10; two impacts missing; the
    # peak in a late impact on link 4.
    off = _metrics([_impact(0.35), _impact(0.65, 55 * 1.25**2)], 2.3)
    score, terms = ss.objective(off)
    assert terms["peak_force"] == pytest.approx(11.0)
    assert terms["first_contact"] == pytest.approx(11.0)
    assert terms["num_impacts"] == 10.0
    assert terms["peak_in_window"] == 5.0
    assert terms["late_link4"] == 2.0
    # A first contact on another link.
    bad = _metrics([_impact(0.25, links=["link 3"]), _impact(0.3)], 2.3)
    score, terms = ss.objective(bad)
    assert terms["first_contact"] == 20.0
    assert terms["other_links"] == 5.0


def test_a_refinement_from_a_record_writes_a_loadable_best_scene(tmp_path):
    """One refinement step from a record of the shipped test-1 scene: the
    files are written, and the best scene, loaded back and run, scores what
    the search recorded."""
    from lwr_safety import simulate

    shipped = load_scenario("no_relaxation")
    arm = make_arm_plant(shipped.robot)
    result = simulate(shipped)
    record = ss._record(
        "given",
        shipped.robot.q0,
        shipped.trajectory.direction,
        shipped.obstacle.position,
        result,
        ss.limit_fraction(arm, result.logs["q"]),
        {"limit_fraction": 0.5},  # as if its start pose had passed step 1
    )
    score = record["score"]
    assert ss.rescore(record)["score"] == score  # the record holds what it needs
    earlier = tmp_path / "earlier.jsonl"
    earlier.write_text(json.dumps(record) + "\n")
    out = tmp_path / "out"
    code = ss.main(
        [
            "--seed",
            "1",
            "--poses",
            "0",
            "--refine",
            "1",
            "--start-from",
            str(earlier),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    report = json.loads((out / "scene_search.json").read_text())
    lines = (out / "scene_search.jsonl").read_text().splitlines()
    assert len(lines) == len(report["records"]) == 1
    assert report["records"][0]["kind"] == "refine"
    assert report["best"]["score"] == min(score, report["records"][0]["score"])
    best = simulate(load_scenario(out / "best_scene.yaml"))
    again, _ = ss.objective(best.metrics)
    assert again == pytest.approx(report["best"]["score"], rel=1e-9)


def test_an_earlier_search_is_not_replaced_without_force(tmp_path, capsys):
    (tmp_path / "scene_search.json").write_text("{}")
    with pytest.raises(SystemExit) as stop:
        ss.main(["--poses", "0", "--refine", "0", "--out", str(tmp_path)])
    assert stop.value.code == 2
    assert "--force" in capsys.readouterr().err
    assert (tmp_path / "scene_search.json").read_text() == "{}"
