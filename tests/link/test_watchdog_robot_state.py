"""HardwareWatchdog with the robot-state channel (``hardware.robot_state_channel``): the robot's
flags hold, the hold is released only after a re-sync of measured and commanded positions, an
E-stop ends the run, and without the channel nothing changes."""

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import encode_ft, encode_robot_state, encode_status
from cowlift_drake.link.streams import MessageBatch
from cowlift_drake.link.watchdog import HardwareWatchdog, StreamLost

PERIOD = 0.004
Q = np.array([0.3, -0.2, 0.5, 0.0, 1.0, -0.4])
W = np.array([0.1, 0.2, 0.3, 1.0, 2.0, -30.0])
CLEAR = {"e_stop": 0.0, "in_error": 0.0, "motion_possible": 1.0, "contact_stop": 0.0,
         "safety_scale": 1.0, "sequence_gaps": 0.0, "ready": 1.0}


class RobotFeed:
    """A watchdog with the robot-state channel, its inputs set by the test each period."""

    def __init__(self, **cfg):
        self.cfg = HardwareConfig(robot_state_channel="COWLIFT_ROBOT_STATE", **cfg)
        self.dog = HardwareWatchdog(self.cfg, PERIOD, 6, robot_state=True)
        self.sim = Simulator(self.dog)
        self.ctx = self.sim.get_mutable_context()
        self.ports = [self.dog.GetInputPort(n) for n in
                      ("status_messages", "ft_messages", "robot_state_messages")]
        for port in self.ports:
            port.FixValue(self.ctx, Value(MessageBatch()))
        self.commanded = Q.copy()
        self.dog.GetInputPort("position_commanded").FixValue(self.ctx, self.commanded)
        self.seq = self.k = 0
        self.sim.Initialize()

    def run(self, duration_s, q=Q, flags=CLEAR, robot=True):
        end = self.ctx.get_time() + duration_s
        while self.ctx.get_time() < end - 1e-9:
            self.k += 1
            self.seq += 1
            u = self.k * 4000
            messages = ([encode_status(u, q, 0 * q, q, True)], [encode_ft(u, W)],
                        [encode_robot_state(u, flags)] if robot else [])
            for port, msgs in zip(self.ports, messages, strict=True):
                port.FixValue(self.ctx, Value(MessageBatch(
                    self.seq, tuple((0.0, m.encode()) for m in msgs))))
            self.dog.GetInputPort("position_commanded").FixValue(self.ctx, self.commanded)
            self.sim.AdvanceTo(self.ctx.get_time() + PERIOD)

    def fault(self):
        return self.dog.GetOutputPort("watchdog.fault").Eval(self.ctx)[0]

    def causes(self):
        return [(e.source, e.cause) for e in self.dog.events]


def test_a_contact_stop_holds_and_resumes_only_after_the_re_sync():
    f = RobotFeed(resume_after_s=0.1, resync_tolerance_rad=0.005)
    f.run(0.2)
    assert f.fault() == 0.0
    f.run(0.1, flags={**CLEAR, "contact_stop": 2.0, "motion_possible": 0.0, "ready": 0.0})
    assert f.fault() == 1.0
    assert ("robot", "contact_stop") in f.causes() and ("watchdog", "hold") in f.causes()
    hold = next(e for e in f.dog.events if e.cause == "hold")
    assert "robot contact_stop" in hold.detail and "robot motion_not_possible" in hold.detail
    # Flags clear, but the robot stands 20 mrad (J6) from the command: no resume.
    f.run(0.3, q=Q + np.r_[0, 0, 0, 0, 0, 0.02])
    assert f.fault() == 1.0
    sync = next(e for e in f.dog.events if e.cause == "out_of_sync")
    assert "0.0200 rad > hardware.resync_tolerance_rad = 0.005" in sync.detail
    # In sync: released after resume_after_s, not before.
    f.run(0.08)
    assert f.fault() == 1.0
    f.run(0.04)
    assert f.fault() == 0.0
    resume = f.dog.events[-1]
    assert resume.cause == "resume" and "re-synced" in resume.detail
    counters = f.dog.counters(f.ctx)
    assert counters["robot_state_accepted"] > 100 and counters["holds"] == 1


def test_an_e_stop_ends_the_run_and_a_silent_channel_holds():
    f = RobotFeed(resume_after_s=0.05)
    f.run(0.1)
    assert f.fault() == 0.0
    f.run(0.1, robot=False)                       # robot state stale (> status_timeout_s)
    assert f.fault() == 1.0 and ("robot_state", "stale") in f.causes()
    f.run(0.1)
    assert f.fault() == 0.0
    with pytest.raises(StreamLost) as info:
        f.run(0.02, flags={**CLEAR, "e_stop": 1.0, "in_error": 1.0, "motion_possible": 0.0})
    assert info.value.reason == "e_stop" and "E-stop" in info.value.detail
    assert f.dog.gave_up(f.ctx) == "e_stop" and f.fault() == 1.0


def test_an_invalid_robot_state_is_rejected_and_holds():
    f = RobotFeed(resume_after_s=0.05)
    f.run(0.1)
    f.run(0.02, flags={**CLEAR, "contact_stop": float("nan")})
    assert f.fault() == 1.0 and ("robot_state", "invalid") in f.causes()
