"""MCAP recordings of a run, written as rosbag2 Jazzy's mcap storage plugin writes them, and read back.

Writing (``McapRecorder``) is streamed and crash safe: messages go into chunks of bounded size and
simulation-time span, each finished chunk is written to the file at once (``os.write``, optionally
``fsync``), so a killed process leaves a file that ``read_run`` recovers up to the last chunk.
The record layout follows rosbag2: profile ``ros2``, schemas ``ros2msg`` with the full definition
text, ``cdr`` messages with log time = publish time = simulation time, channel metadata
``offered_qos_profiles`` (rosbag2 metadata version 9 YAML) and ``topic_type_hash``, ``rosbag2``
metadata records at open and close, then summary, statistics and chunk indexes.
The run's parameters go into the metadata record ``spherical_joint_sim`` (key ``parameters``, JSON).

Reading (``read_run``) scans the file linearly, so it works without summary or footer, matches
topics by basename (``/ns/ball_pose`` is ``ball_pose``) and decodes CDR with ``rosbags``
(typestore built from the recorded ``ros2msg`` schema).
"""
from __future__ import annotations

import functools
import json
import os
from io import BytesIO
import struct
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np
import yaml
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.data_stream import ReadDataStream
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from .. import __version__
from ..interface import topics as T
from ..interface.msgdefs import DEFINITIONS, TYPE_HASHES
from ..core.samples import Samples

__all__ = ["McapRecorder", "RecordedRun", "read_run", "read_channels", "iter_messages",
           "ChannelInfo", "RawMessage", "qos_to_yaml", "qos_from_yaml",
           "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_DURATION", "METADATA_NAME"]

MAGIC = b"\x89MCAP0\r\n"
#: A chunk is closed once it holds this many bytes (plus at most one sample's messages) ...
DEFAULT_CHUNK_SIZE = 256 * 1024
#: ... or spans this much simulation time [s]: at 1 kHz a chunk is 0.5 s = 500 samples, ~210 kB.
DEFAULT_CHUNK_DURATION = 0.5
METADATA_NAME = "spherical_joint_sim"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_PACKAGE_VERSION = __version__
LIBRARY = f"spherical_joint_sim {_PACKAGE_VERSION} (MCAP as rosbag2 jazzy mcap storage)"
INFINITE_NS = T.INFINITE_NS
_MSG_HEAD = 2 + 4 + 8 + 8                       # channel id, sequence, log time, publish time


# --- QoS in rosbag2's YAML form ----------------------------------------------------------------
def _duration_yaml(ns: int, indent: str) -> str:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return f"\n{indent}  sec: {sec}\n{indent}  nsec: {nsec}"


def qos_to_yaml(profiles: list[T.QosSpec]) -> str:
    """``offered_qos_profiles`` text exactly as rosbag2 Jazzy (version 9, yaml-cpp Dump) writes it."""
    items = []
    for q in profiles:
        items.append(
            f"- history: {q.history}\n  depth: {q.depth}\n  reliability: {q.reliability}\n"
            f"  durability: {q.durability}\n  deadline:{_duration_yaml(q.deadline_ns, '  ')}\n"
            f"  lifespan:{_duration_yaml(q.lifespan_ns, '  ')}\n  liveliness: {q.liveliness}\n"
            f"  liveliness_lease_duration:{_duration_yaml(q.liveliness_lease_duration_ns, '  ')}\n"
            f"  avoid_ros_namespace_conventions: "
            f"{'true' if q.avoid_ros_namespace_conventions else 'false'}")
    return "\n".join(items)


# rmw enum values, for rosbag2 metadata versions < 9 which store integers.
_HISTORY = ["system_default", "keep_last", "keep_all", "unknown"]
_RELIABILITY = ["system_default", "reliable", "best_effort", "unknown", "best_available"]
_DURABILITY = ["system_default", "transient_local", "volatile", "unknown", "best_available"]
_LIVELINESS = ["system_default", "automatic", "deprecated", "manual_by_topic", "unknown",
               "best_available"]


