"""The whole diagram on short scenarios: wiring, logs, save/load, reflex."""

import numpy as np
import pytest

from lwr_safety import (
    SimulationResult,
    apply_overrides,
    build_diagram,
    load_scenario,
    simulate,
)
from lwr_safety.modes import Mode
from lwr_safety.plant import make_arm_plant

pytestmark = pytest.mark.integration

LOG_KEYS = {
    "time",
    "q",
    "v",
    "tau",
    "residual",
    "tau_contact",
    "contact_force",
    "x",
    "x_desired",
    "mode",
}


@pytest.fixture(scope="module")
def short_run():
    """Test 1 up to just past the first strike (t = 0.263 s), 0.45 s."""
    scenario = apply_overrides(
        load_scenario("no_relaxation"), ["simulator.duration=0.45"]
    )
    return simulate(scenario)


def test_diagram_wires_the_named_blocks():
    diagram, parts = build_diagram(load_scenario("no_relaxation"))
    names = {s.get_name() for s in diagram.GetSystems()}
    assert {"plant", "trajectory", "observer", "controller", "supervisor"} <= names
    # The robot's own systems use an arm-only plant: no sphere in it.
    assert parts.arm_plant.num_positions() == 7
    assert parts.arm_plant.geometry_source_is_registered() is False
    inspector = parts.scene_graph.model_inspector()
    assert inspector.num_geometries() > parts.arm_plant.num_bodies()


def test_the_estimator_section_reaches_the_block():
    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        ["estimator.lag_window=4", "estimator.period=0.002"],
    )
    _, parts = build_diagram(scenario)
    assert parts.estimator.lag_window == 4
    assert parts.estimator.period == 0.002
    assert build_diagram(load_scenario("no_relaxation"))[1].estimator.lag_window == 1


def test_logs_are_evenly_sampled_and_shaped(short_run):
    logs = short_run.logs
    assert LOG_KEYS <= set(logs)
    n = len(logs["time"])
    assert n == 451
    np.testing.assert_allclose(np.diff(logs["time"]), 1e-3, atol=1e-12)
    for key in ("q", "v", "tau", "residual", "tau_contact"):
        assert logs[key].shape == (n, 7), key
    for key in ("x", "x_desired"):
        assert logs[key].shape == (n, 6), key
    assert logs["contact_force"].shape == (n,)


def test_logged_state_is_the_plants_and_x_its_kinematics(short_run):
    logs = short_run.logs
    np.testing.assert_allclose(logs["q"][0], short_run.scenario.robot.q0, atol=1e-12)
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    for k in (0, 200, 440):
        plant.SetPositions(context, logs["q"][k])
        X_WE = plant.GetBodyByName("lwr_link_7").EvalPoseInWorld(context)
        np.testing.assert_allclose(logs["x"][k, :3], X_WE.translation(), atol=1e-12)


def test_contact_is_seen_by_the_plant_and_by_the_residual(short_run):
    logs = short_run.logs
    hit = logs["contact_force"] > 0.1
    assert hit.any() and not hit[:250].any()
    # Before the strike the residual is numerically zero.
    assert np.max(np.abs(logs["residual"][:250])) < 1e-3
    assert np.max(logs["collision_index"]) > 1.0
    assert Mode.REACTING in set(logs["mode"].tolist())


def test_result_round_trips_through_save_and_load(short_run, tmp_path):
    folder = short_run.save(tmp_path / "run")
    loaded = SimulationResult.load(folder)
    assert loaded.scenario == short_run.scenario
    assert set(loaded.logs) == set(short_run.logs)
    for key, value in short_run.logs.items():
        np.testing.assert_array_equal(loaded.logs[key], value, err_msg=key)
        assert loaded.logs[key].dtype == value.dtype, key
    assert loaded.metrics == short_run.metrics
    assert loaded.transitions == short_run.transitions
    assert loaded.stats == short_run.stats


def test_reflex_baseline_applies_eq_9_after_detection():
    scenario = apply_overrides(load_scenario("reflex"), ["simulator.duration=0.43"])
    result = simulate(scenario)
    logs = result.logs
    assert [t.to_mode for t in result.transitions] == [Mode.REFLEX]
    after = np.flatnonzero(logs["mode"] == Mode.REFLEX)
    assert after.size and np.all(logs["mode"][after[0] :] == Mode.REFLEX)
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    K_R = np.asarray(scenario.controller.K_R)
    for k in after[::7]:
        plant.SetPositions(context, logs["q"][k])
        g = -plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(
            logs["tau_unsaturated"][k], g + K_R * logs["residual"][k], atol=1e-9
        )


def test_progress_bar_draws_its_final_line_once():
    import io

    from lwr_safety.simulation import progress_printer

    stream = io.StringIO()
    report = progress_printer(1.0, stream=stream)
    for t in np.linspace(0.0, 1.0, 201):
        report(float(t))
    report(1.0)  # simulate() reports the end once more
    text = stream.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n")
    assert text.count("\r") <= 52  # throttled: about every 2 % of the run
    assert "t =  1.000 / 1.000 s" in text


