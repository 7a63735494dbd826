"""Stream Motion bridge pieces without processes: the shaper, the robot-state encoding, the RMI
client against the fake's RMI responder (real TCP on loopback)."""

import socket

import numpy as np
import pytest

from cowlift_drake.devices.fanuc import stream_motion as sm
from cowlift_drake.devices.fanuc.bridge import (
    ROBOT_STATE_FIELDS,
    FanucBridge,
    FanucBridgeError,
    decode_robot_state,
    encode_robot_state,
)
from cowlift_drake.devices.fanuc.fake import FakeFanuc, FakeOptions
from cowlift_drake.devices.fanuc.rmi import RmiClient, RmiError, decode_line, encode_line
from cowlift_drake.devices.fanuc.shaping import JerkShaper
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.procs import SCENARIO

T = 0.004
V, A, J = np.array([1.4]), np.array([9.0]), np.array([225.0])


@pytest.fixture(scope="module")
def fake_start():
    """The default scenario and its first transport's start (the fake robot's home)."""
    scenario = load_scenario(SCENARIO)
    return scenario, TransportPlanner(scenario).query(0).q_start


def _diffs(q):
    v = np.diff(q) / T
    a = np.diff(v) / T
    return v, a, np.diff(a) / T


def test_a_feasible_setpoint_passes_the_shaper_unchanged():
    sh = JerkShaper(np.zeros(1), T, V, A, J)
    t = np.arange(0.0, 2.0, T)
    x = 0.15 * (1 - np.cos(np.pi * t / 2.0))
    out = np.array([sh.step(np.array([xi]))[0] for xi in x])
    np.testing.assert_allclose(out, x, atol=1e-12)
    assert sh.limited == 0


def test_a_shaper_that_tracks_from_a_state_passes_a_target_going_on_from_it_unchanged():
    """The fake's smoothing starts from its interpolator's state when a command exceeds the
    tables (:meth:`JerkShaper.track`): a target that goes on at the speed it had passes unchanged.
    Given the same state without its target history (``q``, ``v``, ``a`` set, the last target
    a stale one from before), the shaper feeds forward the stale target's jump and alters it."""
    v0 = 0.2
    target = [0.1 + v0 * T * k for k in range(1, 50)]
    fresh = JerkShaper(np.zeros(1), T, V, A, J)
    fresh.track(np.array([0.1]), np.array([v0]), np.zeros(1))
    out = [fresh.step(np.array([x]))[0] for x in target]
    np.testing.assert_allclose(out, target, atol=1e-12)
    assert fresh.limited == 0
    stale = JerkShaper(np.zeros(1), T, V, A, J)      # its last target: 0 at rest
    stale.q, stale.v, stale.a = np.array([0.1]), np.array([v0]), np.zeros(1)
    stale.step(np.array([target[0]]))
    assert stale.limited == 1


def test_a_step_is_shaped_within_speed_acceleration_and_jerk_and_settles():
    sh = JerkShaper(np.zeros(1), T, V, A, J)
    out = np.concatenate([[0.0], [sh.step(np.array([0.1]))[0] for _ in range(750)]])
    v, a, j = _diffs(out)
    assert np.max(np.abs(v)) <= V[0] + 1e-9
    assert np.max(np.abs(a)) <= A[0] + 1e-6
    assert np.max(np.abs(j)) <= J[0] + 1e-3
    assert abs(out[-1] - 0.1) < 1e-5 and np.max(out) - 0.1 < 0.01
    assert sh.limited > 0


def test_skipped_periods_are_coasted_at_the_last_velocity():
    sh = JerkShaper(np.zeros(1), T, V, A, J)
    for k in range(1, 50):
        sh.step(np.array([0.1 * k * T]))
    q, v = sh.q.copy(), sh.v.copy()
    sh.step(np.array([0.1 * 52 * T]), steps=3)          # two periods not answered
    # Two coasted periods at v, then one regular step at the new speed.
    np.testing.assert_allclose(sh.q, q + 2 * v * T + sh.v * T, atol=1e-12)
    assert abs(sh.v[0] - v[0]) < A[0] * T + 1e-12


