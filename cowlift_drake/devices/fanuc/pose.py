"""The pose a FANUC controller reports for the model's joints: the faceplate in FANUC's world frame.

A Stream Motion status carries ``position[0:6]``: X, Y, Z (mm) and W, P, R (deg) of the
**faceplate** (no tool) in FANUC's **world frame** — not the model's flange in ``base_link``
(REFERENCE.md §7, "The status pose is in FANUC's frames, not the URDF's")::

    X_WP(q) = X_BW⁻¹ · X_BF(q) · X_FP

- B: the model's ``base_link`` (the base mounting plane); F: its ``flange`` (ROS-Industrial
  convention, +x out of the face: fanuc_description's ``flange``, the same pose for every q).
- W: FANUC's world frame: origin on the J1 axis **at the height of the J2 axis**, axes parallel
  to the base's (fanuc_description's ``wbase``: 0.370 m above the mounting plane on the
  CRX-30iA/25iA, 0.245 m on the CRX-10iA/L and 20iA/L). ``X_BW`` is the model frame
  ``fanuc_world`` (:data:`WORLD_FRAME`, fixed to the base body) or, if set,
  ``hardware.fanuc.world_offset_m`` (its origin in ``base_link``, m; no rotation).
- P: FANUC's faceplate: the flange frame rotated by rpy (180°, −90°, 0) (fanuc_description's
  ``fanuc_flange``): +z out of the face. ``X_FP`` is the model frame ``faceplate``
  (:data:`FACEPLATE_FRAME`, fixed to the flange's body) or, if set,
  ``hardware.fanuc.faceplate_rpy_deg`` (roll, pitch, yaw about the flange's x, y, z, deg).
- W, P, R: fixed axes, ``R = Rz(R)·Ry(P)·Rx(W)`` — Drake's ``RollPitchYaw(W, P, R)``
  (measured: airo-fanuc controller-notes §1.10).

At all-zero joints a CRX-25iA reports (930, −185, 950) mm, (180, −90, 0)°. P = ±90° is the
W/P/R singularity (only W ∓ R is defined there), so poses are compared as rotations
(:func:`pose_error`: the angle of ``R_ref⁻¹ · R``), never as W, P, R numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from cowlift_drake.errors import CowliftError

#: The model frame of FANUC's world frame (on the robot's base body).
WORLD_FRAME = "fanuc_world"
#: The model frame of FANUC's faceplate (on the flange's body).
FACEPLATE_FRAME = "faceplate"
#: FANUC's world frame origin in ``base_link`` on the CRX-30iA/25iA (m): the J2 axis height.
CRX25IA_WORLD_OFFSET_M = (0.0, 0.0, 0.370)
#: FANUC's faceplate in the flange frame of fanuc_description (roll, pitch, yaw, deg).
FACEPLATE_RPY_DEG = (180.0, -90.0, 0.0)


def xyzwpr(pose: RigidTransform) -> list[float]:
    """A Drake ``RigidTransform`` (m) → FANUC's X, Y, Z (mm), W, P, R (deg, R = Rz·Ry·Rx)."""
    rpy = RollPitchYaw(pose.rotation()).vector()
    return [*(1000.0 * pose.translation()), *np.degrees(rpy)]


def from_xyzwpr(values: Sequence[float]) -> RigidTransform:
    """FANUC's X, Y, Z (mm), W, P, R (deg) → a Drake ``RigidTransform`` (m)."""
    v = np.asarray(values[:6], float)
    return RigidTransform(RotationMatrix(RollPitchYaw(np.radians(v[3:6]))), v[:3] / 1000.0)


def pose_error(pose: RigidTransform, reported: Sequence[float]) -> tuple[float, float]:
    """(position mm, rotation deg) between ``pose`` and a reported X, Y, Z, W, P, R: the
    distance of the origins and the angle of ``R_reported⁻¹ · R`` (well defined at P = ±90°)."""
    ref = from_xyzwpr(reported)
    dp = 1000.0 * float(np.linalg.norm(pose.translation() - ref.translation()))
    angle = ref.rotation().inverse().multiply(pose.rotation()).ToAngleAxis().angle()
    return dp, float(np.degrees(angle))


