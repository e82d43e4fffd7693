"""ContactMonitor: the plant's contact results as a vector, for logging.

This block is instrumentation, not part of the control loop: it reads the
simulated plant's own ContactResults (the ground truth that the robot never
sees) and reduces them to numbers that can be logged at an even period.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

# Layout of the output vector.
FORCE = 0  # |sum of contact forces on the arm| (N)
LINK_FORCES = slice(1, 9)  # |force| on the base and links 1..7 (N)
SPEED = 9  # |velocity| of the arm's material point at the main contact (m/s)
APPROACH_SPEED = 10  # that velocity along the contact force, into the obstacle (m/s)
POINT = slice(11, 14)  # p_WC of the main contact (m)
SIZE = 14
BODY_NAMES = ["lwr_base_link"] + [f"lwr_link_{i}" for i in range(1, 8)]


class ContactMonitor(LeafSystem):
    """Summarises the contact forces that the arm receives.

    The "main contact" is the contact (point pair or hydroelastic patch) with
    the largest force at that instant; its point C is the contact point (the
    patch centroid for hydroelastic contact).

    Input ports:
        contact_results: the scene plant's ContactResults (abstract).
        state: the arm's state (q, qdot), 2n.

    Output ports:
        contact: a 14-vector: [0] the magnitude of the total contact force on
            the arm (N); [1:9] the force magnitude on the base and on links 1
            to 7 (N); [9] the speed of the arm's point at the main contact
            (m/s); [10] its component along the contact force, positive when
            the arm moves into the obstacle (m/s); [11:14] p_WC (m).
    """

    def __init__(
        self, scene_plant: MultibodyPlant, inspector, arm_plant: MultibodyPlant
    ):
        """Builds the monitor.

        Args:
            scene_plant: the simulated plant (finalized, with a SceneGraph).
            inspector: the SceneGraph's model inspector
                (``scene_graph.model_inspector()``), to map geometries to bodies.
            arm_plant: the arm-only plant with the same bodies, used for the
                velocity of the contact point.
        """
        super().__init__()
        self._arm_plant = arm_plant
        # Map the scene plant's bodies to indices 0 (base) .. 7 (link 7).
        self._slot_of_body = {}
        for slot, name in enumerate(BODY_NAMES):
            self._slot_of_body[scene_plant.GetBodyByName(name).index()] = slot
        self._arm_bodies = [arm_plant.GetBodyByName(name) for name in BODY_NAMES]
        self._scene_plant = scene_plant
        self._inspector = inspector
        self._results_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        n = arm_plant.num_multibody_states()
        self._state_port = self.DeclareVectorInputPort("state", n)
        # Scratch: a context of the arm plant, one per context of this system.
        self._arm_context_entry = self.DeclareCacheEntry(
            description="arm_context",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(arm_plant.CreateDefaultContext()).Clone,
                calc=lambda context, value: None,
            ),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self.DeclareVectorOutputPort(
            "contact",
            SIZE,
            self._calc,
            prerequisites_of_calc={
                self.input_port_ticket(self._results_port.get_index()),
                self.input_port_ticket(self._state_port.get_index()),
            },
        )

    def _geometry_slot(self, geometry_id):
        frame_id = self._inspector.GetFrameId(geometry_id)
        body = self._scene_plant.GetBodyFromFrameId(frame_id)
        return self._slot_of_body.get(body.index())

    def _calc(self, context, output: BasicVector) -> None:
        results = self._results_port.Eval(context)
        contacts = []  # (slot, f_W on the arm, p_WC)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            # contact_force() is the force on body B, at the contact point.
            slot_b = self._slot_of_body.get(info.bodyB_index())
            slot_a = self._slot_of_body.get(info.bodyA_index())
            f_B = np.asarray(info.contact_force())
            if slot_b is not None:
                contacts.append((slot_b, f_B, np.asarray(info.contact_point())))
            elif slot_a is not None:
                contacts.append((slot_a, -f_B, np.asarray(info.contact_point())))
        if results.num_hydroelastic_contacts():
            for i in range(results.num_hydroelastic_contacts()):
                info = results.hydroelastic_contact_info(i)
                surface = info.contact_surface()
                # F_Ac_W acts on the body of geometry M, at the centroid.
                f_M = np.asarray(info.F_Ac_W().translational())
                slot_m = self._geometry_slot(surface.id_M())
                slot_n = self._geometry_slot(surface.id_N())
                p_WC = np.asarray(surface.centroid())
                if slot_m is not None:
                    contacts.append((slot_m, f_M, p_WC))
                elif slot_n is not None:
                    contacts.append((slot_n, -f_M, p_WC))
        value = np.zeros(SIZE)
        if contacts:
            total = np.zeros(3)
            per_link = np.zeros((8, 3))
            for slot, f, _ in contacts:
                total += f
                per_link[slot] += f
            value[FORCE] = np.linalg.norm(total)
            value[LINK_FORCES] = np.linalg.norm(per_link, axis=1)
            slot, f, p_WC = max(contacts, key=lambda c: np.linalg.norm(c[1]))
            v_WC = self._point_velocity(context, slot, p_WC)
            value[SPEED] = np.linalg.norm(v_WC)
            norm_f = np.linalg.norm(f)
            if norm_f > 0:
                # The force pushes the arm out of the obstacle: moving into it
                # is moving against the force.
                value[APPROACH_SPEED] = -v_WC @ f / norm_f
            value[POINT] = p_WC
        output.SetFromVector(value)

    def _point_velocity(self, context, slot: int, p_WC: np.ndarray) -> np.ndarray:
        arm = self._arm_plant
        arm_context = self._arm_context_entry.get_mutable_cache_entry_value(
            context
        ).GetMutableValueOrThrow()
        arm.SetPositionsAndVelocities(arm_context, self._state_port.Eval(context))
        body = self._arm_bodies[slot]
        X_WB = arm.EvalBodyPoseInWorld(arm_context, body)
        V_WB = arm.EvalBodySpatialVelocityInWorld(arm_context, body)
        return V_WB.Shift(p_WC - X_WB.translation()).translational()
