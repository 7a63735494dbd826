"""The wire protocol between the controller and a robot bridge: message types and conversions.

Three LCM channels carry Drake's shipped message types (variable length, any joint count):

==================  ======================  ==================  ===============================
channel (default)   type                    direction           content (units)
==================  ======================  ==================  ===============================
``COWLIFT_COMMAND`` ``lcmt_iiwa_command``   controller → robot  joint position setpoint (rad)
``COWLIFT_STATUS``  ``lcmt_iiwa_status``    robot → controller  measured q (rad), q̇ (rad/s)
``COWLIFT_FT``      ``lcmt_force_torque``   robot → controller  wrist wrench (N, N·m)
==================  ======================  ==================  ===============================

A fourth, optional one (``hardware.robot_state_channel``, e.g. ``COWLIFT_ROBOT_STATE``, published
by ``cowlift fanuc-bridge``, not by ``driver-sim``) carries the robot's state flags as an
``lcmt_robot_state`` (robot → controller): ``joint_name`` = :data:`ROBOT_STATE_FIELDS`,
``joint_position`` their values (1/0; ``contact_stop`` the controller's code, 0 = none; the
safety speed scale 0–1; the count of sequence gaps; ``bridge_end``, 0 while the bridge serves
the robot, else why it ended its session, :data:`BRIDGE_END`), ``utime`` as the status.

Field use:

- command: ``utime`` is the controller's clock (µs since the run started, one command period per
  message; Drake's convention), which the bridge uses to turn a position step into a speed
  independently of network jitter; ``joint_position`` (``num_joints`` = 6); ``num_torques`` = 0.
- status: ``utime`` is the bridge's clock (µs, strictly increasing, one ``status_period_s`` step
  per message); ``joint_position_measured``, ``joint_velocity_estimated``;
  ``joint_position_commanded`` and ``joint_position_ipo`` are the setpoint the bridge is executing
  (the last accepted command); torques are 0 (not provided).
- FT: ``timestamp`` (µs, bridge clock, one per sample), ``fx, fy, fz`` (N) and ``tx, ty, tz``
  (N·m): the wrench the tool exerts on the sensor, in the sensor frame, about its origin (the
  same convention as the simulated station's ``ft.wrench_sensor`` = ``[τ; f]``).

Joint convention: with ``fanuc_j3_convention`` every joint vector on the wire (positions and
velocities, commands and status) is in FANUC's convention, ``J3 = q3 − q2`` (FANUC measures J3
relative to J2), and the model's (URDF) one is ``q3 = J3 + J2``. :func:`to_wire` and
:func:`from_wire` are the only places where it is applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from drake import lcmt_force_torque, lcmt_iiwa_command, lcmt_iiwa_status, lcmt_robot_state

__all__ = [
    "BRIDGE_END",
    "J2",
    "J3",
    "ROBOT_STATE_FIELDS",
    "ROBOT_STATE_OPTIONAL",
    "DecodedStatus",
    "bridge_end_code",
    "decode_command",
    "decode_ft",
    "decode_robot_state",
    "decode_status",
    "encode_command",
    "encode_ft",
    "encode_robot_state",
    "encode_status",
    "from_wire",
    "ft_out_of_range",
    "is_empty_status",
    "to_wire",
    "utime_us",
]

#: Indices of J2 and J3 in a 6-joint vector.
J2, J3 = 1, 2


def to_wire(q_model: np.ndarray, fanuc_j3: bool) -> np.ndarray:
    """Model (URDF) joint vector → wire convention: ``J3 = q3 − q2`` when ``fanuc_j3``.

    The same linear map applies to positions (rad) and velocities (rad/s).
    """
    out = np.array(q_model, dtype=float, copy=True)
    if fanuc_j3 and out.shape[0] > J3:
        out[J3] = out[J3] - out[J2]
    return out


def from_wire(q_wire: np.ndarray, fanuc_j3: bool) -> np.ndarray:
    """Wire convention → model (URDF) joint vector: ``q3 = J3 + J2`` when ``fanuc_j3``."""
    out = np.array(q_wire, dtype=float, copy=True)
    if fanuc_j3 and out.shape[0] > J3:
        out[J3] = out[J3] + out[J2]
    return out


def encode_command(utime: int, q_model: np.ndarray, fanuc_j3: bool) -> lcmt_iiwa_command:
    """A position command (model convention in, wire convention out)."""
    msg = lcmt_iiwa_command()
    msg.utime = int(utime)
    q = to_wire(q_model, fanuc_j3)
    msg.num_joints = int(q.shape[0])
    msg.joint_position = [float(x) for x in q]
    msg.num_torques = 0
    msg.joint_torque = []
    return msg


def decode_command(msg: lcmt_iiwa_command, n_joints: int, fanuc_j3: bool
                   ) -> tuple[np.ndarray | None, str]:
    """``(q_model, "")`` for a well-formed command, else ``(None, reason)``."""
    if msg.num_joints != n_joints or len(msg.joint_position) != n_joints:
        return None, f"command has {msg.num_joints} joints, expected {n_joints}"
    q = np.asarray(msg.joint_position, dtype=float)
    if not np.all(np.isfinite(q)):
        return None, "command has non-finite joint positions"
    return from_wire(q, fanuc_j3), ""


def encode_status(utime: int, q_model: np.ndarray, v_model: np.ndarray,
                  q_commanded_model: np.ndarray, fanuc_j3: bool,
                  num_joints: int | None = None) -> lcmt_iiwa_status:
    """A status message. ``num_joints`` other than ``len(q)`` pads/truncates every array (used
    only to inject the wrong-joint-count fault)."""
    q = to_wire(q_model, fanuc_j3)
    v = to_wire(v_model, fanuc_j3)
    qc = to_wire(q_commanded_model, fanuc_j3)
    n = int(q.shape[0] if num_joints is None else num_joints)

    def fit(x: np.ndarray) -> list[float]:
        values = [float(a) for a in x[:n]]
        return values + [0.0] * (n - len(values))

    msg = lcmt_iiwa_status()
    msg.utime = int(utime)
    msg.num_joints = n
    msg.joint_position_measured = fit(q)
    msg.joint_velocity_estimated = fit(v)
    msg.joint_position_commanded = fit(qc)
    msg.joint_position_ipo = fit(qc)
    zeros = [0.0] * n
    msg.joint_torque_measured = zeros
    msg.joint_torque_commanded = list(zeros)
    msg.joint_torque_external = list(zeros)
    return msg


@dataclass
class DecodedStatus:
    """A validated status: model-convention ``q`` (rad), ``v`` (rad/s) and the bridge's
    executing setpoint ``q_commanded`` (rad)."""

    utime: int
    q: np.ndarray
    v: np.ndarray
    q_commanded: np.ndarray


def is_empty_status(msg: lcmt_iiwa_status) -> bool:
    """True for the default-constructed message a subscriber holds before anything arrived."""
    return msg.utime == 0 and msg.num_joints == 0


def decode_status(msg: lcmt_iiwa_status, n_joints: int, fanuc_j3: bool
                  ) -> tuple[DecodedStatus | None, str]:
    """``(status, "")`` for a well-formed message, else ``(None, reason)`` (wrong joint count,
    non-finite position or velocity)."""
    if msg.num_joints != n_joints:
        return None, f"status has {msg.num_joints} joints, expected {n_joints}"
    q = np.asarray(msg.joint_position_measured, dtype=float)
    v = np.asarray(msg.joint_velocity_estimated, dtype=float)
    qc = np.asarray(msg.joint_position_commanded, dtype=float)
    if q.shape != (n_joints,) or v.shape != (n_joints,):
        return None, f"status arrays do not have {n_joints} entries"
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        return None, "status has non-finite joint positions or velocities"
    if qc.shape != (n_joints,):
        qc = q
    return DecodedStatus(int(msg.utime), from_wire(q, fanuc_j3), from_wire(v, fanuc_j3),
                         from_wire(qc, fanuc_j3)), ""


def encode_ft(timestamp: int, wrench: np.ndarray) -> lcmt_force_torque:
    """An FT message from ``[τ; f]`` (N·m, N) in the sensor frame."""
    msg = lcmt_force_torque()
    msg.timestamp = int(timestamp)
    msg.tx, msg.ty, msg.tz, msg.fx, msg.fy, msg.fz = (float(x) for x in wrench)
    return msg


def decode_ft(msg: lcmt_force_torque) -> np.ndarray:
    """``[τ; f]`` (N·m, N) of an FT message (may be non-finite; the caller checks)."""
    return np.array([msg.tx, msg.ty, msg.tz, msg.fx, msg.fy, msg.fz], dtype=float)


def ft_out_of_range(wrench: np.ndarray, force_range_N: float, torque_range_Nm: float) -> str:
    """A reason if a component is at or beyond the sensor's range, else ``""``."""
    tau, f = np.abs(wrench[:3]), np.abs(wrench[3:])
    if np.max(f) >= force_range_N:
        return f"FT force {float(np.max(f)):.1f} N at or beyond the range ±{force_range_N:g} N"
    if np.max(tau) >= torque_range_Nm:
        return (f"FT torque {float(np.max(tau)):.2f} N·m at or beyond the range "
                f"±{torque_range_Nm:g} N·m")
    return ""


