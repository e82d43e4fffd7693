"""The set-up checks before the first step, and the no-progress watchdog.

Ground truth comes from the geometry (a capsule's axis and radius read from
SceneGraph, the wrist centre from the plant's forward kinematics), the
plant's own gravity and the model file's contact stiffness.
"""

import time
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from lwr_safety import apply_overrides, build_diagram, load_scenario, simulate
from lwr_safety import setup_checks as checks
from lwr_safety.plant import arm_model_path
from lwr_safety.scenario import ScenarioError
from lwr_safety.simulation import SimulationFailedError, set_initial_state
from lwr_safety.systems.task_space_controller import TaskSpaceController

pytestmark = pytest.mark.integration


def scenario(*overrides):
    return apply_overrides(load_scenario("no_relaxation"), list(overrides))


def at_start(s):
    diagram, parts = build_diagram(s)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_state(diagram, parts, context, s)
    return parts, context


def capsule_of_link_4(s):
    """Link 4's capsule at q0: (centre, unit axis, radius), from SceneGraph."""
    parts, context = at_start(s)
    plant, inspector = parts.plant, parts.scene_graph.model_inspector()
    body = plant.GetBodyByName("lwr_link_4")
    (geometry,) = plant.GetCollisionGeometriesForBody(body)
    X_WB = body.EvalPoseInWorld(plant.GetMyContextFromRoot(context))
    X_WG = X_WB @ inspector.GetPoseInFrame(geometry)
    radius = inspector.GetShape(geometry).radius()
    return X_WG.translation(), X_WG.rotation().matrix()[:, 2], radius


@pytest.mark.parametrize("model", ["point", "hydroelastic"])
def test_a_sphere_overlapping_a_capsule_at_the_start_is_refused(model):
    centre, axis, r_capsule = capsule_of_link_4(scenario())
    normal = np.cross(axis, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    r_sphere = 0.04
    # Beside the capsule's middle: the surfaces overlap by 12 mm.
    depth = 0.012
    p = centre + (r_capsule + r_sphere - depth) * normal
    s = scenario(
        f"obstacle.position={p.tolist()}",
        f"obstacle.radius={r_sphere}",
        f"obstacle.contact_model={model}",
    )
    with pytest.raises(ScenarioError) as info:
        simulate(s)
    message = str(info.value)
    assert "obstacle.position" in message and "lwr_link_4" in message
    assert f"({depth * 1e3:.3g} mm deep)" in message
    # 5 mm clear of the capsule: accepted.
    p = centre + (r_capsule + r_sphere + 0.005) * normal
    s = scenario(f"obstacle.position={p.tolist()}", f"obstacle.contact_model={model}")
    parts, context = at_start(s)
    checks.check_obstacle_clearance(s, parts, context)


def test_a_sphere_inside_the_base_is_refused_though_the_base_never_collides():
    # The base is welded to the world, as the sphere is: Drake filters that
    # pair out of the contact, so only the geometry can tell.
    s = scenario(
        "obstacle.position=[0, 0, 0.05]", "obstacle.contact_model=hydroelastic"
    )
    with pytest.raises(ScenarioError, match=r"overlaps lwr_base_link at t = 0"):
        simulate(s)


def test_a_stretched_start_pose_names_robot_q0():
    s = scenario("robot.q0=[0, 0.5, 0, 0, 0, 0.5, 0]", "obstacle.enabled=false")
    with pytest.raises(ScenarioError, match=r"'robot\.q0'.*stretched.*joint 4"):
        simulate(s)


def test_an_unreachable_path_sample_is_found_where_the_wrist_leaves_its_reach():
    """Both ends of the 1.04 m line are within the flange's reach, but with
    the task's fixed orientation the wrist centre (6 cm behind the flange)
    leaves the shoulder-to-wrist reach part-way: the first such sample is
    the one refused."""
    s = scenario("trajectory.length=1.04")
    parts, _ = at_start(s)
    checks.check_reach(s, parts)  # both ends pass the reach check
    plant = parts.arm_plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(7))
    p_shoulder = plant.GetBodyByName("lwr_link_2").EvalPoseInWorld(context)
    p_wrist = plant.GetBodyByName("lwr_link_6").EvalPoseInWorld(context)
    wrist_reach = np.linalg.norm(p_wrist.translation() - p_shoulder.translation())
    plant.SetPositions(context, s.robot.q0)
    X_WE = plant.GetBodyByName("lwr_link_7").EvalPoseInWorld(context)
    X_WW = plant.GetBodyByName("lwr_link_6").EvalPoseInWorld(context)
    p_EW_E = X_WE.inverse() @ X_WW.translation()
    first = None
    for t in np.arange(0.0, 1.0, checks.PATH_SAMPLE_PERIOD):
        x_d = parts.trajectory.desired(t)[0]
        R_WE = RollPitchYaw(x_d[3:]).ToRotationMatrix().matrix()
        wrist = x_d[:3] + R_WE @ p_EW_E - p_shoulder.translation()
        if np.linalg.norm(wrist) > wrist_reach:
            first = t
            break
    assert first is not None and 0.1 < first < 1.0
    with pytest.raises(ScenarioError) as info:
        simulate(s)
    message = str(info.value)
    assert f"leaves the reachable workspace at t = {first:.4g} s" in message
    assert "wrist" in message and "trajectory.length" in message


