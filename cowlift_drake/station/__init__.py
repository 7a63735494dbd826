"""The station: the plant side of the loop, simulated or over the LCM link, with one port table.

- :mod:`.simulated`: ``MakeStation`` (``hardware=True`` gives the link's
  :func:`~cowlift_drake.link.station.MakeHardwareStation`), the simulated variant;
- :mod:`.ports`: the port table both stations share; :mod:`.systems`: its small LeafSystems;
- :mod:`.grasp`: the part's constraints; :mod:`.gripper`: the simulated 2F-140;
- :mod:`.gripper_steps`: grasp, carry, release (one sequence for both stations);
  :mod:`.simulated_gripper_steps`: those steps on the simulated station.
"""
