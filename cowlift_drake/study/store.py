"""The layout of a study's output folder, and reading it back.

One place says where each file of a study lives; the runner (:mod:`.runner`) writes through
these paths, and the analysis, figures and report read through them, so that none of those
needs the runner. Layout of the output folder::

    study.json                      the resolved study (and a fingerprint of it and its scenario)
    demos/<user>.csv                each user's synthetic demonstration
    runs/<user>/<transport>__<mode>__r<k>.json   one result per run (the "done" marker)
    runs/<user>/<transport>__<mode>__r<k>.npz    its compact log (t, progress, σ, ρ, TCP xyz)
    variability/<planner>__<k>.json              repeated plans of one query (path variability)

A run result is a JSON object with a ``status`` of :data:`OK`, :data:`INCOMPLETE` or
:data:`FAILED`; its log is a NumPy ``.npz`` of equally long 1-D arrays (SI units, the column
names say which).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cowlift_drake.errors import CowliftError
from cowlift_drake.study.config import RunKey

#: Status of a run result.
OK, INCOMPLETE, FAILED = "ok", "incomplete", "failed"

#: The resolved study and its fingerprint, at the top of the output folder.
STUDY_FILE = "study.json"


class StudyOutputError(CowliftError):
    """The output folder holds results of another study (or is unusable)."""


# ------------------------------------------------------------------------------- paths
def study_meta_path(out_dir: Path) -> Path:
    """``<out_dir>/study.json``."""
    return Path(out_dir) / STUDY_FILE


def demo_path(out_dir: Path, user: str) -> Path:
    """``<out_dir>/demos/<user>.csv``: the user's demonstration."""
    return Path(out_dir) / "demos" / f"{user}.csv"


def result_path(out_dir: Path, key: RunKey) -> Path:
    """``<out_dir>/runs/<user>/<transport>__<mode>__r<k>.json``: the run's result."""
    return Path(out_dir) / "runs" / f"{key.run_id}.json"


def log_path(out_dir: Path, key: RunKey) -> Path:
    """``<out_dir>/runs/<user>/<transport>__<mode>__r<k>.npz``: the run's compact log."""
    return Path(out_dir) / "runs" / f"{key.run_id}.npz"


def variability_path(out_dir: Path, planner: str, k: int) -> Path:
    """``<out_dir>/variability/<planner>__<k>.json``: the ``k``-th plan of the variability query."""
    return Path(out_dir) / "variability" / f"{planner}__{k}.json"


# ------------------------------------------------------------------------------- readers
def read_result(out_dir: Path, key: RunKey) -> dict | None:
    """The stored result of ``key`` (None if the run has not finished)."""
    return read_result_file(result_path(out_dir, key))


def read_result_file(p: Path) -> dict | None:
    """A run's stored JSON result (None if the run has not finished); a damaged file is a
    :class:`StudyOutputError` naming it."""
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise StudyOutputError(f"{p}: unreadable run result ({exc}); delete it to redo the run"
                               ) from None


def read_log(out_dir: Path, key: RunKey) -> dict[str, np.ndarray]:
    """The stored log of ``key``: column name → array."""
    with np.load(log_path(out_dir, key)) as data:
        return {k: np.asarray(data[k]) for k in data.files}


def read_variability(out_dir: Path, planner: str, k: int) -> dict | None:
    """The stored ``k``-th variability plan of ``planner`` (None if not done yet)."""
    path = variability_path(out_dir, planner, k)
    return json.loads(path.read_text()) if path.is_file() else None
