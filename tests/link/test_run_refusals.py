"""``cowlift run --hardware`` refuses to move without a bridge or away from the plan's start."""

import dataclasses
import threading
import time

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.protocol import encode_ft, encode_status
from cowlift_drake.link.run import BridgeError, run_hardware_transport
from cowlift_drake.planning.transport import TransportPlanner
from tests.procs import scenario_file, unique_url


def test_no_bridge_is_a_one_line_error(tmp_path, capsys):
    path = scenario_file(tmp_path, unique_url(), connect_timeout_s=0.3)
    rc = cowlift_main(["run", str(path), "--hardware", "--transport", "1", "--quiet",
                       "--no-html"])
    err = capsys.readouterr().err
    assert rc == 2
    assert ("no status on 'COWLIFT_STATUS' and no FT on 'COWLIFT_FT' from the robot bridge "
            "within hardware.connect_timeout_s = 0.3 s") in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_robot_away_from_the_start_is_refused_before_any_command(scenario):
    url = unique_url()
    scenario = dataclasses.replace(scenario)
    scenario.hardware = dataclasses.replace(hardware_config(scenario), lcm_url=url)
    planned = TransportPlanner(scenario).plan(0, "dmp")
    q = planned.timed.trajectory.value(0).ravel() + np.r_[0, 0, 0, 0, 0.1, 0]
    lcm = DrakeLcm(url)
    commands = []
    lcm.Subscribe("COWLIFT_COMMAND", commands.append)
    stop = threading.Event()

    def bridge():
        k = 0
        while not stop.is_set():
            k += 1
            lcm.Publish("COWLIFT_STATUS", encode_status(4000 * k, q, 0 * q, q, True).encode())
            if k % 2 == 0:
                lcm.Publish("COWLIFT_FT", encode_ft(4000 * k, np.zeros(6)).encode())
            lcm.HandleSubscriptions(4)

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    try:
        with pytest.raises(BridgeError, match=r"joint 5 is at .* the plan starts at .*"
                           r"move the robot there first"):
            run_hardware_transport(scenario, planned, "dmp")
        time.sleep(0.1)
    finally:
        stop.set()
        thread.join(timeout=5)
    assert commands == []
