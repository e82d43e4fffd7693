"""ContactEstimator against known contacts: r = J_C^T F from pydrake's Jacobian.

The applied point lies on a link's collision capsule, computed here from the
SceneGraph's shape (radius, length, pose), and the torque from pydrake's own
translational Jacobian of that point: neither goes through the estimator's
candidates, projections or kernel. The closed-loop checks read the plant's
own contact results in the paper's runs.
"""

import numpy as np
import pytest
from pydrake.geometry import Capsule
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from lwr_safety.plant import LINK_NAMES, add_arm, make_arm_plant
from lwr_safety.systems import ContactEstimator

pytestmark = pytest.mark.unit

Q = np.array([0.3, 0.7, -0.4, -1.3, 0.6, 0.9, -0.2])


@pytest.fixture(scope="module")
def setup():
    arm = make_arm_plant()
    builder = DiagramBuilder()
    scene, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_arm(scene)
    scene.Finalize()
    inspector = scene_graph.model_inspector()
    capsules = {}
    for k, name in enumerate(LINK_NAMES, start=1):
        (geometry,) = scene.GetCollisionGeometriesForBody(scene.GetBodyByName(name))
        shape = inspector.GetShape(geometry)
        if isinstance(shape, Capsule):
            capsules[k] = (shape, inspector.GetPoseInFrame(geometry))
    return arm, ContactEstimator(arm), capsules


def _contact(
    arm, capsules, k, theta, z_fraction, magnitude, q=Q, push=True, tangential=0.0
):
    """(r, p_WC, F_W) of a force along the capsule's normal at (theta, z).

    Plus ``tangential`` (N) along the capsule's axis.
    """
    shape, X_BG = capsules[k]
    R, L = shape.radius(), shape.length()
    n_G = np.array([np.cos(theta), np.sin(theta), 0.0])
    p_G = R * n_G + [0.0, 0.0, z_fraction * L / 2]
    p_B = X_BG.multiply(p_G)
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, q)
    body = arm.GetBodyByName(LINK_NAMES[k - 1])
    X_WB = arm.EvalBodyPoseInWorld(context, body)
    n_W = X_WB.rotation().multiply(X_BG.rotation().multiply(n_G))
    t_W = X_WB.rotation().multiply(X_BG.rotation().multiply([0.0, 0.0, 1.0]))
    F_W = (-1.0 if push else 1.0) * magnitude * n_W + tangential * t_W
    Jv = arm.CalcJacobianTranslationalVelocity(
        context,
        JacobianWrtVariable.kV,
        body.body_frame(),
        p_B,
        arm.world_frame(),
        arm.world_frame(),
    )
    return Jv.T @ F_W, X_WB.multiply(p_B), F_W


@pytest.mark.parametrize(
    "k, theta, z",
    [(4, 0.4, 0.3), (4, 2.5, -0.5), (5, -1.0, 0.2), (4, -2.0, -0.2), (5, 2.0, -0.4)],
)
def test_a_known_push_is_isolated_located_and_identified(setup, k, theta, z):
    arm, estimator, capsules = setup
    r, p_WC, F_W = _contact(arm, capsules, k, theta, z, 40.0)
    estimate = estimator.estimate(Q, r)
    assert estimate.link == k
    assert np.linalg.norm(estimate.point - p_WC) < 2e-3
    assert np.linalg.norm(estimate.force - F_W) < 0.01 * 40.0
    assert estimate.residual_fit < 0.01 * np.linalg.norm(r)


def test_a_well_conditioned_push_is_not_flagged(setup):
    # Mid-capsule on link 4: moving the point 3 cm changes the torques by
    # far more than the tolerance.
    arm, estimator, capsules = setup
    r, _, _ = _contact(arm, capsules, 4, 2.5, -0.5, 40.0)
    estimate = estimator.estimate(Q, r)
    assert not estimate.ambiguous
    assert estimate.confidence > 0.5


