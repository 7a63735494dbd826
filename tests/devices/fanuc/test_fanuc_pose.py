"""The pose a FANUC controller reports (``devices/fanuc/pose.py``): the faceplate in FANUC's world
frame (REFERENCE.md §7), from the model, the fields, the fake and through the bridge's J3 check on
the real wire (status packets over loopback UDP).

Anchors (REFERENCE.md §7): at all-zero joints a CRX-25iA reports (930, −185, 950) mm,
(180, −90, 0)°; a CRX-10iA/L (the CRX-20iA/L's lengths, 0.245 / 0.710 / 0.540 / 0.150 /
0.160 m) at Stream Motion joints (92.678, 2.595, −1.380, −45.464, −27.230, −11.037)° reported
(20.166, 703.511, 504.091) mm, (−115.210, −26.319, 35.132)° (airo-fanuc controller-notes, measured).
"""

import socket
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from cowlift_drake.devices.fanuc import stream_motion as sm
from cowlift_drake.devices.fanuc.bridge import FanucBridge, FanucBridgeError
from cowlift_drake.devices.fanuc.fake import FakeFanuc, FakeOptions
from cowlift_drake.devices.fanuc.pose import FanucPose, pose_error, xyzwpr
from cowlift_drake.errors import CowliftError, ScenarioError
from cowlift_drake.scenario import load_scenario
from cowlift_drake.workcell import build_workcell_model, load_directives
from tests.procs import SCENARIO

#: The tolerances docs/hardware.md ("The J3 question") states for the model's pose at the anchors.
TOL_MM, TOL_DEG = 0.05, 0.01

ZERO_REPORTED = [930.0, -185.0, 950.0, 180.0, -90.0, 0.0]
PAIR_JOINTS_DEG = [92.678, 2.595, -1.380, -45.464, -27.230, -11.037]
PAIR_REPORTED = [20.166, 703.511, 504.091, -115.210, -26.319, 35.132]
CRX10IA_L = Path(__file__).resolve().parents[2] / "data" / "models" / "crx10ia_l_kinematics.urdf"
#: fanuc_description's chain lengths (l_base, l_2, l_4, l_5, l_6; m).
CRX30IA_LENGTHS = (0.370, 0.950, 0.750, 0.185, 0.180)
CRX10IA_L_LENGTHS = (0.245, 0.710, 0.540, 0.150, 0.160)


def crx_reported_pose(q_rad, lengths) -> RigidTransform:
    """An independent forward kinematics of a CRX (no URDF): fanuc_description's chain, J1 at
    l_base (z), J2 (y), J3 at l_2 along z (−y), J4 (−x), J5 at l_4 along x (−y), J6 at l_5
    along −y (−x), the flange l_6 along x, the faceplate the flange rotated by rpy (180°, −90°,
    0); returned in FANUC's world frame (l_base above the base)."""
    l_base, l_2, l_4, l_5, l_6 = lengths
    origins = [(0, 0, l_base), (0, 0, 0), (0, 0, l_2), (0, 0, 0), (l_4, 0, 0), (0, -l_5, 0)]
    axes = [(0, 0, 1), (0, 1, 0), (0, -1, 0), (-1, 0, 0), (0, -1, 0), (-1, 0, 0)]
    X = RigidTransform()
    for p, a, qi in zip(origins, axes, q_rad, strict=True):
        X = X.multiply(RigidTransform(np.asarray(p, float))).multiply(
            RigidTransform(RotationMatrix(AngleAxis(qi, np.asarray(a, float))), np.zeros(3)))
    X = X.multiply(RigidTransform(RollPitchYaw(np.pi, -np.pi / 2, 0), [l_6, 0, 0]))
    return RigidTransform([0, 0, -l_base]).multiply(X)


