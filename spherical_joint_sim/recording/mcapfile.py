"""The MCAP container, written record by record: chunks, message indexes, summary, footer.

Kept by hand rather than ``mcap.writer.Writer`` for a measured reason, speed: the recorder hands
over a whole block of message records as one numpy array, and this file appends it with its message
index built by numpy, while the library takes one ``add_message`` call per message. Writing 1e5
samples (4e5 messages, 48.5 MB, the same CDR payloads, uncompressed chunks of the same size):
0.09-0.14 s here, 1.40-2.1 s through ``mcap.writer.Writer`` (10-19x; best of 3 per run, over runs
on a shared 2-core machine; ``python tools/bench_recording.py --samples 100000`` reruns it). Also: each finished chunk goes to
the descriptor at once (``os.write``, optionally ``fsync``), after the schemas, channels and
metadata, so a killed process leaves a file that the reader recovers up to its last chunk; the
library writes through the caller's buffered file object and gives no hook at chunk ends.
"""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)

__all__ = ["ChunkedFile", "MAGIC", "record_bytes"]

MAGIC = b"\x89MCAP0\r\n"


def record_bytes(record) -> bytes:
    """One mcap record class instance serialized."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class _FdSink:
    """The file at ``path``, written with ``os.write`` (no buffering)."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)

    def write(self, view) -> int:
        return os.write(self.fd, view)

    def sync(self) -> None:
        os.fsync(self.fd)

    def truncate(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        os.lseek(self.fd, size, os.SEEK_SET)

    def close(self) -> None:
        os.close(self.fd)


class _StreamSink:
    """A binary file object opened for writing (``write``, ``flush``, ``truncate``, ``close``)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, view) -> int:
        n = self.stream.write(view)
        self.stream.flush()
        return len(view) if n is None else n

    def sync(self) -> None:
        self.stream.flush()
        if hasattr(self.stream, "fileno"):
            os.fsync(self.stream.fileno())

    def truncate(self, size: int) -> None:
        self.stream.flush()
        self.stream.truncate(size)
        self.stream.seek(size)

    def close(self) -> None:
        self.stream.close()


class ChunkedFile:
    """An MCAP file written record by record: chunks, indexes and summary, no buffering.

    Chunk ``k`` (from 0) is closed at ``min(chunk_size, first_chunk_size * 2**k)`` bytes, so the
    first chunks reach the disk early (a disk with room for less than one full chunk still gets a
    readable file). ``offset`` and the statistics only count what was written whole: after a
    write error, ``salvage()`` cuts the file back to its last whole record and tries to finish it.
    """

    def __init__(self, path: Path, profile: str, library: str, chunk_size: int, fsync: bool,
                 first_chunk_size: int | None = None, stream=None):
        self.path = path
        self.chunk_size = int(chunk_size)
        self.first_chunk_size = int(min(first_chunk_size or chunk_size, chunk_size))
        self._fsync = fsync
        try:
            self._sink = _StreamSink(stream) if stream is not None else _FdSink(path)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot create MCAP file {path}: {exc.strerror}") from None
        self._open = True
        self.offset = 0
        self.schemas: list[Schema] = []
        self.channels: list[Channel] = []
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.chunk_count = 0
        self.metadata_count = 0
        self.start_time: int | None = None
        self.end_time = 0
        self._chunk: list[bytes] = []
        self.chunk_bytes = 0
        self._chunk_index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._chunk_end_time = 0
        self._chunk_min_time: int | None = None
        self._chunk_indexes = bytearray()       # serialized ChunkIndex records (summary)
        self._metadata_indexes = bytearray()
        self._commit()
        self._emit(MAGIC + record_bytes(Header(profile=profile, library=library)))

    @property
    def chunk_limit(self) -> int:
        """The size bound of the open chunk [bytes]."""
        if self.chunk_count >= 32:
            return self.chunk_size
        return min(self.chunk_size, self.first_chunk_size << self.chunk_count)

    @property
    def committed_counts(self) -> dict[int, int]:
        """Messages per channel in the chunks written whole (what the file keeps after a crash)."""
        return self._committed[1]

    def _commit(self) -> None:
        self._committed = (self.message_count, dict(self.channel_counts), self.start_time,
                           self.end_time)

    def _emit(self, data: bytes, sync: bool = False) -> None:
        """Write ``data`` whole, or raise (``offset`` then still ends at the last whole record)."""
        view = memoryview(data)
        try:
            while view:
                view = view[self._sink.write(view):]
            if sync and self._fsync:
                self._sink.sync()
        except OSError as exc:
            raise OSError(exc.errno, f"writing MCAP file {self.path}: "
                                     f"{exc.strerror or exc}") from None
        self.offset += len(data)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, name=name, encoding=encoding, data=data)
        self.schemas.append(schema)
        self._emit(record_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, schema_id: int, encoding: str, metadata: dict) -> int:
        channel = Channel(id=len(self.channels) + 1, topic=topic, message_encoding=encoding,
                          schema_id=schema_id, metadata=metadata)
        self.channels.append(channel)
        self._emit(record_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = record_bytes(Metadata(name=name, metadata=data))
        index = record_bytes(MetadataIndex(offset=self.offset, length=len(record), name=name))
        self._emit(record, sync=True)
        self._metadata_indexes += index
        self.metadata_count += 1

    def add_records(self, block: np.ndarray, log_times: np.ndarray,
                    layout: list[tuple[int, int]]) -> None:
        """Append rows of message records to the open chunk. ``block`` is (n, row bytes);
        ``layout`` lists (channel id, offset within a row) of the messages of each row."""
        n = len(block)
        if n == 0:
            return
        row = block.shape[1]
        base = self.chunk_bytes + row * np.arange(n, dtype=np.uint64)
        for channel, offset in layout:
            self._chunk_index.setdefault(channel, []).append((log_times, base + np.uint64(offset)))
            self.channel_counts[channel] = self.channel_counts.get(channel, 0) + n
        self._chunk.append(block.tobytes())
        self.chunk_bytes += block.size
        self._chunk_end_time = max(self._chunk_end_time, int(log_times.max()))
        low = int(log_times.min())
        self._chunk_min_time = low if self._chunk_min_time is None else min(self._chunk_min_time,
                                                                              low)
        self.start_time = low if self.start_time is None else min(self.start_time, low)
        self.end_time = max(self.end_time, self._chunk_end_time)
        self.message_count += n * len(layout)

    def finish_chunk(self) -> None:
        """Write the open chunk and its message indexes to the file (no-op when empty)."""
        if not self._chunk:
            return
        data = b"".join(self._chunk)
        chunk = record_bytes(Chunk(compression="", data=data,
                                   message_start_time=self._chunk_min_time,
                                   message_end_time=self._chunk_end_time,
                                   uncompressed_crc=zlib.crc32(data),
                                   uncompressed_size=len(data)))
        chunk_offset = self.offset
        index_offsets, indexes = {}, []
        position = chunk_offset + len(chunk)
        for channel, parts in self._chunk_index.items():
            entries = np.empty((sum(len(t) for t, _ in parts), 2), dtype="<u8")
            entries[:, 0] = np.concatenate([t for t, _ in parts])
            entries[:, 1] = np.concatenate([o for _, o in parts])
            body = entries.tobytes()
            record = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), channel,
                                 len(body)) + body
            index_offsets[channel] = position
            position += len(record)
            indexes.append(record)
        index_bytes = b"".join(indexes)
        chunk_index = record_bytes(ChunkIndex(
            message_start_time=self._chunk_min_time, message_end_time=self._chunk_end_time,
            chunk_start_offset=chunk_offset, chunk_length=len(chunk),
            message_index_offsets=index_offsets, message_index_length=len(index_bytes),
            compression="", compressed_size=len(data), uncompressed_size=len(data)))
        self._emit(chunk + index_bytes, sync=True)
        self._chunk_indexes += chunk_index
        self.chunk_count += 1
        self._commit()
        self._drop_open_chunk()

    def close(self) -> None:
        """Last chunk, data end, summary (schemas, channels, statistics, indexes), footer."""
        self.finish_chunk()
        self._emit(record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self.offset
        groups = [(Opcode.SCHEMA, b"".join(record_bytes(s) for s in self.schemas)),
                  (Opcode.CHANNEL, b"".join(record_bytes(c) for c in self.channels)),
                  (Opcode.STATISTICS, record_bytes(Statistics(
                      message_count=self.message_count, schema_count=len(self.schemas),
                      channel_count=len(self.channels), attachment_count=0,
                      metadata_count=self.metadata_count, chunk_count=self.chunk_count,
                      message_start_time=self.start_time or 0, message_end_time=self.end_time,
                      channel_message_counts=dict(self.channel_counts)))),
                  (Opcode.CHUNK_INDEX, bytes(self._chunk_indexes)),
                  (Opcode.METADATA_INDEX, bytes(self._metadata_indexes))]
        summary, offsets, position = bytearray(), bytearray(), summary_start
        for opcode, data in groups:
            if data:
                offsets += record_bytes(SummaryOffset(group_opcode=opcode, group_start=position,
                                                 group_length=len(data)))
                summary += data
                position += len(data)
        summary_offset_start = position
        summary += offsets
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), zlib.crc32(summary))
        footer = record_bytes(Footer(summary_start=summary_start,
                                summary_offset_start=summary_offset_start, summary_crc=crc))
        self._emit(bytes(summary) + footer + MAGIC, sync=True)
        self.abandon()

    def _drop_open_chunk(self) -> None:
        self._chunk.clear()
        self._chunk_index.clear()
        self.chunk_bytes = 0
        self._chunk_end_time = 0
        self._chunk_min_time = None

    def salvage(self) -> bool:
        """After a write error: drop the open chunk and whatever part of a record reached the
        file, then try to write data end, summary and footer for what is on disk. True when the
        file is complete; False when even that did not fit (the file then ends at its last whole
        record, which ``read_run`` reads). Never raises."""
        if not self._open:
            return False
        self._drop_open_chunk()
        (self.message_count, self.channel_counts, self.start_time,
         self.end_time) = self._committed[0], dict(self._committed[1]), *self._committed[2:]
        good = self.offset
        try:
            self._sink.truncate(good)
            self.close()
            return True
        except OSError:
            try:
                self._sink.truncate(good)
            except OSError:
                pass
            self.abandon()
            return False

    def abandon(self) -> None:
        """Close the file without a summary (the file stays readable by ``read_run``)."""
        if self._open:
            self._open = False
            try:
                self._sink.close()
            except OSError:
                pass

