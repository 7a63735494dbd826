"""What a run writes: :mod:`.run_log` (the signals of a transport, tabled), :mod:`.run_report`
(figures and the Meshcat replay) and :mod:`.trajectory_csv` (a timed trajectory as CSV)."""
