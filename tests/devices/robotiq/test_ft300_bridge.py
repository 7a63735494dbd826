"""The FT 300 bridge against the pty double, publishing on real (loopback) LCM.

The bridge runs in this process (its own thread), the double in another thread on the pty's
master side; a socket receiver takes every message the bridge publishes, with its arrival time.
"""

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_force_torque
from pydrake.lcm import DrakeLcm

from cowlift_drake.devices.robotiq.ft300_bridge import (
    Ft300Bridge,
    PortError,
    PortMissing,
    SampleClock,
    check_port,
)
from cowlift_drake.devices.robotiq.ft300_fake import (
    ConstantWrench,
    Ft300Faults,
    Ft300Identity,
    Ft300Sim,
)
from cowlift_drake.errors import ScenarioError
from cowlift_drake.link.config import Ft300Config, HardwareConfig, validate_hardware_config
from cowlift_drake.link.protocol import decode_ft, encode_status
from cowlift_drake.link.streams import UdpmReceiver
from tests.link.test_watchdog import PERIOD, Feed, Q
from tests.procs import REALTIME_PRIORITY, unique_url

W = np.array([0.5, -0.25, 0.125, 10.0, -20.0, 30.0])   # [τ; f], N·m and N


class Run:
    """A bridge on the double's port for ``duration_s``, every published message received."""

    def __init__(self, sim: Ft300Sim, duration_s: float, port=None, wait_for_port=False,
                 **ft300):
        self.url = unique_url()
        # The bridge loop at SCHED_FIFO as on a control PC (the double's thread too: the whole
        # process; refused → normal priority), so that this shared VM's load disturbs it less.
        self.cfg = HardwareConfig(lcm_url=self.url, ft300=Ft300Config(**ft300),
                                  realtime_priority=REALTIME_PRIORITY)
        validate_hardware_config(self.cfg)
        self.rx = UdpmReceiver(self.url, ["COWLIFT_FT"])
        self.rx.start()
        self.bridge = Ft300Bridge(self.cfg, port=port or sim.port_name, lcm=DrakeLcm(self.url))
        self.report = self.bridge.run(duration_s, wait_for_port=wait_for_port)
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
    assert r.firmware == "FTS-3.0.2" and r.firmware_ok and r.serial_number == "DBL-4242"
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


def test_a_sensor_already_streaming_is_stopped_before_it_is_identified():
    """The double streams before any request (left streaming, as the ROS driver expects at
    connection): the bridge's 0xFF burst stops it, the identification reads the real
    registers, and the stream it starts delivers every frame."""
    with Ft300Sim(ConstantWrench(W), streaming_at_start=True) as sim:
        time.sleep(0.2)                      # frames already queued on the port
        run = Run(sim, 1.2)
    r = run.report
    # Its own stream, stopped by the burst, then the one the bridge started.
    assert sim.counts.stream_stops >= 1 and sim.counts.stream_starts == 2
    assert r.firmware == "FTS-3.0.2" and r.serial_number == "DBL-4242" and r.stream_starts == 1
    assert r.frames_published > 50 and r.gaps == 0 and r.reopens == 0
    np.testing.assert_allclose(run.wrench, np.tile(W, (len(run.wrench), 1)), atol=0.01)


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


def test_wait_for_port_checks_a_missing_port_with_back_off_until_the_end(tmp_path):
    """``wait_for_port``: a port that is not there at start is checked again with back-off
    (doubling from backoff_initial_s to backoff_max_s) until a signal; nothing is refused."""
    url = unique_url()
    cfg = HardwareConfig(lcm_url=url, ft300=Ft300Config(backoff_initial_s=0.05,
                                                        backoff_max_s=0.2))
    bridge = Ft300Bridge(cfg, port=str(tmp_path / "nothing"), lcm=DrakeLcm(url))

    def stop_after_three_checks():
        # Watches the bridge rather than the clock: on a loaded machine the run may start late.
        deadline = time.monotonic() + 20.0
        while bridge.report.port_checks < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        bridge.stop_requested = True

    watcher = threading.Thread(target=stop_after_three_checks)
    watcher.start()
    report = bridge.run(30.0, wait_for_port=True)
    watcher.join()
    assert report.stop_reason == "signal" and report.frames_published == 0
    assert report.port_checks >= 3 and report.reopens == 0
    # The back-off is honoured: 0.05 + 0.1 s before the third check at the earliest.
    assert report.port_wait_s >= 0.15 - 0.01, report.port_wait_s
    assert report.port_checks <= 1 + report.port_wait_s / 0.05, (report.port_checks,
                                                                 report.port_wait_s)


