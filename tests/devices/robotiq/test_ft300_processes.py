"""End to end in separate processes: ``cowlift driver-sim`` (the simulated robot, its wrist
wrench handed to the FT 300 double on another LCM channel), ``cowlift fake-ft300`` (the double
on a pseudo-terminal), ``cowlift ft300-bridge`` (the pty → ``COWLIFT_FT``) and the controller
(``cowlift run --hardware``, in this process), over loopback LCM with a URL of this test's own.

The FT reading the controller sees took the real sensor's path: driver-sim's sensor model →
LCM → the double's Modbus/stream protocol on a pty → the bridge's parser and rotation → LCM.
"""

import json

import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.execution import run_transport
from cowlift_drake.planning.transport import TransportPlanner
from tests.procs import (
    LOOP_SCENARIO,
    REALTIME_PRIORITY,
    driver_sim_cli,
    hardware_cli,
    loop_scenario,
    read_json,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_file,
    wait_for_status,
)

SIM_CHANNEL = "COWLIFT_FT_SIM"


@pytest.fixture(scope="module")
def reference():
    """The in-process simulation of the same transport (same partner parameters and seed, the
    same loop period)."""
    scenario = loop_scenario()
    planned = TransportPlanner(scenario).plan(0, "dmp")
    return run_transport(scenario, planned, "dmp_v").summary


@pytest.mark.slow
def test_dmp_v_transport_through_the_ft300_bridge_matches_the_simulation(reference, tmp_path):
    url = unique_url()
    # As in test_loopback: this shared VM loses its CPUs for tens of ms at a time, so the
    # comparison runs with a 0.2 s watchdog timeout and a 0.15 s gap time in the bridge (their
    # 50 ms defaults are tested in test_ft300_bridge.py and test_watchdog.py).
    scenario_path = relaxed_scenario_file(tmp_path, url, ft300="{frame_timeout_s: 0.15}")
    link = tmp_path / "ttyFT300"
    driver_report, bridge_report, sim_report = (tmp_path / f"{n}.json"
                                                for n in ("driver", "bridge", "sim"))
    logs = {n: tmp_path / f"{n}.log" for n in ("driver", "sim", "bridge")}
    driver = driver_sim_cli(LOOP_SCENARIO, url, driver_report, "--ft-channel", SIM_CHANNEL,
                            mode="dmp_v", max_wait_s=90)
    double = hardware_cli("fake-ft300", "--link", str(link), "--wrench-channel", SIM_CHANNEL,
                          "--lcm-url", url, "--report", str(sim_report),
                          "--realtime-priority", str(REALTIME_PRIORITY))
    bridge = hardware_cli("ft300-bridge", str(scenario_path), "--port", str(link),
                          "--report", str(bridge_report))
    out = tmp_path / "out"
    with spawned(driver, logs["driver"]) as drv, spawned(double, logs["sim"]) as sim:
        wait_for_file(link, logs["sim"])
        with spawned(bridge, logs["bridge"]) as brg:
            wait_for_status(url, logs["driver"])
            rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp_v",
                               "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
            assert wait(drv, logs["driver"], 30) == 0, logs["driver"].read_text()[-3000:]
            assert brg.poll() is None, logs["bridge"].read_text()    # still serving
        # Left by SIGTERM: a clean stop with its report.
        assert brg.returncode == 0, logs["bridge"].read_text()
        assert sim.poll() is None, logs["sim"].read_text()
    assert rc == 0
    summary = json.loads((out / "section_1_dmp_v_hardware" / "summary.json").read_text())
    assert summary["completed"] and reference["completed"]
    assert abs(summary["duration_s"] - reference["duration_s"]) <= 0.05 * reference[
        "duration_s"], (summary["duration_s"], reference["duration_s"])
    messages = summary["hardware"]["messages"]
    # Every frame of the sensor reached the controller: no gap in the sample-clock stamps.
    assert messages["ft_missing"] == 0, messages
    assert messages["ft_received"] >= 0.9 * summary["duration_s"] / 0.01, messages

    b = read_json(bridge_report)
    assert b["stop_reason"] == "signal" and b["firmware_ok"]
    assert b["parser"]["crc_errors"] == 0 and b["gaps"] == 0 and b["reopens"] == 0
    assert b["frames_published"] >= messages["ft_received"]
    d = read_json(driver_report)
    assert d["commands"]["rejected"] == 0 and d["ft"]["published"] > 100
    s = read_json(sim_report)
    assert s["stream_starts"] == 1 and s["frames_sent"] >= b["frames_published"]
