"""Writing XDF 1.0 files (Extensible Data Format, the Lab Streaming Layer's recording format).

Layout (the XDF 1.0 specification, sccn/xdf; the facts pyxdf's reader relies on): the magic
``XDF:``, then chunks::

    chunk   = [NumLengthBytes: uint8 1|4|8] [Length: uint8|uint32|uint64] [Tag: uint16] [Content]

``Length`` counts the tag and the content; all numbers are little-endian. Tags and contents:

===  ============  =================================================================================
tag  chunk         content
===  ============  =================================================================================
1    FileHeader    XML ``<info><version>1.0</version>...</info>``
2    StreamHeader  [StreamID: uint32] XML: the stream's LSL info (name, type, channel_count,
                   nominal_srate, channel_format, source_id, desc, ...)
3    Samples       [StreamID: uint32] [NumSampleBytes][NumSamples] then per sample:
                   [TimeStampBytes: 0 | 8] ([TimeStamp: double, s]) [values]; numeric values as
                   ``channel_count`` little-endian numbers of the stream's format, a string value
                   per channel as [NumLengthBytes][Length][UTF-8 bytes]
4    ClockOffset   [StreamID: uint32] [CollectionTime: double, s] [OffsetValue: double, s]
5    Boundary      16 fixed bytes (a resynchronisation mark for readers of damaged files)
6    StreamFooter  [StreamID: uint32] XML ``<info><first_timestamp>…<last_timestamp>…
                   <sample_count>…<clock_offsets><offset><time>…</time><value>…</value>…``
===  ============  =================================================================================

A ClockOffset is what LabRecorder writes: ``OffsetValue = inlet.time_correction()`` (the value to
add to the stream's stamps to bring them to the recorder's clock) and ``CollectionTime = now −
offset`` (the measurement instant in the *stream's* clock), so a reader (pyxdf ``load_xdf(...,
synchronize_clocks=True)``) fits ``offset(t)`` over the stamps and adds it. Every time stamp here
is written explicitly (TimeStampBytes = 8). This module imports nothing of the package.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import BinaryIO
from xml.sax.saxutils import escape

import numpy as np

MAGIC = b"XDF:"
TAG_FILE_HEADER, TAG_STREAM_HEADER, TAG_SAMPLES, TAG_CLOCK_OFFSET, TAG_BOUNDARY, TAG_FOOTER = (
    1, 2, 3, 4, 5, 6)
#: The Boundary chunk's fixed content (the specification's UUID).
BOUNDARY_UUID = bytes([0x43, 0xA5, 0x46, 0xDC, 0xCB, 0xF5, 0x41, 0x0F,
                       0xB3, 0x0E, 0xD5, 0x46, 0x73, 0x83, 0xCB, 0xE4])
#: Numeric LSL channel formats → little-endian numpy dtypes.
NUMERIC_FORMATS = {"float32": "<f4", "double64": "<f8", "int8": "<i1", "int16": "<i2",
                   "int32": "<i4", "int64": "<i8"}


def varlen(n: int) -> bytes:
    """A variable-length integer: [NumBytes 1|4|8][n as uint8|uint32|uint64]."""
    if n < 0:
        raise ValueError(f"negative length {n}")
    if n <= 0xFF:
        return b"\x01" + struct.pack("<B", n)
    if n <= 0xFFFFFFFF:
        return b"\x04" + struct.pack("<I", n)
    return b"\x08" + struct.pack("<Q", n)


def chunk(tag: int, content: bytes) -> bytes:
    """One chunk: [NumLengthBytes][Length = 2 + len(content)][Tag][content]."""
    return varlen(2 + len(content)) + struct.pack("<H", tag) + content


def file_header_xml(extra: dict[str, str] | None = None) -> str:
    """The FileHeader's XML (version 1.0 and optional extra fields)."""
    fields = "".join(f"<{k}>{escape(str(v))}</{k}>" for k, v in (extra or {}).items())
    return f'<?xml version="1.0"?><info><version>1.0</version>{fields}</info>'


def samples_content(stream_id: int, channel_format: str, stamps: Sequence[float],
                    values) -> bytes:
    """The content of a Samples chunk (without the chunk header)."""
    n = len(stamps)
    parts = [struct.pack("<I", stream_id), varlen(n)]
    ts = [b"\x08" + struct.pack("<d", float(t)) for t in stamps]
    if channel_format == "string":
        for t, sample in zip(ts, values, strict=True):
            parts.append(t)
            for v in sample:
                raw = str(v).encode("utf-8")
                parts.append(varlen(len(raw)) + raw)
    else:
        data = np.asarray(values, dtype=NUMERIC_FORMATS[channel_format])
        if data.ndim != 2 or data.shape[0] != n:
            raise ValueError(f"samples of shape {data.shape} for {n} stamps")
        for t, row in zip(ts, data, strict=True):
            parts.append(t)
            parts.append(row.tobytes())
    return b"".join(parts)


def footer_xml(first_s: float, last_s: float, count: int,
               offsets: Sequence[tuple[float, float]]) -> str:
    """The StreamFooter's XML: first/last time stamp, sample count, the clock offsets."""
    offs = "".join(f"<offset><time>{t!r}</time><value>{v!r}</value></offset>"
                   for t, v in offsets)
    return (f'<?xml version="1.0"?><info><writer>cowlift record-lsl</writer>'
            f"<first_timestamp>{first_s!r}</first_timestamp>"
            f"<last_timestamp>{last_s!r}</last_timestamp><sample_count>{count}</sample_count>"
            f"<clock_offsets>{offs}</clock_offsets></info>")


class XdfWriter:
    """Writes XDF chunks to an open binary file (the caller owns the file and its atomicity)."""

    def __init__(self, handle: BinaryIO, header: dict[str, str] | None = None):
        self._f = handle
        self._f.write(MAGIC)
        self._f.write(chunk(TAG_FILE_HEADER, file_header_xml(header).encode("utf-8")))

    def stream_header(self, stream_id: int, info_xml: str) -> None:
        """A StreamHeader chunk with the stream's LSL info XML."""
        self._f.write(chunk(TAG_STREAM_HEADER,
                            struct.pack("<I", stream_id) + info_xml.encode("utf-8")))

    def samples(self, stream_id: int, channel_format: str, stamps: Sequence[float],
                values) -> None:
        """A Samples chunk (nothing for no samples)."""
        if len(stamps):
            self._f.write(chunk(TAG_SAMPLES,
                                samples_content(stream_id, channel_format, stamps, values)))

    def clock_offset(self, stream_id: int, collection_time_s: float, offset_s: float) -> None:
        """A ClockOffset chunk (CollectionTime in the stream's clock, see the module doc)."""
        self._f.write(chunk(TAG_CLOCK_OFFSET, struct.pack("<Idd", stream_id, collection_time_s,
                                                          offset_s)))

    def boundary(self) -> None:
        """A Boundary chunk."""
        self._f.write(chunk(TAG_BOUNDARY, BOUNDARY_UUID))

    def stream_footer(self, stream_id: int, xml: str) -> None:
        """A StreamFooter chunk."""
        self._f.write(chunk(TAG_FOOTER, struct.pack("<I", stream_id) + xml.encode("utf-8")))

    def flush(self) -> None:
        """Flush the file's buffer."""
        self._f.flush()
