"""A seeded search for the paper's scene, calibrated on its test 1 alone.

The paper gives neither its initial configuration nor where its sphere is
("approximately halfway and above the path, close to the elbow"). This module
chooses them: the initial joint positions ``robot.q0`` (which fix the line's
start point, the constant orientation and the elbow's self-motion), the
horizontal direction of the line ``trajectory.direction`` and the sphere
centre ``obstacle.position``, so that the paper's test 1 (``no_relaxation``)
shows what the paper reports of it. Tests 2 and 3 are never run here: on the
chosen scene they are predictions.

The search, for a seed:

1. **Start poses.** q0 is drawn uniformly within bounds (:data:`Q0_LOW`,
   :data:`Q0_HIGH`), the line's azimuth uniformly in [0, 2 pi). A pose is
   kept if its wrist stays reachable along the whole 0.89 m line, no two
   non-adjacent links of the arm touch at q0, and test 1 *without the
   sphere* (free motion) tracks the line (peak position error below
   :data:`MAX_FREE_ERROR`) with every joint within :data:`MAX_LIMIT_FRACTION`
   of its position limit at every sample.
2. **Sphere placements.** From the free motion's joint trajectory, sphere
   centres are drawn next to the link-4 capsule at an instant in
   [:data:`SPHERE_TIME_LOW`, :data:`SPHERE_TIME_HIGH`], overlapping it by
   :data:`DEPTH_LOW` to :data:`DEPTH_HIGH` there, most often
   (:data:`SELF_MOTION_FRACTION`) on the side the elbow's self-motion moves
   it to, and kept if, swept against
   the free motion, the sphere is first touched by link 4 between 0.2 and
   0.3 s, by no other link before 0.6 s, and lies above the line (higher
   than the end effector).
3. **Test 1 runs.** Each kept placement is simulated with the full test-1
   scenario; its :func:`objective` scores the paper's test-1 observables.
4. **Refinement.** The best scenes are perturbed (seeded normal steps of
   the sphere centre, :data:`REFINE_STEP`, and of q0 and the line's azimuth,
   :data:`REFINE_Q_STEP`, scaled by a factor drawn log-uniformly in
   [0.1, 1]) and a step is kept when it scores better and its own free
   motion passes step 1. Parents are drawn from the best records, earlier
   searches' included, whatever their free motion; the best scene returned
   always passed step 1.

The objective (:func:`objective`, smaller is better) is a sum of one term per
test-1 observable, each the deviation divided by its band: inside the band a
term is below 1 (quadratic), outside it grows linearly with slope 10. The
force and speed deviations are log ratios, ln(ours / paper) / ln(1.25), a
band symmetric on a log scale ([paper / 1.25, 1.25 paper]), a little
narrower below than the comparison's linear +-25 %
(:func:`lwr_safety.paper.verdict`):

- first contact on link 4 at 0.25 +- 0.05 s;
- three impacts on link 4 starting between 0.2 and 0.5 s (5 per missing
  or extra impact), the peak force in one of them (else 5), no further
  link-4 impact before 0.8 s (2 each), no impact on any other link before
  0.6 s (5 each);
- peak contact force 55 N +- 25 %;
- contact-point speed 2.3 m/s +- 25 %, at the instant of the peak force
  (:data:`CONTACT_SPEED`; the speeds at the start of that impact and the
  largest during it are recorded too);
- a bonus of -0.5 for a last isolated impact on link 5 between 0.6 and
  0.8 s.

The joint limits are a constraint of the start pose (step 1: the free motion
stays within them), not a term: after a contact the reaction may take a
joint past its limit, as in the paper's simulation, which does not model
them; each record keeps the largest fraction its run reached.

Run it with ``python -m lwr_safety.scene_search --seed 0 --out DIR``: it
writes ``scene_search.jsonl`` (each test-1 run as it ends, so an interrupted
search keeps them), ``scene_search.json`` (the seed, the bounds, every run
with its metrics and score) and ``best_scene.yaml`` (a scenario file holding
the best scene, loadable with ``load_scenario``). A folder that holds a search
already is replaced only with ``--force``.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import math
import sys
import time as wall_clock
from pathlib import Path

import numpy as np
from pydrake.geometry import Capsule, Cylinder, Sphere
from pydrake.systems.framework import DiagramBuilder

from lwr_safety import paper
from lwr_safety.kinematics import task_pose
from lwr_safety.plant import LINK_NAMES, add_scene_plant, make_arm_plant
from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_to_yaml,
)
from lwr_safety.simulation import simulate

BODY_NAMES = ["lwr_base_link"] + LINK_NAMES
"""The arm's bodies, in the slot order of the contact logs (base = 0)."""

