"""``read_run``: a recording as arrays on the timeline of ``ball_pose`` (``RecordedRun``).

Streaming and vectorised: the file is read chunk by chunk (``reader.Scan``), and each chunk's
messages of a sample topic are decoded at once with a numpy structured dtype over their MCAP
Message records (``cdr.record_dtype``), which holds for every little-endian CDR ``*Stamped``
message with one frame id per chunk, whoever wrote it. Memory is the arrays returned plus one
chunk. Messages of another layout (big-endian CDR, a frame id that changes within a chunk, a
schema that defines the type differently from Jazzy's) are decoded one by one with rosbags, with
the typestore built from the schema recorded in the file. Only the topics ``read_run`` returns are
decoded.
"""
from __future__ import annotations

import functools
import json
import math
import struct
from dataclasses import dataclass

import numpy as np

from ..interface import topics as T
from ..interface.msgdefs import DEFINITIONS, jazzy_typestore
from .cdr import FRAME_LEN_OFFSET, RECORD_HEADER, record_dtype
from .layout import METADATA_NAME
from .reader import ChannelInfo, ChunkData, LostChunk, Scan

__all__ = ["RecordedRun", "read_run"]

_EXPECTED = {T.WRENCH: T.WRENCH_STAMPED, T.BALL_POSE: T.POSE_STAMPED,
             T.SOCKET_POSE: T.POSE_STAMPED, T.EXCITATION: T.VECTOR3_STAMPED}
_WIDTH = {T.POSE_STAMPED: 7, T.WRENCH_STAMPED: 6, T.VECTOR3_STAMPED: 3}
_RECORD = struct.Struct("<BQHIQQ")          # opcode, length, channel, sequence, log, publish


@dataclass(frozen=True)
class RecordedRun:
    """A recording as arrays on the timeline of ``ball_pose`` (world axes, SI).

    Other series are matched to ``ball_pose`` by header stamp (samples published together share
    it); a topic stamped otherwise (an external excitation input) is held from its last message by
    log time. Missing values are NaN. ``force``/``torque`` are rotated from the wrench frame
    (``socket``) to world axes when ``socket_pose`` is present (``force_frame`` says which).
    ``lost`` lists the damaged chunks that were skipped (their samples are absent).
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
    lost: tuple[LostChunk, ...] = ()    # damaged chunks skipped, in file order

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def lost_chunks(self) -> int:
        """How many damaged chunks were skipped."""
        return len(self.lost)

    @property
    def lost_messages(self) -> int | None:
        """Messages (all topics) in the skipped chunks, from their message indexes; None when a
        skipped chunk's count is unknown."""
        counts = [c.messages for c in self.lost]
        return None if None in counts else sum(counts)


@functools.lru_cache(maxsize=32)
def _schema_store(type_name: str, schema: bytes):
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg   # only for foreign schemas
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema.decode(), type_name))
    return store


def _typestore(scan: Scan, channel: ChannelInfo):
    """A rosbags typestore with the channel's type as its schema defines it (Jazzy if none)."""
    if channel.schema_encoding == "ros2msg" and channel.schema_data:
        try:
            return _schema_store(channel.type, channel.schema_data)
        except Exception as exc:                # rosbags raises its own parser errors
            raise ValueError(f"{scan.path}: topic {channel.topic}: cannot parse the ros2msg "
                             f"schema of {channel.type}: {exc}") from None
    return jazzy_typestore()


def _standard(scan: Scan, channel: ChannelInfo) -> bool:
    """Does the channel's schema define its type as Jazzy does (so the fixed layout holds)?"""
    if channel.schema_encoding != "ros2msg" or not channel.schema_data:
        return True                             # decoded as Jazzy's type either way
    if channel.schema_data == DEFINITIONS.get(channel.type, "").encode():
        return True
    try:
        return (_typestore(scan, channel).hash_rihs01(channel.type)
                == jazzy_typestore().hash_rihs01(channel.type))
    except Exception:                           # unparsable: the rosbags path reports it
        return False


