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

from __future__ import annotations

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

from lwr_safety.scenario import ObstacleConfig, RobotConfig

ARM_MODEL_NAME = "lwr"
BASE_LINK = "lwr_base_link"
END_EFFECTOR_LINK = "lwr_link_7"
LINK_NAMES = [f"lwr_link_{i}" for i in range(1, 8)]
SPHERE_BODY = "obstacle_sphere"


def models_dir() -> Path:
    """The folder holding ``lwr.urdf`` and ``package.xml``.

    In an installed package the models sit in ``lwr_safety/models``; in a
    source checkout they sit in the top-level ``models/`` beside the package.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "models", here.parent / "models"):
        if (candidate / "lwr.urdf").is_file():
            return candidate
    raise FileNotFoundError(
        f"lwr.urdf not found in {here / 'models'} or {here.parent / 'models'}: "
        "the package was installed without its models"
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
    "END_EFFECTOR_LINK",
    "LINK_NAMES",
    "add_arm",
    "add_obstacle",
    "add_scene_plant",
    "arm_model_path",
    "effort_limits",
    "make_arm_plant",
    "models_dir",
]
