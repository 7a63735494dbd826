"""The FANUC CRX (R-30iB Mini Plus) over Stream Motion (J519, UDP) and RMI (TCP).

- :mod:`.stream_motion`: the J519 packets (codec, counters); :mod:`.rmi`: the RMI client;
- :mod:`.pose`: the pose the controller reports (FANUC's world frame, the faceplate);
- :mod:`.shaping`: the jerk-limited command shaper; :mod:`.bridge`: ``cowlift fanuc-bridge``;
- :mod:`.fake`: ``cowlift fake-fanuc``, the simulated controller (the test double).
"""
