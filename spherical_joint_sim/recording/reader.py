"""Reading an MCAP file chunk by chunk, in bounded memory, with or without its summary.

``Scan`` frames the records itself (``mcap``'s record classes parse the small ones: schemas,
channels, metadata, indexes), so that a chunk's message records are located from its message
indexes as numpy arrays instead of one Python object per message:

- a complete file is read through its summary: schemas, channels, statistics, then the chunks the
  chunk index lists (only those overlapping a time window, if one is asked for). A chunk that is
  damaged (CRC mismatch, bad compression, records that do not tile it) is skipped and reported in
  ``Scan.lost`` with the number of messages its message indexes list; the rest is read;
- a file without summary (cut off by a crash or a full disk) is scanned linearly and read up to
  the last complete chunk; a damaged chunk whose record framing is intact is skipped the same way.

``iter_messages`` and ``read_channels`` are the message-level faces; ``run.read_run`` decodes the
sample topics vectorised from the chunks.
"""
from __future__ import annotations

import functools
import os
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, Metadata, MetadataIndex, Schema, Statistics)

from ..interface import topics as T
from .cdr import MESSAGE_HEAD
from .mcapfile import MAGIC
from .qos import qos_from_yaml

__all__ = ["ChannelInfo", "RawMessage", "ChunkData", "LostChunk", "Scan", "iter_messages",
           "read_channels", "read_summary"]

_HEAD = struct.Struct("<BQ")                    # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQI")            # start, end, uncompressed size, uncompressed crc
_FOOTER = struct.Struct("<BQQQI")               # opcode, length, summary start, offsets start, crc
_LOOSE_BLOCK = 1 << 20                          # messages outside chunks are decoded per MiB
_PARSE_ERRORS = (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError, IndexError,
                 KeyError, OverflowError)



class NotMcapError(ValueError):
    """The file is no MCAP recording at all (not damaged: something else, e.g. a wrong path)."""

@dataclass(frozen=True)
class ChannelInfo:
    """A recorded topic: name as recorded, type, encodings, offered QoS and type hash."""

    id: int
    topic: str
    type: str
    message_encoding: str
    schema_encoding: str
    schema_data: bytes = field(repr=False)
    qos: tuple[T.QosSpec, ...]
    type_hash: str


@dataclass(frozen=True)
class RawMessage:
    channel: ChannelInfo
    log_time: int           # [ns]
    publish_time: int       # [ns]
    data: bytes             # CDR as recorded


@dataclass
class ChunkData:
    """The (uncompressed) records of one chunk, or of a run of messages outside chunks."""

    data: bytes | memoryview = field(repr=False)
    start_time: int                             # [ns] log times of its messages
    end_time: int
    file_offset: int                            # of the chunk record (-1: loose messages)
    #: message record offsets in ``data`` per channel id, in file order
    messages: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    #: read only for the last message of a held topic before the window
    before_window: bool = False


@dataclass(frozen=True)
class LostChunk:
    """A chunk that could not be read: where, when, how many messages, why."""

    file_offset: int
    start_time: int                             # [ns], from the chunk record or index
    end_time: int
    messages: int | None                        # from its message indexes (None: unknown)
    reason: str


def _parse(opcode: int, body: bytes):
    cls = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
           Opcode.STATISTICS: Statistics, Opcode.CHUNK_INDEX: ChunkIndex,
           Opcode.METADATA_INDEX: MetadataIndex}.get(opcode)
    return None if cls is None else cls.read(ReadDataStream(BytesIO(body)))


