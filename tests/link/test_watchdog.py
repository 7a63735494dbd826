"""HardwareWatchdog: acceptance and rejection of messages, ordering, plausible steps,
staleness, the latched hold and the give-up on a lost stream."""

import math

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import encode_ft, encode_status
from cowlift_drake.link.streams import MessageBatch
from cowlift_drake.link.watchdog import HardwareWatchdog, StreamLost

PERIOD = 0.004
Q = np.array([0.3, -0.2, 0.5, 0.0, 1.0, -0.4])
W = np.array([0.1, 0.2, 0.3, 1.0, 2.0, -30.0])
#: Joint speed limits for the plausibility rule (rad/s, the CRX-25iA model's).
VMAX = np.array([1.396, 1.396, 2.094, 3.142, 3.142, 3.142])


class Feed:
    """A watchdog whose input messages the test sets, stepped in simulated time: each step
    hands it a batch of encoded messages, as the station's ``LcmReceiver`` does."""

    def __init__(self, vmax=None, **cfg):
        self.cfg = HardwareConfig(**cfg)
        self.dog = HardwareWatchdog(self.cfg, PERIOD, 6, velocity_limits=vmax)
        self.sim = Simulator(self.dog)
        self.ctx = self.sim.get_mutable_context()
        self.status_port = self.dog.GetInputPort("status_messages")
        self.ft_port = self.dog.GetInputPort("ft_messages")
        self.seq = 0
        self.status_port.FixValue(self.ctx, Value(MessageBatch()))
        self.ft_port.FixValue(self.ctx, Value(MessageBatch()))
        self.k = 0
        self.sim.Initialize()

    def step(self, status=(), ft=()):
        """One period with these messages (lcmt objects) arriving."""
        self.seq += 1
        self.status_port.FixValue(self.ctx, Value(MessageBatch(
            self.seq, tuple((0.0, m.encode()) for m in status))))
        self.ft_port.FixValue(self.ctx, Value(MessageBatch(
            self.seq, tuple((0.0, m.encode()) for m in ft))))
        self.sim.AdvanceTo(self.ctx.get_time() + PERIOD)

    def status(self, utime, q=Q, num_joints=None):
        return encode_status(utime, q, 0.1 * q, q, self.cfg.fanuc_j3_convention,
                             num_joints=num_joints)

    def causes(self):
        return [(e.source, e.cause) for e in self.dog.events]

    def out(self, name):
        return np.array(self.dog.GetOutputPort(name).Eval(self.ctx), copy=True)

    def fault(self):
        return self.out("watchdog.fault")[0]

    def run(self, duration_s, q=Q, wrench=W, status=True, ft=True, num_joints=None):
        """Fresh messages every period for ``duration_s`` (unless switched off)."""
        end = self.ctx.get_time() + duration_s
        while self.ctx.get_time() < end - 1e-9:
            self.k += 1
            self.step([self.status(self.k * 4000, q, num_joints)] if status else (),
                      [encode_ft(self.k * 4000, wrench)] if ft else ())


def test_starts_holding_then_accepts_fresh_valid_data():
    f = Feed(resume_after_s=0.1)
    f.run(0.02)
    assert f.fault() == 1.0   # fresh data for less than resume_after_s
    f.run(0.12)
    assert f.fault() == 0.0 and f.out("ft.fault")[0] == 0.0
    np.testing.assert_allclose(f.out("position_measured"), Q, atol=1e-12)  # FANUC → URDF
    np.testing.assert_allclose(f.out("velocity_estimated"), 0.1 * Q, atol=1e-12)
    np.testing.assert_allclose(f.out("wrench"), W)
    np.testing.assert_allclose(f.out("state"), np.concatenate([Q, 0.1 * Q]), atol=1e-12)
    assert [e.cause for e in f.dog.events] == ["resume"]


def test_wrong_joint_count_is_rejected_held_and_logged():
    f = Feed(resume_after_s=0.1)
    f.run(0.2)
    f.run(0.02, q=Q + 0.5, num_joints=7)
    assert f.fault() == 1.0
    np.testing.assert_allclose(f.out("position_measured"), Q, atol=1e-12)  # last valid kept
    f.run(0.05)
    assert f.fault() == 1.0            # latched: fresh valid data for < 0.1 s
    f.run(0.1)
    assert f.fault() == 0.0
    causes = [(e.source, e.cause) for e in f.dog.events]
    assert ("status", "wrong_joint_count") in causes
    detail = next(e.detail for e in f.dog.events if e.cause == "wrong_joint_count")
    assert "7 joints, expected 6" in detail
    assert causes[-1] == ("watchdog", "resume")
    hold = next(e for e in f.dog.events if e.cause == "hold")
    assert hold.t_s == pytest.approx(0.2 + PERIOD, abs=1.5 * PERIOD)


