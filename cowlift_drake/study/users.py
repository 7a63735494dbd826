"""Simulated users: body, preferred transport path, timing, and the demonstration they teach.

A :class:`SimulatedUser` is resolved from the study's :class:`~.config.UserConfig` and the
cohort's :class:`~.config.PreferenceModel`:

- arm length ``L_arm = arm_length_ratio · H`` (m);
- preferred top of the TCP path ``z_top`` (m, world; see :class:`~.config.PreferenceModel`)
  and path shape (``toward_base_m``, ``bump_sharpness``);
- timing preference: the base scenario's :class:`~cowlift_drake.systems.partner.human.HumanParams` with
  the user's ``pace``, ``ready_time_s``, ``placement_pace`` and
  ``max_lead_m = lead_per_arm_length · L_arm``, and a seed per run.

The user teaches by hand-guiding the TCP (without the part) from a few centimetres off the
teaching start pose to a few centimetres off the goal pose along their preferred path; the
joint-space demo comes from IK of that path with hand-guiding noise
(:func:`cowlift_drake.dmp.teaching.synthesize_demo`). The lift over the straight line is
``z_top − (z_start + z_goal)/2``, clipped to the model's ``[min_lift_m, max_lift_m]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from cowlift_drake.dmp.demo import Demo
from cowlift_drake.dmp.teaching import TeachingStyle, synthesize_demo
from cowlift_drake.study.config import PreferenceModel, StudyConfig, UserConfig, derive_seed
from cowlift_drake.systems.partner.human import HumanParams
from cowlift_drake.workcell import WorkcellModel


@dataclass
class SimulatedUser:
    """A resolved participant (SI units); build it with :func:`make_user`."""

    name: str
    sex: str
    height_m: float
    arm_length_m: float
    top_height_m: float
    toward_base_m: float
    bump_sharpness: float
    prefers_low_path: bool
    demo_duration_s: float
    human: HumanParams
    demo_seed: int
    demo_offset_start_m: np.ndarray
    demo_offset_goal_m: np.ndarray
    min_lift_m: float
    max_lift_m: float

    def lift_m(self, z_chord_m: float) -> float:
        """Lift of the taught path over a chord at height ``z_chord_m`` (clipped, m)."""
        return float(np.clip(self.top_height_m - z_chord_m, self.min_lift_m, self.max_lift_m))

    def teaching_style(self, z_chord_m: float) -> TeachingStyle:
        return TeachingStyle(lift_m=self.lift_m(z_chord_m), toward_base_m=self.toward_base_m,
                             bump_sharpness=self.bump_sharpness,
                             duration_s=self.demo_duration_s)

    def human_params(self, seed: int) -> HumanParams:
        """The partner's parameters for one run (its own noise seed)."""
        return dataclasses.replace(self.human, seed=int(seed))

    def describe(self) -> dict:
        """Plain numbers for the report (m)."""
        return {
            "user": self.name, "sex": self.sex, "height_m": self.height_m,
            "arm_length_m": self.arm_length_m, "top_height_m": self.top_height_m,
            "toward_base_m": self.toward_base_m, "bump_sharpness": self.bump_sharpness,
            "prefers_low_path": self.prefers_low_path, "pace": self.human.pace,
            "ready_time_s": self.human.ready_time_s,
            "placement_pace": self.human.placement_pace, "max_lead_m": self.human.max_lead_m,
        }


def preferred_top_height_m(user: UserConfig, model: PreferenceModel) -> float:
    """``z_top`` of a user (m, world), see :class:`~.config.PreferenceModel`."""
    if user.preferred_top_height_m is not None:
        return float(user.preferred_top_height_m)
    if user.prefers_low_path:
        return float(model.low_top_height_m + user.top_height_offset_m)
    return float(model.top_height_at_ref_m
                 + model.top_height_per_m * (user.height_m - model.ref_height_m)
                 + user.top_height_offset_m)


def make_user(study: StudyConfig, user: UserConfig, base_human: HumanParams) -> SimulatedUser:
    """Resolve ``user`` with the cohort model and the base scenario's human (module docstring)."""
    pm = study.preference
    arm = pm.arm_length_ratio * user.height_m
    changes = {"max_lead_m": pm.lead_per_arm_length * arm}
    for name in ("pace", "ready_time_s", "placement_pace"):
        if getattr(user, name) is not None:
            changes[name] = float(getattr(user, name))
    human = dataclasses.replace(base_human, **changes)
    human.validate()
    rng = np.random.default_rng(derive_seed(study.seed, "demo_offsets", user.name))
    offsets = rng.uniform(-pm.demo_offset_m, pm.demo_offset_m, size=(2, 3))
    # The demo starts a little above the pick pose and ends a little above the place pose.
    offsets[:, 2] = np.abs(offsets[:, 2])
    return SimulatedUser(
        name=user.name, sex=user.sex, height_m=float(user.height_m), arm_length_m=float(arm),
        top_height_m=preferred_top_height_m(user, pm),
        toward_base_m=float(pm.toward_base_m if user.toward_base_m is None
                            else user.toward_base_m),
        bump_sharpness=float(pm.bump_sharpness if user.bump_sharpness is None
                             else user.bump_sharpness),
        prefers_low_path=bool(user.prefers_low_path),
        demo_duration_s=float(user.demo_duration_s), human=human,
        demo_seed=derive_seed(study.seed, "demo", user.name),
        demo_offset_start_m=offsets[0], demo_offset_goal_m=offsets[1],
        min_lift_m=pm.min_lift_m, max_lift_m=pm.max_lift_m,
    )


def _frame_pose(model: WorkcellModel, frame: str) -> RigidTransform:
    instance, name = frame.split("::", 1)
    ctx = model.plant.CreateDefaultContext()
    return model.plant.CalcRelativeTransform(ctx, model.plant.world_frame(),
                                             model.frame(instance, name))


def teach_demo(user: SimulatedUser, model: WorkcellModel, study: StudyConfig) -> Demo:
    """The user's synthetic kinesthetic demonstration (joint space, see the module docstring)."""
    X_a = _frame_pose(model, study.teaching.start_frame)
    X_b = _frame_pose(model, study.teaching.goal_frame)
    X_start = RigidTransform(X_a.rotation(), X_a.translation() + user.demo_offset_start_m)
    X_goal = RigidTransform(X_b.rotation(), X_b.translation() + user.demo_offset_goal_m)
    z_chord = 0.5 * (X_start.translation()[2] + X_goal.translation()[2])
    q_seed = np.radians(np.asarray(study.teaching.ik_seed_deg, float))
    return synthesize_demo(model, X_start, X_goal, q_seed, user.teaching_style(z_chord),
                           seed=user.demo_seed)
