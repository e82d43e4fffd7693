"""Metrics of one run, computed from its evenly sampled logs.

Every number here is computed from the logs of a run (and the supervisor's
record); nothing is copied from the paper. The paper's numbers live in
:mod:`lwr_safety.paper` and appear only beside ours.
"""

import dataclasses as dc
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from lwr_safety.kinematics import wrap_angle
from lwr_safety.modes import Mode, Transition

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


class _JsonView(Mapping):
    """Read access by key to the JSON form (:meth:`as_dict`) of a dataclass.

    ``obj["key"]`` is ``obj.as_dict()["key"]``: plain numbers, lists, mode
    names and dicts, as saved in ``result.json``; iteration gives the keys
    in field order, and a view equals any mapping with the same JSON form.
    """

    def __getitem__(self, key):
        return self.as_dict()[key]

    def __iter__(self):
        return iter(self.as_dict())

    def __len__(self):
        return len(self.as_dict())


def _known(cls, data: dict, what: str) -> tuple[dict, dict]:
    """``data`` split into the fields of ``cls`` (missing ones None) and the rest."""
    if not isinstance(data, Mapping):
        raise TypeError(f"{what} must be a dict, got {type(data).__name__}")
    names = [f.name for f in dc.fields(cls)]
    known = {name: data.get(name) for name in names}
    extra = {k: v for k, v in data.items() if k not in known}
    return known, extra


@dc.dataclass(frozen=True, eq=False)
class Impact(_JsonView):
    """One interval of contact (contact force above :data:`IMPACT_FORCE_THRESHOLD`).

    ``impact["start"]`` reads the JSON form (see :class:`Metrics`).

    Attributes:
        start: the first sample in contact (s).
        end: the last sample in contact (s).
        peak_force: the largest contact force on the arm (N).
        peak_time: when it happened (s).
        links: the bodies touched (``"base"``, ``"link 1"``...).
        speed: the speed of the arm's contact point at ``start`` (m/s).
        approach_speed: its normal (approach) component at ``start`` (m/s).
        speed_at_peak: the contact point's speed at ``peak_time`` (m/s).
        max_speed: the largest contact-point speed over the impact (m/s).
        detection_delay: from ``start`` to the first CD > 1 (s); None if
            never detected (or not computed, see :func:`find_impacts`).
        torque_above_threshold: whether the true contact torque crossed a
            detection threshold during the impact (max_i |tau_K,i| / r_low,i
            > 1).
        detection_delay_from_threshold: from that crossing to the first
            CD > 1 (s); None when either never happens.
    """

    start: float
    end: float
    peak_force: float
    peak_time: float
    links: tuple[str, ...]
    speed: float
    approach_speed: float
    speed_at_peak: float
    max_speed: float
    detection_delay: float | None = None
    torque_above_threshold: bool = False
    detection_delay_from_threshold: float | None = None

    def as_dict(self) -> dict:
        """The JSON form: the fields, ``links`` as a list."""
        out = {f.name: getattr(self, f.name) for f in dc.fields(self)}
        out["links"] = list(self.links)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Impact":
        """An impact from its JSON form (a field missing there is None)."""
        known, _ = _known(cls, data, "an impact")
        known["links"] = tuple(known["links"] or ())
        return cls(**known)


RENAMED_KEYS = {
    "peak_orientation_error_deg": "peak_orientation_error_rpy_norm_deg",
    "final_orientation_error_deg": "final_orientation_error_rpy_norm_deg",
}
"""Old metric names and their new ones: the norm of the three roll-pitch-yaw
angle errors is not a rotation angle (it exceeds 180 deg); the rotation
angle is ``peak_orientation_geodesic_deg``. The old names still read, with a
DeprecationWarning, for one release."""


def _new_name(key):
    """``key``, or its new name with a DeprecationWarning if it was renamed."""
    new = RENAMED_KEYS.get(key) if isinstance(key, str) else None
    if new is None:
        return key
    which = "peak" if key.startswith("peak") else "final"
    warnings.warn(
        f"metric '{key}' is renamed '{new}' (the norm of the three roll-pitch-yaw "
        f"angle errors, not a rotation angle); the rotation angle is "
        f"{which}_orientation_geodesic_deg",
        DeprecationWarning,
        stacklevel=3,
    )
    return new