Q0_LOW = np.array([-2.4, -0.2, -2.4, -2.0, -2.4, -1.6, -2.4])
"""Lower bounds of the drawn q0 (rad): 80 % of the joint limits, the
shoulder leaning forward and the elbow bent one way (q4 < 0)."""
Q0_HIGH = np.array([2.4, 1.3, 2.4, -0.6, 2.4, 1.6, 2.4])
"""Upper bounds of the drawn q0 (rad)."""

MAX_REACH = 0.76
"""Largest shoulder-to-wrist distance allowed along the line (m): the arm's
0.79 m less a margin against the stretched singularity."""
MIN_LINE_HEIGHT = 0.1
"""Lowest height of the line above the base (m)."""
MIN_AXIS_DISTANCE = 0.12
"""Smallest distance of the wrist from the joint-1 axis along the line (m)."""
MAX_FREE_ERROR = 1.0e-3
"""Largest position error accepted in free motion (m)."""
MAX_LIMIT_FRACTION = 0.95
"""Largest fraction of a joint position limit reached in free motion."""
DEPTH_LOW, DEPTH_HIGH = 0.002, 0.06
"""How deep the free-moving link 4 would sink into a drawn sphere (m)."""
SPHERE_TIME_LOW, SPHERE_TIME_HIGH = 0.24, 0.40
"""The window of the free motion in which sphere centres are drawn (s)."""
SELF_MOTION_FRACTION = 0.7
"""The fraction of sphere placements drawn on the elbow's self-motion side."""
MIN_LINK4_SPEED = 0.0
"""Smallest peak speed of link 4's capsule axis end points over the major
impacts' window in free motion (m/s) for a start pose to be kept: the
paper's contact point moves at 2.3 m/s (``--min-link4-speed``)."""
MAX_RUN_WALL_TIME = 20.0
"""A run that takes longer than this (s of wall time) is given up: a stiff
path, near a singularity, is not a scene to keep."""
REFINE_STEP = 0.005
"""Standard deviation of a refinement step of the sphere centre (m)."""
REFINE_Q_STEP = 0.02
"""Standard deviation of a refinement step of q0 and of the line's azimuth
(rad)."""

CONTACT_SPEED = "contact_speed_at_peak_force"
"""The metric scored against the paper's "speed of 2.3 m/s at the contact
point" that comes with its peak force: the arm's contact-point speed at the
instant of the peak force."""

SPEED_DEFINITIONS = {
    "contact_speed_at_peak_impact": "at the start of the peak impact",
    "contact_speed_at_peak_force": "at the peak force",
    "max_contact_speed_at_peak_impact": "the largest during the peak impact",
}
"""The three contact-speed metrics recorded beside the paper's 2.3 m/s."""


class _TooSlowError(RuntimeError):
    """A run exceeded :data:`MAX_RUN_WALL_TIME`."""


def _run(scenario: Scenario):
    """simulate(scenario), or None if it is refused, fails or takes too long."""
    start = wall_clock.perf_counter()

    def watch(t: float) -> None:
        if wall_clock.perf_counter() - start > MAX_RUN_WALL_TIME:
            raise _TooSlowError(f"gave up at t = {t:.3f} s")

    try:
        return simulate(scenario, progress=watch)
    except (RuntimeError, ScenarioError):
        # A failed or too slow run, or a set-up that validation refuses
        # (e.g. a sphere that touches the start pose): not a scene to keep.
        return None


def _target(key: str) -> tuple[float, float]:
    """A test-1 claim's paper value and band half-width (lwr_safety.paper)."""
    claim = paper.claim(1, key)
    return float(claim.paper), float(claim.band[1])


def _term(deviation: float) -> float:
    """One objective term: quadratic inside the band (|x| <= 1), then linear."""
    x = abs(deviation)
    return x * x if x <= 1.0 else 1.0 + 10.0 * (x - 1.0)


