"""driver-sim and record-demo as separate processes, driven over loopback LCM from this one."""

import time

import numpy as np
from drake import lcmt_iiwa_status
from pydrake.lcm import DrakeLcm

from cowlift_drake.devices.driver_sim import hand_guide_trajectory
from cowlift_drake.dmp.demo import load_demo, minimum_jerk_demo, save_demo
from cowlift_drake.dmp.primitive import Dmp
from cowlift_drake.link.protocol import decode_status, encode_command
from tests.procs import SCENARIO, hardware_cli, read_json, spawned, unique_url, wait

Q_A = np.array([1.2769, 0.09416, 0.10173, -0.00036, -1.57802, -1.27603])
Q_B = np.array([0.3, 0.0, 0.2, 0.0, -1.7, -0.3])


def test_driver_rejects_and_reports_unsafe_commands(tmp_path):
    """A (bad) controller in this process; the bridge must not execute what it rejects."""
    url = unique_url()
    report = tmp_path / "driver.json"
    log = tmp_path / "driver.log"
    lcm = DrakeLcm(url)
    status = []
    lcm.Subscribe("COWLIFT_STATUS", lambda data: status.append(lcmt_iiwa_status.decode(data)))
    cmd = hardware_cli("driver-sim", SCENARIO, "--lcm-url", url, "--human", "none",
                       "--duration", "1.5", "--max-wait", "30", "--report", str(report))
    with spawned(cmd, log) as proc:
        deadline = time.monotonic() + 60
        while not status and time.monotonic() < deadline:
            lcm.HandleSubscriptions(100)
        assert status, log.read_text()
        q0 = decode_status(status[-1], 6, True)[0].q
        far = q0 + np.r_[0.3, 0, 0, 0, 0, 0]                         # 75 rad/s in 4 ms
        beyond = np.r_[q0[:5], 4.0]                                  # joint 6 limit 3.93 rad
        nan = np.r_[q0[:2], np.nan, q0[3:]]
        plan = [(0, q0), (4000, far), (8000, beyond), (12000, nan), (16000, np.r_[q0, 0.0]),
                (20000, q0 + 0.0005)]                                # the last one is fine
        for utime, q in plan:
            lcm.Publish("COWLIFT_COMMAND", encode_command(utime, q, True).encode())
            t_end = time.monotonic() + 0.05
            while time.monotonic() < t_end:
                lcm.HandleSubscriptions(5)
        assert wait(proc, log, 60) == 0, log.read_text()
    r = read_json(report)
    assert r["started"] and r["commands"]["accepted"] == 2 and r["commands"]["rejected"] == 4
    details = [e["detail"] for e in r["rejections"]]
    assert "joint 1 would move at 75.000 rad/s" in details[0]
    assert "joint 6 command 4.0000 rad is beyond its limits" in details[1]
    assert "non-finite" in details[2] and "7 joints, expected 6" in details[3]
    # The bridge executed only the accepted setpoints: it reports them in the status, and the
    # robot never got near the rejected ones.
    executed = np.array([decode_status(m, 6, True)[0].q_commanded for m in status])
    assert np.max(np.abs(executed - q0)) <= 0.0005 + 1e-9
    assert np.max(np.abs(np.array(r["q_final_rad"]) - (q0 + 0.0005))) < 2e-3
    assert r["max_joint_speed_ratio"] < 0.05


def test_record_demo_of_a_hand_guided_motion_fits_a_dmp(tmp_path):
    url = unique_url()
    script = minimum_jerk_demo(Q_A, Q_B, duration_s=3.0, n_samples=601,
                               bump_rad=[0.0, -0.15, 0.1, 0.0, 0.1, 0.0],
                               joint_names=[f"joint_{i}" for i in range(1, 7)])
    guide = tmp_path / "guide.csv"
    save_demo(guide, script)
    out = tmp_path / "recorded.csv"
    rec_log, drv_log = tmp_path / "record.log", tmp_path / "driver.log"
    record = hardware_cli("record-demo", SCENARIO, "--out", str(out), "--lcm-url", url,
                          "--wait", "60", "--max-duration", "90")
    driver = hardware_cli("driver-sim", SCENARIO, "--hand-guide", str(guide), "--lcm-url", url,
                          "--lead-in", "1.0", "--tail", "1.5")
    with spawned(record, rec_log) as recorder:
        time.sleep(1.0)   # the recorder listens before the teaching session starts
        with spawned(driver, drv_log) as bridge:
            assert wait(bridge, drv_log, 90) == 0, drv_log.read_text()
            assert wait(recorder, rec_log, 30) == 0, rec_log.read_text()

    demo = load_demo(out)
    assert demo.joint_names == tuple(f"joint_{i}" for i in range(1, 7))
    # Motion detection kept the rest before (pre-roll) and after (still time) the motion.
    assert 3.0 + 0.3 <= demo.duration_s <= 3.0 + 0.3 + 0.5 + 0.3
    np.testing.assert_allclose(demo.q[0], Q_A, atol=2e-3)
    np.testing.assert_allclose(demo.q[-1], Q_B, atol=2e-3)

    # A DMP fitted to the recording reproduces the guided motion (aligned in time).
    dmp = Dmp.fit(demo.t_s, demo.q)
    rollout = dmp.rollout(demo.t_s).y
    scripted = hand_guide_trajectory(script, 1.0, 1.5)
    best = None
    for t0 in np.arange(0.0, 1.5, 0.002):
        ref = np.array([scripted.value(t0 + t).ravel() for t in demo.t_s[::10]])
        err = float(np.sqrt(np.mean((ref - demo.q[::10]) ** 2)))
        if best is None or err < best[0]:
            best = (err, t0)
    _, t0 = best
    ref = np.array([scripted.value(t0 + t).ravel() for t in demo.t_s])
    recording_rmse = float(np.sqrt(np.mean((demo.q - ref) ** 2)))
    dmp_rmse = float(np.sqrt(np.mean((rollout - ref) ** 2)))
    assert recording_rmse < 3e-3, recording_rmse
    assert dmp_rmse < 5e-3, dmp_rmse
    assert np.max(np.abs(rollout[-1] - Q_B)) < 5e-3