def test_stall_holds_after_the_timeout_and_resumes():
    f = Feed(status_timeout_s=0.05, resume_after_s=0.25)
    f.run(0.3)
    assert f.fault() == 0.0
    f.run(0.04, status=False)           # within the timeout: no fault yet
    assert f.fault() == 0.0
    f.run(0.26, status=False)           # 300 ms without status
    assert f.fault() == 1.0
    stale = next(e for e in f.dog.events if e.cause == "stale")
    assert stale.source == "status" and 0.35 <= stale.t_s <= 0.36 + PERIOD
    f.run(0.2)
    assert f.fault() == 1.0
    f.run(0.08)
    assert f.fault() == 0.0
    resume = f.dog.events[-1]
    assert resume.cause == "resume" and resume.t_s == pytest.approx(0.6 + 0.25, abs=2 * PERIOD)


def test_nan_ft_is_a_fault_of_both_flags():
    f = Feed(resume_after_s=0.1)
    f.run(0.15)
    f.run(0.02, wrench=np.full(6, math.nan))
    assert f.out("ft.fault")[0] == 1.0 and f.fault() == 1.0
    np.testing.assert_allclose(f.out("wrench"), W)   # the NaN reading never gets out
    f.run(0.01)
    assert f.out("ft.fault")[0] == 0.0 and f.fault() == 1.0   # still latched
    assert ("ft", "non_finite") in [(e.source, e.cause) for e in f.dog.events]


def test_out_of_range_ft_only_flags_the_sensor():
    f = Feed(resume_after_s=0.05)
    f.run(0.1)
    saturated = W.copy()
    saturated[5] = -300.0
    f.run(0.02, wrench=saturated)
    assert f.out("ft.fault")[0] == 1.0 and f.fault() == 0.0
    np.testing.assert_allclose(f.out("wrench"), saturated)
    event = next(e for e in f.dog.events if e.cause == "out_of_range")
    assert "300.0 N" in event.detail


def test_set_initial_status_starts_without_a_hold():
    from cowlift_drake.link.protocol import DecodedStatus

    f = Feed()
    f.dog.set_initial_status(f.ctx, DecodedStatus(4000, Q, 0 * Q, Q), 4000, W)
    assert f.fault() == 0.0
    f.k = 1
    f.run(0.02)
    assert f.fault() == 0.0 and f.dog.events == []
    counters = f.dog.counters(f.ctx)
    assert counters["status_received"] == 1 + 5 and counters["status_missing"] == 0


# ---- issue 13: ordering, plausible steps, complete counting, lost streams --------------------

def _started(**cfg):
    """A watchdog fed 0.3 s of fresh data (not holding), with the plausibility rule on."""
    f = Feed(vmax=VMAX, resume_after_s=0.1, **cfg)
    f.run(0.3)
    assert f.fault() == 0.0
    return f


def test_replayed_status_is_not_fresh_and_holds_once_stale():
    f = _started(status_timeout_s=0.05)
    k0 = f.k
    old = [f.status(4000 * (k0 - 1), Q + 0.01), f.status(4000 * k0, Q + 0.01)]
    t0 = f.ctx.get_time()
    for j in range(30):   # 120 ms of a bridge replaying its last two messages
        f.k += 1
        f.step([old[j % 2]], [encode_ft(4000 * f.k, W)])
    assert f.fault() == 1.0
    np.testing.assert_allclose(f.out("position_measured"), Q, atol=1e-12)   # never taken up
    f.dog.flush_log(f.ctx)   # the last period's messages are logged by the next publish event
    stale = next(e for e in f.dog.events if e.cause == "stale")
    assert stale.source == "status"
    assert t0 + 0.05 <= stale.t_s <= t0 + 0.05 + 2 * PERIOD
    replays = [e for e in f.dog.events if e.cause == "replayed"]
    assert len(replays) == 30   # every one logged with its time
    assert replays[0].t_s == pytest.approx(t0 + PERIOD, abs=1e-9)
    assert f"utime {4000 * (k0 - 1)} µs is not newer than the newest {4000 * k0} µs" in (
        replays[0].detail)
    counters = f.dog.counters(f.ctx)
    assert counters["status_ignored"] == 30 and counters["status_replayed"] == 30
    assert counters["status_accepted"] == k0
    f.run(0.2)   # fresh data again (a 30-message gap in the sequence)
    assert f.fault() == 0.0 and f.dog.counters(f.ctx)["status_missing"] == 30


