"""The node's outgoing messages: a block of samples as wrench, ball_pose and socket_pose (the CDR
bytes published directly), ``/clock`` and the markers.

The samples are serialized once here (``recording.cdr`` layouts, the recorder's bytes, tested) and
published through rclpy's publisher handles (``publish_raw``, the one use of rclpy internals in the
package, kept to ``SamplePublisher._send``).
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rosgraph_msgs.msg import Clock as ClockMsg
from visualization_msgs.msg import MarkerArray

from ..core.samples import Samples
from ..interface import topics as T
from ..recording import cdr_payloads
from ..recording.cdr import fill_payloads, payload_blocks
from .markers import MarkerPublisher
from .qos import rclpy_qos

#: Topics whose reliability ``node.qos_reliability`` sets.
DATA_TOPICS = T.SAMPLE_TOPICS + (T.MARKERS,)


class PayloadBuffers:
    """``recording.cdr_payloads`` for the node's blocks, the same bytes (tested) into buffers kept
    per block length: the parts of a message that never change (CDR header, frame id, padding)
    are written once (``recording.cdr.payload_blocks``), a block writes only stamps and values
    (``fill_payloads``): 1.19-1.21 against 1.32-1.36 us a sample for ``cdr_payloads`` in blocks of
    50, two runs of the ``_payloads`` rows of ``python tools/bench_node.py --breakdown``. A
    block of one sample (real time) goes to ``cdr_payloads``, whose one-row path is cheaper still.
    The arrays returned are reused by the next block of the same length."""

    MAX_LENGTHS = 8                              # block lengths kept (free run: the batch, a rest)

    def __init__(self, frames: dict[str, str]):
        self.frames = frames
        self._buffers: dict[int, dict[str, np.ndarray]] = {}

    def __call__(self, samples: Samples) -> dict[str, np.ndarray]:
        if len(samples) == 1:
            return cdr_payloads(samples, self.frames)
        values = T.message_values(samples)
        blocks = self._buffers.get(len(samples))
        if blocks is None:
            if len(self._buffers) >= self.MAX_LENGTHS:
                self._buffers.clear()
            blocks = self._buffers[len(samples)] = payload_blocks(len(samples), self.frames, values)
        return fill_payloads(blocks, T.stamp_ns(samples.t), values)


def payload_rows(block: np.ndarray) -> list[bytes]:
    """An (N, size) block of serialized messages as N ``bytes`` (what rclpy publishes)."""
    raw, size = block.tobytes(), block.shape[1]
    return [raw[i:i + size] for i in range(0, len(raw), size)]


class SamplePublisher:
    """The node's publishers of samples, ``/clock`` (``clock``: free run) and markers
    (``marker_rate`` > 0), with the interface's QoS (``reliability`` for the data topics)."""

    def __init__(self, node, frames: dict[str, str], reliability: str, marker_rate: float, clock: bool):
        qos = {name: rclpy_qos(T.with_reliability(spec.qos, reliability) if name in DATA_TOPICS else spec.qos)
               for name, spec in T.TOPICS.items()}
        self.sample_pubs = ((T.WRENCH, node.create_publisher(WrenchStamped, T.WRENCH, qos[T.WRENCH])),
                            (T.BALL_POSE, node.create_publisher(PoseStamped, T.BALL_POSE, qos[T.BALL_POSE])),
                            (T.SOCKET_POSE, node.create_publisher(PoseStamped, T.SOCKET_POSE, qos[T.SOCKET_POSE])))
        self.clock_pub = node.create_publisher(ClockMsg, T.CLOCK, qos[T.CLOCK]) if clock else None
        self._clock_msg = ClockMsg()
        self.markers = None
        if marker_rate > 0:
            self.markers = MarkerPublisher(node.create_publisher(MarkerArray, T.MARKERS, qos[T.MARKERS]),
                                           frames[T.BALL_POSE])
        self._marker_every_ns = int(round(1e9 / marker_rate)) if marker_rate > 0 else 0
        self._payloads = PayloadBuffers(frames)
        self.restart()

    def restart(self) -> None:
        """A new run from t = 0: the markers' schedule starts over."""
        self._next_marker_ns = self._next_marker_wall = 0

    def topic_names(self) -> dict[str, str]:
        """The resolved names of the published sample topics and markers, by basename."""
        names = {topic: pub.topic_name for topic, pub in self.sample_pubs}
        if self.markers is not None:
            names[T.MARKERS] = self.markers.publisher.topic_name
        return names

    def publish(self, samples: Samples, scene) -> MarkerArray | None:
        """Publish a block: its sample messages, ``/clock`` at its last stamp, and the markers of its
        last sample when due (at most ``node.marker_rate`` per simulated and per wall second);
        returns the MarkerArray when one went out (the recording holds what was published)."""
        self._send(self._payloads(samples))
        stamp = int(T.stamp_ns(samples.t[-1]))
        if self.clock_pub is not None:
            clock = self._clock_msg
            clock.clock.sec, clock.clock.nanosec = T.stamp_fields(stamp)
            self.clock_pub.publish(clock)
        if self.markers is None or stamp < self._next_marker_ns:
            return None
        now = time.monotonic_ns()
        if now < self._next_marker_wall:
            return None
        self.markers.publish(samples, -1, scene)
        self._next_marker_ns = stamp + self._marker_every_ns
        self._next_marker_wall = now + self._marker_every_ns
        return self.markers.msg

    def _send(self, payloads: dict[str, np.ndarray]) -> None:
        """Publish a block's serialized messages, sample by sample (wrench, ball_pose, socket_pose
        of sample i, then of i + 1): the bytes of each message cut from the block at once, and
        rclpy's ``Publisher.publish`` unrolled: its type dispatch once, its handle (which keeps the
        publisher from being destroyed while in use) entered once per block, the C++ publish_raw
        per message (``Publisher.publish`` does the same per message: 4.45-4.47 against 1.98-2.00 us
        for the three messages of a sample, two runs of the ``_send`` rows of
        ``python tools/bench_node.py --breakdown``)."""
        ha, hb, hc = (pub.handle for _, pub in self.sample_pubs)
        wrench, ball, socket = (payload_rows(payloads[topic]) for topic, _ in self.sample_pubs)
        with ha, hb, hc:
            pa, pb, pc = ha.publish_raw, hb.publish_raw, hc.publish_raw
            for x, y, z in zip(wrench, ball, socket):
                pa(x)
                pb(y)
                pc(z)