def qos_from_yaml(text: str) -> list[T.QosSpec]:
    """Parse ``offered_qos_profiles`` (rosbag2 version 9 strings or older integer enums)."""
    if not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles is not a YAML list: {text[:80]!r}")

    def name(value, names: list[str]) -> str:
        return names[value] if isinstance(value, int) and 0 <= value < len(names) else str(value)

    def ns(d) -> int:
        return min(INFINITE_NS, int(d["sec"]) * 1_000_000_000 + int(d["nsec"]))

    return [T.QosSpec(history=name(p["history"], _HISTORY), depth=int(p["depth"]),
                      reliability=name(p["reliability"], _RELIABILITY),
                      durability=name(p["durability"], _DURABILITY),
                      deadline_ns=ns(p["deadline"]), lifespan_ns=ns(p["lifespan"]),
                      liveliness=name(p["liveliness"], _LIVELINESS),
                      liveliness_lease_duration_ns=ns(p["liveliness_lease_duration"]),
                      avoid_ros_namespace_conventions=bool(p["avoid_ros_namespace_conventions"]))
            for p in items]


def _qos_metadata_list(q: T.QosSpec) -> list[dict]:
    """One QoS profile as rosbag2 metadata version 9 nests it in the ``rosbag2`` record."""
    return yaml.safe_load(qos_to_yaml([q]))


# --- CDR of the sample messages (vectorised; checked against mcap_ros2 and rosbags in tests) ---
@functools.lru_cache(maxsize=64)
def _record_dtype(frame_id: str, n_values: int) -> tuple[np.dtype, bytes]:
    """Packed dtype of one MCAP Message record holding a CDR ``*Stamped`` message."""
    frame = frame_id.encode() + b"\0"
    pad = -(12 + len(frame)) % 8                # float64s align to 8 after the 4-byte CDR header
    parts = [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
             ("log_time", "<u8"), ("publish_time", "<u8"), ("encapsulation", "<u4"),
             ("sec", "<i4"), ("nanosec", "<u4"), ("frame_len", "<u4"), ("frame", f"S{len(frame)}")]
    if pad:
        parts.append(("pad", f"V{pad}"))
    parts.append(("values", "<f8", (n_values,)))
    return np.dtype(parts), frame


def _message_records(channel: int, frame_id: str, stamps: np.ndarray, log_times: np.ndarray,
                     values: np.ndarray) -> np.ndarray:
    """(N, record size) uint8: one MCAP Message record (CDR ``*Stamped`` payload) per row."""
    dtype, frame = _record_dtype(frame_id, values.shape[1])
    if len(stamps) == 1:                        # numpy field by field costs ~25 us for one row
        return _message_record_row(channel, frame_id, int(stamps[0]), int(log_times[0]),
                                   values[0].tolist())
    rec = np.zeros(len(stamps), dtype=dtype)
    rec["opcode"] = Opcode.MESSAGE
    rec["length"] = dtype.itemsize - 9
    rec["channel"] = channel
    rec["log_time"] = log_times
    rec["publish_time"] = log_times
    rec["encapsulation"] = 0x0100               # bytes 00 01 00 00: CDR little endian
    sec, rec["nanosec"] = T.split_stamp(stamps)
    if len(sec) and (sec.min() < -2**31 or sec.max() >= 2**31):
        raise ValueError(f"header stamp out of int32 seconds range on channel {channel}")
    rec["sec"] = sec
    rec["frame_len"] = len(frame)
    rec["frame"] = frame
    rec["values"] = values
    return rec.view(np.uint8).reshape(len(stamps), dtype.itemsize)


@functools.lru_cache(maxsize=64)
def _record_struct(frame_id: str, n_values: int) -> struct.Struct:
    """The layout of ``_record_dtype`` as a ``struct.Struct``."""
    dtype, frame = _record_dtype(frame_id, n_values)
    pad = -(12 + len(frame)) % 8
    layout = struct.Struct(f"<BQHIQQIiII{len(frame)}s{pad}x{n_values}d")
    assert layout.size == dtype.itemsize
    return layout


