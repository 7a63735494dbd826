"""The FT 300 bridge against the pty double, publishing on real (loopback) LCM.

The bridge runs in this process (its own thread), the double in another thread on the pty's
master side; a socket receiver takes every message the bridge publishes, with its arrival time.
"""

import threading
import time

import numpy as np
import pytest
from drake import lcmt_force_torque
from pydrake.lcm import DrakeLcm

from cowlift_drake.errors import ScenarioError
from cowlift_drake.hardware.config import Ft300Config, HardwareConfig, validate_hardware_config
from cowlift_drake.hardware.ft300_bridge import Ft300Bridge, SampleClock
from cowlift_drake.hardware.ft300_sim import ConstantWrench, Ft300Faults, Ft300Sim
from cowlift_drake.hardware.protocol import decode_ft, encode_status
from cowlift_drake.hardware.streams import UdpmReceiver
from tests.hardware.procs import REALTIME_PRIORITY, unique_url
from tests.hardware.test_watchdog import PERIOD, Feed, Q

W = np.array([0.5, -0.25, 0.125, 10.0, -20.0, 30.0])   # [τ; f], N·m and N


class Run:
    """A bridge on the double's port for ``duration_s``, every published message received."""

    def __init__(self, sim: Ft300Sim, duration_s: float, port=None, **ft300):
        self.url = unique_url()
        # The bridge loop at SCHED_FIFO as on a control PC (the double's thread too: the whole
        # process; refused → normal priority), so that this shared VM's load disturbs it less.
        self.cfg = HardwareConfig(lcm_url=self.url, ft300=Ft300Config(**ft300),
                                  realtime_priority=REALTIME_PRIORITY)
        validate_hardware_config(self.cfg)
        self.rx = UdpmReceiver(self.url, ["COWLIFT_FT"])
        self.rx.start()
        self.bridge = Ft300Bridge(self.cfg, port=port or sim.port_name, lcm=DrakeLcm(self.url))
        self.report = self.bridge.run(duration_s)
        time.sleep(0.05)
        got = self.rx.drain("COWLIFT_FT")
        self.rx.close()
        self.arrival = np.array([t for t, _ in got])
        self.msgs = [lcmt_force_torque.decode(p) for _, p in got]
        self.stamps = np.array([m.timestamp for m in self.msgs], dtype=np.int64)
        self.wrench = np.array([decode_ft(m) for m in self.msgs])


def test_bursts_and_split_frames_lose_no_frame():
    def ramp(t):   # Fx: 2 counts per frame
        return np.array([0.0, 0.0, 0.0, 2.0 * t, 0.0, 0.0])

    faults = Ft300Faults(burst_ms=16.0, split_every=3, stalls=[(1.2, 100.0)])
    with Ft300Sim(ramp, faults) as sim:
        run = Run(sim, 1.6)
    r = run.report
    sent = sim.counts.frames_sent
    assert sent > 100 and sim.counts.splits_injected > 30, sent
    # Every frame the double sent reached LCM, once, in order, at 100 Hz sample-clock stamps.
    assert r.frames_published == r.parser["frames"] == sent == len(run.msgs)
    assert np.all(np.diff(run.stamps) == 10_000), np.unique(np.diff(run.stamps))
    steps = np.round(np.diff(run.wrench[:, 3]) * 100).astype(int)
    assert set(steps) <= {1, 2, 3}, set(steps)            # none lost (4), none repeated (0)
    # The 16 ms latency timer delivered them in bursts: some reads carried two frames.
    assert np.any(np.diff(run.arrival) < 0.002)
    assert r.parser["crc_errors"] == r.parser["resyncs"] == 0
    assert r.firmware.startswith("F") and r.firmware_ok and r.serial_number == "SIM00042"
    assert r.latency_timer["set"] is False and "latency_timer" in r.latency_timer["detail"]
    assert r.gaps >= 1          # the final stall