def _plant(urdf_text: str) -> tuple[MultibodyPlant, object]:
    plant = MultibodyPlant(0.0)
    (robot,) = Parser(plant).AddModelsFromString(urdf_text, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", robot))
    plant.Finalize()
    return plant, robot


@pytest.fixture(scope="module")
def crx25ia():
    model = build_workcell_model(None)
    yield model.plant, model.robot
    del model                          # it owns the plant: kept alive until here


@pytest.fixture(scope="module")
def crx10ia_l():
    return _plant(CRX10IA_L.read_text())


def _independent_and_coupled(joints_deg):
    """The model joints (rad) a status's joints mean in each J3 convention."""
    q = np.radians(joints_deg)
    coupled = q.copy()
    coupled[2] += coupled[1]          # coupled: J3 = q3 − q2
    return {"independent": q, "coupled": coupled}


# ---- the model ---------------------------------------------------------------------------

def test_the_models_frames_are_fanuc_descriptions(crx25ia):
    """``fanuc_world`` is 0.370 m above ``base_link`` (no rotation), ``faceplate`` the flange
    rotated by rpy (180°, −90°, 0) and the same frame as ``tool0``; the model's flange is
    fanuc_description's for any joints (the independent chain above)."""
    plant, robot = crx25ia
    pose = FanucPose(plant, robot)
    assert pose.world_source == "model frame crx25ia::fanuc_world"
    assert pose.faceplate_source == "model frame crx25ia::faceplate"
    np.testing.assert_allclose(pose.X_BW.GetAsMatrix4(),
                               RigidTransform([0, 0, 0.370]).GetAsMatrix4(), atol=1e-12)
    expected = RigidTransform(RollPitchYaw(np.radians([180.0, -90.0, 0.0])), np.zeros(3))
    assert pose.X_FP.IsNearlyEqualTo(expected, 1e-9)
    context = plant.CreateDefaultContext()
    tool0 = plant.GetFrameByName("tool0", robot).CalcPose(
        context, plant.GetFrameByName("faceplate", robot))
    assert tool0.IsNearlyIdentity(1e-12)
    rng = np.random.default_rng(23)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        got, want = pose(q), crx_reported_pose(q, CRX30IA_LENGTHS)
        assert got.IsNearlyEqualTo(want, 1e-9), (q, got, want)


def test_at_all_zero_joints_the_model_gives_what_a_crx25ia_reports(crx25ia):
    """(930, −185, 950) mm, (180, −90, 0)° within 0.05 mm / 0.01° — compared as rotations (the
    W/P/R numbers themselves differ at P = −90°: W and R are degenerate there). The old check,
    the URDF flange in base_link, is 370 mm and 180° off."""
    plant, robot = crx25ia
    pose = FanucPose(plant, robot)
    dp, dr = pose.error(np.zeros(6), ZERO_REPORTED)
    assert dp < TOL_MM and dr < TOL_DEG, (dp, dr)
    x = pose.xyzwpr(np.zeros(6))
    np.testing.assert_allclose(x[:3], ZERO_REPORTED[:3], atol=1e-9)
    assert x[4] == pytest.approx(-90.0, abs=1e-6)
    context = plant.CreateDefaultContext()
    old = plant.GetFrameByName("flange", robot).CalcPose(
        context, plant.GetFrameByName("base_link", robot))
    dp_old, dr_old = pose_error(old, ZERO_REPORTED)
    assert dp_old == pytest.approx(370.0, abs=1e-6) and dr_old == pytest.approx(180.0, abs=1e-6)


def test_the_measured_crx10ia_l_pair_fits_the_independent_j3_convention(crx10ia_l):
    """The REFERENCE pair: with the status's J3 read as the URDF's (independent) angle the
    CRX-10iA/L model gives the reported pose within 0.05 mm / 0.01° (the model file and the
    independent chain alike); read as coupled (q3 = J3 + J2) it is ~32 mm / 2.6° off."""
    plant, robot = crx10ia_l
    pose = FanucPose(plant, robot)
    q = _independent_and_coupled(PAIR_JOINTS_DEG)
    dp, dr = pose.error(q["independent"], PAIR_REPORTED)
    assert dp < TOL_MM and dr < TOL_DEG, (dp, dr)
    dp_chain, dr_chain = pose_error(crx_reported_pose(q["independent"], CRX10IA_L_LENGTHS),
                                    PAIR_REPORTED)
    assert dp_chain < TOL_MM and dr_chain < TOL_DEG, (dp_chain, dr_chain)
    dp_c, dr_c = pose.error(q["coupled"], PAIR_REPORTED)
    assert 30.0 < dp_c < 34.0 and 2.4 < dr_c < 2.8, (dp_c, dr_c)
    # The old comparison (flange in base_link) is far off on this robot too.
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot, q["independent"])
    old = plant.GetFrameByName("flange", robot).CalcPose(
        context, plant.GetFrameByName("base_link", robot))
    assert pose_error(old, PAIR_REPORTED)[0] > 200.0


