"""The robot controller's safety speed scale (``safety_scale`` on the robot-state channel) caps σ
on the controller side: HardwareWatchdog (robot-state channel) → ``safety_scale`` → SigmaGate
(``sigma_cap``), in process, the robot states encoded as the bridge publishes them. A lower scale
brings σ down to it and a higher one lets it back up, both within the jerk-limited hold's
bounds (|σ̇| ≤ R, |σ̈| ≤ Q), never above 1, without a hold."""

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import encode_ft, encode_robot_state, encode_status
from cowlift_drake.link.streams import MessageBatch
from cowlift_drake.link.watchdog import HardwareWatchdog
from cowlift_drake.systems.sigma_gate import SigmaGate

PERIOD = 0.004
Q = np.array([0.3, -0.2, 0.5, 0.0, 1.0, -0.4])
W = np.array([0.1, 0.2, 0.3, 1.0, 2.0, -30.0])
CLEAR = {"e_stop": 0.0, "in_error": 0.0, "motion_possible": 1.0, "contact_stop": 0.0,
         "safety_scale": 1.0, "sequence_gaps": 0.0, "ready": 1.0}
#: The hold's bounds (|σ̇| ≤ R 1/s, |σ̈| ≤ Q 1/s², as hold_rates gives for a plan) and the
#: restart's slew rate r (1/s).
R, QR, SLEW = 3.0, 60.0, 2.5
STREAMS = ("status_messages", "ft_messages", "robot_state_messages")


class CappedLoop:
    """Watchdog (robot-state channel) and SigmaGate (σ_in = 1), wired as in the hardware loop;
    the test feeds one status, FT reading and robot state per period."""

    def __init__(self):
        cfg = HardwareConfig(robot_state_channel="COWLIFT_ROBOT_STATE", resume_after_s=0.1)
        builder = DiagramBuilder()
        self.dog = builder.AddSystem(HardwareWatchdog(cfg, PERIOD, 6, robot_state=True))
        self.gate = builder.AddSystem(SigmaGate(PERIOD, SLEW, hold_rate_per_s=R,
                                                hold_accel_per_s2=QR))
        one = builder.AddSystem(ConstantVectorSource([1.0]))
        builder.Connect(one.get_output_port(), self.gate.GetInputPort("sigma"))
        builder.Connect(self.dog.GetOutputPort("watchdog.fault"), self.gate.GetInputPort("fault"))
        builder.Connect(self.dog.GetOutputPort("safety_scale"),
                        self.gate.GetInputPort("sigma_cap"))
        for name in (*STREAMS, "position_commanded"):
            builder.ExportInput(self.dog.GetInputPort(name), name)
        self.diagram = builder.Build()
        self.sim = Simulator(self.diagram)
        self.ctx = self.sim.get_mutable_context()
        for name in STREAMS:
            self.diagram.GetInputPort(name).FixValue(self.ctx, Value(MessageBatch()))
        self.diagram.GetInputPort("position_commanded").FixValue(self.ctx, Q)
        self.k = 0
        self.sim.Initialize()
        self.sigma: list[float] = []
        self.fault: list[float] = []

    def run(self, duration_s: float, scale: float) -> None:
        gate_ctx = self.gate.GetMyContextFromRoot(self.ctx)
        dog_ctx = self.dog.GetMyContextFromRoot(self.ctx)
        for _ in range(round(duration_s / PERIOD)):
            self.k += 1
            u = self.k * 4000
            messages = (encode_status(u, Q, 0 * Q, Q, True), encode_ft(u, W),
                        encode_robot_state(u, {**CLEAR, "safety_scale": scale}))
            for name, msg in zip(STREAMS, messages, strict=True):
                self.diagram.GetInputPort(name).FixValue(self.ctx, Value(MessageBatch(
                    self.k, ((0.0, msg.encode()),))))
            self.sim.AdvanceTo(self.k * PERIOD + 0.5 * PERIOD)    # the update at k T has run
            self.sigma.append(self.gate.GetOutputPort("sigma").Eval(gate_ctx)[0])
            self.fault.append(self.dog.GetOutputPort("watchdog.fault").Eval(dog_ctx)[0])


def _rates(sigma):
    d1 = np.diff(sigma) / PERIOD
    return d1, np.diff(d1) / PERIOD


