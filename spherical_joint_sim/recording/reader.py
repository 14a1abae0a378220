"""Reading an MCAP file chunk by chunk, in bounded memory, trusting nothing it can check.

Index and summary records are hints (``framing`` checks them):

- a complete file is read through its summary when the summary holds together: its CRC, its records
  framed, every chunk index matching the Chunk record it points to (opcode, length, times; offsets in
  order, message indexes after their chunk), every metadata index matching its Metadata record, the
  statistics' counts adding up. Otherwise the file is scanned as if it had no summary, and
  ``Scan.repairs`` says why;
- a chunk's message indexes are taken only when they describe the chunk's records exactly
  (``framing.index_offsets``), else the chunk is framed record by record: a damaged index costs time,
  never a message. A chunk that is itself damaged (CRC, compression, framing) is skipped and listed in
  ``Scan.lost`` with the message count its message indexes give (when they can be read);
- a file without summary (cut off by a crash or a full disk), or one whose summary does not hold,
  is scanned record by record. Where a length field is damaged the scan resumes at the next whole chunk
  (``framing.next_chunk``), so a damaged index record costs nothing and a damaged chunk that chunk.

``iter_messages`` and ``read_channels`` are the message-level faces; ``run.read_run`` decodes the
sample topics vectorised from the chunks. ``read_run``, ``analyze``, ``patterns`` and ``replay``
all read through ``Scan.chunks``.
"""
from __future__ import annotations

import functools
import os
import struct
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import yaml
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, Schema, Statistics

from ..interface import topics as T
from .cdr import MESSAGE_HEAD
from .chunks import ChannelInfo, ChunkData, LostChunk, NotMcapError, RawMessage
from .framing import (HEAD, PARSE_ERRORS, ChunkRecord, chunk_at, index_offsets, message_index, parse,
                      records, walk)
from .linear import Linear, messages_in, reason_of
from .mcapfile import MAGIC
from .qos import qos_from_yaml
from .summary import summary_of

__all__ = ["ChannelInfo", "RawMessage", "ChunkData", "LostChunk", "Scan", "iter_messages",
           "read_channels", "read_summary", "NotMcapError"]


@functools.lru_cache(maxsize=256)
def _offered_qos(text: str) -> tuple[T.QosSpec, ...]:
    """``qos_from_yaml`` of a channel's offered_qos_profiles, parsed once per text (a file read in
    windows takes its channels again for each)."""
    return tuple(qos_from_yaml(text))


