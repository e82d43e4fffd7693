"""The LWR MultibodyPlant: the simulated scene and the controller's model.

Two plants are built from the same model file, ``models/lwr.urdf``:

- :func:`add_scene_plant` adds to a DiagramBuilder the continuous
  (``time_step = 0``) plant that is simulated: the arm, its base welded to the
  world, and the elastic sphere fixed in the world.
- :func:`make_arm_plant` builds the arm alone, with no SceneGraph and no
  obstacle: the model that the observer and the controller use. The robot
  does not know where the sphere is.

Both apply the scenario's reflected actuator inertias in the same way, so the
two models agree exactly.
"""

import dataclasses as dc
import re
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    ContactModel,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from lwr_safety.config_fields import PER_JOINT, field

NUM_JOINTS = 7
"""The LWR has 7 revolute joints."""

PAPER_EFFORT_LIMITS = [200.0, 200.0, 100.0, 100.0, 100.0, 40.0, 40.0]
"""The paper's maximum joint torques (Nm), Sect. VI."""

REFLECTED_INERTIA = [3.184, 3.281, 2.01, 1.92, 0.776, 0.391, 0.399]
"""The LWR's reflected actuator inertias, link side (kg m^2): Jubien,
Gautier and Janot (2014) for joints 3-7; joints 1 and 2 derived from their
grouped base parameters ZZ1R and ZZ2R and this model's links (the
derivation is in models/README.md)."""

CONTACT_MODELS = ("hydroelastic", "point")
"""The sphere's contact models (:attr:`ObstacleConfig.contact_model`)."""


@dc.dataclass
class RobotConfig:
    """The arm: initial state and model options."""

    # Initial joint positions (rad), 7 values. The default is the test-1
    # scene found by the seeded search lwr_safety.scene_search (the commands
    # are in the README): it fixes the line's start, its constant orientation
    # and the elbow's self-motion.
    q0: list[float] = field(
        [
            1.500648554575898,
            1.1280712652249842,
            -1.4398560737144588,
            -1.5747846265420082,
            -1.3546139722603545,
            -1.0919066159290782,
            0.254682054508624,
        ],
        length=PER_JOINT,
    )
    # Initial joint velocities (rad/s), 7 values.
    v0: list[float] = field([0.0] * NUM_JOINTS, length=PER_JOINT)
    # Reflected actuator (rotor) inertia on each joint, link side (kg m^2),
    # 7 values. Added to the diagonal of M(q) for both the simulated arm and
    # the controller's model, as the paper's M(q) includes them. The default
    # is the LWR's as identified by Jubien, Gautier and Janot (2014), joints
    # 1 and 2 derived from their grouped parameters (models/README.md).
    # Zero = the link-side rigid-body model alone.
    reflected_inertia: list[float] = field(
        REFLECTED_INERTIA, length=PER_JOINT, nonnegative=True
    )
    # Actuator torque limits (Nm), 7 values: the commanded torque is
    # saturated at these. The paper's maximum torques by default.
    effort_limits: list[float] = field(
        PAPER_EFFORT_LIMITS, length=PER_JOINT, positive=True
    )


@dc.dataclass
class ObstacleConfig:
    """The elastic sphere, fixed in the world and unknown to the controller."""

    # Whether the sphere is in the scene at all.
    enabled: bool = True
    # Centre of the sphere in the world frame, p_WS (m), 3 values. The default
    # is the test-1 scene of lwr_safety.scene_search: above the line, beside
    # the elbow's path (see the README).
    position: list[float] = field(
        [-0.23048602239543345, -0.30159053991351636, 0.5725655040332411], length=3
    )
    # Sphere radius (m). The paper: 8 cm diameter.
    radius: float = field(0.04, positive=True)
    # Contact model of the sphere: "point" (Drake's penalty point contact,
    # linear in penetration with `point_stiffness`: the paper's "uniform
    # stiffness") or "hydroelastic" (a compliant hydroelastic sphere against
    # the arm's rigid geometry; its force grows like d^2, so its secant
    # stiffness varies by +-44 % over 10-60 N: see models/README.md).
    contact_model: str = field("point", choices=CONTACT_MODELS)
    # Hydroelastic modulus of the compliant sphere (Pa); see models/README.md
    # for the calibration against the paper's 1e4 N/m.
    hydroelastic_modulus: float = field(1.6e6, positive=True)
    # Resolution hint of the sphere's pressure-field mesh (m).
    mesh_resolution_hint: float = field(0.005, positive=True)
    # Penalty stiffness of the point contact model (N/m); the paper's sphere.
    point_stiffness: float = field(1.0e4, positive=True)
    # Hunt-Crossley dissipation of the contact (s/m); 0 = purely elastic.
    hunt_crossley_dissipation: float = field(0.0, nonnegative=True)
    # Coulomb friction coefficient of the sphere (dimensionless); 0 = the
    # paper's radially elastic sphere, which pushes along its normal only.
    friction: float = field(0.0, nonnegative=True)