def test_the_fields_replace_the_model_frames(crx10ia_l):
    """``world_offset_m`` / ``faceplate_rpy_deg`` give the same pose as the model frames; a
    model without the frames and no fields is refused naming the field to set."""
    plant, robot = crx10ia_l
    q = np.radians(PAIR_JOINTS_DEG)
    by_frames = FanucPose(plant, robot)(q)
    by_fields = FanucPose(plant, robot, [0.0, 0.0, 0.245], [180.0, -90.0, 0.0])
    assert by_fields.world_source == "hardware.fanuc.world_offset_m"
    assert by_fields.faceplate_source == "hardware.fanuc.faceplate_rpy_deg"
    assert by_fields(q).IsNearlyEqualTo(by_frames, 1e-9)
    text = "\n".join(line for line in CRX10IA_L.read_text().splitlines()
                     if not line.strip().startswith(('<frame name="fanuc_world"',
                                                     '<frame name="faceplate"')))
    bare, bare_robot = _plant(text)
    with pytest.raises(CowliftError, match=r"no frame 'fanuc_world': add it, or set "
                                           r"hardware\.fanuc\.world_offset_m"):
        FanucPose(bare, bare_robot)
    with pytest.raises(CowliftError, match=r"set hardware\.fanuc\.faceplate_rpy_deg"):
        FanucPose(bare, bare_robot, world_offset_m=[0, 0, 0.245])
    ok = FanucPose(bare, bare_robot, [0, 0, 0.245], [180, -90, 0])
    assert ok(q).IsNearlyEqualTo(by_frames, 1e-9)


def test_the_field_ranges_are_checked():
    with pytest.raises(ScenarioError, match=r"hardware\.fanuc\.world_offset_m: expected 3"):
        load_scenario(SCENARIO, overrides=["hardware.fanuc.world_offset_m=[0, 0.37]"])
    with pytest.raises(ScenarioError, match=r"hardware\.fanuc\.faceplate_rpy_deg\[1\]"):
        load_scenario(SCENARIO, overrides=["hardware.fanuc.faceplate_rpy_deg=[180, -270, 0]"])
    s = load_scenario(SCENARIO, overrides=["hardware.fanuc.world_offset_m=[0, 0, 0.245]"])
    assert s.hardware.fanuc.world_offset_m == [0, 0, 0.245]


# ---- the bridge's J3 check on the real wire -----------------------------------------------

def _crx10ia_l_scenario(tmp_path, *overrides):
    """The default scenario with the CRX-10iA/L kinematics model as the robot (the wrist
    sensor and gripper on its tool0)."""
    dmd = tmp_path / "crx10ia_l.dmd.yaml"
    dmd.write_text(f"""directives:
- add_model: {{name: crx25ia, file: "{CRX10IA_L.as_uri()}"}}
- add_weld: {{parent: world, child: crx25ia::base_link}}
- add_model: {{name: ft300, file: package://cowlift_models/robotiq_ft300/robotiq_ft300.sdf}}
- add_weld: {{parent: crx25ia::tool0, child: ft300::mount}}
- add_model: {{name: gripper, file: package://cowlift_models/robotiq_2f140/robotiq_2f140.sdf}}
- add_weld: {{parent: ft300::ft_sensor, child: gripper::mount}}
""")
    scenario = load_scenario(SCENARIO, overrides=list(overrides))
    scenario.directives = load_directives(dmd)
    return scenario


class _Wire:
    """A bridge (not brought up: only its socket and checks) and the controller's side of the
    UDP link on loopback (a socket of the test's, or ``controller_port``'s: the fake's)."""

    def __init__(self, scenario, controller_port: int | None = None):
        self.controller = None
        if controller_port is None:
            self.controller = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.controller.bind(("127.0.0.1", 0))
            controller_port = self.controller.getsockname()[1]
        self.bridge = FanucBridge(scenario, "127.0.0.1", port=controller_port,
                                  lcm=DrakeLcm("memq://"))

    def status(self, joints_deg, pose) -> sm.Status:
        """``joints_deg`` and ``pose`` encoded as a status (v3), sent, and as the bridge
        received it."""
        data = sm.encode_status(sm.Status(7, 1 | 4, 0, 0, 28, list(pose), list(joints_deg),
                                          [0.0] * 6))
        self.controller.sendto(data, self.bridge.sock.getsockname())
        return self.bridge._wait_status(2.0, "the test's status")

    def close(self):
        self.bridge.sock.close()
        if self.controller is not None:
            self.controller.close()


@pytest.fixture
def wire_factory():
    made = []

    def make(scenario, controller_port=None):
        made.append(_Wire(scenario, controller_port))
        return made[-1]

    yield make
    for w in made:
        w.close()


def test_the_bridge_accepts_the_measured_crx10ia_l_pair(tmp_path, wire_factory):
    """The REFERENCE pair as a status packet, over loopback UDP: the bridge on the CRX-10iA/L
    model accepts it (independent J3) with an error < 0.05 mm / 0.01°; set to ``coupled`` it
    refuses, naming ``independent``."""
    wire = wire_factory(_crx10ia_l_scenario(tmp_path))
    st = wire.status(PAIR_JOINTS_DEG, PAIR_REPORTED)
    wire.bridge._check_j3(st)
    check = wire.bridge.report.j3_check
    assert check["independent"]["position_mm"] < TOL_MM, check
    assert check["independent"]["rotation_deg"] < TOL_DEG, check
    assert check["coupled"]["position_mm"] > 30.0, check

    wire = wire_factory(_crx10ia_l_scenario(tmp_path, "hardware.fanuc.j3_convention=coupled"))
    st = wire.status(PAIR_JOINTS_DEG, PAIR_REPORTED)
    with pytest.raises(FanucBridgeError) as err:
        wire.bridge._check_j3(st)
    assert "hardware.fanuc.j3_convention: 'coupled' does not fit" in str(err.value)
    assert "the convention that fits is 'independent'" in str(err.value)


