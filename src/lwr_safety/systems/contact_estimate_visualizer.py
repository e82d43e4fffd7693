"""ContactEstimateVisualizer: the contact estimator's point and force in Meshcat.

Drake's ContactVisualizer draws the plant's own contact forces; this block
draws the estimate beside them: a small sphere at the estimated contact
point and a cylinder along the estimated force, ending at the point (the
force pushes into the arm there), both orange, or magenta while the
estimate is flagged ambiguous. Its periodic publish sets their transforms,
scale and visibility at the context's time, so that a Meshcat recording
(``simulate(..., html_path=...)``) replays them with the run.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem

COLOR = Rgba(1.0, 0.55, 0.0, 0.9)
AMBIGUOUS_COLOR = Rgba(0.85, 0.0, 0.85, 0.9)


class ContactEstimateVisualizer(LeafSystem):
    """Draws a ContactEstimator's estimate in a Meshcat.

    .. pydrake_system::

        name: ContactEstimateVisualizer
        input_ports:
        - contact_point
        - contact_force
        - ambiguous

    Input ports:
        contact_point: (3) p_WC (m).
        contact_force: (3) F_W (N), the force on the arm.
        ambiguous: (1) 1 when the estimate is ambiguous.
    """

    def __init__(
        self,
        meshcat,
        *,
        publish_period: float = 0.01,
        newtons_per_meter: float = 200.0,
        path: str = "contact_estimate",
    ):
        """Builds the visualizer.

        Args:
            meshcat: the ``pydrake.geometry.Meshcat`` to draw in.
            publish_period: the period of the drawing (s), > 0.
            newtons_per_meter: the force arrow's scale (N per m of length).
            path: the Meshcat path of the drawing.

        Raises:
            ValueError: a period or scale that is not > 0.
        """
        super().__init__()
        for name, value in (
            ("publish_period", publish_period),
            ("newtons_per_meter", newtons_per_meter),
        ):
            if not value > 0:
                raise ValueError(
                    f"ContactEstimateVisualizer: {name} must be > 0, got {value}"
                )
        self._meshcat = meshcat
        self._scale = float(newtons_per_meter)
        self._point_path = f"{path}/point"
        self._arrow_path = f"{path}/force"
        self._ambiguous_path = f"{path}/ambiguous_point"
        meshcat.SetObject(self._point_path, Sphere(0.012), COLOR)
        meshcat.SetObject(self._ambiguous_path, Sphere(0.012), AMBIGUOUS_COLOR)
        # A unit-length cylinder along its z axis, scaled to the force.
        meshcat.SetObject(f"{self._arrow_path}/shaft", Cylinder(0.004, 1.0), COLOR)
        for p in (self._point_path, self._ambiguous_path, self._arrow_path):
            meshcat.SetProperty(p, "visible", False)
        self._point_port = self.DeclareVectorInputPort("contact_point", 3)
        self._force_port = self.DeclareVectorInputPort("contact_force", 3)
        self._ambiguous_port = self.DeclareVectorInputPort("ambiguous", 1)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def get_contact_point_input_port(self):
        """The ``contact_point`` input port (p_WC, 3; m)."""
        return self._point_port

    def get_contact_force_input_port(self):
        """The ``contact_force`` input port (F_W, 3; N)."""
        return self._force_port

    def get_ambiguous_input_port(self):
        """The ``ambiguous`` input port (1)."""
        return self._ambiguous_port

    def _publish(self, context) -> EventStatus:
        t = context.get_time()
        meshcat = self._meshcat
        p = self._point_port.Eval(context)
        f = self._force_port.Eval(context)
        ambiguous = self._ambiguous_port.Eval(context)[0] > 0.5
        magnitude = float(np.linalg.norm(f))
        shown = magnitude > 0
        point = self._ambiguous_path if ambiguous else self._point_path
        other = self._point_path if ambiguous else self._ambiguous_path
        meshcat.SetProperty(other, "visible", False, t)
        meshcat.SetProperty(point, "visible", shown, t)
        meshcat.SetProperty(self._arrow_path, "visible", shown, t)
        if not shown:
            return EventStatus.Succeeded()
        meshcat.SetTransform(point, RigidTransform(p), t)
        length = magnitude / self._scale
        direction = f / magnitude
        # The cylinder's z axis along the force, its far end at the point.
        R = RotationMatrix.MakeFromOneVector(direction, 2)
        X = RigidTransform(R, p - 0.5 * length * direction)
        meshcat.SetTransform(self._arrow_path, X, t)
        meshcat.SetProperty(f"{self._arrow_path}/shaft", "scale", [1.0, 1.0, length], t)
