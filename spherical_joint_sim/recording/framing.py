"""MCAP records framed and checked by hand: nothing an index or a length field says is taken on trust.

The reader (``reader.Scan``) works with these pieces:

- ``records`` frames the records of a byte range (opcode, body start, body end);
- ``chunk_at`` reads one Chunk record and checks it whole: its inner lengths agree with its outer
  one (or, when only the outer length is damaged, the inner ones frame it and its CRC confirms them),
  compression, size, CRC;
- ``index_offsets`` checks a chunk's message indexes against the chunk's own records: every entry
  points at a Message record of its channel with its log time, and those records with any others
  between them (schemas, channels) tile the chunk exactly, so no message is left out or read twice;
  else ``walk`` frames the chunk record by record;
- ``next_chunk`` finds the next Chunk record whose CRC (or framing) holds after a place where the
  framing broke, so that a damaged length field costs what it covers and not the rest of the file.
"""
from __future__ import annotations

import functools
import os
import struct
import zlib
from io import BytesIO
from typing import Iterator

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, MetadataIndex, Schema, Statistics

__all__ = ["HEAD", "PARSE_ERRORS", "KNOWN_OPCODES", "parse", "records", "message_index",
           "ChunkRecord", "chunk_at", "index_offsets", "walk", "next_chunk"]

HEAD = struct.Struct("<BQ")                     # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQI")            # start, end, uncompressed size, uncompressed crc
PARSE_ERRORS = (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError, IndexError,
                KeyError, OverflowError, TypeError)
#: The record kinds of MCAP v0 (0x01 header .. 0x0F data end).
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
_MIN_CHUNK = _CHUNK_HEAD.size + 4 + 8           # a Chunk body: times, size, crc, compression, records
_SEARCH_BLOCK = 1 << 20                         # bytes searched at a time for the next chunk


def parse(opcode: int, body: bytes):
    """The mcap record object of a small record (None for kinds the reader does not parse)."""
    cls = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
           Opcode.STATISTICS: Statistics, Opcode.CHUNK_INDEX: ChunkIndex,
           Opcode.METADATA_INDEX: MetadataIndex}.get(opcode)
    return None if cls is None else cls.read(ReadDataStream(BytesIO(body)))


def parse_exact(opcode: int, body: bytes, length: int | None = None):
    """(the record object or None, the bytes its fields use) of a small record's body: a parse that
    uses fewer bytes than the record's length field gives tells a damaged length. Kinds the reader
    does not parse use their whole ``length``."""
    from mcap.records import Header
    cls = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
           Opcode.STATISTICS: Statistics, Opcode.HEADER: Header}.get(opcode)
    if cls is None:
        return None, len(body) if length is None else length
    stream = ReadDataStream(BytesIO(body))
    record = cls.read(stream)
    return (None if opcode == Opcode.HEADER else record), stream.count


