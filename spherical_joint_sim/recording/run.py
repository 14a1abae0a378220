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
from dataclasses import dataclass, field, replace

import numpy as np

from ..interface import topics as T
from ..interface.msgdefs import DEFINITIONS, jazzy_typestore
from .cdr import FRAME_LEN_OFFSET, RECORD_HEADER, record_dtype
from .layout import METADATA_NAME, PARAMETER_CHANGE
from .reader import ChannelInfo, ChunkData, LostChunk, Scan

__all__ = ["RecordedRun", "ParameterChange", "read_run"]

_EXPECTED = {T.WRENCH: T.WRENCH_STAMPED, T.BALL_POSE: T.POSE_STAMPED,
             T.SOCKET_POSE: T.POSE_STAMPED, T.EXCITATION: T.VECTOR3_STAMPED}
_WIDTH = {T.POSE_STAMPED: 7, T.WRENCH_STAMPED: 6, T.VECTOR3_STAMPED: 3}
_RECORD = struct.Struct("<BQHIQQ")          # opcode, length, channel, sequence, log, publish


@dataclass(frozen=True)
class ParameterChange:
    """Parameters changed while the run went on: in force from ``log_time`` [ns] (``time`` [s]) on."""

    time: float
    log_time: int
    values: dict                        # flat dotted names -> new values