ARM_MODEL_NAME = "lwr"
BASE_LINK = "lwr_base_link"
END_EFFECTOR_LINK = "lwr_link_7"
LINK_NAMES = [f"lwr_link_{i}" for i in range(1, 8)]
SPHERE_BODY = "obstacle_sphere"


def models_dir() -> Path:
    """The folder holding ``lwr.urdf`` and ``package.xml``.

    In an installed package the models sit in ``lwr_safety/models``; in a
    source checkout (``src/lwr_safety``, an editable install) they sit in
    the checkout's top-level ``models/``.
    """
    here = Path(__file__).resolve().parent
    candidates = (here / "models", here.parents[1] / "models")
    for candidate in candidates:
        if (candidate / "lwr.urdf").is_file():
            return candidate
    raise FileNotFoundError(
        f"lwr.urdf not found in {' or '.join(map(str, candidates))}: the package "
        "was installed without its models"
    )


_HYDROELASTIC_TAGS = r"\s*<drake:(rigid_hydroelastic|mesh_resolution_hint)\b[^>]*/>"
"""The URDF's rigid hydroelastic properties (see :func:`add_arm`)."""


def arm_model_path() -> Path:
    """The path of the arm's URDF."""
    return models_dir() / "lwr.urdf"


def add_arm(
    plant: MultibodyPlant,
    robot: RobotConfig | None = None,
    model_text: str | None = None,
    *,
    hydroelastic: bool = True,
) -> ModelInstanceIndex:
    """Adds the LWR to ``plant`` (not finalized), its base welded to the world.

    Args:
        plant: a plant that is not finalized yet.
        robot: the scenario's robot options (reflected inertias); None for the
            model file as it is.
        model_text: the URDF text to parse instead of the model file (e.g.
            with the masses of :func:`lwr_safety.model_error.robot_model`).
        hydroelastic: False drops the capsules' rigid hydroelastic
            properties (their point-contact properties stay), so that a
            SceneGraph does not mesh them.

    Returns:
        The arm's model instance.
    """
    parser = Parser(plant)
    if model_text is None and hydroelastic:
        (instance,) = parser.AddModels(str(arm_model_path()))
    else:
        text = arm_model_path().read_text() if model_text is None else model_text
        if not hydroelastic:
            text = re.sub(_HYDROELASTIC_TAGS, "", text)
        (instance,) = parser.AddModelsFromString(text, "urdf")
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName(BASE_LINK, instance), RigidTransform()
    )
    if robot is not None:
        reflected = np.asarray(robot.reflected_inertia, dtype=float)
        limits = np.asarray(robot.effort_limits, dtype=float)
        # GetJointActuatorIndices(instance) is empty before Finalize().
        indices = [
            i
            for i in plant.GetJointActuatorIndices()
            if plant.get_joint_actuator(i).model_instance() == instance
        ]
        for k, index in enumerate(indices):
            actuator = plant.get_joint_actuator(index)
            # Drake adds rotor_inertia * gear_ratio^2 to M(q)'s diagonal.
            actuator.set_default_gear_ratio(1.0)
            actuator.set_default_rotor_inertia(float(reflected[k]))
            # The plant clamps its actuation at these (the controller saturates
            # at the same values), so the logged torque is the applied one.
            actuator.set_effort_limit(float(limits[k]))
    return instance


