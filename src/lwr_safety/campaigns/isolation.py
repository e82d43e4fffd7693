"""The isolation campaign: the contact estimator scored against the plant's truth.

Run r places a sphere for link 2..7 in turn (``SPHERE_LINKS[r % 6]``) in a
random scene (:func:`lwr_safety.campaigns.scenes.random_scenes`): runs
6t..6t+5 share the start pose and line of task t, drawn from the seed
sequence (seed, t), so that the free motion they need is simulated once.
Each run is simulated with the base scenario's loop (``no_relaxation`` by
default: the full task kept, the reaction in the null space) and scored, at
the peak of every impact,
the :class:`~lwr_safety.systems.ContactEstimator`'s estimate against the
simulated plant's contact results:

- ``true_link``: the link carrying the largest contact force at the peak
  (1..7; 0 is the base); ``estimated_link`` (-1: none);
  ``links_in_contact`` and ``touching_links``: the links touching at the
  peak (a sphere near a joint touches both links' capsules: then the
  contact is not the single point contact the estimator models), and
  ``estimated_link_touching``: whether the estimated link is one of them;
- ``point_error`` (m): |p_WC estimated - p_WC of the plant's main contact|;
- ``force_error``: | |F estimated| - |F true| | / |F true| (a fraction), F
  the total contact force on the arm (``contact_force_vector``);
- ``angle_error`` (degrees): the angle between the two forces;
- ``determined``: whether the plant's own contact torque at the peak
  (``tau_contact``: no observer, no noise) is explained by one normal push
  on the links' collision shapes and by no other within the estimator's
  tolerance (a fresh estimator's full search on it, with the paper's r_low
  as thresholds, is not flagged ambiguous); an impact that is not
  determined is one the estimator's model leaves ambiguous even with a
  perfect residual, so its misses are not the residual's.

The estimate scored is the one computed from the inputs at the peak's sample
(logged one sample later: loggers publish before the estimator's update).

With ``real_robot`` each run is simulated under the detection campaign's
real-robot conditions (:func:`lwr_safety.campaigns.detection.
real_robot_conditions`: the 1 kHz sampled loop, quantized and differentiated
positions, torque noise and delay, +-10 % model error, unmodelled friction;
the supervisor detects without reacting), all of them or only the groups
named (:data:`~lwr_safety.campaigns.detection.CONDITIONS`), so that their
effects can be told apart, seeded per run, with the estimator's thresholds
those of the supervisor (the recommended dynamic thresholds: below them the
residual is noise and model error): :func:`run_scene`. The scenes are
drawn on the base scenario, noise-free.

:func:`run_campaign` runs the tasks on the study engine
(:func:`lwr_safety.engine.run_tasks`: a local Dask cluster by default), and
writes into ``out``: ``isolation.csv`` (and ``.parquet``; one row per impact,
SI units, angles in degrees), ``summary.json`` (the scored figures over the
impacts whose peak force is at least ``min_force``, beside the targets),
``confusion.png`` (true against estimated link) and ``histograms.png`` (the
point, force and angle errors).
"""

from __future__ import annotations

import dataclasses as dc
import json
import time as wall_clock
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lwr_safety.campaigns.scenes import SPHERE_LINKS, random_scenes
from lwr_safety.output import atomic_write_text, write_figure
from lwr_safety.scenario import Scenario, ScenarioError, apply_overrides, load_scenario
from lwr_safety.simulation import simulate

NAME = "isolation"
"""The table's name: ``out/isolation.csv``."""

MIN_FORCE = 10.0
"""Impacts scored by the targets: a peak force of at least this (N)."""

MAX_RUN_WALL_TIME = 300.0
"""A run that takes longer than this (s of wall time) is recorded as failed."""

TARGETS = {
    "link_correct_fraction": (">=", 0.95),
    "point_error_median": ("<=", 0.02),
    "point_error_p90": ("<=", 0.05),
    "force_error_median": ("<=", 0.10),
    "angle_error_median": ("<=", 10.0),
}
"""The campaign's targets: (comparison, value), SI units, angles in degrees."""