def test_crc_errors_garbage_saturation_and_the_mounting_rotation():
    # Every 15th frame corrupted, noise before every 22nd: never in one out-of-sync episode
    # within a stream (k < 286), so each is one resync.
    faults = Ft300Faults(crc_error_every=15, garbage_every=22, saturate=[(0.8, 0.2)],
                         stalls=[(1.2, 100.0)])
    rpy = [0.0, 30.0, 90.0]
    with Ft300Sim(ConstantWrench(W), faults, mounting_rpy_deg=rpy) as sim:
        run = Run(sim, 1.6, mounting_rpy_deg=rpy)
    p, c = run.report.parser, sim.counts
    assert p["crc_errors"] == c.crc_errors_injected >= 4
    assert p["resyncs"] == c.crc_errors_injected + c.garbage_injected
    assert run.report.frames_published == c.frames_sent - c.crc_errors_injected
    # Rotated back into the model's frame: the double's model-frame wrench (quantized), except
    # while the physical Fx saturates (327.67 N, rotated into the model's frame).
    normal = np.all(np.abs(run.wrench - W) < 0.02, axis=1)
    assert p["saturated"] == run.report.frames_published - normal.sum() >= 15
    assert np.max(np.abs(run.wrench[~normal, 3:]), axis=1).min() > 100
    np.testing.assert_allclose(run.wrench[normal], np.tile(W, (normal.sum(), 1)), atol=0.01)
    # A frame lost to a CRC error leaves its slot empty: the controller counts it missing.
    steps = np.diff(run.stamps)
    # (a corrupted last frame before the final stall has no successor to show its slot)
    hidden = 1 if c.frames_sent % 15 == 0 else 0
    assert np.sum(steps == 20_000) == c.crc_errors_injected - hidden
    assert set(steps) <= {10_000, 20_000}


def test_stall_holds_the_controller_and_the_stream_resumes():
    """A 300 ms stall: the bridge publishes nothing, restarts the stream, frames flow again;
    the controller's watchdog, fed the messages as they arrived, holds and releases."""
    stall = (0.8, 0.3)
    with Ft300Sim(ConstantWrench(W), Ft300Faults(stalls=[stall])) as sim:
        run = Run(sim, 2.1)
    r = run.report
    assert r.gaps >= 1 and r.stream_restarts >= 1 and sim.counts.stream_starts >= 2
    gaps = np.diff(run.arrival)
    assert 0.25 <= gaps.max() <= 1.2, gaps.max()
    after = run.arrival > run.arrival[np.argmax(gaps)] + 0.1
    assert after.sum() > 50     # the stream resumed (~1 s of frames after it)

    # The controller side: a watchdog fed fresh status every 4 ms and these FT messages at
    # their arrival times (relative), in 4 ms batches.
    feed = Feed(resume_after_s=0.1, ft_timeout_s=0.1)
    t0 = run.arrival[0]
    rel = run.arrival - t0
    faults = []
    k, i = 0, 0
    while k * PERIOD < rel[-1]:
        k += 1
        batch = []
        while i < len(rel) and rel[i] < k * PERIOD:
            batch.append(run.msgs[i])
            i += 1
        feed.step([encode_status(k * 4000, Q, 0 * Q, Q, True)], batch)
        faults.append((k * PERIOD, feed.fault(), feed.out("ft.fault")[0]))
    faults = np.array(faults)
    stall_start = rel[np.argmax(gaps)]          # the last frame before the stall
    stall_end = rel[np.argmax(gaps) + 1]
    during = (faults[:, 0] > stall_start + 0.11) & (faults[:, 0] < stall_end)
    assert during.sum() > 30 and np.all(faults[during, 1] == 1.0) and np.all(
        faults[during, 2] == 1.0)
    # Released once fresh data flowed for resume_after_s (within 0.5 s of the stall's end, even
    # if this shared VM delays another message now and then).
    released = faults[(faults[:, 0] > stall_end) & (faults[:, 1] == 0.0), 0]
    assert len(released) > 20 and released[0] < stall_end + 0.5, released[:3]
    assert ("ft", "stale") in feed.causes()


