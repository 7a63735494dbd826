"""ProtectiveStop on its own: each rule, the latch, transparency before a trip, the stop's shape."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems.protective_stop import (
    CAUSES,
    ProtectiveStop,
    ProtectiveStopParams,
    stop_duration_s,
    stop_profile,
)
from tests.systems.helpers import SLOW

N = 6
DT = 0.004
V_MAX = np.radians([80, 80, 120, 180, 180, 180])
A_MAX = np.array([2.5, 1.25, 4.0, 8.0, 10.0, 10.0])


def _stop(**params):
    return ProtectiveStop(N, period_s=DT, tcp_speed_m_s=0.20, tcp_speed_cap_m_s=0.25,
                          velocity_limit_rad_s=V_MAX, accel_limit_rad_s2=A_MAX,
                          params=ProtectiveStopParams(**params))


class Bench:
    """The system alone with fixed inputs that a test changes between steps."""

    def __init__(self, **params):
        self.sys = _stop(**params)
        self.sim = Simulator(self.sys)
        self.ctx = self.sim.get_mutable_context()
        self.set(speed=0.1, q=np.zeros(N), q_c=np.zeros(N), v=np.zeros(N), sigma=0.7)
        self.sim.Initialize()

    def set(self, *, speed=None, q=None, q_c=None, v=None, sigma=None):
        s = self.sys
        if speed is not None:
            s.GetInputPort("tcp_velocity").FixValue(self.ctx, [0, 0, 0, 0.0, speed, 0.0])
        for name, value in (("position_measured", q), ("position_desired", q_c),
                            ("velocity_measured", v)):
            if value is not None:
                s.GetInputPort(name).FixValue(self.ctx, np.asarray(value, float))
        if sigma is not None:
            s.GetInputPort("sigma_desired").FixValue(self.ctx, [sigma])

    def step(self, n=1):
        self.sim.AdvanceTo(self.ctx.get_time() + n * DT)

    def out(self, name):
        return np.array(self.sys.GetOutputPort(name).Eval(self.ctx), copy=True)

    @property
    def cause(self):
        return CAUSES[int(self.out("cause")[0])]


def test_transparent_while_the_motion_is_safe():
    b = Bench()
    q_c = np.linspace(0.1, 0.6, N)
    b.set(speed=0.199, q=q_c + 0.004, q_c=q_c, sigma=0.83)
    b.step(50)
    assert b.out("tripped")[0] == 0.0 and b.cause == "none"
    np.testing.assert_array_equal(b.out("position"), q_c)
    assert b.out("sigma")[0] == 0.83
    assert b.sys.trip_report(b.ctx) is None
    assert b.sys.peak_speeds(b.ctx) == (pytest.approx(0.199), 0.0)


def test_cap_trips_at_the_first_sample_and_latches():
    b = Bench()
    b.step(3)
    b.set(speed=0.2501)
    b.step()
    assert b.cause == "tcp_speed_cap" and b.out("sigma")[0] == 0.0
    trip = b.sys.trip_report(b.ctx)
    assert trip["value"] == pytest.approx(0.2501) and trip["threshold"] == 0.25
    b.set(speed=0.0, sigma=1.0)       # back to safe inputs: still stopped
    b.step(100)
    assert b.out("tripped")[0] == 1.0 and b.out("sigma")[0] == 0.0


def test_tracking_error_trips_above_its_bound_only():
    bounds = [0.01, 0.01, 0.01, 0.015, 0.015, 0.02]
    b = Bench(tracking_error_rad=bounds)
    q_c = np.zeros(N)
    b.set(q=q_c + np.array([0.0099, 0, 0, 0.0149, 0, -0.0199]), q_c=q_c)
    b.step(10)
    assert b.cause == "none"
    b.set(q=q_c + np.array([0.0099, 0, 0, 0, -0.0151, 0.0199]))
    b.step()
    assert b.cause == "tracking_error"
    trip = b.sys.trip_report(b.ctx)
    assert trip["joint"] == 5 and trip["value"] == pytest.approx(0.0151)
    assert trip["threshold"] == 0.015


@pytest.mark.parametrize(("samples", "tripped"), [(5, False), (6, True)])
def test_overspeed_needs_to_last_longer_than_its_time(samples, tripped):
    # 1.05 × 0.20 = 0.21 m/s for longer than 20 ms = 5 periods of 4 ms.
    b = Bench(overspeed_margin_fraction=0.05, overspeed_time_s=0.02)
    b.step(2)
    b.set(speed=0.2101)
    b.step(samples)
    b.set(speed=0.19)
    b.step(5)
    assert (b.cause == "overspeed") is tripped


def test_overspeed_timer_restarts_when_the_speed_drops():
    b = Bench(overspeed_margin_fraction=0.05, overspeed_time_s=0.02)
    for _ in range(10):    # 16 ms above, 4 ms below, repeatedly: never 20 ms in a row
        b.set(speed=0.24)
        b.step(4)
        b.set(speed=0.205)
        b.step(1)
    assert b.cause == "none"


@pytest.mark.parametrize("bad", ["speed", "q"])
def test_non_finite_measurement_trips(bad):
    b = Bench()
    b.step(2)
    if bad == "speed":
        b.set(speed=math.nan)
    else:
        b.set(q=np.full(N, math.inf))
    b.step()
    assert b.cause == "invalid_measurement"
    assert np.all(np.isfinite(b.out("position")))


def test_stop_starts_at_the_command_and_ends_at_rest_from_the_measured_state():
    b = Bench()
    q_c = np.linspace(0.2, 0.7, N)
    q = q_c + np.array([0.0, 0.0, 0.0, 0.0, 0.016, 0.0])
    v = np.array([0.05, -0.1, 0.0, 0.3, 0.2, 0.0])
    b.step(5)
    b.set(q=q, q_c=q_c, v=v)
    b.step()
    trip = b.sys.trip_report(b.ctx)
    assert trip["cause"] == "tracking_error"
    T = trip["stop_duration_s"]
    assert T == pytest.approx(stop_duration_s(v, A_MAX, 50.0, 0.1))
    # Continuous at the trip: the command starts where the last one was.
    ctx0 = b.ctx.Clone()
    ctx0.SetTime(trip["t_s"])
    b.sys.GetInputPort("position_desired").FixValue(ctx0, q_c)
    np.testing.assert_allclose(b.sys.GetOutputPort("position").Eval(ctx0), q_c, atol=1e-12)
    b.set(q_c=q_c + 1.0)   # the trajectory source no longer matters
    b.step(round(T / DT) + 5)
    np.testing.assert_allclose(b.out("position"), q + 0.5 * v * T, atol=1e-12)


@SLOW
@given(v0=st.lists(st.floats(-3.0, 3.0), min_size=N, max_size=N),
       offset=st.lists(st.floats(-0.03, 0.03), min_size=N, max_size=N))
def test_stop_profile_respects_its_acceleration_and_jerk_bounds(v0, offset):
    v0, offset = np.clip(np.array(v0), -V_MAX, V_MAX), np.array(offset)
    T = stop_duration_s(v0, A_MAX, 50.0, 0.1)
    t = np.linspace(0.0, T, 1601)
    h = t[1] - t[0]
    q = np.array([stop_profile(ti, T, np.zeros(N), v0, np.zeros(N)) for ti in t])
    v, a = np.gradient(q, h, axis=0), np.gradient(np.gradient(q, h, axis=0), h, axis=0)
    j = np.gradient(a, h, axis=0)
    assert np.all(np.abs(a[2:-2]) <= A_MAX * 1.01 + 1e-9)
    assert np.all(np.abs(j[3:-3]) <= 50.0 * 1.01 + 1e-6)
    np.testing.assert_allclose(v[0], v0, atol=5e-3 * (1 + float(np.max(np.abs(v0)))))
    np.testing.assert_allclose(v[-1], 0.0, atol=5e-3)
    # The fade of a command/measurement offset is continuous: full at 0, none at T.
    np.testing.assert_allclose(stop_profile(0.0, T, np.zeros(N), v0, offset), offset)
    # (atol: a subnormal v0 such as 5e-324 gives 5e-324 where 0.5 · v0 · T underflows to 0)
    np.testing.assert_allclose(stop_profile(T, T, np.zeros(N), v0, offset), 0.5 * v0 * T,
                               atol=1e-12)


@pytest.mark.parametrize(("field", "value"), [
    ("tracking_error_rad", [0.0] * 6), ("tracking_error_rad", [0.01, math.nan]),
    ("overspeed_margin_fraction", -0.01), ("overspeed_margin_fraction", 0.3),
    ("overspeed_time_s", math.inf), ("stop_jerk_rad_s3", 0.0), ("stop_time_min_s", -1.0),
])
def test_params_out_of_range_are_refused_by_name(field, value):
    with pytest.raises(CowliftError, match=rf"safety\.{field}"):
        ProtectiveStopParams(**{field: value}).validate()


def test_with_a_command_lag_the_error_is_taken_against_recent_commands():
    # A robot 40 ms behind a command moving 0.5 rad/s on J1: 20 mrad off the current command,
    # but on the command of 40 ms ago. With a 0.1 s lag window it does not trip; without, it does.
    for lag, tripped in ((0.1, False), (0.0, True)):
        s = ProtectiveStop(N, period_s=0.01, tcp_speed_m_s=0.2, tcp_speed_cap_m_s=0.25,
                           velocity_limit_rad_s=V_MAX, accel_limit_rad_s2=A_MAX,
                           command_lag_s=lag)
        sim = Simulator(s)
        ctx = sim.get_mutable_context()
        s.GetInputPort("tcp_velocity").FixValue(ctx, np.zeros(6))
        s.GetInputPort("velocity_measured").FixValue(ctx, np.zeros(N))
        s.GetInputPort("sigma_desired").FixValue(ctx, [1.0])
        for k in range(30):
            t = 0.01 * k
            s.GetInputPort("position_desired").FixValue(ctx, np.r_[0.5 * t, np.zeros(N - 1)])
            s.GetInputPort("position_measured").FixValue(
                ctx, np.r_[max(0.5 * (t - 0.04), 0.0), np.zeros(N - 1)])
            sim.AdvanceTo(t + 0.005)
        assert (s.trip_report(ctx) is not None) is tripped


def test_rules_wait_while_the_watchdog_says_the_measurement_is_not_current():
    b = Bench()
    b.sys.GetInputPort("measurement_fault").FixValue(b.ctx, [1.0])
    b.set(speed=1.0, q=np.full(N, 0.5))      # a frozen, far-off measurement: not judged
    b.step(20)
    assert b.cause == "none"
    b.sys.GetInputPort("measurement_fault").FixValue(b.ctx, [0.0])
    b.step()
    assert b.cause == "tcp_speed_cap"
