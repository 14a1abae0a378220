"""CDR of the sample messages as whole MCAP Message records, vectorised (one numpy row per message).

The three sample messages (``WrenchStamped``, ``PoseStamped``, ``Vector3Stamped``) have a fixed
layout once the frame id is fixed: 4-byte CDR header, ``sec``, ``nanosec``, the frame id string, the
padding that aligns the float64s to 8, and 3, 6 or 7 float64s. A structured numpy dtype covering
the MCAP record header too lets the recorder build a block of records in one pass, and lets the
reader decode them back the same way. Kept by hand for a measured reason: ``cdr_payloads`` costs
0.10-0.16 us a message (blocks of 4096 samples; 0.10 since it builds the payloads without the record header, 0.12 before in the same session), rosbags' ``serialize_cdr`` 4.9-7.3 us (message
object already built) and ``mcap_ros2``'s ``Writer.write_message`` 14-19 us (from a dict, into
memory), over runs of ``python tools/bench_recording.py --serialize`` on a shared 2-core machine.
Tests check these bytes against ``mcap_ros2`` and ``rosbags``.
"""
from __future__ import annotations

import functools
import struct

import numpy as np
from mcap.opcode import Opcode

from ..interface import topics as T

__all__ = ["cdr_payloads", "fill_payloads", "message_records", "payload_blocks", "payload_dtype", "record_dtype", "stamped_payload_ok",
           "RECORD_HEADER", "MESSAGE_HEAD", "FRAME_LEN_OFFSET", "STAMPED_VALUES"]

#: Bytes of an MCAP Message record before its payload: opcode, length, channel, sequence,
#: log time, publish time.
RECORD_HEADER = 1 + 8 + 2 + 4 + 8 + 8
#: The Message record's body before its payload (channel, sequence, log time, publish time).
MESSAGE_HEAD = RECORD_HEADER - 9
#: Offset of the frame id's length (uint32) in a ``*Stamped`` record: CDR header, sec, nanosec.
FRAME_LEN_OFFSET = RECORD_HEADER + 4 + 4 + 4


#: The float64s after the header of each fixed-layout ``*Stamped`` type.
STAMPED_VALUES = {T.WRENCH_STAMPED: 6, T.POSE_STAMPED: 7, T.VECTOR3_STAMPED: 3}


def stamped_payload_ok(data, n_values: int) -> bool:
    """Whether a CDR payload (either byte order) is a ``*Stamped`` message with ``n_values``
    float64s: the 4-byte CDR header, sec, nanosec, the frame id (its length; rclpy reads any bytes in it, NUL or not), the padding that
    aligns the float64s to 8, and at least the float64s (a deserializer ignores trailing bytes). What
    deserializing it would check, at a small fraction of the cost (docs/recording.md, Replay); the float64s may hold any bits."""
    if len(data) < 17 or data[0] != 0 or data[1] > 1:
        return False
    n = int.from_bytes(data[12:16], "little" if data[1] else "big")
    if 16 + n > len(data):
        return False
    return len(data) >= 16 + n + (-(12 + n) % 8) + 8 * n_values


@functools.lru_cache(maxsize=64)
def record_dtype(frame_id: str, n_values: int) -> tuple[np.dtype, bytes]:
    """Packed dtype of one MCAP Message record holding a little-endian CDR ``*Stamped`` message
    (header, then ``n_values`` float64s) with this frame id; and the frame id's CDR bytes."""
    frame = frame_id.encode() + b"\0"
    pad = -(12 + len(frame)) % 8                # float64s align to 8 after the 4-byte CDR header
    parts = [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
             ("log_time", "<u8"), ("publish_time", "<u8"), ("encapsulation", "<u4"),
             ("sec", "<i4"), ("nanosec", "<u4"), ("frame_len", "<u4"), ("frame", f"S{len(frame)}")]
    if pad:
        parts.append(("pad", f"V{pad}"))
    parts.append(("values", "<f8", (n_values,)))
    return np.dtype(parts), frame