def test_a_pull_is_returned_as_the_push_that_gives_the_same_torques(setup):
    # A pull at p along the outward normal n has the line of action of a
    # push at the antipode p - 2 R n (a capsule's normal meets its axis):
    # the same wrench, so the same torques. The estimator returns that push.
    arm, estimator, capsules = setup
    r, p_WC, F_W = _contact(arm, capsules, 4, 0.4, 0.3, 40.0, push=False)
    radius = capsules[4][0].radius()
    antipode = p_WC - 2.0 * radius * F_W / 40.0
    estimate = estimator.estimate(Q, r)
    assert np.linalg.norm(estimate.point - p_WC) > 0.1  # not the pull
    assert np.linalg.norm(estimate.point - antipode) < 2e-3
    assert np.linalg.norm(estimate.force - F_W) < 0.01 * 40.0


def test_a_pull_with_no_pushing_equivalent_explains_nothing(setup):
    # The fit of a pull alone: no candidate of the pulled link may push it
    # out; an estimator that kept the sign free would fit it exactly.
    arm, estimator, capsules = setup
    r, p_WC, F_W = _contact(arm, capsules, 4, 0.4, 0.3, 40.0, push=False)
    kin = estimator.link_kinematics(Q, 4)
    shape, X_BG = capsules[4]
    n_G = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    p_B = X_BG.multiply(shape.radius() * n_G + [0.0, 0.0, 0.3 * shape.length() / 2])
    n_B = X_BG.rotation().multiply(n_G)
    rw = r / np.array([2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4])
    err, force, _ = estimator._fit(kin, p_B[None], n_B[None], rw)
    assert np.allclose(force, 0.0)
    assert err[0] == pytest.approx(np.linalg.norm(rw))


def test_a_contact_on_link_2_is_flagged_ambiguous(setup):
    # Two joints before it: two equations for a point and a magnitude.
    arm, estimator, capsules = setup
    r, _, _ = _contact(arm, capsules, 2, 1.0, 0.5, 60.0)
    assert np.count_nonzero(np.abs(r) > 1e-9) == 2
    estimate = estimator.estimate(Q, r)
    assert estimate.ambiguous
    assert estimate.confidence == 0.0


def test_two_simultaneous_pushes_are_flagged_not_located(setup):
    # An object touching links 4 and 5 at once: r is the sum of two point
    # contacts' torques, which no single push explains, so the best single
    # contact is a compromise and must say so.
    arm, estimator, capsules = setup
    r4, _, _ = _contact(arm, capsules, 4, 2.5, 0.9, 60.0)
    r5, _, _ = _contact(arm, capsules, 5, 2.0, -0.9, 40.0)
    r = r4 + r5
    estimate = estimator.estimate(Q, r)
    assert estimate.link in (4, 5)
    assert estimate.residual_fit > 0.05 * np.linalg.norm(r)
    assert estimate.ambiguous
    assert estimate.confidence == 0.0
    # Either push alone is one point contact: not flagged.
    for alone in (r4, r5):
        assert not estimator.estimate(Q, alone).ambiguous
    # With the misfit test off, the compromise is reported as a location.
    lenient = ContactEstimator(arm, misfit_tolerance=np.inf).estimate(Q, r)
    assert lenient.link == estimate.link and not lenient.ambiguous


def test_a_misfit_below_every_threshold_is_not_flagged(setup):
    # A push plus a torque on joint 6 of 0.8 of its threshold (0.4 Nm), which
    # no push on link 4 can explain: the unexplained part is more than three
    # tolerances but within what the thresholds take for noise. At 1.5
    # thresholds it is a torque the residual would detect: flagged.
    arm, estimator, capsules = setup
    r, _, _ = _contact(arm, capsules, 4, 2.5, -0.5, 40.0)
    thresholds = np.array([2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4])
    tolerance = 0.05 + 0.01 * np.linalg.norm(r / thresholds)
    for share, flagged in ((0.8, False), (1.5, True)):
        extra = np.zeros(7)
        extra[5] = share * 0.4
        assert share > 3.0 * tolerance  # the weighted misfit, were it unexplained
        estimate = estimator.estimate(Q, r + extra, r)
        assert estimate.link == 4
        assert estimate.residual_fit > 0.9 * share * 0.4  # it is unexplained
        assert estimate.ambiguous is flagged


