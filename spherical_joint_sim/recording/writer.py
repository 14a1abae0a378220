"""``McapRecorder``: a run's samples streamed into an MCAP file as rosbag2 Jazzy's mcap storage
plugin writes it.

The record layout follows rosbag2: profile ``ros2``, schemas ``ros2msg`` with the full definition
text, ``cdr`` messages with log time = publish time = simulation time, channel metadata
``offered_qos_profiles`` (rosbag2 metadata version 9 YAML) and ``topic_type_hash``, ``rosbag2``
metadata records at open and close, then summary, statistics and chunk indexes (``mcapfile``).
The run's parameters go into the metadata record ``spherical_joint_sim`` (key ``parameters``, JSON of
the flat dotted-name map).
"""
from __future__ import annotations

import contextlib
import json
import struct
import threading
from pathlib import Path
from typing import Mapping

import numpy as np
from mcap.opcode import Opcode
import yaml

from ..core.parameters import flatten
from ..core.samples import Samples
from ..interface import topics as T
from ..interface.msgdefs import definition, type_hash
from .cdr import MESSAGE_HEAD, RECORD_HEADER, cdr_payloads, message_records
from .layout import (LIBRARY, METADATA_NAME, PACKAGE_VERSION, PARAMETER_CHANGE, ROS_DISTRO,
                     ROSBAG2_METADATA_VERSION)
from .mcapfile import ChunkedFile
from .qos import qos_to_data, qos_to_yaml

__all__ = ["McapRecorder", "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_DURATION",
           "DEFAULT_FIRST_CHUNK_SIZE", "METADATA_NAME"]

#: A chunk is closed once it holds this many bytes (plus at most one sample's messages) ...
DEFAULT_CHUNK_SIZE = 256 * 1024
#: ... or spans this much simulation time [s]: at 1 kHz a chunk is 0.5 s = 500 samples, ~210 kB.
DEFAULT_CHUNK_DURATION = 0.5
#: The first chunk's size bound [bytes]; each next chunk's doubles up to ``chunk_size`` (16, 32,
#: 64, 128, 256 KiB): a disk that holds less than one full chunk still gets a readable file.
DEFAULT_FIRST_CHUNK_SIZE = 16 * 1024
#: Topics recorded when the caller names them, from serialized messages (``write_message``).
OPTIONAL_TOPICS = (T.MARKERS,)
INFINITE_NS = T.INFINITE_NS


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"parameter value {value!r} of type {type(value).__name__} is not JSON")


