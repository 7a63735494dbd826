"""A small XDF recorder for LSL streams (``cowlift record-lsl --out FILE.xdf``).

LabRecorder (the LSL project's recorder) is not a Python package; this one records what the dry
run needs, in the same format: it resolves the named streams, opens one inlet each (no
post-processing: the stamps as the outlets gave them), and writes
(:mod:`cowlift_drake.lab.xdf_writer`):

- a FileHeader and one StreamHeader per stream (the inlet's full info XML),
- Samples chunks of whatever arrived, every ``poll_s`` (default 50 ms),
- a ClockOffset per stream at the start, every ``offset_interval_s`` (5 s, as LabRecorder) and at
  the end: ``offset = inlet.time_correction()``, ``CollectionTime = local_clock() − offset``,
- a Boundary chunk every 10 s and a StreamFooter per stream at the end.

The file is written to a hidden temporary file next to ``FILE.xdf`` and renamed onto it only when
the recording ended normally (stop event, SIGINT/SIGTERM through the caller, or the duration): a
killed recorder never leaves a ``FILE.xdf`` that pyxdf cannot read (its partial file,
``.FILE.xdf.*.partial``, is a valid XDF prefix up to the last flush).
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cowlift_drake.lab.lsl_outlets import LslError, import_pylsl
from cowlift_drake.lab.xdf_writer import NUMERIC_FORMATS, XdfWriter, footer_xml

#: Seconds between two clock offset measurements per stream (LabRecorder's interval).
OFFSET_INTERVAL_S = 5.0
#: Seconds between two Boundary chunks.
BOUNDARY_INTERVAL_S = 10.0


@dataclass
class _Stream:
    id: int
    name: str
    fmt: str
    inlet: object
    count: int = 0
    first_s: float = float("nan")
    last_s: float = float("nan")
    offsets: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording holds: its file, per stream name the sample count, the duration (s)."""

    path: Path
    samples: dict[str, int]
    duration_s: float


def resolve_streams(names: Sequence[str], timeout_s: float):
    """The ``pylsl.StreamInfo`` of every stream called one of ``names`` (each must exist;
    exactly one per name).

    Raises:
        LslError: a stream is not found within ``timeout_s``, or two streams share a name.
    """
    pylsl = import_pylsl()
    infos = []
    deadline = time.monotonic() + timeout_s
    for name in names:
        found = pylsl.resolve_byprop("name", name, 1, max(0.1, deadline - time.monotonic()))
        if not found:
            raise LslError(f"LSL stream {name!r} not found within {timeout_s:g} s (is its "
                           "outlet running on this network?)")
        # a second look, to refuse two outlets with one name
        again = pylsl.resolve_byprop("name", name, 2, 0.5)
        if len({i.source_id() + i.hostname() + i.uid() for i in again}) > 1:
            raise LslError(f"two LSL streams are called {name!r}; give them distinct names")
        infos.append(found[0])
    return infos


def record_xdf(out: Path | str, names: Sequence[str], *, duration_s: float | None = None,
               stop: threading.Event | None = None, resolve_timeout_s: float = 30.0,
               poll_s: float = 0.05, offset_interval_s: float = OFFSET_INTERVAL_S,
               on_ready: Callable[[], None] | None = None) -> RecordingSummary:
    """Record the streams called ``names`` to ``out`` (XDF) until ``stop`` is set or
    ``duration_s`` has passed; return what was recorded.

    ``on_ready()`` is called once every inlet is open (samples pushed from then on are
    recorded). Raises :class:`LslError` if a stream is missing (no file is written).
    """
    pylsl = import_pylsl()
    out = Path(out)
    if not names:
        raise LslError("record-lsl: name at least one stream (--stream NAME)")
    infos = resolve_streams(names, resolve_timeout_s)
    streams: list[_Stream] = []
    for k, info in enumerate(infos):
        inlet = pylsl.StreamInlet(info, max_buflen=360, recover=True)
        inlet.open_stream(resolve_timeout_s)
        fmt = _format_name(pylsl, info.channel_format())
        if fmt != "string" and fmt not in NUMERIC_FORMATS:
            raise LslError(f"LSL stream {info.name()!r}: channel format {fmt!r} is not recorded")
        streams.append(_Stream(k + 1, info.name(), fmt, inlet))
    stop = stop or threading.Event()
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".partial")
    t_start = time.monotonic()
    try:
        with os.fdopen(fd, "wb") as handle:
            writer = XdfWriter(handle, {"datetime": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
            for s in streams:
                writer.stream_header(s.id, s.inlet.info(timeout=resolve_timeout_s).as_xml())
            for s in streams:
                _measure_offset(writer, s, pylsl)
            writer.flush()
            if on_ready is not None:
                on_ready()
            last_offset = last_boundary = time.monotonic()
            while not stop.is_set() and (duration_s is None
                                         or time.monotonic() - t_start < duration_s):
                stop.wait(poll_s)
                _pull(writer, streams)
                now = time.monotonic()
                if now - last_offset >= offset_interval_s:
                    for s in streams:
                        _measure_offset(writer, s, pylsl)
                    last_offset = now
                if now - last_boundary >= BOUNDARY_INTERVAL_S:
                    writer.boundary()
                    last_boundary = now
                writer.flush()
            _pull(writer, streams)   # what arrived during the last wait
            for s in streams:
                _measure_offset(writer, s, pylsl)
                writer.stream_footer(s.id, footer_xml(s.first_s, s.last_s, s.count, s.offsets))
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        for s in streams:
            s.inlet.close_stream()
    return RecordingSummary(out, {s.name: s.count for s in streams},
                            time.monotonic() - t_start)


def _format_name(pylsl, code: int) -> str:
    names = {getattr(pylsl, f"cf_{n}"): n for n in
             ("float32", "double64", "string", "int32", "int16", "int8", "int64")}
    return names.get(code, f"format {code}")


def _pull(writer: XdfWriter, streams: list[_Stream]) -> None:
    for s in streams:
        while True:
            values, stamps = s.inlet.pull_chunk(timeout=0.0, max_samples=4096)
            if not stamps:
                break
            writer.samples(s.id, s.fmt, stamps, values)
            if s.count == 0:
                s.first_s = float(stamps[0])
            s.last_s = float(stamps[-1])
            s.count += len(stamps)


def _measure_offset(writer: XdfWriter, s: _Stream, pylsl) -> None:
    try:
        offset = s.inlet.time_correction(timeout=2.0)
    except RuntimeError:   # pylsl's TimeoutError (or a lost stream)
        return   # skipped, as LabRecorder does on a timeout (no undefined value written)
    now = pylsl.local_clock()
    writer.clock_offset(s.id, now - offset, offset)
    s.offsets.append((now - offset, offset))
