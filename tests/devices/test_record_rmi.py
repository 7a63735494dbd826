"""``cowlift record-demo --source rmi`` against ``cowlift fake-fanuc --hand-guide``: the fake's RMI
responder reports a scripted hand-guided motion (degrees, 0.001°, J3 coupled to J2) at the
recorder's ≈ 15 Hz; the written demo follows that motion in the model's convention."""

import numpy as np

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.devices.driver_sim import hand_guide_trajectory
from cowlift_drake.dmp.demo import Demo, load_demo, save_demo
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.procs import SCENARIO, fake_fanuc_ports, hardware_cli, spawned


def _scripted_demo(q0: np.ndarray) -> Demo:
    """2 s of minimum-jerk motion of J1 (+0.3 rad), J2 (−0.15 rad) and J3 (+0.2 rad)."""
    t = np.linspace(0.0, 2.0, 201)
    x = t / 2.0
    shape = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
    q = q0 + np.outer(shape, [0.3, -0.15, 0.2, 0.0, 0.0, 0.0])
    return Demo(t_s=t, q=q, joint_names=tuple(f"joint_{i}" for i in range(1, 7)))


def test_record_demo_from_rmi_follows_the_hand_guided_motion(tmp_path):
    scenario = load_scenario(SCENARIO)
    q0 = TransportPlanner(scenario).query(0).q_start
    script = _scripted_demo(q0)
    save_demo(tmp_path / "script.csv", script)
    ports_file, log = tmp_path / "ports.json", tmp_path / "fake.log"
    cmd = hardware_cli("fake-fanuc", SCENARIO, "--port", "0", "--rmi-port", "0", "--human",
                       "none", "--ready-file", str(ports_file), "--hand-guide",
                       str(tmp_path / "script.csv"), "--lead-in", "0.6", "--tail", "1.0")
    out = tmp_path / "demo.csv"
    with spawned(cmd, log):
        _, rmi_port = fake_fanuc_ports(ports_file, log)
        rc = cowlift_main(["record-demo", SCENARIO, "--source", "rmi", "--robot", "127.0.0.1",
                           "--rmi-port", rmi_port, "--out", str(out), "--quiet"])
    assert rc == 0, log.read_text()[-2000:]
    demo = load_demo(out)
    # Resampled to 10 ms; starts at rest (pre-roll) and ends at rest (still time).
    np.testing.assert_allclose(np.diff(demo.t_s), 0.01, atol=1e-9)
    assert 2.0 + 0.3 <= demo.duration_s <= 2.0 + 0.3 + 0.5 + 0.5, demo.duration_s
    np.testing.assert_allclose(demo.q[0], q0, atol=2e-3)
    np.testing.assert_allclose(demo.q[-1], script.q[-1], atol=1e-4)
    # Every recorded sample lies on the scripted path (model convention: with J3 taken as
    # independent it would be off by |Δq2| = 0.15 rad at the end).
    ref = hand_guide_trajectory(script, 0.0, 0.0)
    dense = np.array([ref.value(t).ravel() for t in np.linspace(0.0, 2.0, 2001)])
    dist = np.array([np.min(np.max(np.abs(dense - q), axis=1)) for q in demo.q])
    assert np.max(dist) < 2e-3, np.max(dist)
    # ... and it moved through the whole motion.
    moved = demo.q.max(axis=0) - demo.q.min(axis=0)
    np.testing.assert_allclose(moved[:3], [0.3, 0.15, 0.2], atol=2e-3)