def test_a_force_through_a_joint_axis_is_flagged_or_located(setup):
    # A push on link 4 whose line of action meets joint 4's axis: tau_4 = 0,
    # so the residual's structure says "link 3 or beyond".
    arm, estimator, capsules = setup
    shape, X_BG = capsules[4]
    context = arm.CreateDefaultContext()
    arm.SetPositions(context, Q)
    # Search the capsule's ring for the point whose normal torque on joint 4
    # vanishes (sign change in theta).
    thetas = np.linspace(-np.pi, np.pi, 721)
    tau4 = [_contact(arm, capsules, 4, t, 0.8, 40.0)[0][3] for t in thetas]
    i = int(np.flatnonzero(np.diff(np.sign(tau4)))[0])
    lo, hi = thetas[i], thetas[i + 1]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if np.sign(_contact(arm, capsules, 4, mid, 0.8, 40.0)[0][3]) == np.sign(
            tau4[i]
        ):
            lo = mid
        else:
            hi = mid
    r, p_WC, F_W = _contact(arm, capsules, 4, 0.5 * (lo + hi), 0.8, 40.0)
    assert abs(r[3]) < 1e-6 and np.max(np.abs(r[4:])) < 1e-9
    estimate = estimator.estimate(Q, r)
    located = (
        estimate.link == 4
        and np.linalg.norm(estimate.point - p_WC) < 0.01
        and np.linalg.norm(estimate.force - F_W) < 0.05 * 40.0
    )
    assert estimate.ambiguous or located


def test_below_threshold_there_is_no_contact(setup):
    _, estimator, _ = setup
    estimate = estimator.estimate(Q, np.full(7, 0.1))
    assert estimate.link == -1
    assert not estimate.ambiguous


@pytest.mark.parametrize("lag_window", [1, 3])
def test_the_system_undoes_the_observers_lag(setup, lag_window):
    """The residual of a step of tau_K is (1 - exp(-K_I t)) tau_K (eq. 8).

    Fed that residual sample by sample, the system's estimate is the full
    force from the first samples on (once the window holds samples of the
    step), where r itself is a fraction of it.
    """
    arm, _, capsules = setup
    K_I, period = 100.0, 1e-3
    system = ContactEstimator(
        arm, observer_gain=np.full(7, K_I), period=period, lag_window=lag_window
    )
    r_K, p_WC, F_W = _contact(arm, capsules, 4, 0.4, 0.3, 40.0)
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
    state = context.get_mutable_discrete_state()
    for k in range(1, 6):
        r = (1.0 - np.exp(-K_I * k * period)) * r_K
        system.GetInputPort("residual").FixValue(context, r)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        state.SetFrom(update)
    force = system.GetOutputPort("contact_force").Eval(context)
    point = system.GetOutputPort("contact_point").Eval(context)
    assert np.linalg.norm(r) < 0.45 * np.linalg.norm(r_K)  # r lags: 39 %
    assert system.GetOutputPort("contact_link").Eval(context)[0] == 4
    assert np.linalg.norm(force - F_W) < 0.01 * 40.0
    assert np.linalg.norm(point - p_WC) < 2e-3


