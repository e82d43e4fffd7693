"""Metrics on synthetic logs whose answers are known in closed form."""

import dataclasses as dc
import inspect
import json
import re

import numpy as np
import pytest

from lwr_safety.formatting import IMPACT_UNITS, UNITS
from lwr_safety.metrics import (
    Impact,
    Metrics,
    compute_metrics,
    filtered_contact_torque,
    find_impacts,
)
from lwr_safety.modes import Mode, Transition

pytestmark = pytest.mark.unit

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
        Transition(0.3, Mode.RELAXED, Mode.ABORTED, 0, 5.0, "r_CD > r_abort")
    ]
    m = compute_metrics(logs, transitions)
    assert m["peak_orientation_error_rpy_norm_deg"] == pytest.approx(np.degrees(0.02))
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


def test_contact_speed_at_the_start_at_the_peak_and_largest():
    logs = _logs()
    t = logs["time"]
    window = (t >= 0.2) & (t <= 0.26)
    logs["contact_force"][window] = 40.0 * np.sin(np.pi * (t[window] - 0.2) / 0.06)
    logs["contact_force"][np.flatnonzero(window)[0]] = 1.0  # above 0.1 N
    logs["contact_force_links"][:, 4] = logs["contact_force"]
    # Speed falls linearly from 2 m/s at the start to 1 m/s at the end, then
    # a spike of 3 m/s late in the contact.
    logs["contact_speed"][window] = np.linspace(2.0, 1.0, window.sum())
    logs["contact_speed"][np.flatnonzero(window)[-3]] = 3.0
    (impact,) = find_impacts(logs)
    peak = int(np.argmax(logs["contact_force"]))
    assert impact["speed"] == pytest.approx(2.0)
    assert impact["speed_at_peak"] == pytest.approx(logs["contact_speed"][peak])
    assert 1.4 < impact["speed_at_peak"] < 1.6  # the middle of the ramp
    assert impact["max_speed"] == pytest.approx(3.0)
    m = compute_metrics(logs, [])
    assert m["contact_speed_at_peak_force"] == impact["speed_at_peak"]
    assert m["max_contact_speed_at_peak_impact"] == 3.0


def test_geodesic_orientation_error_matches_drakes_rotations():
    from pydrake.math import RollPitchYaw, RotationMatrix

    rng = np.random.default_rng(3)
    logs = _logs(20)
    logs["x"][:, 3:] = rng.uniform(-np.pi, np.pi, (20, 3))
    logs["x_desired"][:, 3:] = rng.uniform(-np.pi, np.pi, (20, 3))
    from lwr_safety.metrics import orientation_error_angle

    angle = orientation_error_angle(logs)
    for k in range(20):
        R_WD = RotationMatrix(RollPitchYaw(logs["x_desired"][k, 3:]))
        R_WE = RotationMatrix(RollPitchYaw(logs["x"][k, 3:]))
        expected = (R_WD @ R_WE.inverse()).ToAngleAxis().angle()
        assert angle[k] == pytest.approx(expected, abs=1e-7)
    # A pure 30 deg yaw error is 30 deg.
    logs = _logs(3)
    logs["x_desired"][:, 5] = np.radians(30.0)
    m = compute_metrics(logs, [])
    assert m["peak_orientation_geodesic_deg"] == pytest.approx(30.0)


def test_relative_rest_time_and_abort_joint_and_impact():
    logs = _logs()
    t = logs["time"]
    # Two impacts; the abort comes during the second.
    for start in (0.2, 0.4):
        window = (t >= start) & (t <= start + 0.03)
        logs["contact_force"][window] = 20.0
        logs["contact_force_links"][window, 4] = 20.0
    abort = 0.4105  # between samples: the first sample after it is at 0.411
    transitions = [
        Transition(0.2, Mode.NOMINAL, Mode.REACTING, 1, 3.0, "CD > 1"),
        Transition(abort, Mode.RELAXED, Mode.ABORTED, 0, 4.5, "r_CD > r_abort"),
    ]
    # Joint 1 decays exponentially from 1 rad/s at the abort (time constant
    # 0.02 s), joint 2 from 0.1 rad/s. Both peak at the first sample after
    # the abort, exp(-0.5e-3 / 0.02); the relative criterion (5 % of each
    # joint's own peak) holds once exp(-(dt - 0.5e-3) / 0.02) < 0.05, at
    # dt = 0.5e-3 + 0.02 ln 20; the absolute one (1e-2 rad/s) once joint 1
    # is below 1e-2, at dt = 0.02 ln 100.
    after = t > abort
    decay = np.exp(-(t - abort) / 0.02)
    logs["v"][after, 0] = decay[after]
    logs["v"][after, 1] = -0.1 * decay[after]
    m = compute_metrics(logs, transitions)
    assert m.abort_joint == 1 and m.abort_residual == 4.5  # joint 1, 1-based
    assert m.abort_impact == 2
    # An abort 10 ms after the second impact's last sample in contact (the
    # residual's lag) still belongs to it; one 50 ms after belongs to none.
    late = [transitions[0], dc.replace(transitions[1], time=0.44)]
    assert compute_metrics(logs, late).abort_impact == 2
    later = [transitions[0], dc.replace(transitions[1], time=0.48)]
    assert compute_metrics(logs, later).abort_impact is None
    assert m["rest_time_relative"] - abort == pytest.approx(
        0.5e-3 + 0.02 * np.log(20), abs=DT
    )
    assert m["rest_time"] - abort == pytest.approx(0.02 * np.log(100), abs=DT)


