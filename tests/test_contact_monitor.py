"""The contact monitor on a tiny arm pressed into spheres of known stiffness.

The arm: a base welded to the world, link_a on a prismatic joint along x,
link_b on a revolute joint about z (through link_a's origin). Contact
properties without dissipation or friction make the force elastic: a point
pair pushes with k d along the line of centres (k the series combination
of the two stiffnesses, d the penetration); a rigid face pressed by d into
Drake's compliant sphere (pressure E (1 - r / R)) gets the disc integral
F = pi E d^2 (3 R - 2 d) / (3 R). The plant's generalized contact forces
are an independent check of the sign: the prismatic joint's is the x
component of the total force on the arm.
"""

import numpy as np
import pytest
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    ContactModel,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from lwr_safety.systems.contact_monitor import ContactMonitor, body_contact_forces

pytestmark = pytest.mark.unit

K_SPHERE = 1.0e4  # N/m, the obstacle's point stiffness
K_LINK = 1.0e8  # N/m, the links'
K = K_SPHERE * K_LINK / (K_SPHERE + K_LINK)  # in series, as Drake combines them
R = 0.04  # m, the obstacle sphere's radius
R_LINK = 0.03  # m, a link sphere's radius
E = 1.0e5  # Pa, the compliant sphere's hydroelastic modulus
NAMES = ["base", "link_a", "link_b"]


def _add_arm(plant):
    arm = plant.AddModelInstance("arm")
    inertia = SpatialInertia.SolidSphereWithMass(1.0, 0.05)
    base, link_a, link_b = (plant.AddRigidBody(n, arm, inertia) for n in NAMES)
    plant.WeldFrames(plant.world_frame(), base.body_frame())
    plant.AddJoint(
        PrismaticJoint("slide", base.body_frame(), link_a.body_frame(), [1, 0, 0])
    )
    plant.AddJoint(
        RevoluteJoint("turn", link_a.body_frame(), link_b.body_frame(), [0, 0, 1])
    )
    return arm


def _properties(stiffness):
    properties = ProximityProperties()
    AddContactMaterial(
        dissipation=0.0,
        point_stiffness=stiffness,
        friction=CoulombFriction(0.0, 0.0),
        properties=properties,
    )
    return properties


