"""Seeded random scenes and the isolation campaign's scoring, against the plant."""

import json

import numpy as np
import pandas as pd
import pytest

from lwr_safety import engine
from lwr_safety.campaigns import isolation, scenes
from lwr_safety.simulation import simulate

pytestmark = pytest.mark.integration


@pytest.mark.slow
def test_a_random_scene_is_first_touched_by_the_chosen_link():
    scene = scenes.random_scene(np.random.default_rng(3), sphere_link=5)
    assert scene.obstacle.enabled
    assert scenes.RADIUS_RANGE[0] <= scene.obstacle.radius <= scenes.RADIUS_RANGE[1]
    result = simulate(scene)
    impacts = result.metrics["impacts"]
    # The plant's own contact results: the first contact is on link 5 alone
    # (the closed loop may bring a neighbour in later).
    forces = result.logs["contact_force_links"]
    first = int(np.flatnonzero(forces.max(axis=1) > 0.1)[0])
    assert np.flatnonzero(forces[first] > 0.1).tolist() == [5]
    assert impacts and "link 5" in impacts[0]["links"]
    assert result.logs["time"][first] >= scenes.TIME_WINDOW[0]
    # Scored against the same truth, one row per impact.
    rows = isolation.score_impacts(result.logs, impacts)
    assert len(rows) == len(impacts)
    assert all(row["true_link"] in json.loads(row["touching_links"]) for row in rows)


def test_random_scene_refuses_a_link_it_cannot_place():
    with pytest.raises(ValueError, match="sphere_link"):
        scenes.random_scene(np.random.default_rng(0), sphere_link=1)
    with pytest.raises(ValueError, match="radius_range"):
        scenes.random_scene(np.random.default_rng(0), radius_range=(0.1, 0.05))


def test_the_summary_counts_and_compares_with_the_targets():
    frame = pd.DataFrame(
        {
            "task": [0, 0, 1, 1, 1, 1],
            "run": [0, 1, 6, 7, 8, 9],
            "error": ["", "", "", "", "", ""],
            "peak_force": [50.0, 5.0, 30.0, 20.0, 40.0, 25.0],
            "true_link": [4, 4, 5, 2, 6, 3],
            "estimated_link": [4, 3, 5, 3, 5, -1],
            "estimated_link_touching": [True, False, True, False, False, False],
            "links_in_contact": [1, 1, 1, 2, 1, 1],
            "point_error": [0.01, 0.5, 0.03, 0.2, 0.06, np.nan],
            "force_error": [0.05, 0.9, 0.02, 0.5, 0.1, np.nan],
            "angle_error": [2.0, 90.0, 4.0, 30.0, 8.0, np.nan],
            "ambiguous": [False, True, False, True, False, False],
            # Run 8's row kept from a table written before the column.
            "determined": [True, False, True, False, None, True],
        }
    )
    summary = isolation.summarize(frame, min_force=10.0)
    assert summary["impacts"] == 5  # the 5 N impact is not scored
    assert summary["link_correct_fraction"] == pytest.approx(2 / 5)
    assert summary["point_error_median"] == pytest.approx(0.045)
    assert summary["single_link"]["impacts"] == 4
    assert summary["single_link"]["link_correct_fraction"] == pytest.approx(2 / 4)
    assert summary["determined_missing"] == 1
    assert summary["determined_fraction"] == pytest.approx(3 / 4)
    assert summary["determined"]["impacts"] == 3
    assert summary["determined"]["link_correct_fraction"] == pytest.approx(2 / 3)
    # 2 -> 3 touches two links, 6 -> 5 is unflagged, 3 -> none.
    assert summary["wrong_links"] == {
        "total": 3,
        "multi_link": 1,
        "ambiguous": 0,
        "none": 1,
        "silent": 1,
    }
    assert summary["targets"]["link_correct_fraction"]["met"] is False
    assert summary["targets"]["angle_error_median"]["met"] is True
    # A table written before the column: every scored row lacks it.
    older = isolation.summarize(frame.drop(columns="determined"), min_force=10.0)
    assert older["determined_missing"] == 5 and "determined" not in older
    json.dumps(older, allow_nan=False)  # standard JSON: no NaN anywhere