class McapRecorder:
    """Streams ``Samples`` into an MCAP file that rosbag2 Jazzy, Foxglove and rosbags read.

    ``frames`` maps them to their header.frame_id (``topics.sample_frames``: the node passes its
    namespaced frames).
    ``topics`` maps the recorded basenames (a subset of ``topics.RECORDED_TOPICS``) to the
    fully qualified names written in the file; default ``/wrench``, ``/ball_pose``,
    ``/socket_pose``, ``/excitation``. With ``excitation_from_samples=False`` the excitation topic
    is recorded only through ``write_excitation`` (the node's input as received).

    A chunk is written when it reaches its size bound (it may exceed it by less than one sample;
    ``first_chunk_size`` for the first chunk, doubling with each chunk up to ``chunk_size``) or
    spans ``chunk_duration`` seconds of log time, at sample boundaries. ``close()`` is
    idempotent; called from a signal handler during ``write`` it takes effect when ``write``
    returns. Calls from several threads are serialised by a lock.

    A write error (a full disk) closes the recording: the part of a chunk that reached the file
    is cut off again, a summary is written if it fits, and one ``OSError`` naming the file says
    what is kept (``error`` keeps it). Later ``write`` calls raise ``ValueError`` (closed);
    ``close()`` does not raise again. ``stream``: write to this binary file object instead of
    opening ``path`` (its ``write``, ``flush``, ``truncate`` and ``close`` are used).
    """

    def __init__(self, path, parameters: dict | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 chunk_duration: float = DEFAULT_CHUNK_DURATION,
                 topics: Mapping[str, str] | None = None,
                 excitation_from_samples: bool = True, fsync: bool = False,
                 first_chunk_size: int = DEFAULT_FIRST_CHUNK_SIZE, stream=None,
                 frames: Mapping[str, str] | None = None):
        self.path = Path(path)
        self._frames = dict(frames) if frames is not None else T.sample_frames()
        names = dict(topics) if topics is not None else {b: "/" + b for b in T.RECORDED_TOPICS}
        for base, name in names.items():
            if base not in T.RECORDED_TOPICS + OPTIONAL_TOPICS:
                raise ValueError(f"{self.path}: cannot record topic {base!r}; "
                                 f"recordable topics are {T.RECORDED_TOPICS}")
            if not name.startswith("/") or T.basename(name) != base:
                raise ValueError(f"{self.path}: recorded name {name!r} for {base!r} must be fully "
                                 f"qualified and end in /{base}")
        if chunk_size <= 0 or chunk_duration <= 0 or first_chunk_size <= 0:
            raise ValueError(f"{self.path}: chunk_size, first_chunk_size and chunk_duration must "
                             f"be positive")
        self._names = names
        self._chunk_ns = int(round(chunk_duration * 1e9))
        self._excitation_from_samples = excitation_from_samples
        self._closed = False
        self._lock = threading.RLock()
        self._busy = False
        self._close_pending = False
        self._flushed = 0
        self._chunk_start = 0                   # log time of the open chunk's first message
        self.error: OSError | None = None
        self._file = ChunkedFile(self.path, "ros2", LIBRARY, chunk_size, fsync,
                                 first_chunk_size=first_chunk_size, stream=stream)
        try:
            project = {"format_version": "1", "package_version": PACKAGE_VERSION}
            if parameters is not None:                  # the one shape: flat dotted names
                project["parameters"] = json.dumps(flatten(parameters), default=_json_default)
            self._file.add_metadata(METADATA_NAME, project)
            schema_ids: dict[str, int] = {}
            self._channels: dict[str, int] = {}
            for base in T.RECORDED_TOPICS + OPTIONAL_TOPICS:
                if base not in names:
                    continue
                spec = T.TOPICS[base]
                if spec.type not in schema_ids:
                    schema_ids[spec.type] = self._file.add_schema(
                        spec.type, "ros2msg", definition(spec.type).encode())
                self._channels[base] = self._file.add_channel(
                    names[base], schema_ids[spec.type], "cdr",
                    {"offered_qos_profiles": qos_to_yaml([spec.qos]),
                     "topic_type_hash": type_hash(spec.type)})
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
    def samples_on_disk(self) -> int:
        """Samples (ball_pose messages) in the chunks that reached the file: what a kill or a write
        error (a full disk) keeps."""
        channel = self._channels.get(T.BALL_POSE)
        return self._file.committed_counts.get(channel, 0) if channel else 0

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
            return cdr_payloads(samples, self._frames)
        log_times = T.stamp_ns(samples.t)
        if log_times[0] < 0 or (n > 1 and np.any(np.diff(log_times) < 0)):
            raise ValueError(f"{self.path}: sample times must be >= 0 and non-decreasing "
                             f"(block from t = {samples.t[0]} s)")
        values = T.message_values(samples)
        parts, layout, offset, payloads = [], [], 0, {}
        for base in T.RECORDED_TOPICS:
            recorded = base in self._channels and (base != T.EXCITATION
                                                   or self._excitation_from_samples)
            if not recorded and base not in T.SAMPLE_TOPICS:
                continue
            # a sample topic left out of the file still gets its payload (channel id 0: not
            # part of the payload)
            block = message_records(self._channels[base] if recorded else 0, self._frames[base],
                                    log_times, log_times, values[base])
            payloads[base] = block[:, RECORD_HEADER:]
            if recorded:
                parts.append(block)
                layout.append((self._channels[base], offset))
                offset += block.shape[1]
        if parts:
            self._append(np.hstack(parts), log_times, layout)
        return {base: payloads[base] for base in T.SAMPLE_TOPICS}

    def write_message(self, base: str, log_time_ns: int, payload: bytes) -> None:
        """Record one serialized CDR message on an optional topic (``OPTIONAL_TOPICS``: the node's
        markers), log and publish time ``log_time_ns``."""
        self._check_open()
        if base not in OPTIONAL_TOPICS or base not in self._channels:
            raise ValueError(f"{self.path}: topic {base!r} is not recorded as a raw topic")
        log = int(log_time_ns)
        if log < 0:
            raise ValueError(f"{self.path}: negative log time {log_time_ns} ns")
        head = struct.pack("<BQHIQQ", Opcode.MESSAGE, MESSAGE_HEAD + len(payload),
                           self._channels[base], 0, log, log)
        row = np.frombuffer(head + bytes(payload), dtype=np.uint8).reshape(1, -1)
        self._append(row, np.array([log], dtype=np.int64), [(self._channels[base], 0)])

    def write_excitation(self, log_time_ns: int, vector, *, stamp_ns: int | None = None,
                         frame_id: str | None = None) -> None:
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
        block = message_records(self._channels[T.EXCITATION], frame_id or self._frames[T.EXCITATION],
                                stamp, log, value)
        self._append(block, log, [(self._channels[T.EXCITATION], 0)])

    def write_parameter_change(self, log_time_ns: int, changes: Mapping) -> None:
        """Record parameters changed while the run goes on, in force from ``log_time_ns`` (integer
        ns of the recording's log time) on: one Metadata record ``spherical_joint_sim.parameter_change``
        (keys ``log_time``, ``parameters``: JSON of the flat dotted names), written to the file at once
        (a killed run keeps it). rosbag2 and Foxglove skip metadata records they do not know;
        ``read_run`` returns them (``RecordedRun.parameter_changes``, ``parameters_at``)."""
        self._check_open()
        log = int(log_time_ns)
        if log < 0:
            raise ValueError(f"{self.path}: negative log time {log_time_ns} ns")
        flat = flatten(changes)
        if not flat:
            raise ValueError(f"{self.path}: a parameter change names no parameter")
        text = json.dumps(flat, default=_json_default)
        with self._writing():
            self._file.add_metadata(PARAMETER_CHANGE, {"log_time": str(log), "parameters": text})

    @contextlib.contextmanager
    def _writing(self):
        """One write to the file: serialised, a write error closes the recording (``_fail``), and a
        ``close()`` asked for meanwhile (a signal handler) happens after it."""
        with self._lock:
            self._check_open()
            self._busy = True
            try:
                yield
            except OSError as exc:
                self._fail(exc)
            finally:
                self._busy = False
            if self._close_pending:
                self.close()

    def _append(self, block: np.ndarray, log_times: np.ndarray, layout) -> None:
        with self._writing():
            self._append_chunked(block, log_times, layout)

    def _fail(self, exc: OSError) -> None:
        """A write failed: keep what is on disk (finished if there is room), raise one error."""
        self._closed = True
        self._close_pending = False
        f = self._file
        complete = f.salvage()
        self._flushed = f.message_count
        kept = (f"kept {f.message_count} messages in {f.chunk_count} chunks"
                + (", with summary" if complete else
                   " (no room for the summary: read_run reads them)"))
        self.error = OSError(exc.errno, f"{exc.strerror or exc}; recording closed, {kept}")
        raise self.error from None

    def _append_chunked(self, block: np.ndarray, log_times: np.ndarray, layout) -> None:
        """Add rows to chunks, finishing each at the size or time bound (at row boundaries)."""
        f, n, i = self._file, len(block), 0
        row = block.shape[1]
        while i < n:
            if not f.chunk_bytes:
                self._chunk_start = int(log_times[i])
            limit = f.chunk_limit
            room = max(1, -(-(limit - f.chunk_bytes) // row))
            until = int(np.searchsorted(log_times, self._chunk_start + self._chunk_ns,
                                        side="right"))
            j = min(n, i + room, max(until, i + 1))
            f.add_records(block[i:j], log_times[i:j], layout)
            i = j
            if (i < n or f.chunk_bytes >= limit
                    or int(log_times[i - 1]) - self._chunk_start >= self._chunk_ns):
                f.finish_chunk()
                self._flushed = f.message_count

    def flush(self) -> None:
        """Write the open chunk now (smaller chunks; use for a pause in the data)."""
        with self._writing():
            self._file.finish_chunk()
            self._flushed = self._file.message_count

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
            except OSError as exc:
                self._fail(exc)
            finally:
                f.abandon()

    def _check_open(self) -> None:
        if self.error is not None:
            raise ValueError(f"MCAP recording {self.path} is closed after a write error: "
                             f"{self.error.strerror}")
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
                "offered_qos_profiles": [qos_to_data(spec.qos)],
                "type_description_hash": type_hash(spec.type)},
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

