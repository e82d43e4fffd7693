"""The elastic sphere's force-penetration curve against the arm's link 4.

Forces come from the plant's own contact results (lwr_safety.calibration).
Ground truth: Drake's documented contact laws, derived here independently
of the measured numbers:

- point contact: f = k d with k = k_s k_a / (k_s + k_a), the sphere's and
  the arm's point stiffness in series (no dissipation at rest);
- hydroelastic, rigid link against a compliant sphere: pressure
  p = E (1 - r / R) on the rigid surface inside the sphere, so the force is
  exactly proportional to E and, for exact shapes, equals the continuum
  integral of ``cylinder_law_force`` (about pi E d^2 sqrt(R_c / (R + R_c))
  for small d). Drake's meshes are inscribed polyhedra, so the measured
  curve is that law shifted by a small depth offset.

The criterion (secant stiffness within 25 % of 1e4 N/m over
10-60 N) is met by the point contact model. A force growing like d^2 makes
F/d grow like sqrt(F): over 10-60 N it spans sqrt(6) = 2.45x, so no
modulus keeps it within 25 %; the best is (sqrt(6) - 1) / (sqrt(6) + 1) =
+-42 %, which the hydroelastic default is held to.
"""

import dataclasses as dc
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from lwr_safety.calibration import (
    best_fit_modulus,
    cylinder_law_force,
    measure_contact,
    secant_stiffness,
    sphere_force_curve,
    stiffness_band,
)
from lwr_safety.plant import arm_model_path
from lwr_safety.scenario import ObstacleConfig

pytestmark = pytest.mark.unit

LINK = "lwr_link_4"
# Depths (m) whose forces span 10-60 N for both models.
DEPTHS = np.array([0.8, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]) * 1e-3
D2_BAND = (np.sqrt(6.0) - 1.0) / (np.sqrt(6.0) + 1.0)  # best band of any F ~ d^2


def _link_capsule():
    """(radius, point stiffness) of the link's collision capsule, from the file."""
    root = ET.fromstring(arm_model_path().read_text())
    (link,) = [e for e in root.iter("link") if e.get("name") == LINK]
    capsule = link.find("collision/geometry/capsule")
    stiffness = link.find(
        "collision/{http://drake.mit.edu}proximity_properties/"
        "{http://drake.mit.edu}point_contact_stiffness"
    )
    return float(capsule.get("radius")), float(stiffness.get("value"))


@pytest.fixture(scope="module")
def point_curve():
    obstacle = ObstacleConfig(contact_model="point")
    return obstacle, sphere_force_curve(obstacle, DEPTHS, link=LINK)


@pytest.fixture(scope="module")
def hydro_curve():
    obstacle = ObstacleConfig(contact_model="hydroelastic")
    return obstacle, sphere_force_curve(obstacle, DEPTHS, link=LINK)


@pytest.mark.parametrize("contact_model", ["point", "hydroelastic"])
def test_placement_and_force_direction(contact_model):
    """The plant's signed distance is -d; the force on the arm is normal."""
    obstacle = ObstacleConfig(contact_model=contact_model)
    m = measure_contact(obstacle, 3e-3, link=LINK, direction_W=(1.0, 0.2, 0.0))
    assert m.signed_distance == pytest.approx(-3e-3, abs=1e-9)
    if contact_model == "point":
        assert (m.num_point, m.num_hydroelastic) == (1, 0)
    else:
        assert (m.num_point, m.num_hydroelastic) == (0, 1)
    # Frictionless and at rest: the force pushes the link away from the
    # sphere along the contact normal.
    np.testing.assert_allclose(m.f_arm_W, -m.force * m.normal_W, atol=1e-3 * m.force)


def test_point_contact_meets_paper_band(point_curve):
    """Point contact: F/d = the series stiffness, within 25 % of 1e4 N/m."""
    obstacle, forces = point_curve
    _, k_arm = _link_capsule()
    k_sphere = obstacle.point_stiffness
    k_series = k_sphere * k_arm / (k_sphere + k_arm)
    np.testing.assert_allclose(secant_stiffness(DEPTHS, forces), k_series, rtol=1e-6)
    low, high = stiffness_band(DEPTHS, forces)
    assert -0.25 <= low <= high <= 0.25, (low, high)