def test_a_real_robot_run_is_the_scene_under_the_detection_conditions():
    """The scene, sampled and noisy with +-10 % model error, seeded per run,
    its estimator thresholds at the supervisor's; noise-free runs unchanged."""
    from lwr_safety.campaigns.detection import MODEL_ERROR, RECOMMENDED
    from lwr_safety.scenario import load_scenario

    scene = load_scenario("no_relaxation")
    assert isolation.run_scene(scene, 0, 3, False) is scene
    noisy = isolation.run_scene(scene, 0, 3, True)
    assert noisy.controller.period == noisy.observer.period == 1e-3
    assert noisy.sensing.velocity == "differentiated" and noisy.sensing.torque_delay
    assert max(noisy.sensing.torque_noise) > 0
    assert noisy.model_error.inertia == MODEL_ERROR and noisy.model_error.friction
    assert noisy.supervisor.r_low == RECOMMENDED["r_low"]
    assert noisy.estimator.threshold == RECOMMENDED["r_low"]
    assert noisy.obstacle == scene.obstacle and noisy.robot.q0 == scene.robot.q0
    seeds = {
        isolation.run_scene(scene, s, r, True).sensing.seed
        for s, r in [(0, 3), (0, 4), (1, 3)]
    }
    assert len(seeds) == 3
    assert isolation.run_scene(scene, 0, 3, True).sensing.seed == noisy.sensing.seed
    tasks = isolation.isolation_tasks(12, 0, scene, real_robot=True)
    assert all(task["real_robot"] for task in tasks)
    assert all("real_robot" not in task for task in isolation.isolation_tasks(12, 0))


def test_identified_conditions_identify_the_model_and_align_the_observer():
    from lwr_safety.campaigns.detection import (
        RECOMMENDED_IDENTIFIED,
        make_tasks,
        real_robot_conditions,
    )
    from lwr_safety.scenario import ScenarioError, load_scenario

    scene = load_scenario("no_relaxation")
    plain = real_robot_conditions(scene, 5)
    assert not plain.model_error.identified and not plain.observer.torque_delay
    known = real_robot_conditions(
        scene, 5, identified=True, thresholds=RECOMMENDED_IDENTIFIED
    )
    assert known.model_error.identified and known.sensing.torque_delay
    assert known.observer.torque_delay
    # The errors the identification starts from are the same draws.
    assert known.model_error.inertia == plain.model_error.inertia > 0
    assert known.supervisor.r_low == RECOMMENDED_IDENTIFIED["r_low"]
    # The late velocity's momentum error cancelled rather than covered, the
    # compared residual low-passed.
    assert known.supervisor.momentum_lag_compensation
    assert known.supervisor.threshold_momentum_lag_gain == [0.0] * 7
    assert known.supervisor.residual_cutoff == RECOMMENDED_IDENTIFIED["residual_cutoff"]
    assert not plain.supervisor.momentum_lag_compensation
    assert plain.supervisor.residual_cutoff is None
    # The settings' observer gain; a thresholds dict without one keeps it.
    assert known.observer.K_I == RECOMMENDED_IDENTIFIED["K_I"] != plain.observer.K_I
    assert plain.supervisor.threshold_momentum_lag_gain == [0.0] * 7
    # No delay to align with: the observer stays as it is.
    late_free = real_robot_conditions(scene, 5, conditions="model", identified=True)
    assert late_free.model_error.identified and not late_free.observer.torque_delay
    with pytest.raises(ScenarioError, match="identified must be true or false"):
        real_robot_conditions(scene, 5, identified="yes")
    # Tasks carry the option only when given: earlier campaigns keep their keys.
    assert make_tasks(2, 0)[0]["conditions"] == {}