def _exclude_arm_self_contact(plant: MultibodyPlant, scene_graph: SceneGraph, instance):
    """Filters contact between any two geometries of the arm.

    Non-adjacent capsules overlap near the elbow; the arm never reaches
    itself in the paper's motion.
    """
    arm_geometries = GeometrySet()
    for body_index in plant.GetBodyIndices(instance):
        body = plant.get_body(body_index)
        for geometry in plant.GetCollisionGeometriesForBody(body):
            arm_geometries.Add(geometry)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(arm_geometries)
    )


def _sphere_properties(obstacle: ObstacleConfig) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=obstacle.hunt_crossley_dissipation,
        point_stiffness=obstacle.point_stiffness,
        friction=CoulombFriction(obstacle.friction, obstacle.friction),
        properties=props,
    )
    if obstacle.contact_model == "hydroelastic":
        AddCompliantHydroelasticProperties(
            resolution_hint=obstacle.mesh_resolution_hint,
            hydroelastic_modulus=obstacle.hydroelastic_modulus,
            properties=props,
        )
    return props


def add_obstacle(plant: MultibodyPlant, obstacle: ObstacleConfig):
    """Registers the elastic sphere on the world body of ``plant``.

    Returns:
        The sphere's collision GeometryId.
    """
    X_WS = RigidTransform(np.asarray(obstacle.position, dtype=float))
    shape = Sphere(obstacle.radius)
    world = plant.world_body()
    plant.RegisterVisualGeometry(
        world, X_WS, shape, SPHERE_BODY + "_visual", np.array([0.2, 0.5, 0.9, 0.6])
    )
    return plant.RegisterCollisionGeometry(
        world, X_WS, shape, SPHERE_BODY, _sphere_properties(obstacle)
    )


def add_scene_plant(builder: DiagramBuilder, scenario):
    """Adds the simulated plant (arm + sphere, continuous, gravity) to builder.

    Args:
        builder: the diagram builder.
        scenario: a :class:`lwr_safety.scenario.Scenario`.

    Returns:
        (plant, scene_graph, arm instance), the plant finalized. A payload
        (``model_error.payload_mass`` > 0) is welded to the flange.
    """
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    plant.set_name("plant")
    plant.set_contact_model(ContactModel.kHydroelasticWithFallback)
    obstacle = scenario.obstacle
    # With a point-contact sphere no pair uses the capsules' rigid
    # hydroelastic meshes (every pair with the sphere falls back to point
    # contact, the arm's self-contact is filtered); making them costs about
    # 0.2 s a run.
    hydroelastic = obstacle.enabled and obstacle.contact_model == "hydroelastic"
    instance = add_arm(plant, scenario.robot, hydroelastic=hydroelastic)
    model_error = scenario.model_error
    if model_error.payload_mass > 0:
        from lwr_safety.model_error import add_payload

        add_payload(plant, instance, model_error.payload_mass, model_error.payload_com)
    if obstacle.enabled:
        add_obstacle(plant, obstacle)
    plant.Finalize()
    _exclude_arm_self_contact(plant, scene_graph, instance)
    return plant, scene_graph, instance


def make_arm_plant(
    robot: RobotConfig | None = None, model_text: str | None = None
) -> MultibodyPlant:
    """Builds the finalized arm-only plant the controller and observer use.

    Args:
        robot: the scenario's robot options; None for the model file as is.
        model_text: URDF text to use instead of the model file (see
            :func:`add_arm`).
    """
    plant = MultibodyPlant(time_step=0.0)
    plant.set_name("arm_model")
    add_arm(plant, robot, model_text)
    plant.Finalize()
    return plant


def effort_limits(plant: MultibodyPlant) -> np.ndarray:
    """The actuators' effort limits (Nm), in actuation order."""
    return np.array(
        [
            plant.get_joint_actuator(i).effort_limit()
            for i in plant.GetJointActuatorIndices()
        ]
    )


__all__ = [
    "ARM_MODEL_NAME",
    "CONTACT_MODELS",
    "END_EFFECTOR_LINK",
    "LINK_NAMES",
    "NUM_JOINTS",
    "PAPER_EFFORT_LIMITS",
    "REFLECTED_INERTIA",
    "ObstacleConfig",
    "RobotConfig",
    "add_arm",
    "add_obstacle",
    "add_scene_plant",
    "arm_model_path",
    "effort_limits",
    "make_arm_plant",
    "models_dir",
]