def test_hangup_reopens_the_port_with_back_off(tmp_path):
    link = tmp_path / "ttyFT"
    with Ft300Sim(ConstantWrench(W), Ft300Faults(hangups=[0.6], hangup_s=0.3),
                  link=link) as sim:
        run = Run(sim, 2.0, port=str(link), backoff_initial_s=0.05)
    r = run.report
    assert sim.counts.hangups == 1 and r.reopens >= 1
    assert any("reopening" in e["error"] for e in r.errors)
    gaps = np.diff(run.arrival)
    assert 0.25 <= gaps.max() <= 1.5
    assert np.sum(run.arrival > run.arrival[np.argmax(gaps)] + 0.05) > 50   # frames again
    assert r.stream_starts >= 2


def test_sample_clock_keeps_stamps_through_latency_and_follows_drift():
    clock = SampleClock(0.01, threshold_s=0.025)
    rng = np.random.default_rng(0)
    # Arrivals with up to 20 ms of latency (bursts, scheduling), one 60 ms spike: no re-anchor.
    t = np.arange(300) * 10_000 + rng.uniform(0, 20_000, 300)
    t[150] += 60_000
    stamps = [clock.stamp(int(a)) for a in np.maximum.accumulate(t)]
    assert clock.reanchors == 0 and set(np.diff(stamps)) == {10_000}
    # A sensor clock 1 % slow: frames 10.1 ms apart; the stamps follow, never out of step.
    clock = SampleClock(0.01, threshold_s=0.025)
    stamps = [clock.stamp(int(k * 10_100 + 1_000)) for k in range(1000)]
    steps = np.diff(stamps)
    assert clock.reanchors >= 2 and steps.min() > 5_000 and steps.max() < 15_000
    assert abs(stamps[-1] - 999 * 10_100) < 30_000 + 1_000
    # A gap: the next stream anchors at its arrival.
    clock.restart()
    assert clock.stamp(int(2e7)) == int(2e7)


def test_ft300_fields_are_validated():
    with pytest.raises(ScenarioError, match=r"hardware.ft300.backoff_max_s"):
        validate_hardware_config(HardwareConfig(ft300=Ft300Config(backoff_initial_s=3.0)))
    with pytest.raises(ScenarioError, match=r"hardware.ft300.port"):
        validate_hardware_config(HardwareConfig(ft300=Ft300Config(port=" ")))


def test_missing_port_reopens_until_the_end_and_reports_it(tmp_path):
    url = unique_url()
    cfg = HardwareConfig(lcm_url=url, ft300=Ft300Config(backoff_initial_s=0.05,
                                                        backoff_max_s=0.2))
    bridge = Ft300Bridge(cfg, port=str(tmp_path / "nothing"), lcm=DrakeLcm(url))

    def stop_after_three_reopens():
        # Watches the bridge rather than the clock: on a loaded machine the run may start late.
        deadline = time.monotonic() + 20.0
        while bridge.report.reopens < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        bridge.stop_requested = True

    watcher = threading.Thread(target=stop_after_three_reopens)
    watcher.start()
    report = bridge.run(30.0)
    watcher.join()
    assert report.stop_reason == "signal" and report.frames_published == 0
    assert report.reopens >= 3 and "nothing" in report.errors[0]["error"]
    # The back-off is honoured: no more reopens than one per initial back-off interval.
    assert report.reopens <= 1 + report.wall_time_s / 0.05, (report.reopens, report.wall_time_s)


def test_a_drifting_sensor_clock_is_followed_without_faking_gaps():
    """The double's clock 3 % slow (a frame every 10.3 ms): the stamps re-anchor towards the
    host clock and never step by 1.5 periods or more (no fake loss)."""
    with Ft300Sim(ConstantWrench(W), Ft300Faults(stalls=[(2.2, 100.0)]),
                  clock_ppm=30_000) as sim:
        run = Run(sim, 2.4)
    steps = np.diff(run.stamps)
    assert run.report.reanchors >= 1 and run.report.gaps == 1      # the final stall only
    assert steps.min() > 5_000 and steps.max() < 15_000
    # Later than the bare sample clock by at least one threshold: the drift was followed ...
    assert run.stamps[-1] - (run.stamps[0] + 10_000 * (len(run.stamps) - 1)) >= 25_000
    # ... and the lag stays bounded by the threshold, the drift within the 1 s judging window
    # (30 ms) and a transport latency allowance.
    lag = run.arrival * 1e6 - run.stamps
    assert lag.max() < 25_000 + 30_000 + 20_000, lag.max()
