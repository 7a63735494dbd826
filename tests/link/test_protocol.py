"""Wire protocol: FANUC J3 convention, message encoding/validation, the hardware config."""

import dataclasses
import math

import numpy as np
import pytest
from drake import lcmt_force_torque, lcmt_iiwa_command, lcmt_iiwa_status
from hypothesis import given, settings
from hypothesis import strategies as st

from cowlift_drake.errors import ScenarioError
from cowlift_drake.link.config import (
    DEFAULT_LCM_URL,
    HardwareConfig,
    check_local_url,
    hardware_config,
    validate_hardware_config,
)
from cowlift_drake.link.protocol import (
    decode_command,
    decode_ft,
    decode_status,
    encode_command,
    encode_ft,
    encode_status,
    from_wire,
    ft_out_of_range,
    to_wire,
)
from cowlift_drake.link.streams import TolerantSerializer, shared_message_type

angles = st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6).map(np.array)


@settings(deadline=None, max_examples=100)
@given(angles)
def test_fanuc_j3_convention_round_trip(q):
    wire = to_wire(q, True)
    # FANUC measures J3 relative to J2: J3 = q3 - q2; every other joint is unchanged.
    assert wire[2] == pytest.approx(q[2] - q[1])
    np.testing.assert_array_equal(np.delete(wire, 2), np.delete(q, 2))
    np.testing.assert_allclose(from_wire(wire, True), q, atol=1e-12)
    np.testing.assert_array_equal(to_wire(q, False), q)


def test_command_round_trip_through_bytes():
    q = np.array([0.1, -0.4, 0.7, 0.0, 1.1, -0.2])
    msg = encode_command(123456, q, fanuc_j3=True)
    assert msg.joint_position[2] == pytest.approx(0.7 + 0.4)
    back, reason = decode_command(lcmt_iiwa_command.decode(msg.encode()), 6, True)
    assert reason == ""
    np.testing.assert_allclose(back, q, atol=1e-12)


def test_status_validation_names_the_fault():
    q, v = np.linspace(-1, 1, 6), np.full(6, 0.1)
    ok, reason = decode_status(lcmt_iiwa_status.decode(
        encode_status(8000, q, v, q, True).encode()), 6, True)
    assert reason == "" and ok.utime == 8000
    np.testing.assert_allclose(ok.q, q, atol=1e-12)
    np.testing.assert_allclose(ok.v, v, atol=1e-12)

    wrong = encode_status(8000, q, v, q, True, num_joints=7)
    assert wrong.num_joints == 7 and len(wrong.joint_position_measured) == 7
    bad, reason = decode_status(lcmt_iiwa_status.decode(wrong.encode()), 6, True)
    assert bad is None and "7 joints, expected 6" in reason

    q_nan = q.copy()
    q_nan[4] = math.nan
    bad, reason = decode_status(encode_status(1, q_nan, v, q, True), 6, True)
    assert bad is None and "non-finite" in reason


def test_ft_order_and_range():
    w = np.array([1.0, 2.0, 3.0, 10.0, 20.0, 30.0])   # [τ; f]
    msg = lcmt_force_torque.decode(encode_ft(42, w).encode())
    assert (msg.tx, msg.fz, msg.timestamp) == (1.0, 30.0, 42)
    np.testing.assert_array_equal(decode_ft(msg), w)
    assert ft_out_of_range(w, 300.0, 30.0) == ""
    assert "force" in ft_out_of_range(np.array([0, 0, 0, 0, 0, -300.0]), 300.0, 30.0)
    assert "torque" in ft_out_of_range(np.array([0, 30.5, 0, 0, 0, 0]), 300.0, 30.0)


def test_tolerant_serializer_ignores_garbage_and_shares_messages():
    import copy

    from pydrake.common.value import AbstractValue

    ser = TolerantSerializer(lcmt_iiwa_status)
    value = ser.CreateDefaultValue()
    ser.Deserialize(b"not an lcm message", value)
    assert ser.undecodable == 1 and value.get_value().utime == 0
    ser.Deserialize(encode_status(5, np.zeros(6), np.zeros(6), np.zeros(6), True).encode(), value)
    msg = value.get_value()
    assert msg.utime == 5 and isinstance(msg, lcmt_iiwa_status)
    assert copy.deepcopy(msg) is msg   # decoded messages are shared, not deep-copied
    assert isinstance(AbstractValue.Make(msg).Clone().get_value(), shared_message_type(
        lcmt_iiwa_status))


