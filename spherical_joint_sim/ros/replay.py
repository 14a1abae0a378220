"""``replay run.mcap``: publish a recording's messages with their recorded timing and QoS.

    replay run.mcap [--rate FACTOR] [--clock] [--loop] [--topics NAME ...]
                    [--delay S] [--wait-subscribers S]

Messages are published as recorded (serialized CDR, no decoding) on their recorded topic names,
each with the first of its recorded ``offered_qos_profiles`` (history ``unknown``, as rosbag2
records from Fast DDS discovery, becomes keep-last with the interface's depth). ``--clock``
publishes ``/clock`` with each new log time before the messages stamped with it. Truncated
recordings (no summary) replay up to their last complete chunk.

``--wait-subscribers S`` waits (at most S s) for a subscriber on each replayed *sample* topic
(wrench, ball_pose, socket_pose): the topics someone is expected to read. ``excitation`` (an input
of a node, not an output) and ``/clock`` are not waited for; a recording of other topics waits for
all of them.

Contract of ``--rate F`` (also 1; ``CONTRACT`` below is what ``--help`` prints): message k is published at ``t0 + (log_time_k - log_time_0) / F``
of the wall clock or as soon after as the process runs (never earlier, never skipped, in log-time
order; at the end replay waits up to ``DELIVERY_TIMEOUT`` s for reliable subscribers to acknowledge
the last messages). Replay does not slow down for a subscriber: each topic is published with its recorded QoS
(reliable, keep last 100 for the sample topics), so a reliable subscriber that falls more than 100
messages behind on a topic loses the oldest ones (keep-last history), and a best-effort one loses
what its transport drops. A subscriber that must see every message keeps up with 1000 F messages
per second per topic (at 1 kHz recordings), or is replayed at a lower F.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock

from ..interface import topics as T
from ..recording import ChannelInfo, NotMcapError, iter_messages, read_channels
from ..recording.cdr import STAMPED_VALUES, stamped_payload_ok
from .qos import message_class, rclpy_qos

#: [s] waited after every awaited publisher has a subscriber (``Replay.wait_for_subscribers``)
MATCH_SETTLE = 0.2
#: [s] at most waited at the end for reliable subscribers to acknowledge (``Replay.wait_for_delivery``)
DELIVERY_TIMEOUT = 2.0


#: Slowest --rate accepted: a 1 s recording then plays for 11.6 days (a bound: waits stay finite).
MIN_RATE = 1e-6
#: Longest --delay and --wait-subscribers [s].
MAX_WAIT = 1e6


class NoTopicError(ValueError):
    """No recorded topic matches ``--topics`` (the user's choice, not the file's fault)."""


class Replay(Node):
    """Publishers for the selected channels of one recording, and the timed playback loop."""

    def __init__(self, path: str, *, rate: float = 1.0, clock: bool = False, loop: bool = False,
                 topics: list[str] | None = None):
        super().__init__("replay")
        if not MIN_RATE <= rate < float("inf"):
            raise ValueError(f"--rate must be a finite factor >= {MIN_RATE:g}, got {rate}")
        self.path, self.rate, self.loop = path, rate, loop
        wanted = None if topics is None else set(topics)
        recorded = read_channels(path)
        self.channels: dict[int, ChannelInfo] = {
            cid: info for cid, info in recorded.items()
            if wanted is None or info.topic in wanted or T.basename(info.topic) in wanted}
        if not self.channels:
            raise NoTopicError(f"{path}: no recorded topic matches --topics {' '.join(topics or [])} "
                               f"(recorded: {', '.join(sorted(i.topic for i in recorded.values())) or 'none'})")
        self.publishers_by_channel = {}
        self.classes_by_channel = {}
        self.stamped_values_by_channel = {}   # float64s of a fixed-layout *Stamped type, else None
        for cid, info in self.channels.items():
            if info.message_encoding != "cdr":
                raise ValueError(f"{path}: topic {info.topic} is {info.message_encoding!r}, "
                                 "only cdr can be published")
            interface = T.TOPICS.get(T.basename(info.topic))
            default = interface.qos if interface else T.QosSpec(depth=10)
            qos = rclpy_qos(info.qos[0] if info.qos else default, default.depth)
            self.classes_by_channel[cid] = message_class(info.type)
            self.stamped_values_by_channel[cid] = STAMPED_VALUES.get(info.type)
            self.publishers_by_channel[cid] = self.create_publisher(
                self.classes_by_channel[cid], info.topic, qos)
        self.clock_publisher = None
        if clock:
            self.clock_publisher = self.create_publisher(Clock, T.CLOCK,
                                                         rclpy_qos(T.CLOCK_QOS))
        self.published = 0
        self.refused: dict[str, int] = {}     # topic -> messages that do not decode as its type
        self.lost: list = []                  # damaged chunks skipped (recording.LostChunk)

    def awaited_publishers(self) -> list:
        """The publishers a subscriber is expected on: the sample topics replayed, else all."""
        samples = [pub for cid, pub in self.publishers_by_channel.items()
                   if T.basename(self.channels[cid].topic) in T.SAMPLE_TOPICS]
        return samples or list(self.publishers_by_channel.values())

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait until each awaited publisher has a subscriber (at most ``timeout`` s), then
        ``MATCH_SETTLE`` s more: a publisher counts a subscription as soon as its own side of
        discovery matched it, and the subscriber drops what arrives before its side matched the
        publisher too (a keep-last history cannot resend it later; seen under load: the first of
        100 messages lost)."""
        deadline = time.monotonic() + timeout
        pubs = self.awaited_publishers()
        while time.monotonic() < deadline and rclpy.ok(context=self.context):
            if all(p.get_subscription_count() > 0 for p in pubs):
                time.sleep(MATCH_SETTLE)
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, log_time: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = T.stamp_fields(log_time)
        self.clock_publisher.publish(msg)

    def play(self) -> int:
        """Publish the recording (repeatedly with ``loop``); returns the messages published."""
        offset_wall = time.monotonic()
        while rclpy.ok(context=self.context):
            first = last = None
            last_clock = None
            for message in iter_messages(self.path, list(self.channels_topics()), lost=self.lost):
                if not rclpy.ok(context=self.context):
                    return self.published
                if first is None:
                    first = message.log_time
                due = offset_wall + (message.log_time - first) / 1e9 / self.rate
                while (left := due - time.monotonic()) > 0 and rclpy.ok(context=self.context):
                    time.sleep(min(left, 0.5))                        # (slices: shutdown is heard)
                if not rclpy.ok(context=self.context):
                    return self.published
                if self.clock_publisher is not None and message.log_time != last_clock:
                    self._publish_clock(message.log_time)
                    last_clock = message.log_time
                if not self._decodes(message):
                    continue
                self.publishers_by_channel[message.channel.id].publish(message.data)
                self.published += 1
                last = message.log_time
            if not self.loop or first is None:
                break
            offset_wall += (last - first) / 1e9 / self.rate
        return self.published

    def _decodes(self, message) -> bool:
        """Whether a payload is a message of its channel's type (never publish bytes a subscriber
        cannot read: a recording may hold anything under any type name). The sample types' fixed
        layout is checked directly (~1 us against ~17 us for deserializing, which would cap
        ``--rate`` near 20 on a 1 kHz recording); other types are deserialized."""
        n_values = self.stamped_values_by_channel[message.channel.id]
        if n_values is not None:
            ok = stamped_payload_ok(message.data, n_values)
        else:
            try:
                deserialize_message(message.data, self.classes_by_channel[message.channel.id])
                ok = True
            except Exception:                 # rclpy raises whatever the C deserializer reports
                ok = False
        if not ok:
            topic = message.channel.topic
            if topic not in self.refused:
                self.get_logger().error(f"{self.path}: a message on {topic} does not decode as "
                                        f"{message.channel.type}; such messages are not published")
            self.refused[topic] = self.refused.get(topic, 0) + 1
        return ok

    def wait_for_delivery(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s in all) until every reliable subscriber acknowledged what was
        published: destroying the node at once lost the last message of a play now and then (a
        reliable writer gone before its reader took it; 2 of 5 runs of test_replay.py)."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout
        done = True
        for pub in list(self.publishers_by_channel.values()) + [self.clock_publisher]:
            if pub is not None:
                left = max(deadline - time.monotonic(), 0.0)
                done = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and done
        return done

    def report(self) -> str:
        """What was played, refused and lost (the final log line)."""
        text = f"replayed {self.published} messages from {self.path}"
        if self.refused:
            text += "; refused (not their recorded type): " + ", ".join(f"{t} {n}" for t, n in self.refused.items())
        if self.lost:
            text += (f"; skipped {len(self.lost)} damaged chunk(s) with "
                     f"{sum(getattr(c, 'messages', 0) or 0 for c in self.lost)} messages")
        return text

    def channels_topics(self):
        return {info.topic for info in self.channels.values()}


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not MIN_RATE <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite factor >= {MIN_RATE:g}, got {text}")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0.0 <= value <= MAX_WAIT:
        raise argparse.ArgumentTypeError(f"must be from 0 to {MAX_WAIT:g} s, got {text}")
    return value


