"""The LCM link: what ``cowlift run --hardware`` talks to any robot, sensor and gripper bridge
over (docs/hardware.md).

- :mod:`.config`: the scenario's ``hardware`` section (``HardwareConfig``);
- :mod:`.protocol`: channels, message types, the FANUC J3 conversion;
  :mod:`.gripper_protocol`: the gripper's channels and fault codes;
- :mod:`.streams`: complete reception (every message, in arrival order) and accounting;
- :mod:`.watchdog`: ``HardwareWatchdog`` (stale, malformed, implausible data → hold; a lost
  stream → the run ends); :mod:`.command_gate`: the bridges' command checks and jitter buffer;
- :mod:`.outbox`: commands released on time; :mod:`.realtime`: GC-free, optionally
  ``SCHED_FIFO`` loops;
- :mod:`.station`: ``MakeHardwareStation``; :mod:`.gripper`: the controller's side of the
  gripper; :mod:`.run`: ``cowlift run --hardware``.

Nothing is imported here: :mod:`cowlift_drake.scenario` imports ``link.config``, and the other
modules import the scenario.
"""
