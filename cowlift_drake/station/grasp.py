"""The part's attachment in the simulated station with ``station.grasp: constraint``: the weld
becomes a grasp.

The directives weld ``cowl_lip::grasp`` to ``gripper::tcp``. :func:`add_part_attachment`
removes that joint (the lip becomes a free body, 6 more velocities) and adds up to three of
Drake's SAP weld constraints (``MultibodyPlant.AddWeldConstraint``, the near-rigid regime of the
SAP solver the scenario's ``plant.discrete_contact_approximation`` already requires), each
asking ``X_AP = X_BQ`` between a frame P on body A and Q on body B:

=============  =======================================  ====================================
constraint     frames                                   active
=============  =======================================  ====================================
``grasp``      ``gripper::tcp`` = ``cowl_lip::grasp``    while the fingers hold the part
``support``    world at X_WT(q_pick) = ``cowl_lip::      before the grasp: the table's support
               grasp``                                  at the pick
``clamp``      world at X_WT(q_place) = ``cowl_lip::     from the end of the carry: the
               grasp``                                  fixture's clamps at the place
=============  =======================================  ====================================

Why constraints and not contact for the table and the fixture: the lip's pick and place poses
are the plan's (TCP pose at its start and goal), not a resting pose of its geometry on the
table, and a weld to the world holds it exactly there, with no sliding and no solver-dependent
settling, so a grasp starts from the pose the plan was checked from. The lip's collision
geometry is filtered against the gripper and the FT sensor (it sits between the fingers, as
the weld filtered it before).

Who switches them: the transport's steps (:mod:`cowlift_drake.execution`'s simulated gripper
steps, from the simulated gripper's status): grasp on and support off when the status reports
the object held; clamp on at the end of the carry, grasp off when the status shows the
fingers opening. ``plant.SetConstraintActiveStatus`` writes the plant's context (a parameter),
so the switch is part of the simulation state a context copy carries.

The robot controller's gravity feed-forward uses a *control plant*: the directives as written
(lip welded, a continuous ``MultibodyPlant`` with the robot's joints only), i.e. the payload
setting of a real controller; it also gives the pick and place poses (forward kinematics) and
the payload the wrench compensation removes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from cowlift_drake.errors import ScenarioError
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.ports import FT_TOOL_MODEL, TCP_FRAME, split_frame
from cowlift_drake.workcell import process_workcell_directives

#: Model instances whose geometry the free lip must not collide with (it is held between them).
HOLDING_MODELS = (FT_TOOL_MODEL, "ft300")
#: The scene's model instances whose bodies support the part at the pick and clamp it at the
#: place.
SUPPORT_MODEL, CLAMP_MODEL = "table", "fixture"


@dataclass
class PartAttachment:
    """The constraints that hold the part (module docstring) and what the steps need."""

    grasp_id: object
    support_id: object | None
    clamp_id: object | None
    lip_body_index: object
    #: X_LG: the grasp frame in the lip's body frame.
    X_LG: RigidTransform
    #: The lip body's pose in world at the pick (``None`` without one).
    X_WL_pick: RigidTransform | None
    X_WL_place: RigidTransform | None
    #: The welded model (module docstring), finalized.
    control_plant: MultibodyPlant

    def set_held(self, plant, plant_context, *, grasp: bool, support: bool = False,
                 clamp: bool = False) -> None:
        """Which constraints are active (``support``/``clamp`` only if the station has them)."""
        plant.SetConstraintActiveStatus(plant_context, self.grasp_id, grasp)
        for cid, on in ((self.support_id, support), (self.clamp_id, clamp)):
            if cid is not None:
                plant.SetConstraintActiveStatus(plant_context, cid, on)
            elif on:
                raise ScenarioError("the station has no support/clamp constraint: build it "
                                    "with MakeStation(..., pick_place_q=...)")

    def grasped(self, plant, plant_context) -> bool:
        return bool(plant.GetConstraintActiveStatus(plant_context, self.grasp_id))


def make_control_plant(scenario: Scenario) -> MultibodyPlant:
    """The welded model of ``scenario`` (continuous, finalized; module docstring)."""
    plant = MultibodyPlant(0.0)
    process_workcell_directives(plant, Parser(plant), scenario.directives,
                                packages=scenario.packages)
    plant.Finalize()
    return plant


def _part_weld(plant, tcp, grasp, scenario: Scenario):
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if (joint.num_velocities() == 0 and joint.frame_on_child().index() == grasp.index()
                and joint.parent_body().index() == tcp.body().index()):
            return joint
    raise ScenarioError(
        f"{scenario.source}: station.grasp: 'constraint' needs the directives to weld "
        f"{split_frame(TCP_FRAME)[0]}::{tcp.name()} to the part's {grasp.name()!r} frame "
        "(an add_weld with child cowl_lip::grasp)")


def _weld_to_scene(plant, control, model: str, X_WP: RigidTransform, lip, X_LG):
    """A weld constraint from ``model``'s body (welded to the world in the directives) at the
    world pose ``X_WP`` to the lip's grasp frame."""
    body = control.GetBodyByName(_root_link(control, model), control.GetModelInstanceByName(model))
    X_WB = body.EvalPoseInWorld(control.CreateDefaultContext())
    target = plant.GetBodyByName(body.name(), plant.GetModelInstanceByName(model))
    return plant.AddWeldConstraint(target, X_WB.inverse() @ X_WP, lip, X_LG)


