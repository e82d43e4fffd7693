"""The paper's claims on full runs of its three tests (Sect. VI).

The runs come from the session fixture ``paper_results`` (one run of each
scenario, shared with the reproduce tests). Ground truth for the residual is
the simulated plant's own generalized contact forces.
"""

import numpy as np
import pytest

from lwr_safety import load_scenario
from lwr_safety.modes import Mode

pytestmark = [pytest.mark.paper, pytest.mark.slow]


def _filtered(time, tau_K, K_I):
    """tau_K through K_I / (s + K_I), integrated here by the trapezoidal rule."""
    y = np.zeros_like(tau_K)
    for k in range(1, len(time)):
        h = time[k] - time[k - 1]
        # Trapezoidal (Tustin) step of ydot = K (u - y).
        a = 0.5 * K_I * h
        y[k] = ((1 - a) * y[k - 1] + a * (tau_K[k] + tau_K[k - 1])) / (1 + a)
    return y


def test_no_relaxation_hits_link_4_and_completes_the_task(paper_results):
    m = paper_results["no_relaxation"].metrics
    assert "link 4" in m["links_hit"]
    assert m["num_impacts"] >= 1
    assert m["final_position_error"] < 5e-3


def test_no_relaxation_detects_every_impact(paper_results):
    """Every impact is flagged (CD > 1) before it is over (plus one filter
    time constant 1/K_I); the strongest within 1/K_I of its first contact
    and within 5 ms of the instant its true contact torque crosses a
    threshold r_low (the observer's own lag).

    The K_I = 100 filter of eq. (8) lags a ramp by 1/K_I = 10 ms, and the
    heavy arm's contact torque ramps up over milliseconds, so no residual can
    flag it at the first touch; the metrics report both delays.
    """
    result = paper_results["no_relaxation"]
    m = result.metrics
    lag = 1.0 / min(result.scenario.observer.K_I)
    assert m["impacts"]
    for impact in m["impacts"]:
        assert impact["detection_delay"] is not None, impact
        assert impact["detection_delay"] <= impact["end"] - impact["start"] + lag
    strongest = max(m["impacts"], key=lambda i: i["peak_force"])
    # Delays are measured on the 1 ms logging grid: 5 ms may read 5 ms + 1 ulp.
    assert strongest["detection_delay"] <= lag + 1e-9, strongest
    assert strongest["detection_delay_from_threshold"] <= 5e-3 + 1e-9, strongest


def test_no_relaxation_only_nominal_and_reacting(paper_results):
    modes = set(paper_results["no_relaxation"].logs["mode"].tolist())
    assert modes <= {Mode.NOMINAL, Mode.REACTING}
    assert Mode.REACTING in modes


def test_relaxation_trades_orientation_and_recovers_it(paper_results):
    """Relaxing the orientation lets it err more, and it recovers by the end.

    The paper's other consequences of relaxation (half the peak force, a
    position error 20 times smaller) are predictions that this scene does
    not meet; comparison.md gives their verdicts.
    """
    full = paper_results["no_relaxation"].metrics
    relaxed = paper_results["orientation_relaxation"].metrics
    assert Mode.RELAXED.name in relaxed["modes_visited"]
    assert (
        relaxed["peak_orientation_geodesic_deg"]
        > 3 * full["peak_orientation_geodesic_deg"]
    )
    assert relaxed["final_orientation_geodesic_deg"] < 1.0


def test_task_abort_latches_and_comes_to_rest_on_gravity(paper_results):
    result = paper_results["task_abort"]
    m, mode = result.metrics, result.logs["mode"]
    aborted = np.flatnonzero(mode == Mode.ABORTED)
    assert aborted.size > 0
    assert np.all(mode[aborted[0] :] == Mode.ABORTED)  # latched
    # At rest (every joint below 1e-2 rad/s) before the end of the run, and
    # for good (rest_time is the start of the final still interval).
    assert m["rest_time"] is not None
    assert m["rest_time"] < result.logs["time"][-1]
    assert np.max(np.abs(result.logs["v"][-1])) < 1e-2
    # Steady state: tau = K_R r - K_V qdot + g with r and qdot decaying
    # exponentially (slowest time constant of M qdd = -K_V qd: M_11 / K_V,1
    # ~ 0.1 s with the reflected inertias), so tau - g is the decaying
    # remainder: below 0.1 % of the largest torque limit at t = 1.1 s, and
    # exactly K_R r - K_V qdot.
    limit = max(result.scenario.robot.effort_limits)
    assert m["final_torque_minus_gravity"] < 1e-3 * limit
    logs, config = result.logs, result.scenario.controller
    remainder = (
        np.asarray(config.K_R) * logs["residual"][-1]
        - np.asarray(config.K_V) * logs["v"][-1]
    )
    np.testing.assert_allclose(
        np.max(np.abs(remainder)), m["final_torque_minus_gravity"], rtol=1e-6
    )


