"""Recordings of a run as MCAP files in rosbag2 Jazzy's layout, and reading them back (no rclpy).

One job per module, dependencies pointing down:

- ``qos``: QoS profiles as rosbag2's ``offered_qos_profiles`` YAML;
- ``cdr``: the sample messages' CDR, vectorised, as whole MCAP Message records;
- ``mcapfile``: the chunked MCAP container, written record by record (crash safe);
- ``layout``: the metadata names and versions writer and reader share;
- ``writer``: ``McapRecorder``, samples -> rosbag2-layout MCAP;
- ``framing``: records framed and checked by hand (chunks, message indexes, resynchronising);
- ``reader``: scanning a file's records, indexes as hints only (``iter_messages``, ``read_channels``);
- ``run``: ``read_run`` -> ``RecordedRun`` arrays;
- ``synthetic``: deterministic synthetic samples for tests and benchmarks.
"""
from .cdr import cdr_payloads
from .qos import qos_from_yaml, qos_to_data, qos_to_yaml
from .reader import ChannelInfo, LostChunk, NotMcapError, RawMessage, iter_messages, read_channels
from .run import ParameterChange, RecordedRun, read_run
from .layout import LIBRARY, METADATA_NAME
from .writer import (DEFAULT_CHUNK_DURATION, DEFAULT_CHUNK_SIZE, DEFAULT_FIRST_CHUNK_SIZE,
                     INFINITE_NS, McapRecorder)

__all__ = ["McapRecorder", "RecordedRun", "ParameterChange", "read_run", "read_channels", "iter_messages",
           "ChannelInfo", "RawMessage", "LostChunk", "NotMcapError", "cdr_payloads", "qos_to_yaml", "qos_from_yaml",
           "qos_to_data", "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_DURATION",
           "DEFAULT_FIRST_CHUNK_SIZE", "METADATA_NAME", "INFINITE_NS", "LIBRARY"]
