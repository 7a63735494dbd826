"""The return to the pick of ``cowlift session --hardware`` (:mod:`cowlift_drake.lab.return_motion`):
planned with BiTRRT on the scene's collision checker, re-timed within the limits, checked; a
robot position with no collision-free way back is refused before anything moves. (Its execution
over LCM against ``cowlift driver-sim``: ``tests/lab/test_session_hardware.py``.)"""

from __future__ import annotations

import numpy as np
import pytest

from cowlift_drake.errors import CowliftError
from cowlift_drake.lab.protocol import SessionError
from cowlift_drake.lab.return_motion import ReturnRefused, plan_return
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.collision import check_trajectory
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario


@pytest.fixture(scope="module")
def planner():
    return TransportPlanner(load_scenario(DEFAULT_SCENARIO))


def test_return_from_another_pick_is_timed_within_the_limits_and_collision_free(planner):
    q_from = planner.query(2).q_start   # the robot at section 3's pick
    back = plan_return(planner, q_from, 0, seed=3)
    q = back.timed.trajectory
    np.testing.assert_allclose(q.value(0).ravel(), q_from, atol=1e-9)
    np.testing.assert_allclose(q.value(q.end_time()).ravel(), planner.query(0).q_start,
                               atol=1e-9)
    summary = back.summary()
    assert summary["transport"] == "return_to_section_1" and summary["planner"] == "bitrrt"
    assert summary["max_joint_speed_ratio"] <= 1.0
    assert summary["max_tcp_speed_m_s"] <= planner.limits.tcp_speed_m_s
    assert back.collision.collision_free
    assert check_trajectory(planner.checker, q).collision_free   # re-checked independently
    # at rest at both ends (a motion that starts and stops, TOPPRA from and to zero velocity)
    v = q.MakeDerivative()
    assert np.abs(v.value(0)).max() < 1e-6
    assert np.abs(v.value(q.end_time())).max() < 1e-6


def test_return_from_a_colliding_position_is_refused_before_anything_moves(planner):
    q_from = planner.query(0).q_start.copy()
    q_from[1] += np.radians(40)   # the shoulder down into the table
    assert not planner.checker.CheckConfigCollisionFree(q_from)
    with pytest.raises(ReturnRefused) as info:
        plan_return(planner, q_from, 0, seed=3)
    message = str(info.value)
    assert "no collision-free return" in message and "section_1" in message
    assert "resume the session" in message and "\n" not in message
    assert isinstance(info.value, SessionError) and isinstance(info.value, CowliftError)