class _Parser(argparse.ArgumentParser):
    """Errors in one line (exit 2), as the ``spherical-joint-sim`` command's."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


#: The --rate contract, as ``replay --help`` prints it (the module docstring says the same).
CONTRACT = """\
--rate F: message k goes out at t0 + (log_time_k - log_time_0) / F of the wall clock or as soon after
as the process runs: never earlier, never skipped, in log-time order. Replay does not slow down for a
subscriber: each topic has its recorded QoS (the sample topics reliable, keep last 100), so a reliable
subscriber more than 100 messages behind on a topic loses the oldest ones. One that must see every
message keeps up with 1000 F messages per second per topic (1 kHz recordings), or is replayed at a
lower F. At the end replay waits up to {:g} s for reliable subscribers to acknowledge.""".format(DELIVERY_TIMEOUT)


def parse_args(argv=None) -> argparse.Namespace:
    parser = _Parser(prog="replay", description=__doc__.splitlines()[0], epilog=CONTRACT,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", help="an .mcap recording")
    parser.add_argument("--rate", type=_rate, default=1.0, metavar="F",
                        help=f"playback speed factor (default 1; >= {MIN_RATE:g}); the contract is below")
    parser.add_argument("--clock", action="store_true", help="publish /clock from log times")
    parser.add_argument("--loop", action="store_true", help="start over at the end")
    parser.add_argument("--topics", nargs="+", metavar="NAME",
                        help="only these topics (recorded names or basenames)")
    parser.add_argument("--delay", type=_seconds, default=0.0, metavar="S",
                        help="sleep S seconds before playing")
    parser.add_argument("--wait-subscribers", type=_seconds, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber on each sample topic "
                             "(wrench, ball_pose, socket_pose)")
    return parser.parse_args(argv)


def main(args=None) -> int:
    """``ros2 run spherical_joint_sim replay``: 0 when played, 2 on bad options, a path that is no
    recording or topics it does not hold, 1 on a recording that cannot be read."""
    args = list(sys.argv if args is None else args)
    options = parse_args(rclpy.utilities.remove_ros_args(args)[1:])
    if not os.path.isfile(options.bag):
        why = "no such file" if not os.path.exists(options.bag) else "not a regular file"
        print(f"replay: {options.bag}: {why}", file=sys.stderr)
        return 2
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = Replay(options.bag, rate=options.rate, clock=options.clock, loop=options.loop,
                      topics=options.topics)
        if options.wait_subscribers > 0 and not node.wait_for_subscribers(options.wait_subscribers):
            node.get_logger().warning("not every sample topic has a subscriber after "
                                      f"{options.wait_subscribers:g} s; playing anyway")
        if options.delay > 0:
            time.sleep(options.delay)
        node.play()
        node.wait_for_delivery(DELIVERY_TIMEOUT)
        if node.refused or node.lost:
            node.get_logger().warning(node.report())
        else:
            node.get_logger().info(node.report())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (NotMcapError, NoTopicError, OSError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        status = 2
    except (ValueError, LookupError) as exc:          # a recording that cannot be read
        print(f"replay: {exc}", file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    raise SystemExit(main())
