"""The return to the pick of ``cowlift session --hardware`` (:mod:`cowlift_drake.lab.return_motion`):
planned with BiTRRT on the scene's collision checker, re-timed within the limits, checked; a
robot position with no collision-free way back is refused before anything moves, and the session
stays resumable. (Its execution over LCM against ``cowlift driver-sim``:
``tests/lab/test_session_hardware.py``.)"""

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


def test_session_refuses_the_return_and_stays_resumable(tmp_path):
    """``cowlift session --hardware`` resumed at a transport with the robot (a status stream on
    loopback LCM, the wire protocol of the bridges) in a position with no collision-free way
    back: the step is refused before anything moves (no command on the wire), with a marker,
    and stays undone."""
    import io
    import json
    import threading

    from drake import lcmt_iiwa_command
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.dmp.demo import load_demo, save_demo
    from cowlift_drake.lab.protocol import load_protocol
    from cowlift_drake.lab.session import Session, Terminal
    from cowlift_drake.link.config import hardware_config
    from cowlift_drake.link.protocol import encode_status
    from tests.lab.lsl_helpers import open_inlet, pull_all
    from tests.lab.session_helpers import write_protocol
    from tests.procs import scenario_file, unique_url

    url = unique_url()
    scenario_path = scenario_file(tmp_path, url)
    path, names = write_protocol(tmp_path, modes=("dmp",), transports=1, confirm=False,
                                 questionnaire="template")
    text = json.loads(path.read_text())
    text["scenario"] = str(scenario_path)
    path.write_text(json.dumps(text))
    protocol = load_protocol(path)
    scenario = load_scenario(scenario_path)
    folder = protocol.out / "R1" / "steps"
    # resumed after the rest and the teaching (their files as the session writes them)
    for step in ("rest", "teaching"):
        (folder / step).mkdir(parents=True)
        (folder / step / "done.json").write_text(json.dumps({"step": step, "run": 1}))
    save_demo(folder / "teaching" / "demo.csv", load_demo(scenario.demo_path))

    q = TransportPlanner(scenario).query(0).q_start.copy()
    q[1] += np.radians(40)   # the shoulder down into the table
    cfg = hardware_config(scenario)
    lcm = DrakeLcm(url)
    commands = []
    lcm.Subscribe(cfg.command_channel, commands.append)
    stop = threading.Event()

    def bridge():
        k = 0
        while not stop.wait(cfg.status_period_s):
            k += 1
            msg = encode_status(k * round(cfg.status_period_s * 1e6), q, np.zeros(6), q,
                                cfg.fanuc_j3_convention)
            lcm.Publish(cfg.status_channel, msg.encode())
            lcm.HandleSubscriptions(0)

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    out = io.StringIO()
    session = Session(protocol, "R1", hardware=True, terminal=Terminal(io.StringIO(""), out))
    markers = None
    try:
        with pytest.raises(ReturnRefused) as info:
            # the marker inlet opens at the first line after the outlets exist (the step's)
            def say(text, _say=session.term.say):
                nonlocal markers
                if markers is None and session.markers is not None:
                    markers = open_inlet(names["markers"])
                _say(text)

            session.term.say = say
            session.run()
    finally:
        stop.set()
        thread.join(timeout=5)
    message = str(info.value)
    assert message.startswith("step dmp_t1: no collision-free return") and "\n" not in message
    assert "away from the pick" in out.getvalue() and "press Enter" not in out.getvalue()
    assert not any(lcmt_iiwa_command.decode(m) for m in commands)   # nothing moved
    texts = [s[0] for s in pull_all(markers, 1)[0]]
    assert texts == ["fault source=return cause=no_path mode=dmp trial=1"], texts
    state = json.loads((protocol.out / "R1" / "session.json").read_text())
    assert state["done"] == ["rest", "teaching"] and len(state["runs"]) == 1
    assert not (folder / "dmp_t1" / "done.json").exists()