def utime_us(t_s: float) -> int:
    """Seconds → integer microseconds (rounded)."""
    return math.floor(t_s * 1e6 + 0.5)


#: The flags of the robot-state message, in order (``joint_name`` / ``joint_position``); a
#: message must carry every one.
ROBOT_STATE_FIELDS = ("e_stop", "in_error", "motion_possible", "contact_stop",
                      "safety_scale", "sequence_gaps", "ready")
#: Flags a message may omit (older bridges), with the value an omitted one means; sent always.
#: ``bridge_end``: 0 while the bridge serves the robot, else the code (:data:`BRIDGE_END`) of
#: why it has ended its session — the controller side's watchdog ends the run with that reason.
ROBOT_STATE_OPTIONAL = {"bridge_end": 0.0}
#: ``bridge_end`` codes → the reason the controller side's run ends with.
BRIDGE_END = {1: "status_lost", 2: "ready_timeout", 3: "bridge_refused", 4: "e_stop",
              5: "bridge_stopped", 6: "ready_lost"}


def bridge_end_code(reason: str) -> int:
    """The ``bridge_end`` code of ``reason`` (a value of :data:`BRIDGE_END`)."""
    return next(code for code, name in BRIDGE_END.items() if name == reason)


def encode_robot_state(utime: int, flags: dict[str, float]) -> lcmt_robot_state:
    """The robot-state message (:data:`ROBOT_STATE_FIELDS`, then :data:`ROBOT_STATE_OPTIONAL`)."""
    names = (*ROBOT_STATE_FIELDS, *ROBOT_STATE_OPTIONAL)
    msg = lcmt_robot_state()
    msg.utime = int(utime)
    msg.num_joints = len(names)
    msg.joint_name = list(names)
    msg.joint_position = [float(flags.get(k, ROBOT_STATE_OPTIONAL.get(k, 0.0))) for k in names]
    return msg


def decode_robot_state(msg: lcmt_robot_state) -> dict[str, float] | None:
    """The flags of a robot-state message (an omitted optional flag filled in), or ``None`` if
    it is not one."""
    if msg.num_joints != len(msg.joint_name) or msg.num_joints != len(msg.joint_position):
        return None
    flags = dict(zip(msg.joint_name, msg.joint_position, strict=True))
    if not all(k in flags for k in ROBOT_STATE_FIELDS):
        return None
    if not all(math.isfinite(v) for v in flags.values()):
        return None
    for k, v in ROBOT_STATE_OPTIONAL.items():
        flags.setdefault(k, v)
    return flags