def test_the_free_motion_path_is_on_the_desired_pose():
    s = scenario()
    parts, _ = at_start(s)
    path = checks.free_motion_path(s, parts)
    assert path.failure is None and path.time[-1] == pytest.approx(1.0)
    plant, context = parts.plant, parts.plant.CreateDefaultContext()
    for t, q in zip(path.time[::10], path.q[::10], strict=True):
        plant.SetPositions(context, parts.arm_instance, q)
        X_WE = plant.GetBodyByName("lwr_link_7").EvalPoseInWorld(context)
        x_d = parts.trajectory.desired(t)[0]
        np.testing.assert_allclose(X_WE.translation(), x_d[:3], atol=1e-6)
        R_WD = RollPitchYaw(x_d[3:]).ToRotationMatrix()
        angle = X_WE.rotation().InvertAndCompose(R_WD).ToAngleAxis().angle()
        assert angle < 1e-5


def test_effort_limits_below_gravity_along_the_path_warn_at_the_first_such_time():
    """A limit above the gravity torque at q0 but below it later on the path:
    the warning names the joint and the first path sample where the plant's
    own gravity (the scene plant's CalcGravityGeneralizedForces) exceeds it."""
    s = scenario()
    parts, _ = at_start(s)
    path = checks.free_motion_path(s, parts)
    plant, context = parts.plant, parts.plant.CreateDefaultContext()
    g = []
    for q in path.q:
        plant.SetPositions(context, parts.arm_instance, q)
        tau_g = plant.CalcGravityGeneralizedForces(context)
        g.append(-plant.GetVelocitiesFromArray(parts.arm_instance, tau_g))
    g = np.abs(np.asarray(g))
    # The joint whose gravity torque grows most along the path.
    j = int(np.argmax(np.max(g, axis=0) - g[0]))
    assert np.max(g[:, j]) > 1.2 * g[0, j]
    limit = 0.5 * (g[0, j] + np.max(g[:, j]))
    k = int(np.argmax(g[:, j] > limit))
    limits = list(s.robot.effort_limits)
    limits[j] = float(limit)
    s.robot.effort_limits = limits
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checks.check_path(s, parts, path)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1, messages
    assert f"joint {j + 1}'s limit" in messages[0]
    assert f"at t = {path.time[k]:.4g} s of the free motion" in messages[0]


def test_a_point_stiffness_that_drake_combines_down_warns_with_the_value_used():
    # The arm's own stiffness, from the model file.
    k_arm = {
        float(e.get("value"))
        for e in ET.parse(arm_model_path()).iter(
            "{http://drake.mit.edu}point_contact_stiffness"
        )
    }
    assert len(k_arm) == 1
    (k_arm,) = k_arm
    k = 1e12
    s = scenario(f"obstacle.point_stiffness={k}")
    parts, _ = at_start(s)
    with pytest.warns(RuntimeWarning) as caught:
        checks.check_point_stiffness(s, parts)
    k_eff = k * k_arm / (k + k_arm)
    assert f"Drake applies {k_eff:.4g} N/m" in str(caught[0].message)
    # The paper's 1e4 N/m is used as it is (to 0.01 %): no warning.
    s = scenario()
    parts, _ = at_start(s)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        checks.check_point_stiffness(s, parts)


