"""A recording's summary, parsed and checked against the file it describes (``parse_summary``).

A summary whose CRC holds gives true positions: its chunk and metadata indexes are followed (a chunk
that is damaged where its index points is lost, reported by the reader). One without CRC (other
writers may leave it 0) is first checked record by record against the file: every chunk index must
match the Chunk record it points to (opcode, length, message times; in order, message indexes after
their chunk), every metadata index its Metadata record, the statistics' counts must add up; else the
file is scanned (the reason goes into ``Scan.repairs``).
"""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass

from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, MetadataIndex, Schema, Statistics

from .cdr import MESSAGE_HEAD
from .framing import HEAD, PARSE_ERRORS, parse, records
from .mcapfile import MAGIC

__all__ = ["Summary", "summary_of", "has_footer"]

FOOTER = struct.Struct("<BQQQI")                # opcode, length, summary start, offsets start, crc
_MIN_MESSAGE = HEAD.size + MESSAGE_HEAD         # bytes of a Message record with an empty payload


@dataclass(frozen=True)
class Summary:
    """What a file's summary gives, checked against the file (``_parse_summary``)."""

    records: tuple                              # schemas, channels, statistics to take
    metadata: tuple                             # (name, dict) of each Metadata record, file order
    chunks: tuple | None                        # the chunk indexes in file order; None: scan
    repairs: tuple[str, ...]                    # what did not hold, and what the reader did


_SUMMARIES: dict[tuple, tuple[int, Summary | str]] = {}   # file identity -> (tail crc, parsed)
_SUMMARIES_KEPT = 2


def summary_of(fd: int, size: int) -> Summary | str:
    """``_parse_summary`` of the open file, from ``_SUMMARIES`` when the same file (device, inode,
    size, modification time, and the same bytes of summary and footer) was parsed lately: a long
    window read in time pieces parses it once."""
    st = os.fstat(fd)
    key = (st.st_dev, st.st_ino, size, st.st_mtime_ns)
    tail = _tail_crc(fd, size)
    got = _SUMMARIES.get(key)
    if got is None or got[0] != tail:
        while len(_SUMMARIES) >= _SUMMARIES_KEPT:
            _SUMMARIES.pop(next(iter(_SUMMARIES)))
        got = _SUMMARIES[key] = (tail, _parse_summary(fd, size))
    return got[1]


def _tail_crc(fd: int, size: int) -> int:
    """CRC of the summary and footer the footer points to (of the last 64 KiB without one)."""
    tail = os.pread(fd, FOOTER.size + len(MAGIC), max(size - len(MAGIC) - FOOTER.size, 0))
    start = FOOTER.unpack_from(tail)[2] if len(tail) == FOOTER.size + len(MAGIC) else size
    start = start if 0 < start < size else max(size - 65536, 0)
    return zlib.crc32(os.pread(fd, size - start, start))


def _parse_summary(fd: int, size: int) -> Summary | str:
    """The file's summary checked against the file, or why there is none to use (a string: ''
    when the file simply has no footer, i.e. it was cut off)."""
    if size < 2 * len(MAGIC) + FOOTER.size:
        return ""
    tail = os.pread(fd, FOOTER.size + len(MAGIC), size - len(MAGIC) - FOOTER.size)
    if tail[-len(MAGIC):] != MAGIC:
        return ""
    opcode, length, start, offsets_start, crc = FOOTER.unpack_from(tail)
    footer = size - len(MAGIC) - FOOTER.size
    if opcode != Opcode.FOOTER or length != 20 or not len(MAGIC) < start <= footer:
        return "the footer is damaged"
    summary = os.pread(fd, footer - start, start)
    if crc and zlib.crc32(tail[:FOOTER.size - 4], zlib.crc32(summary)) != crc:
        return "the summary's CRC does not match"
    end = (offsets_start if start <= offsets_start <= footer else footer) - start
    try:
        parsed = [parse(op, summary[a:b]) for op, a, b in records(summary, 0, end)]
    except PARSE_ERRORS:
        return "the summary's records do not frame"
    chunks = sorted((r for r in parsed if isinstance(r, ChunkIndex)), key=lambda c: c.chunk_start_offset)
    metadata_indexes = [r for r in parsed if isinstance(r, MetadataIndex)]
    kept = tuple(r for r in parsed if isinstance(r, (Schema, Channel, Statistics)))
    stats = next((r for r in reversed(parsed) if isinstance(r, Statistics)), None)
    if stats is None or (stats.message_count and not chunks):
        return Summary(kept, (), None, ())     # a summary that indexes nothing: scan (no damage)
    verified = bool(crc)            # a CRC-checked summary: its indexes give true positions
    problem = _check_statistics(stats, chunks, metadata_indexes, size)
    metadata, repairs = [], []
    if problem is None:
        problem = _read_metadata(fd, size, metadata_indexes, metadata, repairs, verified)
    if problem is None and not verified:
        problem = _check_chunk_indexes(fd, start, chunks)
    if problem is not None:                      # scan; a CRC-checked summary's channels still hold
        return Summary(kept if verified else (), (), None, (f"{problem}: the file was scanned",))
    return Summary(kept, tuple(metadata), tuple(chunks), tuple(repairs))


