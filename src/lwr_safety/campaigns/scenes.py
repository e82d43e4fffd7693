"""Seeded random scenes for the campaigns: a start pose, a line and a sphere.

:func:`random_scene` draws, from a numpy Generator, a scene of the paper's
kind on which a campaign runs one closed loop:

1. **Start pose and line.** q0 uniformly within the scene search's bounds
   (:data:`lwr_safety.scene_search.Q0_LOW`, ``Q0_HIGH``) and the line's
   azimuth uniformly in [0, 2 pi), horizontal, with the base scenario's
   length and duration (the paper's 0.89 m in 0.9 s). A draw is kept if the
   wrist reaches the whole line, no two non-adjacent links touch at q0
   (:func:`lwr_safety.scene_search.start_pose_clear`), the task's pitch is
   within :data:`MAX_PITCH` (away from the roll-pitch-yaw singularity), and
   the free motion
   (the base scenario without the sphere, simulated) tracks the line within
   :data:`lwr_safety.scene_search.MAX_FREE_ERROR` with every joint within
   ``max_limit_fraction`` of its position limits (default 1: within them;
   the paper's scene search asks 0.95, which keeps about 1 draw in 75).
2. **Sphere.** With ``sphere_link`` = k in 2..7, a sphere of radius drawn
   uniformly in ``radius_range`` is placed next to link k's collision shape
   at an instant of the free motion drawn in ``time_window``, overlapping it
   by a depth drawn in ``depth_range``, on a side drawn at random, and kept
   if, swept against the free motion, it is first touched by link k alone,
   no earlier than ``time_window[0]`` and not at the start pose. With
   ``sphere_link`` None the scene has no sphere (``obstacle.enabled =
   False``): a free motion.

The sweep is kinematic (the free motion's joint path); the closed loop
decides what happens after the first touch (the reaction may hit other
links). Everything random comes from ``rng``: the same Generator state gives
the same scene.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from lwr_safety.kinematics import task_pose
from lwr_safety.plant import make_arm_plant
from lwr_safety.scenario import Scenario, ScenarioError, load_scenario
from lwr_safety.scene_search import (
    MAX_FREE_ERROR,
    Q0_HIGH,
    Q0_LOW,
    ArmGeometry,
    limit_fraction,
    scene_scenario,
    segment_distance,
    start_pose_clear,
)
from lwr_safety.simulation import simulate

SPHERE_LINKS = (2, 3, 4, 5, 6, 7)
"""The links a sphere can be placed for (link 1 barely moves off its axis)."""
RADIUS_RANGE = (0.03, 0.08)
"""Default range of the sphere's radius (m)."""
DEPTH_RANGE = (0.003, 0.02)
"""Default range of how deep the free-moving link would sink into it (m)."""
TIME_WINDOW = (0.15, 0.9)
"""Default window of the free motion in which the sphere is placed (s)."""
MAX_PITCH = 1.0
"""Largest |pitch| of the task's orientation at q0 (rad): the roll-pitch-yaw
angles are singular at +-pi/2 (see :mod:`lwr_safety.kinematics`)."""
MIN_START_GAP = 0.02
"""Smallest gap between the sphere and the arm at the start pose (m)."""


@dc.dataclass
class _FreeMotion:
    """A start pose that passed step 1, with its swept shapes."""

    q0: np.ndarray
    direction: np.ndarray
    time: np.ndarray
    segments: np.ndarray  # (T, shapes, 2, 3)


_GEOMETRY_CACHE: dict = {}


def _geometry(base: Scenario) -> tuple:
    """(arm plant, ArmGeometry) of the base scenario's robot, built once."""
    key = repr(base.robot)
    found = _GEOMETRY_CACHE.get(key)
    if found is None:
        arm_plant = make_arm_plant(base.robot)
        geometry = ArmGeometry.from_scenario(
            scene_scenario(base, base.robot.q0, [1.0, 0.0, 0.0])
        )
        found = (arm_plant, geometry)
        _GEOMETRY_CACHE.clear()
        _GEOMETRY_CACHE[key] = found
    return found


