"""Recordings: CDR rows, the MCAP writer and the reader (rosbag2's MCAP layout; no rclpy)."""
from .recording import *  # noqa: F401,F403  (split into cdr / writer / reader next)
from .recording import (INFINITE_NS, ChannelInfo, McapRecorder, RecordedRun, cdr_payloads,  # noqa: F401
                        iter_messages, qos_from_yaml, qos_to_yaml, read_channels, read_run)