def records(buf, pos: int = 0, end: int | None = None) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of the records that frame ``buf[pos:end]`` exactly."""
    end = len(buf) if end is None else end
    while pos < end:
        if pos + HEAD.size > end:
            raise ValueError("a record head overruns its section")
        opcode, length = HEAD.unpack_from(buf, pos)
        body = pos + HEAD.size
        pos = body + length
        if pos > end:
            raise ValueError("record overruns its section")
        yield opcode, body, pos


def message_index(body) -> tuple[int, np.ndarray]:
    """(channel id, (n, 2) uint64 log time / offset) of a MessageIndex record body; ValueError
    unless its inner length is exactly what the record holds."""
    channel, length = struct.unpack_from("<HI", body, 0)
    if 6 + length != len(body) or length % 16:
        raise ValueError("bad message index")
    return channel, np.frombuffer(body, dtype="<u8", count=length // 8, offset=6).reshape(-1, 2)


class ChunkRecord:
    """A Chunk record read from a file: ``start``/``end`` log times, the uncompressed ``data`` (None
    with ``error`` when it is damaged), ``length`` of the whole record as framed."""

    __slots__ = ("offset", "length", "start", "end", "data", "error")

    def __init__(self, offset, length, start, end, data=None, error=None):
        self.offset, self.length, self.start, self.end = offset, length, start, end
        self.data, self.error = data, error


def chunk_at(fd: int, offset: int, size: int, outer: int | None = None,
             any_opcode: bool = False) -> ChunkRecord | None:
    """The Chunk record at ``offset`` of the file ``fd`` (``size`` bytes); None when no chunk record
    starts there. ``outer``: the record length to expect (a chunk index's). The record's length is
    the one its inner fields give; when the outer length field disagrees (damaged), the chunk is
    still taken if its CRC confirms the inner fields. ``any_opcode``: also when its opcode byte is
    not a chunk's (damaged), if its CRC confirms it."""
    head = os.pread(fd, HEAD.size + 64, offset)
    if len(head) < HEAD.size + _MIN_CHUNK or (head[0] != Opcode.CHUNK and not any_opcode):
        return None
    (length,) = struct.unpack_from("<Q", head, 1)
    start, end, raw_size, crc = _CHUNK_HEAD.unpack_from(head, HEAD.size)
    (n,) = struct.unpack_from("<I", head, HEAD.size + _CHUNK_HEAD.size)
    if n > 32:
        return None                             # compression names are short ('', lz4, zstd)
    if HEAD.size + _MIN_CHUNK + n > len(head):
        head = os.pread(fd, HEAD.size + _MIN_CHUNK + n, offset)
    first = HEAD.size + _CHUNK_HEAD.size + 4 + n
    if first + 8 > len(head):
        return None
    (inner,) = struct.unpack_from("<Q", head, first)
    body_length = _CHUNK_HEAD.size + 4 + n + 8 + inner
    if offset + HEAD.size + body_length > size or start > end:
        return None
    if n == 0 and raw_size != inner:
        return None                             # uncompressed: the two sizes are one
    if n and bytes(head[first - n:first]) not in (b"lz4", b"zstd"):
        return None
    outer_ok = (length == body_length and (outer is None or outer == HEAD.size + body_length)
                and head[0] == Opcode.CHUNK)
    body = os.pread(fd, body_length, offset + HEAD.size)
    record = ChunkRecord(offset, HEAD.size + body_length, start, end)
    try:
        compression = bytes(body[_CHUNK_HEAD.size + 4:_CHUNK_HEAD.size + 4 + n]).decode()
        data = memoryview(body)[first - HEAD.size + 8:]
        record.data = _uncompressed(data, compression, raw_size, crc)
        if not outer_ok and not crc:
            raise ValueError("chunk record's head is damaged and there is no CRC to check it by")
    except (*PARSE_ERRORS, ImportError) as exc:
        record.data, record.error = None, exc
        if not outer_ok:
            return None                         # not a chunk whose extent can be known
    return record


def _uncompressed(data, compression: str, size: int, crc: int):
    if compression == "zstd":
        import zstandard
        data = zstandard.decompress(bytes(data), size)
    elif compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(bytes(data))
    elif compression:
        raise ValueError(f"unknown chunk compression {compression!r}")
    if len(data) != size:
        raise ValueError("chunk records are not the size its header gives")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _lengths(raw: np.ndarray, data, offsets: np.ndarray) -> np.ndarray:
    """The uint64 record lengths at ``offsets`` (a strided view when they are evenly spaced)."""
    steps = np.diff(offsets)
    if len(steps) and steps[0] > 0 and np.all(steps == steps[0]):
        return np.ndarray((len(offsets),), dtype="<u8", buffer=data, offset=int(offsets[0]) + 1,
                          strides=(int(steps[0]),))
    return raw[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()


def _field(raw: np.ndarray, data, offsets: np.ndarray, at: int, dtype: str) -> np.ndarray:
    """One fixed field of the records at ``offsets`` (``at`` bytes into each)."""
    width = np.dtype(dtype).itemsize
    steps = np.diff(offsets)
    if len(steps) and steps[0] > 0 and np.all(steps == steps[0]):
        return np.ndarray((len(offsets),), dtype=dtype, buffer=data, offset=int(offsets[0]) + at,
                          strides=(int(steps[0]),))
    return raw[offsets[:, None] + np.arange(at, at + width)].copy().view(dtype).ravel()


def index_offsets(data, index: dict[int, np.ndarray], take=None) -> dict[int, np.ndarray] | None:
    """Message record offsets per channel (sorted) from a chunk's message indexes, or None when the
    indexes do not describe the chunk exactly (see the module docstring). ``take(opcode, body)`` is
    given the other records found between the messages (schemas and channels inside a chunk)."""
    try:
        return _index_offsets(data, index, take)
    except PARSE_ERRORS:
        return None


def _index_offsets(data, index, take):
    size = len(data)
    if not index:
        return None if size else {}
    raw = np.frombuffer(data, dtype=np.uint8)
    rows = _rows(raw, data, index)
    if rows is not None:
        return rows
    out, starts, ends = {}, [], []
    for channel, entries in index.items():
        if not len(entries):
            continue
        if int(entries[:, 1].max()) + 31 > size:
            return None
        order = np.argsort(entries[:, 1], kind="stable")
        offsets = entries[order, 1].astype(np.int64)
        if np.any(raw[offsets] != Opcode.MESSAGE):
            return None
        if np.any(_field(raw, data, offsets, 9, "<u2") != channel):
            return None
        lengths = _lengths(raw, data, offsets)
        if np.any(lengths > size):
            return None
        out[channel] = offsets
        starts.append(offsets.astype(np.uint64))
        ends.append(starts[-1] + np.uint64(9) + lengths)
    if not starts:
        return None if size else {}
    starts, ends = np.concatenate(starts), np.concatenate(ends)
    order = np.argsort(starts, kind="stable")
    starts, ends = starts[order], ends[order]
    if np.any(ends[:-1] > starts[1:]):
        return None                              # records overlap: an entry points inside one
    gaps = np.flatnonzero(ends[:-1] != starts[1:])
    spans = [(0, int(starts[0]))] + [(int(ends[g]), int(starts[g + 1])) for g in gaps] + \
        [(int(ends[-1]), size)]
    others = []
    for a, b in spans:                           # between messages only other records, framed
        for opcode, body, end in records(data, a, b):
            if opcode == Opcode.MESSAGE:
                return None                      # a message no index lists
            others.append((opcode, bytes(data[body:end])))
    if take is not None:
        for opcode, body in others:
            take(opcode, body)
    return out


def _rows(raw: np.ndarray, data, index: dict[int, np.ndarray]) -> dict[int, np.ndarray] | None:
    """``index_offsets`` of a chunk laid out in rows, as the recorder writes it: each channel's
    records one stride apart, of one length, the same count per channel, the first row's records
    tiling the first stride. The indexes only suggest (first offset, stride, count): the records at
    those offsets are checked (opcode, length, channel of every record: one compare of all rows with
    the first), so a damaged entry cannot mislead. None when the chunk is not laid out so (the
    general check then)."""
    size = len(data)
    counts = {len(e) for e in index.values()}
    if len(counts) != 1 or 0 in counts:
        return None
    (count,) = counts
    heads = {c: e[:2, 1].tolist() for c, e in index.items()}
    firsts = {c: h[0] for c, h in heads.items()}
    strides = {size // count if count == 1 else h[1] - h[0] for h in heads.values()}
    if len(strides) != 1:
        return None
    (stride,) = strides
    if stride <= 0 or stride * count != size:
        return None
    row = bytes(data[:stride])
    end = 0
    for channel, first in sorted(firsts.items(), key=lambda item: item[1]):
        if first != end or first + 11 > stride or row[first] != Opcode.MESSAGE or \
                int.from_bytes(row[first + 9:first + 11], "little") != channel:
            return None
        end += HEAD.size + int.from_bytes(row[first + 1:first + 9], "little")
    if end != stride:
        return None
    if count > 1:                                # every row's record heads as the first row's
        heads = raw.reshape(count, stride)[:, _head_columns(tuple(firsts.values()))]
        if np.any(heads != heads[0]):
            return None
    offsets = stride * np.arange(count, dtype=np.int64)
    return {channel: offsets + first for channel, first in firsts.items()}


@functools.lru_cache(maxsize=64)
def _head_columns(firsts: tuple[int, ...]) -> np.ndarray:
    """The byte columns of a row that hold its records' heads (opcode, length, channel)."""
    return np.concatenate([np.arange(f, f + 11) for f in firsts])


def walk(data, take=None) -> dict[int, np.ndarray]:
    """Message record offsets per channel by framing the chunk record by record; ``take(opcode,
    body)`` gets the other records. ValueError when the records do not frame the chunk."""
    found: dict[int, list[int]] = {}
    for opcode, body, end in records(data):
        if opcode == Opcode.MESSAGE:
            if end - body < 22:
                raise ValueError("a message record too short for its header")
            (channel,) = struct.unpack_from("<H", data, body)
            found.setdefault(channel, []).append(body - HEAD.size)
        elif take is not None:
            take(opcode, bytes(data[body:end]))
    return {c: np.array(v, dtype=np.int64) for c, v in found.items()}


def next_chunk(fd: int, pos: int, size: int) -> ChunkRecord | None:
    """The first Chunk record that starts at or after ``pos`` and is framed: its length fields agree
    (its records may still be damaged: ``error``), or its CRC confirms them."""
    while pos < size:
        block = os.pread(fd, min(_SEARCH_BLOCK + HEAD.size, size - pos), pos)
        raw = np.frombuffer(block, dtype=np.uint8)
        if len(raw) < HEAD.size:
            return None
        last = len(raw) - HEAD.size - _CHUNK_HEAD.size - 4
        candidates = np.flatnonzero(raw[:max(last, 0)] == Opcode.CHUNK)
        if candidates.size:                     # compression name lengths: 0, 3 or 4
            at = candidates[:, None] + HEAD.size + _CHUNK_HEAD.size + np.arange(4)
            names = raw[at].copy().view("<u4").ravel()
            for c in candidates[names <= 4].tolist():
                record = chunk_at(fd, pos + c, size)
                if record is not None:
                    return record
        if pos + len(block) >= size:
            return None
        pos += len(block) - HEAD.size - _CHUNK_HEAD.size - 4
    return None