def _fast(data, offsets: np.ndarray, channel: int, width: int):
    """(structured records, frame id) of little-endian CDR records at ``offsets`` with one frame
    id (a view, no copy where the records are evenly spaced); None when any record does not fit
    that layout."""
    o0, size = int(offsets[0]), len(data)
    if o0 + FRAME_LEN_OFFSET + 4 > size:
        return None
    (flen,) = struct.unpack_from("<I", data, o0 + FRAME_LEN_OFFSET)
    first = o0 + FRAME_LEN_OFFSET + 4
    if not 0 < flen <= size - first or data[first + flen - 1] != 0:
        return None
    try:
        frame = bytes(data[first:first + flen - 1]).decode()
    except UnicodeDecodeError:
        return None
    dtype, frame_bytes = record_dtype(frame, width)
    if len(frame_bytes) != flen or int(offsets[-1]) + dtype.itemsize > size:
        return None
    steps = np.diff(offsets)
    stride = int(steps[0]) if len(steps) else dtype.itemsize
    if stride >= dtype.itemsize and np.all(steps == stride):
        rec = np.ndarray((len(offsets),), dtype=dtype, buffer=data, offset=o0, strides=(stride,))
        raw = np.ndarray((len(offsets), dtype.itemsize), dtype=np.uint8, buffer=data, offset=o0,
                         strides=(stride, 1))
    else:
        raw = np.frombuffer(data, dtype=np.uint8)[offsets[:, None] + np.arange(dtype.itemsize)]
        rec = raw.view(dtype).ravel()
    # Every byte but sequence, times and stamp is the same in each record of this layout:
    # opcode, length, channel | CDR header | frame id length, frame id (and the padding).
    template = _template(dtype, frame_bytes, channel)
    head = FRAME_LEN_OFFSET - 8
    if not (np.array_equal(raw[:, :11], np.broadcast_to(template[:11], (len(raw), 11)))
            and np.array_equal(raw[:, RECORD_HEADER:head],
                               np.broadcast_to(template[RECORD_HEADER:head],
                                               (len(raw), head - RECORD_HEADER)))
            and np.array_equal(raw[:, FRAME_LEN_OFFSET:FRAME_LEN_OFFSET + 4 + flen],
                               np.broadcast_to(template[FRAME_LEN_OFFSET:FRAME_LEN_OFFSET + 4
                                                        + flen], (len(raw), 4 + flen)))):
        return None
    return rec, frame


@functools.lru_cache(maxsize=64)
def _template(dtype: np.dtype, frame_bytes: bytes, channel: int) -> np.ndarray:
    row = np.zeros(1, dtype=dtype)
    row["opcode"] = 5
    row["length"] = dtype.itemsize - 9
    row["channel"] = channel
    row["encapsulation"] = 0x0100
    row["frame_len"] = len(frame_bytes)
    row["frame"] = frame_bytes
    return row.view(np.uint8).copy()


