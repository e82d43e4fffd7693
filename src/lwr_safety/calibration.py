"""Force-penetration curve of the elastic sphere, measured on the arm's links.

The paper's obstacle is a radially elastic sphere of uniform stiffness
1e4 N/m, 8 cm in diameter. This module measures what the simulated sphere
does: it presses one arm link's collision geometry (by default the capsule of
``lwr_link_4``, the elbow region that strikes the sphere in the paper) into
the sphere by a prescribed penetration depth, with the arm at rest (zero
velocity, so no dissipation), and reads the contact force from the plant's
own contact results output port (hydroelastic and point-pair results both).

The scene is built with :func:`lwr_safety.plant.add_scene_plant`, the very
code the simulations use, so the curve is the simulated sphere's curve.

Placement: for a capsule (or cylinder) of radius R_c, a point A on its axis
and a unit direction n normal to the axis (or pointing out of a capsule's
end cap), the sphere of radius R_s is centred at
``p_WS = p_WA + n (R_s + R_c - d)``, which gives a penetration depth d; the
plant's signed-distance query confirms it (to 1e-9 m) before the force is
read, and no other arm geometry may touch the sphere.

Run ``python -m lwr_safety.calibration`` to print the calibration tables of
``models/README.md``.
"""

from __future__ import annotations

import dataclasses as dc
import datetime
import functools

import numpy as np
from pydrake.geometry import Capsule, Cylinder, Sphere
from pydrake.systems.framework import DiagramBuilder

from lwr_safety.plant import add_scene_plant
from lwr_safety.scenario import ObstacleConfig, Scenario
from lwr_safety.systems.contact_monitor import body_contact_forces

PAPER_STIFFNESS = 1.0e4
"""The paper's sphere stiffness (N/m)."""

PAPER_FORCE_RANGE = (10.0, 60.0)
"""The force range (N) over which the secant stiffness is held to the 1e4 N/m band."""

_DEPTH_TOLERANCE = 1e-9  # m, placement check against the signed distance.


@dc.dataclass
class ContactMeasurement:
    """One quasi-static contact between an arm link and the sphere.

    Attributes:
        depth: the requested penetration depth (m).
        signed_distance: the plant's signed distance between the link's
            collision geometry and the sphere (m), -depth when placed right.
        f_arm_W: total contact force on the arm, expressed in world (N).
        normal_W: unit vector from the link's surface into the sphere
            centre, the direction of the placement.
        num_hydroelastic: hydroelastic contacts in the contact results.
        num_point: point-pair contacts in the contact results.
        p_WS: the sphere centre (m).
    """

    depth: float
    signed_distance: float
    f_arm_W: np.ndarray
    normal_W: np.ndarray
    num_hydroelastic: int
    num_point: int
    p_WS: np.ndarray

    @property
    def force(self) -> float:
        """Magnitude of the contact force on the arm (N)."""
        return float(np.linalg.norm(self.f_arm_W))


class _Scene:
    """A scene (arm + sphere at p_WS) at rest in configuration q."""

    def __init__(self, obstacle: ObstacleConfig, q: np.ndarray, enabled: bool):
        scenario = Scenario()
        scenario.obstacle = dc.replace(obstacle, enabled=enabled)
        builder = DiagramBuilder()
        self.plant, self.scene_graph, self.instance = add_scene_plant(builder, scenario)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.plant.SetPositions(self.plant_context, self.instance, q)
        self.plant.SetVelocities(self.plant_context, self.instance, np.zeros(len(q)))

    def query(self):
        return self.plant.get_geometry_query_input_port().Eval(self.plant_context)

    def link_geometry(self, link: str):
        body = self.plant.GetBodyByName(link, self.instance)
        (geometry_id,) = self.plant.GetCollisionGeometriesForBody(body)
        return geometry_id

    def sphere_geometry(self):
        (geometry_id,) = self.plant.GetCollisionGeometriesForBody(
            self.plant.world_body()
        )
        return geometry_id


