"""The marker grammar of the lab session's LSL marker stream (``cowlift-markers``).

One marker is one string sample of an irregular-rate LSL stream: a kind, then ``key=value`` fields
separated by single spaces, e.g.::

    session_start participant=P01 order=dmp_v,bitrrt,dmp,bitrrt_v
    rest_start
    rest_end
    teaching_start
    teaching_end
    mode_start mode=dmp_v
    return_start mode=dmp_v trial=2
    return_end mode=dmp_v trial=2 completed=1
    transport_start mode=dmp_v trial=2
    fault source=ft cause=stale
    protective_stop cause=tcp_speed_cap
    transport_end mode=dmp_v trial=2 completed=1
    mode_end mode=dmp_v
    questionnaire_start mode=dmp_v
    questionnaire_end mode=dmp_v
    session_end participant=P01

Grammar (ABNF-like)::

    marker = kind *(" " field)
    kind   = one of :data:`KINDS`
    field  = key "=" value          ; key: [a-z_][a-z0-9_]*, value: printable, no space, no "="

A marker's LSL time stamp (``pylsl.local_clock()``, s) is the instant the session or controller
acted, not the instant it was pushed. ``*_start``/``*_end`` of the same kind and the same ``mode``
and ``trial`` fields form one phase (:func:`pair_phases`): ``rest`` gives the rest baseline,
``transport`` one transport phase. ``return_start``/``return_end`` (``--hardware`` only: the robot
brought back to the pick before a transport, nobody holding the part) carry the ``mode`` and
``trial`` of the transport that follows; they are not a phase of the analysis.

This module imports nothing of the package but :mod:`cowlift_drake.errors`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from cowlift_drake.errors import CowliftError

#: Marker kinds, in the order they occur in a session.
KINDS: tuple[str, ...] = (
    "session_start", "rest_start", "rest_end", "teaching_start", "teaching_end", "mode_start",
    "return_start", "return_end", "transport_start", "fault", "protective_stop", "transport_end", "mode_end",
    "questionnaire_start", "questionnaire_end", "session_end",
)
_KEY = re.compile(r"[a-z_][a-z0-9_]*")
_VALUE = re.compile(r"[^\s=]+")


class MarkerError(CowliftError):
    """A marker string does not follow the grammar."""


@dataclass(frozen=True)
class Marker:
    """A parsed marker: its kind, its fields (in order) and its LSL time stamp (s)."""

    kind: str
    fields: dict[str, str] = field(default_factory=dict)
    time_s: float = float("nan")

    def text(self) -> str:
        """The marker string (:func:`format_marker`)."""
        return format_marker(self.kind, **self.fields)


def format_marker(kind: str, **fields: object) -> str:
    """``kind key=value ...``; raises :class:`MarkerError` for an unknown kind or a key/value
    outside the grammar (a space or ``=`` in a value)."""
    if kind not in KINDS:
        raise MarkerError(f"marker kind {kind!r}: expected one of {', '.join(KINDS)}")
    parts = [kind]
    for key, value in fields.items():
        text = str(value)
        if not _KEY.fullmatch(key) or not _VALUE.fullmatch(text):
            raise MarkerError(f"marker {kind}: field {key}={text!r} is not key=value without "
                              "spaces or '='")
        parts.append(f"{key}={text}")
    return " ".join(parts)


def parse_marker(text: str, time_s: float = float("nan")) -> Marker:
    """Parse a marker string (the inverse of :func:`format_marker`)."""
    words = text.strip().split(" ")
    kind = words[0]
    if kind not in KINDS:
        raise MarkerError(f"marker {text!r}: unknown kind {kind!r} (expected one of "
                          f"{', '.join(KINDS)})")
    fields: dict[str, str] = {}
    for word in words[1:]:
        key, sep, value = word.partition("=")
        if not sep or not _KEY.fullmatch(key) or not _VALUE.fullmatch(value):
            raise MarkerError(f"marker {text!r}: {word!r} is not key=value")
        if key in fields:
            raise MarkerError(f"marker {text!r}: field {key!r} repeated")
        fields[key] = value
    return Marker(kind, fields, float(time_s))


@dataclass(frozen=True)
class MarkedPhase:
    """A phase between a ``*_start`` and its ``*_end`` marker: ``rest`` or ``transport``."""

    kind: str
    mode: str
    trial: int
    start_s: float
    end_s: float
    participant: str = ""


def pair_phases(markers: list[Marker], where: str = "markers",
                interrupted: list[MarkedPhase] | None = None,
                unfinished: list[MarkedPhase] | None = None) -> list[MarkedPhase]:
    """The rest and transport phases of a marker sequence (time order).

    A ``transport_start`` must be followed by the ``transport_end`` of the same ``mode`` and
    ``trial`` before the next start; a ``rest_start`` by a ``rest_end``. The participant is the
    ``participant`` field of the latest ``session_start``; a ``session_start`` (the session
    resumed after an interruption) drops a phase left open; with ``interrupted`` (a list), each
    dropped phase is appended to it, its ``end_s`` the time of that ``session_start``. A later
    repetition of the same phase (a step repeated on purpose, or run again after the
    interruption) replaces the earlier one. With ``unfinished`` (a list), a phase still open
    after the last marker (the recording stopped during it: a file cut, or a session continued
    in the next file) is appended to it, its ``end_s`` NaN, instead of being an error.

    Raises:
        MarkerError: a start without its end, an end without its start (``where`` names the
            file and stream in the message), a transport marker without ``mode``/``trial``.
    """
    phases: dict[tuple[str, str, str, int], MarkedPhase] = {}
    open_: dict[str, Marker] = {}
    participant = ""
    for m in sorted(markers, key=lambda m: m.time_s):
        if m.kind == "session_start":
            # A session (re)started: a phase left open was interrupted (the session was killed
            # during it) and is dropped; the resumed session runs it again.
            if interrupted is not None:
                for start in sorted(open_.values(), key=lambda o: o.time_s):
                    kind = start.kind.removesuffix("_start")
                    trial = start.fields.get("trial", "1")
                    interrupted.append(MarkedPhase(
                        kind, start.fields.get("mode", "rest"),
                        int(trial) if trial.isdigit() else 0, start.time_s, m.time_s,
                        participant))
            participant = m.fields.get("participant", "")
            open_.clear()
            continue
        for kind in ("rest", "transport"):
            if m.kind == f"{kind}_start":
                if kind in open_:
                    raise MarkerError(f"{where}: {open_[kind].text()!r} at "
                                      f"{open_[kind].time_s:.6f} s has no {kind}_end")
                open_[kind] = m
            elif m.kind == f"{kind}_end":
                start = open_.pop(kind, None)
                key_fields = ("mode", "trial") if kind == "transport" else ()
                if start is None or any(start.fields.get(k) != m.fields.get(k)
                                        for k in key_fields):
                    raise MarkerError(f"{where}: {m.text()!r} at {m.time_s:.6f} s has no "
                                      f"matching {kind}_start")
                mode, trial = "rest", 1
                if kind == "transport":
                    try:
                        mode, trial = m.fields["mode"], int(m.fields["trial"])
                    except (KeyError, ValueError):
                        raise MarkerError(f"{where}: {m.text()!r}: expected mode=NAME "
                                          "trial=INTEGER") from None
                phases[(participant, kind, mode, trial)] = MarkedPhase(
                    kind, mode, trial, start.time_s, m.time_s, participant)
    for start in sorted(open_.values(), key=lambda o: o.time_s):
        if unfinished is None:
            raise MarkerError(f"{where}: {start.text()!r} at {start.time_s:.6f} s has no "
                              f"{start.kind.replace('_start', '_end')}")
        trial = start.fields.get("trial", "1")
        unfinished.append(MarkedPhase(start.kind.removesuffix("_start"),
                                      start.fields.get("mode", "rest"),
                                      int(trial) if trial.isdigit() else 0, start.time_s,
                                      float("nan"), participant))
    return sorted(phases.values(), key=lambda p: p.start_s)


__all__ = ["KINDS", "MarkedPhase", "Marker", "MarkerError", "format_marker", "pair_phases",
           "parse_marker"]
