"""The detection campaign: false alarms and missed impacts on a real robot.

``lwr-safety campaign detection --runs N --seed S --out DIR`` runs N seeded
random scenes (:func:`lwr_safety.campaigns.scenes.random_scene`), half of
them free motions with no sphere, half with a sphere placed to be hit,
each under real-robot conditions drawn from its own seed
(:func:`real_robot_conditions`: 1 kHz sampling, encoder quantization,
differentiated velocities, torque noise and a one-sample delay, +-10 %
errors on every link's mass and inertia and on the reflected inertias,
joint friction that the observer models with +-10 % error; with
``--identified``, the robot's model is identified first and the observer
aligned with the torque delay, see :data:`RECOMMENDED_IDENTIFIED`). It
writes:

- ``campaign.csv``, one row per run (:data:`COLUMNS`; units in
  :data:`UNITS`): whether the supervisor would leave NOMINAL with no
  contact (``false_alarm``), the peak contact force, whether a contact of
  at least :data:`DETECT_FORCE` was detected and with what delay from the
  first contact, for the campaign's thresholds (by default the library's
  recommended ones, :data:`RECOMMENDED`) and, with the prefix ``paper_``,
  for the paper's fixed r_low on the same runs; ``ideal_delay``: the delay
  of an ideal detector that saw the plant's exact contact torque through
  the campaign's thresholds (what the thresholds alone allow; the rest of
  ``delay`` is the residual's lag, and its low-pass's if it has one);
- ``summary.json`` (:func:`summarize`): false alarms (runs and per hour of
  motion), impacts of at least :data:`TARGET_FORCE` detected, median and
  largest delays, for both threshold sets, and the thresholds proposed from
  the free runs (:func:`propose_r_low`);
- ``roc.png`` (:func:`plot_roc`): the false-alarm rate against the
  missed-detection rate as every threshold is scaled by s;
- ``scenarios/run_NNNN.yaml``: the scenario of every run.

The runs detect but do not react (``supervisor.react: false``): the motion,
and so the residual, does not depend on the thresholds, which makes the
comparison of threshold sets, and the ROC computed from the logged maxima
of CD = max_i |r_i| / r_thr,i, exact for every threshold scale. The peak
force is therefore that of the contact without a reaction. A false alarm is
a CD > 1 before the first contact (contact force above
:data:`lwr_safety.metrics.IMPACT_FORCE_THRESHOLD`); detections are looked
for from the first contact until :data:`CONTACT_TAIL` after the last.
"""

from __future__ import annotations

import copy
import csv
import dataclasses as dc
import functools
import json
import math
import shutil
import time as wall_clock
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lwr_safety.metrics import ABORT_AFTER_IMPACT, IMPACT_FORCE_THRESHOLD
from lwr_safety.plant import RobotConfig
from lwr_safety.scenario import (
    ENCODER_RESOLUTION_MOTOR_SIDE,
    NUM_JOINTS,
    PAPER_EFFORT_LIMITS,
    Scenario,
    ScenarioError,
    SupervisorConfig,
    apply_overrides,
    load_scenario,
    scenario_to_yaml,
    validate_scenario,
)

DETECT_FORCE = 10.0
"""A contact counts as one to detect when its peak force reaches this (N)."""

TARGET_FORCE = 20.0
"""Every impact with a peak of at least this must be detected (N)."""

CONTACT_TAIL = ABORT_AFTER_IMPACT
"""Detections up to this long after the last contact sample still count (s):
the residual lags the contact torque by about 1/K_I."""

PAPER_R_LOW = list(SupervisorConfig().r_low)
"""The paper's fixed thresholds r_low (Nm): 1 % of the maximum torques."""

MODEL_ERROR = 0.1
"""The default model error of the campaign (fraction): +-10 %."""

TORQUE_NOISE_FRACTION = 0.0025
"""Default standard deviation of the torque noise, as a fraction of each
joint's torque limit (0.5 Nm on joints 1-2, 0.1 Nm on joints 6-7)."""

VELOCITY_CUTOFF = 200.0
"""Default cut-off of the differentiated velocity's low-pass (Hz)."""


def velocity_lag(period: float = 1e-3, velocity_cutoff: float = VELOCITY_CUTOFF):
    """How late the campaign's differentiated velocity is (s).

    :func:`~lwr_safety.systems.joint_sensing.differentiated_velocity_lag`.
    """
    from lwr_safety.systems.joint_sensing import differentiated_velocity_lag

    return differentiated_velocity_lag(period, velocity_cutoff)


@functools.lru_cache(maxsize=1)
def largest_joint_inertias(samples: int = 500) -> tuple[float, ...]:
    """The largest M_ii(q) over the joint ranges (kg m^2), rotors included.

    The arm model's, over ``samples`` seeded poses uniform in its joint
    limits.
    """
    from lwr_safety.plant import make_arm_plant

    plant = make_arm_plant(RobotConfig())
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    low, high = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    largest = np.zeros(plant.num_velocities())
    for _ in range(samples):
        plant.SetPositions(context, rng.uniform(low, high))
        largest = np.maximum(largest, np.diag(plant.CalcMassMatrix(context)))
    return tuple(float(m) for m in largest)