@dc.dataclass(frozen=True, eq=False)
class Metrics(_JsonView):
    """The metrics of one run, computed from its logs (:func:`compute_metrics`).

    The attributes are typed (Impact objects, Mode values, tuples); for the
    JSON form, ``metrics["peak_contact_force"]`` (and ``get``, ``in``,
    ``items()``) reads :meth:`as_dict`, as ``result.json`` holds it. The
    renamed keys of :data:`RENAMED_KEYS` still read there, with a
    DeprecationWarning. Quantities that do not apply to a run (no impact, no
    abort) are None. The units are those of :data:`lwr_safety.formatting.UNITS`.

    Attributes:
        peak_contact_force: the largest contact force on the arm (N).
        peak_contact_force_time: when it happened (s).
        contact_speed_at_peak_impact: the contact point's speed at the start
            of the impact with the largest force (m/s).
        contact_speed_at_peak_force: its speed at that impact's peak (m/s).
        max_contact_speed_at_peak_impact: its largest speed during that
            impact (m/s).
        max_contact_speed: the largest contact-point speed over every
            impact (m/s).
        approach_speed_at_peak_impact: the normal (approach) speed at the
            start of the impact with the largest force (m/s).
        num_impacts: the number of impacts.
        impacts: the impacts, in time order.
        links_hit: the bodies touched by any impact, sorted.
        first_detection_time: the first sample with CD > 1 (s).
        max_detection_delay: the largest :attr:`Impact.detection_delay` (s).
        max_detection_delay_from_threshold: the largest
            :attr:`Impact.detection_delay_from_threshold` (s).
        undetected_impacts: the impacts never followed by CD > 1.
        peak_position_error: the largest |e_p| (m).
        final_position_error: |e_p| at the end (m).
        peak_orientation_error_rpy_norm_deg: the largest norm of the three
            roll-pitch-yaw errors (deg; not a rotation angle).
        peak_orientation_angle_deg: the largest single roll, pitch or yaw
            error (deg): what the paper's orientation-error figures plot.
        final_orientation_error_rpy_norm_deg: that norm at the end (deg).
        peak_orientation_geodesic_deg: the largest rotation angle between
            the desired and actual orientations (deg).
        final_orientation_geodesic_deg: that angle at the end (deg).
        peak_residual: max_t |r_i| per joint (Nm).
        peak_contact_torque: max_t |tau_K,i| per joint (Nm).
        modes_visited: the supervisor's modes during the run, in code order.
        abort_time: the time of the abort (ABORTED or REFLEX) (s).
        abort_joint: the joint (1-based) whose residual decided the abort.
        abort_residual: that residual at the abort (Nm, signed).
        abort_impact: the impact (1-based, in time order) the abort came in.
        rest_time: when every joint speed stays below :data:`REST_SPEED`
            after the abort (s).
        rest_time_relative: when every joint speed stays below
            :data:`REST_FRACTION` of its own post-abort peak (s).
        final_joint_speed: max_i |qdot_i| at the end (rad/s).
        saturated_fraction: the fraction of samples with a torque at its
            effort limit (dimensionless).
        final_torque_minus_gravity: max_i |tau_i - g_i(q)| at the end (Nm);
            None without the logged ``gravity_torque``.
    """

    peak_contact_force: float
    peak_contact_force_time: float
    contact_speed_at_peak_impact: float | None
    contact_speed_at_peak_force: float | None
    max_contact_speed_at_peak_impact: float | None
    max_contact_speed: float | None
    approach_speed_at_peak_impact: float | None
    num_impacts: int
    impacts: tuple[Impact, ...]
    links_hit: tuple[str, ...]
    first_detection_time: float | None
    max_detection_delay: float | None
    max_detection_delay_from_threshold: float | None
    undetected_impacts: int
    peak_position_error: float
    final_position_error: float
    peak_orientation_error_rpy_norm_deg: float
    peak_orientation_angle_deg: float
    final_orientation_error_rpy_norm_deg: float
    peak_orientation_geodesic_deg: float
    final_orientation_geodesic_deg: float
    peak_residual: tuple[float, ...]
    peak_contact_torque: tuple[float, ...]
    modes_visited: tuple[Mode, ...]
    abort_time: float | None
    abort_joint: int | None
    abort_residual: float | None
    abort_impact: int | None
    rest_time: float | None
    rest_time_relative: float | None
    final_joint_speed: float
    saturated_fraction: float
    final_torque_minus_gravity: float | None = None

    def __getitem__(self, key):
        return self.as_dict()[_new_name(key)]

    def __contains__(self, key):
        return _new_name(key) in self.as_dict()

    def get(self, key, default=None):
        """``dict.get`` on the JSON form, a renamed key read under its new name."""
        return self.as_dict().get(_new_name(key), default)

    @property
    def missing(self) -> frozenset:
        """The metrics that a loaded JSON form lacked (None here, absent there)."""
        return getattr(self, "_missing", frozenset())

    def as_dict(self) -> dict:
        """The JSON form, as in ``result.json`` and ``metrics.json``.

        Impacts as dicts, tuples as lists, modes by name; the metrics
        :attr:`missing` from a loaded form stay absent, and its entries
        that are no metric are kept.
        """
        out = {}
        for f in dc.fields(self):
            if f.name in self.missing:
                continue
            value = getattr(self, f.name)
            if f.name == "impacts":
                value = [impact.as_dict() for impact in value]
            elif f.name == "modes_visited":
                value = [Mode(m).name for m in value]
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        out.update(getattr(self, "_extra", {}))
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Metrics":
        """Metrics from their JSON form (e.g. a saved ``result.json``).

        The old names of :data:`RENAMED_KEYS` are read under the new ones; a
        metric missing there (a result saved by an older version) is None
        and listed in :attr:`missing`.
        """
        data = dict(data)
        for old, new in RENAMED_KEYS.items():
            if old in data:
                value = data.pop(old)
                data.setdefault(new, value)
        known, extra = _known(cls, data, "metrics")
        known["impacts"] = tuple(Impact.from_dict(i) for i in known["impacts"] or ())
        known["modes_visited"] = tuple(Mode[m] for m in known["modes_visited"] or ())
        for name in ("links_hit", "peak_residual", "peak_contact_torque"):
            known[name] = tuple(known[name] or ())
        metrics = cls(**known)
        object.__setattr__(metrics, "_extra", extra)
        object.__setattr__(
            metrics, "_missing", frozenset(k for k in known if k not in data)
        )
        return metrics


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


