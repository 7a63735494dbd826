"""The marker grammar and the LSL outlets over real LSL inlets on loopback; the 100 Hz robot
stream inside the simulated transport loop (its samples against the run log)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pylsl
import pytest

from cowlift_drake.errors import CowliftError
from cowlift_drake.execution import run_transport
from cowlift_drake.lab.lsl_outlets import MarkerOutlet, RobotOutlet, lsl_clock_reader
from cowlift_drake.lab.markers import MarkerError, format_marker, pair_phases, parse_marker
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.robot_stream import RobotStreamPublisher
from tests.lab.lsl_helpers import open_inlet, pull_all, unique


def test_marker_grammar_round_trip_and_refusals():
    text = format_marker("transport_start", mode="dmp_v", trial=2)
    assert text == "transport_start mode=dmp_v trial=2"
    m = parse_marker(text, 12.5)
    assert (m.kind, m.fields, m.time_s) == ("transport_start", {"mode": "dmp_v", "trial": "2"},
                                            12.5)
    assert m.text() == text
    for bad in ("jump", "transport_start mode", "rest_start a=b a=c", "fault x=1=2"):
        with pytest.raises(MarkerError):
            parse_marker(bad)
    with pytest.raises(MarkerError, match="without spaces"):
        format_marker("fault", detail="two words")


def _markers(*items):
    return [parse_marker(text, t) for t, text in items]


def test_pair_phases_and_unpaired_markers():
    phases = pair_phases(_markers(
        (0.0, "session_start participant=P07"), (1.0, "rest_start"), (3.0, "rest_end"),
        (4.0, "transport_start mode=dmp trial=1"), (6.0, "transport_end mode=dmp trial=1")))
    assert [(p.kind, p.mode, p.trial, p.start_s, p.end_s, p.participant) for p in phases] == [
        ("rest", "rest", 1, 1.0, 3.0, "P07"), ("transport", "dmp", 1, 4.0, 6.0, "P07")]
    with pytest.raises(MarkerError, match=r"in f\.xdf.*has no transport_end"):
        pair_phases(_markers((1.0, "transport_start mode=dmp trial=1")), "in f.xdf")
    with pytest.raises(MarkerError, match="no matching transport_start"):
        pair_phases(_markers((1.0, "transport_start mode=dmp trial=1"),
                             (2.0, "transport_end mode=dmp trial=2")))
    # an interrupted session: the open transport is dropped when the session starts again
    resumed = pair_phases(_markers(
        (0.0, "session_start participant=P1"), (1.0, "transport_start mode=dmp trial=1"),
        (5.0, "session_start participant=P1"), (6.0, "transport_start mode=dmp trial=1"),
        (8.0, "transport_end mode=dmp trial=1")))
    assert [(p.start_s, p.end_s) for p in resumed] == [(6.0, 8.0)]
    # ... and handed to the caller who asks, ended at the restart
    dropped = []
    pair_phases(_markers(
        (0.0, "session_start participant=P1"), (1.0, "transport_start mode=dmp trial=1"),
        (5.0, "session_start participant=P1"), (5.5, "return_start mode=dmp trial=1"),
        (5.9, "return_end mode=dmp trial=1 completed=1"),
        (6.0, "transport_start mode=dmp trial=1"), (8.0, "transport_end mode=dmp trial=1")),
        interrupted=dropped)
    assert [(p.kind, p.mode, p.trial, p.start_s, p.end_s, p.participant) for p in dropped] == [
        ("transport", "dmp", 1, 1.0, 5.0, "P1")]


def test_marker_outlet_to_inlet_keeps_the_stamps():
    name = unique("cowlift-markers")
    outlet = MarkerOutlet(name, source_id=name)
    inlet = open_inlet(name)
    t0 = pylsl.local_clock()
    sent = [outlet.push("rest_start", t0), outlet.push("rest_end", t0 + 0.25),
            outlet.push("transport_start", mode="dmp_v", trial=1)]
    samples, stamps = pull_all(inlet, 3)
    assert [s[0] for s in samples] == [text for text, _ in sent]
    np.testing.assert_allclose(stamps, [stamp for _, stamp in sent], rtol=0, atol=1e-9)
    assert abs(sent[2][1] - pylsl.local_clock()) < 5.0


def test_robot_outlet_chunks_keep_each_samples_stamp():
    """Samples leave in chunks, each with the LSL clock read when the sink took it (not the
    push's): stamps within the readings taken around each call."""
    name = unique("cowlift-robot")
    outlet = RobotOutlet(name, source_id=name, chunk_samples=4)
    assert lsl_clock_reader() is time.monotonic   # Linux: liblsl's clock is CLOCK_MONOTONIC
    inlet = open_inlet(name)
    bounds = []
    for k in range(10):
        before = pylsl.local_clock()
        outlet.sink([0.5, float(k), 0.1, k / 10])
        bounds.append((before, pylsl.local_clock()))
        time.sleep(0.01)
    outlet.flush()   # the last two (10 = 4 + 4 + 2)
    samples, stamps = pull_all(inlet, 10)
    assert [s[1] for s in samples] == [float(k) for k in range(10)]
    for stamp, (lo, hi) in zip(stamps, bounds, strict=True):
        assert lo <= stamp <= hi
    with pytest.raises(CowliftError, match="chunk_samples"):
        RobotOutlet(unique("cowlift-robot"), chunk_samples=0)


@pytest.fixture(scope="module")
def short_run():
    """Scenario with a 1.5 s duration limit and the first DMP plan."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, duration_limit_s=1.5))
    return scenario, TransportPlanner(scenario).plan(0, "dmp")


def test_robot_stream_in_the_loop_matches_the_log(short_run):
    scenario, planned = short_run
    name = unique("cowlift-robot")
    outlet = RobotOutlet(name, source_id=name)
    inlet = open_inlet(name)
    period = scenario.simulation.scaling_period_s
    stream = RobotStreamPublisher(outlet.sink, period)
    with_stream = run_transport(scenario, planned, "dmp_v", robot_stream=stream, settle_s=0.0)
    outlet.flush()   # the last chunk
    n_expected = round(with_stream.log["t_s"][-1] / period) + 1
    samples, stamps = pull_all(inlet, n_expected)
    samples = np.asarray(samples)
    assert abs(len(samples) - n_expected) <= 6, (len(samples), n_expected)
    assert np.all(np.diff(stamps) >= 0)
    # σ, ρ, TCP speed and progress of every sample are values the run logged (same loop, same numbers)
    log = with_stream.log
    k = np.arange(len(samples))
    t = k * period
    for col, name_ in ((0, "sigma"), (1, "rho_N"), (2, "tcp_speed_m_s"), (3, "progress")):
        logged = np.interp(t, log["t_s"], log[name_])
        on_grid = np.isin(np.round(t / scenario.simulation.log_period_s, 6),
                          np.round(log["t_s"] / scenario.simulation.log_period_s, 6))
        assert on_grid.sum() > 50
        np.testing.assert_allclose(samples[on_grid, col], logged[on_grid], atol=2e-3)
    assert samples[-1, 3] > samples[0, 3] >= 0.0
    assert np.all((samples[:, 2] >= 0) & (samples[:, 2] < scenario.limits.tcp_speed_cap_m_s))
    # and the stream changes none of the loop's numbers
    without = run_transport(scenario, planned, "dmp_v", settle_s=0.0)
    for key in ("sigma", "q1_rad", "progress", "rho_N"):
        np.testing.assert_array_equal(with_stream.log[key], without.log[key])


def test_robot_stream_publisher_samples_and_counts_its_inputs():
    """The publisher alone (its multiplexed inputs fixed): one sample per period from t = 0,
    (σ, ρ, ‖v‖, progress) of the inputs; it has no state."""
    from pydrake.systems.analysis import Simulator

    got = []
    pub = RobotStreamPublisher(got.append, 0.01)
    context = pub.CreateDefaultContext()
    for name, value in (("sigma", [0.75]), ("rho", [-3.5]), ("progress", [0.25]),
                        ("tcp_velocity", [9.0, 9.0, 9.0, 0.03, -0.04, 0.12])):
        pub.GetInputPort(name).FixValue(context, value)
    Simulator(pub, context).AdvanceTo(0.055)
    assert len(got) == 6 and context.num_total_states() == 0
    np.testing.assert_allclose(np.asarray(got, float), [[0.75, -3.5, 0.13, 0.25]] * 6,
                               rtol=1e-12)
