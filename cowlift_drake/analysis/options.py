"""The analysis options' defaults, in a module that imports nothing heavy (the command line's
``--help`` reads them without loading scipy).

- :data:`SIGNALS`: the physiological signals analysed.
- :data:`WELCH_WINDOW_S` (s), :data:`WELCH_OVERLAP` (fraction): Welch's segment length and
  overlap for the EEG power spectra.
- :data:`INDEX_CHANNELS`: the channels of the θ/α index, frontal θ over parietal α, left and right.
"""

from __future__ import annotations

#: The physiological signals the analysis knows.
SIGNALS = ("eda", "eeg")
#: Welch segment length [s] and overlap fraction.
WELCH_WINDOW_S = 2.0
WELCH_OVERLAP = 0.5
#: Channels used by the index: frontal θ over parietal α, left and right.
INDEX_CHANNELS: tuple[str, str, str, str] = ("F3", "F4", "P3", "P4")
