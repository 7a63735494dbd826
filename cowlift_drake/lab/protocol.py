"""The session file of ``cowlift session SESSION.yaml`` (documented in docs/session.md).

Example (every field but ``scenario`` has the default shown)::

    scenario: ../scenarios/cowl_lip_transport.yaml   # relative to this file
    out: sessions                 # the participants' folders: <out>/<participant>/
    seed: 2025                    # the mode order is drawn from (seed, participant)
    rest_s: 120.0                 # seated rest baseline [s]
    modes: [dmp, bitrrt, dmp_v, bitrrt_v]   # shuffled per participant
    transports_per_mode: 3
    transport: 1                  # the scenario's transport (1-based) every trial runs
    questionnaire: terminal       # terminal: typed in after each mode; template: a CSV to fill in
    confirm: true                 # wait for Enter before each step (false: a dry run)
    lsl:
      marker_stream: cowlift-markers
      robot_stream: cowlift-robot   # "" = no robot stream
      wait_for_recorder_s: 0.0      # wait this long for a recorder on the marker stream
    simulate:                       # --simulate only: the synthetic physiological outlets
      eeg_stream: cowlift-sim-eeg
      eda_stream: cowlift-sim-eda
      eeg_rate_hz: 256.0
      eda_rate_hz: 32.0
      seed: 7
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

from cowlift_drake.errors import CowliftError
from cowlift_drake.modes import MODE_NAMES


class SessionError(CowliftError):
    """A session file, a participant folder or a session step is refused."""


@dataclass(frozen=True)
class LslSettings:
    """Stream names of the session's outlets."""

    marker_stream: str = "cowlift-markers"
    robot_stream: str = "cowlift-robot"
    wait_for_recorder_s: float = 0.0


@dataclass(frozen=True)
class SimulateSettings:
    """The synthetic physiological outlets of ``--simulate``."""

    eeg_stream: str = "cowlift-sim-eeg"
    eda_stream: str = "cowlift-sim-eda"
    eeg_rate_hz: float = 256.0
    eda_rate_hz: float = 32.0
    seed: int = 7


@dataclass(frozen=True)
class SessionProtocol:
    """A parsed session file (module docstring); paths resolved against the file."""

    source: Path
    scenario: Path
    out: Path
    seed: int = 2025
    rest_s: float = 120.0
    modes: tuple[str, ...] = MODE_NAMES
    transports_per_mode: int = 3
    transport: int = 1
    questionnaire: str = "terminal"
    confirm: bool = True
    lsl: LslSettings = field(default_factory=LslSettings)
    simulate: SimulateSettings = field(default_factory=SimulateSettings)


def _section(path: Path, cls, raw, name: str):
    if raw is None:
        return cls()
    if not isinstance(raw, dict):
        raise SessionError(f"{path}: {name}: expected a mapping")
    known = {f.name: f for f in fields(cls)}
    out = {}
    for key, value in raw.items():
        if key not in known:
            raise SessionError(f"{path}: {name}.{key}: unknown field (expected one of "
                               f"{', '.join(known)})")
        default = getattr(cls(), key)
        out[key] = _typed(path, f"{name}.{key}", value, type(default))
    return cls(**out)


def _typed(path: Path, name: str, value, kind):
    if kind is bool:
        if not isinstance(value, bool):
            raise SessionError(f"{path}: {name}: expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SessionError(f"{path}: {name}: expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            raise SessionError(f"{path}: {name}: expected a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise SessionError(f"{path}: {name}: expected a string, got {value!r}")
    return value


def load_protocol(path: Path | str, out: Path | None = None) -> SessionProtocol:
    """Read and check a session file; ``out`` overrides its ``out`` field.

    Raises:
        SessionError: unreadable file, unknown field, wrong type, unknown or repeated mode,
            a count or duration out of range (the message names the file and the field).
    """
    path = Path(path).resolve()
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SessionError(f"{path}: cannot read the session file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise SessionError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(raw, dict):
        raise SessionError(f"{path}: expected a mapping of session fields")
    base = path.parent
    known = {f.name for f in fields(SessionProtocol)} - {"source"}
    for key in raw:
        if key not in known:
            raise SessionError(f"{path}: {key}: unknown field (expected one of "
                               f"{', '.join(sorted(known))})")
    if "scenario" not in raw:
        raise SessionError(f"{path}: scenario: missing (the scenario file of the transports)")
    scenario = base / _typed(path, "scenario", raw["scenario"], str)
    if not scenario.is_file():
        raise SessionError(f"{path}: scenario: file {scenario} does not exist")
    defaults = SessionProtocol(path, scenario, base)
    kw = {}
    for key in ("seed", "rest_s", "transports_per_mode", "transport", "questionnaire",
                "confirm"):
        if key in raw:
            kw[key] = _typed(path, key, raw[key], type(getattr(defaults, key)))
    if "modes" in raw:
        modes = raw["modes"]
        if not isinstance(modes, list) or not modes:
            raise SessionError(f"{path}: modes: expected a non-empty list of modes")
        for m in modes:
            if m not in MODE_NAMES:
                raise SessionError(f"{path}: modes: {m!r} is not one of {', '.join(MODE_NAMES)}")
        if len(set(modes)) != len(modes):
            raise SessionError(f"{path}: modes: a mode is listed twice")
        kw["modes"] = tuple(modes)
    if kw.get("rest_s", 1.0) <= 0:
        raise SessionError(f"{path}: rest_s: expected a duration > 0 s")
    if kw.get("transports_per_mode", 1) < 1:
        raise SessionError(f"{path}: transports_per_mode: expected ≥ 1")
    if kw.get("transport", 1) < 1:
        raise SessionError(f"{path}: transport: expected ≥ 1 (1-based)")
    if kw.get("questionnaire", "terminal") not in ("terminal", "template"):
        raise SessionError(f"{path}: questionnaire: expected 'terminal' or 'template'")
    lsl = _section(path, LslSettings, raw.get("lsl"), "lsl")
    sim = _section(path, SimulateSettings, raw.get("simulate"), "simulate")
    if not lsl.marker_stream:
        raise SessionError(f"{path}: lsl.marker_stream: expected a stream name")
    for name in ("eeg_rate_hz", "eda_rate_hz"):
        if not getattr(sim, name) > 0:
            raise SessionError(f"{path}: simulate.{name}: expected a rate > 0 Hz")
    folder = out if out is not None else base / _typed(path, "out", raw.get("out", "sessions"),
                                                       str)
    return SessionProtocol(path, scenario, Path(folder), lsl=lsl, simulate=sim, **kw)