UNITS = {
    "peak_force": "N",
    "peak_time": "s",
    "point_error": "m",
    "angle_error": "deg",
    "sphere_radius": "m",
}

COLUMNS = (
    "run",
    "task",
    "impact",
    "sphere_link",
    "true_link",
    "estimated_link",
    "peak_force",
    "point_error",
    "force_error",
    "angle_error",
    "ambiguous",
)


def _real_robot(real_robot):
    """``real_robot`` as stored in a task: False, True (all) or the groups."""
    if isinstance(real_robot, bool):
        return real_robot
    from lwr_safety.campaigns.detection import CONDITIONS, condition_names

    chosen = condition_names(real_robot)
    return True if chosen == CONDITIONS else list(chosen)


REAL_ROBOT_LAG_WINDOW = 10
"""The estimator's ``lag_window`` under real-robot conditions: its lag
compensation spans the last 10 update periods (10 ms at 1 kHz), which
amplifies white noise on r 1.7 times instead of 14 (K_I = 100); the
noise-free runs keep the estimator's default, 1."""

ESTIMATOR_THRESHOLDS = ("supervisor", "fixed")
"""The estimator's thresholds under real-robot conditions: the supervisor's
(its dynamic thresholds at every update, the default) or its fixed r_low."""


def _check_estimator_thresholds(value: str) -> str:
    if value not in ESTIMATOR_THRESHOLDS:
        raise ScenarioError(
            f"estimator_thresholds: expected one of "
            f"{', '.join(ESTIMATOR_THRESHOLDS)}, got {value!r}"
        )
    return value


