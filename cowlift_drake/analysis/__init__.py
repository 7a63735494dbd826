"""The human side of the study: EDA, EEG and questionnaire analysis (issue 8).

Modules (one concept each):

- :mod:`~cowlift_drake.analysis.recording`: CSV/EDF readers → :class:`Recording`.
- :mod:`~cowlift_drake.analysis.phases`: the events file of transport phases and rest baselines.
- :mod:`~cowlift_drake.analysis.signals.eda`: EDA cleaning and the skin conductance level (SCL).
- :mod:`~cowlift_drake.analysis.signals.eeg`: EEG filters, Welch PSD, θ/α band powers and index.
- :mod:`~cowlift_drake.analysis.physio`: a study folder → per-phase and per-subject indexes.
- :mod:`~cowlift_drake.analysis.stats`: min-max normalisation, Shapiro–Wilk, rank tests, stars.
- :mod:`~cowlift_drake.analysis.questionnaire`: Hoffman (2019) items, scales, ranking, velocity.
- :mod:`~cowlift_drake.analysis.figures`, :mod:`~cowlift_drake.analysis.report`: PNGs, CSVs,
  ``report.md`` (``cowlift analyze``: :mod:`cowlift_drake.cli.analyze`).
- :mod:`~cowlift_drake.analysis.synthetic`: example data with known ground truth.

Input formats and the method are documented in ``docs/analysis.md``.
"""

import importlib

#: Where each name of the package's API lives; imported on first use (PEP 562), so that
#: importing one light submodule (e.g. :mod:`.options` for the command line's ``--help``) does
#: not load scipy.
_API = {
    "clean_eda": "signals.eda", "skin_conductance_level": "signals.eda",
    "band_power": "signals.eeg", "filter_eeg": "signals.eeg", "theta_alpha_index": "signals.eeg",
    "theta_alpha_powers": "signals.eeg", "welch_psd": "signals.eeg",
    "MODES": "modes",
    "Phase": "phases", "read_phases": "phases",
    "PhysioConfig": "physio", "analyze_physio": "physio", "load_study": "physio",
    "read_questionnaire": "questionnaire", "score_tables": "questionnaire",
    "Recording": "recording", "read_recordings": "recording",
    "SubjectModeTable": "stats", "p_stars": "stats", "pairwise_tests": "stats",
    "shapiro_per_mode": "stats",
}


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


__all__ = [
    "MODES",
    "Phase",
    "PhysioConfig",
    "Recording",
    "SubjectModeTable",
    "analyze_physio",
    "band_power",
    "clean_eda",
    "filter_eeg",
    "load_study",
    "p_stars",
    "pairwise_tests",
    "read_phases",
    "read_questionnaire",
    "read_recordings",
    "score_tables",
    "shapiro_per_mode",
    "skin_conductance_level",
    "theta_alpha_index",
    "theta_alpha_powers",
    "welch_psd",
]