def _free_motion(rng, base: Scenario, max_attempts: int, max_fraction) -> _FreeMotion:
    arm_plant, geometry = _geometry(base)
    length = base.trajectory.length
    for _ in range(max_attempts):
        q0 = rng.uniform(Q0_LOW, Q0_HIGH)
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        direction = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
        if not start_pose_clear(arm_plant, geometry, q0, direction, length):
            continue
        context = arm_plant.CreateDefaultContext()
        arm_plant.SetPositions(context, q0)
        if abs(task_pose(arm_plant, context)[4]) > MAX_PITCH:
            continue  # near the roll-pitch-yaw singularity of the task
        try:
            free = simulate(scene_scenario(base, q0, direction))
        except (RuntimeError, ScenarioError):
            continue  # A path the loop cannot follow: not a scene to keep.
        q = free.logs["q"]
        if (
            free.metrics["peak_position_error"] > MAX_FREE_ERROR
            or limit_fraction(arm_plant, q) > max_fraction
        ):
            continue
        return _FreeMotion(
            q0, direction, free.logs["time"], geometry.world_segments(arm_plant, q)
        )
    raise RuntimeError(
        f"random_scene: no start pose passed in {max_attempts} draws "
        f"(reach, self-contact, free-motion tracking and joint limits)"
    )


def _place_sphere(rng, geometry, motion, link, radius_range, depth_range, window):
    """A sphere centre and radius first touched by ``link`` alone, or None."""
    shapes = np.flatnonzero(geometry.slot == link)
    time = motion.time
    segments = motion.segments
    in_window = np.flatnonzero((time >= window[0]) & (time <= window[1]))
    if in_window.size == 0:
        return None
    k = int(rng.choice(in_window))
    shape = int(rng.choice(shapes))
    a, b = segments[k, shape]
    radius = rng.uniform(*radius_range)
    depth = rng.uniform(*depth_range)
    n = rng.normal(size=3)
    if np.linalg.norm(b - a) > 1e-9:
        axis = (b - a) / np.linalg.norm(b - a)
        # Beside the axis, or beyond an end on the capsule's cap.
        u = rng.uniform(-0.15, 1.15)
        if 0.0 <= u <= 1.0:
            n -= axis * (n @ axis)
        else:
            n += axis * (1.0 if u > 1.0 else -1.0) * abs(n @ axis)
        point = a + np.clip(u, 0.0, 1.0) * (b - a)
    else:
        point = a
    n /= np.linalg.norm(n)
    centre = point + n * (geometry.radius[shape] + radius - depth)
    gap = segment_distance(centre, segments[:, :, 0], segments[:, :, 1])
    gap = gap - geometry.radius - radius  # (T, shapes)
    if np.min(gap[0]) < MIN_START_GAP:
        return None
    touching = gap < 0.0
    first = np.flatnonzero(np.any(touching, axis=1))
    if first.size == 0 or time[first[0]] < window[0]:
        return None
    hit = touching[first[0]]
    if not np.any(hit[shapes]) or np.any(hit[geometry.slot != link]):
        return None
    return centre, radius


def _check_links(links, argument: str) -> None:
    for link in links:
        if isinstance(link, bool) or link not in SPHERE_LINKS:
            raise ValueError(
                f"random_scene: {argument} must be None or one of "
                f"{', '.join(map(str, SPHERE_LINKS))}, got {link!r}"
            )


def _check_ranges(radius_range, depth_range, time_window) -> None:
    for name, value in (
        ("radius_range", radius_range),
        ("depth_range", depth_range),
        ("time_window", time_window),
    ):
        if len(value) != 2 or not 0.0 < value[0] <= value[1]:
            raise ValueError(
                f"random_scene: {name} must be (low, high) with 0 < low <= high, "
                f"got {value!r}"
            )


def _as_base(base) -> Scenario:
    if base is None:
        return load_scenario("no_relaxation")
    if isinstance(base, str):
        return load_scenario(base)
    return base


def _sphere_scene(base, motion, centre, radius, link) -> Scenario:
    scene = scene_scenario(base, motion.q0, motion.direction, centre)
    obstacle = dc.replace(scene.obstacle, radius=float(radius))
    return dc.replace(
        scene, obstacle=obstacle, description=f"random scene, sphere for link {link}"
    )