_RECORD_HEADER = 1 + 8 + 2 + 4 + 8 + 8    # opcode, length, channel, sequence, log time, publish time


def cdr_payloads(samples) -> dict[str, np.ndarray]:
    """Per sample topic, (N, size) uint8 CDR messages of a block: the payloads of the recorder's
    MCAP Message records (one serialization for the wire and the file; publishing bytes skips
    rclpy's per-message conversion, ~1.5 us instead of ~14 us a message)."""
    stamps = T.stamp_ns(samples.t)
    values = T.message_values(samples)
    return {topic: _message_records(0, T.TOPICS[topic].frame_id, stamps, stamps, values[topic])[:, _RECORD_HEADER:]
            for topic in T.SAMPLE_TOPICS}


def _message_record_row(channel: int, frame_id: str, stamp: int, log_time: int,
                        values: list[float]) -> np.ndarray:
    """``_message_records`` for one message, with ``struct`` (same bytes, tested)."""
    layout = _record_struct(frame_id, len(values))
    sec, nanosec = T.stamp_fields(stamp)
    if not -2**31 <= sec < 2**31:
        raise ValueError(f"header stamp out of int32 seconds range on channel {channel}")
    frame = frame_id.encode() + b"\0"
    data = layout.pack(Opcode.MESSAGE, layout.size - 9, channel, 0, log_time, log_time, 0x0100,
                       sec, nanosec, len(frame), frame, *values)
    return np.frombuffer(data, dtype=np.uint8).reshape(1, layout.size)


