"""Helpers for the multi-process tests: a unique loopback LCM URL, bounded subprocesses, the
command lines of the simulated peers, waits on their files, and the path comparison."""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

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


#: The control period (s) of the multi-process tests: ``simulation.controller_period_s`` and
#: ``hardware.status_period_s`` of every scenario they give their peers and their in-process
#: references (:data:`LOOP_SCENARIO`, :func:`scenario_file`). 8 ms, Stream Motion's other rate,
#: by default; ``COWLIFT_TEST_LOOP_MS=4`` runs them at the default scenario's 4 ms.
#:
#: Why not 4 ms: on the 2-core VMs this suite now runs on (``python -m timeit
#: "sum(range(10**6))"`` 38–48 ms), the controller (this process) and the simulated cell each
#: take close to a whole core at 250 Hz (``top``: 70–100 % each), and a dmp_v transport over LCM
#: ends in a tracking-error protective stop (3 runs of 3; the driver's simulation falls to a
#: real-time factor of 0.95 and loses commands) — on the unchanged session-7 code too. At 8 ms
#: the same transport completed 3 times of 3 with no fault event, 13.22–13.37 s against the
#: in-process reference's 13.29 s. What the tests check (wire traffic, faults, holds, stops,
#: the path and duration against the in-process run) does not depend on the period; the 4 ms
#: figures are measured by ``benchmarks/`` and the 4 ms logic by the unit tests.
#:
#: The simulated robot's plant steps once per loop period too (``plant.time_step``), and
#: ``driver-sim`` handles LCM every half period (``hardware.lcm_poll_period_s``): session 10's CI
#: failed 6 real-time tests three times each on a VM about 2× slower than usual, most of them on
#: a tracking-error stop after ``driver-sim`` fell behind real time (real-time factor 0.95–0.97
#: even in passing runs). Measured on this VM, 5 s of the driver's diagram without pacing: 2.83 s
#: of CPU at a 4 ms plant step and 1 ms LCM handling, 1.70 s at 8 ms and 4 ms; in a dmp_v
#: transport through the FT 300 bridge ``driver-sim`` took 83 % of a core before, 61 % after.
LOOP_PERIOD_S = int(os.environ.get("COWLIFT_TEST_LOOP_MS", "8")) * 1e-3


def _scenario_text(period_s: float = LOOP_PERIOD_S) -> str:
    """The default scenario's text with absolute demo paths and the control period
    ``period_s`` (default: the loop period)."""
    text = DEFAULT_SCENARIO.read_text().replace(
        "demo: demos/", f"demo: {DEFAULT_SCENARIO.parent}/demos/")
    default = "controller_period_s: 0.004"
    assert default in text, f"{DEFAULT_SCENARIO}: no '{default}' to set the test loop period"
    text = text.replace(default, f"controller_period_s: {period_s:g}")
    step = "time_step: 0.004"
    assert text.count(step) == 1, (f"{DEFAULT_SCENARIO}: expected one plant '{step}' to set to "
                                   "the test loop period")
    return text.replace(step, f"time_step: {period_s:g}")


def _section(name: str, fields: dict) -> str:
    """A top-level YAML section ``name`` with ``fields`` (values as YAML text)."""
    return f"\n{name}:\n" + "".join(f"  {k}: {v}\n" for k, v in fields.items())


def _hardware_section(period_s: float = LOOP_PERIOD_S, **fields) -> str:
    """The ``hardware`` section of the test scenarios: ``status_period_s`` = ``period_s``
    (default: the loop period), then ``fields``."""
    return _section("hardware", {"status_period_s": f"{period_s:g}",
                                 "lcm_poll_period_s": f"{period_s / 2:g}", **fields})


def scenario_file(tmp_path: Path, url: str, period_s: float = LOOP_PERIOD_S,
                  **hardware) -> Path:
    """A copy of the default scenario at the control period ``period_s`` (default: the loop
    period :data:`LOOP_PERIOD_S`; ``simulation.controller_period_s`` and
    ``hardware.status_period_s`` both) with a ``hardware`` section (``lcm_url`` = ``url``, then
    ``hardware``'s fields)."""
    path = tmp_path / "scenario.yaml"
    path.write_text(_scenario_text(period_s)
                    + _hardware_section(period_s, lcm_url=f'"{url}"', **hardware))
    return path