class FanucPose:
    """``X_WP(q)``, the pose the controller reports for the model joints q (rad), of the model
    instance ``robot`` of ``plant`` (module docstring), on a private plant context.

    ``world_offset_m`` / ``faceplate_rpy_deg`` (``hardware.fanuc``), when not ``None``, replace
    the model frames :data:`WORLD_FRAME` / :data:`FACEPLATE_FRAME`; a model without the frame
    needs the field (:class:`~cowlift_drake.errors.CowliftError` naming it otherwise).
    ``world_source`` / ``faceplate_source`` say where each came from.
    """

    def __init__(self, plant, robot, world_offset_m: Sequence[float] | None = None,
                 faceplate_rpy_deg: Sequence[float] | None = None, *,
                 base_frame: str = "base_link", flange_frame: str = "flange"):
        self._plant, self._robot = plant, robot
        self._context = plant.CreateDefaultContext()
        self._base = plant.GetFrameByName(base_frame, robot)
        self._flange = plant.GetFrameByName(flange_frame, robot)
        if world_offset_m is not None:
            #: FANUC's world frame in the model's base frame.
            self.X_BW = RigidTransform(np.asarray(world_offset_m, float))
            self.world_source = "hardware.fanuc.world_offset_m"
        else:
            self.X_BW, self.world_source = self._model_frame(
                WORLD_FRAME, self._base, "hardware.fanuc.world_offset_m",
                f"FANUC's world frame origin in {base_frame}, m; the CRX-25iA: "
                f"{list(CRX25IA_WORLD_OFFSET_M)}")
        if faceplate_rpy_deg is not None:
            #: FANUC's faceplate in the model's flange frame.
            self.X_FP = RigidTransform(RollPitchYaw(np.radians(faceplate_rpy_deg)),
                                       np.zeros(3))
            self.faceplate_source = "hardware.fanuc.faceplate_rpy_deg"
        else:
            self.X_FP, self.faceplate_source = self._model_frame(
                FACEPLATE_FRAME, self._flange, "hardware.fanuc.faceplate_rpy_deg",
                f"the faceplate's rotation in {flange_frame}, deg; fanuc_description's: "
                f"{list(FACEPLATE_RPY_DEG)}")
        self._X_WB = self.X_BW.inverse()

    def _model_frame(self, name: str, reference, field: str,
                     meaning: str) -> tuple[RigidTransform, str]:
        plant, robot = self._plant, self._robot
        instance = plant.GetModelInstanceName(robot)
        if not plant.HasFrameNamed(name, robot):
            raise CowliftError(f"the robot model {instance!r} has no frame {name!r}: add it, or "
                               f"set {field} ({meaning})")
        frame = plant.GetFrameByName(name, robot)
        if frame.body().index() != reference.body().index():
            raise CowliftError(f"the robot model's frame {instance}::{name} must be fixed to "
                               f"the body of {reference.name()!r} "
                               f"({reference.body().name()!r}), not {frame.body().name()!r}")
        return frame.CalcPose(self._context, reference), f"model frame {instance}::{name}"

    def __call__(self, q: np.ndarray) -> RigidTransform:
        """The faceplate in FANUC's world frame for model joints ``q`` (rad)."""
        self._plant.SetPositions(self._context, self._robot, q)
        X_BF = self._flange.CalcPose(self._context, self._base)
        return self._X_WB.multiply(X_BF).multiply(self.X_FP)

    def xyzwpr(self, q: np.ndarray) -> list[float]:
        """:meth:`__call__` as the status packet's X, Y, Z (mm), W, P, R (deg)."""
        return xyzwpr(self(q))

    def error(self, q: np.ndarray, reported: Sequence[float]) -> tuple[float, float]:
        """(position mm, rotation deg) between the pose for ``q`` and a reported one."""
        return pose_error(self(q), reported)


def fanuc_pose(plant, robot, fanuc_config) -> FanucPose:
    """:class:`FanucPose` with the ``hardware.fanuc`` section's fields (``world_offset_m``,
    ``faceplate_rpy_deg``; ``None``: the model's frames)."""
    return FanucPose(plant, robot, fanuc_config.world_offset_m, fanuc_config.faceplate_rpy_deg)