def test_task_abort_stops_as_fast_as_the_abort_damping_allows(paper_results):
    """After the abort the joint speeds decay no slower than the slowest mode
    of qdd = -M^-1 K_V qd predicts (rate lambda_min of K_V x = lambda M x at
    the final configuration), from the bounce's peak speed down to the rest
    speed 1e-2 rad/s, with a 25 % margin for the configuration change and the
    decaying reflex term K_R r."""
    from lwr_safety.plant import make_arm_plant

    result = paper_results["task_abort"]
    m, logs = result.metrics, result.logs
    plant = make_arm_plant(result.scenario.robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, logs["q"][-1])
    L = np.linalg.cholesky(plant.CalcMassMatrix(context))
    K_V = np.diag(result.scenario.controller.K_V)
    rate = np.min(np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, K_V).T)))
    speed = np.max(np.abs(logs["v"]), axis=1)
    after = logs["time"] > m["abort_time"]
    k_peak = np.flatnonzero(after)[np.argmax(speed[after])]
    t_peak, v_peak = logs["time"][k_peak], speed[k_peak]
    predicted = np.log(v_peak / 1e-2) / rate
    assert m["rest_time"] - t_peak <= 1.25 * predicted, (
        m["rest_time"],
        t_peak,
        predicted,
    )


@pytest.mark.parametrize(
    "name", ["no_relaxation", "orientation_relaxation", "task_abort"]
)
def test_residual_tracks_filtered_contact_torque(paper_results, name):
    result = paper_results[name]
    logs = result.logs
    K_I = np.asarray(result.scenario.observer.K_I)
    expected = _filtered(logs["time"], logs["tau_contact"], K_I)
    peak = np.max(np.abs(logs["tau_contact"]))
    assert peak > 1.0  # there was a real contact
    error = np.max(np.abs(logs["residual"] - expected))
    assert error < 0.05 * peak, (error, peak)


def test_no_obstacle_no_false_positive():
    from lwr_safety import apply_overrides, simulate

    scenario = apply_overrides(
        load_scenario("no_relaxation"), ["obstacle.enabled=false"]
    )
    result = simulate(scenario)
    assert result.metrics["num_impacts"] == 0
    assert np.max(result.logs["collision_index"]) < 1.0
    assert set(result.logs["mode"].tolist()) == {Mode.NOMINAL}
    assert result.transitions == []


# The paper's numbers that the shipped scene meets, each within its band
# (lwr_safety.paper.CLAIMS; the bands of test 1 are the calibration targets
# of lwr_safety.scene_search, those of tests 2 and 3 score predictions). A
# change of the model, the scene or a law that moves one of them out of its
# band fails here; comparison.md gives the verdict of every claim.
MET = [
    (1, "full_task"),
    (1, "first_contact"),
    (1, "peak_force"),
    (1, "contact_speed"),
    (2, "contact_speed"),
    (2, "no_link5"),
    (2, "peak_orientation_error"),
    (2, "orientation_recovered"),
    (3, "position_error_grows"),
]


@pytest.fixture(scope="module")
def comparison(paper_results):
    from lwr_safety.reproduce import comparison_rows

    return {(row["test"], row["key"]): row for row in comparison_rows(paper_results)}


@pytest.mark.parametrize("claim", MET, ids=[f"{t}-{k}" for t, k in MET])
def test_the_paper_number_is_within_its_band(comparison, claim):
    row = comparison[claim]
    assert row["met"] is True, (row["ours_text"], row["paper_text"], row["verdict"])


def test_at_every_peak_the_contact_estimate_matches_the_plant(paper_results):
    """Every impact of the three paper tests, at its peak force."""
    checked = 0
    for result in paper_results.values():
        logs = result.logs
        for impact in result.metrics["impacts"]:
            if impact["peak_force"] < 10.0:
                continue
            i = int(np.argmin(np.abs(logs["time"] - impact["peak_time"])))
            j = i + 1  # the estimate from the inputs at t_i, logged at t_i+1
            true_link = int(np.argmax(logs["contact_force_links"][i]))
            F_true = logs["contact_force_vector"][i]
            F_est = logs["contact_force_estimate"][j]
            assert logs["contact_link_estimate"][j] == true_link
            assert (
                np.linalg.norm(
                    logs["contact_point_estimate"][j] - logs["contact_point"][i]
                )
                < 0.03
            )
            assert abs(np.linalg.norm(F_est) / np.linalg.norm(F_true) - 1) < 0.10
            assert (
                np.degrees(
                    np.arccos(
                        np.clip(
                            F_est
                            @ F_true
                            / (np.linalg.norm(F_est) * np.linalg.norm(F_true)),
                            -1,
                            1,
                        )
                    )
                )
                < 10.0
            )
            checked += 1
    assert checked >= 3