def _loop_scenario_file() -> str:
    """:data:`LOOP_SCENARIO`'s file, written once per process into a private temporary folder."""
    import atexit
    import shutil
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="cowlift_loop_"))
    atexit.register(shutil.rmtree, folder, True)
    path = folder / "loop_scenario.yaml"
    path.write_text(_scenario_text() + _hardware_section())
    return str(path)


#: The overspeed margin of the process tests' relaxed scenarios (the default is 0.05: 5 % above
#: the nominal TCP speed for 20 ms trips the protective stop). On this loaded 2-core VM a
#: command a period late and the next one catching up move the robot 7–10 % above nominal for
#: two or three 8 ms periods (in one suite run of two, two dmp transports stopped on overspeed
#: at 0.213 and 0.219 m/s: through fake-fanuc and through driver-sim with the gripper); the
#: overspeed rule itself is tested in ``tests/test_safety.py`` and the hard cap
#: (``limits.tcp_speed_cap_m_s``, 0.25 m/s at once) is not relaxed.
RELAXED_OVERSPEED_MARGIN = 0.15


def relaxed_scenario_file(tmp_path: Path, url: str, safety: dict | None = None,
                          period_s: float = LOOP_PERIOD_S, **hardware) -> Path:
    """:func:`scenario_file` as the process tests run it: the loops at
    :data:`REALTIME_PRIORITY`, 0.2 s status and FT watchdog timeouts and the overspeed margin
    :data:`RELAXED_OVERSPEED_MARGIN`. This shared machine loses its CPUs for tens of ms at a
    time; a 50 ms watchdog would hold the robot on those stalls (safe, but the run would no
    longer be comparable). The 50 ms defaults are tested in ``test_watchdog.py``. ``hardware``
    and ``safety`` (a mapping of YAML values) add or override fields of those sections;
    ``period_s`` is the control period (:func:`scenario_file`)."""
    fields = {"realtime_priority": REALTIME_PRIORITY, "status_timeout_s": 0.2,
              "ft_timeout_s": 0.2, **hardware}
    path = scenario_file(tmp_path, url, period_s, **fields)
    text = path.read_text()
    assert "\nsafety:" not in text, f"{DEFAULT_SCENARIO} has a safety section: merge, not append"
    path.write_text(text + _section("safety", {
        "overspeed_margin_fraction": RELAXED_OVERSPEED_MARGIN, **(safety or {})}))
    return path


def hardware_cli(*args: str) -> list[str]:
    """The command line of ``cowlift <args>`` for the hardware sub-commands."""
    return [sys.executable, "-m", "cowlift_drake.cli", *args]


def driver_sim_cli(scenario: str | Path, url: str, report: Path, *extra: str, mode: str = "dmp",
                   max_wait_s: float = 60) -> list[str]:
    """``cowlift driver-sim`` for transport 1 in ``mode`` on ``url`` at
    :data:`REALTIME_PRIORITY`: it stops 1 s after the last command (or after ``max_wait_s``
    without one) and writes its report to ``report``; ``extra`` options appended."""
    return hardware_cli("driver-sim", str(scenario), "--transport", "1", "--mode", mode,
                        "--lcm-url", url, "--exit-after-idle", "1.0", "--max-wait",
                        str(max_wait_s), "--realtime-priority", str(REALTIME_PRIORITY),
                        "--report", str(report), *extra)


@contextmanager
def spawned(cmd: list[str], log: Path, timeout_s: float = 120.0):
    """Run ``cmd`` in the background (stdout+stderr to ``log``); always stopped on exit:
    SIGTERM (the driver writes its report), then SIGKILL after 10 s."""
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                cwd=Path(__file__).resolve().parents[1])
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


def wait_until(ready: Callable[[], object], timeout_s: float, log: Path, what: str):
    """Poll ``ready()`` every 50 ms until it returns a true value and return that value; after
    ``timeout_s`` fail with ``what`` and the tail of ``log`` (the output of the process awaited)."""
    deadline = time.monotonic() + timeout_s
    while not (value := ready()):
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {timeout_s} s:\n"
                                 + (log.read_text()[-3000:] if log.exists() else "(no log)"))
        time.sleep(0.05)
    return value


def wait_for_file(path: Path, log: Path, timeout_s: float = 60.0) -> None:
    """Block until ``path`` exists (it is not read: a pty link, say)."""
    wait_until(path.exists, timeout_s, log, f"no {path}")


