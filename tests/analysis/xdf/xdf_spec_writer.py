"""An XDF 1.0 writer for the tests, written from the specification, independent of the package
(it imports nothing of ``cowlift_drake``; the package's own writer is ``lab/xdf_writer.py``).

It writes what LabRecorder writes in a lab: streams on clocks of their own that drift against
the recorder's, ClockOffset measurements that let a reader (pyxdf) bring them to the recorder's
clock, amplifiers whose sample clock runs fast, gaps, and files cut before their end.

The facts it follows, with their sources:

- XDF 1.0 specification (sccn/xdf wiki, "Specifications"): a file is the 4-byte magic code
  ``XDF:`` then a sequence of chunks; every number is little-endian. A chunk is
  ``[NumLengthBytes: uint8 = 1, 4 or 8] [Length: uint8 | uint32 | uint64] [Tag: uint16]
  [Content]``, ``Length`` counting the tag and the content. Tags: 1 FileHeader (XML, with
  ``<version>1.0</version>``), 2 StreamHeader (``[StreamId: uint32]`` then the stream's XML:
  ``channel_count``, ``nominal_srate``, ``channel_format``, name, type, desc, …), 3 Samples
  (``[StreamId] [NumSampleBytes] [NumSamples]`` — a variable-length integer like the chunk's
  length — then per sample ``[TimeStampBytes: 0 or 8] [TimeStamp: double, s, if 8] [values]``,
  numeric values as ``channel_count`` little-endian numbers of the channel format, a string
  value as ``[NumLengthBytes] [Length] [UTF-8 bytes]``), 4 ClockOffset (``[StreamId]
  [CollectionTime: double] [OffsetValue: double]``), 5 Boundary (a fixed 16-byte UUID, a mark a
  reader of a damaged file can scan forward to), 6 StreamFooter (``[StreamId]`` then XML). Chunks
  of several streams are interleaved. Channel formats: int8, int16, int32, int64, float32,
  double64, string.
- LabRecorder (labstreaminglayer/App-LabRecorder, ``src/recording.cpp``, ``src/recording.h``,
  ``src/xdfwriter.h``): the FileHeader, then every StreamHeader, then Samples chunks as they are
  pulled (every 500 ms), a ClockOffset per stream every 5 s with ``OffsetValue =
  inlet.time_correction()`` (recorder clock − stream clock) and ``CollectionTime = now −
  offset`` (the instant in the *stream's* clock), a Boundary every 10 s; at the end a
  StreamFooter per stream (``first_timestamp``, ``last_timestamp``, ``sample_count``,
  ``clock_offsets/offset/{time,value}``). It writes ``NumSamples`` with 4 length bytes and a
  sample whose stamp is 0 with TimeStampBytes = 0.
- pyxdf (xdf-modules/pyxdf ``load_xdf``): a sample with TimeStampBytes = 0 gets the previous
  stamp + 1/``nominal_srate``; clock synchronisation fits the OffsetValues against the
  CollectionTimes (a line) and adds the fitted offset to the stream's stamps; a Samples chunk
  that cannot be read is logged ("likely XDF file corruption") and the reader scans forward to
  the next Boundary chunk.

The clock model (:class:`Clock`): a stream's clock reads ``t_s = offset_s + (1 + drift_ppm·1e-6)
t`` at recorder time ``t``; the ClockOffset at recorder time ``t`` is then
``(CollectionTime, OffsetValue) = (t_s, t − t_s)`` (plus measurement noise), which is linear in
``t_s``, so pyxdf's fit recovers it. An amplifier whose sample clock runs ``rate_ppm`` fast takes
sample ``k`` at recorder time ``t_0 + k / (f_nominal (1 + rate_ppm·1e-6))`` (:func:`regular_times`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

MAGIC = b"XDF:"
FILE_HEADER, STREAM_HEADER, SAMPLES, CLOCK_OFFSET, BOUNDARY, STREAM_FOOTER = 1, 2, 3, 4, 5, 6
#: The Boundary chunk's content (the specification's UUID).
BOUNDARY_UUID = bytes.fromhex("43A546DCCBF5410FB30ED5467383CBE4")
#: LSL channel formats → little-endian numpy types.
FORMATS = {"int8": "<i1", "int16": "<i2", "int32": "<i4", "int64": "<i8", "float32": "<f4",
           "double64": "<f8"}


def varlen(n: int, width: int | None = None) -> bytes:
    """A variable-length integer: ``[NumBytes: 1|4|8] [n]`` (the smallest width, or ``width``)."""
    if width is None:
        width = 1 if n <= 0xFF else 4 if n <= 0xFFFFFFFF else 8
    return bytes([width]) + n.to_bytes(width, "little")


@dataclass(frozen=True)
class Clock:
    """A stream's clock against the recorder's: ``t_s = offset_s + (1 + drift_ppm·1e-6) t``."""

    offset_s: float = 0.0
    drift_ppm: float = 0.0

    def stream_time(self, t_recorder):
        """The stream clock's reading at recorder time ``t_recorder``."""
        return self.offset_s + (1.0 + self.drift_ppm * 1e-6) * np.asarray(t_recorder, float)