def test_a_longer_lag_window_averages_the_residuals_noise(setup):
    """White noise of std s on r gives (r_k - a^W r_{k-W}) / (1 - a^W) a
    noise of s sqrt(1 + a^(2W)) / (1 - a^W): 14.2 s for W = 1 and 3.0 s for
    W = 5 at K_I = 100, 1 kHz. The fitted force's error follows it."""
    arm, _, capsules = setup
    K_I, period = 100.0, 1e-3
    r_K, _, F_W = _contact(arm, capsules, 4, 2.5, -0.5, 60.0)
    rng = np.random.default_rng(7)
    noise = 0.02 * rng.standard_normal((60, 7))
    errors = {}
    for window in (1, 5):
        system = ContactEstimator(
            arm, observer_gain=np.full(7, K_I), period=period, lag_window=window
        )
        context = system.CreateDefaultContext()
        system.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
        samples = []
        for k in range(1, 61):
            r = (1.0 - np.exp(-K_I * k * period)) * r_K + noise[k - 1]
            system.GetInputPort("residual").FixValue(context, r)
            update = system.EvalUniquePeriodicDiscreteUpdate(context)
            # Taken anew each time, so that the outputs' cache is invalidated.
            context.get_mutable_discrete_state().SetFrom(update)
            if k > 10:
                force = system.GetOutputPort("contact_force").Eval(context)
                samples.append(np.linalg.norm(force - F_W))
        errors[window] = np.sqrt(np.mean(np.square(samples)))
    assert errors[5] < 0.3 * errors[1]  # 3.0 / 14.2 = 0.21
    with pytest.raises(ValueError, match="lag_window"):
        ContactEstimator(arm, lag_window=0)
    assert ContactEstimator(arm, lag_window=np.int64(2)).lag_window == 2


def test_bad_parameters_are_refused_by_name(setup):
    arm = setup[0]
    with pytest.raises(ValueError, match="threshold"):
        ContactEstimator(arm, threshold=[1.0] * 6)
    with pytest.raises(ValueError, match="friction"):
        ContactEstimator(arm, friction=-0.1)
    with pytest.raises(ValueError, match="search_every"):
        ContactEstimator(arm, search_every=0)
    with pytest.raises(ValueError, match="misfit_tolerance"):
        ContactEstimator(arm, misfit_tolerance=0.0)


class _RecordingMeshcat:
    """Records what a visualizer sends, by path (a stand-in for Meshcat)."""

    def __init__(self):
        self.transforms, self.properties, self.objects = {}, {}, {}

    def SetObject(self, path, shape, rgba):
        self.objects[path] = shape

    def SetTransform(self, path, X, time_in_recording=None):
        self.transforms[path] = (X, time_in_recording)

    def SetProperty(self, path, name, value, time_in_recording=None):
        self.properties[(path, name)] = (value, time_in_recording)


def test_the_animation_draws_the_estimate_at_its_point_along_its_force():
    from lwr_safety.systems.contact_estimate_visualizer import (
        ContactEstimateVisualizer,
    )

    meshcat = _RecordingMeshcat()
    system = ContactEstimateVisualizer(meshcat, newtons_per_meter=200.0)
    context = system.CreateDefaultContext()
    context.SetTime(0.25)
    p, f = np.array([0.3, -0.2, 0.5]), np.array([10.0, -20.0, 40.0])
    system.GetInputPort("contact_point").FixValue(context, p)
    system.GetInputPort("contact_force").FixValue(context, f)
    system.GetInputPort("ambiguous").FixValue(context, [0.0])
    system.ForcedPublish(context)
    X_point, t = meshcat.transforms["contact_estimate/point"]
    assert t == 0.25
    assert np.allclose(X_point.translation(), p)
    X_arrow, _ = meshcat.transforms["contact_estimate/force"]
    (scale, _) = meshcat.properties[("contact_estimate/force/shaft", "scale")]
    length = scale[2]
    assert length == pytest.approx(np.linalg.norm(f) / 200.0)
    axis = X_arrow.rotation().col(2)
    assert np.allclose(axis, f / np.linalg.norm(f))
    # The unit cylinder, centred on its origin, ends at the point.
    assert np.allclose(X_arrow.translation() + 0.5 * length * axis, p)
    assert meshcat.properties[("contact_estimate/point", "visible")][0] is True
    assert (
        meshcat.properties[("contact_estimate/ambiguous_point", "visible")][0] is False
    )
    # No estimate: nothing drawn.
    system.GetInputPort("contact_force").FixValue(context, np.zeros(3))
    system.ForcedPublish(context)
    assert meshcat.properties[("contact_estimate/force", "visible")][0] is False