def test_a_status_in_the_wrong_j3_convention_is_refused_naming_the_one_that_fits(
        tmp_path, wire_factory):
    """The same robot pose with J3 sent coupled (J3 − J2 = −3.975°, what RMI reads there): the
    bridge (``independent``) refuses and names ``coupled``."""
    wire = wire_factory(_crx10ia_l_scenario(tmp_path))
    joints = list(PAIR_JOINTS_DEG)
    joints[2] -= joints[1]
    st = wire.status(joints, PAIR_REPORTED)
    with pytest.raises(FanucBridgeError) as err:
        wire.bridge._check_j3(st)
    msg = str(err.value)
    assert "hardware.fanuc.j3_convention: 'independent' does not fit" in msg, msg
    assert "the convention that fits is 'coupled'" in msg, msg
    assert "faceplate pose in FANUC's world frame" in msg, msg


def test_the_bridge_accepts_a_crx25ia_at_zero_and_names_the_frames_when_nothing_fits(
        wire_factory):
    """The CRX-25iA at all-zero joints as a controller reports it: accepted within 0.05 mm /
    0.01°. The same status with the flange in base_link (the old frames) fits no convention:
    the message names where FANUC's world frame and the faceplate came from."""
    wire = wire_factory(load_scenario(SCENARIO))
    wire.bridge._check_j3(wire.status([0.0] * 6, ZERO_REPORTED))
    check = wire.bridge.report.j3_check
    for c in ("independent", "coupled"):     # J2 = 0: the conventions agree
        assert check[c]["position_mm"] < TOL_MM and check[c]["rotation_deg"] < TOL_DEG, check
    with pytest.raises(FanucBridgeError) as err:
        wire.bridge._check_j3(wire.status([0.0] * 6, [930.0, -185.0, 1320.0, 0.0, 0.0, 0.0]))
    msg = str(err.value)
    assert "370.0 mm / 180.00°" in msg, msg
    assert "no J3 convention fits" in msg and "model frame crx25ia::fanuc_world" in msg, msg
    assert "model frame crx25ia::faceplate" in msg, msg


# ---- the fake reports the same frames -----------------------------------------------------

@pytest.mark.parametrize("convention", ["independent", "coupled"])
def test_the_fake_reports_the_faceplate_in_fanucs_world_frame(wire_factory, convention):
    """The fake's status at its start pose, over loopback UDP to a bridge: the pose is the
    independent chain's (CRX-25iA lengths) to float32, and the bridge's check fits the fake's
    convention within 0.05 mm / 0.01° (and refuses the other one, naming it)."""
    scenario = load_scenario(SCENARIO)
    q0 = np.radians([10.0, 20.0, -30.0, 40.0, -50.0, 60.0])
    fake = FakeFanuc(scenario, None, FakeOptions(j3_convention=convention), partner=False,
                     q_start=q0)
    try:
        wire = wire_factory(load_scenario(
            SCENARIO, overrides=[f"hardware.fanuc.j3_convention={convention}"]), fake.port)
        fake.peer = wire.bridge.sock.getsockname()
        fake.sock.sendto(fake._status_packet(), fake.peer)
        st = wire.bridge._wait_status(2.0, "the fake's status")
        want = xyzwpr(crx_reported_pose(q0, CRX30IA_LENGTHS))
        np.testing.assert_allclose(st.position[:3], want[:3], atol=1e-3)
        assert pose_error(crx_reported_pose(q0, CRX30IA_LENGTHS), st.position[:6])[1] < 1e-4
        wire.bridge._check_j3(st)
        e = wire.bridge.report.j3_check[convention]
        assert e["position_mm"] < TOL_MM and e["rotation_deg"] < TOL_DEG, e
        other = "coupled" if convention == "independent" else "independent"
        wrong = wire_factory(load_scenario(
            SCENARIO, overrides=[f"hardware.fanuc.j3_convention={other}"]), fake.port)
        with pytest.raises(FanucBridgeError, match=f"the convention that fits is '{convention}'"):
            wrong.bridge._check_j3(st)
    finally:
        fake.rmi.close()
        fake.sock.close()
