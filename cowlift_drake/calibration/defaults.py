"""Defaults of ``cowlift calibrate-ft`` (:mod:`cowlift_drake.calibration.procedure`), in a module that
imports nothing, so the command line's ``--help`` does not load the planner to show them.

- :data:`DEFAULT_WRIST_OFFSETS_DEG`: the static poses, as offsets (J4, J5, J6, degrees) of the
  wrist joints from the base configuration: the base, ±45° about J5 and J4, and two J6 turns.
- :data:`HARDWARE_JOINT_SPEED_FRACTION`, :data:`HARDWARE_TCP_SPEED_FRACTION`: on hardware, the
  calibration moves are timed within these fractions of the joint and TCP speed limits.
- :data:`CHECK_FORCE_RMS_N` (N), :data:`CHECK_TORQUE_RMS_NM` (N·m): ``--check``'s thresholds on
  the RMS over the poses of what the compensation leaves at rest, per axis.
"""

from __future__ import annotations

#: Offsets (deg) of the wrist joints J4, J5, J6 from the base configuration, one pose each: the
#: base, tilts of ±45° about two different wrist axes and rotations of the tool about its axis,
#: so that gravity takes clearly different directions in the sensor frame. (±30° separates the
#: payload's weight from the z bias less well: up to 0.03 N of z-bias error seen in simulation.)
DEFAULT_WRIST_OFFSETS_DEG: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0), (0.0, 45.0, 0.0), (0.0, -45.0, 0.0), (45.0, 0.0, 0.0),
    (-45.0, 0.0, 0.0), (0.0, 45.0, 90.0), (0.0, -45.0, -90.0),
)
#: Default thresholds of ``--check`` (RMS over the poses of what the compensation leaves).
CHECK_FORCE_RMS_N = 0.5
CHECK_TORQUE_RMS_NM = 0.05
#: On hardware (``calibrate-ft --hardware``) the moves between the poses are timed within this
#: fraction of the joint speed limits (the TCP limits as for any motion). A turn about the tool
#: axis barely moves the TCP, so the TCP limit does not bind and TOP-RA would time it at the
#: joint limit (94 % of J6's with the timing margin), above what the robot bridges execute (the
#: command gate clamps the executed setpoint at 85 % of the limit): the robot would fall behind
#: the plan. At half the limit the executed motion is the plan's, with room for the jitter
#: buffer's catch-up (up to 10 % faster after late commands) and the servo's overshoot.
HARDWARE_JOINT_SPEED_FRACTION = 0.5
#: On hardware the moves are also timed within this fraction of the nominal TCP speed
#: (``limits.tcp_speed_m_s``): after late commands (a controller stalled on a loaded machine)
#: the bridge's jitter buffer plays the motion back up to 10 % faster, and with the servo's
#: overshoot a move timed at the nominal speed trips the protective stop's overspeed rule
#: (5 % above the nominal speed for 20 ms) — seen in the end-to-end test.
HARDWARE_TCP_SPEED_FRACTION = 0.8