def test_reordered_pair_uses_the_newest_counts_no_loss_and_is_logged():
    f = _started()
    k = f.k
    t0 = f.ctx.get_time()
    # Within one period, k+2 arrives before k+1; then k+4 before k+3 across two periods.
    f.step([f.status(4000 * (k + 2), Q + 0.001), f.status(4000 * (k + 1), Q + 0.0005)],
           [encode_ft(4000 * (k + 1), W)])
    np.testing.assert_allclose(f.out("position_measured"), Q + 0.001, atol=1e-12)
    f.step([f.status(4000 * (k + 4), Q + 0.002)], [encode_ft(4000 * (k + 2), W)])
    f.step([f.status(4000 * (k + 3), Q + 0.0015)], [encode_ft(4000 * (k + 3), W)])
    np.testing.assert_allclose(f.out("position_measured"), Q + 0.002, atol=1e-12)
    f.k = k + 4
    f.run(0.05)
    late = [e for e in f.dog.events if e.cause == "out_of_order"]
    assert [round((e.t_s - t0) / PERIOD) for e in late] == [1, 3]
    assert "not received before" in late[0].detail
    counters = f.dog.counters(f.ctx)
    assert counters["status_missing"] == 0 and counters["status_late"] == 2
    assert counters["status_out_of_order"] == 2 and counters["status_ignored"] == 2
    # The newest data was always there: no hold.
    assert f.fault() == 0.0 and "hold" not in [c for _, c in f.causes()]


def test_every_message_of_a_period_is_taken_and_counted():
    f = Feed(vmax=VMAX)
    for k in range(1, 101):   # 3 status messages per period
        f.step([f.status(4000 * (3 * k + j), Q + 1e-5 * (3 * k + j)) for j in range(3)],
               [encode_ft(10000 * k, W)])
    counters = f.dog.counters(f.ctx)
    assert counters["status_accepted"] == counters["status_received"] == 300
    assert counters["status_missing"] == 0 and counters["ft_missing"] == 0
    np.testing.assert_allclose(f.out("position_measured"), Q + 1e-5 * 302, atol=1e-12)


def test_implausible_joint_step_holds_reports_and_the_next_plausible_message_resumes():
    f = _started()
    t0 = f.ctx.get_time()
    f.k += 1
    spike = 4000 * f.k
    f.step([f.status(spike, Q + np.r_[0.2, 0, 0, 0, 0, 0])], [encode_ft(spike, W)])
    assert f.fault() == 1.0
    np.testing.assert_allclose(f.out("position_measured"), Q, atol=1e-12)
    f.run(PERIOD)   # logged by the next publish event
    event = next(e for e in f.dog.events if e.cause == "implausible_step")
    assert event.source == "status" and event.t_s == pytest.approx(t0 + PERIOD, abs=1e-9)
    allowed = 2.0 * VMAX[0] * PERIOD + 0.002
    assert (f"joint_1 moved 0.2000 rad in 4.0 ms (utime {spike} µs) since the last accepted "
            f"status; at most {allowed:.4f} rad is plausible") in event.detail
    hold = next(e for e in f.dog.events if e.cause == "hold")
    assert "status implausible_step" in hold.detail
    f.run(0.085)               # the next message is plausible again: accepted ...
    assert f.fault() == 1.0    # ... but the hold lasts resume_after_s
    f.run(0.02)
    assert f.fault() == 0.0
    counters = f.dog.counters(f.ctx)
    assert counters["status_implausible"] == 1 and counters["status_rejected"] == 1
    # A step within the bound (the robot at 1.5 × J1's limit) is taken.
    f.k += 1
    f.step([f.status(4000 * f.k, Q + np.r_[1.5 * VMAX[0] * PERIOD, 0, 0, 0, 0, 0])],
           [encode_ft(4000 * f.k, W)])
    assert f.dog.counters(f.ctx)["status_implausible"] == 1


