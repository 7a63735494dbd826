"""Safety of the *executed* motion, on the real closed loop (simulated station, measured state).

What the README's "Safety" section guarantees and these tests assert, for any partner force:

- executed (measured) TCP speed ≤ 0.20 m/s whenever the protective stop did not trip;
- never above the 0.25 m/s cap before the trip (at the samples before the one that tripped);
- when a joint gives way beyond its tracking bound (the arm is overpowered), the stop trips
  within one monitor period; from the moment an actuator saturates under a 250 N push to the
  trip: ≤ 50 ms.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.safety_margin import robot_effort_limits, saturation_onset_s
from cowlift_drake.execution import EXIT_PROTECTIVE_STOP, run_transport
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.partner.scripted import ForceScript, ScriptedPartner

NOMINAL = 0.20
CAP = 0.25
REACTION_S = 0.05


@pytest.fixture(scope="module")
def scenario():
    s = load_scenario(DEFAULT_SCENARIO)
    return dataclasses.replace(s, simulation=dataclasses.replace(
        s.simulation, duration_limit_s=6.0))



def _errors(log):
    return np.column_stack([log[f"q{i}_rad"] - log[f"qd{i}_rad"] for i in range(1, 7)])


def check_guarantees(run, scenario):
    """The three documented guarantees on one run; returns the trip report (or None)."""
    s, log = run.summary, run.log
    trip = s["protective_stop"]
    if trip is None:
        assert s["max_tcp_speed_monitored_m_s"] <= NOMINAL, s
        assert np.max(log["tcp_speed_m_s"]) <= NOMINAL
        assert np.all(log["stop"] == 0)
    else:
        before = log["t_s"] < trip["t_s"] - 1e-9
        assert s["max_tcp_speed_monitored_m_s"] <= CAP
        assert np.all(log["tcp_speed_m_s"][before] <= CAP)
        after = log["t_s"] > trip["t_s"] + 0.011
        assert np.all(log["sigma"][after] == 0.0)          # latched: σ held at 0
        assert np.all(log["stop"][after] > 0)
        assert np.ptp(log["s_s"][after]) == 0.0 if after.any() else True
    # Overpowered: a joint beyond its bound at a logged sample ⇒ tripped by then (+ a period).
    bounds = np.asarray(scenario.safety.tracking_error_rad)
    beyond = np.any(np.abs(_errors(log)) > bounds, axis=1)
    if beyond.any():
        first = float(log["t_s"][np.argmax(beyond)])
        assert trip is not None, f"a joint gave way at t = {first} s without a trip"
        assert trip["t_s"] <= first + scenario.simulation.scaling_period_s + 1e-9
    return trip


@pytest.mark.parametrize("mode", ["dmp_v", "dmp"])
@pytest.mark.parametrize("force_N", [30.0, 40.0, 60.0])
def test_ordinary_push_bursts_keep_the_executed_speed_under_nominal(scenario, planned, mode,
                                                                    force_N):
    # The partner: bursts along the motion for 0.25 s (once a second), as steps.
    partner = ScriptedPartner(ForceScript(amplitude_N=force_N, waveform="bursts",
                                          direction="along_motion", fallback=(0, 1, 0)))
    long = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, duration_limit_s=30.0))
    run = run_transport(long, planned, mode, human=partner)
    assert run.completed and run.summary["protective_stop"] is None
    assert check_guarantees(run, long) is None
    assert run.summary["max_tcp_speed_monitored_m_s"] <= NOMINAL


def test_overpowering_partner_trips_within_50_ms_of_saturation(scenario, planner, planned):
    script = ForceScript(amplitude_N=250.0, waveform="constant", direction="fixed",
                         fallback=(0, 0, -1), start_s=2.0)
    run = run_transport(scenario, planned, "dmp", human=ScriptedPartner(script))
    trip = check_guarantees(run, scenario)
    assert trip is not None and trip["cause"] in ("tracking_error", "tcp_speed_cap")
    onset = saturation_onset_s(run.log, planner.plant, planner.model.robot, scenario.driver.kp,
                               robot_effort_limits(planner.plant, planner.model.robot))
    assert onset is not None and onset >= 2.0
    assert 0.0 <= trip["t_s"] - onset <= REACTION_S, (onset, trip)
    assert not run.completed
    # The run ends once the stop has finished (not at the 6 s limit).
    assert run.duration_s <= trip["t_s"] + trip["stop_duration_s"] + 0.3


def test_after_a_trip_the_command_brakes_from_the_measured_state(scenario, planned):
    script = ForceScript(amplitude_N=250.0, waveform="constant", direction="fixed",
                         fallback=(0, 0, -1), start_s=2.0)
    run = run_transport(scenario, planned, "dmp", human=ScriptedPartner(script))
    trip = run.summary["protective_stop"]
    log = run.log
    qd = np.column_stack([log[f"qd{i}_rad"] for i in range(1, 7)])
    t = log["t_s"]
    # Continuous: no step in the command at the trip (≤ what one 10 ms sample moves at speed).
    steps = np.max(np.abs(np.diff(qd, axis=0)), axis=1)
    assert np.max(steps) < 0.02
    # After the stop's duration the command is at rest.
    done = t > trip["t_s"] + trip["stop_duration_s"] + 0.011
    assert done.any()
    assert np.ptp(qd[done], axis=0).max() < 1e-9


def _partner(draw_script, rate):
    return ScriptedPartner(draw_script, force_rate_limit_N_s=rate)


scripts = st.builds(
    ForceScript,
    amplitude_N=st.floats(0.0, 250.0),
    waveform=st.sampled_from(["bursts", "square", "chirp", "constant"]),
    direction=st.sampled_from(["along_motion", "against_motion", "fixed"]),
    fallback=st.sampled_from([(0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0),
                              (0.0, 0.0, 1.0)]),
    frequency_hz=st.floats(0.3, 4.0),
    burst_s=st.floats(0.05, 0.5),
    start_s=st.floats(0.0, 3.0),
    chirp_end_hz=st.floats(1.0, 8.0),
    chirp_duration_s=st.floats(1.0, 5.0),
)


@settings(max_examples=10, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(script=scripts, mode=st.sampled_from(["dmp", "dmp_v"]),
       rate=st.sampled_from([np.inf, 1000.0]))
def test_random_partners_never_defeat_the_guarantees(scenario, planned, script, mode, rate):
    run = run_transport(scenario, planned, mode, human=_partner(script, rate))
    check_guarantees(run, scenario)


def test_cli_run_reports_a_trip_and_exits_3(tmp_path, capsys):
    from cowlift_drake.cli import main

    text = DEFAULT_SCENARIO.read_text()
    # A tracking bound tighter than the position loop's lag (≈ 2 mrad): trips once moving.
    text += "\nsafety: {tracking_error_rad: [0.001, 0.001, 0.001, 0.001, 0.001, 0.001]}\n"
    path = tmp_path / "leaning.yaml"
    path.write_text(text.replace("demo: demos/", f"demo: {DEFAULT_SCENARIO.parent}/demos/"))
    out = tmp_path / "out"
    code = main(["run", str(path), "--mode", "dmp_v", "--transport", "1", "--out", str(out),
                 "--no-html", "--quiet"])
    assert code == EXIT_PROTECTIVE_STOP
    printed = capsys.readouterr().out
    assert "PROTECTIVE STOP" in printed
    import json
    summary = json.loads((out / "section_1_dmp_v" / "summary.json").read_text())
    assert summary["protective_stops"] == 1
    trip = summary["protective_stop"]
    assert trip["cause"] == "tracking_error" and trip["threshold"] == 0.001
    assert f"PROTECTIVE STOP at t = {trip['t_s']:.3f} s: tracking_error" in printed
    assert summary["duration_s"] < 10.0   # ended after the stop, not at the 60 s limit