def wait_for_text(path: Path, text: str, timeout_s: float = 60.0) -> str:
    """Block until ``text`` appears in the file ``path`` (a process's log); return its content."""
    def content():
        found = path.read_text() if path.exists() else ""
        return found if text in found else None
    return wait_until(content, timeout_s, path, f"{text!r} not in {path}")


def fake_fanuc_ports(path: Path, log: Path, timeout_s: float = 90.0) -> tuple[str, str]:
    """The (Stream Motion UDP, RMI TCP) ports ``cowlift fake-fanuc --ready-file path`` bound,
    as command-line strings, once it wrote them."""
    wait_until(path.exists, timeout_s, log, "fake-fanuc did not start")
    p = json.loads(path.read_text())
    return str(p["port"]), str(p["rmi_port"])


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def read_run(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A run's output folder: its ``summary.json`` and its ``log.csv`` (column → float array)."""
    with open(folder / "log.csv") as f:
        rows = list(csv.DictReader(f))
    return read_json(folder / "summary.json"), {k: np.array([float(r[k]) for r in rows])
                                                  for k in rows[0]}


SCENARIO = str(DEFAULT_SCENARIO)
#: The default scenario at the loop period (:data:`LOOP_PERIOD_S`): what the multi-process
#: tests give their peers (``driver-sim``, ``fake-fanuc``, the bridges) and load in-process.
LOOP_SCENARIO = _loop_scenario_file()


@pytest.fixture(scope="module", name="scenario")
def loop_scenario_fixture():
    """A process-test module's ``scenario`` fixture: :func:`loop_scenario` (the module imports
    this name; pytest registers it as ``scenario``)."""
    return loop_scenario()


def loop_scenario(period_s: float = LOOP_PERIOD_S):
    """:data:`LOOP_SCENARIO` loaded (a process-test module's ``scenario`` fixture returns
    it); at another control period ``period_s`` if given (both periods set)."""
    from cowlift_drake.scenario import load_scenario

    overrides = [] if period_s == LOOP_PERIOD_S else [
        f"simulation.controller_period_s={period_s:g}", f"hardware.status_period_s={period_s:g}"]
    return load_scenario(LOOP_SCENARIO, overrides=overrides)


def hold_ramp_s(scenario, planned) -> float:
    """The longest jerk-limited hold of ``planned`` on hardware (SigmaGate with hold_rates, as
    ``build_transport_diagram`` makes it): from σ ≤ 1 to rest within 1/R + R/Q (+ 20 ms)."""
    from cowlift_drake.execution import make_protective_stop
    from cowlift_drake.systems.sigma_gate import hold_rates
    from cowlift_drake.workcell import build_workcell_model

    plant = build_workcell_model(scenario.directives).plant
    accel = make_protective_stop(scenario, plant,
                                 plant.GetModelInstanceByName(scenario.robot_model_instance),
                                 hardware=True).accel_limit_rad_s2
    rate, rate2 = hold_rates(planned.timed.trajectory, accel, scenario.safety.stop_jerk_rad_s3,
                             scenario.velocity_scaling.sigma_max)
    return 1.0 / rate + rate / rate2 + 0.02


#: Largest distance between the executed TCP paths of a hardware run and its in-process
#: reference (m).
PATH_TOLERANCE_M = 0.002


def tcp_path(log) -> np.ndarray:
    """The TCP positions of a run log (``tcp_x_m``, ``tcp_y_m``, ``tcp_z_m`` columns), (N, 3) m."""
    return np.column_stack([np.asarray(log[k], float) for k in ("tcp_x_m", "tcp_y_m",
                                                                 "tcp_z_m")])


def curve_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from a point of ``a`` to the polyline ``b`` (m): for each x of ``a``,
    min over the segments [p, q] of ``b`` of |x − (p + w (q − p))|,
    w = clip((x − p)·(q − p) / |q − p|², 0, 1)."""
    p, q = b[:-1], b[1:]
    d = q - p
    length2 = np.maximum((d * d).sum(axis=1), 1e-18)
    worst = 0.0
    for x in a:
        w = np.clip(((x - p) * d).sum(axis=1) / length2, 0.0, 1.0)
        worst = max(worst, float(np.min(np.linalg.norm(x - (p + w[:, None] * d), axis=1))))
    return worst


def path_distance(a, b) -> float:
    """The two-sided distance between the TCP paths of the run logs ``a`` and ``b`` (m): the
    larger of :func:`curve_distance` either way."""
    return max(curve_distance(tcp_path(a), tcp_path(b)), curve_distance(tcp_path(b), tcp_path(a)))