def test_the_rpy_norm_is_named_for_what_it_is_and_the_old_name_still_reads():
    """Roll and yaw errors of 2.5 rad each: their norm, 203 deg, is no
    rotation angle; the geodesic angle (from Drake's rotations) is below
    180 deg. The old key reads the norm, with a DeprecationWarning."""
    import pickle

    from pydrake.math import RollPitchYaw, RotationMatrix

    logs = _logs(3)
    logs["x_desired"][:, 3:] = [2.5, 0.0, 2.5]
    m = compute_metrics(logs, [])
    norm = np.degrees(np.hypot(2.5, 2.5))
    assert norm > 180.0
    assert m["peak_orientation_error_rpy_norm_deg"] == pytest.approx(norm)
    R_WD = RotationMatrix(RollPitchYaw([2.5, 0.0, 2.5]))
    geodesic = np.degrees(R_WD.ToAngleAxis().angle())
    assert m["peak_orientation_geodesic_deg"] == pytest.approx(geodesic, abs=1e-6)
    assert geodesic < 180.0
    assert "peak_orientation_error_deg" not in list(m)
    with pytest.warns(DeprecationWarning, match="renamed.*rpy_norm.*geodesic"):
        assert m["peak_orientation_error_deg"] == pytest.approx(norm)
    with pytest.warns(DeprecationWarning):
        assert m.get("final_orientation_error_deg") == pytest.approx(norm)
    with pytest.warns(DeprecationWarning):
        assert "final_orientation_error_deg" in m
    # An older result's old key is read under the new name; pickling (the
    # study's workers) keeps the type and the values.
    old = Metrics.from_dict({"peak_orientation_error_deg": 7.0})
    assert dict(old) == {"peak_orientation_error_rpy_norm_deg": 7.0}
    copy = pickle.loads(pickle.dumps(m))
    assert type(copy) is Metrics and copy.as_dict() == m.as_dict()


def test_every_metric_has_a_unit_in_the_table_and_its_doc():
    """The units table covers each field of Metrics and Impact, and the unit
    of each is the one its docstring gives in parentheses."""
    for cls, table in ((Metrics, UNITS), (Impact, IMPACT_UNITS)):
        fields = [f.name for f in dc.fields(cls)]
        assert set(fields) <= set(table), set(fields) - set(table)
        doc = inspect.getdoc(cls)
        for name in fields:
            match = re.search(rf"^    {name}: (.*?)(?=^    \w+:|\Z)", doc, re.M | re.S)
            assert match, name
            entry = " ".join(match.group(1).split())
            unit = table[name]
            if unit:
                assert re.search(rf"\({re.escape(unit)}[;,)]", entry), (name, entry)
            else:
                assert not re.search(r"\((s|m|N|Nm|m/s|rad/s|deg)[;,)]", entry), (
                    name,
                    entry,
                )
    # Impact is the unit table's only other record; the study rows' own
    # keys are in UNITS too.
    assert set(IMPACT_UNITS) == {f.name for f in dc.fields(Impact)}


def test_metrics_in_attributes_and_json_form_agree():
    logs = _logs()
    window = (logs["time"] >= 0.2) & (logs["time"] <= 0.25)
    logs["contact_force"][window] = 30.0
    logs["contact_force_links"][window, 4] = 30.0
    transitions = [Transition(0.21, Mode.NOMINAL, Mode.REFLEX, 3, 2.0, "CD > 1")]
    m = compute_metrics(logs, transitions)
    (impact,) = m.impacts
    assert impact.links == ("link 4",) and m["impacts"][0]["links"] == ["link 4"]
    assert m.modes_visited == (Mode.NOMINAL, Mode.REFLEX)
    assert m["modes_visited"] == ["NOMINAL", "REFLEX"]
    assert m.abort_time == 0.21 and m["abort_joint"] == 4
    assert list(m) == [f.name for f in dc.fields(Metrics)]
    assert Metrics.from_dict(json.loads(json.dumps(m.as_dict()))) == m