def _surface_anchor(scene: _Scene, link: str, direction_W, axial_offset: float):
    """(p_WA, n_W, R_c): a point A, the outward normal n and the offset R_c.

    The link's surface point is p_WA + R_c n_W.
    """
    geometry_id = scene.link_geometry(link)
    inspector = scene.query().inspector()
    shape = inspector.GetShape(geometry_id)
    X_WG = scene.query().GetPoseInWorld(geometry_id)
    direction_W = np.asarray(direction_W, dtype=float)
    if isinstance(shape, Sphere):
        return (
            X_WG.translation(),
            direction_W / np.linalg.norm(direction_W),
            shape.radius(),
        )
    if not isinstance(shape, Capsule | Cylinder):
        raise ValueError(f"{link}: unsupported collision shape {type(shape).__name__}")
    half = shape.length() / 2
    z_W = X_WG.rotation().col(2)
    p_WA = X_WG.multiply(np.array([0.0, 0.0, axial_offset]))
    on_cap = isinstance(shape, Capsule) and abs(axial_offset) >= half
    if abs(axial_offset) > half and not on_cap:
        raise ValueError(
            f"axial_offset {axial_offset} is beyond the cylinder (half {half})"
        )
    if on_cap:
        # The end cap is a sphere about the axis end: any outward direction.
        p_WA = X_WG.multiply(np.array([0.0, 0.0, np.sign(axial_offset) * half]))
        if np.sign(axial_offset) * (direction_W @ z_W) < 0:
            raise ValueError("direction_W must point out of the end cap")
        n_W = direction_W
    else:
        n_W = direction_W - (direction_W @ z_W) * z_W
    norm = np.linalg.norm(n_W)
    if norm < 1e-6:
        raise ValueError("direction_W is parallel to the link's axis")
    return p_WA, n_W / norm, shape.radius()


@functools.lru_cache(maxsize=32)
def _anchor(link, q, direction_W, axial_offset):
    # The arm alone: the anchor does not depend on the sphere.
    probe = _Scene(ObstacleConfig(), np.array(q), enabled=False)
    return _surface_anchor(probe, link, direction_W, axial_offset)


def measure_contact(
    obstacle: ObstacleConfig,
    depth: float,
    link: str = "lwr_link_4",
    q=None,
    direction_W=(1.0, 0.0, 0.0),
    axial_offset: float = 0.0,
) -> ContactMeasurement:
    """Presses ``link`` into the sphere by ``depth`` at rest; reads the force.

    Args:
        obstacle: the sphere's configuration (its ``position`` is ignored:
            the sphere is placed to give ``depth``).
        depth: penetration depth (m), >= 0.
        link: the arm link whose collision geometry touches the sphere.
        q: arm configuration (rad), 7 values; None = all zero (arm upright).
        direction_W: the direction from the link into the sphere; for a
            capsule's cylindrical part its component along the axis is
            removed.
        axial_offset: where along the capsule or cylinder axis (m, from the
            shape's centre) the contact is; at or beyond half the length of a
            capsule the contact is on its end cap.

    Raises:
        RuntimeError: the signed distance is not -depth, or another arm
            geometry touches the sphere.
    """
    q = np.zeros(7) if q is None else np.asarray(q, dtype=float)
    p_WA, n_W, radius = _anchor(link, tuple(q), tuple(direction_W), float(axial_offset))
    p_WS = p_WA + n_W * (obstacle.radius + radius - depth)
    scene = _Scene(
        dc.replace(obstacle, position=[float(x) for x in p_WS]), q, enabled=True
    )
    query = scene.query()
    link_id = scene.link_geometry(link)
    sphere_id = scene.sphere_geometry()
    signed_distance = query.ComputeSignedDistancePairClosestPoints(
        sphere_id, link_id
    ).distance
    if abs(signed_distance + depth) > _DEPTH_TOLERANCE:
        raise RuntimeError(
            f"placement failed: signed distance {signed_distance} for depth {depth}"
        )
    for pair in query.ComputePointPairPenetration():
        if {pair.id_A, pair.id_B} != {sphere_id, link_id}:
            names = [query.inspector().GetName(i) for i in (pair.id_A, pair.id_B)]
            raise RuntimeError(f"another geometry touches the sphere: {names}")
    results = scene.plant.get_contact_results_output_port().Eval(scene.plant_context)
    contacts = body_contact_forces(
        results,
        scene.plant,
        query.inspector(),
        set(scene.plant.GetBodyIndices(scene.instance)),
    )
    f_arm_W = np.zeros(3)
    for contact in contacts:
        f_arm_W += contact.f_W
    return ContactMeasurement(
        depth=float(depth),
        signed_distance=float(signed_distance),
        f_arm_W=f_arm_W,
        normal_W=n_W,
        num_hydroelastic=results.num_hydroelastic_contacts(),
        num_point=results.num_point_pair_contacts(),
        p_WS=p_WS,
    )


