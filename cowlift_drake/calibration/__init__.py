"""The wrist FT sensor's calibration (bias, mounting, payload): ``cowlift calibrate-ft``.

- :mod:`.fit`: the least-squares fit; :mod:`.defaults`: the shipped calibration's defaults;
- :mod:`.procedure`: the poses, the motion between them, the simulated record, the check and
  the scenario fragment; :mod:`.hardware_run`: the same over the LCM link.
"""