def objective(metrics: dict) -> tuple[float, dict]:
    """Scores a test-1 run against the paper's test-1 observables.

    Args:
        metrics: the run's metrics (:func:`lwr_safety.metrics.compute_metrics`).

    Returns:
        (score, terms): the sum, smaller is better, and each term by name.
    """
    impacts = metrics["impacts"]
    terms = {}
    on4 = [i for i in impacts if i["links"] == ["link 4"]]
    if not on4 or impacts[0]["links"] != ["link 4"]:
        terms["first_contact"] = 20.0
    else:
        t0, band = _target("first_contact")
        terms["first_contact"] = _term((impacts[0]["start"] - t0) / band)
    low, high = paper.MAJOR_IMPACTS_WINDOW
    window = [i for i in on4 if low <= i["start"] <= high]
    terms["num_impacts"] = 5.0 * abs(
        len(window) - paper.claim(1, "major_impacts").paper
    )
    # The peak force is that of one of the major impacts.
    peak = max(impacts, key=lambda i: i["peak_force"]) if impacts else None
    terms["peak_in_window"] = 0.0 if peak is not None and peak in window else 5.0
    low5, high5 = paper.LINK5_WINDOW
    late = [i for i in on4 if high < i["start"] < high5]
    terms["late_link4"] = 2.0 * len(late)
    others = [i for i in impacts if i["links"] != ["link 4"] and i["start"] < low5]
    terms["other_links"] = 5.0 * len(others)
    force, rel = _target("peak_force")
    terms["peak_force"] = _term(
        math.log(metrics["peak_contact_force"] / force) / math.log(1.0 + rel)
        if metrics["peak_contact_force"] > 0
        else 10.0
    )
    speed, rel = _target("contact_speed")
    v = metrics.get(CONTACT_SPEED)
    terms["contact_speed"] = (
        _term(math.log(v / speed) / math.log(1.0 + rel)) if v else 20.0
    )
    link5 = [i for i in impacts if "link 5" in i["links"] and low5 <= i["start"]]
    terms["link5_bonus"] = -0.5 if any(i["start"] <= high5 for i in link5) else 0.0
    return float(sum(terms.values())), terms


@dc.dataclass
class ArmGeometry:
    """The arm's collision shapes as swept segments: capsules and spheres.

    A cylinder is taken as the capsule of the same radius and length (a
    slight over-estimate at its ends, for screening only: the simulation
    decides). ``ends`` holds each shape's segment end points in its body
    frame, (k, 2, 3); ``radius`` (k,); ``slot`` the body (0 base .. 7).
    """

    slot: np.ndarray
    radius: np.ndarray
    ends: np.ndarray

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ArmGeometry:
        """Reads the shapes of the scene plant built from ``scenario``."""
        builder = DiagramBuilder()
        plant, scene_graph, _ = add_scene_plant(builder, scenario)
        inspector = scene_graph.model_inspector()
        slots, radii, ends = [], [], []
        for slot, name in enumerate(BODY_NAMES):
            for geometry in plant.GetCollisionGeometriesForBody(
                plant.GetBodyByName(name)
            ):
                shape = inspector.GetShape(geometry)
                X_BG = inspector.GetPoseInFrame(geometry)
                if isinstance(shape, Capsule | Cylinder):
                    half = 0.5 * shape.length()
                elif isinstance(shape, Sphere):
                    half = 0.0
                else:
                    raise TypeError(f"unsupported arm shape {type(shape).__name__}")
                axis = X_BG.rotation().col(2) * half
                p = X_BG.translation()
                slots.append(slot)
                radii.append(shape.radius())
                ends.append([p - axis, p + axis])
        return cls(np.array(slots), np.array(radii), np.array(ends))

    def world_segments(self, arm_plant, q: np.ndarray) -> np.ndarray:
        """The shapes' segment end points in the world (T, k, 2, 3) along q (T, n)."""
        X_WB = body_poses(arm_plant, q, [BODY_NAMES[s] for s in self.slot])
        out = np.empty((len(q), len(self.slot), 2, 3))
        for t in range(len(q)):
            for k in range(len(self.slot)):
                X = X_WB[t, k]
                out[t, k] = (X[:3, :3] @ self.ends[k].T).T + X[:3, 3]
        return out