def sphere_force_curve(
    obstacle_config: ObstacleConfig,
    depths,
    link: str = "lwr_link_4",
    q=None,
    direction_W=(1.0, 0.0, 0.0),
    axial_offset: float = 0.0,
) -> np.ndarray:
    """Contact force magnitudes (N) at each penetration depth (m).

    See :func:`measure_contact` for the arguments; the sphere is pressed
    quasi-statically (zero velocity) and the force is the plant's own.
    """
    return np.array(
        [
            measure_contact(
                obstacle_config, d, link, q, direction_W, axial_offset
            ).force
            for d in depths
        ]
    )


def secant_stiffness(depths, forces) -> np.ndarray:
    """Secant stiffness F / d (N/m) of a force-penetration curve."""
    depths = np.asarray(depths, dtype=float)
    forces = np.asarray(forces, dtype=float)
    if np.any(depths <= 0):
        raise ValueError("the secant stiffness needs positive depths")
    return forces / depths


def stiffness_band(
    depths, forces, force_range=PAPER_FORCE_RANGE, target=PAPER_STIFFNESS
):
    """(min, max) relative deviation of F/d from ``target`` over ``force_range``.

    The curve is interpolated (log-log, monotone force) at 200 forces spread
    evenly over ``force_range``, which must lie inside the measured forces.
    """
    depths = np.asarray(depths, dtype=float)
    forces = np.asarray(forces, dtype=float)
    if np.any(np.diff(forces) <= 0):
        raise ValueError("the force must grow with depth")
    low, high = force_range
    if low < forces[0] * (1 - 1e-9) or high > forces[-1] * (1 + 1e-9):
        raise ValueError(
            f"force range {force_range} N not inside the measured {forces[0]:.3g}.."
            f"{forces[-1]:.3g} N"
        )
    f = np.linspace(low, high, 200)
    d = np.exp(np.interp(np.log(f), np.log(forces), np.log(depths)))
    k = f / d
    return float(k.min() / target - 1.0), float(k.max() / target - 1.0)


def best_fit_modulus(
    depths, forces, modulus, force_range=PAPER_FORCE_RANGE, target=PAPER_STIFFNESS
):
    """The hydroelastic modulus that keeps F/d closest to ``target``.

    A rigid link against a compliant hydroelastic sphere gives a force
    exactly proportional to the modulus E (the contact surface is the rigid
    surface; the pressure is E times the sphere's extent field), so a curve
    measured at one modulus gives the curve at any other by scaling. The
    best fit minimises the worst relative deviation of F/d over
    ``force_range``.

    Args:
        depths: penetration depths (m) of the measured curve, increasing.
        forces: the measured forces (N) at ``modulus``.
        modulus: the modulus the curve was measured at (Pa).
        force_range: (low, high) forces (N) over which F/d is judged.
        target: the stiffness (N/m) to approach.

    Returns:
        (best modulus (Pa), (min, max) relative deviation there).
    """
    depths = np.asarray(depths, dtype=float)
    forces = np.asarray(forces, dtype=float)
    low, high = force_range
    scales = np.geomspace(low / forces[0], high / forces[-1], 4001)
    if scales[0] < scales[-1]:
        raise ValueError("the measured force range is too narrow to fit")
    best = None
    for s in scales:
        band = stiffness_band(depths, s * forces, force_range, target)
        worst = max(-band[0], band[1])
        if best is None or worst < best[0]:
            best = (worst, s, band)
    _, s, band = best
    return float(s * modulus), band