def _records(buf: bytes, pos: int = 0, end: int | None = None) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of the records framed in ``buf[pos:end]``."""
    end = len(buf) if end is None else end
    while pos < end:
        opcode, length = _HEAD.unpack_from(buf, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise ValueError("record overruns its section")
        yield opcode, body, pos


def _message_index(body: bytes) -> tuple[int, np.ndarray]:
    """(channel id, (n, 2) uint64 log time / offset) of a MessageIndex record body."""
    channel, length = struct.unpack_from("<HI", body, 0)
    if 6 + length > len(body) or length % 16:
        raise ValueError("bad message index")
    return channel, np.frombuffer(body, dtype="<u8", count=length // 8, offset=6).reshape(-1, 2)


def _chunk_records(body: bytes) -> tuple[int, int, bytes]:
    """(start time, end time, uncompressed records) of a Chunk record body, CRC checked."""
    start, end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    (n,) = struct.unpack_from("<I", body, 28)
    compression = bytes(body[32:32 + n]).decode()
    (length,) = struct.unpack_from("<Q", body, 32 + n)
    first = 40 + n
    if first + length > len(body):
        raise ValueError("chunk records overrun the chunk")
    data = body[first:first + length]
    if compression == "zstd":
        import zstandard
        data = zstandard.decompress(data, size)
    elif compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(data)
    elif compression:
        raise ValueError(f"unknown chunk compression {compression!r}")
    if len(data) != size and compression:
        raise ValueError("chunk decompresses to the wrong size")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return start, end, data


def _lengths(raw: np.ndarray, data, offsets: np.ndarray) -> np.ndarray:
    """The uint64 record lengths at ``offsets`` (a strided view when they are evenly spaced)."""
    steps = np.diff(offsets)
    if len(steps) and steps[0] > 0 and np.all(steps == steps[0]):
        return np.ndarray((len(offsets),), dtype="<u8", buffer=data, offset=int(offsets[0]) + 1,
                          strides=(int(steps[0]),))
    return raw[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()


def _tiled(data, offsets: dict[int, np.ndarray]) -> bool:
    """Do the message records at ``offsets`` (per channel, sorted) tile ``data`` exactly, with
    no other record between them?"""
    size = len(data)
    if not offsets:
        return size == 0
    if any(o[0] < 0 or o[-1] + 9 > size for o in offsets.values() if len(o)):
        return False
    raw = np.frombuffer(data, dtype=np.uint8)
    starts, ends = [], []
    for o in offsets.values():
        if np.any(raw[o] != Opcode.MESSAGE):
            return False
        lengths = _lengths(raw, data, o)
        if np.any(lengths > size):
            return False
        starts.append(o.astype(np.uint64))
        ends.append(starts[-1] + np.uint64(9) + lengths)
    starts, ends = np.concatenate(starts), np.concatenate(ends)
    order = np.argsort(starts, kind="stable")
    starts, ends = starts[order], ends[order]
    return bool(starts[0] == 0 and ends[-1] == size and np.array_equal(ends[:-1], starts[1:]))


@functools.lru_cache(maxsize=256)
def _offered_qos(text: str) -> tuple[T.QosSpec, ...]:
    """``qos_from_yaml`` of a channel's offered_qos_profiles, parsed once per text (a file read in
    windows takes its channels again for each)."""
    return tuple(qos_from_yaml(text))


_SUMMARIES: dict[tuple, tuple | None] = {}     # (device, inode, size, mtime) -> _parse_summary's
_SUMMARIES_KEPT = 2


def _summary(f, size: int) -> tuple[list, list[ChunkIndex] | None] | None:
    """``_parse_summary`` of the open file, from ``_SUMMARIES`` when the same file (same device,
    inode, size and modification time) was parsed lately."""
    st = os.fstat(f.fileno())
    key = (st.st_dev, st.st_ino, size, st.st_mtime_ns)
    if key not in _SUMMARIES:
        while len(_SUMMARIES) >= _SUMMARIES_KEPT:
            _SUMMARIES.pop(next(iter(_SUMMARIES)))
        _SUMMARIES[key] = _parse_summary(f, size)
    return _SUMMARIES[key]


def _parse_summary(f, size: int) -> tuple[list, list[ChunkIndex] | None] | None:
    """(the records a scan takes: schemas, channels, statistics, metadata; the chunk indexes in file
    order) of the summary; None when the file has no valid summary, no chunk indexes when it does not
    index every message and metadata record (then the file is scanned linearly)."""
    if size < 2 * len(MAGIC) + _FOOTER.size:
        return None
    f.seek(size - len(MAGIC) - _FOOTER.size)
    tail = f.read(_FOOTER.size + len(MAGIC))
    if tail[-len(MAGIC):] != MAGIC:
        return None
    opcode, length, start, offsets_start, crc = _FOOTER.unpack_from(tail)
    footer = size - len(MAGIC) - _FOOTER.size
    if opcode != Opcode.FOOTER or length != 20 or not 0 < start <= footer:
        return None
    f.seek(start)
    summary = f.read(footer - start)
    if crc and zlib.crc32(tail[:_FOOTER.size - 4], zlib.crc32(summary)) != crc:
        return None
    end = (offsets_start if start <= offsets_start <= footer else footer) - start
    chunks, metadata, records = [], [], []
    try:
        parsed = [(op, _parse(op, summary[a:b])) for op, a, b in _records(summary, 0, end)]
    except _PARSE_ERRORS:
        return None
    for opcode, record in parsed:
        if isinstance(record, ChunkIndex):
            chunks.append(record)
        elif isinstance(record, MetadataIndex):
            metadata.append(record)
        elif record is not None:
            records.append(record)
    for index in metadata:
        f.seek(index.offset)
        data = f.read(index.length)
        try:
            (opcode, body, end), = _records(data)
            if opcode == Opcode.METADATA:
                records.append(_parse(opcode, data[body:end]))
        except (*_PARSE_ERRORS, TypeError):
            pass                                # a damaged metadata record: skipped
    stats = next((r for r in reversed(records) if isinstance(r, Statistics)), None)
    if stats is None or (stats.message_count and not chunks) or (stats.metadata_count and not metadata):
        return records, None                    # not all indexed: scan linearly
    return records, sorted(chunks, key=lambda c: c.chunk_start_offset)


class Scan:
    """One recording, read chunk by chunk (see the module docstring).

    ``channels``, ``schemas``, ``metadata``, ``statistics`` and ``lost`` fill in as the chunks are
    read; ``complete`` is True when the file has its summary and footer.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.channels: dict[int, ChannelInfo] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.statistics: Statistics | None = None
        self.complete = False
        self.lost: list[LostChunk] = []

    # -- records --
    def _channel(self, channel: Channel) -> None:
        schema = self.schemas.get(channel.schema_id)
        try:
            qos = _offered_qos(channel.metadata.get("offered_qos_profiles", ""))
        except (ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
            raise ValueError(f"{self.path}: topic {channel.topic}: bad offered_qos_profiles: "
                             f"{exc}") from None
        self.channels[channel.id] = ChannelInfo(
            id=channel.id, topic=channel.topic, type=schema.name if schema else "",
            message_encoding=channel.message_encoding,
            schema_encoding=schema.encoding if schema else "",
            schema_data=schema.data if schema else b"", qos=qos,
            type_hash=channel.metadata.get("topic_type_hash", ""))

    def _take(self, record) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            if record.id not in self.channels:
                self._channel(record)
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Statistics):
            self.statistics = record

    def _walk(self, data: bytes) -> dict[int, np.ndarray]:
        """Message offsets per channel by walking the chunk's records (schemas and channels
        inside the chunk, as libmcap writes them, are taken on the way)."""
        found: dict[int, list[int]] = {}
        for opcode, body, end in _records(data):
            if opcode == Opcode.MESSAGE:
                (channel,) = struct.unpack_from("<H", data, body)
                found.setdefault(channel, []).append(body - 9)
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._take(_parse(opcode, data[body:end]))
        return {c: np.array(v, dtype=np.int64) for c, v in found.items()}

    def _locate(self, data, index: dict[int, np.ndarray] | None,
                trusted: bool = False) -> dict[int, np.ndarray]:
        """Message offsets per channel: from the message indexes when they are ``trusted`` (the
        summary lists them, and every channel) or tile the chunk, else by walking it. The
        decoder checks each record it is pointed at."""
        if index:
            offsets = {c: np.sort(e[:, 1].astype(np.int64)) for c, e in index.items()}
            if trusted and all(c in self.channels for c in offsets):
                return offsets
            if _tiled(data, offsets):
                return offsets
        return self._walk(data)

    def _check_channels(self, messages: dict[int, np.ndarray]) -> None:
        for channel in messages:
            if channel not in self.channels:
                raise ValueError(f"{self.path}: message on unknown channel {channel}")

    # -- the file --
    def _open(self):
        try:
            return open(self.path, "rb")
        except OSError as exc:
            raise FileNotFoundError(f"cannot open recording {self.path}: {exc}") from None

    def _read_summary(self, f, size: int) -> list[ChunkIndex] | None:
        """Schemas, channels, statistics and metadata from the summary; the chunk indexes.
        None when the file has no (valid) summary. The parsed summary of the last files read is
        kept (``_summary``): a long window read in time pieces parses it once."""
        got = _summary(f, size)
        if got is None:
            return None
        records, chunks = got
        for record in records:
            self._take(record)                      # bad QoS text: a clear error, every time
        return chunks

    def _indexed_chunk(self, f, index: ChunkIndex, before: bool) -> ChunkData | None:
        """One chunk read through its chunk index; None (and ``lost``) when it is damaged."""
        messages = None
        entries: dict[int, np.ndarray] = {}
        try:
            if index.message_index_offsets:
                first = min(index.message_index_offsets.values())
                f.seek(first)
                block = f.read(index.message_index_length)
                for opcode, body, end in _records(block):
                    if opcode == Opcode.MESSAGE_INDEX:
                        channel, e = _message_index(block[body:end])
                        entries[channel] = e
                messages = sum(len(e) for e in entries.values())
        except _PARSE_ERRORS:
            entries = {}
        try:
            f.seek(index.chunk_start_offset)
            data = f.read(index.chunk_length)
            (opcode, body, end), = _records(data)
            if opcode != Opcode.CHUNK:
                raise ValueError("no chunk at the offset its index gives")
            start, stop, records = _chunk_records(memoryview(data)[body:end])
            located = self._locate(records, entries or None, trusted=True)
        except (*_PARSE_ERRORS, ImportError) as exc:
            self.lost.append(LostChunk(index.chunk_start_offset, index.message_start_time,
                                       index.message_end_time, messages, _reason(exc)))
            return None
        self._check_channels(located)
        return ChunkData(records, start, stop, index.chunk_start_offset, located, before)

    def chunks(self, start: int | None = None, end: int | None = None,
               held: Callable[[ChannelInfo], bool] | None = None) -> Iterator[ChunkData]:
        """The chunks with messages in [start, end] log time [ns] (all when None), in file
        order. With ``held``, also, for each channel it selects, the last chunk before
        ``start`` holding a message of it (flagged ``before_window``)."""
        lo = -1 if start is None else start
        hi = 2**64 if end is None else end
        with self._open() as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
            if head != MAGIC:
                raise NotMcapError(f"{self.path} is not an MCAP file: it does not start with the "
                                 f"MCAP magic")
            indexes = self._read_summary(f, size)
            if indexes is not None:
                self.complete = True
                inside = [i for i in indexes if i.message_end_time >= lo and
                          i.message_start_time <= hi]
                extra: dict[int, ChunkIndex] = {}
                if held is not None and start is not None:
                    wanted = {c for c, info in self.channels.items() if held(info)}
                    for i in indexes:
                        if i.message_end_time < lo:
                            for c in wanted & set(i.message_index_offsets):
                                extra[c] = i
                inside_ids = {id(i) for i in inside}
                before = {id(i): i for i in extra.values() if id(i) not in inside_ids}
                for i in sorted([*before.values(), *inside], key=lambda c: c.chunk_start_offset):
                    chunk = self._indexed_chunk(f, i, id(i) in before)
                    if chunk is not None:
                        yield chunk
                return
            f.seek(len(MAGIC))
            yield from self._linear(f, size, lo, hi, held if start is not None else None)

    def _linear(self, f, size: int, lo: int, hi: int, held) -> Iterator[ChunkData]:
        """Scan records from the current position; stop cleanly at a torn or missing tail."""
        pos = f.tell()
        first = True
        pending: list = []          # [chunk record offset, start, end, records | exc, entries]
        loose = bytearray()
        loose_times: list[int] = []
        kept: dict[int, ChunkData] = {}              # held channel -> last chunk before lo

        def finish():
            """The pending chunk (its message indexes are all read): as ChunkData or lost."""
            if not pending:
                return None
            offset, start, stop, records, entries = pending
            pending.clear()
            if isinstance(records, Exception):
                self.lost.append(LostChunk(offset, start, stop,
                                           sum(len(e) for e in entries.values()) if entries
                                           else None, _reason(records)))
                return None
            try:
                located = self._locate(records, entries or None)
            except _PARSE_ERRORS as exc:
                self.lost.append(LostChunk(offset, start, stop, sum(
                    len(e) for e in entries.values()) if entries else None, _reason(exc)))
                return None
            self._check_channels(located)
            chunk = ChunkData(records, start, stop, offset, located)
            if stop < lo:
                if held is not None:
                    for c in located:
                        if c in self.channels and held(self.channels[c]):
                            kept[c] = chunk
                return None
            if start > hi:
                return None
            out = []
            for before in {id(k): k for k in kept.values()}.values():
                out.append(ChunkData(before.data, before.start_time, before.end_time,
                                     before.file_offset, before.messages, True))
            kept.clear()
            out.append(chunk)
            return out

        def flush_loose():
            if not loose:
                return None
            data = bytes(loose)
            loose.clear()
            times = loose_times[:]
            loose_times.clear()
            located = self._walk(data)
            self._check_channels(located)
            return [ChunkData(data, min(times), max(times), -1, located)]

        while True:
            head = f.read(9)
            if len(head) < 9:
                break                                   # end of file (or torn record head)
            opcode, length = _HEAD.unpack(head)
            if length > size - pos - 9:
                if first:
                    raise NotMcapError(f"{self.path} is not an MCAP file: first record overruns "
                                     f"the file")
                break                                   # torn tail: keep what came before
            if first and opcode != Opcode.HEADER:
                raise NotMcapError(f"{self.path} is not an MCAP file: no header record")
            first = False
            if opcode == Opcode.CHUNK and length >= _CHUNK_HEAD.size:
                for out in (finish(), flush_loose()):
                    yield from out or ()
                times = f.read(16)
                start, stop = struct.unpack("<QQ", times)
                if (stop < lo and held is None) or start > hi:
                    f.seek(length - 16, os.SEEK_CUR)    # outside the window: not read
                else:
                    body = times + f.read(length - 16)
                    try:
                        _, _, records = _chunk_records(memoryview(body))
                        pending[:] = [pos, start, stop, records, {}]
                    except (*_PARSE_ERRORS, ImportError) as exc:
                        pending[:] = [pos, start, stop, exc, {}]
            elif opcode == Opcode.MESSAGE_INDEX:
                body = f.read(length)
                if pending:
                    try:
                        channel, entries = _message_index(body)
                        pending[4][channel] = entries
                    except _PARSE_ERRORS:
                        pass
            elif opcode == Opcode.MESSAGE:                 # outside chunks (other writers)
                yield from finish() or ()
                body = f.read(length)
                if len(body) >= MESSAGE_HEAD:
                    (log,) = struct.unpack_from("<Q", body, 6)
                    if log <= hi:                       # earlier ones: held topics need them
                        loose += head + body
                        loose_times.append(log)
                if len(loose) >= _LOOSE_BLOCK:
                    yield from flush_loose() or ()
            else:
                for out in (finish(), flush_loose()):
                    yield from out or ()
                body = f.read(length)
                if opcode == Opcode.FOOTER:
                    self.complete = True
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA,
                                Opcode.STATISTICS):
                    try:
                        record = _parse(opcode, body)
                    except _PARSE_ERRORS:
                        break                           # a damaged record: stop here
                    self._take(record)                  # bad QoS text: a clear error
            pos += 9 + length
        # A chunk is trusted only once the record after its indexes has begun: at a torn
        # tail, its indexes may be cut; the chunk itself is whole, so walk it instead.
        if pending and not isinstance(pending[3], Exception):
            pending[4] = {}
        for out in (finish(), flush_loose()):
            yield from out or ()

    # -- messages --
    def records(self) -> Iterator[tuple[int, int, int, bytes]]:
        """(channel id, log time, publish time, data) in file order; schemas, channels and
        metadata are collected on the way."""
        for chunk in self.chunks():
            yield from _messages_of(chunk)