def test_wait_for_port_connects_when_the_link_appears(tmp_path):
    """The by-id case: the link to the sensor's tty appears 0.4 s after the start (as after a
    replug); the bridge, waiting, opens it and streams."""
    link = tmp_path / "usb-Robotiq_FT300-if00-port0"
    with Ft300Sim(ConstantWrench(W)) as sim:
        timer = threading.Timer(0.4, lambda: link.symlink_to(sim.port_name))
        timer.start()
        try:
            run = Run(sim, 1.6, port=str(link), wait_for_port=True, backoff_initial_s=0.05,
                      backoff_max_s=0.1)
        finally:
            timer.cancel()
    r = run.report
    assert r.port_checks >= 2 and 0.3 <= r.port_wait_s <= 1.2, (r.port_checks, r.port_wait_s)
    assert r.frames_published > 30 and r.reopens == 0 and r.firmware == "FTS-3.0.2"


def test_a_port_that_cannot_be_opened_at_start_is_refused(tmp_path):
    """Missing (without wait_for_port), a regular file, /dev/null, a directory: one
    PortError naming the port and what was expected; a path that exists but is not a terminal
    is refused at once even with wait_for_port."""
    url = unique_url()
    cfg = HardwareConfig(lcm_url=url)
    regular = tmp_path / "ttyUSB0"
    regular.write_text("")
    dangling = tmp_path / "by-id-link"
    dangling.symlink_to(tmp_path / "gone")
    cases = [(tmp_path / "nothing", False, PortMissing, "does not exist"),
             (dangling, False, PortMissing, "link to nothing"),
             (regular, True, PortError, "is a regular file, not a terminal"),
             (Path("/dev/null"), True, PortError, "a character device but not a terminal"),
             (tmp_path, True, PortError, "is a directory")]
    for port, wait, error, what in cases:
        bridge = Ft300Bridge(cfg, port=str(port), lcm=DrakeLcm(url))
        t0 = time.monotonic()
        with pytest.raises(error) as info:
            bridge.run(10.0, wait_for_port=wait)
        message = str(info.value)
        assert message.startswith(f"{port}: ") and what in message, message
        assert "expected the FT 300's serial port" in message and "\n" not in message
        assert time.monotonic() - t0 < 2.0 and bridge.report.port_checks == 0
    with pytest.raises(PortMissing):
        check_port(str(tmp_path / "nothing"))
    with Ft300Sim(ConstantWrench(W)) as sim:
        check_port(sim.port_name)                       # a pty is a terminal


def test_saturation_on_both_sides_and_an_unknown_serial_number_through_the_bridge():
    """Fx through +400 N, −327.67 N and −400 N (counts 32767, −32767, −32768: the double
    rounds and clips to int16) between in-range values: every frame at the range limit is
    counted, and passed on as read; a serial number of 0 is reported ``UNKNOWN``."""
    levels = [400.0, 10.0, -327.67, 10.0, -400.0, 10.0]

    def steps(t):
        return np.array([0.0, 0.0, 0.0, levels[int(t / 0.1) % len(levels)], 0.0, 0.0])

    with Ft300Sim(steps, Ft300Faults(stalls=[(1.3, 100.0)]),
                  identity=Ft300Identity(serial_number=0)) as sim:
        run = Run(sim, 1.6)
    r = run.report
    fx = np.round(run.wrench[:, 3] * 100).astype(int)
    assert {32767, -32767, -32768, 1000} == set(fx), set(fx)
    assert r.parser["saturated"] == np.sum(np.abs(fx) >= 32767) > 30
    assert r.serial_number == "UNKNOWN" and r.firmware == "FTS-3.0.2"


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
