"""Regenerate ``scenarios/demos/cowl_lip_demo.csv``: one user's synthetic kinesthetic demo.

The user hand-guides the TCP from roughly above the middle section on the table to roughly above
the middle place on the fixture (a few centimetres off, as a real demo is), carrying it 0.30 m
above the straight line and 0.15 m toward the robot base; see ``cowlift_drake.dmp.teaching``.

    .venv/bin/python scripts/make_default_demo.py
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from cowlift_drake.dmp.demo import save_demo
from cowlift_drake.dmp.teaching import TeachingStyle, synthesize_demo
from cowlift_drake.paths import DEFAULT_DEMO
from cowlift_drake.workcell import build_workcell_model

#: Elbow-up, wrist-down branch the user teaches on (rad); IK is seeded from it.
Q_SEED = np.array([1.0, 0.3, -0.3, 0.0, -1.2, 0.0])


def main() -> None:
    model = build_workcell_model()
    ctx = model.plant.CreateDefaultContext()
    world = model.plant.world_frame()
    X_pick = model.plant.CalcRelativeTransform(ctx, world, model.frame("table", "pick_2"))
    X_place = model.plant.CalcRelativeTransform(ctx, world, model.frame("fixture", "place_2"))
    # A demo is imprecise: start and end a few centimetres off the section poses.
    X_start = RigidTransform(X_pick.rotation(), X_pick.translation() + np.array([-0.03, 0.02, 0.04]))
    X_goal = RigidTransform(X_place.rotation(), X_place.translation() + np.array([0.02, -0.03, 0.05]))
    demo = synthesize_demo(model, X_start, X_goal, Q_SEED, TeachingStyle(), seed=7)
    save_demo(DEFAULT_DEMO, demo)
    print(f"wrote {DEFAULT_DEMO}: {len(demo.t_s)} samples over {demo.t_s[-1]:.1f} s")


if __name__ == "__main__":
    main()
