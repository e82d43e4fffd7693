"""Metrics of one run, computed from its evenly sampled logs.

Every number here is computed from the logs of a run (and the supervisor's
record); nothing is copied from the paper. The paper's numbers live in
:mod:`lwr_safety.paper` and appear only beside ours.
"""

import warnings

import numpy as np

from lwr_safety.kinematics import wrap_angle
from lwr_safety.modes import Mode

IMPACT_FORCE_THRESHOLD = 0.1
"""A sample belongs to an impact when the contact force exceeds this (N)."""

REST_SPEED = 1.0e-2
"""The arm is at rest when every joint speed is below this (rad/s)."""

ABORT_AFTER_IMPACT = 0.02
"""An abort up to this long (s) after an impact's last sample in contact
belongs to that impact: the residual lags the contact torque by about 1/K_I
(10 ms at the paper's K_I = 100)."""

REST_FRACTION = 0.05
"""The relative rest criterion: every joint speed below this fraction of its
own peak after the abort (dimensionless)."""

BODY_LABELS = ["base"] + [f"link {i}" for i in range(1, 8)]

RENAMED_KEYS = {
    "peak_orientation_error_deg": "peak_orientation_error_rpy_norm_deg",
    "final_orientation_error_deg": "final_orientation_error_rpy_norm_deg",
}
"""Old metric names and their new ones: the norm of the three roll-pitch-yaw
angle errors is not a rotation angle (it exceeds 180 deg); the rotation
angle is ``peak_orientation_geodesic_deg``. The old names still read, with a
DeprecationWarning, for one release."""


class Metrics(dict):
    """The metrics of a run: a dict whose renamed keys still read, with a warning.

    ``metrics["peak_orientation_error_deg"]`` (and ``get``, ``in``) gives
    the value of its new name (:data:`RENAMED_KEYS`) and warns; iteration,
    ``keys()`` and JSON show the new names only. A dict saved with an old
    name (an older ``result.json``) is read under the new one.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for old, new in RENAMED_KEYS.items():
            if dict.__contains__(self, old):
                value = dict.pop(self, old)
                dict.setdefault(self, new, value)

    @staticmethod
    def _new_name(key):
        new = RENAMED_KEYS.get(key) if isinstance(key, str) else None
        if new is not None:
            hint = (
                "; the rotation angle is peak_orientation_geodesic_deg"
                if key.startswith("peak")
                else "; the rotation angle is final_orientation_geodesic_deg"
            )
            warnings.warn(
                f"metric '{key}' is renamed '{new}' (the norm of the three "
                f"roll-pitch-yaw angle errors, not a rotation angle){hint}",
                DeprecationWarning,
                stacklevel=3,
            )
            return new
        return key

    def __getitem__(self, key):
        return super().__getitem__(self._new_name(key))

    def get(self, key, default=None):
        """``dict.get``, a renamed key read under its new name."""
        return super().get(self._new_name(key), default)

    def __contains__(self, key):
        return super().__contains__(self._new_name(key))

    def __reduce__(self):
        return (Metrics, (dict(self),))


def position_error(logs: dict) -> np.ndarray:
    """e_p = p_d - p (m), (N, 3)."""
    return logs["x_desired"][:, :3] - logs["x"][:, :3]


def orientation_error(logs: dict) -> np.ndarray:
    """The Euler-angle part of e = x_d - x, wrapped (rad), (N, 3)."""
    return wrap_angle(logs["x_desired"][:, 3:] - logs["x"][:, 3:])


def _rpy_to_rotation(rpy: np.ndarray) -> np.ndarray:
    """Drake's roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) as matrices, (N, 3, 3)."""
    cr, cp, cy = (np.cos(rpy[:, i]) for i in range(3))
    sr, sp, sy = (np.sin(rpy[:, i]) for i in range(3))
    R = np.empty((len(rpy), 3, 3))
    R[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], 1)
    R[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], 1)
    R[:, 2] = np.stack([-sp, cp * sr, cp * cr], 1)
    return R


def orientation_error_angle(logs: dict) -> np.ndarray:
    """The geodesic orientation error (rad), (N,).

    The angle of the rotation R_WD R_WE^T that takes the end-effector frame E
    to the desired one D: independent of the Euler-angle set, unlike the
    three angle errors of :func:`orientation_error`.
    """
    R_WD = _rpy_to_rotation(logs["x_desired"][:, 3:])
    R_WE = _rpy_to_rotation(logs["x"][:, 3:])
    trace = np.einsum("nij,nij->n", R_WD, R_WE)
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def filtered_contact_torque(time: np.ndarray, tau_K: np.ndarray, K_I) -> np.ndarray:
    """tau_K filtered by K_I / (s + K_I), eq. (8), from zero initial value.

    The filter is integrated exactly for a tau_K that is piecewise linear
    between the samples.

    Args:
        time: sample times (s), (N,).
        tau_K: generalized contact forces (Nm), (N, n).
        K_I: the observer gain (1/s), scalar or (n,).

    Returns:
        The filtered torque (Nm), (N, n).
    """
    K = np.broadcast_to(np.asarray(K_I, dtype=float), tau_K.shape[1:])
    y = np.zeros_like(tau_K)
    for k in range(1, len(time)):
        h = time[k] - time[k - 1]
        slope = (tau_K[k] - tau_K[k - 1]) / h
        decay = np.exp(-K * h)
        y[k] = tau_K[k] - slope / K + (y[k - 1] - tau_K[k - 1] + slope / K) * decay
    return y


