"""The scenario's ``hardware`` section: LCM bus, channels, rates, watchdog and driver limits.

Every field has a documented default, so a scenario without a ``hardware:`` section talks to a
robot bridge on this machine only (UDP multicast with ``ttl=0``). Units: SI (s, rad, N, N·m).

Example (YAML)::

    hardware:
      lcm_url: "udpm://239.241.129.92:20185?ttl=0"
      status_timeout_s: 0.05
      fanuc_j3_convention: true

See ``docs/hardware.md`` for the protocol the fields configure.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

from cowlift_drake.errors import ScenarioError
from cowlift_drake.schema import MIN_STEP, Range, check_ranges

#: Default LCM URL: UDP multicast with ``ttl=0``, so no packet leaves this machine.
DEFAULT_LCM_URL = "udpm://239.241.129.92:20185?ttl=0"
#: Environment variable that overrides an empty ``lcm_url`` (Drake/LCM's own convention).
LCM_URL_ENV = "LCM_DEFAULT_URL"


@dataclass
class Ft300Config:
    """The real Robotiq FT 300 on the wrist (``cowlift ft300-bridge``, docs/hardware.md).

    - ``mounting_rpy_deg`` ([0, 0, 0]): the rotation of the physical sensor's frame in the robot
      model's sensor frame (roll, pitch, yaw about the model frame's x, y, z, degrees). A reading
      ``w_S`` in the physical frame reaches the controller as ``R(rpy) · w_S`` (force and torque
      each). ``cowlift calibrate-ft`` measures it.

    Serial link and Modbus RTU (the FT 300's datasheet values are the defaults):

    - ``port`` (``/dev/ttyUSB0``): the serial device of the RS-485 USB adapter (``--port``
      overrides it; a stable ``/dev/serial/by-id/...`` link survives a replug).
    - ``baud`` (19200 bit/s, 8N1) and ``slave_id`` (9): the sensor's Modbus RTU settings.
    - ``modbus_timeout_s`` (0.2 s): how long a Modbus reply may take (a 13-byte reply takes
      6.8 ms at 19200 bit/s).

    Stream supervision (``cowlift ft300-bridge``):

    - ``frame_timeout_s`` (0.05 s): no valid frame for this long is a *gap*: the bridge stops
      publishing (the controller's FT watchdog, ``hardware.ft_timeout_s``, holds the robot)
      and restarts the stream.
    - ``start_timeout_s`` (0.5 s): after the start-stream write, the first valid frame must come
      within this, else the attempt failed.
    - ``stop_burst_bytes`` (50): the 0xFF bytes that stop a running stream, and
      ``stop_silence_s`` (0.1 s): the silence after them that means it stopped (the ROS driver
      uses 80 ms).
    - ``restart_attempts`` (2): stream restarts on the open port before the port is closed and
      reopened.
    - ``backoff_initial_s`` (0.1 s) doubling up to ``backoff_max_s`` (2 s): the wait before each
      reopen of the port after a failure (a hang-up, an unplugged adapter), and between the
      checks for a port missing at start with ``--wait-for-port``.
    - ``latency_timer_ms`` (1 ms; 0 = leave it): the USB adapter's latency timer the bridge
      tries to set. Its usual default of 16 ms delivers the 100 Hz frames in bursts.
    - ``reanchor_threshold_s`` (0.025 s): a frame's sample-clock stamp (a fixed 10 ms per frame
      from an anchor on the host clock) that is further than this from the host clock at its
      arrival (sensor clock drift, lost frames) re-anchors the stamps. Must exceed the latency
      timer's bursts (16 ms).
    """

    mounting_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    port: str = "/dev/ttyUSB0"
    baud: int = 19200
    slave_id: int = 9
    modbus_timeout_s: float = 0.2
    frame_timeout_s: float = 0.05
    start_timeout_s: float = 0.5
    stop_burst_bytes: int = 50
    stop_silence_s: float = 0.1
    restart_attempts: int = 2
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 2.0
    latency_timer_ms: int = 1
    reanchor_threshold_s: float = 0.025


def validate_ft300_config(cfg: Ft300Config, where: str = "hardware.ft300") -> None:
    """Relations between the :class:`Ft300Config` fields (their ranges are in
    :data:`HARDWARE_FIELD_RANGES`); raise :class:`ScenarioError` naming ``<where>.<field>``."""
    if not isinstance(cfg.port, str) or not cfg.port.strip():
        raise ScenarioError(f"{where}.port: expected a serial device path, got {cfg.port!r}")
    if cfg.backoff_max_s < cfg.backoff_initial_s:
        raise ScenarioError(
            f"{where}.backoff_max_s: {cfg.backoff_max_s} s must be at least "
            f"{where}.backoff_initial_s = {cfg.backoff_initial_s} s"
        )
    if cfg.start_timeout_s < cfg.frame_timeout_s:
        raise ScenarioError(
            f"{where}.start_timeout_s: {cfg.start_timeout_s} s must be at least "
            f"{where}.frame_timeout_s = {cfg.frame_timeout_s} s"
        )


@dataclass
class GripperConfig:
    """The Robotiq 2F-140 gripper (``cowlift gripper-bridge``, docs/hardware.md; REFERENCE §7).

    Serial line (Modbus RTU, 8N1):

    - ``port`` (``""``): the serial device (e.g. ``/dev/ttyUSB1``); ``--port`` overrides it, and
      one of the two must name it.
    - ``baudrate`` (115200 bit/s, the gripper's default), ``slave_id`` (9, its default).
    - ``modbus_timeout_s`` (0.2 s): how long a Modbus request waits for its answer (sent once,
      no retry). Three unanswered in a row are a fault: a silent gripper is reported within
      ``3 · modbus_timeout_s + 3 · status_period_s`` (0.66 s at the defaults; measured 0.60 s).

    Motion (register values 0–255, as the gripper takes them):

    - ``speed`` (128): finger speed request (0 = slowest, 255 = fastest; on a 2F-140 about
      30–250 mm/s).
    - ``force`` (128): grip force request (0 = lowest, 255 = highest; about 10–125 N).
    - ``stroke_mm`` (140 mm): the opening at the gripper's open stop (where a full-open
      request, position 0, ends: gPO 13 in Robotiq's manual example, as the gripper reports
      it); position 255 is closed, and an opening ``w`` maps to position
      ``255 − (255 − p_open) · w / stroke_mm`` (``p_open`` = 0 until the gripper reported it).

    Timing and channels:

    - ``activation_timeout_s`` (5 s): the activation (rACT 0 then 1) must report gSTA = 3
      within this, or the bridge gives up.
    - ``motion_timeout_s`` (5 s): a grasp or release must end (fingers stopped) within this.
    - ``status_period_s`` (0.02 s = 50 Hz): how often the bridge polls the status and
      publishes it.
    - ``command_channel`` (``COWLIFT_GRIPPER_COMMAND``, ``lcmt_schunk_wsg_command``, controller
      → bridge), ``status_channel`` (``COWLIFT_GRIPPER_STATUS``, ``lcmt_schunk_wsg_status``,
      bridge → controller).
    - ``grasp_timeout_s`` (10 s): how long the controller waits for a grasp or a release to be
      reported (the bridge's motion timeout plus the round trip).
    """

    port: str = ""
    baudrate: int = 115200
    slave_id: int = 9
    modbus_timeout_s: float = 0.2
    speed: int = 128
    force: int = 128
    stroke_mm: float = 140.0
    activation_timeout_s: float = 5.0
    motion_timeout_s: float = 5.0
    status_period_s: float = 0.02
    command_channel: str = "COWLIFT_GRIPPER_COMMAND"
    status_channel: str = "COWLIFT_GRIPPER_STATUS"
    grasp_timeout_s: float = 10.0


#: The J3 conventions a Stream Motion interface may use (``hardware.fanuc.j3_convention``).
J3_CONVENTIONS = ("independent", "coupled")


@dataclass
class FanucConfig:
    """The real CRX's Stream Motion interface (``cowlift fanuc-bridge``, docs/hardware.md).

    - ``j3_convention`` (``"independent"``): how the controller's Stream Motion joint angles
      measure J3: ``independent`` = the URDF's q3 (current CRX firmware, REFERENCE §3; the
      measured CRX-10iA/L joint/pose pair of REFERENCE §7 fits it to 0.005 mm, ``coupled`` is
      32 mm off there: ``tests/devices/fanuc/test_fanuc_pose.py``);
      ``coupled`` = relative to J2 (``J3 = q3 − q2``, as RMI and the pendant report it). The
      bridge verifies it at start-up against the status packet's faceplate pose and refuses,
      naming the one that fits, when it is wrong.
    - ``port`` (60015) / ``rmi_port`` (16001): the controller's Stream Motion UDP port and its
      RMI TCP port (``--port`` / ``--rmi-port`` override them).
    - ``program`` (``"STREAM_MOTN"``): the TP program RMI's ``FRC_Call`` starts.
    - ``reply_timeout_s`` (2 s): how long the bridge waits for each RMI and UDP reply during
      bring-up.
    - ``ready_hold_s`` (2 s): status bit 0 (ready) must hold this long before the first motion.
    - ``ready_timeout_s`` (10 s): from the Start packet, the bridge waits at most this long for
      ready to have held ``ready_hold_s``; then it ends with exit 1 and one line saying what it
      saw (FRC_GetStatus's program status, the status bits, E-stop, contact stop), and tells
      the controller side on the robot-state channel (``bridge_end`` = ``ready_timeout``).
    - ``max_version`` (4): the highest Stream Motion version the bridge starts; it starts
      ``min(max_version, GetCapability's available_version)`` and refuses a controller that
      offers less than 3 (version 1 only: naming it).
    - ``period_check_statuses`` (50) / ``period_tolerance_fraction`` (0.2): before the first
      motion the period actually streamed is measured over this many statuses, from their
      arrival (median interval) and their ``time_stamp`` field (ms, median step); both must
      agree with GetCapability's sampling rate and ``hardware.status_period_s`` within this
      fraction of the period, else the bridge refuses before any motion. The controller side's
      first commands are checked the same way (median ``utime`` step against the stream's
      period, ``FanucBridge.COMMAND_CHECK_COMMANDS``).
    - ``stream_timeout_s`` (0.2 s): a status stream silent this long has ended (the bridge
      reports ``status_lost`` and shuts down).
    - ``pose_tolerance_mm`` (1 mm) / ``pose_tolerance_deg`` (0.1°): the pose the controller
      reports, computed from the received joints with the model (the faceplate in FANUC's world
      frame, :mod:`~cowlift_drake.devices.fanuc.pose`), must match the status packet's within
      these.
    - ``world_offset_m`` (``None``: the robot model's frame ``fanuc_world``; the shipped
      CRX-25iA's is [0, 0, 0.370]): the origin of FANUC's world frame, the frame of the status
      pose, in the model's ``base_link`` (m; axes parallel): on the J1 axis at the height of the
      J2 axis (0.245 m on a CRX-10iA/L or 20iA/L). Set it for a model without that frame.
    - ``faceplate_rpy_deg`` (``None``: the robot model's frame ``faceplate``; the shipped
      CRX-25iA's is [180, −90, 0]): FANUC's faceplate, the frame of the status pose's
      orientation, in the model's ``flange`` frame (roll, pitch, yaw about its x, y, z, deg;
      fanuc_description's ``fanuc_flange``: [180, −90, 0] from its ``flange``).
    - ``shaping_fraction`` (0.9): commands are shaped to this fraction of the controller's
      threshold tables (acceleration, jerk) and of the model's joint speed limits.
    - ``splice_speed_fraction`` (0.1): the start splice moves from the measured position to the
      plan's start at this fraction of the model's joint speed limits.
    - ``stop_timeout_s`` (2 s): at shutdown, how long to wait for "in motion" to clear.
    - ``command_timeout_s`` (0.1 s): no command from the controller side for this long is a
      command gap: the robot holds (robot-state channel, report).
    - ``robot_state_channel`` (``COWLIFT_ROBOT_STATE``, ``lcmt_robot_state``): the robot's
      state flags for the controller side's watchdog (docs/hardware.md).
    """

    j3_convention: str = "independent"
    port: int = 60015
    rmi_port: int = 16001
    program: str = "STREAM_MOTN"
    reply_timeout_s: float = 2.0
    ready_hold_s: float = 2.0
    ready_timeout_s: float = 10.0
    max_version: int = 4
    period_check_statuses: int = 50
    period_tolerance_fraction: float = 0.2
    stream_timeout_s: float = 0.2
    pose_tolerance_mm: float = 1.0
    pose_tolerance_deg: float = 0.1
    world_offset_m: list[float] | None = None
    faceplate_rpy_deg: list[float] | None = None
    shaping_fraction: float = 0.9
    splice_speed_fraction: float = 0.1
    stop_timeout_s: float = 2.0
    command_timeout_s: float = 0.1
    robot_state_channel: str = "COWLIFT_ROBOT_STATE"


def validate_fanuc_config(cfg: FanucConfig, where: str = "hardware.fanuc") -> None:
    """Check the names of the FANUC section (the numbers are checked against
    :data:`HARDWARE_FIELD_RANGES`); raise :class:`ScenarioError` naming ``<where>.<field>``."""
    if cfg.j3_convention not in J3_CONVENTIONS:
        raise ScenarioError(f"{where}.j3_convention: {cfg.j3_convention!r}: expected one of "
                            f"{', '.join(J3_CONVENTIONS)}")
    if not (isinstance(cfg.program, str) and re.match(r"^[A-Z0-9_]{1,36}$", cfg.program)):
        raise ScenarioError(f"{where}.program: {cfg.program!r}: expected a TP program name "
                            "(capitals, digits, '_')")
    if not (isinstance(cfg.robot_state_channel, str)
            and _CHANNEL_RE.match(cfg.robot_state_channel)):
        raise ScenarioError(f"{where}.robot_state_channel: {cfg.robot_state_channel!r}: "
                            "expected a channel name of letters, digits, '_', '-', '.', '/'")


@dataclass
class HardwareConfig:
    """How the controller talks to a robot bridge over LCM (``cowlift run --hardware``) and how
    ``cowlift driver-sim`` / ``cowlift record-demo`` behave.

    Bus and channels:

    - ``lcm_url`` (``""``): the LCM URL. Empty means the ``LCM_DEFAULT_URL`` environment variable
      if set, else :data:`DEFAULT_LCM_URL` (``udpm://239.241.129.92:20185?ttl=0``).
    - ``allow_remote`` (false): a ``udpm`` URL whose ``ttl`` is not 0 sends packets off this
      machine; it is refused unless this is true (set it only on a dedicated robot network).
    - ``command_channel`` (``COWLIFT_COMMAND``, ``lcmt_iiwa_command``, controller → bridge),
      ``status_channel`` (``COWLIFT_STATUS``, ``lcmt_iiwa_status``, bridge → controller),
      ``ft_channel`` (``COWLIFT_FT``, ``lcmt_force_torque``, bridge → controller).

    Rates (the command period is the scenario's ``simulation.controller_period_s``, 4 ms):

    - ``status_period_s`` (0.004 s = 250 Hz): how often the bridge publishes joint status.
    - ``ft_period_s`` (0.01 s = 100 Hz, the FT 300's rate): how often it publishes the wrench.
    - ``command_phase`` (0.75): commands leave this fraction of a period after the controller's
      update, released on time by a thread of their own (:mod:`~cowlift_drake.link.outbox`),
      so their timing does not depend on compute time as long as the update takes less (a late
      one leaves at once). 0.75 leaves the update 3 ms at 250 Hz; at 0.5 (2 ms) about one update
      in ten overran on this project's 2-core test machine. The price is latency: a status
      reaches a command ~φ periods later.
    - ``lcm_poll_period_s`` (0.001 s): how often the bridge (``driver-sim``) handles received
      commands. The controller polls at every simulator step instead (at least twice a period).

    Controller-side watchdog (:class:`~cowlift_drake.link.watchdog.HardwareWatchdog`):

    - ``status_timeout_s`` (0.05 s) / ``ft_timeout_s`` (0.05 s): a stream whose newest valid
      message is older than this is stale: the robot holds (σ = 0).
    - ``resume_after_s`` (0.25 s): after a fault, fresh valid data must flow on both streams for
      this long before the hold is released.
    - ``stream_give_up_s`` (2 s): a stream (status or FT) without an accepted message for this
      long is *lost*: the watchdog gives up (``status lost`` / ``ft lost``, with the age of the
      last accepted message and of the last message of any kind) and ``cowlift run --hardware``
      ends the run (not completed, exit status 1). Must exceed both stream timeouts and be
      shorter than ``simulation.duration_limit_s``.
    - ``status_step_speed_factor`` (2.0) / ``status_step_allowance_rad`` (0.002 rad): a status
      whose joint i moved by more than ``factor · v_max,i · min(Δt, status_timeout_s) +
      allowance`` since the last accepted status (Δt from the two ``utime`` stamps; ``v_max`` the
      robot model's joint velocity limits, the datasheet's) is physically implausible: it is
      rejected and the robot holds (``implausible_step``). The factor leaves room for the
      bridge's time stamps not being the sampling instants, the allowance for quantization and
      noise; capping Δt at the timeout means a stream that comes back after a gap must come
      back near where it left.
    - ``ft_force_range_N`` (300 N) / ``ft_torque_range_Nm`` (30 N·m): a reading at or beyond the
      sensor's range is out of range (``ft.fault``).
    - ``connect_timeout_s`` (10 s): how long ``cowlift run --hardware`` waits for the first
      status and FT messages before giving up.
    - ``start_tolerance_rad`` (0.02 rad): the measured configuration must be this close (every
      joint) to the plan's start, or the run is refused.
    - ``robot_state_channel`` (``""`` = not used): the robot-state channel (``lcmt_robot_state``,
      :func:`~cowlift_drake.link.protocol.decode_robot_state`) the watchdog consumes. Set it
      (e.g. ``COWLIFT_ROBOT_STATE``) with ``cowlift fanuc-bridge``, which then publishes there;
      ``driver-sim`` publishes none, so leave it empty. When set, an E-stop, an error, a contact
      stop or "motion not possible" holds the robot (σ = 0, jerk-limited), an E-stop ends the
      run, and the hold is released only after a **re-sync**: the flags are clear and every
      measured joint is within ``resync_tolerance_rad`` of the command, continuously for
      ``resume_after_s``. A robot-state stream older than ``status_timeout_s`` holds too, and
      one silent for ``stream_give_up_s`` is lost (the run ends).
    - ``resync_tolerance_rad`` (0.005 rad): the re-sync tolerance above.
    - ``realtime_priority`` (0 = off): run the control loops (``cowlift run --hardware``,
      ``cowlift driver-sim``) with Linux ``SCHED_FIFO`` at this priority (1–99; needs
      ``CAP_SYS_NICE``). Recommended on a dedicated control PC.

    Joint convention and driver side (``cowlift driver-sim``, and the contract for any bridge):

    - ``fanuc_j3_convention`` (true): joint values on the wire follow FANUC's convention, where
      J3 is measured relative to J2 (``J3 = q3 − q2``; URDF ``q3 = J3 + J2``, REFERENCE §3). The
      conversion happens where messages are encoded and decoded, and nowhere else.
    - ``driver_speed_limit_fraction`` (1.0): commands implying a joint speed above this fraction
      of the model's (datasheet) velocity limit are rejected by the bridge.
    - ``driver_position_margin_rad`` (0.0): commands closer than this to a joint's position
      limit are rejected by the bridge.
    - ``driver_buffer_s`` (0.02 s, five command periods): the bridge executes the command
      stream this much behind the newest command (a jitter buffer interpolating between
      commands, with a regulated playback clock), so late, bunched or lost commands do not make
      the robot stop and go.
    """

    lcm_url: str = ""
    allow_remote: bool = False
    command_channel: str = "COWLIFT_COMMAND"
    status_channel: str = "COWLIFT_STATUS"
    ft_channel: str = "COWLIFT_FT"
    status_period_s: float = 0.004
    ft_period_s: float = 0.01
    command_phase: float = 0.75
    lcm_poll_period_s: float = 0.001
    status_timeout_s: float = 0.05
    ft_timeout_s: float = 0.05
    resume_after_s: float = 0.25
    stream_give_up_s: float = 2.0
    status_step_speed_factor: float = 2.0
    status_step_allowance_rad: float = 0.002
    ft_force_range_N: float = 300.0
    ft_torque_range_Nm: float = 30.0
    connect_timeout_s: float = 10.0
    start_tolerance_rad: float = 0.02
    realtime_priority: int = 0
    robot_state_channel: str = ""
    resync_tolerance_rad: float = 0.005
    fanuc_j3_convention: bool = True
    driver_speed_limit_fraction: float = 1.0
    driver_position_margin_rad: float = 0.0
    driver_buffer_s: float = 0.02
    #: The real FT 300 (``cowlift ft300-bridge``).
    ft300: Ft300Config = field(default_factory=Ft300Config)
    #: The real CRX's Stream Motion interface (``cowlift fanuc-bridge``).
    fanuc: FanucConfig = field(default_factory=FanucConfig)
    #: The Robotiq 2F-140 gripper (``cowlift gripper-bridge``).
    gripper: GripperConfig = field(default_factory=GripperConfig)

    def resolved_url(self) -> str:
        """The LCM URL to use (``lcm_url``, else ``$LCM_DEFAULT_URL``, else the default)."""
        return self.lcm_url or os.environ.get(LCM_URL_ENV, "") or DEFAULT_LCM_URL


_CHANNEL_RE = re.compile(r"^[A-Za-z0-9_\-./]+$")
_TTL_RE = re.compile(r"[?&]ttl=(\d+)")


_POS = Range(lo=0.0, lo_strict=True)
_NONNEG = Range(lo=0.0)
_FRACTION = Range(lo=0.0, hi=1.0, lo_strict=True)
_PERIOD = Range(lo=MIN_STEP, hi=1.0)

#: The documented range of every numeric field of the ``hardware`` section, keyed by field
#: path below it (:func:`~cowlift_drake.schema.check_ranges`; ``scenario.FIELD_RANGES`` holds
#: them as ``hardware.<key>``). A numeric field missing here must still be finite. Relations
#: between fields (timeouts vs periods, ...) are checked by :func:`validate_hardware_config`.
HARDWARE_FIELD_RANGES: dict[str, Range] = {
    # rates, watchdog, driver side (s, fraction, rad, N, N·m; see HardwareConfig)
    "status_period_s": _PERIOD,
    "ft_period_s": _PERIOD,
    "command_phase": Range(lo=0.05, hi=0.95),
    "lcm_poll_period_s": _PERIOD,
    "status_timeout_s": _POS,
    "ft_timeout_s": _POS,
    "resume_after_s": _NONNEG,
    "resync_tolerance_rad": _POS,
    "ft_force_range_N": _POS,
    "ft_torque_range_Nm": _POS,
    "connect_timeout_s": _POS,
    "start_tolerance_rad": _POS,
    "realtime_priority": Range(lo=0, hi=99, integer=True, why="0 = off"),
    "driver_speed_limit_fraction": _FRACTION,
    "driver_position_margin_rad": _NONNEG,
    "driver_buffer_s": _NONNEG,
    "stream_give_up_s": Range(lo=0.0, lo_strict=True, hi=600.0,
                              why="below simulation.duration_limit_s"),
    "status_step_speed_factor": Range(lo=1.0, hi=10.0,
                                      why="a status step's allowance over the joint speed limit"),
    "status_step_allowance_rad": Range(lo=0.0, hi=0.05),
    # fanuc: the Stream Motion bridge (ports, s, mm, degrees, fractions)
    "fanuc.port": Range(lo=1, hi=65535, integer=True, why="a UDP port"),
    "fanuc.rmi_port": Range(lo=1, hi=65535, integer=True, why="a TCP port"),
    "fanuc.reply_timeout_s": Range(lo=0.0, hi=60.0, lo_strict=True),
    "fanuc.ready_hold_s": Range(lo=0.0, hi=30.0),
    "fanuc.ready_timeout_s": Range(lo=0.0, hi=600.0, lo_strict=True),
    "fanuc.max_version": Range(lo=3, hi=4, integer=True, why="Stream Motion version 3 or 4"),
    "fanuc.period_check_statuses": Range(lo=2, hi=10000, integer=True),
    "fanuc.period_tolerance_fraction": Range(lo=0.0, hi=0.5, lo_strict=True),
    "fanuc.stream_timeout_s": Range(lo=0.0, hi=5.0, lo_strict=True),
    "fanuc.pose_tolerance_mm": Range(lo=0.0, hi=10.0, lo_strict=True,
                                     why="a looser check cannot tell J3 conventions apart near "
                                         "J2 = 0"),
    "fanuc.pose_tolerance_deg": Range(lo=0.0, hi=1.0, lo_strict=True),
    "fanuc.world_offset_m": Range(lo=-2.0, hi=2.0, length=3,
                                  why="x, y, z in metres, in the robot's base_link"),
    "fanuc.faceplate_rpy_deg": Range(lo=-180.0, hi=180.0, length=3,
                                     why="roll, pitch, yaw in degrees"),
    "fanuc.shaping_fraction": Range(lo=0.0, hi=1.0, lo_strict=True),
    "fanuc.splice_speed_fraction": Range(lo=0.0, hi=0.5, lo_strict=True,
                                         why="a splice is a slow, unplanned move"),
    "fanuc.stop_timeout_s": Range(lo=0.0, hi=30.0, lo_strict=True),
    "fanuc.command_timeout_s": Range(lo=0.0, hi=1.0, lo_strict=True),
    # gripper (see GripperConfig: bit/s, register values 0–255, mm, s)
    "gripper.baudrate": Range(lo=1200, hi=4_000_000, integer=True, why="a serial baud rate"),
    "gripper.slave_id": Range(lo=1, hi=247, integer=True, why="a Modbus slave id"),
    "gripper.modbus_timeout_s": Range(lo=0.001, hi=10.0),
    "gripper.speed": Range(lo=0, hi=255, integer=True, why="a register byte"),
    "gripper.force": Range(lo=0, hi=255, integer=True, why="a register byte"),
    "gripper.stroke_mm": Range(lo=1.0, hi=1000.0),
    "gripper.activation_timeout_s": Range(lo=0.1, hi=60.0),
    "gripper.motion_timeout_s": Range(lo=0.1, hi=60.0),
    "gripper.status_period_s": _PERIOD,
    "gripper.grasp_timeout_s": Range(lo=0.1, hi=120.0),
    # ft300: the real FT 300 (see Ft300Config: degrees, bit/s, s, bytes, ms)
    "ft300.mounting_rpy_deg": Range(lo=-180.0, hi=180.0, length=3,
                                    why="roll, pitch, yaw in degrees"),
    "ft300.baud": Range(lo=1200, hi=921600, integer=True, why="bit/s; the FT 300: 19200"),
    "ft300.slave_id": Range(lo=1, hi=247, integer=True, why="a Modbus RTU slave address"),
    "ft300.modbus_timeout_s": Range(lo=0.01, hi=5.0),
    "ft300.frame_timeout_s": Range(lo=0.015, hi=1.0, why="above the 10 ms frame period"),
    "ft300.start_timeout_s": Range(lo=0.015, hi=10.0),
    "ft300.stop_burst_bytes": Range(lo=1, hi=4096, integer=True),
    "ft300.stop_silence_s": Range(lo=0.015, hi=2.0, why="above the 10 ms frame period"),
    "ft300.restart_attempts": Range(lo=0, hi=100, integer=True),
    "ft300.backoff_initial_s": Range(lo=0.001, hi=60.0),
    "ft300.backoff_max_s": Range(lo=0.001, hi=600.0),
    "ft300.latency_timer_ms": Range(lo=0, hi=255, integer=True, why="0 = leave it"),
    "ft300.reanchor_threshold_s": Range(lo=0.001, hi=1.0),
}


def check_local_url(url: str, allow_remote: bool = False, where: str = "hardware.lcm_url") -> None:
    """Refuse an LCM URL that would send traffic off this machine (unless ``allow_remote``).

    ``memq://`` (in-process) is always local; ``udpm://`` is local only with ``ttl=0`` (LCM's
    own default ttl is 0, so a ``udpm`` URL without ``ttl`` is local too).
    """
    if url.startswith("memq://"):
        return
    if not url.startswith("udpm://"):
        raise ScenarioError(f"{where}: {url!r}: expected a 'udpm://' or 'memq://' LCM URL")
    match = _TTL_RE.search(url)
    ttl = int(match.group(1)) if match else 0
    if ttl != 0 and not allow_remote:
        raise ScenarioError(
            f"{where}: {url!r} has ttl={ttl}, so packets would leave this machine; use ttl=0, "
            "or set hardware.allow_remote: true on a dedicated robot network"
        )


def validate_hardware_config(cfg: HardwareConfig, where: str = "hardware",
                             duration_limit_s: float | None = None) -> None:
    """Check names, ranges (:data:`HARDWARE_FIELD_RANGES`) and the relations between fields;
    raise :class:`ScenarioError` naming ``<where>.<field>``.
    ``duration_limit_s`` (the scenario's ``simulation.duration_limit_s``, if known) bounds
    ``stream_give_up_s``."""
    check_local_url(cfg.resolved_url(), cfg.allow_remote, f"{where}.lcm_url")
    validate_fanuc_config(cfg.fanuc, f"{where}.fanuc")
    channels = {}
    named = [(name, getattr(cfg, name)) for name in ("command_channel", "status_channel",
                                                     "ft_channel")]
    named += [(f"gripper.{name}", getattr(cfg.gripper, name))
              for name in ("command_channel", "status_channel")]
    if cfg.robot_state_channel != "":
        named.append(("robot_state_channel", cfg.robot_state_channel))
    for name, value in named:
        if not isinstance(value, str) or not _CHANNEL_RE.match(value):
            raise ScenarioError(
                f"{where}.{name}: {value!r}: expected a non-empty channel name of letters, "
                "digits, '_', '-', '.', '/'"
            )
        if value in channels:
            raise ScenarioError(
                f"{where}.{name}: {value!r} is also {where}.{channels[value]}; channels must differ"
            )
        channels[value] = name
    try:
        check_ranges(cfg, HARDWARE_FIELD_RANGES)
    except ValueError as exc:
        raise ScenarioError(f"{where}.{exc}") from None
    validate_ft300_config(cfg.ft300, f"{where}.ft300")
    timeout = max(cfg.status_timeout_s, cfg.ft_timeout_s)
    if cfg.stream_give_up_s <= timeout:
        raise ScenarioError(
            f"{where}.stream_give_up_s: {cfg.stream_give_up_s} s must exceed the stream "
            f"timeouts ({where}.status_timeout_s / ft_timeout_s, up to {timeout} s)"
        )
    if duration_limit_s is not None and cfg.stream_give_up_s >= duration_limit_s:
        raise ScenarioError(
            f"{where}.stream_give_up_s: {cfg.stream_give_up_s} s must be shorter than "
            f"simulation.duration_limit_s = {duration_limit_s} s"
        )
    if cfg.status_timeout_s <= cfg.status_period_s:
        raise ScenarioError(
            f"{where}.status_timeout_s: {cfg.status_timeout_s} s must exceed "
            f"{where}.status_period_s = {cfg.status_period_s} s, or every message is stale"
        )
    grip = cfg.gripper
    if grip.grasp_timeout_s <= grip.motion_timeout_s:
        raise ScenarioError(
            f"{where}.gripper.grasp_timeout_s: {grip.grasp_timeout_s} s must exceed "
            f"{where}.gripper.motion_timeout_s = {grip.motion_timeout_s} s (the controller "
            "waits for the bridge's motion plus the round trip)"
        )
    if cfg.ft_timeout_s <= cfg.ft_period_s:
        raise ScenarioError(
            f"{where}.ft_timeout_s: {cfg.ft_timeout_s} s must exceed "
            f"{where}.ft_period_s = {cfg.ft_period_s} s, or every message is stale"
        )


def robot_state_publish_channel(cfg: HardwareConfig) -> str:
    """Where a bridge publishes the robot state: ``hardware.robot_state_channel`` if set (the
    controller then consumes it), else ``hardware.fanuc.robot_state_channel``."""
    return cfg.robot_state_channel or cfg.fanuc.robot_state_channel


def hardware_config(scenario) -> HardwareConfig:
    """The scenario's hardware section (defaults if the scenario has none), validated."""
    cfg = getattr(scenario, "hardware", None)
    if cfg is None:
        cfg = HardwareConfig()
    source = getattr(scenario, "source", "")
    simulation = getattr(scenario, "simulation", None)
    limit = getattr(simulation, "duration_limit_s", None)
    try:
        validate_hardware_config(cfg, duration_limit_s=limit)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}" if source else str(exc)) from None
    return cfg
