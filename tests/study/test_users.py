"""Simulated users: body and preference model, the demo they teach, resampling."""

import numpy as np
import pytest

from cowlift_drake.paths import SCENARIOS_DIR
from cowlift_drake.planning.deviation import resample_by_arc
from cowlift_drake.study.config import UserConfig, load_study
from cowlift_drake.study.users import make_user, preferred_top_height_m, teach_demo
from cowlift_drake.workcell import build_workcell_model


@pytest.fixture(scope="module")
def study_and_scenario():
    return load_study(SCENARIOS_DIR / "study.yaml")


def test_preference_model_and_timing(study_and_scenario):
    study, scenario = study_and_scenario
    pm = study.preference
    short = UserConfig(name="s", height_m=1.60, top_height_offset_m=0.01, pace=0.9)
    tall = UserConfig(name="t", height_m=1.90)
    low = UserConfig(name="l", height_m=1.76, prefers_low_path=True)
    assert preferred_top_height_m(short, pm) == pytest.approx(
        pm.top_height_at_ref_m + pm.top_height_per_m * (1.60 - pm.ref_height_m) + 0.01)
    assert preferred_top_height_m(low, pm) == pytest.approx(pm.low_top_height_m)
    assert preferred_top_height_m(UserConfig(preferred_top_height_m=1.2), pm) == 1.2
    u_s, u_t = make_user(study, short, scenario.human), make_user(study, tall, scenario.human)
    assert u_s.arm_length_m == pytest.approx(pm.arm_length_ratio * 1.60)
    assert u_t.human.max_lead_m == pytest.approx(pm.lead_per_arm_length * pm.arm_length_ratio
                                                 * 1.90)
    assert u_s.human.pace == 0.9 and u_t.human.pace == scenario.human.pace
    assert u_s.human_params(123).seed == 123 and u_s.human.seed == scenario.human.seed
    # Lift over a chord at 1.0 m: clipped into [min_lift, max_lift].
    assert u_t.lift_m(1.0) == pytest.approx(u_t.top_height_m - 1.0)
    assert make_user(study, UserConfig(name="x", preferred_top_height_m=0.5),
                     scenario.human).lift_m(1.0) == pm.min_lift_m
    # Demo start/goal imprecision: per user, within the bound, above the poses.
    assert np.all(np.abs(u_s.demo_offset_start_m) <= pm.demo_offset_m)
    assert u_s.demo_offset_start_m[2] >= 0 and u_s.demo_offset_goal_m[2] >= 0
    assert not np.allclose(u_s.demo_offset_start_m, u_t.demo_offset_start_m)


def test_taught_demo_follows_the_users_preferred_height(study_and_scenario):
    study, scenario = study_and_scenario
    model = build_workcell_model(scenario.directives)
    ctx = model.plant.CreateDefaultContext()
    peaks = {}
    for cfg in (study.user("u01"), study.user("u12")):
        user = make_user(study, cfg, scenario.human)
        demo = teach_demo(user, model, study)
        assert demo.t_s[-1] == pytest.approx(user.demo_duration_s)
        z = []
        for q in demo.q[::10]:
            model.plant.SetPositions(ctx, q)
            z.append(model.tcp_frame.CalcPoseInWorld(ctx).translation()[2])
        peaks[cfg.name] = max(z)
        # The hand-guided path tops out at the user's preferred height (noise: a few mm).
        assert max(z) == pytest.approx(user.top_height_m, abs=0.02)
    assert peaks["u12"] > peaks["u01"] + 0.3
    # Same user, same seed: the same demo.
    user = make_user(study, study.user("u01"), scenario.human)
    a, b = teach_demo(user, model, study), teach_demo(user, model, study)
    assert np.array_equal(a.q, b.q)


def test_resample_polyline_equal_arc_length():
    p = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    r = resample_by_arc(p, 5)
    assert np.allclose(r, [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]])