def find_impacts(logs: dict, threshold: float = IMPACT_FORCE_THRESHOLD) -> list[dict]:
    """The intervals of contact, each with its peak force, links and speed.

    Returns:
        A list of dicts, in time order: ``start`` and ``end`` (s, the first and
        last samples above ``threshold``), ``peak_force`` (N) and
        ``peak_time`` (s), ``links`` (the bodies touched), ``speed`` and
        ``approach_speed`` (m/s, of the arm's contact point at ``start``),
        ``speed_at_peak`` (m/s, at ``peak_time``) and ``max_speed`` (m/s,
        the largest over the impact).
    """
    time = logs["time"]
    force = logs["contact_force"]
    above = force > threshold
    impacts = []
    k = 0
    n = len(time)
    while k < n:
        if not above[k]:
            k += 1
            continue
        start = k
        while k < n and above[k]:
            k += 1
        end = k - 1
        window = slice(start, end + 1)
        peak = start + int(np.argmax(force[window]))
        touched = np.any(logs["contact_force_links"][window] > threshold, axis=0)
        impacts.append(
            {
                "start": float(time[start]),
                "end": float(time[end]),
                "peak_force": float(force[peak]),
                "peak_time": float(time[peak]),
                "links": [BODY_LABELS[i] for i in np.flatnonzero(touched)],
                "speed": float(logs["contact_speed"][start]),
                "approach_speed": float(logs["contact_approach_speed"][start]),
                "speed_at_peak": float(logs["contact_speed"][peak]),
                "max_speed": float(np.max(logs["contact_speed"][window])),
            }
        )
    return impacts


def _first_time(time: np.ndarray, mask: np.ndarray):
    hits = np.flatnonzero(mask)
    return float(time[hits[0]]) if hits.size else None


def _rest_time(time: np.ndarray, after: np.ndarray, moving: np.ndarray, start):
    """The first sample after which ``moving`` stays false, within ``after``.

    ``start`` if it never moves there; None if it still moves at the end or
    no sample lies within ``after``.
    """
    if not np.any(after):
        return None  # no sample after the abort: rest was never observed
    still_moving = np.flatnonzero(moving & after)
    if still_moving.size == 0:
        return start
    if still_moving[-1] + 1 < len(time):
        return float(time[still_moving[-1] + 1])
    return None


