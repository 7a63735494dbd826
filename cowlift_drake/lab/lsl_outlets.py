"""The lab session's Lab Streaming Layer outlets: the marker stream and the 100 Hz robot stream.

Streams (names are defaults; a session may rename them, e.g. to keep two rehearsals apart):

==================  =========  ========  =================  =========  ==========================
name                type       channels  format             rate       content
==================  =========  ========  =================  =========  ==========================
``cowlift-markers`` ``Markers`` 1        string             irregular  :mod:`cowlift_drake.lab.markers`
``cowlift-robot``   ``Robot``   4        float32            100 Hz     σ, ρ [N], TCP speed [m/s],
                                                                       progress s/T
==================  =========  ========  =================  =========  ==========================

Every sample is stamped with the LSL clock (``pylsl.local_clock()``, s, the host's monotonic
clock): a marker with the instant the session acted (taken by the caller, or at the push), a robot
sample when the controller's tick hands it over (:meth:`RobotOutlet.sink`, inside
:class:`~cowlift_drake.systems.robot_stream.RobotStreamPublisher`'s event) — the moment the
controller acts; robot samples leave in chunks of :data:`ROBOT_CHUNK_SAMPLES`, each with its
own stamp. A recorder (LabRecorder, ``cowlift record-lsl``) stores the stamps and the clock offsets
between hosts, so EEG, EDA and robot share one clock in the XDF file.
"""

from __future__ import annotations

from collections.abc import Sequence

from cowlift_drake.errors import CowliftError
from cowlift_drake.lab.markers import format_marker
from cowlift_drake.systems.robot_stream import CHANNELS as ROBOT_CHANNELS

MARKER_STREAM = "cowlift-markers"
MARKER_TYPE = "Markers"
ROBOT_STREAM = "cowlift-robot"
ROBOT_TYPE = "Robot"
#: Nominal rate of the robot stream (Hz): one sample per scaling period of 10 ms.
ROBOT_RATE_HZ = 100.0


class LslError(CowliftError):
    """pylsl is missing or an LSL stream could not be opened or found."""


def import_pylsl():
    """``pylsl`` (the optional extra ``lab``), or :class:`LslError` saying how to install it."""
    try:
        import pylsl
    except (ImportError, RuntimeError) as exc:   # RuntimeError: pylsl without liblsl
        raise LslError("LSL streams need the optional extra 'lab' (pip install "
                       f"'cowlift-drake[lab]', which installs pylsl and pyxdf): {exc}") from None
    return pylsl


def local_clock() -> float:
    """The LSL clock (s)."""
    return import_pylsl().local_clock()


def stream_info(name: str, stream_type: str, channels: Sequence[tuple[str, str]],
                rate_hz: float, channel_format: str, source_id: str, kind: str = ""):
    """A ``pylsl.StreamInfo`` with ``desc/channels/channel`` (label, unit, type) per channel and
    ``desc/manufacturer = cowlift_drake``."""
    pylsl = import_pylsl()
    fmt = {"string": pylsl.cf_string, "float32": pylsl.cf_float32,
           "double64": pylsl.cf_double64}[channel_format]
    info = pylsl.StreamInfo(name, stream_type, len(channels), rate_hz, fmt, source_id)
    desc = info.desc()
    desc.append_child_value("manufacturer", "cowlift_drake")
    chans = desc.append_child("channels")
    for label, unit in channels:
        ch = chans.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("unit", unit)
        ch.append_child_value("type", kind or stream_type)
    return info


