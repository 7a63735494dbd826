"""The devices behind the LCM link, one package each (as Drake's ``manipulation/kuka_iiwa``,
``schunk_wsg``): each holds its wire protocol, its bridge to the link's channels and its test
double, and depends on :mod:`cowlift_drake.link` below it, never on another device.

- :mod:`~cowlift_drake.devices.fanuc`: the FANUC CRX over Stream Motion (J519) and RMI.
- :mod:`~cowlift_drake.devices.robotiq`: the FT 300 and the 2F-140 over Modbus RTU.
- :mod:`~cowlift_drake.devices.driver_sim`: ``cowlift driver-sim``, the simulated robot bridge
  (the simulated station behind the link's channels).
- :mod:`~cowlift_drake.devices.record_demo`: ``cowlift record-demo`` (a hand-guided
  demonstration from any robot bridge's status stream, or from FANUC's RMI).

A new device (a UR arm, another sensor) gets a package here: see CONTRIBUTING.md.
"""