def dynamic_gains(
    model_error: float = MODEL_ERROR,
    K_I: float = 100.0,
    period: float = 1e-3,
    velocity_cutoff: float = VELOCITY_CUTOFF,
    lag_terms: bool = False,
    friction_spread: float = MODEL_ERROR,
    momentum_lag_compensation: bool = False,
) -> dict:
    """The dynamic threshold's gains for a model error of +-``model_error``.

    - k_v = x F_V: the error of the observer's viscous friction;
    - k_a = (x + K_I lag) B: the error of the reflected inertias B, and the
      momentum error of a velocity measured ``lag`` late
      (:func:`velocity_lag`), which the residual's gain K_I turns into a
      torque;
    - k_tau = 0.3 x: the masses' error on the torque that holds the arm
      (the links' independent errors partly cancel in g; 0.3 is what free
      runs needed).

    With ``lag_terms`` the late velocity is bounded by the terms made for
    it instead (see :class:`~lwr_safety.systems.dynamic_threshold.
    DynamicThreshold`): k_a = x B, the friction model's error where its
    Coulomb term turns, for a Coulomb friction of Jubien et al.'s F_S times
    1 + ``friction_spread`` (that of any arm whose friction is off by up to
    that: an identified observer models the arm's own), and the momentum's
    error, predicted from the torque that accelerates the arm (gain 1: the
    prediction itself; what it leaves is r_low's). With
    ``momentum_lag_compensation`` as well, that prediction is subtracted
    from the residual instead (``momentum_lag_compensation: True``, the gain
    left out). ``K_I`` sizes k_a only without ``lag_terms``.

    Returns:
        The gain lists, by scenario field name (with ``lag_terms``, also
        ``threshold_reversal_gain`` and ``threshold_momentum_lag_gain`` or
        ``momentum_lag_compensation``).

    Raises:
        ValueError: ``momentum_lag_compensation`` without ``lag_terms``
            (the acceleration gain would then cover the error cancelled).
    """
    if momentum_lag_compensation and not lag_terms:
        raise ValueError(
            "dynamic_gains: momentum_lag_compensation needs lag_terms=True "
            "(without it k_a covers the late velocity's error)"
        )
    from lwr_safety.scenario import JUBIEN_COULOMB, JUBIEN_VISCOUS, REFLECTED_INERTIA

    lag = velocity_lag(period, velocity_cutoff)
    gains = {
        "threshold_velocity_gain": [model_error * f for f in JUBIEN_VISCOUS],
        "threshold_acceleration_gain": [
            (model_error + K_I * lag) * b for b in REFLECTED_INERTIA
        ],
        "threshold_torque_gain": [0.3 * model_error] * NUM_JOINTS,
    }
    if lag_terms:
        gains["threshold_acceleration_gain"] = [
            model_error * b for b in REFLECTED_INERTIA
        ]
        gains["threshold_reversal_gain"] = [
            (1.0 + friction_spread) * f for f in JUBIEN_COULOMB
        ]
        if momentum_lag_compensation:
            gains["momentum_lag_compensation"] = True
        else:
            gains["threshold_momentum_lag_gain"] = [1.0] * NUM_JOINTS
    return gains


RECOMMENDED = {
    "threshold": "dynamic",
    # propose_r_low(rows, 1.5) on the 34 unsaturated free runs of
    # lwr-safety campaign detection --runs 40 --seed 1000 --collision-fraction 0
    "r_low": [2.56, 3.06, 2.16, 2.34, 1.61, 0.98, 0.96],
    **dynamic_gains(),
}
"""The library's recommended thresholds for the default conditions: the
gains of :func:`dynamic_gains` and the r_low that :func:`propose_r_low`
gives from a calibration campaign of free runs (see the README); checked on
campaigns with other seeds."""

IDENTIFIED_MODEL_ERROR = 0.02
"""The model error the thresholds assume once the model is identified
(fraction): the identified model's torque error on a motion it was not
identified from is about a tenth of that of a +-10 % model (see
:mod:`lwr_safety.identification`); twice that, for margin."""

IDENTIFIED_K_I = 400.0
"""The observer's gain for an identified robot (1/s), joints 3-7: with the
model's error gone and the late velocity's error cancelled, a fast
residual's noise is affordable behind the residual's low-pass
(:data:`IDENTIFIED_RESIDUAL_CUTOFF`)."""

IDENTIFIED_SHOULDER_K_I = 200.0
"""The observer's gain for an identified robot's joints 1 and 2 (1/s): their
M_ii, the largest, makes the quantized velocity's noise in r (K_I M qd)
the largest too; at half the gain their r_low halves, so that a push near
the shoulder's axes, whose torque is small there, is still seen."""

IDENTIFIED_RESIDUAL_CUTOFF = 100.0
"""The cut-off of the low-pass on the residual the supervisor compares, for
an identified robot (Hz): it cuts the quantized velocity's noise that the
observer's gains pass, at a time constant of 1.6 ms on the collision
torque."""

RECOMMENDED_IDENTIFIED = {
    "threshold": "dynamic",
    # propose_r_low(rows, 1.5) on the unsaturated free runs of
    # lwr-safety campaign detection --runs 40 --seed 1000
    # --collision-fraction 0 --identified
    "r_low": [1.29, 1.06, 1.05, 0.79, 0.51, 0.22, 0.17],
    **dynamic_gains(
        IDENTIFIED_MODEL_ERROR, lag_terms=True, momentum_lag_compensation=True
    ),
    "residual_cutoff": IDENTIFIED_RESIDUAL_CUTOFF,
    "K_I": [IDENTIFIED_SHOULDER_K_I] * 2 + [IDENTIFIED_K_I] * (NUM_JOINTS - 2),
}
"""The recommended detection settings for a robot whose model is identified
and whose observer is aligned with its torque interface's delay
(``real_robot_conditions(..., identified=True)``): the observer's gains
:data:`IDENTIFIED_SHOULDER_K_I` and :data:`IDENTIFIED_K_I` (key ``K_I``),
the gains of :func:`dynamic_gains` at :data:`IDENTIFIED_MODEL_ERROR` with
the late velocity's own terms and its momentum error cancelled in the
residual, the residual's low-pass at :data:`IDENTIFIED_RESIDUAL_CUTOFF`, and
the r_low of a calibration campaign (see the README)."""

_OPTIONAL_THRESHOLD_FIELDS = {
    "threshold_reversal_gain": [0.0] * NUM_JOINTS,
    "threshold_lag_gain": [0.0] * NUM_JOINTS,
    "threshold_momentum_lag_gain": [0.0] * NUM_JOINTS,
    "momentum_lag_compensation": False,
    "residual_cutoff": None,
}
"""The optional fields of a thresholds dict, with the value they take when
absent (that of the paper's detection)."""