def test_hydroelastic_force_is_proportional_to_modulus():
    """A rigid link in a compliant sphere: F(2E) = 2 F(E) exactly."""
    obstacle = ObstacleConfig(contact_model="hydroelastic")
    doubled = dc.replace(
        obstacle, hydroelastic_modulus=2 * obstacle.hydroelastic_modulus
    )
    f1 = sphere_force_curve(obstacle, [2e-3, 5e-3], link=LINK)
    f2 = sphere_force_curve(doubled, [2e-3, 5e-3], link=LINK)
    np.testing.assert_allclose(f2, 2 * f1, rtol=1e-9)


def test_continuum_law_limits():
    """The continuum integral tends to pi E d^2 sqrt(R_c / (R + R_c))."""
    E, R, Rc = 1e6, 0.04, 0.07
    d = 1e-4
    small = np.pi * E * d**2 * np.sqrt(Rc / (R + Rc))
    assert cylinder_law_force(d, E, R, Rc) == pytest.approx(small, rel=3e-3)
    # Against a nearly flat surface: pi E d^2, the half-space result.
    assert cylinder_law_force(d, E, R, 1e3) == pytest.approx(np.pi * E * d**2, rel=3e-3)


def test_hydroelastic_is_the_continuum_law_shifted_by_mesh_sag(hydro_curve):
    """Measured F(d) = law(d - delta): delta > 0, small and constant.

    Both meshes are inscribed in their shapes: the arm's capsule (radius
    0.07 m, resolution hint 0.01 m) sags by up to R_c (1 - cos(h / 2 R_c))
    = 0.18 mm between vertices, the sphere's (hint 0.005 m) by about
    h^2 / (8 R) = 0.08 mm; together they lose at most about 0.26 mm of
    penetration.
    """
    obstacle, forces = hydro_curve
    Rc, _ = _link_capsule()
    grid = np.linspace(0.0, 0.012, 4801)
    law = np.array(
        [
            cylinder_law_force(d, obstacle.hydroelastic_modulus, obstacle.radius, Rc)
            for d in grid
        ]
    )
    delta = DEPTHS - np.interp(forces, law, grid)
    assert np.all(delta > 0), delta
    assert np.all(delta < 0.3e-3), delta
    assert np.ptp(delta[DEPTHS >= 1e-3]) < 0.05e-3, delta


def test_hydroelastic_default_is_the_best_fit(hydro_curve):
    """The default modulus centres F/d on 1e4 N/m over 10-60 N, with the
    band an F ~ d^2 law allows (+-42 %), a little wider for the mesh
    offset; the 25 % band is out of reach of the hydroelastic model."""
    obstacle, forces = hydro_curve
    low, high = stiffness_band(DEPTHS, forces)
    assert abs(low + high) < 0.02, (low, high)  # centred on 1e4 N/m
    worst = max(-low, high)
    assert D2_BAND - 0.02 < worst < D2_BAND + 0.05, (low, high)
    fit, _ = best_fit_modulus(DEPTHS, forces, obstacle.hydroelastic_modulus)
    assert fit == pytest.approx(obstacle.hydroelastic_modulus, rel=0.02)
    # Even exact shapes cannot meet 25 %: the law's best band.
    Rc, _ = _link_capsule()
    law = [cylinder_law_force(d, 1e6, obstacle.radius, Rc) for d in DEPTHS]
    _, band = best_fit_modulus(DEPTHS, law, 1e6)
    assert max(-band[0], band[1]) > 0.25


@pytest.mark.parametrize("depth, tolerance", [(2e-3, 0.06), (4e-3, 0.03)])
def test_mesh_convergence_at_default_hint(depth, tolerance):
    """Halving the default hint changes the force by less than the
    tolerance (about 13 N at 2 mm, 55 N at 4 mm), and by less than the
    previous halving did (converging)."""
    obstacle = ObstacleConfig(contact_model="hydroelastic")
    h = obstacle.mesh_resolution_hint
    coarse, default, fine = (
        sphere_force_curve(
            dc.replace(obstacle, mesh_resolution_hint=x), [depth], link=LINK
        )[0]
        for x in (2 * h, h, h / 2)
    )
    assert abs(fine - default) / fine < tolerance, (coarse, default, fine)
    assert abs(fine - default) < abs(default - coarse), (coarse, default, fine)