def body_poses(arm_plant, q: np.ndarray, names) -> np.ndarray:
    """X_WB of the named bodies along q (T, n), as 4 x 4 matrices (T, k, 4, 4)."""
    context = arm_plant.CreateDefaultContext()
    bodies = [arm_plant.GetBodyByName(name) for name in names]
    out = np.empty((len(q), len(bodies), 4, 4))
    for t, q_t in enumerate(q):
        arm_plant.SetPositions(context, q_t)
        for k, body in enumerate(bodies):
            out[t, k] = arm_plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4()
    return out


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments [a, b], broadcast over leading axes."""
    ab = b - a
    length2 = np.sum(ab * ab, axis=-1)
    u = np.sum((p - a) * ab, axis=-1) / np.where(length2 > 0, length2, 1.0)
    u = np.clip(u, 0.0, 1.0)
    closest = a + u[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def self_contact_pairs(geometry: ArmGeometry, segments: np.ndarray) -> list:
    """Pairs of bodies three or more apart whose shapes overlap, at one pose.

    Args:
        geometry: the arm's shapes.
        segments: their world segments at the pose, (k, 2, 3).

    Returns:
        [(body i, body j, overlap in m)], bodies at least three apart in the
        chain: neighbours share a joint, and bodies two apart overlap by
        construction across the elbow's and the wrist's housings.
    """
    pairs = []
    k = len(geometry.slot)
    for i in range(k):
        for j in range(i + 1, k):
            si, sj = geometry.slot[i], geometry.slot[j]
            if abs(si - sj) < 3:
                continue
            # Segment-segment distance by dense sampling of one segment.
            s = np.linspace(0.0, 1.0, 41)[:, None]
            points = segments[i, 0] + s * (segments[i, 1] - segments[i, 0])
            d = np.min(segment_distance(points, segments[j, 0], segments[j, 1]))
            overlap = geometry.radius[i] + geometry.radius[j] - d
            if overlap > 0:
                pairs.append((int(si), int(sj), float(overlap)))
    return pairs


def _wrist_reachable(arm_plant, q0: np.ndarray, direction: np.ndarray, length):
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, q0)
    p_WW = arm_plant.EvalBodyPoseInWorld(
        context, arm_plant.GetBodyByName("lwr_link_6")
    ).translation()
    p_WS = arm_plant.EvalBodyPoseInWorld(
        context, arm_plant.GetBodyByName("lwr_link_2")
    ).translation()
    if task_pose(arm_plant, context)[2] < MIN_LINE_HEIGHT:
        return False
    for s in np.linspace(0.0, length, 12):
        w = p_WW + s * direction
        if np.linalg.norm(w - p_WS) > MAX_REACH:
            return False
        if np.linalg.norm(w[:2]) < MIN_AXIS_DISTANCE:
            return False
    return True


def start_pose_clear(arm_plant, geometry, q0, direction, length) -> bool:
    """The wrist reaches the whole line and no two links touch at q0."""
    q0 = np.asarray(q0, dtype=float)
    if not _wrist_reachable(arm_plant, q0, np.asarray(direction), length):
        return False
    segments = geometry.world_segments(arm_plant, q0[None, :])[0]
    return not self_contact_pairs(geometry, segments)


def scene_scenario(base: Scenario, q0, direction, sphere=None) -> Scenario:
    """``base`` with the start pose q0, the line's direction and the sphere.

    Args:
        base: the scenario to change.
        q0: the start joint positions (rad).
        direction: the line's direction (unit, world).
        sphere: the sphere centre p_WS (m), or None for no sphere
            (``obstacle.enabled = False``).
    """
    robot = dc.replace(base.robot, q0=[float(v) for v in q0])
    trajectory = dc.replace(
        base.trajectory, direction=[float(v) for v in direction], start=[]
    )
    obstacle = (
        dc.replace(base.obstacle, enabled=False)
        if sphere is None
        else dc.replace(
            base.obstacle, enabled=True, position=[float(v) for v in sphere]
        )
    )
    return dc.replace(base, robot=robot, trajectory=trajectory, obstacle=obstacle)


def _limit_fractions(arm_plant, q: np.ndarray) -> np.ndarray:
    """Per joint, the largest fraction of its position limit reached along q."""
    upper = arm_plant.GetPositionUpperLimits()
    lower = arm_plant.GetPositionLowerLimits()
    return np.max(np.maximum(q / upper, q / lower), axis=0)


def limit_fraction(arm_plant, q: np.ndarray) -> float:
    """The largest fraction of any joint's position limit reached along q."""
    return float(np.max(_limit_fractions(arm_plant, q)))