def test_config_defaults_are_local_and_valid(monkeypatch):
    monkeypatch.delenv("LCM_DEFAULT_URL", raising=False)
    cfg = HardwareConfig()
    assert cfg.resolved_url() == DEFAULT_LCM_URL and "ttl=0" in DEFAULT_LCM_URL
    validate_hardware_config(cfg)
    monkeypatch.setenv("LCM_DEFAULT_URL", "udpm://239.241.129.92:20999?ttl=0")
    assert HardwareConfig().resolved_url().endswith(":20999?ttl=0")
    assert HardwareConfig(lcm_url="memq://").resolved_url() == "memq://"


def test_config_refuses_traffic_off_the_machine_and_bad_fields():
    with pytest.raises(ScenarioError, match=r"ttl=1.*leave this machine"):
        check_local_url("udpm://239.241.129.92:20185?ttl=1")
    check_local_url("udpm://239.241.129.92:20185?ttl=1", allow_remote=True)
    with pytest.raises(ScenarioError, match=r"hardware\.lcm_url"):
        validate_hardware_config(HardwareConfig(lcm_url="tcpq://somewhere:7700"))
    with pytest.raises(ScenarioError, match=r"hardware\.ft_channel.*also"):
        validate_hardware_config(HardwareConfig(ft_channel="COWLIFT_STATUS"))
    with pytest.raises(ScenarioError, match=r"hardware\.status_timeout_s"):
        validate_hardware_config(HardwareConfig(status_timeout_s=0.002))
    with pytest.raises(ScenarioError, match=r"hardware\.driver_speed_limit_fraction"):
        validate_hardware_config(HardwareConfig(driver_speed_limit_fraction=1.5))


def test_config_ranges_are_the_scenario_loaders_and_cover_the_nested_sections():
    """One table (HARDWARE_FIELD_RANGES) for the scenario loader and validate_hardware_config:
    a value out of range, in a nested section too, is one line naming field and range."""
    from cowlift_drake.link.config import HARDWARE_FIELD_RANGES, FanucConfig
    from cowlift_drake.scenario import FIELD_RANGES

    assert {f"hardware.{k}": r for k, r in HARDWARE_FIELD_RANGES.items()} == {
        k: r for k, r in FIELD_RANGES.items() if k.startswith("hardware.")}
    with pytest.raises(ScenarioError, match=r"^hardware\.fanuc\.port: expected a positive "
                                            r"integer ≥ 1 and ≤ 65535 \(a UDP port\), got 0$"):
        validate_hardware_config(HardwareConfig(fanuc=FanucConfig(port=0)))
    with pytest.raises(ScenarioError, match=r"^hardware\.realtime_priority: expected an integer "
                                            r"≥ 0 and ≤ 99 \(0 = off\), got 100$"):
        validate_hardware_config(HardwareConfig(realtime_priority=100))


def test_hardware_config_reads_the_scenario_section():
    @dataclasses.dataclass
    class FakeScenario:
        hardware: HardwareConfig
        source: str = "x.yaml"

    with pytest.raises(ScenarioError, match=r"^x\.yaml: hardware\.resume_after_s"):
        hardware_config(FakeScenario(HardwareConfig(resume_after_s=-1)))
    assert hardware_config(object()).command_channel == "COWLIFT_COMMAND"


def test_stream_monitor_counts_gaps_restarts_and_garbage():
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.streams import StreamMonitor

    lcm = DrakeLcm("memq://")
    monitor = StreamMonitor(lcm, "S", lcmt_iiwa_status, "utime", 0.004)
    q = np.zeros(6)
    for utime in (4000, 8000, 20000, 24000, 4000):   # two lost, then a restarted sender
        lcm.Publish("S", encode_status(utime, q, q, q, True).encode())
        lcm.HandleSubscriptions(0)
    lcm.Publish("S", encode_command(1, q, True).encode())   # another type on the channel
    lcm.HandleSubscriptions(0)
    s = monitor.stats
    assert (s.received, s.missing, s.out_of_order, s.undecodable) == (5, 2, 1, 1)
    assert s.first_stamp_us == 4000 and s.last_stamp_us == 4000
