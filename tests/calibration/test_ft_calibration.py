"""``cowlift calibrate-ft``: the least-squares fit (synthetic readings), the simulated sensor's
mounting truth, the measured-payload fields, and the command end to end on the simulated
station (the issue's tolerances: bias 0.05 N / 0.005 N·m, mass 2 %, centre of mass 5 mm,
mounting yaw 0.5°, from noisy readings), with ``--check`` passing and failing."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from pydrake.math import RollPitchYaw

from cowlift_drake.calibration.fit import (
    CalibrationFitError,
    check_residuals,
    fit_calibration,
    gravity_wrench_S,
    rotate_wrench,
    rotation_rpy_deg,
)
from cowlift_drake.calibration.procedure import fragment_overrides, model_payload
from cowlift_drake.cli import main
from cowlift_drake.execution import build_transport_diagram, payload_in_sensor_frame
from cowlift_drake.paths import REPO_ROOT
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.ports import FT_SENSOR_FRAME, station_frame
from cowlift_drake.systems.ft_sensor import FtSensorModel

SCENARIO = REPO_ROOT / "scenarios" / "cowl_lip_transport.yaml"
#: Simulation truth of the calibration test: bias (physical frame) and mounting.
TRUE_OFFSET = [0.03, -0.02, 0.01, 1.5, -2.0, 3.0]
TRUE_RPY_DEG = [0.8, -0.5, 12.0]
TRUTH = [f"ft_sensor.offset={TRUE_OFFSET}", f"ft_sensor.mounting_rpy_deg={TRUE_RPY_DEG}"]


def _synthetic(n_poses=8, rpy=(1.0, -0.7, 12.0), noise=(5e-4, 1e-2), seed=1, tilt=0.7):
    rng = np.random.default_rng(seed)
    R_WS = np.array([RollPitchYaw(np.array([np.pi, 0, 0]) + rng.uniform(-tilt, tilt, 3))
                     .ToRotationMatrix().matrix() for _ in range(n_poses)])
    m, c = 7.3, np.array([0.01, -0.02, 0.15])
    b_P = np.array([0.05, -0.1, 0.02, 1.5, -2.0, 3.0])
    R_SP = rotation_rpy_deg(rpy)
    w_P = rotate_wrench(R_SP.T, gravity_wrench_S(R_WS, m, c)) + b_P
    w_P += rng.normal(size=w_P.shape) * np.repeat(noise, 3)
    return R_WS, w_P, m, c, b_P, R_SP


def test_fit_recovers_mounting_bias_and_payload_from_synthetic_readings():
    R_WS, w_P, m, c, b_P, R_SP = _synthetic()
    cal = fit_calibration(R_WS, w_P, force_noise_N=1e-2, torque_noise_Nm=5e-4)
    np.testing.assert_allclose(cal.mounting_rpy_deg, [1.0, -0.7, 12.0], atol=0.05)
    assert cal.mass_kg == pytest.approx(m, rel=1e-3)
    np.testing.assert_allclose(cal.com_S_m, c, atol=5e-4)
    assert np.all(np.abs(cal.bias_P - b_P) <= [2e-3] * 3 + [2e-2] * 3)
    assert np.all(np.abs(cal.bias_S - rotate_wrench(R_SP, b_P)) <= [2e-3] * 3 + [3e-2] * 3)
    assert np.all(cal.residual_rms[3:] < 0.03) and np.all(cal.residual_rms[:3] < 2e-3)
    assert cal.condition_number < 100 and not cal.warnings
    # What the compensation leaves of the readings once the bridge applies the fitted mounting.
    received = rotate_wrench(rotation_rpy_deg(cal.mounting_rpy_deg), w_P)
    left = check_residuals(R_WS, received, bias_S=cal.bias_S, mass_kg=cal.mass_kg,
                           com_S_m=cal.com_S_m)
    assert np.abs(left[:, 3:]).max() < 0.05 and np.abs(left[:, :3]).max() < 3e-3


def test_fit_undoes_the_rotation_the_bridge_already_applies():
    R_WS, w_P, m, _, _, _ = _synthetic(rpy=(0.0, 0.0, 20.0))
    applied = [0.0, 0.0, 15.0]   # the scenario's (wrong) mounting, applied by the bridge
    received = rotate_wrench(rotation_rpy_deg(applied), w_P)
    cal = fit_calibration(R_WS, received, applied_rpy_deg=applied, rotation="yaw",
                          force_noise_N=1e-2, torque_noise_Nm=5e-4)
    assert cal.mounting_rpy_deg[2] == pytest.approx(20.0, abs=0.05)
    assert cal.mounting_rpy_deg[:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert cal.mass_kg == pytest.approx(m, rel=1e-3)


def test_fit_refuses_too_few_or_untilted_poses_and_flags_a_weak_pose_set():
    R_WS, w_P, *_ = _synthetic()
    with pytest.raises(CalibrationFitError, match="at least 4 static poses"):
        fit_calibration(R_WS[:3], w_P[:3])
    same = np.repeat(R_WS[:1], 5, axis=0)
    with pytest.raises(CalibrationFitError, match="do not tilt the sensor enough"):
        fit_calibration(same, np.repeat(w_P[:1], 5, axis=0))
    # Tilts about one axis only: gravity stays in a plane of S, the fit is poorly identified.
    R_plane = np.array([RollPitchYaw(np.pi + a, 0, 0).ToRotationMatrix().matrix()
                        for a in np.radians([-40, -20, 0, 20, 40])])
    _, _, m, c, b_P, R_SP = _synthetic()
    w_plane = rotate_wrench(R_SP.T, gravity_wrench_S(R_plane, m, c)) + b_P
    cal = fit_calibration(R_plane, w_plane)
    assert cal.warnings and "poorly identified" in cal.warnings[0]


def test_sensor_mounting_truth_and_reported_rotation():
    w = np.array([0.3, -0.2, 0.1, 10.0, -20.0, -60.0])
    plain = FtSensorModel(force_noise_N=0, torque_noise_Nm=0, force_resolution_N=0,
                          torque_resolution_Nm=0)
    assert plain.measure(w, 0)[0].tolist() == w.tolist()   # defaults: untouched
    rpy = [2.0, -1.0, 30.0]
    offset = [0.01, 0.02, 0.03, 1.0, 2.0, 3.0]
    mounted = FtSensorModel(force_noise_N=0, torque_noise_Nm=0, force_resolution_N=0,
                            torque_resolution_Nm=0, mounting_rpy_deg=rpy, offset=offset)
    R = rotation_rpy_deg(rpy)
    np.testing.assert_allclose(mounted.measure(w, 0)[0], rotate_wrench(R.T, w) + offset,
                               atol=1e-12)
    corrected = FtSensorModel(force_noise_N=0, torque_noise_Nm=0, force_resolution_N=0,
                              torque_resolution_Nm=0, mounting_rpy_deg=rpy, offset=offset,
                              reported_rpy_deg=rpy)
    np.testing.assert_allclose(corrected.measure(w, 0)[0], w + rotate_wrench(R, offset),
                               atol=1e-12)


@pytest.fixture(scope="module")
def planned_default():
    scenario = load_scenario(SCENARIO)
    return scenario, TransportPlanner(scenario).plan(0)


def test_measured_payload_fields_replace_the_model_payload_only_when_set(planned_default):
    scenario, planned = planned_default
    loop = build_transport_diagram(scenario, planned, "dmp")
    comp = loop.diagram.GetSubsystemByName("wrench_compensation")
    plant = loop.model_plant   # the welded model (the station's lip is a free body)
    mass, com = payload_in_sensor_frame(plant, station_frame(plant, FT_SENSOR_FRAME))
    assert comp.payload[0] == mass and comp.payload[1].tolist() == com.tolist()
    measured = load_scenario(SCENARIO, overrides={"wrench_compensation.payload_mass_kg": 7.25,
                                                  "wrench_compensation.payload_com_m":
                                                  [0.1, 0.02, 0.2]})
    comp = build_transport_diagram(measured, planned, "dmp").diagram.GetSubsystemByName(
        "wrench_compensation")
    assert comp.payload[0] == 7.25 and comp.payload[1].tolist() == [0.1, 0.02, 0.2]
    assert model_payload(measured)[0] == 7.25
    with pytest.raises(Exception, match=r"wrench_compensation\.payload_mass_kg"):
        load_scenario(SCENARIO, overrides={"wrench_compensation.payload_mass_kg": -1.0})


def test_calibrate_ft_on_the_simulated_station_recovers_the_truth(tmp_path, capsys):
    out = tmp_path / "ft_calibration.yaml"
    sets = [a for s in TRUTH for a in ("--set", s)]
    assert main(["calibrate-ft", str(SCENARIO), *sets, "--out", str(out), "--quiet",
                 "--settle", "0.5"]) == 0
    fragment = yaml.safe_load(out.read_text())
    scenario = load_scenario(SCENARIO)
    true_mass, true_com = model_payload(scenario)
    true_bias_S = rotate_wrench(rotation_rpy_deg(TRUE_RPY_DEG), np.array(TRUE_OFFSET))
    comp = fragment["wrench_compensation"]
    bias = np.array(comp["bias"])
    assert np.abs(bias[3:] - true_bias_S[3:]).max() <= 0.05        # N
    assert np.abs(bias[:3] - true_bias_S[:3]).max() <= 0.005       # N·m
    assert abs(comp["payload_mass_kg"] - true_mass) <= 0.02 * true_mass
    assert np.linalg.norm(np.array(comp["payload_com_m"]) - true_com) <= 0.005
    rpy = fragment["hardware"]["ft300"]["mounting_rpy_deg"]
    assert abs(rpy[2] - TRUE_RPY_DEG[2]) <= 0.5
    np.testing.assert_allclose(rpy[:2], TRUE_RPY_DEG[:2], atol=0.5)
    capsys.readouterr()

    # --check with the fragment applied passes; the uncalibrated scenario fails (exit 1).
    calibrated = [f"{k}={v}" for k, v in fragment_overrides(fragment).items()]
    quick = ["--wrist-offsets", "0,0,0;0,45,0;45,0,90", "--sample", "0.3", "--settle", "0.4"]
    sets += [a for s in calibrated for a in ("--set", s)]
    assert main(["calibrate-ft", str(SCENARIO), *sets, "--check", *quick, "--quiet"]) == 0
    assert "PASS" in capsys.readouterr().out
    truth_only = [a for s in TRUTH for a in ("--set", s)]
    assert main(["calibrate-ft", str(SCENARIO), *truth_only, "--check", *quick,
                 "--quiet"]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_calibrate_ft_refuses_a_colliding_pose_before_moving(tmp_path, capsys):
    out = tmp_path / "never.yaml"
    # Tipping the wrist 170° sweeps the part through the robot/table.
    code = main(["calibrate-ft", str(SCENARIO), "--out", str(out),
                 "--wrist-offsets", "0,0,0;0,120,0;0,-120,0;90,0,0"])
    err = capsys.readouterr().err
    assert code == 2 and "calibrate-ft: error:" in err and "calibration pose" in err
    assert not out.exists()
