"""Small LeafSystems the simulated station is made of (plant-side glue, no controller logic).

- :class:`WrenchFromReaction`: the wrist F/T reading from a weld joint's reaction force.
- :class:`FrameKinematics`: pose and spatial velocity of plant frames as output ports.
- :class:`HandleForceApplier`: a 6-vector spatial force into ``ExternallyAppliedSpatialForce``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import Frame, Joint
from pydrake.systems.framework import BasicVector, LeafSystem

from cowlift_drake.systems._path_util import cross3_list


class WrenchFromReaction(LeafSystem):
    """Wrist F/T reading from the reaction force of the weld between sensor and tool.

    The plant reports ``F_CJc_Jc``: the spatial force the sensor (parent P) exerts on the tool
    (child C) at the weld's child frame Jc. The sensor measures the opposite, the wrench the tool exerts on
    the sensor, which we report about the sensor frame S origin, expressed in S::

        F_S = −R_SJc · F_CJc_Jc, shifted from Jc to So        ([τ; f], N·m and N)

    Sign: a tool hanging under gravity pulls the sensor down (``f`` along −z_W); a human pushing the
    part along +x_W gives +x_W.

    .. pydrake_system::

        name: WrenchFromReaction
        input_ports:
        - reaction_forces
        output_ports:
        - wrench

    Ports: input ``reaction_forces`` (the plant's reaction-forces port), output ``wrench`` (6).
    """

    def __init__(self, plant: MultibodyPlant, weld: Joint, sensor_frame: Frame):
        super().__init__()
        self._index = int(weld.index())
        context = plant.CreateDefaultContext()
        # Both frames are rigidly attached through the weld: X_SJc is a constant.
        self._X_SJc = plant.CalcRelativeTransform(context, sensor_frame, weld.frame_on_child())
        self._R_SJc = self._X_SJc.rotation().matrix().tolist()
        self._p_SoJc_S = self._X_SJc.translation().tolist()
        self._in = self.DeclareAbstractInputPort(
            "reaction_forces", Value([SpatialForce()] * plant.num_joints())
        )
        self.DeclareVectorOutputPort("wrench", 6, self._calc, {self._in.ticket()})

    def _calc(self, context, output: BasicVector) -> None:
        F_CJc_Jc = self._in.Eval(context)[self._index]
        # Force on the sensor at Jc, expressed in S; then shift its point of application to So.
        R = self._R_SJc
        tau_J = F_CJc_Jc.rotational().tolist()
        f_J = F_CJc_Jc.translational().tolist()
        tau_Jc_S = [-(R[i][0] * tau_J[0] + R[i][1] * tau_J[1] + R[i][2] * tau_J[2])
                    for i in range(3)]
        f_S = [-(R[i][0] * f_J[0] + R[i][1] * f_J[1] + R[i][2] * f_J[2]) for i in range(3)]
        shift = cross3_list(self._p_SoJc_S, f_S)
        output.SetFromVector(np.array([tau_Jc_S[i] + shift[i] for i in range(3)] + f_S))


class FrameKinematics(LeafSystem):
    """Pose ``X_WF`` and spatial velocity ``V_WF = [ω; v]`` (world, rad/s and m/s) of plant frames.

    .. pydrake_system::

        name: FrameKinematics
        input_ports:
        - state
        output_ports:
        - <frame>.pose
        - <frame>.velocity

    For each named frame ``<name>`` there are outputs ``<name>.pose`` (abstract RigidTransform) and
    ``<name>.velocity`` (6). Input ``state``: the plant's full state. Each output is computed on
    its own (one kinematics pass on a private plant context, a few µs in C++): in the loop each is
    read by a different consumer, so a shared cache entry would only add a Python call.
    """

    def __init__(self, plant: MultibodyPlant, frames: dict[str, Frame]):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        for name, frame in frames.items():
            self.DeclareAbstractOutputPort(
                f"{name}.pose", lambda: Value(RigidTransform()),
                lambda ctx, out, f=frame: out.set_value(self._pose(ctx, f)),
                {self._state.ticket()},
            )
            self.DeclareVectorOutputPort(
                f"{name}.velocity", 6,
                lambda ctx, out, f=frame: out.SetFromVector(self._velocity(ctx, f)),
                {self._state.ticket()},
            )

    def _update(self, context) -> None:
        self._plant.SetPositionsAndVelocities(self._context, self._state.Eval(context))

    def _pose(self, context, frame: Frame) -> RigidTransform:
        self._update(context)
        return frame.CalcPoseInWorld(self._context)

    def _velocity(self, context, frame: Frame) -> np.ndarray:
        self._update(context)
        V = frame.CalcSpatialVelocityInWorld(self._context)
        return np.concatenate([V.rotational(), V.translational()])


class HandleForceApplier(LeafSystem):
    """Turns the human's spatial force on the part's handle into a plant external force.

    .. pydrake_system::

        name: HandleForceApplier
        input_ports:
        - spatial_force
        output_ports:
        - applied

    Input ``spatial_force`` (6, ``[τ; f]`` in world, N·m and N, applied at the handle frame origin
    Hq); output ``applied`` (``list[ExternallyAppliedSpatialForce]`` for the plant's
    ``applied_spatial_force`` input) with ``F_Bq_W`` on the handle's body at ``p_BoBq_B``.
    """

    def __init__(self, plant: MultibodyPlant, handle_frame: Frame):
        super().__init__()
        self._body_index = handle_frame.body().index()
        self._p_BoBq_B = handle_frame.GetFixedPoseInBodyFrame().translation()
        self._in = self.DeclareVectorInputPort("spatial_force", 6)
        self.DeclareAbstractOutputPort(
            "applied", lambda: Value([ExternallyAppliedSpatialForce()]), self._calc,
            {self._in.ticket()},
        )

    def _calc(self, context, output) -> None:
        F = self._in.Eval(context)
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = self._p_BoBq_B
        force.F_Bq_W = SpatialForce(tau=F[:3], f=F[3:])
        output.set_value([force])
