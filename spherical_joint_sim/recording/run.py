"""``read_run``: a recording as arrays on the timeline of ``ball_pose`` (``RecordedRun``)."""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ..interface import topics as T
from .reader import ChannelInfo, Scan
from .layout import METADATA_NAME

__all__ = ["RecordedRun", "read_run"]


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


def _typestore(scan: Scan, channel: ChannelInfo):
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


def _decode_topic(scan: Scan, channel: ChannelInfo, messages: list, expected: str):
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
    scan = Scan(path)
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
