"""CommandStreamer: commands leave at their wall-clock instants, in order, none lost or repeated."""

import time

import numpy as np
import pytest
from drake import lcmt_iiwa_command
from pydrake.lcm import DrakeLcm

from cowlift_drake.link.outbox import CommandStreamer
from cowlift_drake.link.protocol import encode_command, utime_us
from tests.procs import unique_url

CHANNEL = "OUTBOX_TEST"


def _message(t_s: float) -> bytes:
    return encode_command(utime_us(t_s), np.zeros(6), True).encode()


def _receive(lcm: DrakeLcm, received: list, n: int, timeout_s: float = 5.0) -> None:
    deadline = time.perf_counter() + timeout_s
    while len(received) < n and time.perf_counter() < deadline:
        lcm.HandleSubscriptions(10)


def test_threaded_release_waits_for_each_deadline_and_keeps_order():
    url = unique_url()
    listener = DrakeLcm(url)
    received = []
    listener.Subscribe(CHANNEL, lambda data: received.append(
        (time.perf_counter(), lcmt_iiwa_command.decode(data).utime)))
    streamer = CommandStreamer(DrakeLcm(url), CHANNEL)
    origin = time.perf_counter()
    streamer.start(origin, url)
    times = [0.05, 0.10, 0.15]
    for t in times:
        streamer.submit(t, _message(t))      # handed over early: each waits for its instant
    _receive(listener, received, len(times))
    late_t = time.perf_counter() - origin - 0.02   # its instant has passed: leaves at once
    handed = time.perf_counter()
    streamer.submit(late_t, _message(late_t))
    streamer.stop()                           # flushes the queue, ends the thread
    _receive(listener, received, len(times) + 1)
    assert not streamer.running
    assert [u for _, u in received] == [utime_us(t) for t in [*times, late_t]]
    assert streamer.sim_s == [*times, late_t]
    for wall, t in zip(streamer.wall_s[:3], times, strict=True):
        assert wall >= origin + t             # never before its instant
    assert streamer.wall_s[3] - handed < 0.05  # a late command is not held back
    assert streamer.jitter_ms(skip=0)["n"] == 3


def test_without_start_each_command_is_published_at_hand_over():
    lcm = DrakeLcm("memq://")
    received = []
    lcm.Subscribe(CHANNEL, lambda data: received.append(lcmt_iiwa_command.decode(data).utime))
    streamer = CommandStreamer(lcm, CHANNEL)
    streamer.submit(0.004, _message(0.004))
    streamer.submit(0.008, _message(0.008))
    lcm.HandleSubscriptions(0)
    assert received == [4000, 8000]
    assert streamer.sim_s == [0.004, 0.008] and len(streamer.wall_s) == 2
    streamer.stop()                           # no thread: nothing to do


def test_a_failure_in_the_release_thread_is_raised_by_stop():
    url = unique_url()
    streamer = CommandStreamer(DrakeLcm(url), CHANNEL)
    streamer.start(time.perf_counter(), url)
    streamer.submit(0.0, "not bytes")         # DrakeLcm.Publish refuses a str
    deadline = time.perf_counter() + 5.0
    while streamer.error is None and time.perf_counter() < deadline:
        time.sleep(0.01)
    assert streamer.error is not None
    with pytest.raises(RuntimeError, match="command release thread failed"):
        streamer.submit(0.004, _message(0.004))   # the next hand-over stops the loop
    with pytest.raises(RuntimeError, match="command release thread failed"):
        streamer.stop()
    assert streamer.error is None and not streamer.running
    streamer.start(time.perf_counter(), url)   # a stopped streamer can start again
    with pytest.raises(RuntimeError, match="already started"):
        streamer.start(time.perf_counter(), url)
    streamer.stop()
    assert not streamer.running