def test_robot_state_round_trip_and_refusal():
    flags = {"e_stop": 1.0, "in_error": 1.0, "motion_possible": 0.0, "contact_stop": 2.0,
             "safety_scale": 0.5, "sequence_gaps": 3.0, "ready": 0.0, "bridge_end": 1.0}
    msg = encode_robot_state(1234, flags)
    assert list(msg.joint_name) == [*ROBOT_STATE_FIELDS, "bridge_end"]
    back = decode_robot_state(type(msg).decode(msg.encode()))
    assert back == flags
    # An older bridge's message without the optional flag: read as "serving" (0).
    old = encode_robot_state(1234, flags)
    old.joint_name, old.joint_position = old.joint_name[:-1], old.joint_position[:-1]
    old.num_joints -= 1
    assert decode_robot_state(old) == {**flags, "bridge_end": 0.0}
    # A required flag missing: not a robot-state message.
    old.joint_name, old.joint_position = old.joint_name[:-1], old.joint_position[:-1]
    old.num_joints -= 1
    assert decode_robot_state(old) is None


def test_rmi_lines_are_json_with_crlf():
    assert encode_line({"Command": "FRC_Abort"}) == b'{"Command":"FRC_Abort"}\r\n'
    assert decode_line(b'{"ErrorID":0}') == {"ErrorID": 0}
    with pytest.raises(RmiError, match="malformed"):
        decode_line(b"{nope")


def test_rmi_client_fails_clearly_without_a_controller():
    with socket.socket() as s:          # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(RmiError, match=f"cannot connect to 127.0.0.1:{port}"):
        RmiClient("127.0.0.1", port, timeout_s=0.5).connect()


def test_a_controller_period_other_than_the_stream_period_is_refused_before_the_bring_up():
    """One command per status: a scenario whose controller side runs at 8 ms behind a 4 ms
    stream is refused in one line naming both fields, before any connection (no controller is
    listening: a connection attempt would fail differently)."""
    scenario = load_scenario(SCENARIO, overrides=["simulation.controller_period_s=0.008",
                                                  "hardware.status_period_s=0.004"])
    with socket.socket() as s:          # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bridge = FanucBridge(scenario, "127.0.0.1", port=port, rmi_port=port,
                         lcm=_memq())
    try:
        with pytest.raises(FanucBridgeError) as info:
            bridge.bring_up()
    finally:
        bridge.sock.close()
    message = str(info.value)
    assert "\n" not in message
    assert ("simulation.controller_period_s is 8 ms but hardware.status_period_s is 4 ms"
            in message), message
    assert "set simulation.controller_period_s: 0.004" in message


def _memq():
    from pydrake.lcm import DrakeLcm

    return DrakeLcm("memq://")


def test_every_period_of_the_fake_controller_runs_exactly_its_own_plant_updates(fake_start):
    """A constant-velocity command for 1500 periods of 4 ms (6 s): the simulated robot moves by
    the same step in every period. Advancing the simulation to ``get_time() + T`` drifted by
    rounding and, at period 1005, ran a plant update a period late (a period with no motion,
    then one with two: a jolt the FT read as 180 N in ``dmp_v`` through the bridge)."""
    scenario, q0 = fake_start
    fake = FakeFanuc(scenario, None, partner=False, q_start=q0)
    try:
        speed = np.full(6, 0.05)                       # rad/s on every joint
        fake.moving_started = True
        steps = []
        q_prev = fake.measured_q()
        for k in range(1, 1501):
            fake.q_cmd = q0 + speed * k * fake.T
            fake._period_end()
            q = fake.measured_q()
            steps.append(float(np.max(np.abs(q - q_prev))))
            q_prev = q
        assert fake.sim_time() == pytest.approx(1500 * fake.T)
        steady = np.asarray(steps[250:])               # after the servo's transient
        nominal = 0.05 * fake.T
        assert np.all(np.abs(steady / nominal - 1.0) < 0.05), (
            int(np.argmax(np.abs(steady / nominal - 1.0))) + 250,
            float(steady.min() / nominal), float(steady.max() / nominal))
    finally:
        fake.rmi.close()
        fake.sock.close()