def _check_statistics(stats, chunks, metadata_indexes, size: int) -> str | None:
    """Why the statistics do not vouch for the indexes (None: they do)."""
    if stats.chunk_count != len(chunks):
        return f"the summary indexes {len(chunks)} chunks, its statistics count {stats.chunk_count}"
    if len(metadata_indexes) < stats.metadata_count:
        return (f"the summary indexes {len(metadata_indexes)} metadata records, its statistics count "
                f"{stats.metadata_count}")
    counts = stats.channel_message_counts
    if sum(counts.values()) != stats.message_count or stats.message_count * _MIN_MESSAGE > size:
        return "the statistics' message counts do not add up"
    return None


def _read_metadata(fd: int, size: int, indexes, out: list, repairs: list, verified: bool) -> str | None:
    """The Metadata records the indexes point to, into ``out`` in file order; why an index does not
    match its record (None: all match, or the summary's CRC vouches for the indexes). A record that
    does not parse where a checked index puts it is damaged: skipped and said in ``repairs``."""
    for index in sorted(indexes, key=lambda i: i.offset):
        data = os.pread(fd, index.length, index.offset) if 0 < index.offset < size else b""
        framed = (len(data) == index.length and len(data) >= HEAD.size
                  and data[0] == Opcode.METADATA and HEAD.unpack_from(data)[1] + HEAD.size == index.length)
        if not framed and not verified:
            return f"metadata index {index.name!r} does not point at its record"
        try:
            record = parse(Opcode.METADATA, data[HEAD.size:])
            if record.name != index.name:
                raise ValueError(f"it holds the record {record.name!r}")
        except PARSE_ERRORS as exc:
            if not verified:
                return f"metadata index {index.name!r} does not point at its record ({exc})"
            repairs.append(f"metadata record {index.name!r} at byte {index.offset} is damaged and was "
                           "skipped")
            continue
        if not framed:
            repairs.append(f"metadata record {index.name!r} at byte {index.offset} has a damaged head; "
                           "its contents parse")
        out.append((record.name, dict(record.metadata)))
    return None


def _check_chunk_indexes(fd: int, summary_start: int, chunks) -> str | None:
    """Why the chunk indexes do not match the chunks they point to (None: they all do)."""
    end = len(MAGIC)
    for c in chunks:
        if c.chunk_start_offset < end:
            return f"chunk indexes overlap at byte {c.chunk_start_offset}"
        head = os.pread(fd, HEAD.size + 16, c.chunk_start_offset)
        if len(head) < HEAD.size + 16:
            return f"the chunk index of byte {c.chunk_start_offset} points past the file"
        opcode, length = HEAD.unpack_from(head)
        times = struct.unpack_from("<QQ", head, HEAD.size)
        if (opcode != Opcode.CHUNK or length + HEAD.size != c.chunk_length
                or times != (c.message_start_time, c.message_end_time)):
            return f"the chunk index of byte {c.chunk_start_offset} does not match the record there"
        after = c.chunk_start_offset + c.chunk_length
        if any(not after <= o < after + c.message_index_length for o in c.message_index_offsets.values()):
            return f"the message index offsets of the chunk at byte {c.chunk_start_offset} lie elsewhere"
        end = after + c.message_index_length
        if end > summary_start:
            return f"the chunk at byte {c.chunk_start_offset} overruns the data section"
    return None


def has_footer(fd: int, size: int) -> bool:
    """Does the file end in a footer record and the magic (it was not cut off)?"""
    if size < 2 * len(MAGIC) + FOOTER.size:
        return False
    tail = os.pread(fd, FOOTER.size + len(MAGIC), size - len(MAGIC) - FOOTER.size)
    return tail[-len(MAGIC):] == MAGIC and tail[0] == Opcode.FOOTER