def isolation_tasks(
    runs: int,
    seed: int,
    base: Scenario | None = None,
    real_robot=False,
    estimator_thresholds: str = "supervisor",
    overrides: Sequence[str] = (),
) -> list[dict]:
    """The campaign's tasks: one dict per start pose, up to six runs each.

    Args:
        runs: the number of runs (>= 1).
        seed: the campaign's seed (>= 0); task t draws from (seed, t).
        base: the scenario the scenes start from; None for ``no_relaxation``.
        real_robot: whether the runs are under real-robot conditions
            (:func:`run_scene`): False, True (all of them), or "all" or
            names of :data:`~lwr_safety.campaigns.detection.CONDITIONS`.
        estimator_thresholds: under real-robot conditions, the estimator's
            thresholds (:data:`ESTIMATOR_THRESHOLDS`, see :func:`run_scene`).
        overrides: under real-robot conditions, ``FIELD=VALUE`` texts applied
            to each run after them (the base's own overrides serve the
            noise-free scene search).

    Raises:
        ValueError: ``runs`` or ``seed`` not a whole number in range.
        ScenarioError: an unknown condition or ``estimator_thresholds``.
    """
    for name, value, low in (("runs", runs, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
    base = load_scenario("no_relaxation") if base is None else base
    real_robot = _real_robot(real_robot)
    _check_estimator_thresholds(estimator_thresholds)
    per_task = len(SPHERE_LINKS)
    return [
        {
            "task": t,
            "seed": seed,
            "runs": list(range(t * per_task, min(runs, (t + 1) * per_task))),
            "base": base,
            # Only when set, so that the keys of noise-free tasks stay as they
            # were. The estimator's thresholds are in the key, so that runs
            # made with the other kind are not resumed as if the same.
            **(
                {
                    "real_robot": real_robot,
                    "estimator_thresholds": estimator_thresholds,
                    "lag_window": REAL_ROBOT_LAG_WINDOW,
                }
                if real_robot
                else {}
            ),
            **({"overrides": list(overrides)} if real_robot and overrides else {}),
        }
        for t in range(-(-runs // per_task))
    ]


def run_scene(
    scene: Scenario,
    seed: int,
    run: int,
    real_robot,
    estimator_thresholds: str = "supervisor",
    overrides: Sequence[str] = (),
    lag_window: int = REAL_ROBOT_LAG_WINDOW,
) -> Scenario:
    """The scenario run ``run`` of a campaign of seed ``seed`` simulates.

    ``scene`` itself, or, with ``real_robot``, ``scene`` under
    :func:`~lwr_safety.campaigns.detection.real_robot_conditions` (noise and
    model error seeded by (seed, run); all the conditions for True, else
    those named) with the estimator's thresholds at the supervisor's r_low
    and, with ``estimator_thresholds`` "supervisor" and the supervisor's
    thresholds dynamic, its dynamic thresholds at every update (they bound
    the model error's share of r, which leaks into the joints beyond the
    contact link); "fixed" keeps the r_low; and the estimator's lag
    compensation over ``lag_window`` periods. ``overrides`` (``FIELD=VALUE``
    texts) are applied last.
    """
    _check_estimator_thresholds(estimator_thresholds)
    real_robot = _real_robot(real_robot)
    if not real_robot:
        return scene
    from lwr_safety.campaigns.detection import CONDITIONS, real_robot_conditions

    noisy = real_robot_conditions(
        scene,
        int(np.random.SeedSequence([seed, run]).generate_state(1)[0]),
        conditions=CONDITIONS if real_robot is True else real_robot,
    )
    estimator = dc.replace(
        noisy.estimator,
        threshold=list(noisy.supervisor.r_low),
        dynamic_threshold=estimator_thresholds == "supervisor"
        and noisy.supervisor.threshold == "dynamic",
        lag_window=lag_window,
    )
    noisy = dc.replace(noisy, estimator=estimator)
    return apply_overrides(noisy, list(overrides)) if overrides else noisy


def _labels(task: dict) -> dict:
    return {"task": task["task"]}


class _TooSlowError(RuntimeError):
    """A run exceeded :data:`MAX_RUN_WALL_TIME`."""


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def score_impacts(logs: dict, impacts: list[dict], estimator=None) -> list[dict]:
    """One row per impact: the estimate at its peak against the truth.

    Args:
        logs: a result's logs (with the estimator's).
        impacts: its metrics' ``impacts``.
        estimator: a :class:`~lwr_safety.systems.ContactEstimator` of the
            simulated arm (its kinematics and collision shapes) that gives
            each row ``determined`` (see the module's docstring); None
            leaves the column out.
    """
    time = logs["time"]
    rows = []
    for k, impact in enumerate(impacts):
        i = int(np.argmin(np.abs(time - impact["peak_time"])))
        j = min(i + 1, len(time) - 1)  # the estimate from the inputs at t_i
        f_true = logs["contact_force_vector"][i]
        f_est = logs["contact_force_estimate"][j]
        links = logs["contact_force_links"][i]
        true_mag = float(np.linalg.norm(f_true))
        estimated = int(logs["contact_link_estimate"][j])
        rows.append(
            {
                "impact": k,
                "peak_time": float(time[i]),
                "true_link": int(np.argmax(links)),
                "links_in_contact": int(np.sum(links > 0.1)),
                "touching_links": json.dumps(np.flatnonzero(links > 0.1).tolist()),
                "estimated_link_touching": bool(
                    0 <= estimated < len(links) and links[estimated] > 0.1
                ),
                "estimated_link": estimated,
                "peak_force": float(impact["peak_force"]),
                "point_error": float(
                    np.linalg.norm(
                        logs["contact_point_estimate"][j] - logs["contact_point"][i]
                    )
                )
                if estimated > 0
                else float("nan"),
                "force_error": abs(float(np.linalg.norm(f_est)) - true_mag) / true_mag
                if true_mag > 0
                else float("nan"),
                "angle_error": _angle_deg(f_est, f_true),
                "ambiguous": bool(logs["contact_estimate_ambiguous"][j]),
            }
        )
        if estimator is not None:
            exact = estimator.estimate(logs["q"][i], logs["tau_contact"][i])
            rows[-1]["determined"] = bool(exact.link > 0 and not exact.ambiguous)
    return rows


def _exact_torque_estimator(scene: Scenario):
    """A fresh estimator of the scene's arm, for ``determined``.

    The arm's kinematics and collision shapes (which model error leaves
    unchanged), the scene's candidate spacing and friction cone, and the
    paper's r_low as thresholds: they weight the fit, set its tolerance and
    the lowest admissible link, the same for every scene.
    """
    from lwr_safety.plant import make_arm_plant
    from lwr_safety.systems.contact_estimator import (
        ContactEstimator,
        arm_collision_shapes,
    )

    return ContactEstimator(
        make_arm_plant(scene.robot),
        arm_collision_shapes(scene.robot),
        friction=scene.estimator.friction,
        spacing=scene.estimator.spacing,
    )


def impact_rows(task: dict) -> list[dict]:
    """Runs one task of :func:`isolation_tasks`: its rows, one per impact.

    A run without impact gives one row with ``impact`` -1 and no errors.
    """
    runs = task["runs"]
    links = [SPHERE_LINKS[r % len(SPHERE_LINKS)] for r in runs]
    rng = np.random.default_rng([task["seed"], task["task"]])
    scenes = random_scenes(rng, task["base"], sphere_links=links)
    placed = {int(s.description.rsplit(" ", 1)[1]): s for s in scenes}
    rows = []
    # The runs of a task share the arm, its shapes and the estimator's
    # spacing and cone: one exact-torque estimator serves them all.
    exact = None
    for run, link in zip(runs, links, strict=True):
        scene = placed.get(link)
        if scene is None:
            continue  # no sphere first touched by this link on this pose
        scene = run_scene(
            dc.replace(scene, name=f"isolation_{task['seed']}_{run}"),
            task["seed"],
            run,
            task.get("real_robot", False),
            task.get("estimator_thresholds", "supervisor"),
            task.get("overrides", ()),
            # Tasks written before the window was set kept the default.
            task.get("lag_window", 1),
        )
        start = wall_clock.perf_counter()

        def watch(t: float, start=start) -> None:
            if wall_clock.perf_counter() - start > MAX_RUN_WALL_TIME:
                raise _TooSlowError(
                    f"gave up at t = {t:.3f} s (> {MAX_RUN_WALL_TIME} s)"
                )

        result = simulate(scene, progress=watch)
        if "contact_link_estimate" not in result.logs:
            raise ValueError(
                "the campaign scores the contact estimator: the base scenario "
                "has estimator.enabled = false"
            )
        info = {
            "run": run,
            "task": task["task"],
            "sphere_link": link,
            "sphere_radius": float(scene.obstacle.radius),
            "sphere_position": json.dumps(
                [round(v, 6) for v in scene.obstacle.position]
            ),
            "q0": json.dumps([round(v, 6) for v in scene.robot.q0]),
            "direction": json.dumps([round(v, 6) for v in scene.trajectory.direction]),
        }
        if exact is None:
            exact = _exact_torque_estimator(scene)
        scored = score_impacts(result.logs, result.metrics["impacts"], exact)
        rows += [{**info, **row} for row in scored] or [{**info, "impact": -1}]
    return rows


def _percentile(values, q: float) -> float | None:
    """The q-th percentile of the finite values, None when there is none."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else None


def summarize(frame, min_force: float = MIN_FORCE) -> dict:
    """The scored figures over the impacts of at least ``min_force``.

    Returns:
        A JSON-ready dict: ``impacts`` (scored), ``runs``, ``failed_tasks``,
        ``link_correct_fraction``, ``link_touching_fraction`` (the
        estimated link is one of those touching), ``ambiguous_fraction``,
        ``point_error_median``/``_p90`` (m), ``force_error_median`` (a
        fraction), ``angle_error_median`` (deg); the same over the impacts
        not flagged ambiguous (``unambiguous``), over those where a single
        link touches at the peak (``single_link``: a point contact, the
        estimator's model), over those the exact contact torque determines
        (``determined``, when rows have the column; ``determined_fraction``
        their share, ``determined_missing`` the scored rows without it, kept
        from a table written before it) and per true link; ``wrong_links``:
        the wrong links counted once each, in this order, as ``multi_link``
        (more than one link touches), ``ambiguous`` (flagged), ``none`` (no
        contact estimated) and ``silent`` (a wrong link, unflagged); and
        ``targets`` (each with its value over all the scored impacts and
        whether it is met).
    """
    ok = frame[frame["error"] == ""] if "error" in frame else frame
    failed = (
        int(frame.loc[frame["error"] != "", "run"].nunique()) if "error" in frame else 0
    )
    scored = ok[ok["peak_force"] >= min_force] if "peak_force" in ok else ok.iloc[:0]

    def figures(rows) -> dict:
        n = len(rows)
        if n == 0:
            return {"impacts": 0}
        correct = rows["estimated_link"] == rows["true_link"]
        return {
            "impacts": n,
            "link_correct_fraction": float(correct.mean()),
            "link_touching_fraction": float(
                rows["estimated_link_touching"].astype(bool).mean()
            ),
            "ambiguous_fraction": float(rows["ambiguous"].astype(bool).mean()),
            "point_error_median": _percentile(rows["point_error"], 50),
            "point_error_p90": _percentile(rows["point_error"], 90),
            "force_error_median": _percentile(rows["force_error"], 50),
            "angle_error_median": _percentile(rows["angle_error"], 50),
        }

    summary = {
        "min_force": min_force,
        "runs": int(ok["run"].nunique()) if "run" in ok else 0,
        "failed_tasks": failed,
        **figures(scored),
        "unambiguous": figures(scored[~scored["ambiguous"].astype(bool)])
        if len(scored)
        else {"impacts": 0},
        "single_link": figures(scored[scored["links_in_contact"] == 1])
        if len(scored)
        else {"impacts": 0},
        "per_true_link": {
            int(link): figures(rows) for link, rows in scored.groupby("true_link")
        }
        if len(scored)
        else {},
    }
    if len(scored):
        # Rows kept from a table written before the column have no value.
        known = (
            scored[scored["determined"].notna()]
            if "determined" in scored
            else scored.iloc[:0]
        )
        summary["determined_missing"] = len(scored) - len(known)
        if len(known):
            determined = known["determined"].astype(bool)
            summary["determined_fraction"] = float(determined.mean())
            summary["determined"] = figures(known[determined])
        wrong = scored[scored["estimated_link"] != scored["true_link"]]
        multi = wrong["links_in_contact"] > 1
        flagged = ~multi & wrong["ambiguous"].astype(bool)
        none = ~multi & ~flagged & (wrong["estimated_link"] < 0)
        summary["wrong_links"] = {
            "total": len(wrong),
            "multi_link": int(multi.sum()),
            "ambiguous": int(flagged.sum()),
            "none": int(none.sum()),
            "silent": int((~multi & ~flagged & ~none).sum()),
        }
    summary["targets"] = {}
    for key, (op, target) in TARGETS.items():
        value = summary.get(key)
        met = None
        if value is not None:
            met = bool(value >= target if op == ">=" else value <= target)
        summary["targets"][key] = {
            "target": f"{op} {target}",
            "value": value,
            "met": met,
        }
    return summary


def plot_confusion(frame, min_force: float = MIN_FORCE):
    """The per-link confusion matrix (true against estimated link), a Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scored = frame[(frame["error"] == "") & (frame["peak_force"] >= min_force)]
    true_links = list(range(0, 8))
    estimated = [-1, *range(1, 8)]
    counts = np.zeros((len(true_links), len(estimated)), dtype=int)
    for t, e in zip(scored["true_link"], scored["estimated_link"], strict=True):
        counts[true_links.index(int(t)), estimated.index(int(e))] += 1
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    ax.imshow(counts, cmap="Blues")
    for a in range(counts.shape[0]):
        for b in range(counts.shape[1]):
            if counts[a, b]:
                ax.text(b, a, str(counts[a, b]), ha="center", va="center")
    ax.set_xticks(range(len(estimated)), ["none", *map(str, range(1, 8))])
    ax.set_yticks(range(len(true_links)), ["base", *map(str, range(1, 8))])
    ax.set_xlabel("estimated link")
    ax.set_ylabel("true link (largest contact force at the peak)")
    ax.set_title(f"Isolation: {len(scored)} impacts >= {min_force:g} N")
    fig.tight_layout()
    return fig


def plot_histograms(frame, min_force: float = MIN_FORCE):
    """Histograms of the point, force and angle errors at the peaks, a Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scored = frame[(frame["error"] == "") & (frame["peak_force"] >= min_force)]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    panels = (
        ("point_error", 100.0, "point error (cm)", TARGETS["point_error_median"][1]),
        (
            "force_error",
            100.0,
            "force magnitude error (%)",
            TARGETS["force_error_median"][1],
        ),
        ("angle_error", 1.0, "direction error (deg)", TARGETS["angle_error_median"][1]),
    )
    for ax, (column, scale, label, target) in zip(axes, panels, strict=True):
        values = scale * scored[column].to_numpy(dtype=float)
        values = values[np.isfinite(values)]
        if values.size:
            ax.hist(values, bins=30, color="tab:blue", alpha=0.8)
            ax.axvline(np.median(values), color="k", label="median")
        ax.axvline(scale * target, color="tab:red", ls="--", label="target (median)")
        ax.set_xlabel(label)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("impacts")
    fig.suptitle(f"Errors at the peak, {len(scored)} impacts >= {min_force:g} N")
    fig.tight_layout()
    return fig


def run_campaign(
    out,
    runs: int,
    seed: int = 0,
    *,
    base: Scenario | None = None,
    min_force: float = MIN_FORCE,
    workers: int | None = None,
    client=None,
    scheduler: str | None = None,
    progress=True,
    force: bool = False,
    real_robot=False,
    estimator_thresholds: str = "supervisor",
    overrides: Sequence[str] = (),
):
    """Runs the isolation campaign; writes its table, summary and figures.

    Args:
        out: the output folder (see the module's docstring).
        runs: the number of runs (each gives one row per impact).
        seed: the campaign's seed.
        base: the scenario the scenes start from (its loop, sphere contact
            and estimator settings); None for ``no_relaxation``.
        min_force: the smallest peak force (N) of the impacts scored.
        workers: the local cluster's worker processes (see
            :func:`lwr_safety.engine.run_tasks`).
        client: a ``distributed.Client`` to run on.
        scheduler: the address of a running Dask scheduler.
        progress: True for a progress bar on stderr; see
            :func:`lwr_safety.engine.run_tasks`.
        force: start afresh, replacing a campaign already in ``out``.
        real_robot: the runs under real-robot conditions (:func:`run_scene`):
            False, True (all), or "all" or names of
            :data:`~lwr_safety.campaigns.detection.CONDITIONS`.
        estimator_thresholds: under real-robot conditions, "supervisor" (the
            default) or "fixed" (:func:`run_scene`).
        overrides: under real-robot conditions, ``FIELD=VALUE`` texts applied
            to each run after them (:func:`run_scene`).

    Returns:
        (frame, summary): the table (a pandas DataFrame) and :func:`summarize`.
    """
    from lwr_safety.engine import run_tasks

    tasks = isolation_tasks(
        runs, seed, base, real_robot, estimator_thresholds, overrides
    )
    real_robot = tasks[0].get("real_robot", False)
    # The first run's scenario: bad overrides are refused in one line
    # before any run, and the summary names the estimator's settings.
    first = run_scene(
        tasks[0]["base"],
        seed,
        0,
        real_robot,
        estimator_thresholds,
        tasks[0].get("overrides", ()),
        tasks[0].get("lag_window", 1),
    )
    frame = run_tasks(
        impact_rows,
        tasks,
        out=out,
        name=NAME,
        client=client,
        scheduler=scheduler,
        workers=workers,
        progress=progress,
        labels=_labels,
        columns=COLUMNS,
        units=UNITS,
        force=force,
    )
    out = Path(out)
    summary = summarize(frame, min_force)
    summary["seed"] = seed
    summary["real_robot"] = real_robot
    if real_robot:
        summary["estimator_thresholds"] = estimator_thresholds
    summary["estimator_lag_window"] = first.estimator.lag_window
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    for stem, plot in (("confusion", plot_confusion), ("histograms", plot_histograms)):
        fig = plot(frame, min_force)
        write_figure(fig, out / f"{stem}.png")
        import matplotlib.pyplot as plt

        plt.close(fig)
    return frame, summary


__all__ = [
    "MIN_FORCE",
    "REAL_ROBOT_LAG_WINDOW",
    "TARGETS",
    "impact_rows",
    "isolation_tasks",
    "plot_confusion",
    "plot_histograms",
    "run_campaign",
    "run_scene",
    "score_impacts",
    "summarize",
]
