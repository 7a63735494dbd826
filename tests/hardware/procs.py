"""Helpers for the two-process tests: a unique loopback LCM URL and a bounded subprocess."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from cowlift_drake.paths import DEFAULT_SCENARIO

_COUNTER = itertools.count()


def unique_url() -> str:
    """A multicast URL with ``ttl=0`` (nothing leaves the machine) on a port unique to this test
    process and call, so concurrently running tests do not hear each other."""
    port = 21000 + (os.getpid() * 131 + next(_COUNTER) * 17) % 30000
    return f"udpm://239.241.129.92:{port}?ttl=0"


#: SCHED_FIFO priority of the real-time loops in the two-process tests (as on a control PC; if
#: the system refuses it, they run at normal priority). The loops sleep between ticks.
REALTIME_PRIORITY = 10


def scenario_file(tmp_path: Path, url: str, **hardware) -> Path:
    """A copy of the default scenario with a ``hardware`` section (``lcm_url`` = ``url``)."""
    text = DEFAULT_SCENARIO.read_text().replace(
        "demo: demos/", f"demo: {DEFAULT_SCENARIO.parent}/demos/")
    fields = {"lcm_url": f'"{url}"', **{k: v for k, v in hardware.items()}}
    section = "\nhardware:\n" + "".join(f"  {k}: {v}\n" for k, v in fields.items())
    path = tmp_path / "scenario.yaml"
    path.write_text(text + section)
    return path


def hardware_cli(*args: str) -> list[str]:
    """The command line of ``cowlift <args>`` for the hardware sub-commands."""
    return [sys.executable, "-m", "cowlift_drake.cli", *args]


@contextmanager
def spawned(cmd: list[str], log: Path, timeout_s: float = 120.0):
    """Run ``cmd`` in the background (stdout+stderr to ``log``); always stopped on exit:
    SIGTERM (the driver writes its report), then SIGKILL after 10 s."""
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                cwd=Path(__file__).resolve().parents[2])
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


def wait(proc: subprocess.Popen, log: Path, timeout_s: float) -> int:
    """Wait for ``proc``; on timeout fail with its log."""
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{proc.args} did not finish in {timeout_s} s:\n"
                             + log.read_text()[-3000:]) from None


def wait_for_status(url: str, log: Path, timeout_s: float = 90.0) -> None:
    """Block until the bridge on ``url`` publishes status (it plans and builds first)."""
    from pydrake.lcm import DrakeLcm

    lcm = DrakeLcm(url)
    seen = []
    lcm.Subscribe("COWLIFT_STATUS", seen.append)
    deadline = time.monotonic() + timeout_s
    while not seen:
        if time.monotonic() > deadline:
            raise AssertionError(f"no status on {url} within {timeout_s} s:\n"
                                 + log.read_text()[-3000:])
        lcm.HandleSubscriptions(100)


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


SCENARIO = str(DEFAULT_SCENARIO)


def hold_ramp_s(scenario, planned) -> float:
    """The longest jerk-limited hold of ``planned`` on hardware (SigmaGate with hold_rates, as
    ``build_transport_diagram`` makes it): from σ ≤ 1 to rest within 1/R + R/Q (+ 20 ms)."""
    from cowlift_drake.execution import hold_rates, make_protective_stop
    from cowlift_drake.workcell import build_workcell_model

    plant = build_workcell_model(scenario.directives).plant
    accel = make_protective_stop(scenario, plant,
                                 plant.GetModelInstanceByName(scenario.robot_model_instance),
                                 hardware=True).accel_limit_rad_s2
    rate, rate2 = hold_rates(planned.timed.trajectory, accel, scenario.safety.stop_jerk_rad_s3,
                             scenario.velocity_scaling.sigma_max)
    return 1.0 / rate + rate / rate2 + 0.02