THRESHOLD_FIELDS = (
    "threshold_reversal_gain",
    "threshold_lag_gain",
    "threshold_momentum_lag_gain",
)

THRESHOLD_FIELDS = (
    "threshold",
    "r_low",
    "threshold_velocity_gain",
    "threshold_acceleration_gain",
    "threshold_torque_gain",
    *_OPTIONAL_THRESHOLD_FIELDS,
)
"""The supervisor's fields that a thresholds dict (:data:`RECOMMENDED`) may
set; the last five are optional (off when absent, as in the paper's
detection). A dict may also hold ``K_I``, the observer's gain it was made
for."""

PAPER = {
    "threshold": "fixed",
    "r_low": PAPER_R_LOW,
    "threshold_velocity_gain": [0.0] * NUM_JOINTS,
    "threshold_acceleration_gain": [0.0] * NUM_JOINTS,
    "threshold_torque_gain": [0.0] * NUM_JOINTS,
}
"""The paper's thresholds: fixed r_low."""

JOINT_COLUMNS = [f"free_excess_{j}" for j in range(1, NUM_JOINTS + 1)] + [
    f"free_residual_{j}" for j in range(1, NUM_JOINTS + 1)
]

COLUMNS = [
    "run",
    "seed",
    "kind",
    "sphere_link",
    "false_alarm",
    "false_alarms",
    "peak_force",
    "detected",
    "delay",
    "ideal_delay",
    "force_at_detection",
    "paper_false_alarm",
    "paper_false_alarms",
    "paper_detected",
    "paper_delay",
    "paper_force_at_detection",
    "first_contact",
    "motion_time",
    "saturated_fraction",
    "max_joint_speed",
    "peak_position_error",
    "ratio_free",
    "ratio_contact",
    "paper_ratio_free",
    "paper_ratio_contact",
    *JOINT_COLUMNS,
    "error",
    "wall_time",
]
"""The columns of ``campaign.csv``, in order."""

UNITS = {
    "peak_force": "N",
    "delay": "s",
    "ideal_delay": "s",
    "paper_delay": "s",
    "force_at_detection": "N",
    "paper_force_at_detection": "N",
    "first_contact": "s",
    "motion_time": "s",
    "max_joint_speed": "rad/s",
    "peak_position_error": "m",
    "wall_time": "s",
    **{c: "Nm" for c in JOINT_COLUMNS},
}
"""Units of the columns that have one (the others are counts, flags or the
dimensionless CD maxima ``ratio_*``)."""


CONDITIONS = ("sampling", "encoders", "torque", "model", "friction")
"""The groups of :func:`real_robot_conditions`, each of which can be applied
alone: ``sampling`` (the 1 kHz sampled controller and observer),
``encoders`` (quantized positions, differentiated velocities), ``torque``
(torque noise and a one-sample delay), ``model`` (the errors of the masses,
inertias and reflected inertias, and the payload) and ``friction`` (joint
friction in the plant, modelled by the observer with an error). ``encoders``
and ``torque`` act on samples, so they bring ``sampling`` with them."""


def condition_names(conditions) -> tuple[str, ...]:
    """The groups of :data:`CONDITIONS` named by ``conditions``, in that order.

    Args:
        conditions: "all", or names of :data:`CONDITIONS` (a comma-separated
            text, or a list, tuple or set of texts).

    Returns:
        The names, in the order of :data:`CONDITIONS`, with ``sampling``
        added when ``encoders`` or ``torque`` is named.

    Raises:
        ScenarioError: an unknown or missing name, naming the allowed ones.
    """
    if isinstance(conditions, str):
        names = [c.strip() for c in conditions.split(",") if c.strip()]
    elif isinstance(conditions, (list, tuple, set, frozenset)):
        names = [str(c) for c in conditions]
    else:
        raise ScenarioError(
            "real-robot conditions: expected 'all' or names (a text or a list), "
            f"got {conditions!r}"
        )
    if names == ["all"]:
        return CONDITIONS
    allowed = f"'all' alone, or names among {', '.join(CONDITIONS)}"
    if "all" in names:
        raise ScenarioError(f"real-robot conditions: 'all' with others: give {allowed}")
    unknown = [c for c in names if c not in CONDITIONS]
    if unknown or not names:
        raise ScenarioError(
            f"real-robot conditions: {', '.join(unknown) or 'none given'}: "
            f"expected {allowed}"
        )
    chosen = set(names)
    if chosen & {"encoders", "torque"}:
        chosen.add("sampling")
    return tuple(c for c in CONDITIONS if c in chosen)