def _root_link(plant, model: str) -> str:
    bodies = plant.GetBodyIndices(plant.GetModelInstanceByName(model))
    return plant.get_body(bodies[0]).name()


def _tcp_pose(control_plant, q) -> RigidTransform:
    context = control_plant.CreateDefaultContext()
    control_plant.SetPositions(context, np.asarray(q, dtype=float))
    model, name = split_frame(TCP_FRAME)
    frame = control_plant.GetFrameByName(name, control_plant.GetModelInstanceByName(model))
    return frame.CalcPoseInWorld(context)


def add_part_attachment(plant, scene_graph, scenario: Scenario, tcp, grasp,
                        pick_place_q=None) -> PartAttachment:
    """Turn the part's weld into constraints (module docstring), before ``plant.Finalize()``.
    ``pick_place_q``: the plan's start and goal (rad), for the support and the clamps."""
    joint = _part_weld(plant, tcp, grasp, scenario)
    control = make_control_plant(scenario)
    robot = control.GetModelInstanceByName(scenario.robot_model_instance)
    if control.num_velocities() != control.num_velocities(robot):
        raise ScenarioError(
            f"{scenario.source}: station.grasp: 'constraint' needs the robot to be the only "
            f"moving model of the directives ({control.num_velocities()} velocities)")
    plant.RemoveJoint(joint)
    lip = grasp.body()
    X_LG = grasp.GetFixedPoseInBodyFrame()
    X_BT = tcp.GetFixedPoseInBodyFrame()
    grasp_id = plant.AddWeldConstraint(tcp.body(), X_BT, lip, X_LG)
    support_id = clamp_id = X_pick = X_place = None
    if pick_place_q is not None:
        q_pick, q_place = pick_place_q
        X_WG_pick, X_WG_place = _tcp_pose(control, q_pick), _tcp_pose(control, q_place)
        support_id = _weld_to_scene(plant, control, SUPPORT_MODEL, X_WG_pick, lip, X_LG)
        clamp_id = _weld_to_scene(plant, control, CLAMP_MODEL, X_WG_place, lip, X_LG)
        X_pick, X_place = X_WG_pick @ X_LG.inverse(), X_WG_place @ X_LG.inverse()
        plant.SetDefaultFloatingBaseBodyPose(lip, X_pick)
    else:   # in the gripper at the robot's default configuration (as the welded model has it)
        q_default = control.GetPositions(control.CreateDefaultContext())
        plant.SetDefaultFloatingBaseBodyPose(lip, _tcp_pose(control, q_default) @ X_LG.inverse())
    # The part between the fingers: no contact with what holds it.
    held = [plant.GetCollisionGeometriesForBody(plant.get_body(b))
            for name in HOLDING_MODELS if plant.HasModelInstanceNamed(name)
            for b in plant.GetBodyIndices(plant.GetModelInstanceByName(name))]
    holders = GeometrySet([g for gs in held for g in gs])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
        GeometrySet(plant.GetCollisionGeometriesForBody(lip)), holders))
    return PartAttachment(grasp_id=grasp_id, support_id=support_id, clamp_id=clamp_id,
                          lip_body_index=lip.index(), X_LG=X_LG, X_WL_pick=X_pick,
                          X_WL_place=X_place, control_plant=control)


def place_part(attachment: PartAttachment, plant, plant_context) -> None:
    """Put the lip where its active constraints say, at rest: on the support at the pick (grasp
    off), else in the gripper at the current robot pose (grasp on)."""
    lip = plant.get_body(attachment.lip_body_index)
    if attachment.X_WL_pick is not None:
        X_WL = attachment.X_WL_pick
        attachment.set_held(plant, plant_context, grasp=False, support=True)
    else:
        model, name = split_frame(TCP_FRAME)
        tcp = plant.GetFrameByName(name, plant.GetModelInstanceByName(model))
        X_WL = tcp.CalcPoseInWorld(plant_context) @ attachment.X_LG.inverse()
        attachment.set_held(plant, plant_context, grasp=True)
    plant.SetFreeBodyPose(plant_context, lip, X_WL)
    plant.SetFreeBodySpatialVelocity(plant_context, lip,
                                     SpatialVelocity(np.zeros(3), np.zeros(3)))