def test_a_push_inside_the_friction_cone_is_fitted_in_3d(setup):
    # A push with a tangential part (14 deg off the normal, inside the
    # cone of friction 0.5).
    arm, _, capsules = setup
    k = 4
    r, p_WC, _ = _contact(arm, capsules, k, 2.5, -0.5, 40.0, tangential=10.0)
    # Four torques on link 4 leave a 3-D force and its point a family of
    # exact fits: the test is that the cone's fit finds one, where the
    # normal-only fit cannot.
    estimate = ContactEstimator(arm, friction=0.5).estimate(Q, r)
    assert estimate.link == k
    assert estimate.residual_fit < 0.01 * np.linalg.norm(r)
    assert np.linalg.norm(estimate.point - p_WC) < 0.05
    normal_only = ContactEstimator(arm).estimate(Q, r)
    assert normal_only.residual_fit > 0.05 * np.linalg.norm(r)


def test_the_outputs_return_to_no_contact_when_the_residual_drops(setup):
    arm, _, capsules = setup
    system = ContactEstimator(arm)
    r, p_WC, _ = _contact(arm, capsules, 4, 0.4, 0.3, 40.0)
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
    for residual in (r, r, np.zeros(7)):
        system.GetInputPort("residual").FixValue(context, residual)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        # Mutable access each time: it is what invalidates the outputs.
        context.get_mutable_discrete_state().SetFrom(update)
        if residual is r:
            assert system.GetOutputPort("contact_link").Eval(context)[0] == 4
            point = system.GetOutputPort("contact_point").Eval(context)
            assert np.linalg.norm(point - p_WC) < 2e-3
    assert system.GetOutputPort("contact_link").Eval(context)[0] == -1
    for name in ("contact_point", "contact_force", "residual_fit", "confidence"):
        assert not np.any(system.GetOutputPort(name).Eval(context))
    assert system.GetOutputPort("ambiguous").Eval(context)[0] == 0


def test_the_links_are_the_bodies_the_joints_move_in_velocity_order():
    """On the LWR's arm plant, and on a scene plant with a payload welded to
    the flange (a joint with no degree of freedom, skipped)."""
    from pydrake.systems.framework import DiagramBuilder

    from lwr_safety.plant import add_scene_plant, make_arm_plant
    from lwr_safety.scenario import Scenario, apply_overrides
    from lwr_safety.systems.contact_estimator import moving_links

    names = [f"lwr_link_{i}" for i in range(1, 8)]
    assert [b.name() for b in moving_links(make_arm_plant())] == names
    scene = apply_overrides(Scenario(), ["model_error.payload_mass=1.0"])
    plant, _, _ = add_scene_plant(DiagramBuilder(), scene)
    assert plant.num_bodies() > len(names) + 2  # world, base, links, payload
    assert [b.name() for b in moving_links(plant)] == names


def _updated(system, context, residual, threshold=None):
    """The system's outputs after one update with these inputs."""
    system.GetInputPort("residual").FixValue(context, residual)
    if threshold is not None:
        system.GetInputPort("threshold").FixValue(context, threshold)
    update = system.EvalUniquePeriodicDiscreteUpdate(context)
    context.get_mutable_discrete_state().SetFrom(update)
    return {
        name: system.GetOutputPort(name).Eval(context).copy()
        for name in (
            "contact_link",
            "contact_point",
            "contact_force",
            "ambiguous",
            "residual_fit",
            "confidence",
        )
    }