def test_a_gain_too_stiff_for_the_explicit_integrator_warns_and_the_advice_holds():
    """K_I = 1e6 limits RK3 to steps of about 2.51 / K_I; radau3, the advice,
    takes max_step steps."""
    K_I = 1e6
    duration = 0.004
    s = scenario(f"observer.K_I={[K_I] * 7}", f"simulator.duration={duration}")
    with pytest.warns(RuntimeWarning, match=r"runge_kutta3 is explicit.*radau3"):
        explicit = simulate(s)
    # The error control cannot take steps longer than the stable one.
    assert explicit.stats["steps"] > 0.5 * duration * K_I / 2.51
    s.simulator.integrator = "radau3"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        implicit = simulate(s)
    assert implicit.stats["steps"] <= duration / s.simulator.max_step + 2
    assert implicit.metrics["peak_position_error"] < 1e-4


def test_the_shipped_scenarios_pass_every_check_silently():
    for name in ("no_relaxation", "task_abort", "reflex"):
        for model in ("point", "hydroelastic"):
            s = apply_overrides(
                load_scenario(name), [f"obstacle.contact_model={model}"]
            )
            parts, context = at_start(s)
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                path = checks.check_setup(s, parts, context)
            assert np.min(path.singular_value) > 10 * checks.SINGULAR_VALUE_FLOOR


def test_the_watchdog_stops_a_stalled_run_and_keeps_its_partial_result(monkeypatch):
    """A controller that takes 20 ms per evaluation from t = 2 ms, with
    10 us steps: one logging period (1 ms) takes seconds of wall time. Before
    2 ms a logging period takes about 0.02 s, far below the 2 s watchdog
    even on a loaded machine."""
    original = TaskSpaceController._calc_torque

    def slow(self, context, *args):
        if context.get_time() > 2e-3:
            time.sleep(0.02)
        return original(self, context, *args)

    monkeypatch.setattr(TaskSpaceController, "_calc_torque", slow)
    s = scenario(
        "simulator.duration=0.05", "simulator.max_step=1e-5", "simulator.watchdog=2"
    )
    with pytest.raises(SimulationFailedError) as info:
        simulate(s)
    error = info.value
    message = str(error)
    assert message.startswith(f"at t = {error.time:.4g} s (")
    assert "no progress for" in message and "simulator.watchdog = 2 s" in message
    step = float(message.split("the last step ")[1].split(" s")[0])
    assert 0 < step <= 1e-5 * (1 + 1e-6)
    assert 2e-3 <= error.time < 4e-3
    partial = error.result
    assert partial.partial and partial.error == message
    assert partial.logs["time"][-1] <= error.time + 1e-12


def test_the_watchdog_field_is_validated():
    with pytest.raises(ScenarioError, match=r"simulator\.watchdog.*>= 0"):
        scenario("simulator.watchdog=-1")
    assert scenario("simulator.watchdog=0").simulator.watchdog == 0.0


def test_a_path_at_a_stretched_elbow_is_a_kinematic_singularity():
    """With joint 4 at 0 the elbow is stretched and the Jacobian loses rank
    (joints 1-3 and 5-7 meet on the same line): the path check refuses it at
    t = 0; bent (joint 4 at 1 rad), the same pose family passes."""
    q0 = [0.0, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0]
    s = scenario(f"robot.q0={q0}", "trajectory.length=0", "obstacle.enabled=false")
    parts, _ = at_start(s)
    with pytest.raises(ScenarioError) as info:
        checks.check_path(s, parts)
    message = str(info.value)
    assert "kinematic singularity at t = 0 s" in message
    assert "joint 4 at 0 rad" in message
    q0[3] = 1.0
    s = scenario(f"robot.q0={q0}", "trajectory.length=0", "obstacle.enabled=false")
    parts, _ = at_start(s)
    path = checks.check_path(s, parts)
    assert np.min(path.singular_value) > checks.SINGULAR_VALUE_FLOOR
