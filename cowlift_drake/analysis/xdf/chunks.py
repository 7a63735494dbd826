"""The chunk layout of an XDF file, read without decoding a sample: was the recording closed, or
was it cut (a crash, a full disk, a pulled cable)?

An XDF 1.0 file (sccn/xdf wiki, "Specifications") is the magic ``XDF:`` then chunks
``[NumLengthBytes: 1|4|8] [Length] [Tag: uint16] [Content]`` (little-endian; ``Length`` counts
the tag and the content); tags 2 StreamHeader, 3 Samples, 4 ClockOffset and 6 StreamFooter start
their content with the ``uint32`` stream id. A recorder writes a StreamFooter for every stream
when it closes the file (LabRecorder, ``cowlift record-lsl``). A file is **cut** when

- a stream whose StreamHeader was written has no StreamFooter (the recorder never closed the
  file: a file cut between two chunks looks complete chunk by chunk), or
- its last chunk ends past the end of the file (cut in the middle of a chunk), or a chunk's
  length field is not one of 1, 4, 8 bytes or too short for its tag, or the first chunk is not
  the (only) FileHeader (damaged from there on).

pyxdf reads such a file without raising: it logs "likely XDF file corruption" for a Samples chunk
it cannot read and returns what came before (a file cut after its last marker: not even a log
line). :func:`read_layout` finds the cut from the bytes themselves; :class:`PrefixReader` gives a
reader the complete chunks only (``--allow-truncated``). ``.xdfz``/``.xdf.gz`` are read through
gzip, as pyxdf does.
"""

from __future__ import annotations

import gzip
import io
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO
from xml.etree.ElementTree import ParseError, fromstring

from cowlift_drake.errors import AnalysisError

MAGIC = b"XDF:"
TAG_NAMES = {1: "FileHeader", 2: "StreamHeader", 3: "Samples", 4: "ClockOffset", 5: "Boundary",
             6: "StreamFooter"}
#: Tags whose content starts with a stream id.
_WITH_STREAM_ID = (2, 3, 4, 6)
#: The smallest ``Length`` (tag + content) a chunk of each tag can have.
_MIN_LENGTH = {2: 6, 3: 7, 4: 22, 6: 6}


@dataclass(frozen=True)
class XdfLayout:
    """What :func:`read_layout` found: the streams declared and closed, where the complete
    chunks end, and what is wrong with the rest (``damage``; empty when every chunk is whole)."""

    path: Path
    size: int
    complete_end: int
    streams: dict[int, str]
    footers: frozenset[int]
    damage: str = ""

    @property
    def unclosed(self) -> list[str]:
        """The names of the streams with a StreamHeader but no StreamFooter."""
        return [name for sid, name in self.streams.items() if sid not in self.footers]

    @property
    def cut(self) -> str:
        """Why the file is cut (one line, without the file name), or ``''`` if it is closed."""
        reasons = []
        if self.unclosed:
            names = ", ".join(repr(n) for n in self.unclosed)
            reasons.append(f"no StreamFooter for stream{'s' if len(self.unclosed) > 1 else ''} "
                           f"{names} (expected one per stream when the recorder closes the file)")
        if self.damage:
            reasons.append(self.damage)
        if not reasons:
            return ""
        return (f"the file was cut before its end: {'; '.join(reasons)}; its complete chunks "
                f"end at byte {self.complete_end} of {self.size}")


def open_binary(path: Path) -> BinaryIO:
    """The file's bytes (decompressed for ``.xdfz`` and ``.xdf.gz``, as pyxdf reads them)."""
    if path.suffix == ".xdfz" or path.suffixes[-2:] == [".xdf", ".gz"]:
        return gzip.open(path, "rb")
    return open(path, "rb")


def _size(f: BinaryIO, path: Path) -> int:
    if isinstance(f, gzip.GzipFile):
        n = 0
        while block := f.read(1 << 20):
            n += len(block)
        f.seek(0)
        return n
    return path.stat().st_size


