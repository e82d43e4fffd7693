"""Seeded model error: what the robot's model gets wrong about the arm.

:class:`ModelErrorConfig` says how much; this module
draws it (the same seed gives the same errors) and builds it in:

- the errors on the links' masses and inertias and on the reflected
  inertias go into the robot's model (:func:`robot_model`), the arm-only
  plant of the controller and the observer;
- the payload (:func:`add_payload`) and the friction
  (:func:`friction_coefficients`, :class:`~lwr_safety.systems.joint_friction.
  JointFriction`) go into the simulated plant only.
"""

import dataclasses as dc
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import RotationalInertia, SpatialInertia

from lwr_safety.config_fields import field
from lwr_safety.plant import RobotConfig

if TYPE_CHECKING:
    from lwr_safety.scenario import Scenario

JUBIEN_COULOMB = [11.9, 11.5, 8.98, 8.35, 8.31, 4.72, 6.04]
"""The LWR's Coulomb friction F_S per joint (Nm), as identified by Jubien,
Gautier and Janot (2014); taken link side (see ModelErrorConfig)."""

JUBIEN_VISCOUS = [14.4, 15.3, 6.55, 11.0, 4.29, 2.26, 1.6]
"""The LWR's viscous friction F_V per joint (Nm s/rad), Jubien, Gautier and
Janot (2014); taken link side (see ModelErrorConfig)."""


@dc.dataclass
class ModelErrorConfig:
    """What the robot's model gets wrong, seeded. Off by default.

    The payload and the friction are in the simulated plant only (the robot
    does not know of them); the errors on the links and the reflected
    inertias are in the robot's model (controller and observer), so that the
    simulated arm, its contact geometry and the scene stay the same.

    Friction: Jubien et al.'s F_S and F_V are used as link-side torques. As
    motor-side values they would be 160x larger at the joint (1,900 Nm of
    Coulomb friction on joint 1, ten times the arm's torque limits), which
    no arm that moves could have; they are the joint-space coefficients of
    the same identified model whose reflected inertias this project uses
    link side.
    """

    # Seed of the random errors (integer >= 0).
    seed: int = field(0, nonnegative=True)
    # Payload at the flange (kg), in the simulated plant only; 0 = none.
    payload_mass: float = field(0.0, nonnegative=True)
    # The payload's centre of mass in the flange frame E, p_EP (m), 3 values.
    payload_com: list[float] = field([0.0, 0.0, 0.0], length=3)
    # Error on every link's mass and rotational inertia in the robot's model
    # (fraction): each is scaled by 1 + u, u uniform in [-x, x], drawn per
    # link and per quantity. 0.1 = +-10 %.
    inertia: float = field(0.0, nonnegative=True)
    # Error on the reflected actuator inertias in the robot's model
    # (fraction): each joint's scaled by 1 + u, u uniform in [-x, x].
    reflected_inertia: float = field(0.0, nonnegative=True)
    # Whether the simulated plant has joint friction, viscous and Coulomb:
    # tau_f,i = -(F_V,i qd_i + F_S,i tanh(qd_i / friction_velocity)).
    friction: bool = False
    # The plant's (and observer.friction's) friction as a multiple of
    # Jubien et al.'s coefficients (dimensionless).
    friction_scale: float = field(1.0, nonnegative=True)
    # Error of the friction the plant has against the model of it
    # (fraction): each joint's F_S and F_V in the plant are scaled by 1 + u,
    # u uniform in [-x, x]; observer.friction keeps the unscaled model.
    friction_error: float = field(0.0, nonnegative=True)
    # Smoothing speed of the Coulomb term (rad/s): tanh(qd / friction_velocity)
    # replaces sign(qd), so that the error-controlled integrator copes.
    friction_velocity: float = field(0.01, positive=True)
    # Whether the robot's model (controller and observer: links' masses and
    # inertias, reflected inertias, the observer's friction) is identified
    # from an excitation motion of the simulated arm, with the erroneous
    # model above as the prior (lwr_safety.identification.identify).
    identified: bool = False


PAYLOAD_BODY = "payload"
INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
"""The URDF inertia element's attributes, in the order of the 6 entries
(xx yy zz xy xz yz) that inertias are given as here."""
# One stream of random numbers per kind of error.
_STREAM_MASS, _STREAM_INERTIA, _STREAM_REFLECTED, _STREAM_FRICTION = range(4)


def error_factors(seed: int, stream: int, fraction: float, size: int) -> np.ndarray:
    """1 + u, u uniform in [-fraction, fraction]: ``size`` seeded factors."""
    rng = np.random.default_rng([int(seed), int(stream)])
    return 1.0 + rng.uniform(-fraction, fraction, size)