def test_thresholds_from_the_input_bound_what_leaks_beyond_the_contact_link(setup):
    """A push on link 4 whose residual leaks 1.5x the fixed thresholds into
    joints 5-7 (as inertia errors make it): with the fixed thresholds the
    contact looks as if it were beyond link 4; with input thresholds above
    the leak (a dynamic threshold's), it is isolated on link 4 and located."""
    arm, _, capsules = setup
    fixed = np.array([2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4])
    r_K, p_WC, F_W = _contact(arm, capsules, 4, 0.4, 0.3, 40.0)
    leak = np.r_[np.zeros(4), 1.5 * fixed[4:] * np.array([1.0, -1.0, 1.0])]
    r = r_K + leak
    plain = ContactEstimator(arm, threshold=fixed)
    context = plain.CreateDefaultContext()
    plain.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
    assert _updated(plain, context, r)["contact_link"][0] >= 5
    raised = fixed.copy()
    raised[4:] = 3.0 * fixed[4:]
    system = ContactEstimator(arm, threshold=fixed, threshold_input=True)
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
    out = _updated(system, context, r, raised)
    assert out["contact_link"][0] == 4
    assert np.linalg.norm(out["contact_point"] - p_WC) < 0.02
    assert np.linalg.norm(out["contact_force"] - F_W) < 0.1 * 40.0
    # The thresholds of one update do not stay: estimate() keeps the fixed.
    assert system.estimate(Q, r).link == plain.estimate(Q, r).link >= 5


def test_input_thresholds_equal_to_the_fixed_ones_give_the_same_estimates(setup):
    arm, _, capsules = setup
    fixed = np.array([2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4])
    plain = ContactEstimator(arm, threshold=fixed)
    fed = ContactEstimator(arm, threshold=2.0 * fixed, threshold_input=True)
    contexts = []
    for system in (plain, fed):
        context = system.CreateDefaultContext()
        system.GetInputPort("state").FixValue(context, np.r_[Q, np.zeros(7)])
        contexts.append(context)
    for k, theta, z in [(4, 0.4, 0.3), (5, -1.0, 0.2), (4, -2.0, -0.2)]:
        r, _, _ = _contact(arm, capsules, k, theta, z, 30.0)
        a = _updated(plain, contexts[0], r)
        b = _updated(fed, contexts[1], r, fixed)
        for name in a:
            assert np.array_equal(a[name], b[name]), name
        # r = J^T F exactly: the fit explains it (in Nm, unweighted).
        assert b["residual_fit"][0] < 1e-2 * np.linalg.norm(r)
    with pytest.raises(RuntimeError, match="threshold_input=True"):
        plain.get_threshold_input_port()


def test_the_campaign_marks_an_impact_determined_by_the_exact_torque(setup):
    # score_impacts' "determined": the plant's own contact torque at the
    # peak, fitted afresh. A push mid-capsule on link 4 is determined; one
    # on link 2 (two equations, three unknowns) is not.
    from lwr_safety.campaigns import isolation
    from lwr_safety.scenario import load_scenario

    arm, _, capsules = setup
    # The campaign's own fresh estimator of the scene's arm.
    estimator = isolation._exact_torque_estimator(load_scenario("no_relaxation"))
    for k, theta, z, expected in ((4, 2.5, -0.5, True), (2, 1.0, 0.5, False)):
        tau, p_WC, F_W = _contact(arm, capsules, k, theta, z, 60.0)
        links = np.zeros(8)
        links[k] = 60.0
        two = np.zeros((2, 3))
        logs = {
            "time": np.array([0.0, 1e-3]),
            "q": np.tile(Q, (2, 1)),
            "tau_contact": np.tile(tau, (2, 1)),
            "contact_force_vector": np.tile(F_W, (2, 1)),
            "contact_force_links": np.tile(links, (2, 1)),
            "contact_point": np.tile(p_WC, (2, 1)),
            "contact_force_estimate": two,
            "contact_point_estimate": two,
            "contact_link_estimate": np.full(2, -1.0),
            "contact_estimate_ambiguous": np.zeros(2),
        }
        impact = {"peak_time": 0.0, "peak_force": 60.0}
        (row,) = isolation.score_impacts(logs, [impact], estimator)
        assert row["determined"] is expected
        assert "determined" not in isolation.score_impacts(logs, [impact])[0]