class _Series:
    """One channel's decoded messages, gathered chunk by chunk into arrays preallocated from
    the file's statistics (or grown by doubling when the count is unknown)."""

    def __init__(self, scan: Scan, info: ChannelInfo, expected: str, role: str,
                 capacity: int | None):
        self.scan, self.info, self.expected, self.role = scan, info, expected, role
        self.width = _WIDTH[expected]
        self.error = None
        if info.type != expected:
            self.error = (f"{scan.path}: topic {info.topic} has type {info.type!r}, "
                          f"expected {expected}")
        elif info.message_encoding != "cdr":
            self.error = (f"{scan.path}: topic {info.topic} is encoded "
                          f"{info.message_encoding!r}, expected cdr")
        self.standard = self.error is None and _standard(scan, info)
        # per-sample topics are matched by stamp, held ones by log time: keep what is needed
        self.keep_logs = role != "sample"
        self.keep_stamps = role != "held"
        self.frame = None
        self.count = 0                              # messages decoded so far
        self.n = 0                                  # messages kept
        self.full = None
        if capacity:
            self.full = (np.empty(capacity, dtype=np.int64) if self.keep_logs else None,
                         np.empty(capacity, dtype=np.int64) if self.keep_stamps else None,
                         np.empty((capacity, self.width)))

    def add(self, data, offsets: np.ndarray, lo: float | None, hi: float | None) -> None:
        if self.error is not None or len(offsets) == 0:
            return
        got = _fast(data, offsets, self.info.id, self.width) if self.standard else None
        if got is not None:
            rec, frame = got
            logs, values = rec["log_time"], rec["values"]
            stamps = rec["sec"], rec["nanosec"]
        else:
            logs, stamps, values, frame = self._slow(data, offsets)
        self.count += len(logs)
        keep = None
        if lo is not None or hi is not None:
            keep = _in_window(logs, lo, hi)
            if keep.all():
                keep = None
        k = len(logs) if keep is None else int(keep.sum())
        if k == 0:
            return
        self.frame = frame
        sel = (lambda a: a) if keep is None else (lambda a: a[keep])
        if self.full is None or self.n + k > len(self.full[2]):
            self._grow(self.n + k)
        logs_out, stamps_out, values_out = (None if a is None else a[self.n:self.n + k]
                                            for a in self.full)
        if logs_out is not None:
            logs_out[:] = sel(logs)
        if stamps_out is not None:
            if isinstance(stamps, tuple):
                np.multiply(sel(stamps[0]), 1_000_000_000, out=stamps_out, dtype=np.int64)
                stamps_out += sel(stamps[1])
            else:
                stamps_out[:] = sel(stamps)
        values_out[:] = sel(values)
        self.n += k

    def _grow(self, needed: int) -> None:
        """Room for ``needed`` messages: double (the old arrays are freed, large arrays are
        mapped memory, so the process gives it back)."""
        capacity = max(needed, 2 * (0 if self.full is None else len(self.full[2])), 65536)
        new = (np.empty(capacity, dtype=np.int64) if self.keep_logs else None,
               np.empty(capacity, dtype=np.int64) if self.keep_stamps else None,
               np.empty((capacity, self.width)))
        if self.full is not None:
            for old, fresh in zip(self.full, new):
                if old is not None:
                    fresh[:self.n] = old[:self.n]
        self.full = new

    def _slow(self, data, offsets: np.ndarray):
        """One message at a time with rosbags (foreign layouts)."""
        deserialize = _typestore(self.scan, self.info).deserialize_cdr
        n = len(offsets)
        logs, stamps = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        values = np.empty((n, self.width))
        frame = None
        expected = self.expected
        for k, offset in enumerate(offsets.tolist()):
            _, length, _, _, log, _ = _RECORD.unpack_from(data, offset)
            logs[k] = log
            try:
                msg = deserialize(bytes(data[offset + RECORD_HEADER:offset + 9 + length]),
                                  expected)
            except Exception as exc:                # rosbags raises plain errors on bad CDR
                raise ValueError(f"{self.scan.path}: topic {self.info.topic}: message "
                                 f"{self.count + k} at log time {log} ns does not decode as "
                                 f"{expected}: {exc}") from None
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
        return logs, stamps, values, frame

    def arrays(self):
        """(log times, stamps, values, frame id) sorted by log time (stamps for per-sample
        topics, log times for held ones, both for the base; None for what was not kept)."""
        if self.error is not None:
            raise ValueError(self.error)
        if self.full is None:
            self.full = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64),
                         np.empty((0, self.width)))
        logs, stamps, values = (None if a is None else a[:self.n] for a in self.full)
        self.full = None
        if logs is not None and len(logs) > 1 and np.any(logs[1:] < logs[:-1]):
            order = np.argsort(logs, kind="stable")
            logs, values = logs[order], values[order]
            stamps = None if stamps is None else stamps[order]
        return logs, stamps, values, self.frame