def message_records(channel: int, frame_id: str, stamps: np.ndarray, log_times: np.ndarray,
                    values: np.ndarray) -> np.ndarray:
    """(N, record size) uint8: one MCAP Message record (CDR ``*Stamped`` payload) per row."""
    dtype, frame = record_dtype(frame_id, values.shape[1])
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
    """The layout of ``record_dtype`` as a ``struct.Struct``."""
    dtype, frame = record_dtype(frame_id, n_values)
    pad = -(12 + len(frame)) % 8
    layout = struct.Struct(f"<BQHIQQIiII{len(frame)}s{pad}x{n_values}d")
    assert layout.size == dtype.itemsize
    return layout


@functools.lru_cache(maxsize=64)
def payload_dtype(frame_id: str, n_values: int) -> np.dtype:
    """``record_dtype`` without the MCAP record header: the CDR message alone."""
    record, _ = record_dtype(frame_id, n_values)
    names = record.names[record.names.index("encapsulation"):]
    return np.dtype({"names": names, "formats": [record.fields[k][0] for k in names],
                     "offsets": [record.fields[k][1] - RECORD_HEADER for k in names],
                     "itemsize": record.itemsize - RECORD_HEADER})


def cdr_payloads(samples, frames: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Per sample topic, (N, size) uint8 CDR messages of a block: the payloads of the recorder's
    MCAP Message records, the same bytes (tested; one serialization for the wire and the file;
    publishing bytes skips rclpy's conversion of a message object, message by message).
    ``frames``: the header.frame_id per topic (``topics.sample_frames``; default the interface's own)."""
    frames = frames or T.sample_frames()
    stamps = T.stamp_ns(samples.t)
    values = T.message_values(samples)
    if len(stamps) == 1:                        # the record's one-row path (struct) is cheaper
        return {topic: message_records(0, frames[topic], stamps, stamps, values[topic])[:, RECORD_HEADER:]
                for topic in T.SAMPLE_TOPICS}
    return fill_payloads(payload_blocks(len(stamps), frames, values), stamps, values)


def payload_blocks(n: int, frames: dict[str, str], values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per sample topic, ``n`` CDR ``*Stamped`` messages (``payload_dtype``) with the parts that
    never change written (CDR header, frame id and its length); ``values``: per topic, an array
    of n_values columns. ``fill_payloads`` writes the rest; a caller may keep them for reuse."""
    out = {}
    for topic in T.SAMPLE_TOPICS:
        n_values = values[topic].shape[1]
        frame = record_dtype(frames[topic], n_values)[1]
        buf = np.zeros(n, dtype=payload_dtype(frames[topic], n_values))
        buf["encapsulation"] = 0x0100               # bytes 00 01 00 00: CDR little endian
        buf["frame_len"] = len(frame)
        buf["frame"] = frame
        out[topic] = buf
    return out


def fill_payloads(blocks: dict[str, np.ndarray], stamps: np.ndarray,
                  values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Stamps [ns] and values into ``payload_blocks``' messages; per topic the (N, size) uint8
    view of them (the same memory)."""
    sec, nanosec = T.split_stamp(stamps)
    if len(sec) and (sec.min() < -2**31 or sec.max() >= 2**31):
        raise ValueError("header stamp out of int32 seconds range")
    out = {}
    for topic, buf in blocks.items():
        buf["sec"] = sec
        buf["nanosec"] = nanosec
        buf["values"] = values[topic]
        out[topic] = buf.view(np.uint8).reshape(len(buf), buf.dtype.itemsize)
    return out


def _message_record_row(channel: int, frame_id: str, stamp: int, log_time: int,
                        values: list[float]) -> np.ndarray:
    """``message_records`` for one message, with ``struct`` (same bytes, tested)."""
    layout = _record_struct(frame_id, len(values))
    sec, nanosec = T.stamp_fields(stamp)
    if not -2**31 <= sec < 2**31:
        raise ValueError(f"header stamp out of int32 seconds range on channel {channel}")
    frame = frame_id.encode() + b"\0"
    data = layout.pack(Opcode.MESSAGE, layout.size - 9, channel, 0, log_time, log_time, 0x0100,
                       sec, nanosec, len(frame), frame, *values)
    return np.frombuffer(data, dtype=np.uint8).reshape(1, layout.size)