def real_robot_conditions(
    scenario: Scenario,
    seed: int,
    *,
    model_error: float = MODEL_ERROR,
    torque_noise_fraction: float = TORQUE_NOISE_FRACTION,
    payload_mass: float = 0.0,
    thresholds: dict | None = None,
    conditions=CONDITIONS,
    identified: bool = False,
) -> Scenario:
    """``scenario`` under the campaign's real-robot conditions, seeded.

    The 1 kHz sampled loop; positions quantized at the motor sensor's
    resolution through the gear (:data:`~lwr_safety.scenario.
    ENCODER_RESOLUTION_MOTOR_SIDE`, assumed); velocities differentiated
    from them through a :data:`VELOCITY_CUTOFF` low-pass; torque noise of
    ``torque_noise_fraction`` of the torque limits and a one-sample delay;
    +-``model_error`` on every link's mass and inertia and on the reflected
    inertias (in the robot's model); Jubien et al.'s joint friction in the
    plant, modelled by the observer with +-``model_error`` error; an
    optional payload of up to ``payload_mass`` (uniform) at a centre of mass
    up to 5 cm from the flange. The supervisor detects and does not react.

    Args:
        scenario: the scene (start pose, line, sphere).
        seed: the seed of the noise and the model error (integer >= 0).
        model_error: the fraction x of the errors (>= 0).
        torque_noise_fraction: the torque noise's standard deviation as a
            fraction of each joint's torque limit (>= 0).
        payload_mass: the largest payload (kg, >= 0); 0 for none.
        thresholds: the supervisor's thresholds (a dict like
            :data:`RECOMMENDED`, with the fields of :data:`THRESHOLD_FIELDS`,
            the last five optional, and optionally the observer's ``K_I``, a
            number or n values); None for :data:`RECOMMENDED`.
        conditions: which of the conditions to apply ("all" or names of
            :data:`CONDITIONS`, see :func:`condition_names`); the others
            keep the scenario's own settings. The thresholds and the
            supervisor's detection without reaction always apply. The draws
            of each group do not depend on which others are applied.
        identified: what a team deploying detection does first: the
            robot's model is identified from an excitation motion
            (``model_error.identified``, :mod:`lwr_safety.identification`),
            and the observer integrates the torque the late actuators apply
            (``observer.torque_delay``, the interface's one-sample delay
            being known).

    Raises:
        ScenarioError: a bad value, naming it.
    """
    for name, value in (
        ("model_error", model_error),
        ("torque_noise_fraction", torque_noise_fraction),
        ("payload_mass", payload_mass),
    ):
        if not (
            isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
        ):
            raise ScenarioError(
                f"real_robot_conditions: {name} must be a number >= 0, got {value!r}"
            )
    if not isinstance(identified, bool):
        raise ScenarioError(
            f"real_robot_conditions: identified must be true or false, got "
            f"{identified!r}"
        )
    chosen = condition_names(conditions)
    rng = np.random.default_rng([int(seed), 1])
    thresholds = RECOMMENDED if thresholds is None else thresholds
    sensing = dc.replace(scenario.sensing, seed=int(seed))
    if "encoders" in chosen:
        sensing = dc.replace(
            sensing,
            encoder_resolution=ENCODER_RESOLUTION_MOTOR_SIDE,
            velocity="differentiated",
            velocity_cutoff=VELOCITY_CUTOFF,
        )
    if "torque" in chosen:
        sensing = dc.replace(
            sensing,
            torque_noise=[torque_noise_fraction * lim for lim in PAPER_EFFORT_LIMITS],
            torque_delay=True,
        )
    payload = float(rng.uniform(0.0, payload_mass)) if payload_mass > 0 else 0.0
    com = rng.uniform(-0.05, 0.05, 3).tolist()
    errors = dc.replace(scenario.model_error, seed=int(seed))
    if "model" in chosen:
        errors = dc.replace(
            errors,
            payload_mass=payload,
            payload_com=com if payload > 0 else [0.0, 0.0, 0.0],
            inertia=model_error,
            reflected_inertia=model_error,
        )
    if "friction" in chosen:
        errors = dc.replace(errors, friction=True, friction_error=model_error)
    observer, controller = scenario.observer, scenario.controller
    if "K_I" in thresholds:
        gain = np.broadcast_to(np.asarray(thresholds["K_I"], dtype=float), NUM_JOINTS)
        observer = dc.replace(observer, K_I=gain.tolist())
    if "sampling" in chosen:
        observer = dc.replace(observer, period=1e-3)
        controller = dc.replace(controller, period=1e-3)
    if "friction" in chosen:
        observer = dc.replace(observer, friction=True)
    if identified:
        errors = dc.replace(errors, identified=True)
        observer = dc.replace(observer, torque_delay=sensing.torque_delay)
    supervisor = dc.replace(
        scenario.supervisor,
        threshold=thresholds["threshold"],
        r_low=list(thresholds["r_low"]),
        threshold_velocity_gain=list(thresholds["threshold_velocity_gain"]),
        threshold_acceleration_gain=list(thresholds["threshold_acceleration_gain"]),
        threshold_torque_gain=list(thresholds["threshold_torque_gain"]),
        **{
            name: copy.deepcopy(thresholds.get(name, absent))
            for name, absent in _OPTIONAL_THRESHOLD_FIELDS.items()
        },
        react=False,
        r_relax=None,
        r_abort=None,
    )
    return validate_scenario(
        dc.replace(
            scenario,
            sensing=sensing,
            model_error=errors,
            supervisor=supervisor,
            observer=observer,
            controller=controller,
        )
    )


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def detection_outcome(time, contact_force, cd) -> dict:
    """What the detection signal CD did in one run, relative to its contacts.

    Args:
        time: the sample times (s), (N,).
        contact_force: the contact force on the arm (N), (N,).
        cd: CD = max_i |r_i| / r_thr,i at the samples the supervisor used,
            (N,).

    Returns:
        A dict: ``false_alarm`` (CD > 1 before the first contact; anywhere
        with no contact), ``false_alarms`` (how many times CD rose above 1
        there), ``peak_force`` (N), ``detected`` (a contact of at least
        :data:`DETECT_FORCE` and CD > 1 between the first contact and
        :data:`CONTACT_TAIL` after the last), ``delay`` (s from the first
        contact; None when not detected), ``force_at_detection`` (N, the
        contact force then; None), ``first_contact`` (s; None),
        ``motion_time`` (s without contact, before the first),
        ``ratio_free`` and ``ratio_contact`` (the largest CD in either part;
        0 for an empty part).
    """
    time = np.asarray(time, dtype=float)
    force = np.asarray(contact_force, dtype=float)
    cd = np.asarray(cd, dtype=float)
    touching = force > IMPACT_FORCE_THRESHOLD
    k_contact = _first(touching)
    free = np.ones_like(touching) if k_contact is None else time < time[k_contact]
    above = cd > 1.0
    rises = above[free] & ~np.r_[False, above[free][:-1]]
    outcome = {
        "false_alarm": bool(np.any(above[free])),
        "false_alarms": int(np.count_nonzero(rises)),
        "peak_force": float(np.max(force)) if force.size else 0.0,
        "detected": False,
        "delay": None,
        "force_at_detection": None,
        "first_contact": None,
        "motion_time": float(time[k_contact] if k_contact is not None else time[-1]),
        "ratio_free": float(np.max(cd[free])) if np.any(free) else 0.0,
        "ratio_contact": 0.0,
    }
    if k_contact is None:
        return outcome
    t_contact = time[k_contact]
    t_last = time[np.flatnonzero(touching)[-1]]
    window = (time >= t_contact - 1e-12) & (time <= t_last + CONTACT_TAIL + 1e-12)
    outcome["first_contact"] = float(t_contact)
    outcome["ratio_contact"] = float(np.max(cd[window]))
    k_detect = _first(above & window)
    if k_detect is not None and outcome["peak_force"] >= DETECT_FORCE:
        outcome["detected"] = True
        outcome["delay"] = float(time[k_detect] - t_contact)
        outcome["force_at_detection"] = float(force[k_detect])
    return outcome


