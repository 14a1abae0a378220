"""Reading an MCAP file's records: a linear scan that works without summary or footer.

``Scan`` walks the file with mcap's ``StreamReader`` (whole records; chunks CRC-checked here) and
stops cleanly at a torn or missing tail, so a recording cut off by a crash reads up to its last
complete chunk. ``iter_messages`` and ``read_channels`` are its public faces; ``run.read_run``
turns the sample topics into arrays.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Iterator

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from ..interface import topics as T
from .cdr import MESSAGE_HEAD
from .qos import qos_from_yaml

__all__ = ["ChannelInfo", "RawMessage", "Scan", "iter_messages", "read_channels"]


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


class Scan:
    """Linear scan of an MCAP file that stops cleanly at a torn or missing tail.

    mcap's ``StreamReader`` delivers whole records (chunks CRC-checked here); message records
    inside chunks are sliced directly, other records are parsed by mcap's record classes.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.channels: dict[int, ChannelInfo] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.complete = False

    def _channel(self, channel: Channel) -> None:
        schema = self.schemas.get(channel.schema_id)
        try:
            qos = tuple(qos_from_yaml(channel.metadata.get("offered_qos_profiles", "")))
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
        elif isinstance(record, Footer):
            self.complete = True

    def _chunk_messages(self, chunk: Chunk) -> list[tuple[int, int, int, bytes]]:
        if chunk.compression == "":
            data = chunk.data
            if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
                raise ValueError("chunk CRC mismatch")
        else:                                   # lz4/zstd chunks of other writers
            return [(m.channel_id, m.log_time, m.publish_time, m.data)
                    for m in self._records_of(breakup_chunk(chunk, validate_crc=True))]
        out, view, pos, end = [], memoryview(data), 0, len(data)
        unpack = struct.unpack_from
        while pos < end:
            opcode, length = unpack("<BQ", data, pos)
            body = pos + 9
            pos = body + length
            if pos > end:
                raise ValueError("record overruns its chunk")
            if opcode == Opcode.MESSAGE:
                channel, _, log_time, publish_time = unpack("<HIQQ", data, body)
                out.append((channel, log_time, publish_time, bytes(view[body + MESSAGE_HEAD:pos])))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                reader = ReadDataStream(BytesIO(data[body:pos]))
                self._take(Schema.read(reader) if opcode == Opcode.SCHEMA
                           else Channel.read(reader))
        return out

    def _records_of(self, records) -> list[Message]:
        messages = []
        for record in records:
            if isinstance(record, Message):
                messages.append(record)
            else:
                self._take(record)
        return messages

    def records(self) -> Iterator[tuple[int, int, int, bytes]]:
        """(channel id, log time, publish time, data) in file order; schemas, channels and
        metadata are collected on the way."""
        try:
            stream = open(self.path, "rb")
        except OSError as exc:
            raise FileNotFoundError(f"cannot open recording {self.path}: {exc}") from None
        with stream:
            records = StreamReader(stream, emit_chunks=True, validate_crcs=False,
                                   record_size_limit=2**31).records
            first = True
            while True:
                try:
                    record = next(records)
                    if isinstance(record, Chunk):
                        batch = self._chunk_messages(record)
                    elif isinstance(record, Message):
                        batch = [(record.channel_id, record.log_time, record.publish_time,
                                  record.data)]
                    else:
                        self._take(record)
                        batch = []
                except StopIteration:
                    return
                except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError) as exc:
                    if first:
                        raise ValueError(f"{self.path} is not an MCAP file: {exc!r}") from None
                    return                      # torn tail: keep what came before
                first = False
                for message in batch:
                    if message[0] not in self.channels:
                        raise ValueError(f"{self.path}: message on unknown channel {message[0]}")
                    yield message


def iter_messages(path, topics=None) -> Iterator[RawMessage]:
    """Raw messages of a recording in file order, optionally only those whose topic or basename is
    in ``topics``. Works on files without summary (stops at the last complete chunk)."""
    scan = Scan(path)
    wanted = None if topics is None else set(topics)
    for channel, log_time, publish_time, data in scan.records():
        info = scan.channels[channel]
        if wanted is None or info.topic in wanted or T.basename(info.topic) in wanted:
            yield RawMessage(info, log_time, publish_time, data)


def read_channels(path) -> dict[int, ChannelInfo]:
    """The channels of a recording (from the data section, so truncated files work too)."""
    scan = Scan(path)
    for _ in scan.records():
        pass
    return scan.channels