def _align(base_log, base_stamp, logs, stamps, values, per_sample: bool) -> np.ndarray:
    """``values`` on the base timeline: a per-sample topic by exact header-stamp match (NaN where
    its message is missing); an input topic (sparse, its own timing) held by log time."""
    strictly_increasing = len(base_log) < 2 or bool(np.all(base_log[1:] > base_log[:-1]))
    if per_sample and np.array_equal(stamps, base_stamp) and (
            len(stamps) < 2 or np.all(stamps[1:] > stamps[:-1])):
        return values                           # the common case: one message per sample
    if not per_sample and strictly_increasing and np.array_equal(logs, base_log):
        return values
    out = np.full((len(base_log), values.shape[1]), np.nan)
    if len(values) == 0:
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


def _window(path, start, end) -> tuple[float | None, float | None]:
    for name, value in (("start", start), ("end", end)):
        if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise ValueError(f"{path}: window {name} must be a finite number of seconds, "
                             f"got {value!r}")
    if start is not None and end is not None and start > end:
        raise ValueError(f"{path}: window start {start} s is after its end {end} s")
    return (None if start is None else float(start)), (None if end is None else float(end))


def _log_times(data: bytes, offsets: np.ndarray) -> np.ndarray:
    raw = np.frombuffer(data, dtype=np.uint8)
    return raw[offsets[:, None] + np.arange(15, 23)].copy().view("<u8").ravel()


def read_run(path, start: float | None = None, end: float | None = None, *,
             topics: tuple[str, ...] | None = None) -> RecordedRun:
    """Read a recording of this package (or any recording of the node's topics) into arrays.

    ``start``/``end`` [s, on the scale of ``RecordedRun.t``, both included] read only the samples
    of that window: chunks outside it are not read when the file has its summary (the chunk
    index), and not decoded when it has none. The result equals the same slice of a full read.
    ``topics``: the basenames to decode (default all four; ``ball_pose`` always is), the others'
    series are None (e.g. no ``wrench``: no force or torque, and no time spent on them).
    """
    start, end = _window(path, start, end)
    wanted = set(_EXPECTED) if topics is None else {T.BALL_POSE, *topics} & set(_EXPECTED)
    scan = Scan(path)
    lo_ns = None if start is None else math.floor(start * 1e9) - 2
    hi_ns = None if end is None else math.ceil(end * 1e9) + 2
    series: dict[int, _Series] = {}
    counts: dict[int, int] = {}
    windowed = start is not None or end is not None

    def held(info: ChannelInfo) -> bool:
        base = T.basename(info.topic)
        return base in _EXPECTED and base not in T.SAMPLE_TOPICS

    for chunk in scan.chunks(lo_ns, hi_ns, held):
        _take_chunk(scan, chunk, series, counts, start, end, windowed, wanted)
    by_id = scan.channels
    topic_counts = {info.topic: counts.get(cid, 0) for cid, info in by_id.items()}
    candidates: dict[str, list[ChannelInfo]] = {}
    for info in by_id.values():
        if T.basename(info.topic) in wanted:
            candidates.setdefault(T.basename(info.topic), []).append(info)
    found: dict[str, ChannelInfo] = {}
    for base, infos in candidates.items():
        used = [info for info in infos if info.id in series and series[info.id].count]
        if len(used) > 1:
            raise ValueError(f"{scan.path}: topics {', '.join(i.topic for i in used)} all end "
                             f"in /{base}; cannot tell which one to read")
        found[base] = (used or infos)[0]
    if T.BALL_POSE not in found:
        raise ValueError(f"{scan.path}: no */{T.BALL_POSE} topic; "
                         f"topics: {sorted(i.topic for i in by_id.values()) or 'none'}")
    arrays = {}
    for base, info in found.items():
        s = series.get(info.id) or _Series(scan, info, _EXPECTED[base], _role(base), None)
        arrays[base] = s.arrays()
    series.clear()
    base_log, base_stamp, ball, _ = arrays[T.BALL_POSE]
    aligned = {base: _align(base_log, base_stamp, *arrays[base][:3], base in T.SAMPLE_TOPICS)
               for base in arrays if base != T.BALL_POSE}
    n = len(base_log)
    per_sample = [a for base, a in aligned.items() if base in T.SAMPLE_TOPICS]
    if not scan.complete and per_sample:        # drop a tail sample cut off between chunks
        complete = np.ones(n, dtype=bool)
        for a in per_sample:
            complete &= ~np.isnan(a).any(axis=1)
        n = int(np.nonzero(complete)[0][-1]) + 1 if complete.any() else 0
    socket = aligned.get(T.SOCKET_POSE)
    wrench = aligned.get(T.WRENCH)
    force = torque = force_frame = None
    if wrench is not None:
        force, torque = wrench[:n, :3], wrench[:n, 3:]
        force_frame = arrays[T.WRENCH][3]
        if force_frame == T.SOCKET_FRAME and socket is not None:
            _to_world_in_place(wrench[:n], socket[:n, 3:])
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
        parameters=parameters, topics=topic_counts, truncated=not scan.complete,
        lost=tuple(scan.lost))