class MarkerOutlet:
    """The irregular-rate string stream of session markers (:mod:`cowlift_drake.lab.markers`)."""

    def __init__(self, name: str = MARKER_STREAM, source_id: str = "cowlift-markers"):
        pylsl = import_pylsl()
        self._clock = pylsl.local_clock
        self.outlet = pylsl.StreamOutlet(stream_info(
            name, MARKER_TYPE, [("marker", "")], pylsl.IRREGULAR_RATE, "string", source_id))

    def push(self, kind: str, time_s: float | None = None, **fields: object) -> tuple[str, float]:
        """Push the marker ``kind key=value ...`` stamped ``time_s`` (default: now, LSL clock);
        return the marker string and its stamp (s)."""
        text = format_marker(kind, **fields)
        stamp = self._clock() if time_s is None else float(time_s)
        self.outlet.push_sample([text], stamp)
        return text, stamp

    def have_consumers(self) -> bool:
        """Whether a recorder is connected."""
        return bool(self.outlet.have_consumers())


#: Robot samples per LSL chunk: 20 (200 ms at 100 Hz, the latency a live consumer sees).
ROBOT_CHUNK_SAMPLES = 20


def lsl_clock_reader(pylsl=None):
    """A function returning the LSL clock (s): ``time.monotonic`` when it reads the same clock
    as ``pylsl.local_clock`` (liblsl's ``std::chrono::steady_clock``: ``CLOCK_MONOTONIC`` on
    Linux, like ``time.monotonic``), which is a builtin call instead of a ctypes one; else
    ``pylsl.local_clock``. Same clock: in each of 5 interleaved readings ``m₁, l, m₂`` of the two,
    ``m₁ ≤ l ≤ m₂`` (within 1 µs)."""
    import time

    pylsl = pylsl or import_pylsl()
    for _ in range(5):
        m1 = time.monotonic()
        lsl = pylsl.local_clock()
        m2 = time.monotonic()
        if not m1 - 1e-6 <= lsl <= m2 + 1e-6:
            return pylsl.local_clock
    return time.monotonic


class RobotOutlet:
    """The 100 Hz float stream of the loop's σ, ρ, TCP speed and progress.

    :meth:`sink` is the :class:`~cowlift_drake.systems.robot_stream.RobotStreamPublisher`'s sink,
    called inside the real-time loop, so it makes no foreign call per sample (between two ticks
    the loop's own work evicts the caches, and a cold ctypes call then costs some 20 µs, a
    cold numpy element write some 8 µs — benchmarks/lsl_markers.py): it reads the LSL clock
    (:func:`lsl_clock_reader`: the moment the controller acts) and appends the sample and its
    stamp to two lists. Every ``chunk_samples``-th call, and at :meth:`flush`, the buffered
    samples leave in one ``push_chunk`` with one stamp per sample, which liblsl carries
    unchanged: a recorder gets the same stamps as from one ``push_sample`` per tick (each sample
    reaches an inlet up to ``chunk_samples`` ticks later). Call :meth:`flush` after a run (the
    session does), or the last samples wait for the next run.
    """

    def __init__(self, name: str = ROBOT_STREAM, source_id: str = "cowlift-robot",
                 rate_hz: float = ROBOT_RATE_HZ, chunk_samples: int = ROBOT_CHUNK_SAMPLES):
        pylsl = import_pylsl()
        if chunk_samples < 1:
            raise LslError(f"RobotOutlet: chunk_samples = {chunk_samples!r}: expected ≥ 1")
        self.outlet = pylsl.StreamOutlet(stream_info(
            name, ROBOT_TYPE, ROBOT_CHANNELS, rate_hz, "float32", source_id))
        self._clock = lsl_clock_reader(pylsl)
        self._chunk = int(chunk_samples)
        self._values: list = []
        self._stamps: list[float] = []

    def sink(self, sample: Sequence[float]) -> None:
        """Buffer one sample ``(σ, ρ, ‖v‖, s/T)`` stamped now; push the chunk when full."""
        self._stamps.append(self._clock())
        self._values.append(sample)
        if len(self._stamps) == self._chunk:
            self.flush()

    def flush(self) -> None:
        """Push the buffered samples (with their stamps) now."""
        if self._stamps:
            self.outlet.push_chunk(self._values, self._stamps)
            self._values, self._stamps = [], []