def test_real_robot_conditions_apply_only_the_groups_named():
    """Each group alone changes only its own settings, with the same draws as
    when all are applied; noise needs samples, so it brings the sampled loop."""
    from lwr_safety.campaigns.detection import (
        CONDITIONS,
        condition_names,
        real_robot_conditions,
    )
    from lwr_safety.scenario import ScenarioError, load_scenario

    scene = load_scenario("no_relaxation")
    full = real_robot_conditions(scene, 5)
    assert real_robot_conditions(scene, 5, conditions="all") == full
    assert condition_names("torque") == ("sampling", "torque")
    assert condition_names(["friction", "model"]) == ("model", "friction")
    model = real_robot_conditions(scene, 5, conditions=["model"])
    assert model.controller.period == model.observer.period == 0.0
    assert model.sensing.velocity == scene.sensing.velocity
    assert max(model.sensing.torque_noise) == 0 and not model.sensing.torque_delay
    assert not model.model_error.friction and not model.observer.friction
    assert model.model_error.inertia == full.model_error.inertia > 0
    assert model.model_error.reflected_inertia == full.model_error.reflected_inertia
    assert model.model_error.seed == full.model_error.seed
    friction = real_robot_conditions(scene, 5, conditions="friction")
    assert friction.model_error.friction and friction.observer.friction
    assert friction.model_error.inertia == 0.0
    encoders = real_robot_conditions(scene, 5, conditions="encoders")
    assert encoders.controller.period == encoders.observer.period == 1e-3
    assert encoders.sensing.encoder_resolution == full.sensing.encoder_resolution
    assert not encoders.sensing.torque_delay
    for bad in ("all,model", "noise", ""):
        with pytest.raises(ScenarioError, match="sampling, encoders"):
            condition_names(bad)
    assert set(CONDITIONS) == {"sampling", "encoders", "torque", "model", "friction"}
    tasks = isolation.isolation_tasks(12, 0, scene, real_robot="torque")
    assert all(task["real_robot"] == ["sampling", "torque"] for task in tasks)
    assert isolation.isolation_tasks(6, 0, scene, real_robot="all")[0]["real_robot"]
    assert isolation.run_scene(scene, 0, 3, "model").model_error.inertia > 0
    # The estimator on the supervisor's dynamic thresholds, or on the r_low.
    assert isolation.run_scene(scene, 0, 3, True).estimator.dynamic_threshold
    fixed = isolation.run_scene(scene, 0, 3, True, "fixed")
    assert not fixed.estimator.dynamic_threshold
    assert fixed.estimator.threshold == fixed.supervisor.r_low
    # The lag compensation averages over more periods under noise, and its
    # window is in the task (and its key); noise-free runs keep one period.
    assert fixed.estimator.lag_window == isolation.REAL_ROBOT_LAG_WINDOW > 1
    assert (
        isolation.run_scene(scene, 0, 3, True, lag_window=3).estimator.lag_window == 3
    )
    assert scene.estimator.lag_window == 1
    assert isolation.isolation_tasks(6, 0, scene, True)[0]["lag_window"] > 1
    assert "lag_window" not in isolation.isolation_tasks(6, 0, scene)[0]
    keys = {
        engine.task_key(isolation.isolation_tasks(6, 0, scene, True, kind)[0])
        for kind in ("supervisor", "fixed")
    }
    assert len(keys) == 2
    with pytest.raises(ScenarioError, match="supervisor, fixed"):
        isolation.isolation_tasks(6, 0, scene, True, "dynamic")
    # Overrides under real-robot conditions come after them, so they hold.
    override = ["supervisor.r_low=[5, 5, 5, 5, 5, 5, 5]"]
    held = isolation.run_scene(scene, 0, 3, True, "supervisor", override)
    assert held.supervisor.r_low == [5.0] * 7 and held.estimator.dynamic_threshold
    (task,) = isolation.isolation_tasks(6, 0, scene, True, overrides=override)
    assert task["overrides"] == override
    assert (
        "overrides" not in isolation.isolation_tasks(6, 0, scene, overrides=override)[0]
    )


@pytest.mark.parametrize(
    "options, message",
    [
        (["--real-robot", "noise"], "sampling, encoders, torque, model, friction"),
        (
            ["--estimator-thresholds", "fixed"],
            "--estimator-thresholds: only with --real-robot",
        ),
    ],
)
def test_cli_refuses_bad_real_robot_options_in_one_line(tmp_path, options, message):
    from helpers import run_cli

    out = str(tmp_path / "iso")
    done = run_cli(
        "campaign", "isolation", "--runs", "1", *options, "--out", out, "--quiet"
    )
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "iso").exists()


@pytest.mark.slow
def test_the_isolation_campaign_locates_every_impact_the_torque_determines(
    dask_client, tmp_path
):
    """Four noise-free runs on the study engine, scored against the plant.

    Noise-free, an impact whose exact contact torque singles out one push is
    located from the residual too: the right link, within 2 cm.
    """
    frame, summary = isolation.run_campaign(
        tmp_path, 4, 0, client=dask_client, progress=False
    )
    scored = frame[frame["peak_force"] >= isolation.MIN_FORCE]
    assert len(scored) >= 4 and summary["impacts"] == len(scored)
    for _, row in scored.iterrows():
        assert row["true_link"] in json.loads(row["touching_links"])
    determined = scored[scored["determined"].astype(bool)]
    assert len(determined) >= 1
    assert (determined["estimated_link"] == determined["true_link"]).all()
    assert (determined["point_error"] < 0.02).all()
    assert summary["determined_missing"] == 0
    assert summary["estimator_lag_window"] == 1
    for name in ("isolation.csv", "summary.json", "confusion.png", "histograms.png"):
        assert (tmp_path / name).stat().st_size > 0