def _reason(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


def _messages_of(chunk: ChunkData) -> Iterator[tuple[int, int, int, bytes]]:
    data = chunk.data
    order = sorted((int(o), c) for c, offsets in chunk.messages.items() for o in offsets)
    for offset, channel in order:
        _, length, _, _, log_time, publish_time = struct.unpack_from("<BQHIQQ", data, offset)
        yield (channel, log_time, publish_time,
               bytes(data[offset + 9 + MESSAGE_HEAD:offset + 9 + length]))


def iter_messages(path, topics=None, *, lost: list | None = None) -> Iterator[RawMessage]:
    """Raw messages of a recording in file order, optionally only those whose topic or basename is
    in ``topics``. Works on files without summary (stops at the last complete chunk) and skips
    damaged chunks: each one is appended to ``lost`` (a list, if given) as a ``LostChunk`` when
    the reader reaches it, so that a caller can warn (e.g. replay)."""
    scan = Scan(path)
    if lost is not None:
        scan.lost = lost
    wanted = None if topics is None else set(topics)
    for channel, log_time, publish_time, data in scan.records():
        info = scan.channels[channel]
        if wanted is None or info.topic in wanted or T.basename(info.topic) in wanted:
            yield RawMessage(info, log_time, publish_time, data)


def read_channels(path) -> dict[int, ChannelInfo]:
    """The channels of a recording (from the summary, or from the data section of a cut-off
    file)."""
    got = read_summary(path)
    if got is not None:
        return got[1]
    scan = Scan(path)
    for _ in scan.chunks():
        pass
    return scan.channels


def read_summary(path) -> tuple[Statistics, dict[int, ChannelInfo]] | None:
    """The statistics and channels of a recording's summary (parsed once for the last files read);
    None when it has no valid summary that indexes every message."""
    scan = Scan(path)
    with scan._open() as f:
        if f.read(len(MAGIC)) != MAGIC or not scan._read_summary(f, os.fstat(f.fileno()).st_size):
            return None
    return scan.statistics, scan.channels
