"""DemoRecorder: start/stop by motion detection or on command."""

import numpy as np
import pytest

from cowlift_drake.devices.record_demo import DemoRecorder, RecorderParams, RecordingError
from cowlift_drake.dmp.demo import minimum_jerk
from cowlift_drake.errors import CowliftError

DT = 0.004


def _session(rest_s=1.0, move_s=2.0, tail_s=1.0):
    """Samples of a rest → minimum-jerk move of joint 1 by 1 rad → rest session."""
    t = np.arange(0.0, rest_s + move_s + tail_s, DT)
    s = (t - rest_s) / move_s
    q1 = minimum_jerk(s)
    v1 = np.gradient(q1, t)
    q = np.zeros((t.size, 6))
    v = np.zeros((t.size, 6))
    q[:, 0], v[:, 0] = q1, v1
    return t, q, v


def test_motion_trigger_keeps_the_rest_around_the_motion():
    t, q, v = _session()
    rec = DemoRecorder(RecorderParams(pre_roll_s=0.3, still_s=0.5))
    for ti, qi, vi in zip(t, q, v, strict=True):
        rec.add(ti, qi, vi)
    assert rec.state == "done"
    demo = rec.demo([f"j{i}" for i in range(6)])
    start = t[np.argmax(np.abs(v[:, 0]) > 0.05)]
    assert demo.t_s[0] == 0.0
    # Starts ~pre-roll before the detected motion, at rest; ends at rest, still for 0.5 s.
    assert rec.t[0] == pytest.approx(start - 0.3, abs=1.5 * DT)
    assert np.all(np.abs(demo.q[0]) < 1e-3) and demo.q[-1][0] == pytest.approx(1.0, abs=1e-3)
    end_of_motion = t[np.flatnonzero(np.abs(v[:, 0]) >= 0.01)[-1]]
    assert rec.t[-1] == pytest.approx(end_of_motion + 0.5, abs=2 * DT)


def test_enter_trigger_records_between_two_toggles():
    t, q, v = _session()
    rec = DemoRecorder(RecorderParams(trigger="enter"))
    for k, (ti, qi, vi) in enumerate(zip(t, q, v, strict=True)):
        if k in (50, 700):
            rec.toggle()
        rec.add(ti, qi, vi)
    assert rec.state == "done"
    assert rec.t[0] == pytest.approx(t[50]) and rec.t[-1] == pytest.approx(t[700])


def test_nothing_recorded_and_bad_params_are_errors():
    rec = DemoRecorder()
    for k in range(100):
        rec.add(k * DT, np.zeros(6), np.zeros(6))
    with pytest.raises(RecordingError, match="no motion was detected"):
        rec.demo([f"j{i}" for i in range(6)])
    with pytest.raises(CowliftError, match="trigger"):
        RecorderParams(trigger="clap")
    with pytest.raises(CowliftError, match="stop_speed_rad_s"):
        RecorderParams(start_speed_rad_s=0.01, stop_speed_rad_s=0.05)