def _speed_fraction(arm_plant, v: np.ndarray) -> list[float]:
    return (np.max(np.abs(v), axis=0) / arm_plant.GetVelocityUpperLimits()).tolist()


def _link4_peak_speed(geometry, segments, time) -> float:
    """Peak speed of the link-4 capsule axis end points in 0.25-0.5 s (m/s)."""
    link4 = np.flatnonzero(geometry.slot == 4)[0]
    ends = segments[:, link4]  # (T, 2, 3)
    speed = np.linalg.norm(np.diff(ends, axis=0), axis=-1) / np.diff(time)[:, None]
    window = (time[1:] >= 0.25) & (time[1:] <= 0.5)
    return float(np.max(speed[window])) if np.any(window) else 0.0


def _arm_plane_normals(arm_plant, q: np.ndarray) -> np.ndarray:
    """Unit normals of the shoulder-elbow-wrist plane along q, (T, 3).

    Each points the way the elbow moves (the sign of its velocity along the
    normal), so that a sphere on that side lies in the elbow's way.
    """
    points = body_poses(arm_plant, q, ["lwr_link_2", "lwr_link_4", "lwr_link_6"])
    points = points[:, :, :3, 3]
    n = np.cross(points[:, 1] - points[:, 0], points[:, 2] - points[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    elbow_velocity = np.gradient(points[:, 1], axis=0)
    sign = np.where(np.sum(n * elbow_velocity, axis=1) < 0, -1.0, 1.0)
    return n * sign[:, None]


def _draw_spheres(rng, geometry, segments, plane_normals, time, z_line, radius, count):
    """Sphere centres beside link 4, swept against the free motion."""
    link4 = np.flatnonzero(geometry.slot == 4)[0]
    chosen = []
    early = time < 0.6
    for _ in range(count * 40):
        if len(chosen) == count:
            break
        t_m = rng.uniform(SPHERE_TIME_LOW, SPHERE_TIME_HIGH)
        k = int(np.argmin(np.abs(time - t_m)))
        a, b = segments[k, link4]
        axis = (b - a) / np.linalg.norm(b - a)
        # A direction normal to the capsule axis: most often near the normal
        # of the arm's plane (shoulder, elbow, wrist) on the side the elbow
        # moves to, the direction of the elbow's self-motion, where the
        # null-space reflex can push it away; otherwise at random.
        if rng.uniform() < SELF_MOTION_FRACTION:
            n = plane_normals[k] + rng.normal(scale=0.3, size=3)
        else:
            n = rng.normal(size=3)
        n -= axis * (n @ axis)
        n /= np.linalg.norm(n)
        depth = rng.uniform(DEPTH_LOW, DEPTH_HIGH)
        centre = (
            a
            + rng.uniform(0.0, 1.0) * (b - a)
            + n * (geometry.radius[link4] + radius - depth)
        )
        if centre[2] <= z_line:
            continue
        d = segment_distance(centre, segments[:, :, 0], segments[:, :, 1])
        gap = d - geometry.radius - radius  # (T, k)
        touching = gap < 0.0
        first = np.flatnonzero(np.any(touching, axis=1))
        if first.size == 0:
            continue
        t_first = time[first[0]]
        if not 0.2 <= t_first <= 0.3:
            continue
        if not np.any(touching[first[0], geometry.slot == 4]):
            continue
        if np.any(touching[early][:, geometry.slot != 4]):
            continue
        chosen.append(centre)
    return chosen


def _record(kind, q0, direction, sphere, result, fraction, free) -> dict:
    m = result.metrics
    score, terms = objective(m)
    return {
        "kind": kind,
        "q0": [float(v) for v in q0],
        "direction": [float(v) for v in direction],
        "sphere": [float(v) for v in sphere],
        "score": score,
        "terms": terms,
        "limit_fraction": fraction,
        "peak_contact_force": m["peak_contact_force"],
        "speeds": {k: m.get(k) for k in SPEED_DEFINITIONS},
        "impacts": [
            {key: i[key] for key in ("start", "end", "peak_force", "links")}
            for i in m["impacts"]
        ],
        "free_motion": free,
    }


def search(
    seed: int = 0,
    poses: int = 30,
    spheres: int = 6,
    refine: int = 40,
    keep: int = 3,
    min_link4_speed: float = MIN_LINK4_SPEED,
    start_from: list | tuple = (),
    base: Scenario | None = None,
    progress=None,
    on_record=None,
) -> dict:
    """Runs the seeded search; returns every record and the best scene.

    Args:
        seed: the seed of every random draw (the search is deterministic).
        poses: how many start poses pass step 1 before the search moves on.
        spheres: sphere placements drawn per start pose (step 2).
        refine: refinement runs in all (step 4), spread over the best
            ``keep`` scenes.
        keep: how many of the best scenes are refined.
        min_link4_speed: see :data:`MIN_LINK4_SPEED`.
        start_from: records of an earlier search, scored again with
            :func:`rescore` and refined with this one's (``--start-from
            FILE``).
        base: the test-1 scenario to start from (``no_relaxation``).
        progress: a callable receiving one line of text per run, or None.
        on_record: a callable receiving each record as soon as it is made
            (e.g. to append it to a file), or None.

    Returns:
        A JSON-ready dict: ``seed``, ``bounds``, ``free_motions`` (every
        start pose that passed step 1, with its link-4 peak speed),
        ``records`` (every test-1 run), ``best`` (the record of the best
        scene).
    """
    say = progress or (lambda line: None)
    base = load_scenario("no_relaxation") if base is None else base
    rng = np.random.default_rng(seed)
    arm_plant = make_arm_plant(base.robot)
    geometry = ArmGeometry.from_scenario(scene_scenario(base, base.robot.q0, [1, 0, 0]))
    radius = base.obstacle.radius
    length = base.trajectory.length
    records = []

    def emit(record):
        if on_record is not None:
            on_record(record)

    def evaluate(kind, q0, direction, sphere, free):
        result = _run(scene_scenario(base, q0, direction, sphere))
        if result is None:
            return None
        fraction = limit_fraction(arm_plant, result.logs["q"])
        record = _record(kind, q0, direction, sphere, result, fraction, free)
        records.append(record)
        return record

    def _free_motion(q0, direction):
        """(free motion, its limit and speed fractions), or None: step 1."""
        free = _run(scene_scenario(base, q0, direction))
        if free is None:
            return None
        fraction = limit_fraction(arm_plant, free.logs["q"])
        if (
            free.metrics["peak_position_error"] > MAX_FREE_ERROR
            or fraction > MAX_LIMIT_FRACTION
        ):
            return None
        info = {
            "limit_fraction": fraction,
            "speed_fraction": _speed_fraction(arm_plant, free.logs["v"]),
        }
        return free, info

    free_motions = []  # every start pose that passed step 1
    found = attempts = 0
    while found < poses and attempts < 50 * poses:
        attempts += 1
        q0 = rng.uniform(Q0_LOW, Q0_HIGH)
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        direction = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
        if not start_pose_clear(arm_plant, geometry, q0, direction, length):
            continue
        motion = _free_motion(q0, direction)
        if motion is None:
            continue
        free, free_info = motion
        q = free.logs["q"]
        time = free.logs["time"]
        segments = geometry.world_segments(arm_plant, q)
        link4_speed = _link4_peak_speed(geometry, segments, time)
        free_motions.append(
            {"q0": q0.tolist(), "azimuth": azimuth, "link4_peak_speed": link4_speed}
        )
        if link4_speed < min_link4_speed:
            say(f"start pose {attempts}: link 4 at {link4_speed:.2f} m/s at most")
            continue
        found += 1
        context = arm_plant.CreateDefaultContext()
        arm_plant.SetPositions(context, q0)
        z_line = task_pose(arm_plant, context)[2]
        free_info = {"link4_peak_speed": link4_speed, **free_info}
        plane_normals = _arm_plane_normals(arm_plant, q)
        for sphere in _draw_spheres(
            rng, geometry, segments, plane_normals, time, z_line, radius, spheres
        ):
            record = evaluate("draw", q0, direction, sphere, free_info)
            if record is not None:
                emit(record)
                say(
                    f"pose {found}/{poses} ({attempts} drawn): score "
                    f"{record['score']:7.2f}, peak "
                    f"{record['peak_contact_force']:6.1f} N, "
                    f"{len(record['impacts'])} impacts"
                )
    start_from = [rescore(r) for r in start_from]
    pool = records + start_from
    best = sorted(pool, key=lambda r: r["score"])[:keep]
    for k in range(refine):
        parent = best[k % len(best)] if best else None
        if parent is None:
            break
        # A local step of the whole scene: the sphere, the start pose and the
        # line's azimuth (kept horizontal), its size drawn log-uniformly
        # between 1/10 and 1 of the standard deviations, so that the search
        # tries both fine and coarse steps.
        scale = 10.0 ** rng.uniform(-1.0, 0.0)
        sphere = np.array(parent["sphere"]) + rng.normal(
            scale=scale * REFINE_STEP, size=3
        )
        q0 = np.array(parent["q0"]) + rng.normal(scale=scale * REFINE_Q_STEP, size=7)
        azimuth = math.atan2(parent["direction"][1], parent["direction"][0])
        azimuth += rng.normal(scale=scale * REFINE_Q_STEP)
        direction = [math.cos(azimuth), math.sin(azimuth), 0.0]
        record = evaluate("refine", q0, direction, sphere, {})
        if record is None:
            continue
        if record["score"] < parent["score"]:
            # Kept only if its start pose passes step 1 too (checked for the
            # improvements alone: a free motion costs as much as a run).
            motion = _free_motion(q0, direction)
            if motion is None:
                record["free_motion"] = {"rejected": True}
            else:
                record["free_motion"] = motion[1]
                best[k % len(best)] = record
        emit(record)  # once its free motion is known
        say(
            f"refine {k + 1}/{refine}: score {record['score']:7.2f} "
            f"(parent {parent['score']:.2f})"
        )
    # The best among scenes whose start pose passed step 1: its free motion
    # (recorded), and its reach and self-contact (checked here once more, as
    # refinement moves q0 and checks only the free motion).
    candidates = sorted(
        (r for r in records + start_from if "limit_fraction" in r["free_motion"]),
        key=lambda r: r["score"],
    )
    overall = next(
        (
            r
            for r in candidates
            if start_pose_clear(arm_plant, geometry, r["q0"], r["direction"], length)
        ),
        None,
    )
    return {
        "seed": seed,
        "bounds": {
            "q0_low": Q0_LOW.tolist(),
            "q0_high": Q0_HIGH.tolist(),
            "max_reach": MAX_REACH,
            "min_axis_distance": MIN_AXIS_DISTANCE,
            "min_line_height": MIN_LINE_HEIGHT,
            "max_free_error": MAX_FREE_ERROR,
            "max_limit_fraction": MAX_LIMIT_FRACTION,
            "sphere_time_window": [SPHERE_TIME_LOW, SPHERE_TIME_HIGH],
            "sphere_depth": [DEPTH_LOW, DEPTH_HIGH],
            "self_motion_fraction": SELF_MOTION_FRACTION,
            "min_link4_speed": min_link4_speed,
            "refine_step": REFINE_STEP,
            "refine_q_step": REFINE_Q_STEP,
        },
        "targets": {
            key: {"paper": c.paper, "band": list(c.band)}
            for key in ("first_contact", "major_impacts", "peak_force", "contact_speed")
            for c in [paper.claim(1, key)]
        }
        | {
            "major_impacts_window": list(paper.MAJOR_IMPACTS_WINDOW),
            "link5_window": list(paper.LINK5_WINDOW),
        },
        "attempts": attempts,
        "free_motions": free_motions,
        "records": records,
        "best": overall,
    }


def rescore(record: dict) -> dict:
    """The record with its score and terms recomputed by :func:`objective`.

    A record keeps what the objective reads (the impacts, the peak force,
    the speeds), so records of an earlier search
    are scored again without a run.
    """
    metrics = {
        "impacts": record["impacts"],
        "peak_contact_force": record["peak_contact_force"],
        **record["speeds"],
    }
    score, terms = objective(metrics)
    return {**record, "score": score, "terms": terms}


def scene_facts(scenario: Scenario) -> dict:
    """What a scene is, measured on its free motion and its sphere.

    The free motion against the arm's limits, and where the sphere sits
    relative to the line.

    Returns:
        A JSON-ready dict: ``limit_fraction`` (per joint, the largest
        fraction of its position limit reached in free motion),
        ``speed_fraction`` (per joint, its peak speed over the LWR's
        velocity limit), ``peak_joint_speed`` (rad/s, per joint),
        ``sphere_along_line`` (the sphere centre's projection on the line,
        as a fraction of its length), ``sphere_above_line`` (m, height of the
        centre above the line's plane), ``sphere_from_line`` (m, horizontal
        distance of the centre from the line).
    """
    arm_plant = make_arm_plant(scenario.robot)
    free = simulate(
        dc.replace(scenario, obstacle=dc.replace(scenario.obstacle, enabled=False))
    )
    q, v = free.logs["q"], free.logs["v"]
    start = free.logs["x_desired"][0, :3]
    end = free.logs["x_desired"][-1, :3]
    line = end - start
    length = float(np.linalg.norm(line))
    offset = np.asarray(scenario.obstacle.position) - start
    along = float(offset @ line / length**2)
    horizontal = offset - along * line
    horizontal[2] = 0.0
    return {
        "limit_fraction": _limit_fractions(arm_plant, q).tolist(),
        "speed_fraction": _speed_fraction(arm_plant, v),
        "peak_joint_speed": np.max(np.abs(v), axis=0).tolist(),
        "free_peak_position_error": free.metrics["peak_position_error"],
        "sphere_along_line": along,
        "sphere_above_line": float(offset[2]),
        "sphere_from_line": float(np.linalg.norm(horizontal)),
    }


def best_scenario(record: dict, base: Scenario | None = None) -> Scenario:
    """The test-1 scenario holding the scene of a search record."""
    base = load_scenario("no_relaxation") if base is None else base
    return scene_scenario(base, record["q0"], record["direction"], record["sphere"])


def main(argv=None) -> int:
    """The command line: ``python -m lwr_safety.scene_search --out DIR``."""
    parser = argparse.ArgumentParser(
        prog="python -m lwr_safety.scene_search", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--poses", type=int, default=30, help="start poses kept")
    parser.add_argument("--spheres", type=int, default=6, help="spheres per pose")
    parser.add_argument("--refine", type=int, default=40, help="refinement runs")
    parser.add_argument(
        "--min-link4-speed",
        type=float,
        default=MIN_LINK4_SPEED,
        help="keep start poses whose link 4 reaches this speed in 0.25-0.5 s (m/s)",
    )
    parser.add_argument(
        "--start-from",
        metavar="FILE",
        action="append",
        default=[],
        help="a scene_search.json or .jsonl of an earlier search whose best "
        "records are refined too (repeatable)",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--force", action="store_true", help="replace an earlier search in --out"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    earlier_files = [
        out / name
        for name in ("scene_search.json", "scene_search.jsonl", "best_scene.yaml")
    ]
    if not args.force and any(f.exists() for f in earlier_files):
        parser.error(f"'{out}' holds a search already; give --force to replace it")
    out.mkdir(parents=True, exist_ok=True)
    start = wall_clock.perf_counter()
    earlier = []  # read before anything in --out is written
    for name in args.start_from:
        text = Path(name).read_text()
        if name.endswith(".jsonl"):
            earlier += [json.loads(line) for line in text.splitlines() if line]
        else:
            earlier += json.loads(text)["records"]
    stream = out / "scene_search.jsonl"
    stream.write_text("")

    def append(record: dict) -> None:
        with stream.open("a") as f:
            f.write(json.dumps(record) + "\n")

    report = search(
        seed=args.seed,
        poses=args.poses,
        spheres=args.spheres,
        refine=args.refine,
        min_link4_speed=args.min_link4_speed,
        start_from=earlier,
        progress=lambda line: print(
            f"[{wall_clock.perf_counter() - start:7.1f} s] {line}", flush=True
        ),
        on_record=append,
    )
    (out / "scene_search.json").write_text(json.dumps(report, indent=1))
    if report["best"] is None:
        print("no scene found", file=sys.stderr)
        return 1
    scenario = best_scenario(report["best"])
    report["best_facts"] = scene_facts(scenario)
    (out / "scene_search.json").write_text(json.dumps(report, indent=1))
    (out / "best_scene.yaml").write_text(scenario_to_yaml(scenario))
    print(f"best score {report['best']['score']:.3f}: {out / 'best_scene.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
