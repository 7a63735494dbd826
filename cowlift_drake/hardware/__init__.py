"""The hardware interface over LCM (docs/hardware.md).

- :mod:`~cowlift_drake.hardware.config`: the scenario's ``hardware`` section (``HardwareConfig``).
- :mod:`~cowlift_drake.hardware.protocol`: channels, message types, the FANUC J3 conversion.
- :mod:`~cowlift_drake.hardware.streams`: complete reception (every message, in arrival order),
  robust decoding and per-channel message accounting.
- :mod:`~cowlift_drake.hardware.watchdog`: ``HardwareWatchdog`` (out-of-order, malformed,
  implausible or stale data → hold; a lost stream → the run ends).
- :mod:`~cowlift_drake.hardware.station`: ``MakeHardwareStation`` (``MakeStation(..., hardware=True)``).
- :mod:`~cowlift_drake.hardware.run`: ``cowlift run --hardware`` (``run_hardware_transport``).
- :mod:`~cowlift_drake.hardware.driver_sim`: ``cowlift driver-sim``, the simulated robot bridge.
- :mod:`~cowlift_drake.hardware.record`: ``cowlift record-demo``.
- :mod:`~cowlift_drake.hardware.realtime`: GC-free, optionally ``SCHED_FIFO`` real-time loops.
- :mod:`~cowlift_drake.hardware.modbus_rtu`, :mod:`~cowlift_drake.hardware.ft300`: Modbus RTU
  framing; the FT 300's registers, stream frame and parser.
- :mod:`~cowlift_drake.hardware.ft300_bridge`: ``cowlift ft300-bridge`` (serial → ``COWLIFT_FT``);
  :mod:`~cowlift_drake.hardware.ft300_sim`: its pty test double (``cowlift fake-ft300``,
  parsers in :mod:`cowlift_drake.cli.ft300`).
- The sub-commands' parsers are in :mod:`cowlift_drake.cli.hardware`.

Nothing is imported here: :mod:`cowlift_drake.scenario` imports ``hardware.config``, and the
other modules import the scenario.
"""
