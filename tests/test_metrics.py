"""Metrics on synthetic logs whose answers are known in closed form."""

import numpy as np
import pytest

from lwr_safety.metrics import (
    compute_metrics,
    filtered_contact_torque,
    find_impacts,
)

DT = 1e-3


def _logs(n=1000):
    time = np.arange(n) * DT
    zeros7 = np.zeros((n, 7))
    return {
        "time": time,
        "q": zeros7.copy(),
        "v": zeros7.copy(),
        "tau": zeros7.copy(),
        "tau_unsaturated": zeros7.copy(),
        "residual": zeros7.copy(),
        "tau_contact": zeros7.copy(),
        "contact_force": np.zeros(n),
        "contact_force_links": np.zeros((n, 8)),
        "contact_speed": np.zeros(n),
        "contact_approach_speed": np.zeros(n),
        "contact_point": np.zeros((n, 3)),
        "x": np.zeros((n, 6)),
        "x_desired": np.zeros((n, 6)),
        "task_error_rate": np.zeros((n, 6)),
        "mode": np.zeros(n, dtype=int),
        "collision_index": np.zeros(n),
        "residual_max": np.zeros(n),
    }


def test_filter_matches_the_analytic_step_and_ramp_responses():
    time = np.arange(0, 0.2, DT)
    K = 100.0
    step = np.where(time > 0, 1.0, 0.0)[:, None] * np.ones((1, 2))
    step[0] = 0.0
    y = filtered_contact_torque(time, step, K)
    # A step that rises linearly over the first sample: exact for that input.
    expected = 1 - (np.exp(-K * (time - DT)) - np.exp(-K * time)) / (K * DT)
    np.testing.assert_allclose(y[1:, 0], expected[1:], atol=1e-12)
    ramp = (3.0 * time)[:, None]
    y = filtered_contact_torque(time, ramp, np.array([K]))
    np.testing.assert_allclose(
        y[:, 0], 3.0 * (time - (1 - np.exp(-K * time)) / K), atol=1e-12
    )


def test_impacts_peaks_links_and_detection_delays():
    logs = _logs()
    # Two half-sine impacts: on link 4 at 0.2-0.25 s (peak 50 N), on link 5
    # at 0.6-0.62 s (peak 10 N).
    t = logs["time"]
    for start, end, peak, link in ((0.2, 0.25, 50.0, 4), (0.6, 0.62, 10.0, 5)):
        inside = (t > start) & (t < end)
        force = peak * np.sin(np.pi * (t - start) / (end - start)) * inside
        logs["contact_force"] += force
        logs["contact_force_links"][:, link] += force
        logs["contact_speed"][inside] = 0.5
    logs["collision_index"][(t >= 0.203) & (t < 0.3)] = 2.0
    impacts = find_impacts(logs)
    assert [round(i["start"], 3) for i in impacts] == [0.201, 0.601]
    assert [i["links"] for i in impacts] == [["link 4"], ["link 5"]]
    assert impacts[0]["peak_force"] == pytest.approx(50.0, rel=1e-3)
    assert impacts[0]["peak_time"] == pytest.approx(0.225, abs=DT)
    m = compute_metrics(logs, [])
    assert m["num_impacts"] == 2
    assert m["peak_contact_force"] == pytest.approx(50.0, rel=1e-3)
    assert m["impacts"][0]["detection_delay"] == pytest.approx(0.002, abs=1e-9)
    assert m["impacts"][1]["detection_delay"] is None  # never detected after it
    assert m["undetected_impacts"] == 1
    assert m["links_hit"] == ["link 4", "link 5"]


def test_errors_wrap_angles_and_rest_time():
    logs = _logs()
    logs["x_desired"][:, 3] = np.pi - 0.01  # roll near the wrap
    logs["x"][:, 3] = -np.pi + 0.01  # 0.02 rad away across the wrap
    logs["x_desired"][:, 0] = 0.003
    logs["v"][:500, 1] = 1.0
    logs["v"][500:, 1] = 1e-3
    transitions = [
        {
            "time": 0.3,
            "from": "RELAXED",
            "to": "ABORTED",
            "joint": 1,
            "value": 5.0,
            "cause": "r_CD > r_abort",
        }
    ]
    m = compute_metrics(logs, transitions)
    assert m["peak_orientation_error_deg"] == pytest.approx(np.degrees(0.02))
    assert m["peak_position_error"] == pytest.approx(0.003)
    assert m["abort_time"] == 0.3
    assert m["rest_time"] == pytest.approx(0.5)


def test_threshold_based_delay():
    logs = _logs()
    t = logs["time"]
    inside = (t >= 0.1) & (t <= 0.2)
    logs["contact_force"][inside] = 5.0
    logs["contact_force_links"][inside, 4] = 5.0
    # The true torque on joint 3 ramps through r_low = 1 Nm at t = 0.15 s.
    logs["tau_contact"][:, 2] = np.where(inside, 20.0 * (t - 0.1), 0.0)
    logs["collision_index"][t >= 0.158] = 1.5
    m = compute_metrics(logs, [], r_low=[2, 2, 1, 1, 1, 0.4, 0.4])
    impact = m["impacts"][0]
    assert impact["torque_above_threshold"]
    assert impact["detection_delay"] == pytest.approx(0.058, abs=1e-9)
    assert impact["detection_delay_from_threshold"] == pytest.approx(0.007, abs=1.5e-3)
