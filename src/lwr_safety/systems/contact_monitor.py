"""ContactMonitor: the plant's contact forces on the arm, for logging.

This block is instrumentation, not part of the control loop: it reads the
simulated plant's own ContactResults (the ground truth that the robot never
sees) and reduces them to numbers that can be logged at an even period.
:func:`body_contact_forces` is the reduction of a ContactResults to the
force that each contact applies to given bodies.
"""

import warnings
from collections.abc import Container
from typing import NamedTuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import (
    BasicVector,
    Diagram,
    DiagramBuilder,
    LeafSystem,
    ValueProducer,
)
from pydrake.systems.primitives import Demultiplexer

# Layout of the deprecated ``contact`` output (for the LWR's 8 bodies).
FORCE = 0  # |sum of contact forces on the arm| (N)
LINK_FORCES = slice(1, 9)  # |force| on the base and links 1..7 (N)
SPEED = 9  # |velocity| of the arm's material point at the main contact (m/s)
APPROACH_SPEED = 10  # that velocity along the contact force, into the obstacle (m/s)
POINT = slice(11, 14)  # p_WC of the main contact (m)
FORCE_VECTOR = slice(14, 17)  # the sum of contact forces on the arm, world (N)
SIZE = 17


class BodyContact(NamedTuple):
    """The force of one contact on one body.

    Attributes:
        body: the body's index in the plant.
        f_W: the contact force on the body, expressed in the world (N).
        p_WC: the contact point C (m): a point pair's contact point, or a
            hydroelastic patch's centroid, where the force acts.
    """

    body: BodyIndex
    f_W: np.ndarray
    p_WC: np.ndarray


def body_contact_forces(
    results: ContactResults,
    plant: MultibodyPlant,
    inspector,
    bodies: Container[BodyIndex],
) -> list[BodyContact]:
    """The force that each contact of ``results`` applies to ``bodies``.

    Drake reports a point pair's force as the force on its body B
    (``PointPairContactInfo.contact_force()``), and a hydroelastic patch's
    as the force on the body of its geometry M (``F_Ac_W``, at the
    centroid); the body on the other side receives the opposite force. A
    contact between two of ``bodies`` is counted once, on B (or M's body).

    Args:
        results: the plant's ContactResults.
        plant: the plant that computed them.
        inspector: its SceneGraph's model inspector, to find the body of a
            hydroelastic patch's geometries.
        bodies: the bodies of interest (e.g. the arm's), by index.

    Returns:
        One :class:`BodyContact` per contact that touches ``bodies``, the
        point pairs first, in the order of ``results``.
    """
    contacts = []
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        f_B = np.asarray(info.contact_force())
        if info.bodyB_index() in bodies:
            contacts.append(
                BodyContact(info.bodyB_index(), f_B, np.asarray(info.contact_point()))
            )
        elif info.bodyA_index() in bodies:
            contacts.append(
                BodyContact(info.bodyA_index(), -f_B, np.asarray(info.contact_point()))
            )
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        f_M = np.asarray(info.F_Ac_W().translational())
        p_WC = np.asarray(surface.centroid())
        body_M = plant.GetBodyFromFrameId(inspector.GetFrameId(surface.id_M()))
        body_N = plant.GetBodyFromFrameId(inspector.GetFrameId(surface.id_N()))
        if body_M.index() in bodies:
            contacts.append(BodyContact(body_M.index(), f_M, p_WC))
        elif body_N.index() in bodies:
            contacts.append(BodyContact(body_N.index(), -f_M, p_WC))
    return contacts


