"""The lab session (docs/session.md): one participant's whole protocol with LSL markers.

- :mod:`~cowlift_drake.lab.protocol`: the session file (``SESSION.yaml``).
- :mod:`~cowlift_drake.lab.session`: ``cowlift session`` — the steps, resume, repeat.
- :mod:`~cowlift_drake.lab.questionnaire_entry`: the questionnaire typed at the terminal.
- :mod:`~cowlift_drake.lab.simulated_physio`: synthetic EEG and EDA as LSL outlets (``--simulate``).
- :mod:`~cowlift_drake.lab.return_motion`: the return to the pick between transports (``--hardware``).
"""