def run_seed(campaign_seed: int, run: int) -> int:
    """The seed of run ``run`` of a campaign: independent streams per run."""
    return int(
        np.random.SeedSequence([int(campaign_seed), int(run)]).generate_state(1)[0]
    )


def make_tasks(
    runs: int,
    seed: int,
    *,
    collision_fraction: float = 0.5,
    conditions: dict | None = None,
    overrides: Sequence[str] = (),
) -> list[dict]:
    """The campaign's tasks: one dict per run for :func:`detection_run`.

    Runs alternate free and collision so that any prefix is balanced:
    run k is a collision run when floor((k + 1) f) > floor(k f), f the
    collision fraction. ``overrides`` (``FIELD=VALUE`` texts) are applied
    to every run's scenario after the real-robot conditions.

    Raises:
        ScenarioError: runs not a whole number >= 1, a fraction outside
            [0, 1], or a seed < 0.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ScenarioError(f"campaign: runs must be a whole number >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"campaign: seed must be a whole number >= 0, got {seed!r}")
    if not (0.0 <= collision_fraction <= 1.0):
        raise ScenarioError(
            "campaign: collision_fraction must be in [0, 1], got "
            f"{collision_fraction!r}"
        )
    tasks = []
    for k in range(runs):
        collision = math.floor((k + 1) * collision_fraction) > math.floor(
            k * collision_fraction
        )
        tasks.append(
            {
                "run": k,
                "seed": run_seed(seed, k),
                "kind": "collision" if collision else "free",
                "conditions": dict(conditions or {}),
                # Only when given, so that the keys of earlier campaigns stay.
                **({"overrides": list(overrides)} if overrides else {}),
            }
        )
    return tasks


def _base() -> Scenario:
    return load_scenario("no_relaxation")


def _joint_maxima(logs, free: np.ndarray, r_low) -> dict:
    """Per joint, over the free part: |r| and the compared |r| less the growth.

    The excess is that of the residual the supervisor compared (the dynamic
    threshold's ``detection_residual`` when it shapes it); the plain maximum
    is the observer's residual's, which a fixed threshold compares.
    """
    r = np.abs(logs["residual"][free])
    compared = np.abs(logs.get("detection_residual", logs["residual"])[free])
    grown = (
        logs["threshold"][free] - np.asarray(r_low)
        if "threshold" in logs
        else np.zeros_like(r)
    )
    excess = np.max(compared - grown, axis=0) if r.size else np.zeros(NUM_JOINTS)
    residual = np.max(r, axis=0) if r.size else np.zeros(NUM_JOINTS)
    row = {f"free_excess_{j + 1}": float(excess[j]) for j in range(NUM_JOINTS)}
    row.update(
        {f"free_residual_{j + 1}": float(residual[j]) for j in range(NUM_JOINTS)}
    )
    return row


def score_run(result) -> dict:
    """The detection columns of one run (a SimulationResult), both threshold sets.

    The campaign's thresholds are those the run's supervisor used (its
    logged CD); the paper's fixed r_low on the observer's residual. Also
    the per-joint maxima over the free part that :func:`propose_r_low`
    reads.
    """
    logs = result.logs
    ours = detection_outcome(
        logs["time"], logs["contact_force"], logs["collision_index"]
    )
    # An ideal detector: the plant's exact contact torque through the same
    # thresholds (the dynamic ones as logged, else the fixed r_low), with no
    # residual and no noise; the delay the thresholds alone would allow (with
    # no filter at all: neither the observer's nor a residual low-pass).
    thresholds = logs.get("threshold", np.asarray(result.scenario.supervisor.r_low))
    ideal = detection_outcome(
        logs["time"],
        logs["contact_force"],
        np.max(np.abs(logs["tau_contact"]) / thresholds, axis=1),
    )
    paper_cd = np.max(np.abs(logs["residual"]) / np.asarray(PAPER_R_LOW), axis=1)
    paper = detection_outcome(logs["time"], logs["contact_force"], paper_cd)
    free = (
        logs["time"] < ours["first_contact"]
        if ours["first_contact"] is not None
        else np.ones(len(logs["time"]), dtype=bool)
    )
    return {
        **ours,
        "ideal_delay": ideal["delay"],
        **{
            f"paper_{key}": paper[key]
            for key in (
                "false_alarm",
                "false_alarms",
                "detected",
                "delay",
                "force_at_detection",
                "ratio_free",
                "ratio_contact",
            )
        },
        **_joint_maxima(logs, free, result.scenario.supervisor.r_low),
        "saturated_fraction": result.metrics["saturated_fraction"],
        "max_joint_speed": float(np.max(np.abs(logs["v"]))),
        "peak_position_error": result.metrics["peak_position_error"],
    }


def detection_run(task: dict) -> dict:
    """One run of the campaign: draw the scene and conditions, simulate, score.

    Module-level and picklable for the study engine. ``task`` holds
    ``run``, ``seed``, ``kind`` ("free" or "collision"), ``conditions``
    (keyword arguments of :func:`real_robot_conditions`) and, if any,
    ``overrides`` (``FIELD=VALUE`` texts applied after them). The scene is
    drawn on the paper's conditions, then the real-robot ones are put on it.

    Returns:
        The row (:data:`COLUMNS` but ``error``, plus ``scenario_yaml``, the
        run's scenario).
    """
    from lwr_safety.campaigns.scenes import SPHERE_LINKS, random_scene
    from lwr_safety.simulation import simulate

    start = wall_clock.perf_counter()
    rng = np.random.default_rng(task["seed"])
    link = int(rng.choice(SPHERE_LINKS)) if task["kind"] == "collision" else None
    scene = random_scene(rng, _base(), sphere_link=link)
    scenario = real_robot_conditions(scene, task["seed"], **task["conditions"])
    if task.get("overrides"):
        scenario = apply_overrides(scenario, task["overrides"])
    scenario = dc.replace(scenario, name=f"detection_{task['run']:04d}")
    result = simulate(scenario)
    row = {
        "run": task["run"],
        "seed": task["seed"],
        "kind": task["kind"],
        "sphere_link": link,
        **score_run(result),
        "wall_time": wall_clock.perf_counter() - start,
        "scenario_yaml": scenario_to_yaml(scenario),
    }
    return row


def run_campaign_tasks(tasks: Sequence[dict], progress=None, **engine) -> list[dict]:
    """The rows of :func:`detection_run` over ``tasks``, on the study engine.

    :func:`lwr_safety.engine.run_records` spreads the runs over Dask
    workers (``engine`` holds its keyword arguments: ``client``,
    ``scheduler``, ``workers``); a run that fails gives a row with its
    ``run``, ``seed``, ``kind`` and ``error``.

    Args:
        tasks: from :func:`make_tasks`.
        progress: None, or a callable progress(k, n, rows) as runs finish.
        **engine: keyword arguments of :func:`lwr_safety.engine.run_records`.
    """
    from lwr_safety.engine import run_records

    rows = run_records(
        detection_run,
        list(tasks),
        name="detection",
        progress=progress if progress else False,
        labels=lambda task: {key: task[key] for key in ("run", "seed", "kind")},
        **engine,
    )
    return sorted(rows, key=lambda row: row["run"])


def unsaturated(row: dict) -> bool:
    """Whether the run's commanded torque never hit the torque limits.

    A saturating run is outside what the controller's law (and the paper's
    tuning) covers: the applied torque is not the one asked for, and with a
    one-sample delay the clipped torque can chatter; the summary reports
    such runs apart.
    """
    return not row.get("saturated_fraction")


def propose_r_low(
    rows: Sequence[dict],
    margin: float = 1.5,
    column="free_excess",
    skip_saturated: bool = True,
):
    """r_low per joint from free-motion runs: the largest residual times a margin.

    Args:
        rows: campaign rows; those of kind "free" without error (and, with
            ``skip_saturated``, without torque saturation) are used.
        margin: the factor (> 1 keeps a margin above what was seen).
        column: ``"free_excess"`` (the residual the supervisor compared
            less the dynamic threshold's growth: the r_low of the campaign's
            dynamic threshold) or ``"free_residual"`` (the observer's
            residual itself: a fixed r_low).
        skip_saturated: leave out runs whose torque saturated
            (:func:`unsaturated`).

    Returns:
        n values (Nm), rounded up to 0.01 Nm.

    Raises:
        ValueError: no free run without error, or margin not > 0.
    """
    if not (margin > 0):
        raise ValueError(f"propose_r_low: margin must be > 0, got {margin!r}")
    free = [
        r
        for r in rows
        if r.get("kind") == "free"
        and not r.get("error")
        and (unsaturated(r) or not skip_saturated)
    ]
    if not free:
        raise ValueError(
            "propose_r_low: no free-motion run without error (or saturation) in rows"
        )
    worst = [
        max(float(r[f"{column}_{j}"]) for r in free) for j in range(1, NUM_JOINTS + 1)
    ]
    return [math.ceil(100 * margin * max(w, 0.0)) / 100 for w in worst]


def _median(values):
    return float(np.median(values)) if values else None


def _score_block(ok: Sequence[dict], prefix: str) -> dict:
    """The numbers of one threshold set (``prefix`` "" or "paper_") over rows."""
    free = [r for r in ok if r["kind"] == "free"]
    collision = [r for r in ok if r["kind"] == "collision"]
    hours = sum(r["motion_time"] for r in ok) / 3600.0
    strong = [r for r in collision if r["peak_force"] >= TARGET_FORCE]
    touched = [r for r in collision if r["peak_force"] >= DETECT_FORCE]
    detected_touched = [r for r in touched if r[f"{prefix}detected"]]
    detected_strong = [r for r in strong if r[f"{prefix}detected"]]
    delays = [r[f"{prefix}delay"] for r in detected_strong]
    alarms = sum(r[f"{prefix}false_alarms"] for r in ok)
    block = {
        "runs": len(ok),
        "free_runs": len(free),
        "collision_runs": len(collision),
        "free_runs_with_false_alarm": sum(r[f"{prefix}false_alarm"] for r in free),
        "collision_runs_with_false_alarm": sum(
            r[f"{prefix}false_alarm"] for r in collision
        ),
        "false_alarms_per_hour": alarms / hours if hours > 0 else None,
        "contacts_at_least_10N": len(touched),
        "detected_at_least_10N": len(detected_touched),
        "impacts_at_least_20N": len(strong),
        "detected_at_least_20N": len(detected_strong),
        # A detection only counts for much when no false alarm came first.
        "detected_at_least_20N_without_prior_false_alarm": sum(
            not r[f"{prefix}false_alarm"] for r in detected_strong
        ),
        "missed_at_least_20N_peak_forces": sorted(
            r["peak_force"] for r in strong if not r[f"{prefix}detected"]
        ),
        "median_delay": _median(delays),
        "max_delay": max(delays) if delays else None,
        "median_force_at_detection": _median(
            [r[f"{prefix}force_at_detection"] for r in detected_strong]
        ),
    }
    if not prefix:
        # The ideal detector's (the campaign's thresholds only), over the
        # same impacts; rows kept from a table without it are left out.
        ideal = [r["ideal_delay"] for r in strong if r.get("ideal_delay") is not None]
        block["median_ideal_delay"] = _median(ideal)
    block["targets_met"] = {
        "no_false_alarm_in_free_runs": block["free_runs_with_false_alarm"] == 0,
        "every_impact_20N_detected": len(detected_strong) == len(strong),
        "median_delay_at_most_5ms": block["median_delay"] is not None
        and block["median_delay"] <= 5e-3 + 1e-12,
    }
    return block


def summarize(rows: Sequence[dict]) -> dict:
    """The campaign's numbers, for its thresholds and for the paper's.

    False alarms per hour count every rise of CD above 1 with no contact,
    over the simulated time without contact. Targets: no free run with a
    false alarm, every impact of at least :data:`TARGET_FORCE` detected, the
    median delay at most 5 ms. Each block is given over all runs
    (``campaign``, ``paper``) and over the runs whose torque never saturated
    (``campaign_unsaturated``, ``paper_unsaturated``; see
    :func:`unsaturated`).
    """
    ok = [r for r in rows if not r.get("error")]
    within = [r for r in ok if unsaturated(r)]
    summary = {
        "runs": len(rows),
        "errors": len(rows) - len(ok),
        "free_runs": sum(r["kind"] == "free" for r in ok),
        "collision_runs": sum(r["kind"] == "collision" for r in ok),
        "saturated_runs": len(ok) - len(within),
        "motion_hours": sum(r["motion_time"] for r in ok) / 3600.0,
    }
    for prefix, label in (("", "campaign"), ("paper_", "paper")):
        summary[label] = _score_block(ok, prefix)
        summary[f"{label}_unsaturated"] = _score_block(within, prefix)
    return summary


def roc_curve(rows: Sequence[dict], scales, prefix: str = ""):
    """(false-alarm rate, missed-detection rate) at each threshold scale s.

    Scaling every threshold by s divides CD by s: a run raises a false
    alarm at s when its largest CD without contact exceeds s, and misses a
    contact of at least :data:`DETECT_FORCE` when its largest CD in contact
    stays at or below s. Rates are fractions of all runs and of those
    contacts. Exact because the runs do not react (see the module).
    """
    ok = [r for r in rows if not r.get("error")]
    touched = [
        r for r in ok if r["kind"] == "collision" and r["peak_force"] >= DETECT_FORCE
    ]
    free_max = np.array([r[f"{prefix}ratio_free"] for r in ok])
    contact_max = np.array([r[f"{prefix}ratio_contact"] for r in touched])
    scales = np.asarray(scales, dtype=float)
    fa = np.array([np.mean(free_max > s) if free_max.size else np.nan for s in scales])
    missed = np.array(
        [np.mean(contact_max <= s) if contact_max.size else np.nan for s in scales]
    )
    return fa, missed


def plot_roc(rows: Sequence[dict], scales=None) -> Figure:
    """The ROC-style figure: false-alarm rate against missed-detection rate."""
    scales = np.geomspace(0.2, 10.0, 80) if scales is None else np.asarray(scales)
    figure = Figure(figsize=(6.0, 4.6))
    ax = figure.add_subplot()
    for prefix, label, colour in (
        ("", "campaign thresholds", "tab:blue"),
        ("paper_", "paper's fixed r_low", "tab:red"),
    ):
        fa, missed = roc_curve(rows, scales, prefix)
        ax.plot(missed, fa, "-", color=colour, label=f"{label}, scaled by s")
        at_one = roc_curve(rows, [1.0], prefix)
        ax.plot(at_one[1], at_one[0], "o", color=colour, label=f"{label}, s = 1")
    ax.set_xlabel(f"missed-detection rate (contacts >= {DETECT_FORCE:g} N)")
    ax.set_ylabel("false-alarm rate (runs with CD > 1 before any contact)")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    n = sum(not r.get("error") for r in rows)
    ax.set_title(f"Detection trade-off over {n} runs", fontsize=10)
    figure.tight_layout()
    return figure


def write_campaign_csv(rows: Sequence[dict], path) -> Path:
    """Writes the rows with :data:`COLUMNS`: empty cells for None, true/false."""
    from lwr_safety.engine import write_csv

    return write_csv(rows, path, COLUMNS)


_INTEGER_COLUMNS = {"run", "seed", "sphere_link", "false_alarms", "paper_false_alarms"}
_BOOLEAN_COLUMNS = {"false_alarm", "detected", "paper_false_alarm", "paper_detected"}
_TEXT_COLUMNS = {"kind", "error"}


def read_campaign_csv(path) -> list[dict]:
    """The rows of a ``campaign.csv``, typed as :func:`detection_run` gives them.

    Empty cells are None; flags are bools, counts and seeds ints, the rest
    floats. Rows of several campaigns can be joined and passed to
    :func:`summarize`, :func:`propose_r_low` or :func:`plot_roc`.
    """
    rows = []
    with Path(path).open(newline="") as f:
        for raw in csv.DictReader(f):
            row = {}
            for key, text in raw.items():
                if text == "":
                    row[key] = None
                elif key in _TEXT_COLUMNS:
                    row[key] = text
                elif key in _BOOLEAN_COLUMNS:
                    row[key] = text == "true"
                elif key in _INTEGER_COLUMNS:
                    row[key] = int(text)
                else:
                    row[key] = float(text)
            rows.append(row)
    return rows


def _progress_printer(stream=None):
    import sys

    stream = sys.stderr if stream is None else stream

    def report(k, n, rows):
        row = rows[0] if rows else {}
        if row.get("error"):
            what = f"error: {row['error']}"
        else:
            what = (
                f"{row['kind']:9s} peak {row['peak_force']:7.1f} N  "
                f"false alarm {'yes' if row['false_alarm'] else 'no '}  "
                f"detected {'yes' if row['detected'] else 'no '}"
            )
        stream.write(f"  run {row.get('run', '?')} ({k}/{n} done): {what}\n")
        stream.flush()

    return report


def detection_campaign(
    runs: int,
    seed: int,
    out,
    *,
    collision_fraction: float = 0.5,
    conditions: dict | None = None,
    overrides: Sequence[str] = (),
    force: bool = False,
    progress: bool = True,
    **engine,
) -> dict:
    """Runs the campaign and writes DIR (see the module); returns the summary.

    Args:
        runs: the number of runs (>= 1), free and collision alternating.
        seed: the campaign's seed (>= 0): the same seed, the same runs.
        out: the output folder (written atomically; an existing result is
            replaced only with ``force``). Until the campaign ends, the
            finished runs are kept in the hidden sibling ``.NAME.runs``: the
            same call again resumes an interrupted campaign (``force``
            starts afresh).
        collision_fraction: the share of collision runs.
        conditions: keyword arguments of :func:`real_robot_conditions`
            (``model_error``, ``torque_noise_fraction``, ``payload_mass``,
            ``thresholds``, ``identified``).
        overrides: ``FIELD=VALUE`` texts applied to every run's scenario
            after the real-robot conditions (e.g. ``observer.K_I=[...]`` or
            a threshold gain), so that a gain's effect can be measured.
        force: replace an existing result in ``out``.
        progress: one line per finished run on stderr.
        engine: passed to the study engine (``client``, ``scheduler``,
            ``workers``).

    Raises:
        ScenarioError: bad arguments (before any run).
        OSError: ``out`` cannot be written or holds a result (no ``force``).
    """
    from lwr_safety.output import atomic_folder, check_writable_target, write_figure

    conditions = dict(conditions or {})
    overrides = list(overrides)
    tasks = make_tasks(
        runs,
        seed,
        collision_fraction=collision_fraction,
        conditions=conditions,
        overrides=overrides,
    )
    # Validates the conditions and the overrides once, before any run.
    checked = real_robot_conditions(_base(), 0, **conditions)
    if overrides:
        checked = apply_overrides(checked, overrides)
    out = check_writable_target(out, force=force)
    # The engine keeps the finished runs here as they finish: the same
    # command again resumes an interrupted campaign.
    runs_folder = out.parent / f".{out.name}.runs"
    rows = run_campaign_tasks(
        tasks,
        progress=_progress_printer() if progress else None,
        out=runs_folder,
        force=force,
        **engine,
    )
    summary = summarize(rows)
    try:
        summary["proposed_r_low"] = {
            "note": "from the unsaturated free runs, margin 1.5",
            "dynamic_margin_1.5": propose_r_low(rows, 1.5, "free_excess"),
            "fixed_margin_1.5": propose_r_low(rows, 1.5, "free_residual"),
        }
    except ValueError:
        summary["proposed_r_low"] = None  # no unsaturated free run
    # What the runs used: the conditions' thresholds after the overrides.
    summary["campaign"]["thresholds"] = {
        key: getattr(checked.supervisor, key) for key in THRESHOLD_FIELDS
    }
    summary["campaign"]["K_I"] = list(checked.observer.K_I)
    summary["seed"] = seed
    # Applied after the conditions and the thresholds above: what a run
    # used is in its scenarios/run_NNNN.yaml.
    summary["overrides"] = overrides
    summary["conditions"] = {
        "model_error": conditions.get("model_error", MODEL_ERROR),
        "torque_noise_fraction": conditions.get(
            "torque_noise_fraction", TORQUE_NOISE_FRACTION
        ),
        "payload_mass": conditions.get("payload_mass", 0.0),
        "encoder_resolution": ENCODER_RESOLUTION_MOTOR_SIDE,
        "velocity_cutoff": VELOCITY_CUTOFF,
        "identified": conditions.get("identified", False),
    }
    with atomic_folder(out, force=force) as tmp:
        write_campaign_csv(rows, tmp / "campaign.csv")
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        write_figure(plot_roc(rows), tmp / "roc.png")
        folder = tmp / "scenarios"
        folder.mkdir()
        for row in rows:
            text = row.get("scenario_yaml")
            if text:
                (folder / f"run_{row['run']:04d}.yaml").write_text(text)
    shutil.rmtree(runs_folder, ignore_errors=True)
    return summary


def format_summary(summary: dict) -> str:
    """The summary as a few readable lines."""
    lines = [
        f"{summary['runs']} runs ({summary['free_runs']} free, "
        f"{summary['collision_runs']} with a sphere, {summary['errors']} failed, "
        f"{summary['saturated_runs']} saturating the torque), "
        f"{summary['motion_hours'] * 3600:.1f} s without contact"
    ]
    for label in ("campaign", "paper", "campaign_unsaturated", "paper_unsaturated"):
        b = summary[label]
        median = (
            "-" if b["median_delay"] is None else f"{b['median_delay'] * 1e3:.1f} ms"
        )
        rate = b["false_alarms_per_hour"]
        per_hour = "-" if rate is None else f"{rate:.0f}"
        alarms = b["free_runs_with_false_alarm"]
        ideal = b.get("median_ideal_delay")
        through = (
            ""
            if ideal is None
            else f" (the exact contact torque through the same thresholds: "
            f"{ideal * 1e3:.1f} ms)"
        )
        lines.append(
            f"  {label:20s}: free runs with a false alarm {alarms}/"
            f"{b['free_runs']} ({per_hour} per hour), impacts >= 20 N "
            f"detected {b['detected_at_least_20N']}/{b['impacts_at_least_20N']}, "
            f"median delay {median}{through}"
        )
    return "\n".join(lines)


__all__ = [
    "COLUMNS",
    "DETECT_FORCE",
    "PAPER",
    "RECOMMENDED",
    "TARGET_FORCE",
    "detection_campaign",
    "detection_outcome",
    "detection_run",
    "make_tasks",
    "plot_roc",
    "propose_r_low",
    "read_campaign_csv",
    "real_robot_conditions",
    "roc_curve",
    "summarize",
    "write_campaign_csv",
]