class _Scene:
    """The arm, its geometries and the obstacles, with a monitor wired in.

    ``geometries`` holds (body name or None for the world, p_BG, shape,
    properties), registered in that order (which decides the pairs' A and
    B, or M and N).
    """

    def __init__(self, geometries, contact_model):
        builder = DiagramBuilder()
        self.plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self.plant.set_contact_model(contact_model)
        self.arm = _add_arm(self.plant)
        for name, p_BG, shape, properties in geometries:
            body = (
                self.plant.world_body()
                if name is None
                else self.plant.GetBodyByName(name)
            )
            self.plant.RegisterCollisionGeometry(
                body, RigidTransform(p_BG), shape, f"{name}_{p_BG}", properties
            )
        self.plant.Finalize()
        arm_plant = MultibodyPlant(0.0)
        _add_arm(arm_plant)
        arm_plant.Finalize()
        self.inspector = scene_graph.model_inspector()
        self.monitor = builder.AddSystem(
            ContactMonitor(self.plant, self.inspector, arm_plant)
        )
        builder.Connect(
            self.plant.get_contact_results_output_port(),
            self.monitor.get_contact_results_input_port(),
        )
        builder.Connect(
            self.plant.get_state_output_port(self.arm),
            self.monitor.get_state_input_port(),
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.monitor_context = self.monitor.GetMyContextFromRoot(self.context)

    def set_velocities(self, v):
        self.plant.SetVelocities(self.plant_context, self.arm, np.asarray(v))

    def output(self, name):
        return self.monitor.GetOutputPort(name).Eval(self.monitor_context)

    def results(self):
        return self.plant.get_contact_results_output_port().Eval(self.plant_context)

    def generalized_contact_forces(self):
        port = self.plant.get_generalized_contact_forces_output_port(self.arm)
        return port.Eval(self.plant_context)


def _point_scene(obstacle_first, depth=0.002, y=0.1):
    """link_b's sphere at (0.3, y, 0); the obstacle beyond it along +x."""
    link = ("link_b", [0.3, y, 0.0], Sphere(R_LINK), _properties(K_LINK))
    p_WS = [0.3 + R_LINK + R - depth, y, 0.0]
    obstacle = (None, p_WS, Sphere(R), _properties(K_SPHERE))
    geometries = [obstacle, link] if obstacle_first else [link, obstacle]
    return _Scene(geometries, ContactModel.kPoint)


@pytest.mark.parametrize("obstacle_first", [True, False])
def test_point_pair_force_on_the_arm_whichever_body_is_b(obstacle_first):
    depth = 0.002
    scene = _point_scene(obstacle_first, depth)
    (info,) = [scene.results().point_pair_contact_info(0)]
    link_b = scene.plant.GetBodyByName("link_b").index()
    # The registration order puts the arm on the side this case tests.
    assert (info.bodyA_index() == link_b) == (not obstacle_first)
    f_W = scene.output("contact_force_vector")
    # Pushed back along -x by k d.
    np.testing.assert_allclose(f_W, [-K * depth, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    assert scene.output("contact_force")[0] == pytest.approx(K * depth, rel=1e-12)
    # The plant's own generalized force on the prismatic joint (along x).
    tau = scene.generalized_contact_forces()
    assert f_W[0] == pytest.approx(tau[0], rel=1e-12)
    # The force acts at the contact point: its moment about link_b's joint.
    p_WC = scene.output("contact_point")
    assert p_WC[1:] == pytest.approx([0.1, 0.0], abs=1e-12)
    assert 0.3 + R_LINK - depth <= p_WC[0] <= 0.3 + R_LINK
    assert np.cross(p_WC, f_W)[2] == pytest.approx(tau[1], rel=1e-12)


def test_per_link_slots_and_the_total():
    # link_a pushed along -x by d_a, link_b along -y by d_b (the main contact).
    d_a, d_b = 0.001, 0.003
    geometries = [
        ("link_a", [0.0, 0.0, 0.5], Sphere(R_LINK), _properties(K_LINK)),
        (None, [R_LINK + R - d_a, 0.0, 0.5], Sphere(R), _properties(K_SPHERE)),
        ("link_b", [0.3, 0.0, 0.0], Sphere(R_LINK), _properties(K_LINK)),
        (None, [0.3, R_LINK + R - d_b, 0.0], Sphere(R), _properties(K_SPHERE)),
    ]
    scene = _Scene(geometries, ContactModel.kPoint)
    assert scene.monitor.body_names == NAMES
    np.testing.assert_allclose(
        scene.output("contact_force_links"), [0.0, K * d_a, K * d_b], rtol=1e-12
    )
    np.testing.assert_allclose(
        scene.output("contact_force_vector"),
        [-K * d_a, -K * d_b, 0.0],
        rtol=1e-12,
        atol=1e-12,
    )
    assert scene.output("contact_force")[0] == pytest.approx(
        K * np.hypot(d_a, d_b), rel=1e-12
    )
    # The contact point is the main contact's, on link_b's line of centres.
    p_WC = scene.output("contact_point")
    assert p_WC[[0, 2]] == pytest.approx([0.3, 0.0], abs=1e-12)
    assert R_LINK - d_b <= p_WC[1] <= R_LINK


@pytest.mark.parametrize("obstacle_first", [True, False])
def test_approach_speed_of_the_arm_point_at_the_contact(obstacle_first):
    # v_WC = v_slide x + omega z x p_WC (link_b's joint at the origin, q = 0);
    # the force on the arm is along -x, so moving into the obstacle is +x.
    y = 0.1
    scene = _point_scene(obstacle_first, y=y)
    v_slide, omega = 0.2, 1.5
    scene.set_velocities([v_slide, omega])
    (info,) = [scene.results().point_pair_contact_info(0)]
    p_WC = np.asarray(info.contact_point())
    v_WC = np.array([v_slide, 0.0, 0.0]) + np.cross([0.0, 0.0, omega], p_WC)
    approach = scene.output("contact_approach_speed")[0]
    assert approach == pytest.approx(v_slide - omega * y, rel=1e-12)
    assert scene.output("contact_speed")[0] == pytest.approx(
        np.linalg.norm(v_WC), rel=1e-12
    )
    # Moving away: the approach speed changes sign.
    scene.set_velocities([-v_slide, -omega])
    assert scene.output("contact_approach_speed")[0] == pytest.approx(-approach)


@pytest.mark.parametrize("obstacle_first", [True, False])
def test_hydroelastic_patch_force_on_the_arm(obstacle_first):
    # link_a's rigid box, face at x = 0.3, into the compliant sphere by d.
    depth, half = 0.004, 0.05
    box = _properties(K_LINK)
    AddRigidHydroelasticProperties(box)
    sphere = _properties(K_SPHERE)
    AddCompliantHydroelasticProperties(0.0025, E, sphere)
    link = ("link_a", [0.3 - half, 0.0, 0.0], Box(2 * half, 2 * half, 2 * half), box)
    obstacle = (None, [0.3 + R - depth, 0.0, 0.0], Sphere(R), sphere)
    geometries = [obstacle, link] if obstacle_first else [link, obstacle]
    scene = _Scene(geometries, ContactModel.kHydroelastic)
    results = scene.results()
    assert results.num_point_pair_contacts() == 0
    surface = results.hydroelastic_contact_info(0).contact_surface()
    link_a = scene.plant.GetBodyByName("link_a")
    (box_id,) = scene.plant.GetCollisionGeometriesForBody(link_a)
    # The registration order puts the arm on the side this case tests.
    assert (surface.id_M() == box_id) == (not obstacle_first)
    f_W = scene.output("contact_force_vector")
    F = np.pi * E * depth**2 * (3 * R - 2 * depth) / (3 * R)
    assert f_W[0] == pytest.approx(-F, rel=0.02)  # the mesh's resolution
    assert f_W[1:] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert f_W[0] == pytest.approx(scene.generalized_contact_forces()[0], rel=1e-12)
    np.testing.assert_allclose(
        scene.output("contact_force_links"), [0.0, -f_W[0], 0.0], rtol=1e-12
    )
    # The disc's centroid, on the face.
    assert scene.output("contact_point") == pytest.approx([0.3, 0.0, 0.0], abs=1e-9)


def test_body_contact_forces_are_opposite_on_the_two_sides():
    depth = 0.002
    scene = _point_scene(obstacle_first=True, depth=depth)
    results, plant = scene.results(), scene.plant
    (on_arm,) = body_contact_forces(
        results, plant, scene.inspector, {plant.GetBodyByName("link_b").index()}
    )
    (on_world,) = body_contact_forces(
        results, plant, scene.inspector, {plant.world_body().index()}
    )
    np.testing.assert_allclose(on_arm.f_W, [-K * depth, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(on_world.f_W, -on_arm.f_W)
    assert body_contact_forces(results, plant, scene.inspector, set()) == []


def test_no_contact_gives_zeros():
    scene = _point_scene(obstacle_first=True, depth=-0.01)  # 1 cm apart
    scene.set_velocities([0.2, 1.5])
    assert scene.results().num_point_pair_contacts() == 0
    for name in (
        "contact_force",
        "contact_force_links",
        "contact_speed",
        "contact_approach_speed",
        "contact_point",
        "contact_force_vector",
    ):
        assert not np.any(scene.output(name)), name


def test_the_deprecated_contact_port_keeps_its_layout():
    depth = 0.002
    scene = _point_scene(obstacle_first=True, depth=depth)
    with pytest.warns(DeprecationWarning, match="contact_force"):
        port = scene.monitor.get_contact_output_port()
    value = port.Eval(scene.monitor_context)
    # [force, links (3 here), speed, approach speed, p_WC, f_W].
    assert value.shape == (12,)
    assert value[0] == pytest.approx(K * depth, rel=1e-12)
    np.testing.assert_allclose(value[1:4], [0.0, 0.0, K * depth], rtol=1e-12)
    assert value[4:6] == pytest.approx([0.0, 0.0])  # at rest
    assert value[7:9] == pytest.approx([0.1, 0.0], abs=1e-12)
    np.testing.assert_allclose(value[9:], [-K * depth, 0, 0], rtol=1e-12, atol=1e-12)


def test_unknown_body_names_are_refused():
    scene = _point_scene(obstacle_first=True)
    arm_plant = MultibodyPlant(0.0)
    _add_arm(arm_plant)
    arm_plant.Finalize()
    with pytest.raises(ValueError, match="link_c"):
        ContactMonitor(scene.plant, scene.inspector, arm_plant, ["base", "link_c"])