@dataclass
class Stream:
    """One stream: its header fields, its samples at their *recorder* (true) times, its clock.

    ``values``: a (n, channels) array for a numeric format, a list of per-sample lists of
    strings for ``string``. ``stamps``: ``"every"`` writes every sample's stamp (TimeStampBytes
    8), ``"first"`` only the first of each Samples chunk (the others 0: the reader deduces
    them from the nominal rate). ``jitter_s``: the standard deviation of the stamps' jitter
    (an LSL stamp is taken on arrival).
    """

    name: str
    type: str
    labels: list[str]
    units: list[str]
    nominal_srate: float
    channel_format: str
    times: np.ndarray
    values: object
    clock: Clock = field(default_factory=Clock)
    stamps: str = "every"
    jitter_s: float = 0.0
    source_id: str = ""

    def header_xml(self, stream_id: int) -> str:
        chans = "".join(
            f"<channel><label>{escape(lab)}</label><unit>{escape(u)}</unit>"
            f"<type>{escape(self.type)}</type></channel>"
            for lab, u in zip(self.labels, self.units, strict=True))
        return (f'<?xml version="1.0"?><info><name>{escape(self.name)}</name>'
                f"<type>{escape(self.type)}</type><channel_count>{len(self.labels)}"
                f"</channel_count><nominal_srate>{self.nominal_srate!r}</nominal_srate>"
                f"<channel_format>{self.channel_format}</channel_format>"
                f"<source_id>{escape(self.source_id or self.name)}</source_id>"
                f"<version>1.1000000000000001</version><created_at>0</created_at>"
                f"<uid>spec-writer-{stream_id}</uid><session_id>default</session_id>"
                f"<hostname>test</hostname><desc><channels>{chans}</channels></desc></info>")


def regular_times(t0_s: float, duration_s: float, nominal_hz: float,
                  rate_ppm: float = 0.0) -> np.ndarray:
    """Recorder times of an amplifier's samples: ``t0 + k / (f (1 + rate_ppm·1e-6))`` for every
    ``k`` with a time before ``t0 + duration_s``."""
    rate = nominal_hz * (1.0 + rate_ppm * 1e-6)
    return t0_s + np.arange(int(np.floor(duration_s * rate))) / rate


@dataclass(frozen=True)
class ChunkInfo:
    """Where one chunk is in the file: tag, stream id (0: none), byte range [start, end), and
    the recorder time it was written at (s)."""

    tag: int
    stream_id: int
    start: int
    end: int
    t_s: float = float("nan")


