"""DriverCommandGate: the bridge's command checks and its jitter-buffered execution."""

import numpy as np
from drake import lcmt_iiwa_command
from pydrake.systems.analysis import Simulator

from cowlift_drake.devices.driver_sim import DriverCommandGate
from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import encode_command

T_CMD = 0.004
Q0 = np.array([0.5, 0.1, 0.2, 0.0, -1.0, 0.3])
LOWER, UPPER = np.full(6, -3.0), np.full(6, 3.0)
V_MAX = np.full(6, 1.0)


def _gate(**cfg):
    gate = DriverCommandGate(Q0, LOWER, UPPER, V_MAX, T_CMD, HardwareConfig(**cfg),
                             update_period_s=0.001)
    sim = Simulator(gate)
    ctx = sim.get_mutable_context()
    port = gate.GetInputPort("command_message")
    port.FixValue(ctx, lcmt_iiwa_command())      # nothing received yet
    gate.set_initial_position(ctx, Q0)
    sim.Initialize()
    return gate, sim, ctx, port


def _setpoint(gate, ctx):
    return np.array(gate.GetOutputPort("position").Eval(ctx), copy=True)


def test_rejects_unsafe_commands_with_their_cause():
    gate, sim, ctx, port = _gate()
    t = 0.0
    sent = [
        (0, Q0, None),                                       # accepted (start)
        (4000, Q0 + 0.002, None),                            # 0.5 rad/s: accepted
        (8000, Q0 + 0.002 + np.r_[0.01, 0, 0, 0, 0, 0], "joint 1 would move at 2.500"),
        (12000, np.r_[3.5, Q0[1:]], "joint 1 command 3.5000 rad is beyond its limits"),
        (16000, np.r_[Q0[:5], np.nan], "non-finite"),
        (20000, "7 joints", "7 joints, expected 6"),
        (24000, Q0 + 0.004, None),                           # 0.002 rad in 8 ms: accepted
    ]
    for utime, q, _ in sent:
        if isinstance(q, str):
            msg = encode_command(utime, np.r_[Q0, 0.0], True)
        else:
            msg = encode_command(utime, q, True)
        port.FixValue(ctx, msg)
        t += 0.004
        sim.AdvanceTo(t)
    counts = gate.counts(ctx)
    assert counts["received"] == 7 and counts["accepted"] == 3 and counts["rejected"] == 4
    reasons = [e.detail for e in gate.events]
    for (_, _, expected), reason in zip([s for s in sent if s[2]], reasons, strict=True):
        assert expected in reason
    assert all(e.source == "driver" and e.cause == "rejected_command" for e in gate.events)
    sim.AdvanceTo(t + 0.05)   # past the buffer: the setpoint is the last accepted command
    np.testing.assert_allclose(_setpoint(gate, ctx), Q0 + 0.004, atol=1e-12)


def test_jitter_buffer_gives_a_steady_setpoint_from_a_jittery_lossy_stream():
    gate, sim, ctx, port = _gate(driver_buffer_s=0.012)
    rate = np.array([0.25, -0.1, 0.05, 0.0, 0.2, -0.25])     # rad/s, constant
    rng = np.random.default_rng(3)
    arrivals, last = [], 0.0
    for k in range(400):
        # 2–8 ms in flight (in order, so several may arrive in one tick); every fifth is lost.
        last = max(last, k * T_CMD + 0.002 + rng.uniform(0.0, 0.006))
        if k % 5 != 3:
            arrivals.append((last, k))
    samples = []
    t_next_sample = 0.3005   # between two 1 ms updates, so every sample sees 4 of them
    for arrival, k in arrivals:
        while t_next_sample < arrival:
            sim.AdvanceTo(t_next_sample)
            samples.append(_setpoint(gate, ctx))
            t_next_sample += T_CMD
        sim.AdvanceTo(arrival)
        port.FixValue(ctx, encode_command(round(k * T_CMD * 1e6), Q0 + rate * k * T_CMD, True))
    steps = np.diff(np.array(samples), axis=0)
    ratio = steps[:, 0] / (rate[0] * T_CMD)
    np.testing.assert_allclose(steps[:, 1:] / steps[:, :1], np.tile(rate[1:] / rate[0],
                               (len(steps), 1)), atol=1e-9)      # always along the path
    # One command step per command period (within 3 %: the playback clock's regulation),
    # whatever the arrival jitter and losses: no stop-and-go (a hold gives 0, a catch-up 2).
    assert np.all(np.abs(ratio - 1.0) < 0.03), ratio
    assert gate.counts(ctx)["rejected"] == 0


def test_out_of_order_is_dropped_and_a_restart_starts_afresh():
    gate, sim, ctx, port = _gate()
    for k, (utime, q) in enumerate([(0, Q0), (4000, Q0 + 0.001), (2000, Q0 + 0.0005),
                                    (9_000_000, Q0 + 0.001), (9_004_000, Q0 + 0.002)]):
        port.FixValue(ctx, encode_command(utime, q, True))
        sim.AdvanceTo(0.004 * (k + 1))
    assert [e.detail.split(":")[-1].strip() for e in gate.events] == ["out of order"]
    port.FixValue(ctx, encode_command(100, Q0 + 0.003, True))   # a new controller run
    sim.AdvanceTo(0.1)
    assert len(gate.events) == 1
    np.testing.assert_allclose(_setpoint(gate, ctx), Q0 + 0.003, atol=1e-12)


def test_commands_moving_the_tcp_above_the_cap_are_rejected():
    from cowlift_drake.devices.driver_sim import TcpPoint
    from cowlift_drake.dmp.demo import load_demo
    from cowlift_drake.paths import DEFAULT_DEMO
    from cowlift_drake.workcell import build_workcell_model

    model = build_workcell_model()
    plant = model.plant
    tcp = TcpPoint(plant, model.tcp_frame, model.robot)
    q0 = load_demo(DEFAULT_DEMO).q[0]
    gate = DriverCommandGate(q0, plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(),
                             plant.GetVelocityUpperLimits(), T_CMD, HardwareConfig(),
                             update_period_s=0.004, tcp=tcp, tcp_speed_cap_m_s=0.25)
    sim = Simulator(gate)
    ctx = sim.get_mutable_context()
    port = gate.GetInputPort("command_message")
    port.FixValue(ctx, lcmt_iiwa_command())
    sim.Initialize()
    radius = np.linalg.norm(tcp(q0)[:2])
    step = 0.4 / radius * T_CMD          # joint 1 at ~0.4 m/s of TCP: under its joint limit
    assert step / T_CMD < plant.GetVelocityUpperLimits()[0]
    for k, q in enumerate([q0, q0 + np.r_[step, 0, 0, 0, 0, 0]]):
        port.FixValue(ctx, encode_command(4000 * k, q, True))
        sim.AdvanceTo(0.004 * (k + 1))
    assert gate.counts(ctx)["rejected"] == 1
    assert "the TCP would move at" in gate.events[0].detail
    assert "above the cap 0.250 m/s" in gate.events[0].detail