class Scan:
    """One recording, read chunk by chunk (see the module docstring).

    ``channels``, ``schemas``, ``metadata`` (the last record of each name), ``metadata_records`` (all
    of them, in file order), ``statistics``, ``lost`` and ``repairs`` fill in as the chunks are read;
    ``complete`` is True when the file has its footer (it was not cut off). ``unknown`` counts messages on
    channels that no channel record describes (skipped).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.channels: dict[int, ChannelInfo] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.metadata_records: list[tuple[str, dict[str, str]]] = []
        self.statistics: Statistics | None = None
        self.complete = False
        self.lost: list[LostChunk] = []
        self.repairs: list[str] = []
        self.unknown: dict[int, int] = {}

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
            self._take_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Statistics):
            self.statistics = record

    def _take_metadata(self, name: str, values: dict[str, str]) -> None:
        self.metadata[name] = values
        self.metadata_records.append((name, values))

    def _take_raw(self, opcode: int, body: bytes) -> None:
        """A schema or channel record found inside a chunk (libmcap writes them there)."""
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            try:
                record = parse(opcode, body)
            except PARSE_ERRORS:
                self.repairs.append(f"a damaged {Opcode(opcode).name.lower()} record inside a chunk "
                                    "was skipped")
                return
            self._take(record)

    def _located(self, chunk: ChunkRecord, index: dict[int, np.ndarray] | None):
        """Message offsets per channel of a whole chunk: its message indexes when they describe it
        exactly, else framed record by record; messages on unknown channels counted and dropped."""
        located = index_offsets(chunk.data, index, self._take_raw) if index else None
        if located is None:
            located = walk(chunk.data, self._take_raw)
        for channel in [c for c in located if c not in self.channels]:
            self.unknown[channel] = self.unknown.get(channel, 0) + len(located.pop(channel))
        return located

    # -- the file --
    def _open(self) -> int:
        """The file, opened for reading; a FIFO, device or directory is refused before it is opened
        (a FIFO would block the open)."""
        import stat
        try:
            mode = os.stat(self.path).st_mode
            if not stat.S_ISREG(mode):
                raise NotMcapError(f"{self.path} is not a regular file")
            return os.open(self.path, os.O_RDONLY)
        except OSError as exc:
            raise FileNotFoundError(f"cannot open recording {self.path}: {exc.strerror}") from None

    def _read_summary(self, fd: int, size: int) -> tuple | None:
        """Schemas, channels, statistics and metadata from the summary; the chunk indexes, or None
        when the file is to be scanned (no summary, or one that does not hold). The parsed summary
        of the last files read is kept (``summary.summary_of``): a long window read in time pieces parses it
        once."""
        got = summary_of(fd, size)
        if isinstance(got, str):
            if got:
                self.repairs.append(f"{got}: the file was scanned")
            return None
        for record in got.records:
            self._take(record)                      # bad QoS text: a clear error, every time
        self.repairs.extend(got.repairs)
        if got.chunks is None:
            return None
        for name, values in got.metadata:
            self._take_metadata(name, values)
        self.complete = True
        self._channels_of(fd, size, got.chunks)
        return got.chunks

    def _channels_of(self, fd: int, size: int, chunks) -> None:
        """Channels the chunk indexes name but the summary does not describe (a writer that keeps
        them inside chunks only): taken from the first chunk that holds each, so that a window read
        knows every channel of the file."""
        wanted = {c for i in chunks for c in i.message_index_offsets} - set(self.channels)
        for index in chunks:
            if not wanted & set(index.message_index_offsets):
                continue
            chunk = chunk_at(fd, index.chunk_start_offset, size, index.chunk_length)
            if chunk is not None and chunk.data is not None:
                try:
                    walk(chunk.data, self._take_raw)
                except PARSE_ERRORS:
                    pass
            wanted -= set(self.channels) | set(index.message_index_offsets)
            if not wanted:
                return

    def _indexed_chunk(self, fd: int, size: int, index: ChunkIndex, before: bool) -> ChunkData | None:
        """One chunk read through its chunk index; None (and ``lost``) when it is damaged."""
        entries = _message_indexes(fd, index)
        offset = index.chunk_start_offset
        chunk = chunk_at(fd, offset, size, index.chunk_length)
        if chunk is None:
            chunk = chunk_at(fd, offset, size, index.chunk_length, any_opcode=True)
            if chunk is not None and chunk.data is not None:
                self.repairs.append(f"the chunk at byte {offset} has a damaged head; its CRC "
                                    "confirms its records")
        error = "the chunk's head is damaged" if chunk is None else chunk.error
        located = None
        if error is None:
            try:
                located = self._located(chunk, entries)
            except PARSE_ERRORS as exc:
                error = exc
        if located is None:
            self.lost.append(LostChunk(offset, index.message_start_time, index.message_end_time,
                                       messages_in(entries), reason_of(error)))
            return None
        return ChunkData(chunk.data, chunk.start, chunk.end, chunk.offset, located, before)

    def chunks(self, start: int | None = None, end: int | None = None,
               held: Callable[[ChannelInfo], bool] | None = None) -> Iterator[ChunkData]:
        """The chunks with messages in [start, end] log time [ns] (all when None), in file
        order. With ``held``, also, for each channel it selects, the last chunk before
        ``start`` holding a message of it (flagged ``before_window``)."""
        lo = -1 if start is None else start
        hi = 2**64 if end is None else end
        fd = self._open()
        try:
            size = os.fstat(fd).st_size
            if os.pread(fd, len(MAGIC), 0) != MAGIC:
                raise NotMcapError(f"{self.path} is not an MCAP file: it does not start with the "
                                   f"MCAP magic")
            indexes = self._read_summary(fd, size)
            if indexes is not None:
                yield from self._indexed(fd, size, indexes, lo, hi, held if start is not None else None)
            else:
                yield from Linear(self, fd, size, lo, hi, held if start is not None else None).chunks()
        finally:
            os.close(fd)

    def _indexed(self, fd, size, indexes, lo, hi, held) -> Iterator[ChunkData]:
        inside = [i for i in indexes if i.message_end_time >= lo and i.message_start_time <= hi]
        extra: dict[int, ChunkIndex] = {}
        if held is not None:
            wanted = {c for c, info in self.channels.items() if held(info)}
            for i in indexes:
                if i.message_end_time < lo:
                    for c in wanted & set(i.message_index_offsets):
                        extra[c] = i
        inside_ids = {id(i) for i in inside}
        before = {id(i): i for i in extra.values() if id(i) not in inside_ids}
        for i in sorted([*before.values(), *inside], key=lambda c: c.chunk_start_offset):
            chunk = self._indexed_chunk(fd, size, i, id(i) in before)
            if chunk is not None:
                yield chunk

    # -- messages --
    def records(self) -> Iterator[tuple[int, int, int, bytes]]:
        """(channel id, log time, publish time, data) in file order; schemas, channels and
        metadata are collected on the way."""
        for chunk in self.chunks():
            yield from _messages_of(chunk)


def _message_indexes(fd: int, index: ChunkIndex) -> dict[int, np.ndarray] | None:
    """The message indexes a chunk index points to, framed and matching its channel list; None
    when they cannot be read so (then the chunk is framed record by record)."""
    if not index.message_index_offsets:
        return None
    first = min(index.message_index_offsets.values())
    block = os.pread(fd, index.message_index_length - (first - index.chunk_start_offset
                                                       - index.chunk_length), first)
    entries: dict[int, np.ndarray] = {}
    try:
        for opcode, body, end in records(block):
            if opcode == Opcode.MESSAGE_INDEX:
                channel, e = message_index(block[body:end])
                if first + body - HEAD.size != index.message_index_offsets.get(channel):
                    return None
                entries[channel] = e
    except PARSE_ERRORS:
        return None
    return entries if set(entries) == set(index.message_index_offsets) else None


def _messages_of(chunk: ChunkData) -> Iterator[tuple[int, int, int, bytes]]:
    data = chunk.data
    order = sorted((int(o), c) for c, offsets in chunk.messages.items() for o in offsets)
    for offset, channel in order:
        _, length, _, _, log_time, publish_time = struct.unpack_from("<BQHIQQ", data, offset)
        yield (channel, log_time, publish_time,
               bytes(data[offset + HEAD.size + MESSAGE_HEAD:offset + HEAD.size + length]))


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
    None when it has no summary that holds (see the module docstring)."""
    scan = Scan(path)
    fd = scan._open()
    try:
        size = os.fstat(fd).st_size
        if os.pread(fd, len(MAGIC), 0) != MAGIC or scan._read_summary(fd, size) is None:
            return None
    finally:
        os.close(fd)
    return scan.statistics, scan.channels