@dataclass
class XdfBytes:
    """A file's bytes and its chunks; :meth:`write` writes it, whole or cut."""

    data: bytes
    chunks: list[ChunkInfo]

    def write(self, path: Path | str, end: int | None = None) -> Path:
        """Write the first ``end`` bytes (all by default) to ``path``."""
        path = Path(path)
        path.write_bytes(self.data if end is None else self.data[:end])
        return path

    def without_footers(self) -> XdfBytes:
        """The file as it is when the recorder died before its StreamFooters (every other
        chunk written)."""
        keep = [c for c in self.chunks if c.tag != STREAM_FOOTER]
        data = MAGIC + b"".join(self.data[c.start:c.end] for c in keep)
        out, pos = [], len(MAGIC)
        for c in keep:
            out.append(ChunkInfo(c.tag, c.stream_id, pos, pos + c.end - c.start, c.t_s))
            pos += c.end - c.start
        return XdfBytes(data, out)

    def last(self, tag: int) -> ChunkInfo:
        """The last chunk with ``tag``."""
        return [c for c in self.chunks if c.tag == tag][-1]

    def first_after(self, tag: int, stream_id: int, t_s: float) -> ChunkInfo:
        """The first chunk with ``tag`` of stream ``stream_id`` written at or after ``t_s``."""
        return next(c for c in self.chunks
                    if c.tag == tag and c.stream_id == stream_id and c.t_s >= t_s)

    def patched(self, offset: int, raw: bytes) -> XdfBytes:
        """The file with ``raw`` written over the bytes at ``offset`` (damage)."""
        data = self.data[:offset] + raw + self.data[offset + len(raw):]
        return XdfBytes(data, self.chunks)


class _Builder:
    def __init__(self):
        self.parts: list[bytes] = [MAGIC]
        self.pos = len(MAGIC)
        self.chunks: list[ChunkInfo] = []

    def chunk(self, tag: int, content: bytes, stream_id: int = 0,
              length_width: int | None = None, t_s: float = float("nan")) -> None:
        """``[NumLengthBytes][Length = 2 + len(content)][Tag][Content]``."""
        raw = varlen(2 + len(content), length_width) + struct.pack("<H", tag) + content
        self.parts.append(raw)
        self.chunks.append(ChunkInfo(tag, stream_id, self.pos, self.pos + len(raw), t_s))
        self.pos += len(raw)


def _samples_content(stream_id: int, s: Stream, stamps: np.ndarray, values,
                     count_width: int | None) -> bytes:
    n = len(stamps)
    head = struct.pack("<I", stream_id) + varlen(n, count_width)
    if s.channel_format == "string":
        parts = [head]
        for k, (t, sample) in enumerate(zip(stamps, values, strict=True)):
            parts.append(b"\x08" + struct.pack("<d", t) if k == 0 or s.stamps == "every"
                         else b"\x00")
            for v in sample:
                raw = str(v).encode("utf-8")
                parts.append(varlen(len(raw)) + raw)
        return b"".join(parts)
    nch = len(s.labels)
    vals = np.asarray(values, dtype=FORMATS[s.channel_format]).reshape(n, nch)
    if s.stamps == "every":
        rec = np.zeros(n, dtype=[("b", "u1"), ("t", "<f8"), ("v", FORMATS[s.channel_format],
                                                                 (nch,))])
        rec["b"], rec["t"], rec["v"] = 8, stamps, vals
        return head + rec.tobytes()
    first = b"\x08" + struct.pack("<d", stamps[0]) + vals[0].tobytes()
    rec = np.zeros(n - 1, dtype=[("b", "u1"), ("v", FORMATS[s.channel_format], (nch,))])
    rec["b"], rec["v"] = 0, vals[1:]
    return head + first + rec.tobytes()