@dataclass(frozen=True)
class RecordedRun:
    """A recording as arrays on the timeline of ``ball_pose`` (world axes, SI).

    Other series are matched to ``ball_pose`` by header stamp (samples published together share
    it); a topic stamped otherwise (an external excitation input) is held from its last message by
    log time. A sample whose message of a sample topic is not in the file is NaN there and counted in
    ``missing`` (never silently). ``force``/``torque`` are rotated from the wrench frame (``socket``)
    to world axes when ``socket_pose`` is present (``force_frame`` says which). ``lost`` lists the
    damaged chunks that were skipped (their samples are absent), ``repairs`` what the reader did not
    trust. ``parameters`` are those of the start, ``parameter_changes`` those changed while it ran
    (``parameters_at``, ``parameter_values``: the values in force).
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
    #: run-time parameter changes (``McapRecorder.write_parameter_change``), in time order
    parameter_changes: tuple[ParameterChange, ...] = ()
    #: per sample topic (basename): samples of the ball_pose timeline without its message (NaN there)
    missing: dict[str, int] = field(default_factory=dict)
    #: per sample topic: messages whose stamp matches no ball_pose sample (not in the arrays)
    unmatched: dict[str, int] = field(default_factory=dict)
    #: what the reader did not trust in the file and how it read on (e.g. an index that did not match)
    repairs: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def parameters_at(self, time: float) -> dict:
        """The parameters in force at ``time`` [s, the scale of ``t``]: those of the start with every
        change recorded at or before it applied (flat dotted names; {} when the file has none)."""
        values = dict(self.parameters or {})
        for change in self.parameter_changes:
            if change.time > time:
                break
            values.update(change.values)
        return values

    def parameter_values(self, name: str) -> np.ndarray | None:
        """The value of a numeric parameter in force at each sample (``(N,)``, or ``(N, k)`` for a
        vector); None when neither the start nor any change gives it."""
        steps = [(-math.inf, (self.parameters or {}).get(name))]
        steps += [(c.time, c.values[name]) for c in self.parameter_changes if name in c.values]
        steps = [(t, v) for t, v in steps if v is not None]
        if not steps:
            return None
        times = np.array([t for t, _ in steps])
        values = np.array([v for _, v in steps], dtype=float)
        at = np.searchsorted(times, self.t, side="right") - 1
        out = np.full((len(self.t),) + values.shape[1:], np.nan)
        out[at >= 0] = values[at[at >= 0]]
        return out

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
    """A rosbags typestore with the channel's type as its schema defines it (Jazzy's if it has
    none, or if its schema text of a Jazzy type does not parse: damaged, said in ``repairs``)."""
    if channel.schema_encoding == "ros2msg" and channel.schema_data:
        try:
            return _schema_store(channel.type, channel.schema_data)
        except Exception as exc:                # rosbags raises its own parser errors
            if channel.type not in DEFINITIONS:
                raise ValueError(f"{scan.path}: topic {channel.topic}: cannot parse the ros2msg "
                                 f"schema of {channel.type}: {exc}") from None
            note = (f"the schema of {channel.type} does not parse (damaged?); read as Jazzy "
                    "defines it")
            if note not in scan.repairs:
                scan.repairs.append(note)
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
        if not info.type and not info.schema_data:      # its schema record is missing (damaged)
            scan.repairs.append(f"topic {info.topic} has no schema record; read as {expected}")
            info = replace(info, type=expected, schema_encoding="ros2msg",
                           schema_data=DEFINITIONS[expected].encode())
            self.info = info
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

    def decode(self, data, offsets: np.ndarray):
        """(log times, stamps, values, frame id) of the records at ``offsets``; None when the
        channel is not of the expected type (``arrays`` says so); ValueError when a message does
        not decode."""
        if self.error is not None or len(offsets) == 0:
            return None
        got = _fast(data, offsets, self.info.id, self.width) if self.standard else None
        if got is None:
            try:
                return self._slow(data, offsets)
            except ValueError:
                # a Jazzy type whose recorded schema text is damaged: its messages may still be
                # Jazzy's layout (the same check as for any message of it)
                got = (_fast(data, offsets, self.info.id, self.width)
                       if not self.standard and self.info.type in DEFINITIONS else None)
                if got is None:
                    raise
                self.standard = True
                self.scan.repairs.append(f"topic {self.info.topic}: its messages do not decode by "
                                         "its recorded schema but do by Jazzy's (a damaged schema?)")
        rec, frame = got
        return rec["log_time"], (rec["sec"], rec["nanosec"]), rec["values"], frame

    def add(self, decoded, lo: float | None, hi: float | None) -> None:
        """Keep the ``decode``d messages with log times in [lo, hi] [s] (an open side: None)."""
        if decoded is None:
            return
        logs, stamps, values, frame = decoded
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
                raise ValueError(f"topic {self.info.topic}: the message at log time {log} ns "
                                 f"does not decode as {expected}: {exc}") from None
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


def _align(base_log, base_stamp, logs, stamps, values, per_sample: bool, windowed: bool = False):
    """(``values`` on the base timeline, which samples have their message (None: all), messages
    matching no sample): a per-sample topic by exact header-stamp match (NaN where its message is
    missing); an input topic (sparse, its own timing) held by log time (NaN before its first
    message, which is no missing message)."""
    strictly_increasing = len(base_log) < 2 or bool(np.all(base_log[1:] > base_log[:-1]))
    if per_sample and np.array_equal(stamps, base_stamp) and (
            len(stamps) < 2 or np.all(stamps[1:] > stamps[:-1])):
        return values, None, 0                  # the common case: one message per sample
    if not per_sample and strictly_increasing and np.array_equal(logs, base_log):
        return values, None, 0
    out = np.full((len(base_log), values.shape[1]), np.nan)
    if not per_sample:
        if len(values):
            idx = np.searchsorted(logs, base_log, side="right") - 1
            ok = idx >= 0
            out[ok] = values[idx[ok]]
        return out, None, 0
    if len(values) == 0:
        return out, np.zeros(len(base_log), dtype=bool), 0
    order = np.argsort(stamps, kind="stable")
    s_sorted = stamps[order]
    pos = np.clip(np.searchsorted(s_sorted, base_stamp), 0, len(s_sorted) - 1)
    hit = s_sorted[pos] == base_stamp
    out[hit] = values[order[pos[hit]]]
    # messages left out: each sample takes one; a window's edge chunks hold messages beyond it
    inside = len(stamps) if not (windowed and len(base_stamp)) else int(np.count_nonzero(
        (stamps >= base_stamp.min()) & (stamps <= base_stamp.max())))
    return out, hit, inside - int(np.count_nonzero(hit))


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
    found = _choose_topics(scan, series, wanted)
    arrays = {}
    for base, info in found.items():
        s = series.get(info.id) or _Series(scan, info, _EXPECTED[base], _role(base), None)
        arrays[base] = s.arrays()
    series.clear()
    base_log, base_stamp, ball, _ = arrays[T.BALL_POSE]
    aligned, hits, unmatched = {}, {}, {}
    for base in arrays:
        if base != T.BALL_POSE:
            aligned[base], hit, extra = _align(base_log, base_stamp, *arrays[base][:3],
                                               base in T.SAMPLE_TOPICS, windowed)
            if hit is not None:
                hits[base] = hit
            if extra:
                unmatched[base] = extra
    n = len(base_log)
    if not scan.complete and hits:              # drop a tail sample cut off between chunks
        whole = np.logical_and.reduce(list(hits.values()))
        n = int(np.nonzero(whole)[0][-1]) + 1 if whole.any() else 0
    missing = {base: int(np.count_nonzero(~hit[:n])) for base, hit in hits.items()
               if not hit[:n].all()}
    socket = aligned.get(T.SOCKET_POSE)
    wrench = aligned.get(T.WRENCH)
    force = torque = force_frame = None
    if wrench is not None:
        force, torque = wrench[:n, :3], wrench[:n, 3:]
        force_frame = arrays[T.WRENCH][3]
        if force_frame == T.SOCKET_FRAME and socket is not None:
            _to_world_in_place(wrench[:n], socket[:n, 3:])
            force_frame = T.WORLD_FRAME
    parameters, changes = _parameters(scan)
    excitation = aligned.get(T.EXCITATION)
    repairs = list(scan.repairs) + [f"{n} messages on channel {c}, which no channel record describes, "
                                    "were skipped" for c, n in scan.unknown.items()]
    return RecordedRun(
        t=base_log[:n] / 1e9, ball_position=ball[:n, :3], ball_orientation=ball[:n, 3:],
        socket_position=None if socket is None else socket[:n, :3],
        socket_orientation=None if socket is None else socket[:n, 3:],
        excitation=None if excitation is None else excitation[:n],
        force=force, torque=torque, force_frame=force_frame, stamp=base_stamp[:n],
        parameters=parameters, topics=topic_counts, truncated=not scan.complete,
        lost=tuple(scan.lost), parameter_changes=changes, missing=missing, unmatched=unmatched,
        repairs=tuple(repairs))


def _choose_topics(scan: Scan, series: dict[int, "_Series"], wanted: set[str]) -> dict[str, ChannelInfo]:
    """The channel read for each wanted basename: the one with messages (in the whole file when its
    statistics are known, so that every window of a file reads the same topics)."""
    counts = scan.statistics.channel_message_counts if scan.complete and scan.statistics else None
    candidates: dict[str, list[ChannelInfo]] = {}
    for info in scan.channels.values():
        if T.basename(info.topic) in wanted:
            candidates.setdefault(T.basename(info.topic), []).append(info)
    found: dict[str, ChannelInfo] = {}
    for base, infos in candidates.items():
        used = [info for info in infos if (counts.get(info.id, 0) if counts is not None else
                                           info.id in series and series[info.id].count)]
        if len(used) > 1:
            raise ValueError(f"{scan.path}: topics {', '.join(i.topic for i in used)} all end "
                             f"in /{base}; cannot tell which one to read")
        found[base] = (used or infos)[0]
    if T.BALL_POSE not in found:
        raise ValueError(f"{scan.path}: no */{T.BALL_POSE} topic; "
                         f"topics: {sorted(i.topic for i in scan.channels.values()) or 'none'}")
    return found


def _parameters(scan: Scan) -> tuple[dict | None, tuple[ParameterChange, ...]]:
    """The run's parameters at its start (flat dotted names; a recording of an older version stored
    them nested) and the changes recorded while it ran, in time order."""
    from ..core.parameters import ParameterError, flatten
    project = scan.metadata.get(METADATA_NAME, {})
    try:
        parameters = json.loads(project["parameters"]) if "parameters" in project else None
        if parameters is not None:
            parameters = flatten(parameters)
    except (ValueError, TypeError, AttributeError, ParameterError) as exc:
        scan.repairs.append(f"metadata {METADATA_NAME}/parameters is not a JSON map of parameters "
                            f"(damaged?): the run's parameters are unknown ({exc})")
        parameters = None
    if METADATA_NAME not in scan.metadata and any("damaged" in r for r in scan.repairs):
        scan.repairs.append(f"no {METADATA_NAME} metadata record was read (it may be one of the damaged "
                            "records): the run's parameters are unknown")
    changes = []
    for name, values in scan.metadata_records:
        if name != PARAMETER_CHANGE:
            continue
        try:
            log_time = int(values["log_time"])
            changed = flatten(json.loads(values["parameters"]))
        except (KeyError, ValueError, TypeError, AttributeError, ParameterError) as exc:
            scan.repairs.append(f"a {PARAMETER_CHANGE} record that does not parse was skipped ({exc})")
            continue
        changes.append(ParameterChange(log_time / 1e9, log_time, changed))
    changes.sort(key=lambda c: c.log_time)
    return parameters, tuple(changes)


def _take_chunk(scan: Scan, chunk: ChunkData, series: dict[int, _Series], counts: dict[int, int],
                start, end, windowed: bool, wanted: set[str]) -> None:
    """Decode a chunk's messages of the ``wanted`` sample topics into ``series``; count every topic."""
    inside = not windowed or ((start is None or chunk.start_time / 1e9 >= start)
                              and (end is None or chunk.end_time / 1e9 <= end))
    decoded = []                                # all of the chunk, or none of it
    try:
        for cid, offsets in chunk.messages.items():
            info = scan.channels[cid]
            base = T.basename(info.topic)
            is_held = base in _EXPECTED and base not in T.SAMPLE_TOPICS
            if (chunk.before_window and not is_held) or base not in wanted:
                continue
            s = series.get(cid)
            if s is None:
                s = series[cid] = _Series(scan, info, _EXPECTED[base], _role(base),
                                          _capacity(scan, cid, windowed))
            # the base topic is cut to the window; the others are matched to it by stamp
            lo = start if base == T.BALL_POSE and not inside else None
            hi = end if (base == T.BALL_POSE or is_held) and not inside else None
            decoded.append((s, s.decode(chunk.data, offsets), lo, hi))
    except ValueError as exc:                   # a message that does not decode: the chunk is lost
        scan.lost.append(LostChunk(chunk.file_offset, chunk.start_time, chunk.end_time,
                                   sum(len(o) for o in chunk.messages.values()), str(exc)))
        return
    for s, got, lo, hi in decoded:
        s.add(got, lo, hi)
    if chunk.before_window:                     # (its messages all precede the window)
        return
    for cid, offsets in chunk.messages.items():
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