def test_after_a_silent_gap_the_robots_motion_through_it_is_plausible():
    """A 300 ms stall of the status stream (FT still flowing) while J1 moves at 0.5 rad/s: the
    first fresh status is 0.15 rad away, more than the status timeout's worth of motion
    (2 × 1.396 rad/s × 50 ms + 2 mrad = 0.142 rad) but within what 300 ms allows. It is
    accepted; a 0.15 rad step after one period is not."""
    f = _started(status_timeout_s=0.05)
    for _ in range(75):   # 300 ms: FT only, the robot moving on
        f.k += 1
        f.step([], [encode_ft(4000 * f.k, W)])
    assert f.fault() == 1.0   # stale, holding
    f.k += 1
    moved = Q + np.r_[0.5 * 0.304, 0, 0, 0, 0, 0]
    f.step([f.status(4000 * f.k, moved)], [encode_ft(4000 * f.k, W)])
    np.testing.assert_allclose(f.out("position_measured"), moved, atol=1e-12)
    assert f.dog.counters(f.ctx)["status_implausible"] == 0
    f.run(0.2, q=moved)
    assert f.fault() == 0.0   # resumed
    f.k += 1
    f.step([f.status(4000 * f.k, moved + np.r_[0.15, 0, 0, 0, 0, 0])],
           [encode_ft(4000 * f.k, W)])
    assert f.dog.counters(f.ctx)["status_implausible"] == 1
    f.run(PERIOD, q=moved)
    event = next(e for e in f.dog.events if e.cause == "implausible_step")
    assert "× 4.0 ms + 0.002 rad): rejected" in event.detail, event.detail


def test_persistent_jump_stays_rejected_until_the_stream_is_given_up():
    f = _started(stream_give_up_s=0.5)
    t0 = f.ctx.get_time()
    with pytest.raises(StreamLost) as info:
        f.run(2.0, q=Q + np.r_[0, 0.3, 0, 0, 0, 0])
    lost = info.value
    assert lost.reason == "status_lost"
    assert lost.t_s == pytest.approx(t0 + 0.5, abs=2 * PERIOD)
    assert "last status message of any kind 0.000 s ago" in lost.detail
    assert f.fault() == 1.0
    causes = f.causes()
    assert ("status", "implausible_step") in causes and ("status", "lost") in causes
    assert f.dog.counters(f.ctx)["lost"] == "status_lost"


def test_lost_ft_stream_gives_up_with_its_reason_and_time():
    f = _started(stream_give_up_s=1.0)
    t0 = f.ctx.get_time()
    with pytest.raises(StreamLost) as info:
        f.run(3.0, ft=False)
    assert info.value.reason == "ft_lost"
    assert info.value.t_s == pytest.approx(t0 + 1.0, abs=2 * PERIOD)
    event = next(e for e in f.dog.events if e.cause == "lost")
    assert event.source == "ft" and event.t_s == pytest.approx(info.value.t_s)
    assert "no accepted FT message for 1 s" in event.detail and "last accepted 1.00" in event.detail
    assert "last FT message of any kind 1.00" in event.detail
    stale = next(e for e in f.dog.events if e.cause == "stale")
    assert stale.source == "ft" and stale.t_s == pytest.approx(t0 + 0.05, abs=2 * PERIOD)


def test_a_stream_that_never_starts_is_lost_after_the_give_up_time():
    f = Feed(stream_give_up_s=0.3)
    with pytest.raises(StreamLost) as info:
        f.run(1.0, status=False)
    assert info.value.reason == "status_lost" and info.value.t_s == pytest.approx(0.3, abs=0.01)
    assert "last status message of any kind never" in info.value.detail


def test_give_up_time_is_validated():
    from cowlift_drake.errors import ScenarioError
    from cowlift_drake.link.config import validate_hardware_config

    validate_hardware_config(HardwareConfig(), duration_limit_s=60.0)
    with pytest.raises(ScenarioError, match=r"stream_give_up_s: 0\.05 s must exceed"):
        validate_hardware_config(HardwareConfig(stream_give_up_s=0.05))
    with pytest.raises(ScenarioError, match=r"must be shorter than simulation\.duration_limit_s"):
        validate_hardware_config(HardwareConfig(stream_give_up_s=60.0), duration_limit_s=60.0)
    with pytest.raises(ScenarioError, match="status_step_speed_factor"):
        validate_hardware_config(HardwareConfig(status_step_speed_factor=0.5))


def test_sequence_tracker_tells_late_from_replayed():
    from cowlift_drake.link.streams import SequenceTracker

    tr = SequenceTracker(0.004)
    kinds = [tr.classify(u) for u in (4000, 12000, 8000, 8000, 16000, 4000, 28000)]
    assert kinds == ["first", "in_order", "out_of_order", "replayed", "in_order", "replayed",
                     "in_order"]
    s = tr.stats
    assert (s.received, s.missing, s.late, s.replayed, s.out_of_order) == (7, 2, 1, 2, 3)
