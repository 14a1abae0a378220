"""A recording's data section scanned record by record (``Linear``): for a file without summary (cut
off by a crash or a full disk) or one whose summary does not hold.

Every record is checked before its length is used (``framing``); where the framing breaks the scan
resumes at the first whole chunk after the last record that checked, so that a damaged length field
costs the records it covers up to that chunk, said in ``Scan.repairs`` (or ``Scan.lost`` for a chunk).
"""
from __future__ import annotations

import os
import struct
from typing import Iterator

import numpy as np
from mcap.opcode import Opcode

from .cdr import MESSAGE_HEAD
from .chunks import ChunkData, LostChunk
from .framing import (HEAD, KNOWN_OPCODES, PARSE_ERRORS, ChunkRecord, chunk_at, message_index,
                      next_chunk, parse_exact)
from .mcapfile import MAGIC
from .summary import has_footer

__all__ = ["Linear", "messages_in", "reason_of"]

_LOOSE_BLOCK = 1 << 20                          # messages outside chunks are decoded per MiB
#: The record kinds a data section holds (the index kinds belong in the summary).
_DATA_OPCODES = frozenset({Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                           Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT, Opcode.METADATA, Opcode.DATA_END,
                           Opcode.FOOTER})
#: Bytes beyond a chunk's message indexes that a gap in the framing may hold before it counts as a
#: lost chunk (metadata records: ours are a few kB).
_GAP_SLACK = 4 * 1024
_SMALL_RECORD = 1 << 20                         # a schema, channel or metadata record is read whole
                                                # up to this many bytes (ours are a few kB)
_GAP_SEARCH = 1 << 20                           # bytes of a broken stretch searched for them


def _small_record_at(fd: int, pos: int, size: int, exact: bool = False):
    """(record, end) of a schema, channel or metadata record at ``pos`` whose fields parse and are
    followed by a record start (``exact``: and its length field agrees); None when there is none."""
    head = os.pread(fd, HEAD.size, pos)
    if len(head) < HEAD.size or head[0] not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
        return None
    length = HEAD.unpack(head)[1]
    if exact and length > min(size - pos - HEAD.size, _SMALL_RECORD):
        return None
    body = os.pread(fd, length if exact else min(size - pos - HEAD.size, _SMALL_RECORD), pos + HEAD.size)
    try:
        record, used = parse_exact(head[0], body)
    except PARSE_ERRORS:
        return None
    end = pos + HEAD.size + used
    if (exact and used != length) or not (end == size or _record_starts(fd, end, size)):
        return None
    return record, end


def _small_record_of(body: bytes):
    """The metadata, channel or schema record whose fields use exactly ``body`` (a record whose
    opcode byte is damaged); None when none does."""
    for opcode in (Opcode.METADATA, Opcode.CHANNEL, Opcode.SCHEMA):
        try:
            record, used = parse_exact(opcode, body)
        except PARSE_ERRORS:
            continue
        if used == len(body):
            return record
    return None


def _record_starts(fd: int, pos: int, size: int) -> bool:
    """Does a record (a known opcode, a length within the file) or the closing magic start at ``pos``?"""
    if pos + len(MAGIC) == size:
        return os.pread(fd, len(MAGIC), pos) == MAGIC
    head = os.pread(fd, HEAD.size, pos)
    if len(head) < HEAD.size:
        return False
    opcode, length = HEAD.unpack(head)
    return opcode in KNOWN_OPCODES and length <= size - pos - HEAD.size


def _frames(head: bytes, length: int) -> bool:
    """Does a Chunk record's head (its first bytes) give the record length ``length`` from its inner
    fields too (compression name, records length)?"""
    at = HEAD.size + 28
    if len(head) < at + 4:
        return False
    (n,) = struct.unpack_from("<I", head, at)
    if n > 4 or len(head) < at + 4 + n + 8:
        return False
    (inner,) = struct.unpack_from("<Q", head, at + 4 + n)
    return 28 + 4 + n + 8 + inner == length


def messages_in(entries: dict[int, np.ndarray] | None) -> int | None:
    """Messages a chunk's message indexes list (None: none could be read)."""
    return None if not entries else sum(len(e) for e in entries.values())