def compute_metrics(logs: dict, transitions: list[dict], r_low=None) -> Metrics:
    """Every metric of a run, as plain JSON-ready numbers.

    Each impact gets two detection delays: ``detection_delay``, from the
    impact's start (contact force above :data:`IMPACT_FORCE_THRESHOLD`) to
    the first CD > 1; and ``detection_delay_from_threshold``, from the first
    instant at which the true contact torque itself crosses a detection
    threshold (max_i |tau_K,i| / r_low,i > 1) to the first CD > 1: the delay
    that the observer adds, since no residual can flag a torque that is
    still below the thresholds. None where the event never happens.

    Args:
        logs: the run's logs (see :class:`lwr_safety.results.SimulationResult`).
        transitions: the supervisor's record, as dicts.
        r_low: the detection thresholds (Nm), n values; None to skip the
            threshold-based delay.

    Returns:
        A :class:`Metrics` dict; forces in N, speeds in m/s, times in s,
        position errors in m, orientation errors in deg, torques in Nm.
        Quantities that do not apply to a run (no impact, no abort) are
        None. The orientation errors: ``*_orientation_geodesic_deg``, the
        rotation angle between the desired and actual orientations;
        ``peak_orientation_angle_deg``, the largest single roll, pitch or yaw
        error; ``*_orientation_error_rpy_norm_deg``, the norm of the three
        roll-pitch-yaw errors (not a rotation angle).
    """
    time = logs["time"]
    e_p = np.linalg.norm(position_error(logs), axis=1)
    e_o = np.degrees(np.linalg.norm(orientation_error(logs), axis=1))
    e_geo = orientation_error_angle(logs)
    impacts = find_impacts(logs)
    detected = logs["collision_index"] > 1.0
    true_above = (
        np.max(np.abs(logs["tau_contact"]) / np.asarray(r_low), axis=1) > 1.0
        if r_low is not None
        else np.zeros(len(time), dtype=bool)
    )
    for impact in impacts:
        after = detected & (time >= impact["start"] - 1e-12)
        t = _first_time(time, after)
        impact["detection_delay"] = None if t is None else t - impact["start"]
        during = (time >= impact["start"] - 1e-12) & (time <= impact["end"] + 1e-12)
        t_true = _first_time(time, true_above & during)
        impact["torque_above_threshold"] = t_true is not None
        t_det = _first_time(time, detected & (time >= (t_true or 0.0) - 1e-12))
        impact["detection_delay_from_threshold"] = (
            None if t_true is None or t_det is None else t_det - t_true
        )
    peak = max(impacts, key=lambda i: i["peak_force"]) if impacts else None
    # The logged mode shows a change one sample late (the loggers publish at
    # t before the supervisor's update at t): add the record's modes too.
    codes = set(np.unique(logs["mode"]).tolist())
    codes |= {int(Mode[t["to"]]) for t in transitions}
    modes = [Mode(c).name for c in sorted(codes)]
    abort = next((t for t in transitions if t["to"] in ("ABORTED", "REFLEX")), None)
    abort_time = None if abort is None else abort["time"]
    rest_time = rest_time_relative = None
    if abort_time is not None:
        after = time > abort_time
        speed = np.abs(logs["v"])
        rest_time = _rest_time(
            time, after, np.max(speed, axis=1) >= REST_SPEED, abort_time
        )
        if np.any(after):
            # Relative: every joint below REST_FRACTION of its own post-abort
            # peak, with a floor of 1e-5 rad/s for a joint that hardly moved.
            bound = np.maximum(
                REST_FRACTION * np.max(speed[after], axis=0), REST_SPEED * 1e-3
            )
            rest_time_relative = _rest_time(
                time, after, np.any(speed >= bound, axis=1), abort_time
            )
    abort_impact = None
    if abort is not None:
        # The last impact that began before the abort, if the abort came
        # during it or within ABORT_AFTER_IMPACT of its end.
        started = [
            k for k, i in enumerate(impacts) if i["start"] - 1e-12 <= abort["time"]
        ]
        if started and (
            abort["time"] <= impacts[started[-1]]["end"] + ABORT_AFTER_IMPACT + 1e-12
        ):
            abort_impact = started[-1] + 1
    delays = [i["detection_delay"] for i in impacts if i["detection_delay"] is not None]
    delays_thr = [
        i["detection_delay_from_threshold"]
        for i in impacts
        if i["detection_delay_from_threshold"] is not None
    ]
    first_detection = _first_time(time, detected)
    return Metrics(
        {
            "peak_contact_force": float(np.max(logs["contact_force"])),
            "peak_contact_force_time": float(time[np.argmax(logs["contact_force"])]),
            "contact_speed_at_peak_impact": None if peak is None else peak["speed"],
            "contact_speed_at_peak_force": None
            if peak is None
            else peak["speed_at_peak"],
            "max_contact_speed_at_peak_impact": None
            if peak is None
            else peak["max_speed"],
            "max_contact_speed": max((i["max_speed"] for i in impacts), default=None),
            "approach_speed_at_peak_impact": None
            if peak is None
            else peak["approach_speed"],
            "num_impacts": len(impacts),
            "impacts": impacts,
            "links_hit": sorted({link for i in impacts for link in i["links"]}),
            "first_detection_time": first_detection,
            "max_detection_delay": max(delays) if delays else None,
            "max_detection_delay_from_threshold": max(delays_thr)
            if delays_thr
            else None,
            "undetected_impacts": sum(i["detection_delay"] is None for i in impacts),
            "peak_position_error": float(np.max(e_p)),
            "final_position_error": float(e_p[-1]),
            # The norm of the three roll-pitch-yaw errors (not a rotation angle).
            "peak_orientation_error_rpy_norm_deg": float(np.max(e_o)),
            # The largest single roll, pitch or yaw error: what the paper's
            # orientation-error figures plot.
            "peak_orientation_angle_deg": float(
                np.degrees(np.max(np.abs(orientation_error(logs))))
            ),
            "final_orientation_error_rpy_norm_deg": float(e_o[-1]),
            # The geodesic angle between the desired and actual orientations.
            "peak_orientation_geodesic_deg": float(np.degrees(np.max(e_geo))),
            "final_orientation_geodesic_deg": float(np.degrees(e_geo[-1])),
            "peak_residual": np.max(np.abs(logs["residual"]), axis=0).tolist(),
            "peak_contact_torque": np.max(np.abs(logs["tau_contact"]), axis=0).tolist(),
            "modes_visited": modes,
            "abort_time": abort_time,
            # The joint (1-based) whose residual decided the abort, its value
            # (Nm) and the impact (1-based, in time order) it happened in.
            "abort_joint": None if abort is None else abort["joint"],
            "abort_residual": None if abort is None else abort["value"],
            "abort_impact": abort_impact,
            "rest_time": rest_time,
            "rest_time_relative": rest_time_relative,
            "final_joint_speed": float(np.max(np.abs(logs["v"][-1]))),
            "saturated_fraction": float(
                np.mean(np.any(logs["tau"] != logs["tau_unsaturated"], axis=1))
            ),
        }
    )