def _stream_name(sid: int, xml: bytes) -> str:
    try:
        name = fromstring(xml.decode("utf-8", "replace")).findtext("name")
    except ParseError:
        name = None
    return name or f"stream {sid}"


def read_layout(path: Path | str) -> XdfLayout:
    """Walk the chunks of an XDF file by their length fields (module docstring).

    Raises:
        AnalysisError: the file does not start with the magic ``XDF:`` (not an XDF file).
    """
    path = Path(path)
    streams: dict[int, str] = {}
    footers: set[int] = set()
    with open_binary(path) as f:
        size = _size(f, path)
        if f.read(4) != MAGIC:
            raise AnalysisError(f"{path}: not an XDF file (it does not start with 'XDF:')")
        pos, damage = 4, ""
        while pos < size:
            width = f.read(1)[0]
            if width not in (1, 4, 8):
                damage = (f"the chunk at byte {pos} has a length field of {width} bytes "
                          "(expected 1, 4 or 8): damaged from there on")
                break
            if pos + 1 + width > size:
                damage = f"the file ends inside the length field of the chunk at byte {pos}"
                break
            length = int.from_bytes(f.read(width), "little")
            content = pos + 1 + width
            end = content + length
            if end > size:
                tag = (struct.unpack("<H", f.read(2))[0] if content + 2 <= size else None)
                what = TAG_NAMES.get(tag, "chunk") if tag is not None else "chunk"
                sid = f.read(4) if tag in _WITH_STREAM_ID and content + 6 <= size else b""
                if len(sid) == 4:
                    sid_value = struct.unpack("<I", sid)[0]
                    what += f" of stream {streams.get(sid_value, sid_value)!r}"
                damage = (f"its last chunk ({what}, from byte {pos}) should end at byte {end} "
                          f"but the file ends at byte {size}: cut in the middle of it")
                break
            tag = struct.unpack("<H", f.read(2))[0] if length >= 2 else None
            if tag is None or length < _MIN_LENGTH.get(tag, 2):
                damage = (f"the {TAG_NAMES.get(tag, 'chunk')} chunk at byte {pos} is {length} "
                          "bytes long, too short for its content: damaged from there on")
                break
            if (tag == 1) != (pos == 4):
                damage = (f"the chunk at byte {pos} is a {TAG_NAMES.get(tag, 'chunk')}: "
                          "expected the FileHeader first, once")
                break
            if tag in _WITH_STREAM_ID:
                sid = struct.unpack("<I", f.read(4))[0]
                if tag == 2:
                    streams[sid] = _stream_name(sid, f.read(length - 6))
                elif tag == 6:
                    footers.add(sid)
            f.seek(end)
            pos = end
        if pos == 4 and not damage:
            damage = "no FileHeader chunk after the magic 'XDF:'"
    return XdfLayout(path, size, pos, streams, frozenset(footers), damage)


class PrefixReader(io.RawIOBase):
    """The first ``end`` bytes of a binary file, as a seekable raw stream (closes the file with
    itself)."""

    def __init__(self, f: BinaryIO, end: int):
        self._f, self._end = f, end
        self._f.seek(0)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._f.tell()

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._f.tell(), io.SEEK_END: self._end}[whence]
        return self._f.seek(max(0, min(self._end, base + offset)))

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        n = max(0, min(len(view), self._end - self._f.tell()))
        data = self._f.read(n)
        view[:len(data)] = data
        return len(data)

    def close(self) -> None:
        if not self.closed:
            self._f.close()
        super().close()


def complete_chunks(layout: XdfLayout) -> io.BufferedReader:
    """A reader of the file's complete chunks only (everything before ``complete_end``)."""
    return io.BufferedReader(PrefixReader(open_binary(layout.path), layout.complete_end))


__all__ = ["MAGIC", "PrefixReader", "XdfLayout", "complete_chunks", "open_binary",
           "read_layout"]