def cylinder_law_force(
    depth: float, modulus: float, sphere_radius: float, cylinder_radius: float
):
    """Continuum force (N) of Drake's compliant sphere on a rigid cylinder.

    Drake's sphere pressure field is p = E (1 - r / R) (r from the centre);
    on a rigid surface the contact surface is the rigid surface inside the
    sphere. For an infinite cylinder of radius R_c whose axis lies at
    D = R + R_c - d from the sphere centre, the normal force is
    F = E R_c * integral cos(theta) [Z - rho^2 / (2 R) ln((R + Z)/(R - Z))]
    d theta, with rho^2 = R_c^2 + D^2 - 2 R_c D cos(theta) the squared
    distance of the surface line at theta from the centre (z excluded) and
    Z = sqrt(R^2 - rho^2) the half-length of that line inside the sphere (the
    z integral done in closed form). For small d this tends to
    pi E d^2 sqrt(R_c / (R + R_c)).
    """
    R, Rc = sphere_radius, cylinder_radius
    D = R + Rc - depth
    # |theta| < theta_max where rho = R.
    cos_max = (Rc**2 + D**2 - R**2) / (2 * Rc * D)
    theta_max = np.arccos(np.clip(cos_max, -1.0, 1.0))
    theta = np.linspace(-theta_max, theta_max, 20001)
    rho2 = Rc**2 + D**2 - 2 * Rc * D * np.cos(theta)
    Z = np.sqrt(np.clip(R**2 - rho2, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        line = Z - rho2 / (2 * R) * np.log((R + Z) / np.maximum(R - Z, 1e-300))
    line = np.where(Z > 0, line, 0.0)
    # Force along the line of centres: the inward normal of the cylinder
    # surface at theta has component cos(theta) along it.
    return float(modulus * Rc * np.trapezoid(np.cos(theta) * line, theta))


CALIBRATION_DEPTHS = np.array([0.5, 1, 1.5, 2, 2.5, 3, 4, 5, 6, 7, 8, 10]) * 1e-3
"""Depths (m) of the tables in models/README.md; they span 10-60 N."""


def _print_table(depths, forces, law=None):
    k = secant_stiffness(depths, forces)
    head = "| depth (mm) | force (N) | F/d (N/m) |"
    rule = "|---:|---:|---:|"
    if law is not None:
        head += " continuum law (N) |"
        rule += "---:|"
    print(head)
    print(rule)
    for i, d in enumerate(depths):
        row = f"| {1e3 * d:.1f} | {forces[i]:.2f} | {k[i]:.0f} |"
        if law is not None:
            row += f" {law[i]:.2f} |"
        print(row)


def _print_band(depths, forces):
    low, high = stiffness_band(depths, forces)
    print(f"\nF/d over 10-60 N: {100 * low:+.2f} % .. {100 * high:+.2f} % of 1e4 N/m\n")


def main():
    """Prints the calibration tables of models/README.md."""
    from importlib.metadata import version

    depths = CALIBRATION_DEPTHS
    default = ObstacleConfig()
    print(f"Sphere calibration, {datetime.date.today()}, Drake {version('drake')}.")
    print("Link: lwr_link_4 capsule (radius 0.07 m), middle of its cylinder, q = 0,")
    print("sphere (radius 0.04 m) pressed along world +x, at rest.\n")
    hydro = dc.replace(default, contact_model="hydroelastic")
    E, hint = hydro.hydroelastic_modulus, hydro.mesh_resolution_hint
    print(f"## Hydroelastic, E = {E:.4g} Pa, mesh_resolution_hint = {hint} m\n")
    forces = sphere_force_curve(hydro, depths)
    law = np.array([cylinder_law_force(d, E, hydro.radius, 0.07) for d in depths])
    _print_table(depths, forces, law)
    _print_band(depths, forces)
    fit, band = best_fit_modulus(depths, forces, E)
    print(
        f"Best-fit modulus at this hint: {fit:.4g} Pa, F/d over 10-60 N "
        f"{100 * band[0]:+.1f} % .. {100 * band[1]:+.1f} %."
    )
    fit, band = best_fit_modulus(depths, law, E)
    print(
        f"Continuum law (exact shapes): best fit {fit:.4g} Pa, "
        f"{100 * band[0]:+.1f} % .. {100 * band[1]:+.1f} %; any F ~ d^2 law: "
        f"+-{100 * (6**0.5 - 1) / (6**0.5 + 1):.1f} %.\n"
    )
    print("## Mesh convergence at d = 2 mm and 4 mm\n")
    print("| mesh_resolution_hint (m) | F(2 mm) (N) | F(4 mm) (N) |")
    print("|---:|---:|---:|")
    for h in (0.02, 0.01, 0.005, 0.0025):
        f2, f4 = sphere_force_curve(
            dc.replace(hydro, mesh_resolution_hint=h), [2e-3, 4e-3]
        )
        print(f"| {h} | {f2:.2f} | {f4:.2f} |")
    law2, law4 = (cylinder_law_force(d, E, hydro.radius, 0.07) for d in (2e-3, 4e-3))
    print(f"| continuum law | {law2:.2f} | {law4:.2f} |\n")
    print("## Hydroelastic, end cap of the capsule (elbow end, direction (1, 0, -1))\n")
    cap = sphere_force_curve(
        hydro, depths, direction_W=(1.0, 0.0, -1.0), axial_offset=-0.2088 / 2
    )
    _print_table(depths, cap)
    _print_band(depths, cap)
    point = dc.replace(default, contact_model="point")
    print(
        f"## Point contact, point_stiffness = {point.point_stiffness:.4g} N/m "
        "(in series with the arm's 1e8 N/m)\n"
    )
    forces = sphere_force_curve(point, depths)
    _print_table(depths, forces)
    _print_band(depths, forces)


if __name__ == "__main__":
    main()