def test_the_command_computed_ahead_is_the_command_computed_on_arrival():
    """Two bridges, one computing each command after the previous send (the default), one
    computing it when its status arrives, get the same statuses (real UDP from this test) and
    the same controller commands (LCM, memq): they send the same bytes, through motion, a
    skipped status, a contact stop, its re-sync splice and the motion after it."""
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.devices.fanuc import stream_motion as sm
    from cowlift_drake.devices.fanuc.bridge import FanucBridge
    from cowlift_drake.devices.fanuc.fake import default_thresholds
    from cowlift_drake.link.protocol import encode_command
    from cowlift_drake.planning.timing import DEFAULT_JOINT_ACCELERATION_RAD_S2
    from cowlift_drake.planning.transport import TransportPlanner
    from cowlift_drake.scenario import load_scenario
    from tests.procs import SCENARIO

    scenario = load_scenario(SCENARIO, overrides=["hardware.fanuc.ready_hold_s=0.1"])
    q0 = TransportPlanner(scenario).query(0).q_start
    sides = []
    for ahead in (True, False):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        sink.settimeout(5.0)
        lcm = DrakeLcm("memq://")
        bridge = FanucBridge(scenario, "127.0.0.1", port=sink.getsockname()[1], lcm=lcm,
                             compute_ahead=ahead)
        # The bring-up's result, without a controller: tables, shaper, gate at q0.
        tables = default_thresholds(bridge.v_model, DEFAULT_JOINT_ACCELERATION_RAD_S2)
        f = bridge.fc.shaping_fraction
        bridge.shaper = JerkShaper(q0, bridge.T, f * np.radians(tables["velocity"]),
                                   f * np.radians(tables["acceleration"]),
                                   f * np.radians(tables["jerk"]))
        bridge.x = bridge.core.initial(q0)
        bridge.seq0, bridge.seq_last = 1, 0
        bridge.q_meas = bridge._q_prev = q0
        bridge._period_samples = None   # statuses come as fast as the test sends them
        sides.append((bridge, sink, lcm))
    pose = sides[0][0].status_pose.xyzwpr(q0)
    q_robot = q0.copy()
    sent = ([], [])
    seq = 0
    try:
        for k in range(800):
            seq += 2 if k == 200 else 1                  # status 201 never arrives
            contact = 330 <= k < 360
            status = (0 if contact else 1) | 4
            data = sm.encode_status(sm.Status(seq, status, 0, 2 if contact else 0, seq * 4,
                                              pose, list(np.degrees(q_robot)), [0.0] * 6))
            q_cmd = q0 + np.r_[0, 0, 0, 0, 0, 0.3 * (1 - np.cos(min(k, 500) * 0.004 * 2))]
            for (bridge, sink, lcm), out in zip(sides, sent, strict=True):
                lcm.Publish("COWLIFT_COMMAND", encode_command(k * 4000, q_cmd, True).encode())
                bridge.tick(sm.decode_status(data))
                out.append(sink.recv(2048))
            cmd = sm.decode_command(sent[0][-1])
            if cmd.do_motion and not contact:
                q_robot = np.radians(np.asarray(cmd.joints_deg[:6]))
    finally:
        for bridge, sink, _ in sides:
            bridge.sock.close()
            sink.close()
    assert sent[0] == sent[1]
    fast, slow = sides[0][0].report, sides[1][0].report
    assert fast.ahead_commands > 250 and slow.ahead_commands == 0
    assert fast.motion_commands == slow.motion_commands > 400
    causes = [e["cause"] for e in fast.events]
    assert causes == [e["cause"] for e in slow.events]
    assert "hold" in causes and "resume" in causes and "splice_done" in causes, causes
    assert fast.sequence_gaps == 1


def test_a_contact_stop_that_begins_while_the_fake_coasts_clears_to_ready(fake_start):
    """The fake's state machine, driven period by period over a real UDP socket as its peer:
    the command for one status is missing (the fake coasts) in the very period a contact stop
    begins; the bridge then answers every status with motion off while not ready. When the
    contact clears, the fake is ready again. (Before: the coast's start time survived the
    contact stop, so ready never came back, and the bridge never resumed: a flaky
    ``test_contact_stop_holds_and_resumes_and_an_e_stop_ends_the_session`` under load.)"""
    scenario, q0 = fake_start
    fake = FakeFanuc(scenario, None, FakeOptions(contact_stop=(0.095, 0.1)), partner=False,
                     q_start=q0)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    try:
        fake.peer = peer.getsockname()
        fake.program_running = fake.streaming = fake.ready = True
        joints = [*np.degrees(q0), 0.0, 0.0, 0.0]
        ready = []
        for k in range(100):                       # 0.4 s of 4 ms periods
            if k != 24:                             # period 24 (t = 0.096 s): no command
                fake._command(sm.Command(fake.seq, joints, do_motion=fake.ready))
            fake._period_end()
            ready.append(fake.ready)
        kinds = [e["kind"] for e in fake.report.events]
        assert "coast" in kinds and "contact_stop" in kinds and "contact_clear" in kinds, kinds
        assert not any(ready[25:48]) and all(ready[50:]), ready
        assert fake.report.alarms == []
    finally:
        peer.close()
        fake.rmi.close()
        fake.sock.close()


@pytest.mark.parametrize(("plant_step_s", "sampling_ms", "refused"),
                         [(0.008, 4, True), (0.004, 4, False), (0.004, 8, False)])
