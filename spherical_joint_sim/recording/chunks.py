"""What a scan of a recording yields: channels, raw messages, chunks read and chunks lost."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..interface import topics as T

__all__ = ["NotMcapError", "ChannelInfo", "RawMessage", "ChunkData", "LostChunk"]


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
    start_time: int                             # [ns], from the chunk record or index (-1: unknown)
    end_time: int
    messages: int | None                        # from its message indexes (None: unknown)
    reason: str
