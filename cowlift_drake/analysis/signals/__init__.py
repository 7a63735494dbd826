"""The physiological signals: :mod:`.eda` (skin conductance), :mod:`.eeg` (θ/α) and
:mod:`.scalp` (the scalp map)."""