def reason_of(exc) -> str:
    """Why a chunk was lost, in words (an exception's message, or the text given)."""
    return exc if isinstance(exc, str) else (str(exc) or type(exc).__name__)


class Linear:
    """A scan of the data section record by record (no usable summary): chunks as they come, their
    message indexes collected after them, messages outside chunks gathered per MiB.

    Every record is checked before its length is used: a chunk by ``framing.chunk_at``, a message
    index by its inner length, a small record by parsing exactly its length. ``anchor`` is the end of
    the last record that checked; where the framing breaks, the scan resumes at the first whole chunk
    after it (``framing.next_chunk``): a damaged length field costs the records it covers up to that
    chunk, which are said in ``Scan.repairs`` (or ``Scan.lost`` for a chunk)."""

    def __init__(self, scan: Scan, fd: int, size: int, lo: int, hi: int, held):
        self.scan, self.fd, self.size, self.lo, self.hi, self.held = scan, fd, size, lo, hi, held
        self.pending: list = []         # [ChunkRecord, its message index entries]
        self.loose = bytearray()
        self.loose_times: list[int] = []
        self.kept: dict[int, ChunkData] = {}      # held channel -> last chunk before lo
        self.anchor = len(MAGIC)
        #: the last chunk read: (its end offset, its last log time, bytes its message indexes take)
        self.last = (len(MAGIC), -1, 0)

    def chunks(self) -> Iterator[ChunkData]:
        scan, fd, size = self.scan, self.fd, self.size
        scan.complete = has_footer(fd, size)
        pos = len(MAGIC)
        while pos + HEAD.size <= size:
            opcode, length = HEAD.unpack(os.pread(fd, HEAD.size, pos))
            if opcode not in _DATA_OPCODES or length > size - pos - HEAD.size:
                yield from self._flush()
                pos = yield from self._broken(pos, length)
            elif opcode == Opcode.CHUNK:
                yield from self._flush()
                pos = yield from self._chunk(pos, length)
            elif opcode == Opcode.MESSAGE_INDEX:
                pos = yield from self._message_index(pos, length)
            elif opcode == Opcode.MESSAGE:              # outside chunks (other writers)
                yield from self._finish() or ()
                body = os.pread(fd, length, pos + HEAD.size)
                if len(body) < MESSAGE_HEAD:
                    pos = yield from self._resync(pos)
                    continue
                (log,) = struct.unpack_from("<Q", body, 6)
                if log <= self.hi:                      # earlier ones: held topics need them
                    self.loose += struct.pack("<BQ", opcode, length) + body
                    self.loose_times.append(log)
                if len(self.loose) >= _LOOSE_BLOCK:
                    yield from self._flush_loose()
                pos = self.anchor = pos + HEAD.size + length
            else:
                yield from self._flush()
                if opcode in (Opcode.DATA_END, Opcode.FOOTER) and self._ends_data(pos, opcode, length):
                    break                               # the data section ends here
                end = None if opcode in (Opcode.DATA_END, Opcode.FOOTER) else self._small(pos, opcode, length)
                pos = (yield from self._broken(pos, length)) if end is None else end
        yield from self._flush()            # (indexes cut at a torn tail do not check: framed)

    def _ends_data(self, pos: int, opcode: int, length: int) -> bool:
        """Is the data end (or footer) at ``pos`` truly one: its length, and what follows it?"""
        end = pos + HEAD.size + length
        if opcode == Opcode.FOOTER:
            return length == 20 and end + len(MAGIC) == self.size
        return length == 4                      # (what follows, the summary, may be damaged)

    def _broken(self, pos: int, length: int):
        """A record at ``pos`` that does not check: a chunk with a damaged opcode if its CRC confirms
        it; skipped when its length, or the length its fields parse to as a small record, leads to a
        record that starts well; else ``_resync``."""
        if pos == self.anchor:
            chunk = chunk_at(self.fd, pos, self.size, any_opcode=True)
            if chunk is not None and chunk.data is not None:
                self.scan.repairs.append(f"the chunk at byte {pos} has a damaged head; its CRC "
                                         "confirms its records")
                return self._pend(chunk)
        end = pos + HEAD.size + length
        if length <= self.size - pos - HEAD.size and _record_starts(self.fd, end, self.size):
            record = _small_record_of(os.pread(self.fd, min(length, _SMALL_RECORD), pos + HEAD.size))
            if record is not None:
                self.scan._take(record)
                self.scan.repairs.append(f"the {type(record).__name__.lower()} record at byte {pos} "
                                         "has a damaged opcode; its fields parse")
            else:
                self.scan.repairs.append(f"a damaged record at byte {pos} was skipped")
            self.anchor = end
            return end
        got = _small_record_at(self.fd, pos, self.size)
        if got is not None:
            record, end = got
            self.scan.repairs.append(f"the record at byte {pos} has a damaged head; its fields parse")
            if record is not None:
                self.scan._take(record)
            self.anchor = end
            return end
        return (yield from self._resync(pos))

    def _small(self, pos: int, opcode: int, length: int) -> int | None:
        """A small record (schema, channel, metadata, ...) parsed and taken; the position after it,
        or None when it does not parse (its framing is then unknown)."""
        body = os.pread(self.fd, min(length, _SMALL_RECORD), pos + HEAD.size)
        try:
            record, used = parse_exact(opcode, body, length)
        except PARSE_ERRORS:
            return None
        end = pos + HEAD.size + length
        if used != length and (_record_starts(self.fd, pos + HEAD.size + used, self.size)
                               or not _record_starts(self.fd, end, self.size)):
            end = pos + HEAD.size + used                # the length field is damaged: the parse knows
            self.scan.repairs.append(f"the {Opcode(opcode).name.lower()} record at byte {pos} has a "
                                     "damaged length field")
        elif used != length:
            self.scan.repairs.append(f"the {Opcode(opcode).name.lower()} record at byte {pos} holds "
                                     f"{length - used} bytes its fields do not use (damaged?)")
        if record is not None:
            self.scan._take(record)                     # bad QoS text: a clear error
        self.anchor = end
        return end

    def _message_index(self, pos: int, length: int):
        """A message index record of the pending chunk; the position after it."""
        if length <= (self.pending[0].length if self.pending else 1 << 16):
            try:
                channel, entries = message_index(os.pread(self.fd, length, pos + HEAD.size))
            except PARSE_ERRORS:
                pass
            else:
                if self.pending:
                    self.pending[1][channel] = entries
                self.anchor = pos + HEAD.size + length
                return self.anchor
        if self.pending:
            self.pending[1] = {}                        # its indexes are incomplete: frame the chunk
        return (yield from self._resync(pos))

    def _chunk(self, pos: int, length: int):
        """The chunk record at ``pos``: pending until its message indexes are read; the position
        after it. A chunk outside the window is skipped unread when its head frames it."""
        head = os.pread(self.fd, HEAD.size + 64, pos)
        start, stop = struct.unpack_from("<QQ", head, HEAD.size)
        if ((stop < self.lo and self.held is None) or start > self.hi) and _frames(head, length):
            self.anchor = pos + HEAD.size + length
            return self.anchor
        chunk = chunk_at(self.fd, pos, self.size)
        if chunk is None:
            return (yield from self._resync(pos))
        if chunk.length != HEAD.size + length:
            self.scan.repairs.append(f"the chunk at byte {pos} has a damaged length field; its CRC "
                                     "confirms its records")
        return self._pend(chunk)

    def _pend(self, chunk: ChunkRecord) -> int:
        """``chunk`` waits for its message indexes; the position after it."""
        self.pending[:] = [chunk, {}]
        self.anchor = chunk.offset + chunk.length
        return self.anchor

    def _resync(self, pos: int):
        """The framing broke at ``pos``: resume after the last record that checked (``anchor``),
        with the chunk there if its CRC confirms it (a damaged opcode), else at the next chunk; the
        position to go on from. What lay between is said in ``repairs``, or in ``lost`` when it held
        a chunk: one whose head starts there, or more bytes than the last chunk's message indexes
        and a little metadata fill (``_GAP_SLACK``)."""
        yield from self._flush()
        start = self.anchor
        chunk = chunk_at(self.fd, start, self.size, any_opcode=True)
        if chunk is not None and chunk.data is not None:
            self.scan.repairs.append(f"the chunk at byte {start} has a damaged head; its CRC "
                                     "confirms its records")
            return self._pend(chunk)
        found = next_chunk(self.fd, start, self.size)
        stop = self.size if found is None else found.offset
        explained = self._recover_small(start, stop)
        head = os.pread(self.fd, 1, start)
        before, end_time, room = self.last
        after = -1 if found is None else found.start
        if stop - start - explained > max(room - (start - before), 0) + _GAP_SLACK:
            self.scan.lost.append(LostChunk(start, end_time, after, None,
                                            f"bytes {start}..{stop} do not frame as records: a chunk "
                                            "between the neighbouring ones is damaged"))
        elif stop > start:
            kind = Opcode(head[0]).name.lower() if head and head[0] in KNOWN_OPCODES else "unknown"
            self.scan.repairs.append(
                f"bytes {start}..{stop} do not frame as records (at byte {pos}; the first a {kind} "
                f"record): " + ("resumed at the chunk there" if found else "the rest was skipped"))
        self.anchor = stop
        return stop

    def _recover_small(self, start: int, stop: int) -> int:
        """Schema, channel and metadata records that frame whole inside ``[start, stop)`` (where the
        framing broke), taken; the bytes they hold."""
        raw = np.frombuffer(os.pread(self.fd, min(stop - start, _GAP_SEARCH), start), dtype=np.uint8)
        candidates = np.flatnonzero(np.isin(raw, (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA)))
        held, free = 0, 0
        for c in candidates.tolist():
            if c < free:
                continue
            got = _small_record_at(self.fd, start + c, stop, exact=True)
            if got is not None:
                record, end = got
                self.scan._take(record)
                held += end - start - c
                free = end - start
        if held:
            self.scan.repairs.append(f"{held} bytes of schema, channel or metadata records recovered "
                                     f"between bytes {start} and {stop}")
        return held

    def _flush(self):
        for out in (self._finish(), self._flush_loose()):
            yield from out or ()

    def _finish(self):
        """The pending chunk (its message indexes are all read): as ChunkData or lost."""
        if not self.pending:
            return None
        chunk, entries = self.pending
        self.pending = []
        scan = self.scan
        located = None
        error = chunk.error
        if error is None:
            try:
                located = scan._located(chunk, entries or None)
            except PARSE_ERRORS as exc:
                error = exc
        messages = messages_in(entries) if located is None else sum(len(o) for o in located.values())
        channels = len(entries or ()) if located is None else len(located)
        self.last = (chunk.offset + chunk.length, chunk.end, (messages or 0) * 16 + channels * 15)
        if located is None:
            scan.lost.append(LostChunk(chunk.offset, chunk.start, chunk.end, messages_in(entries),
                                       reason_of(error)))
            return None
        data = ChunkData(chunk.data, chunk.start, chunk.end, chunk.offset, located)
        if chunk.end < self.lo:
            if self.held is not None:
                for c in located:
                    if self.held(scan.channels[c]):
                        self.kept[c] = data
            return None
        if chunk.start > self.hi:
            return None
        out = [ChunkData(k.data, k.start_time, k.end_time, k.file_offset, k.messages, True)
               for k in {id(k): k for k in self.kept.values()}.values()]
        self.kept.clear()
        out.append(data)
        return out

    def _flush_loose(self):
        if not self.loose:
            return None
        data = bytes(self.loose)
        times = self.loose_times[:]
        self.loose.clear()
        self.loose_times.clear()
        try:
            located = self.scan._located(ChunkRecord(-1, 0, 0, 0, data), None)
        except PARSE_ERRORS as exc:
            self.scan.lost.append(LostChunk(-1, min(times), max(times), len(times), reason_of(exc)))
            return None
        return [ChunkData(data, min(times), max(times), -1, located)]