def link_factors(config: ModelErrorConfig, num_links: int = 7):
    """(mass factors, rotational inertia factors) of links 1..num_links."""
    return (
        error_factors(config.seed, _STREAM_MASS, config.inertia, num_links),
        error_factors(config.seed, _STREAM_INERTIA, config.inertia, num_links),
    )


def scaled_model_text(text: str, mass_factors, inertia_factors) -> str:
    """The URDF ``text`` with link i's mass and inertia (about its COM) scaled.

    Links are ``lwr_link_1`` .. ``lwr_link_n``, n = len(mass_factors); the
    centres of mass stay where they are. Scaling the inertia about the COM
    by a positive factor keeps it physically valid.
    """
    root = ET.fromstring(text)
    for i, (fm, fi) in enumerate(zip(mass_factors, inertia_factors, strict=True)):
        link = root.find(f"link[@name='lwr_link_{i + 1}']")
        if link is None:
            raise ValueError(f"the arm's model has no link lwr_link_{i + 1}")
        mass = link.find("inertial/mass")
        mass.set("value", repr(float(mass.get("value")) * float(fm)))
        inertia = link.find("inertial/inertia")
        for key in INERTIA_KEYS:
            inertia.set(key, repr(float(inertia.get(key)) * float(fi)))
    return ET.tostring(root, encoding="unicode")


def robot_model(scenario: "Scenario") -> tuple[RobotConfig, str | None]:
    """The robot's own model of the arm: (robot options, URDF text or None).

    With no error the scenario's robot and None (the model file as it is):
    the same model as the simulated plant's.
    """
    config = scenario.model_error
    robot = scenario.robot
    if config.identified:
        from lwr_safety.identification import identify
        from lwr_safety.plant import arm_model_path

        model = identify(scenario)
        robot = dc.replace(robot, reflected_inertia=model.reflected_inertia.tolist())
        return robot, model.model_text(arm_model_path().read_text())
    if config.reflected_inertia > 0:
        factors = error_factors(
            config.seed, _STREAM_REFLECTED, config.reflected_inertia, 7
        )
        robot = dc.replace(
            robot,
            reflected_inertia=(np.asarray(robot.reflected_inertia) * factors).tolist(),
        )
    if config.inertia == 0:
        return robot, None
    from lwr_safety.plant import arm_model_path

    text = scaled_model_text(arm_model_path().read_text(), *link_factors(config))
    return robot, text


def friction_coefficients(
    config: ModelErrorConfig, with_error: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(F_V in Nm s/rad, F_S in Nm), link side, per joint.

    Jubien et al.'s values times ``friction_scale``; with ``with_error``
    (the simulated plant's) each joint's pair is scaled by its seeded factor
    of ``friction_error`` too; without it, the model of the friction that
    ``observer.friction`` uses.
    """
    viscous = config.friction_scale * np.asarray(JUBIEN_VISCOUS)
    coulomb = config.friction_scale * np.asarray(JUBIEN_COULOMB)
    if with_error and config.friction_error > 0:
        factors = error_factors(
            config.seed, _STREAM_FRICTION, config.friction_error, len(viscous)
        )
        viscous, coulomb = viscous * factors, coulomb * factors
    return viscous, coulomb


def model_friction(scenario: "Scenario") -> tuple[np.ndarray, np.ndarray]:
    """(F_V, F_S) of the friction model that ``observer.friction`` uses.

    The unperturbed model (:func:`friction_coefficients` without error), or
    the identified coefficients with ``model_error.identified``.
    """
    if scenario.model_error.identified:
        from lwr_safety.identification import identify

        model = identify(scenario)
        return model.viscous, model.coulomb
    return friction_coefficients(scenario.model_error, with_error=False)


def add_payload(plant, arm_instance, mass: float, p_EP) -> None:
    """Welds a point-mass payload to the flange (``lwr_link_7``) of ``plant``.

    Args:
        plant: a plant that is not finalized yet.
        arm_instance: the arm's model instance.
        mass: the payload's mass (kg), > 0.
        p_EP: its centre of mass in the flange frame E (m), 3 values.
    """
    from lwr_safety.plant import END_EFFECTOR_LINK

    instance = plant.AddModelInstance(PAYLOAD_BODY)
    body = plant.AddRigidBody(
        PAYLOAD_BODY,
        instance,
        SpatialInertia.MakeFromCentralInertia(
            float(mass), np.zeros(3), RotationalInertia(0.0, 0.0, 0.0)
        ),
    )
    flange = plant.GetFrameByName(END_EFFECTOR_LINK, arm_instance)
    plant.WeldFrames(
        flange, body.body_frame(), RigidTransform(np.asarray(p_EP, dtype=float))
    )
