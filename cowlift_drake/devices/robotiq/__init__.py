"""Robotiq's FT 300 wrist sensor and 2F-140 gripper, both over Modbus RTU on a serial line.

- :mod:`.modbus_rtu`: Modbus RTU framing (CRC, frames);
- FT 300: :mod:`.ft300` (registers, stream frame, parser), :mod:`.ft300_bridge` (``cowlift
  ft300-bridge``), :mod:`.ft300_fake` (``cowlift fake-ft300``, the pty double);
- 2F-140: :mod:`.gripper` (registers and a pymodbus client), :mod:`.gripper_bridge`
  (``cowlift gripper-bridge``), :mod:`.gripper_fake` (``cowlift gripper-sim``, the pty double).
"""
