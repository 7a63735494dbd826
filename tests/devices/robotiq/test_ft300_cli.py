"""``cowlift ft300-bridge`` at start: a port that cannot be opened is one line and exit status 2
(in this process through :func:`cowlift_drake.cli.main`, and as the real command in a
subprocess); ``--wait-for-port`` waits for a missing port and connects when its link appears,
but refuses a path that is not a terminal at once."""

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.cli import EXIT_USER_ERROR, main
from cowlift_drake.devices.robotiq.ft300_fake import ConstantWrench, Ft300Sim
from tests.procs import (
    SCENARIO,
    hardware_cli,
    read_json,
    scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_text,
)

ROOT = Path(__file__).resolve().parents[3]


def _ports(tmp_path: Path) -> list[tuple[str, str]]:
    regular = tmp_path / "ttyUSB0"
    regular.write_text("not a serial port\n")
    return [(str(tmp_path / "missing"), "does not exist"),
            (str(regular), "is a regular file, not a terminal"),
            ("/dev/null", "is a character device but not a terminal")]


@pytest.mark.parametrize("index", [0, 1, 2], ids=["missing", "regular-file", "dev-null"])
def test_a_port_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path, capsys, index):
    port, what = _ports(tmp_path)[index]
    t0 = time.monotonic()
    rc = main(["ft300-bridge", SCENARIO, "--port", port, "--duration", "5"])
    out, err = capsys.readouterr()
    assert rc == EXIT_USER_ERROR and out == ""
    assert err.count("\n") == 1, err                     # one line, nothing before it
    assert err.startswith(f"cowlift ft300-bridge: error: {port}: {what}"), err
    assert "expected the FT 300's serial port" in err
    assert time.monotonic() - t0 < 3.0                   # refused at once, not retried


def test_wait_for_port_still_refuses_a_path_that_is_not_a_terminal(tmp_path, capsys):
    for port, what in _ports(tmp_path)[1:]:
        rc = main(["ft300-bridge", SCENARIO, "--port", port, "--wait-for-port",
                   "--duration", "5"])
        out, err = capsys.readouterr()
        assert out == ""
        assert rc == EXIT_USER_ERROR and err.count("\n") == 1 and what in err, err


def test_the_real_command_refuses_in_one_line_without_a_traceback(tmp_path):
    for port, what in _ports(tmp_path)[::2]:       # missing; /dev/null with --wait-for-port
        extra = ["--wait-for-port"] if port == "/dev/null" else []
        done = subprocess.run(hardware_cli("ft300-bridge", SCENARIO, "--port", port,
                                           "--duration", "5", *extra),
                              capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert done.returncode == 2, done.stderr
        assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
        assert done.stderr.startswith(f"cowlift ft300-bridge: error: {port}: {what}")


def test_wait_for_port_connects_when_the_link_appears(tmp_path):
    """The bridge starts before the adapter is there; its by-id link appears once the bridge
    says it is waiting: the bridge opens it, identifies the sensor and streams."""
    url = unique_url()
    scenario = scenario_file(tmp_path, url, ft300="{backoff_initial_s: 0.05, backoff_max_s: 0.2}")
    link = tmp_path / "usb-Robotiq_FT300-if00-port0"
    report, log = tmp_path / "bridge.json", tmp_path / "bridge.log"
    cmd = hardware_cli("ft300-bridge", str(scenario), "--port", str(link), "--wait-for-port",
                       "--duration", "60", "--report", str(report))
    w = np.array([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    with Ft300Sim(ConstantWrench(w)) as sim, spawned(cmd, log) as bridge:
        wait_for_text(log, "waiting for the port to appear", timeout_s=90)
        time.sleep(0.3)                          # a few checks in vain
        link.symlink_to(sim.port_name)
        wait_for_text(log, "appeared after", timeout_s=30)
        deadline = time.monotonic() + 30
        while sim.counts.frames_sent < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        bridge.terminate()                        # SIGTERM: a clean stop with its report
        assert wait(bridge, log, 30) == 0, log.read_text()
    r = read_json(report)
    assert r["port_checks"] >= 2 and r["port_wait_s"] >= 0.2, r
    assert r["frames_published"] > 0 and r["reopens"] == 0 and r["stop_reason"] == "signal"
    assert r["firmware"] == "FTS-3.0.2" and r["serial_number"] == "DBL-4242"