def build_xdf(streams: list[Stream], *, chunk_s: float = 0.5, offset_every_s: float = 5.0,
              boundary_every_s: float = 10.0, offset_noise_s: float = 0.0, seed: int = 0,
              count_width: int | None = 4, samples_length_width: int | None = None,
              file_header: str | None = None) -> XdfBytes:
    """The bytes of a complete XDF file of ``streams`` (ids 1, 2, …), in LabRecorder's order:
    FileHeader, StreamHeaders, then every ``chunk_s`` of recorder time the new samples of each
    stream, a ClockOffset per stream every ``offset_every_s`` (from the start), a Boundary every
    ``boundary_every_s``, and at the end the StreamFooters. ``count_width``: NumSamples' width
    (LabRecorder: 4; ``None``: the smallest); ``samples_length_width``: the width of the Samples
    chunks' length field (``None``: the smallest; 8 exercises the 8-byte form)."""
    rng = np.random.default_rng(seed)
    b = _Builder()
    b.chunk(FILE_HEADER, (file_header or '<?xml version="1.0"?><info><version>1.0</version>'
                          "<datetime>2025-01-01T00:00:00+0000</datetime></info>").encode())
    for sid, s in enumerate(streams, 1):
        b.chunk(STREAM_HEADER, struct.pack("<I", sid) + s.header_xml(sid).encode("utf-8"),
                sid)
    times = [np.asarray(s.times, float) for s in streams]
    stamps = []
    for s, t in zip(streams, times, strict=True):
        st = s.clock.stream_time(t)
        if s.jitter_s:
            st = st + rng.normal(0.0, s.jitter_s, st.size)
        stamps.append(st)
    nonempty = [t for t in times if t.size]
    t_start = min(t[0] for t in nonempty) if nonempty else 0.0
    t_end = max(t[-1] for t in nonempty) if nonempty else 0.0
    offsets: list[list[tuple[float, float]]] = [[] for _ in streams]
    cursor = [0] * len(streams)
    next_offset, next_boundary = t_start, t_start + boundary_every_s
    t = t_start
    while True:
        t += chunk_s
        while next_offset <= t and next_offset <= t_end + offset_every_s:
            for sid, s in enumerate(streams, 1):
                ts = float(s.clock.stream_time(next_offset))
                value = next_offset - ts + (rng.normal(0.0, offset_noise_s)
                                            if offset_noise_s else 0.0)
                offsets[sid - 1].append((ts, value))
                b.chunk(CLOCK_OFFSET, struct.pack("<Idd", sid, ts, value), sid, t_s=t)
            next_offset += offset_every_s
        for sid, s in enumerate(streams, 1):
            i0 = cursor[sid - 1]
            i1 = int(np.searchsorted(times[sid - 1], t, side="left"))
            if i1 > i0:
                values = s.values[i0:i1]
                b.chunk(SAMPLES, _samples_content(sid, s, stamps[sid - 1][i0:i1], values,
                                                  count_width), sid, samples_length_width, t)
                cursor[sid - 1] = i1
        if next_boundary <= t:
            b.chunk(BOUNDARY, BOUNDARY_UUID, t_s=t)
            next_boundary += boundary_every_s
        if t > t_end and all(c == len(x) for c, x in zip(cursor, times, strict=True)):
            break
    for sid, st in enumerate(stamps, 1):
        offs = "".join(f"<offset><time>{a!r}</time><value>{v!r}</value></offset>"
                       for a, v in offsets[sid - 1])
        xml = (f'<?xml version="1.0"?><info><first_timestamp>'
               f"{float(st[0]) if st.size else 0.0!r}</first_timestamp><last_timestamp>"
               f"{float(st[-1]) if st.size else 0.0!r}</last_timestamp><sample_count>"
               f"{st.size}</sample_count><clock_offsets>{offs}</clock_offsets></info>")
        b.chunk(STREAM_FOOTER, struct.pack("<I", sid) + xml.encode("utf-8"), sid)
    return XdfBytes(b"".join(b.parts), b.chunks)


def marker_stream(markers: list[tuple[float, str]], name: str = "cowlift-markers",
                  clock: Clock | None = None) -> Stream:
    """An irregular string stream of ``(recorder time, text)`` markers."""
    markers = sorted(markers)
    return Stream(name, "Markers", ["marker"], [""], 0.0, "string",
                  np.array([t for t, _ in markers], float), [[m] for _, m in markers],
                  clock or Clock())


__all__ = ["BOUNDARY_UUID", "ChunkInfo", "Clock", "Stream", "XdfBytes", "build_xdf",
           "marker_stream", "regular_times", "varlen"]