def _take_chunk(scan: Scan, chunk: ChunkData, series: dict[int, _Series], counts: dict[int, int],
                start, end, windowed: bool, wanted: set[str]) -> None:
    """Decode a chunk's messages of the ``wanted`` sample topics into ``series``; count every topic."""
    inside = not windowed or ((start is None or chunk.start_time / 1e9 >= start)
                              and (end is None or chunk.end_time / 1e9 <= end))
    for cid, offsets in chunk.messages.items():
        info = scan.channels[cid]
        base = T.basename(info.topic)
        is_held = base in _EXPECTED and base not in T.SAMPLE_TOPICS
        if chunk.before_window and not is_held:
            continue
        if base in wanted:
            s = series.get(cid)
            if s is None:
                s = series[cid] = _Series(scan, info, _EXPECTED[base], _role(base),
                                          _capacity(scan, cid, windowed))
            # the base topic is cut to the window; the others are matched to it by stamp
            lo = start if base == T.BALL_POSE and not inside else None
            hi = end if (base == T.BALL_POSE or is_held) and not inside else None
            s.add(chunk.data, offsets, lo, hi)
        if not chunk.before_window:             # (its messages all precede the window)
            counts[cid] = counts.get(cid, 0) + (
                len(offsets) if inside else int(_in_window(_log_times(chunk.data, offsets), start, end).sum()))


def _to_world_in_place(wrench: np.ndarray, socket_orientation: np.ndarray,
                       block: int = 65536) -> None:
    """Rotate (N, 6) force/torque rows from socket to world axes, in place, in blocks (bounded
    temporaries; the array is the reader's own)."""
    for i in range(0, len(wrench), block):
        q = socket_orientation[i:i + block]
        wrench[i:i + block, :3] = T.from_socket_axes(wrench[i:i + block, :3], q)
        wrench[i:i + block, 3:] = T.from_socket_axes(wrench[i:i + block, 3:], q)


def _role(base: str) -> str:
    return "base" if base == T.BALL_POSE else "sample" if base in T.SAMPLE_TOPICS else "held"


def _capacity(scan: Scan, channel: int, windowed: bool) -> int | None:
    """The channel's message count from the statistics of a complete file (full reads)."""
    if windowed or not scan.complete or scan.statistics is None:
        return None
    return scan.statistics.channel_message_counts.get(channel) or None


def _in_window(log_times: np.ndarray, start: float | None, end: float | None) -> np.ndarray:
    """Which log times [ns] lie in the window [start, end] [s] (an open side: None)."""
    t = log_times / 1e9
    keep = np.ones(len(t), dtype=bool)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t <= end
    return keep