def test_the_fake_refuses_a_plant_step_longer_than_its_stream_period(
        fake_start, plant_step_s, sampling_ms, refused):
    """Each status carries one period's motion: a plant stepping every 8 ms behind a 4 ms
    stream would repeat every other position (and double the next step's measured speed), so
    the fake refuses it in one line naming the field and both periods; a plant step of the
    period or shorter is taken."""
    from cowlift_drake.errors import CowliftError

    _, q0 = fake_start
    scenario = load_scenario(SCENARIO, overrides=[f"plant.time_step={plant_step_s}"])
    options = FakeOptions(sampling_ms=sampling_ms)
    if refused:
        with pytest.raises(CowliftError) as info:
            FakeFanuc(scenario, None, options, partner=False, q_start=q0)
        message = str(info.value)
        assert "\n" not in message
        assert ("plant.time_step is 8 ms but the stream period is 4 ms: set plant.time_step "
                "to at most 4 ms") in message, message
        return
    fake = FakeFanuc(scenario, None, options, partner=False, q_start=q0)
    try:
        assert fake._substeps == round(sampling_ms * 1e-3 / plant_step_s)
    finally:
        fake.rmi.close()
        fake.sock.close()


def test_the_fake_refuses_a_plant_step_that_does_not_divide_its_stream_period(fake_start):
    """A 3 ms plant behind an 8 ms stream would hold 2 or 3 plant updates per period (uneven
    motion per status): refused in one line that says what to set."""
    from cowlift_drake.errors import CowliftError

    _, q0 = fake_start
    scenario = load_scenario(SCENARIO, overrides=["plant.time_step=0.003"])
    with pytest.raises(CowliftError) as info:
        FakeFanuc(scenario, None, FakeOptions(sampling_ms=8), partner=False, q_start=q0)
    message = str(info.value)
    assert "\n" not in message
    assert ("plant.time_step is 3 ms but the stream period is 8 ms: set plant.time_step to a "
            "whole fraction of the period (e.g. 8 or 4 ms)") in message, message


def test_the_fake_in_smooth_mode_executes_commands_within_its_tables_and_smooths_the_rest(
        fake_start):
    """Smooth mode (newer firmware, REFERENCE §7: commands that exceed the acceleration/jerk
    limits are smoothed): a J6 motion within the tables is executed exactly as commanded; a
    jump beyond them is followed within the tables (the executed v, a, j per period) until the
    interpolator has caught up, and from then on the commands are executed exactly again."""
    scenario, q0 = fake_start
    fake = FakeFanuc(scenario, None, FakeOptions(limit_mode="smooth"), partner=False,
                     q_start=q0)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    lim = {k: np.radians(fake.tables[k][5]) for k in ("velocity", "acceleration", "jerk")}
    try:
        fake.peer = peer.getsockname()
        fake.program_running = fake.streaming = fake.ready = True
        commanded, executed = [], []
        for k in range(750):                        # 3 s of 4 ms periods
            j6 = 0.05 * (1 - np.cos(min(k, 100) * T * np.pi / 0.4))   # within the tables
            if k >= 150:
                j6 += 0.02                           # a 20 mrad jump at t = 0.6 s
            q = q0.copy()
            q[5] += j6
            fake._command(sm.Command(fake.seq, [*np.degrees(q), 0.0, 0.0, 0.0],
                                     do_motion=True))
            commanded.append(q[5])
            executed.append(fake.q_cmd[5])
            fake._period_end()
        commanded, executed = np.array(commanded), np.array(executed)
        np.testing.assert_allclose(executed[:150], commanded[:150], atol=1e-9)
        assert np.max(np.abs(executed[150:160] - commanded[150:160])) > 1e-3   # smoothed
        np.testing.assert_allclose(executed[-50:], commanded[-50:], atol=1e-9)  # caught up
        v = np.diff(np.r_[q0[5], executed]) / T
        a = np.diff(np.r_[0.0, v]) / T
        j = np.diff(np.r_[0.0, a]) / T
        assert np.max(np.abs(v)) <= lim["velocity"] * (1 + 1e-6)
        assert np.max(np.abs(a)) <= lim["acceleration"] * (1 + 1e-6)
        assert np.max(np.abs(j[1:])) <= lim["jerk"] * (1 + 1e-6)
        assert 0 < fake.report.commands["smoothed"] < 500
        assert fake.report.alarms == []
    finally:
        peer.close()
        fake.rmi.close()
        fake.sock.close()