def random_scene(
    rng: np.random.Generator,
    base: Scenario | str | None = None,
    *,
    sphere_link: int | None = None,
    radius_range: tuple[float, float] = RADIUS_RANGE,
    depth_range: tuple[float, float] = DEPTH_RANGE,
    time_window: tuple[float, float] = TIME_WINDOW,
    max_limit_fraction: float = 1.0,
    max_attempts: int = 1000,
) -> Scenario:
    """A seeded random scene: start pose, line and (optionally) sphere.

    Args:
        rng: the numpy Generator every draw comes from.
        base: the scenario to start from (its robot, trajectory timing,
            observer, controller, supervisor, simulator and sphere contact
            properties are kept): a Scenario, a shipped scenario's name or
            path, or None for ``no_relaxation``.
        sphere_link: the link (2..7) that first touches the sphere, or None
            for no sphere.
        radius_range: (low, high) of the sphere's radius (m).
        depth_range: (low, high) of how deep the free-moving link would
            sink into the sphere at the drawn instant (m).
        time_window: (low, high) of the instant of the free motion at which
            the sphere is placed, and of the first touch (s).
        max_limit_fraction: the largest fraction of a joint's position
            limit its free motion may reach.
        max_attempts: draws of start poses (most fail the reach and
            self-contact checks, which cost no simulation), and of spheres
            per start pose, before giving up.

    Returns:
        The scenario; its ``description`` records the drawn scene.

    Raises:
        ValueError: ``sphere_link`` is not None or one of 2..7, or a range
            is not (low, high) with 0 < low <= high.
        RuntimeError: no scene found within ``max_attempts`` draws.
    """
    if sphere_link is not None:
        _check_links([sphere_link], "sphere_link")
    _check_ranges(radius_range, depth_range, time_window)
    base = _as_base(base)
    _, geometry = _geometry(base)
    for _ in range(10):
        motion = _free_motion(rng, base, max_attempts, max_limit_fraction)
        if sphere_link is None:
            scene = scene_scenario(base, motion.q0, motion.direction)
            return dc.replace(scene, description="random scene, no sphere")
        for _ in range(max_attempts):
            placed = _place_sphere(
                rng,
                geometry,
                motion,
                sphere_link,
                radius_range,
                depth_range,
                time_window,
            )
            if placed is not None:
                return _sphere_scene(base, motion, *placed, sphere_link)
    raise RuntimeError(
        f"random_scene: no sphere first touched by link {sphere_link} alone "
        f"on 10 start poses"
    )


def random_scenes(
    rng: np.random.Generator,
    base: Scenario | str | None = None,
    *,
    sphere_links=SPHERE_LINKS,
    radius_range: tuple[float, float] = RADIUS_RANGE,
    depth_range: tuple[float, float] = DEPTH_RANGE,
    time_window: tuple[float, float] = TIME_WINDOW,
    max_limit_fraction: float = 1.0,
    max_attempts: int = 1000,
) -> list[Scenario]:
    """Scenes sharing one random start pose and line, a sphere for each link.

    As :func:`random_scene`, with one free motion for all the spheres (it
    costs most of a scene): for each link of ``sphere_links`` in turn, a
    sphere first touched by that link alone, drawn as there. A link for
    which no sphere is found in ``max_attempts`` draws is left out; if
    none is found for any link, another start pose is drawn (10 at most).

    Returns:
        The scenes, in the order of ``sphere_links`` (those left out
        skipped); each ``description`` names its link.

    Raises:
        ValueError: a link not in 2..7, or a bad range.
        RuntimeError: no sphere found on 10 start poses.
    """
    sphere_links = list(sphere_links)
    _check_links(sphere_links, "sphere_links")
    _check_ranges(radius_range, depth_range, time_window)
    base = _as_base(base)
    _, geometry = _geometry(base)
    for _ in range(10):
        motion = _free_motion(rng, base, max_attempts, max_limit_fraction)
        scenes = []
        for link in sphere_links:
            for _ in range(max_attempts):
                placed = _place_sphere(
                    rng, geometry, motion, link, radius_range, depth_range, time_window
                )
                if placed is not None:
                    scenes.append(_sphere_scene(base, motion, *placed, link))
                    break
        if scenes:
            return scenes
    raise RuntimeError(
        f"random_scenes: no sphere first touched by one of links "
        f"{sphere_links} alone on 10 start poses"
    )


__all__ = ["SPHERE_LINKS", "random_scene", "random_scenes"]