class ContactMonitor(Diagram):
    """Summarises the contact forces that the arm receives.

    The "main contact" is the contact (point pair or hydroelastic patch) with
    the largest force at that instant; its point C is the contact point (the
    patch centroid for hydroelastic contact). Every output is zero while
    nothing touches the arm.

    The outputs are computed together, in one Python call per value of the
    inputs, and split into the named ports by Drake's ``Demultiplexer`` (in
    C++, with no Python call per port).

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - contact_results
        - state
        output_ports:
        - contact_force
        - contact_force_links
        - contact_speed
        - contact_approach_speed
        - contact_point
        - contact_force_vector
        - contact (deprecated)

    Input ports: ``contact_results`` (the scene plant's ContactResults,
    abstract), ``state`` (the arm's q, qdot; 2n).

    Output ports:

    - ``contact_force`` (1, N): the magnitude of the total contact force on
      the arm;
    - ``contact_force_links`` (m, N): the magnitude of the contact force on
      each of the arm's m bodies (the base and links 1 to 7 for the LWR);
    - ``contact_speed`` (1, m/s): the speed of the arm's material point at
      C;
    - ``contact_approach_speed`` (1, m/s): that point's velocity along the
      contact force on the arm, positive when the arm moves into the
      obstacle (against the force);
    - ``contact_point`` (3, m): p_WC of the main contact;
    - ``contact_force_vector`` (3, N): the total contact force on the arm,
      expressed in the world;
    - ``contact`` (9 + m): deprecated, to be removed in the next release;
      the outputs above in this order in one vector (for the LWR, m = 8:
      :data:`FORCE`, :data:`LINK_FORCES`, :data:`SPEED`,
      :data:`APPROACH_SPEED`, :data:`POINT`, :data:`FORCE_VECTOR`).
    """

    def __init__(
        self,
        scene_plant: MultibodyPlant,
        inspector,
        arm_plant: MultibodyPlant,
        body_names=None,
    ):
        """Builds the monitor.

        Args:
            scene_plant: the simulated plant (finalized, with a SceneGraph).
            inspector: the SceneGraph's model inspector
                (``scene_graph.model_inspector()``), to map geometries to bodies.
            arm_plant: the arm-only plant with the same bodies, used for the
                velocity of the contact point.
            body_names: the arm's bodies, in the order of the
                ``contact_force_links`` slots; None for every body of
                ``arm_plant`` but the world, in index order.

        Raises:
            ValueError: a body of ``body_names`` missing from either plant.
        """
        super().__init__()
        if body_names is None:
            body_names = [
                arm_plant.get_body(BodyIndex(i)).name()
                for i in range(1, arm_plant.num_bodies())
            ]
        body_names = list(body_names)
        for plant, which in ((scene_plant, "scene_plant"), (arm_plant, "arm_plant")):
            missing = [name for name in body_names if not plant.HasBodyNamed(name)]
            if missing:
                raise ValueError(f"ContactMonitor: {which} has no bodies {missing}")
        m = len(body_names)
        builder = DiagramBuilder()
        summary = builder.AddNamedSystem(
            "summary", _ContactSummary(scene_plant, inspector, arm_plant, body_names)
        )
        split = builder.AddNamedSystem("split", Demultiplexer([1, m, 1, 1, 3, 3]))
        builder.Connect(summary.get_output_port(), split.get_input_port())
        for name in ("contact_results", "state"):
            builder.ExportInput(summary.GetInputPort(name), name)
        for i, name in enumerate(_OUTPUTS):
            builder.ExportOutput(split.get_output_port(i), name)
        builder.ExportOutput(summary.get_output_port(), "contact")
        builder.BuildInto(self)
        self._body_names = body_names

    @property
    def body_names(self) -> list[str]:
        """The arm's bodies, in the order of the ``contact_force_links`` slots."""
        return list(self._body_names)

    def get_contact_results_input_port(self):
        """The ``contact_results`` input port (the plant's ContactResults)."""
        return self.GetInputPort("contact_results")

    def get_state_input_port(self):
        """The ``state`` input port (the arm's q, qdot)."""
        return self.GetInputPort("state")

    def get_contact_force_output_port(self):
        """The ``contact_force`` output port (1, N)."""
        return self.GetOutputPort("contact_force")

    def get_contact_force_links_output_port(self):
        """The ``contact_force_links`` output port (one per arm body, N)."""
        return self.GetOutputPort("contact_force_links")

    def get_contact_speed_output_port(self):
        """The ``contact_speed`` output port (1, m/s)."""
        return self.GetOutputPort("contact_speed")

    def get_contact_approach_speed_output_port(self):
        """The ``contact_approach_speed`` output port (1, m/s)."""
        return self.GetOutputPort("contact_approach_speed")

    def get_contact_point_output_port(self):
        """The ``contact_point`` output port (3, p_WC, m)."""
        return self.GetOutputPort("contact_point")

    def get_contact_force_vector_output_port(self):
        """The ``contact_force_vector`` output port (3, N, world)."""
        return self.GetOutputPort("contact_force_vector")

    def get_contact_output_port(self):
        """The deprecated ``contact`` output port: every output in one vector."""
        warnings.warn(
            "ContactMonitor's 'contact' output port is deprecated and will be "
            "removed in the next release; use its named ports ("
            + ", ".join(_OUTPUTS)
            + ")",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.GetOutputPort("contact")


_OUTPUTS = (
    "contact_force",
    "contact_force_links",
    "contact_speed",
    "contact_approach_speed",
    "contact_point",
    "contact_force_vector",
)
"""The named outputs, in the order of the summary vector."""


class _ContactSummary(LeafSystem):
    """The ContactMonitor's outputs in one vector (see ContactMonitor)."""

    def __init__(self, scene_plant, inspector, arm_plant, body_names):
        super().__init__()
        self._arm_plant = arm_plant
        # The scene plant's arm bodies, by index, and their slots 0 .. m-1.
        self._slot_of_body = {
            scene_plant.GetBodyByName(name).index(): slot
            for slot, name in enumerate(body_names)
        }
        self._arm_bodies = [arm_plant.GetBodyByName(name) for name in body_names]
        self._scene_plant = scene_plant
        self._inspector = inspector
        self._results_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        self._state_port = self.DeclareVectorInputPort(
            "state", arm_plant.num_multibody_states()
        )
        # The arm plant's context at the state input.
        self._arm_context_entry = self.DeclareCacheEntry(
            description="arm_context",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(arm_plant.CreateDefaultContext()).Clone,
                calc=self._calc_arm_context,
            ),
            prerequisites_of_calc={
                self.input_port_ticket(self._state_port.get_index())
            },
        )
        m = len(body_names)
        self._force_links = slice(1, 1 + m)
        self._speed = 1 + m
        self._approach_speed = 2 + m
        self._point = slice(3 + m, 6 + m)
        self._force_vector = slice(6 + m, 9 + m)
        self._size = 9 + m
        self.DeclareVectorOutputPort(
            "summary",
            self._size,
            self._calc,
            prerequisites_of_calc={
                self.input_port_ticket(self._results_port.get_index()),
                self.input_port_ticket(self._state_port.get_index()),
            },
        )

    def _calc_arm_context(self, context, value: AbstractValue) -> None:
        self._arm_plant.SetPositionsAndVelocities(
            value.get_mutable_value(), self._state_port.Eval(context)
        )

    def _calc(self, context, output: BasicVector) -> None:
        contacts = body_contact_forces(
            self._results_port.Eval(context),
            self._scene_plant,
            self._inspector,
            self._slot_of_body,
        )
        value = np.zeros(self._size)
        if contacts:
            total = np.zeros(3)
            per_link = np.zeros((len(self._arm_bodies), 3))
            for contact in contacts:
                total += contact.f_W
                per_link[self._slot_of_body[contact.body]] += contact.f_W
            value[0] = np.linalg.norm(total)
            value[self._force_vector] = total
            value[self._force_links] = np.linalg.norm(per_link, axis=1)
            main = max(contacts, key=lambda c: np.linalg.norm(c.f_W))
            v_WC = self._point_velocity(
                context, self._slot_of_body[main.body], main.p_WC
            )
            value[self._speed] = np.linalg.norm(v_WC)
            norm_f = np.linalg.norm(main.f_W)
            if norm_f > 0:
                # The force pushes the arm out of the obstacle: moving into it
                # is moving against the force.
                value[self._approach_speed] = -v_WC @ main.f_W / norm_f
            value[self._point] = main.p_WC
        output.SetFromVector(value)

    def _point_velocity(self, context, slot: int, p_WC: np.ndarray) -> np.ndarray:
        arm = self._arm_plant
        arm_context = self._arm_context_entry.Eval(context)
        body = self._arm_bodies[slot]
        X_WB = arm.EvalBodyPoseInWorld(arm_context, body)
        V_WB = arm.EvalBodySpatialVelocityInWorld(arm_context, body)
        return V_WB.Shift(p_WC - X_WB.translation()).translational()