def test_hydroelastic_sphere_runs_the_same_loop():
    """The compliant hydroelastic sphere (the design card's contact model):
    the monitor reads its pressure patches, the strike is on link 4, and the
    residual follows the plant's own contact torque through eq. (8)."""
    from lwr_safety.metrics import filtered_contact_torque

    scenario = apply_overrides(
        load_scenario("no_relaxation"),
        ["obstacle.contact_model=hydroelastic", "simulator.duration=0.45"],
    )
    result = simulate(scenario)
    logs = result.logs
    assert result.metrics["links_hit"] == ["link 4"]
    assert result.metrics["peak_contact_force"] > 10.0
    # Contact force and contact torque appear together, from the same patches.
    touching = logs["contact_force"] > 0.1
    torque = np.max(np.abs(logs["tau_contact"]), axis=1) > 1e-6
    assert np.array_equal(touching, touching & torque)
    expected = filtered_contact_torque(logs["time"], logs["tau_contact"], 100.0)
    peak = np.max(np.abs(logs["tau_contact"]))
    assert np.max(np.abs(logs["residual"] - expected)) < 0.05 * peak


def test_scenario_effort_limits_are_the_plants():
    """The plant clamps at the scenario's limits, as the controller does, so
    the logged (saturated) torque is the torque the plant applies."""
    limits = [150.0, 150.0, 80.0, 80.0, 80.0, 30.0, 30.0]
    scenario = apply_overrides(
        load_scenario("no_relaxation"), [f"robot.effort_limits={limits}"]
    )
    diagram, parts = build_diagram(scenario)
    plant = parts.plant
    got = [
        plant.get_joint_actuator(i).effort_limit()
        for i in plant.GetJointActuatorIndices()
    ]
    assert got == limits
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port(parts.arm_instance).FixValue(
        plant_context, np.full(7, 1e3)
    )
    net = plant.get_net_actuation_output_port(parts.arm_instance).Eval(plant_context)
    np.testing.assert_array_equal(net, limits)


def test_contact_monitor_and_supervisor_run_only_at_their_samples(monkeypatch):
    # Instrumentation costs nothing between logging samples: the monitor is
    # evaluated by its logger only (never by a derivative evaluation), and
    # the supervisor's update runs once per period.
    from lwr_safety.systems.collision_supervisor import CollisionSupervisor
    from lwr_safety.systems.contact_monitor import _ContactSummary  # its one calc

    counts = {"monitor": 0, "supervisor": 0}
    monitor_calc, supervisor_next = _ContactSummary._calc, CollisionSupervisor._next

    def counting_calc(self, context, output):
        counts["monitor"] += 1
        monitor_calc(self, context, output)

    def counting_next(self, state, t, r):
        counts["supervisor"] += 1
        return supervisor_next(self, state, t, r)

    monkeypatch.setattr(_ContactSummary, "_calc", counting_calc)
    monkeypatch.setattr(CollisionSupervisor, "_next", counting_next)
    scenario = apply_overrides(
        load_scenario("no_relaxation"), ["simulator.duration=0.42"]
    )
    result = simulate(scenario)
    samples = len(result.logs["time"])
    assert result.logs["contact_force"].max() > 1.0  # In contact by the end.
    assert result.stats["derivative_evaluations"] > 2 * samples
    assert counts["monitor"] == samples
    # Updates at t = 0, 1 ms, ..., before the final time (not at it).
    assert counts["supervisor"] == round(0.42 / scenario.supervisor.period)


def _comparable(props, group, name):
    if name == "compliance_type":
        return None  # Drake binds no Python type for it: its presence counts.
    value = props.GetProperty(group, name)
    if name == "coulomb_friction":
        return (value.static_friction(), value.dynamic_friction())
    return value


def _arm_proximity(contact_model):
    scenario = apply_overrides(
        load_scenario("no_relaxation"), [f"obstacle.contact_model={contact_model}"]
    )
    _, parts = build_diagram(scenario)
    plant, inspector = parts.plant, parts.scene_graph.model_inspector()
    result = {}
    for body_index in plant.GetBodyIndices(parts.arm_instance):
        body = plant.get_body(body_index)
        for geometry in plant.GetCollisionGeometriesForBody(body):
            props = inspector.GetProximityProperties(geometry)
            result[inspector.GetName(geometry)] = {
                (group, name): _comparable(props, group, name)
                for group in props.GetGroupNames()
                for name in props.GetPropertiesInGroup(group)
            }
    return result


def test_point_contact_arm_keeps_its_contact_properties_without_meshes():
    # The point-contact scene drops only the capsules' rigid hydroelastic
    # properties (no pair with a point sphere uses them): every other
    # property of every capsule is the model file's, as the hydroelastic
    # scene has them.
    point, hydroelastic = _arm_proximity("point"), _arm_proximity("hydroelastic")
    assert point.keys() == hydroelastic.keys() and len(point) >= 7
    for name, props in hydroelastic.items():
        assert ("hydroelastic", "compliance_type") in props, name
        kept = {k: v for k, v in props.items() if k[0] != "hydroelastic"}
        assert point[name] == kept, name
        assert ("material", "point_contact_stiffness") in kept