def _record(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


# --- writer ------------------------------------------------------------------------------------
class _ChunkedFile:
    """An MCAP file written record by record: chunks, indexes and summary, no buffering."""

    def __init__(self, path: Path, profile: str, library: str, chunk_size: int, fsync: bool):
        self.path = path
        self.chunk_size = int(chunk_size)
        self._fsync = fsync
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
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
        self._chunk_times: list[np.ndarray] = []
        self._chunk_index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.chunk_start_time = 0
        self._chunk_end_time = 0
        self._chunk_min_time: int | None = None
        self._chunk_indexes = bytearray()       # serialized ChunkIndex records (summary)
        self._metadata_indexes = bytearray()
        self._emit(MAGIC + _record(Header(profile=profile, library=library)))

    def _emit(self, data: bytes, sync: bool = False) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
            if sync and self._fsync:
                os.fsync(self._fd)
        except OSError as exc:
            raise OSError(exc.errno, f"writing MCAP file {self.path}: {exc.strerror}") from None
        self.offset += len(data)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, name=name, encoding=encoding, data=data)
        self.schemas.append(schema)
        self._emit(_record(schema))
        return schema.id

    def add_channel(self, topic: str, schema_id: int, encoding: str, metadata: dict) -> int:
        channel = Channel(id=len(self.channels) + 1, topic=topic, message_encoding=encoding,
                          schema_id=schema_id, metadata=metadata)
        self.channels.append(channel)
        self._emit(_record(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = _record(Metadata(name=name, metadata=data))
        self._metadata_indexes += _record(MetadataIndex(offset=self.offset, length=len(record),
                                                        name=name))
        self.metadata_count += 1
        self._emit(record, sync=True)

    def add_records(self, block: np.ndarray, log_times: np.ndarray,
                    layout: list[tuple[int, int]]) -> None:
        """Append rows of message records to the open chunk. ``block`` is (n, row bytes);
        ``layout`` lists (channel id, offset within a row) of the messages of each row."""
        n = len(block)
        if n == 0:
            return
        if not self._chunk:
            self.chunk_start_time = int(log_times[0])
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
        chunk = _record(Chunk(compression="", data=data, message_start_time=self._chunk_min_time,
                              message_end_time=self._chunk_end_time,
                              uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)))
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
        self._chunk_indexes += _record(ChunkIndex(
            message_start_time=self._chunk_min_time, message_end_time=self._chunk_end_time,
            chunk_start_offset=chunk_offset, chunk_length=len(chunk),
            message_index_offsets=index_offsets, message_index_length=len(index_bytes),
            compression="", compressed_size=len(data), uncompressed_size=len(data)))
        self._emit(chunk + index_bytes, sync=True)
        self.chunk_count += 1
        self._chunk.clear()
        self._chunk_index.clear()
        self.chunk_bytes = 0
        self._chunk_end_time = 0
        self._chunk_min_time = None

    def close(self) -> None:
        """Last chunk, data end, summary (schemas, channels, statistics, indexes), footer."""
        self.finish_chunk()
        self._emit(_record(DataEnd(data_section_crc=0)))
        summary_start = self.offset
        groups = [(Opcode.SCHEMA, b"".join(_record(s) for s in self.schemas)),
                  (Opcode.CHANNEL, b"".join(_record(c) for c in self.channels)),
                  (Opcode.STATISTICS, _record(Statistics(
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
                offsets += _record(SummaryOffset(group_opcode=opcode, group_start=position,
                                                 group_length=len(data)))
                summary += data
                position += len(data)
        summary_offset_start = position
        summary += offsets
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), zlib.crc32(summary))
        footer = _record(Footer(summary_start=summary_start,
                                summary_offset_start=summary_offset_start, summary_crc=crc))
        self._emit(bytes(summary) + footer + MAGIC, sync=True)
        os.close(self._fd)
        self._fd = -1

    def abandon(self) -> None:
        """Close the descriptor without a summary (the file stays readable by ``read_run``)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"parameter value {value!r} of type {type(value).__name__} is not JSON")


class McapRecorder:
    """Streams ``Samples`` into an MCAP file that rosbag2 Jazzy, Foxglove and rosbags read.

    ``topics`` maps the recorded basenames (a subset of ``topics.RECORDED_TOPICS``) to the
    fully qualified names written in the file; default ``/wrench``, ``/ball_pose``,
    ``/socket_pose``, ``/excitation``. With ``excitation_from_samples=False`` the excitation topic
    is recorded only through ``write_excitation`` (the node's input as received).

    A chunk is written when it reaches ``chunk_size`` bytes (it may exceed that by less than one
    sample) or spans ``chunk_duration`` seconds of log time, at sample boundaries. ``close()`` is
    idempotent; called from a signal handler during ``write`` it takes effect when ``write``
    returns. Calls from several threads are serialised by a lock.
    """

    def __init__(self, path, parameters: dict | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 chunk_duration: float = DEFAULT_CHUNK_DURATION,
                 topics: Mapping[str, str] | None = None,
                 excitation_from_samples: bool = True, fsync: bool = False):
        self.path = Path(path)
        names = dict(topics) if topics is not None else {b: "/" + b for b in T.RECORDED_TOPICS}
        for base, name in names.items():
            if base not in T.RECORDED_TOPICS:
                raise ValueError(f"{self.path}: cannot record topic {base!r}; "
                                 f"recordable topics are {T.RECORDED_TOPICS}")
            if not name.startswith("/") or T.basename(name) != base:
                raise ValueError(f"{self.path}: recorded name {name!r} for {base!r} must be fully "
                                 f"qualified and end in /{base}")
        if chunk_size <= 0 or chunk_duration <= 0:
            raise ValueError(f"{self.path}: chunk_size and chunk_duration must be positive")
        self._names = names
        self._chunk_ns = int(round(chunk_duration * 1e9))
        self._excitation_from_samples = excitation_from_samples
        self._closed = False
        self._lock = threading.RLock()
        self._busy = False
        self._close_pending = False
        self._flushed = 0
        self._file = _ChunkedFile(self.path, "ros2", LIBRARY, chunk_size, fsync)
        try:
            project = {"format_version": "1", "package_version": _PACKAGE_VERSION}
            if parameters is not None:
                project["parameters"] = json.dumps(parameters, default=_json_default)
            self._file.add_metadata(METADATA_NAME, project)
            schema_ids: dict[str, int] = {}
            self._channels: dict[str, int] = {}
            for base in T.RECORDED_TOPICS:
                if base not in names:
                    continue
                spec = T.TOPICS[base]
                if spec.type not in schema_ids:
                    schema_ids[spec.type] = self._file.add_schema(
                        spec.type, "ros2msg", DEFINITIONS[spec.type].encode())
                self._channels[base] = self._file.add_channel(
                    names[base], schema_ids[spec.type], "cdr",
                    {"offered_qos_profiles": qos_to_yaml([spec.qos]),
                     "topic_type_hash": TYPE_HASHES[spec.type]})
            # after the channels: a file cut off before close() still lists its topics here
            self._file.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
        except BaseException:
            self._file.abandon()
            raise

    # -- state --
    @property
    def message_count(self) -> int:
        """Messages accepted so far."""
        return self._file.message_count

    @property
    def flushed_message_count(self) -> int:
        """Messages in chunks already written to the file (what survives a SIGKILL)."""
        return self._flushed

    @property
    def closed(self) -> bool:
        return self._closed

    # -- writing --
    def write(self, samples: Samples) -> dict[str, np.ndarray]:
        """Record wrench, ball_pose, socket_pose (and excitation) of every sample of a block.

        Returns what ``cdr_payloads(samples)`` would, cut from the records just written (the node
        publishes these bytes: one serialization for the file and the wire)."""
        self._check_open()
        n = len(samples)
        if n == 0:
            return cdr_payloads(samples)
        log_times = T.stamp_ns(samples.t)
        if log_times[0] < 0 or (n > 1 and np.any(np.diff(log_times) < 0)):
            raise ValueError(f"{self.path}: sample times must be >= 0 and non-decreasing "
                             f"(block from t = {samples.t[0]} s)")
        values = T.message_values(samples)
        parts, layout, offset, payloads = [], [], 0, {}
        for base in T.RECORDED_TOPICS:
            if base not in self._channels or (base == T.EXCITATION
                                              and not self._excitation_from_samples):
                continue
            block = _message_records(self._channels[base], T.TOPICS[base].frame_id, log_times,
                                     log_times, values[base])
            parts.append(block)
            payloads[base] = block[:, _RECORD_HEADER:]
            layout.append((self._channels[base], offset))
            offset += block.shape[1]
        if parts:
            self._append(np.hstack(parts), log_times, layout)
        if all(base in payloads for base in T.SAMPLE_TOPICS):
            return {base: payloads[base] for base in T.SAMPLE_TOPICS}
        return cdr_payloads(samples)

    def write_excitation(self, log_time_ns: int, vector, *, stamp_ns: int | None = None,
                         frame_id: str = T.WORLD_FRAME) -> None:
        """Record one geometry_msgs/Vector3Stamped on the excitation topic (e.g. the node's input
        as received): log time and stamp in integer nanoseconds (stamp defaults to log time)."""
        self._check_open()
        if T.EXCITATION not in self._channels:
            raise ValueError(f"{self.path}: the excitation topic is not recorded")
        log = np.array([int(log_time_ns)], dtype=np.int64)
        if log[0] < 0:
            raise ValueError(f"{self.path}: negative log time {log_time_ns} ns")
        stamp = log if stamp_ns is None else np.array([int(stamp_ns)], dtype=np.int64)
        value = np.asarray(vector, dtype=np.float64).reshape(1, 3)
        block = _message_records(self._channels[T.EXCITATION], frame_id, stamp, log, value)
        self._append(block, log, [(self._channels[T.EXCITATION], 0)])

    def _append(self, block: np.ndarray, log_times: np.ndarray, layout) -> None:
        with self._lock:
            self._check_open()
            self._busy = True
            try:
                self._append_chunked(block, log_times, layout)
            finally:
                self._busy = False
            if self._close_pending:
                self.close()

    def _append_chunked(self, block: np.ndarray, log_times: np.ndarray, layout) -> None:
        """Add rows to chunks, finishing each at the size or time bound (at row boundaries)."""
        f, n, i = self._file, len(block), 0
        row = block.shape[1]
        while i < n:
            if not f.chunk_bytes:
                f.chunk_start_time = int(log_times[i])
            room = max(1, -(-(f.chunk_size - f.chunk_bytes) // row))
            until = int(np.searchsorted(log_times, f.chunk_start_time + self._chunk_ns,
                                        side="right"))
            j = min(n, i + room, max(until, i + 1))
            f.add_records(block[i:j], log_times[i:j], layout)
            i = j
            if (i < n or f.chunk_bytes >= f.chunk_size
                    or int(log_times[i - 1]) - f.chunk_start_time >= self._chunk_ns):
                f.finish_chunk()
                self._flushed = f.message_count

    def flush(self) -> None:
        """Write the open chunk now (smaller chunks; use for a pause in the data)."""
        with self._lock:
            self._check_open()
            self._busy = True
            try:
                self._file.finish_chunk()
                self._flushed = self._file.message_count
            finally:
                self._busy = False
            if self._close_pending:
                self.close()

    def close(self) -> None:
        """Finish the file: last chunk, final rosbag2 metadata, summary and footer. Idempotent."""
        with self._lock:                        # re-entrant: a signal handler in write() gets it
            if self._closed:
                return
            if self._busy:                      # called from a signal handler inside write()
                self._close_pending = True
                return
            self._closed = True
            f = self._file
            try:
                f.finish_chunk()
                self._flushed = f.message_count
                f.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
                f.close()
            finally:
                f.abandon()

    def _check_open(self) -> None:
        if self._closed or self._close_pending:
            raise ValueError(f"MCAP recording {self.path} is closed")

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- rosbag2 bag metadata --
    def _rosbag2_metadata(self) -> str:
        """rosbag2 BagMetadata (version 9) as its ``rosbag2`` metadata record holds it."""
        f = self._file
        counts = f.channel_counts
        start = f.start_time if f.start_time is not None else INFINITE_NS
        duration = (f.end_time - start) if f.start_time is not None else 0
        total = f.message_count
        topics = []
        for base, channel in self._channels.items():
            spec = T.TOPICS[base]
            topics.append({"topic_metadata": {
                "name": self._names[base], "type": spec.type, "serialization_format": "cdr",
                "offered_qos_profiles": _qos_metadata_list(spec.qos),
                "type_description_hash": TYPE_HASHES[spec.type]},
                "message_count": counts.get(channel, 0)})
        meta = {"version": ROSBAG2_METADATA_VERSION, "storage_identifier": "mcap",
                "duration": {"nanoseconds": duration},
                "starting_time": {"nanoseconds_since_epoch": start},
                "message_count": total, "topics_with_message_count": topics,
                "compression_format": "", "compression_mode": "",
                "relative_file_paths": [self.path.name],
                "files": [{"path": self.path.name,
                           "starting_time": {"nanoseconds_since_epoch": start},
                           "duration": {"nanoseconds": duration}, "message_count": total}],
                "custom_data": {}, "ros_distro": ROS_DISTRO}
        return yaml.safe_dump(meta, sort_keys=False)


# --- reading -----------------------------------------------------------------------------------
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


class _Scan:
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
                out.append((channel, log_time, publish_time, bytes(view[body + _MSG_HEAD:pos])))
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
    scan = _Scan(path)
    wanted = None if topics is None else set(topics)
    for channel, log_time, publish_time, data in scan.records():
        info = scan.channels[channel]
        if wanted is None or info.topic in wanted or T.basename(info.topic) in wanted:
            yield RawMessage(info, log_time, publish_time, data)


def read_channels(path) -> dict[int, ChannelInfo]:
    """The channels of a recording (from the data section, so truncated files work too)."""
    scan = _Scan(path)
    for _ in scan.records():
        pass
    return scan.channels


@dataclass(frozen=True)
class RecordedRun:
    """A recording as arrays on the timeline of ``ball_pose`` (world axes, SI).

    Other series are matched to ``ball_pose`` by header stamp (samples published together share
    it); a topic stamped otherwise (an external excitation input) is held from its last message by
    log time. Missing values are NaN. ``force``/``torque`` are rotated from the wrench frame
    (``socket``) to world axes when ``socket_pose`` is present (``force_frame`` says which).
    """

    t: np.ndarray                       # (N,) log time of ball_pose [s]
    ball_position: np.ndarray           # (N, 3)
    ball_orientation: np.ndarray        # (N, 4) x, y, z, w
    socket_position: np.ndarray | None  # (N, 3)
    socket_orientation: np.ndarray | None
    excitation: np.ndarray | None       # (N, 3)
    force: np.ndarray | None            # (N, 3) on the ball
    torque: np.ndarray | None           # (N, 3) on the ball about its centre
    force_frame: str | None             # 'world' after rotation, else the recorded frame_id
    stamp: np.ndarray                   # (N,) header stamps of ball_pose [ns]
    parameters: dict | None             # the run's parameters, if the recorder stored them
    topics: dict[str, int]              # recorded topic name -> message count (as read)
    truncated: bool                     # True when the file had no summary/footer

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _typestore(scan: _Scan, channel: ChannelInfo):
    """A rosbags typestore with the channel's type as its schema defines it (Jazzy if none)."""
    if channel.schema_encoding == "ros2msg" and channel.schema_data:
        store = get_typestore(Stores.EMPTY)
        try:
            store.register(get_types_from_msg(channel.schema_data.decode(), channel.type))
        except Exception as exc:                # rosbags raises its own parser errors
            raise ValueError(f"{scan.path}: topic {channel.topic}: cannot parse the ros2msg "
                             f"schema of {channel.type}: {exc}") from None
        return store
    return get_typestore(Stores.ROS2_JAZZY)


def _decode_topic(scan: _Scan, channel: ChannelInfo, messages: list, expected: str):
    """(log times, stamps, values, frame_id) of one topic, decoded with rosbags."""
    if channel.type != expected:
        raise ValueError(f"{scan.path}: topic {channel.topic} has type {channel.type!r}, "
                         f"expected {expected}")
    if channel.message_encoding != "cdr":
        raise ValueError(f"{scan.path}: topic {channel.topic} is encoded "
                         f"{channel.message_encoding!r}, expected cdr")
    deserialize = _typestore(scan, channel).deserialize_cdr
    logs = np.fromiter((m[1] for m in messages), dtype=np.int64, count=len(messages))
    stamps = np.empty(len(messages), dtype=np.int64)
    width = 7 if expected == T.POSE_STAMPED else 6 if expected == T.WRENCH_STAMPED else 3
    values = np.empty((len(messages), width))
    frame = None
    for k, m in enumerate(messages):
        try:
            msg = deserialize(m[3], expected)
        except Exception as exc:                # rosbags raises plain errors on bad CDR
            raise ValueError(f"{scan.path}: topic {channel.topic}: message {k} at log time "
                             f"{m[1]} ns does not decode as {expected}: {exc}") from None
        stamps[k] = T.join_stamp(msg.header.stamp)
        frame = msg.header.frame_id
        if expected == T.POSE_STAMPED:
            p, q = msg.pose.position, msg.pose.orientation
            values[k] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        elif expected == T.WRENCH_STAMPED:
            f, tq = msg.wrench.force, msg.wrench.torque
            values[k] = (f.x, f.y, f.z, tq.x, tq.y, tq.z)
        else:
            v = msg.vector
            values[k] = (v.x, v.y, v.z)
    order = np.argsort(logs, kind="stable")
    return logs[order], stamps[order], values[order], frame


def _align(base_log, base_stamp, logs, stamps, values, per_sample: bool) -> np.ndarray:
    """``values`` on the base timeline: a per-sample topic by exact header-stamp match (NaN where
    its message is missing); an input topic (sparse, its own timing) held by log time."""
    out = np.full((len(base_log), values.shape[1]), np.nan)
    if len(logs) == 0:
        return out
    if per_sample:
        order = np.argsort(stamps, kind="stable")
        s_sorted = stamps[order]
        pos = np.clip(np.searchsorted(s_sorted, base_stamp), 0, len(s_sorted) - 1)
        hit = s_sorted[pos] == base_stamp
        out[hit] = values[order[pos[hit]]]
        return out
    idx = np.searchsorted(logs, base_log, side="right") - 1
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def read_run(path) -> RecordedRun:
    """Read a recording of this package (or any recording of the node's topics) into arrays."""
    scan = _Scan(path)
    by_channel: dict[int, list] = {}
    for m in scan.records():
        by_channel.setdefault(m[0], []).append(m)
    counts = {info.topic: len(by_channel.get(info.id, ())) for info in scan.channels.values()}
    expected = {T.WRENCH: T.WRENCH_STAMPED, T.BALL_POSE: T.POSE_STAMPED,
                T.SOCKET_POSE: T.POSE_STAMPED, T.EXCITATION: T.VECTOR3_STAMPED}
    candidates: dict[str, list[ChannelInfo]] = {}
    for info in scan.channels.values():
        if T.basename(info.topic) in expected:
            candidates.setdefault(T.basename(info.topic), []).append(info)
    found: dict[str, ChannelInfo] = {}
    for base, infos in candidates.items():
        used = [info for info in infos if info.id in by_channel]
        if len(used) > 1:
            raise ValueError(f"{scan.path}: topics {', '.join(i.topic for i in used)} all end "
                             f"in /{base}; cannot tell which one to read")
        found[base] = (used or infos)[0]
    if T.BALL_POSE not in found:
        raise ValueError(f"{scan.path}: no */{T.BALL_POSE} topic; "
                         f"topics: {sorted(i.topic for i in scan.channels.values()) or 'none'}")
    series = {base: _decode_topic(scan, info, by_channel.get(info.id, []), expected[base])
              for base, info in found.items()}
    base_log, base_stamp, ball, _ = series[T.BALL_POSE]
    aligned = {base: _align(base_log, base_stamp, *series[base][:3], base in T.SAMPLE_TOPICS)
               for base in series if base != T.BALL_POSE}
    n = len(base_log)
    per_sample = [a for base, a in aligned.items() if base in T.SAMPLE_TOPICS]
    if not scan.complete and per_sample:        # drop a tail sample cut off between chunks
        complete = np.all([~np.isnan(a).any(axis=1) for a in per_sample], axis=0)
        n = int(np.nonzero(complete)[0][-1]) + 1 if complete.any() else 0
    socket = aligned.get(T.SOCKET_POSE)
    wrench = aligned.get(T.WRENCH)
    force = torque = force_frame = None
    if wrench is not None:
        force, torque = wrench[:n, :3], wrench[:n, 3:]
        force_frame = series[T.WRENCH][3]
        if force_frame == T.SOCKET_FRAME and socket is not None:
            force = T.from_socket_axes(force, socket[:n, 3:])
            torque = T.from_socket_axes(torque, socket[:n, 3:])
            force_frame = T.WORLD_FRAME
    project = scan.metadata.get(METADATA_NAME, {})
    try:
        parameters = json.loads(project["parameters"]) if "parameters" in project else None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{scan.path}: metadata {METADATA_NAME}/parameters is not JSON: "
                         f"{exc}") from None
    excitation = aligned.get(T.EXCITATION)
    return RecordedRun(
        t=base_log[:n] / 1e9, ball_position=ball[:n, :3], ball_orientation=ball[:n, 3:],
        socket_position=None if socket is None else socket[:n, :3],
        socket_orientation=None if socket is None else socket[:n, 3:],
        excitation=None if excitation is None else excitation[:n],
        force=force, torque=torque, force_frame=force_frame, stamp=base_stamp[:n],
        parameters=parameters, topics=counts, truncated=not scan.complete)