def find_impacts(logs: dict, threshold: float = IMPACT_FORCE_THRESHOLD) -> list[Impact]:
    """The intervals of contact, each with its peak force, links and speed.

    Returns:
        The :class:`Impact` objects, in time order, their detection delays
        not computed (None; :func:`compute_metrics` fills them in).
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
            Impact(
                start=float(time[start]),
                end=float(time[end]),
                peak_force=float(force[peak]),
                peak_time=float(time[peak]),
                links=tuple(BODY_LABELS[i] for i in np.flatnonzero(touched)),
                speed=float(logs["contact_speed"][start]),
                approach_speed=float(logs["contact_approach_speed"][start]),
                speed_at_peak=float(logs["contact_speed"][peak]),
                max_speed=float(np.max(logs["contact_speed"][window])),
            )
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


def gravity_torques(plant, q: np.ndarray) -> np.ndarray:
    """g(q) (Nm) of ``plant`` at each row of ``q``, (N, n).

    Args:
        plant: a finalized arm-only MultibodyPlant (e.g.
            :func:`lwr_safety.plant.make_arm_plant`).
        q: joint positions (rad), (N, n).
    """
    from lwr_safety import dynamics

    context = plant.CreateDefaultContext()
    q = np.asarray(q, dtype=float)
    g = np.empty_like(q)
    for k in range(len(q)):
        plant.SetPositions(context, q[k])
        g[k] = dynamics.gravity(plant, context)
    return g


def compute_metrics(
    logs: dict, transitions: Sequence[Transition], r_low=None
) -> Metrics:
    """Every metric of a run (see :class:`Metrics`).

    Each impact gets two detection delays: ``detection_delay``, from the
    impact's start (contact force above :data:`IMPACT_FORCE_THRESHOLD`) to
    the first CD > 1; and ``detection_delay_from_threshold``, from the first
    instant at which the true contact torque itself crosses a detection
    threshold (max_i |tau_K,i| / r_low,i > 1) to the first CD > 1: the delay
    that the observer adds, since no residual can flag a torque that is
    still below the thresholds. None where the event never happens.

    Args:
        logs: the run's logs (see :class:`lwr_safety.results.SimulationResult`);
            with ``gravity_torque``, the final torque is compared with it.
        transitions: the supervisor's record.
        r_low: the detection thresholds (Nm), n values; None to skip the
            threshold-based delay.

    Returns:
        The :class:`Metrics`.
    """
    time = logs["time"]
    e_p = np.linalg.norm(position_error(logs), axis=1)
    e_o = np.degrees(np.linalg.norm(orientation_error(logs), axis=1))
    e_geo = orientation_error_angle(logs)
    detected = logs["collision_index"] > 1.0
    true_above = (
        np.max(np.abs(logs["tau_contact"]) / np.asarray(r_low), axis=1) > 1.0
        if r_low is not None
        else np.zeros(len(time), dtype=bool)
    )
    impacts = []
    for impact in find_impacts(logs):
        after = detected & (time >= impact.start - 1e-12)
        t = _first_time(time, after)
        during = (time >= impact.start - 1e-12) & (time <= impact.end + 1e-12)
        t_true = _first_time(time, true_above & during)
        t_det = _first_time(time, detected & (time >= (t_true or 0.0) - 1e-12))
        impacts.append(
            dc.replace(
                impact,
                detection_delay=None if t is None else t - impact.start,
                torque_above_threshold=t_true is not None,
                detection_delay_from_threshold=(
                    None if t_true is None or t_det is None else t_det - t_true
                ),
            )
        )
    peak = max(impacts, key=lambda i: i.peak_force) if impacts else None
    # The logged mode shows a change one sample late (the loggers publish at
    # t before the supervisor's update at t): add the record's modes too.
    codes = set(np.unique(logs["mode"]).tolist())
    codes |= {int(t.to_mode) for t in transitions}
    abort = next(
        (t for t in transitions if t.to_mode in (Mode.ABORTED, Mode.REFLEX)), None
    )
    abort_time = None if abort is None else abort.time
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
        started = [k for k, i in enumerate(impacts) if i.start - 1e-12 <= abort.time]
        if started and (
            abort.time <= impacts[started[-1]].end + ABORT_AFTER_IMPACT + 1e-12
        ):
            abort_impact = started[-1] + 1
    delays = [i.detection_delay for i in impacts if i.detection_delay is not None]
    delays_thr = [
        i.detection_delay_from_threshold
        for i in impacts
        if i.detection_delay_from_threshold is not None
    ]
    torque_minus_gravity = None
    if "gravity_torque" in logs:
        # The steady torque against gravity at the final configuration.
        torque_minus_gravity = float(
            np.max(np.abs(logs["tau"][-1] - logs["gravity_torque"][-1]))
        )
    return Metrics(
        peak_contact_force=float(np.max(logs["contact_force"])),
        peak_contact_force_time=float(time[np.argmax(logs["contact_force"])]),
        contact_speed_at_peak_impact=None if peak is None else peak.speed,
        contact_speed_at_peak_force=None if peak is None else peak.speed_at_peak,
        max_contact_speed_at_peak_impact=None if peak is None else peak.max_speed,
        max_contact_speed=max((i.max_speed for i in impacts), default=None),
        approach_speed_at_peak_impact=None if peak is None else peak.approach_speed,
        num_impacts=len(impacts),
        impacts=tuple(impacts),
        links_hit=tuple(sorted({link for i in impacts for link in i.links})),
        first_detection_time=_first_time(time, detected),
        max_detection_delay=max(delays) if delays else None,
        max_detection_delay_from_threshold=max(delays_thr) if delays_thr else None,
        undetected_impacts=sum(i.detection_delay is None for i in impacts),
        peak_position_error=float(np.max(e_p)),
        final_position_error=float(e_p[-1]),
        peak_orientation_error_rpy_norm_deg=float(np.max(e_o)),
        peak_orientation_angle_deg=float(
            np.degrees(np.max(np.abs(orientation_error(logs))))
        ),
        final_orientation_error_rpy_norm_deg=float(e_o[-1]),
        peak_orientation_geodesic_deg=float(np.degrees(np.max(e_geo))),
        final_orientation_geodesic_deg=float(np.degrees(e_geo[-1])),
        peak_residual=tuple(np.max(np.abs(logs["residual"]), axis=0).tolist()),
        peak_contact_torque=tuple(np.max(np.abs(logs["tau_contact"]), axis=0).tolist()),
        modes_visited=tuple(Mode(c) for c in sorted(codes)),
        abort_time=abort_time,
        abort_joint=None if abort is None else abort.joint + 1,
        abort_residual=None if abort is None else abort.value,
        abort_impact=abort_impact,
        rest_time=rest_time,
        rest_time_relative=rest_time_relative,
        final_joint_speed=float(np.max(np.abs(logs["v"][-1]))),
        saturated_fraction=float(
            np.mean(np.any(logs["tau"] != logs["tau_unsaturated"], axis=1))
        ),
        final_torque_minus_gravity=torque_minus_gravity,
    )