def test_the_safety_scale_caps_sigma_within_the_hold_limits_and_releases_it():
    loop = CappedLoop()
    loop.run(1.0, 1.0)                       # the start (held until fresh data), then σ = 1
    assert loop.sigma[-1] == 1.0
    k_cap = len(loop.sigma)
    loop.run(1.0, 0.3)                       # the controller reduces its speed to 30 %
    capped = np.array(loop.sigma[k_cap:])
    scale = float(np.float32(0.3))           # as carried on the wire (lcmt_robot_state: float)
    assert capped[-1] == scale and np.all(capped >= scale - 1e-12)
    # Not a step: about 1/R + R/Q to come down, at |σ̇| ≤ R and |σ̈| ≤ Q.
    settle_s = (np.argmax(capped <= scale + 1e-12) + 1) * PERIOD
    assert 0.7 / R < settle_s < 1.0 / R + 2.0 * R / QR + 0.05, settle_s
    k_up = len(loop.sigma)
    loop.run(1.0, 1.5)                       # back up (a scale above 1 is 1)
    released = np.array(loop.sigma[k_up:])
    assert released[-1] == 1.0 and np.all(released <= 1.0)
    rise_s = (np.argmax(released >= 1.0) + 1) * PERIOD
    assert 0.7 * 0.7 / SLEW < rise_s < 0.7 / SLEW + 2.0 * SLEW / QR + 0.05, rise_s
    # The whole run: within the jerk-limited hold's bounds, and never a hold.
    rate, accel = _rates(np.array(loop.sigma))
    assert np.max(np.abs(rate)) <= R * (1 + 1e-9), np.max(np.abs(rate))
    assert np.max(np.abs(accel)) <= QR * (1 + 1e-6), np.max(np.abs(accel))
    assert not any(loop.fault[k_cap:])
    events = [(e.source, e.cause, e.detail) for e in loop.dog.events]
    assert ("robot", "safety_scale", "the robot's safety speed scale is 0.30: σ capped at "
            "0.30") in events
    assert ("robot", "safety_scale", "the robot's safety speed scale is back to 1: σ "
            "uncapped") in events
    assert sum(e[1] == "hold" for e in events) == 0
    counters = loop.dog.counters(loop.ctx)
    assert counters["robot_safety_scale_min"] == pytest.approx(0.3, abs=1e-7)
    assert counters["robot_safety_scale"] == 1.5


def test_a_hold_during_the_cap_still_stops_and_the_restart_respects_the_cap():
    """A contact stop while capped at 0.5: σ → 0 (the hold), then back up to the cap, not 1."""
    loop = CappedLoop()
    loop.run(1.0, 0.5)
    assert loop.sigma[-1] == 0.5
    k_hold = len(loop.sigma)
    # Contact stop for 0.4 s, with the cap still reported.
    gate_ctx = loop.gate.GetMyContextFromRoot(loop.ctx)
    for _ in range(round(0.4 / PERIOD)):
        loop.k += 1
        u = loop.k * 4000
        flags = {**CLEAR, "safety_scale": 0.5, "contact_stop": 2.0, "motion_possible": 0.0,
                 "ready": 0.0}
        for name, msg in zip(STREAMS, (encode_status(u, Q, 0 * Q, Q, True), encode_ft(u, W),
                                       encode_robot_state(u, flags)), strict=True):
            loop.diagram.GetInputPort(name).FixValue(loop.ctx, Value(MessageBatch(
                loop.k, ((0.0, msg.encode()),))))
        loop.sim.AdvanceTo(loop.k * PERIOD + 0.5 * PERIOD)
        loop.sigma.append(loop.gate.GetOutputPort("sigma").Eval(gate_ctx)[0])
    assert loop.sigma[-1] == 0.0
    loop.run(1.0, 0.5)
    after = np.array(loop.sigma[k_hold:])
    assert after[-1] == 0.5 and np.max(after) <= 0.5
    rate, accel = _rates(np.array(loop.sigma))
    assert np.max(np.abs(rate)) <= R * (1 + 1e-9)
    assert np.max(np.abs(accel)) <= QR * (1 + 1e-6)


def test_without_the_robot_state_channel_the_scale_is_one():
    dog = HardwareWatchdog(HardwareConfig(), PERIOD, 6)
    ctx = dog.CreateDefaultContext()
    assert dog.GetOutputPort("safety_scale").Eval(ctx)[0] == 1.0
