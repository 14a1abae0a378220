"""Benchmark a Python (rclpy) subscriber (not a test): what it takes from a publisher in another process.

    python tools/bench_subscriber.py --rate 10000 --executor single
    python tools/bench_subscriber.py --rate 5000,10000,20000,40000 --executor single,spin_once,multi,events --both
    python tools/bench_subscriber.py --rate 20000,30000 --executor events --raw --depth 1000

A plain rclpy publisher in a child process publishes geometry_msgs/WrenchStamped on ``wrench`` with
the node's QoS (``interface.topics.SAMPLE_QOS``: reliable, volatile, keep last 100), stamps k ms
(k = 0, 1, 2, ...: a sequence number, as the node's stamps are), in bursts of 50 (a free-run batch)
paced to ``--rate`` messages per wall second. This process subscribes with the same QoS (or another
``--depth``) and counts by stamp what arrives of the messages stamped in the measured span (after
``--warmup``): received per second, missed, its own CPU (all its threads, DDS's too) and the
publisher's. ``--executor`` picks how the subscriber is spun: ``rclpy.spin``'s
SingleThreadedExecutor, an ``rclpy.spin_once`` loop, the MultiThreadedExecutor (2 threads, the
callback in a reentrant group) or rclpy's EventsExecutor (``rclpy.experimental``). ``--raw`` gives
the callback the serialized bytes (the stamp read with ``struct``) instead of a message.
``tools/bench_node.py --subscriber`` runs the same subscriber (``--role node-subscriber``) against
the node.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from spherical_joint_sim.interface import topics as T  # noqa: E402  (plain data, no rclpy)
from bench_node import child_env, private_ros  # noqa: E402  (tools/ is this script's sys.path[0])

EXECUTORS = ("single", "spin_once", "multi", "events")
#: Stamp step of this bench's publisher [ns]: its k-th message is stamped k ms (the node's at 1 kHz).
STAMP_STEP_NS = 1_000_000
#: What the publisher publishes in one go before it sleeps to its schedule (a free-run batch).
BURST = 50
#: Counts are kept per this much of stamp time [ns]; spans are whole bins.
BIN_NS = 10_000_000
_STAMP = struct.Struct("<iI")                  # header.stamp (sec, nanosec) after the 4-byte CDR header


class StampCounter:
    """What arrived of one topic, counted by header stamp in bins of BIN_NS up to ``end_ns``: a
    topic's stamps are k * step, none skipped, so a span's messages are known without asking the
    publisher. A stamp not above the last one is a restarted run (the node's ``~/reset``): the
    counts start over. Also the wall time of the first arrival stamped ``from_ns`` or later and of
    the last arrival counted."""

    def __init__(self, end_ns: int, step_ns: int, from_ns: int = 0):
        self.step_ns, self.from_ns = step_ns, from_ns
        self.bins = [0] * -(-end_ns // BIN_NS)
        self.first = self.last = -1
        self.total = self.restarts = 0
        self.first_wall = self.last_wall = None

    def add(self, ns: int) -> None:
        if ns <= self.last:
            self.restarts += 1
            self.bins = [0] * len(self.bins)
            self.first_wall = None
            self.total = 0
        if self.total == 0:
            self.first = ns
        self.total += 1
        self.last = ns
        i = ns // BIN_NS
        if i < len(self.bins):
            self.bins[i] += 1
            self.last_wall = time.perf_counter()
            if self.first_wall is None and ns >= self.from_ns:
                self.first_wall = self.last_wall

    def received(self, a_ns: int, b_ns: int) -> int:
        return sum(self.bins[a_ns // BIN_NS:b_ns // BIN_NS])

    def expected(self, a_ns: int, b_ns: int) -> int:
        """Stamps k * step in [a, b) (a and b whole bins)."""
        return -(-b_ns // self.step_ns) - -(-a_ns // self.step_ns)

    def done(self, end_ns: int) -> bool:
        return self.last >= end_ns - self.step_ns

    def count_from_next(self) -> None:
        """``since_first`` from the next message on."""
        self.total = 0

    def since_first(self) -> tuple[int, int]:
        """(received, published) from the first stamp received to the last, since the last restart."""
        return self.total, (self.last - self.first) // self.step_ns + 1 if self.total else 0


def subscriber_node(topics: dict, executor: str, raw: bool, depth: int, end_ns: int, step_ns: int,
                    from_ns: int = 0, reliability: str = "reliable"):
    """A subscriber as a user would write it: one node, one subscription per topic with the sample
    topics' QoS (keep-last ``depth``), each callback counting its message by header stamp.
    ``topics``: name -> message class. Returns (node, executor or None for a ``spin_once`` loop,
    {name: StampCounter})."""
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    qos = sample_qos(depth, reliability)
    node = rclpy.create_node("bench_subscriber")
    counters = {name: StampCounter(end_ns, step_ns, from_ns) for name in topics}
    group = ReentrantCallbackGroup() if executor == "multi" else None
    for name, msg_type in topics.items():
        add = counters[name].add
        if raw:
            def callback(data: bytes, add=add, unpack=_STAMP.unpack_from) -> None:
                sec, nanosec = unpack(data, 4)
                add(sec * 1_000_000_000 + nanosec)
        else:
            def callback(msg, add=add) -> None:
                stamp = msg.header.stamp
                add(stamp.sec * 1_000_000_000 + stamp.nanosec)
        node.create_subscription(msg_type, name, callback, qos, callback_group=group, raw=raw)
    if executor == "single":
        ex = SingleThreadedExecutor()
    elif executor == "multi":
        ex = MultiThreadedExecutor(num_threads=2)
    elif executor == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        ex = None
    if ex is not None:
        ex.add_node(node)
    return node, ex, counters


def spin_until(node, ex, until) -> None:
    """Spin the subscriber until ``until()`` (checked at least every 0.1 s)."""
    import rclpy
    while not until():
        if ex is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        else:
            ex.spin_once(timeout_sec=0.1)


def sample_qos(depth: int, reliability: str = "reliable"):
    """The node's sample-topic QoS with another keep-last depth (0: keep all) and reliability."""
    from spherical_joint_sim.ros.qos import rclpy_qos
    history = "keep_all" if depth == 0 else "keep_last"
    return rclpy_qos(T.with_reliability(T.QosSpec(**{**T.SAMPLE_QOS.__dict__, "history": history, "depth": depth}),
                                        reliability))


def run_publisher(rate: float, count: int, depth: int) -> int:
    """The publisher child: ``count`` WrenchStamped messages stamped k ms, ``rate`` per second in
    bursts of BURST, once a subscriber has matched (and 0.5 s for it to settle); prints what it did."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(WrenchStamped, T.WRENCH, sample_qos(depth))
    msg = WrenchStamped()
    msg.header.frame_id = T.SOCKET_FRAME
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    time.sleep(0.5)
    t0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(count):
        if k % BURST == 0:
            delay = t0 + k / rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * STAMP_STEP_NS, 1_000_000_000)
        msg.wrench.force.x = float(k)
        pub.publish(msg)
    wall = time.perf_counter() - t0
    print(json.dumps({"published": count, "rate": count / wall, "cpu": (time.process_time() - cpu0) / wall}),
          flush=True)
    time.sleep(1.0)                            # reliable: repairs to a lagging reader
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure(rate: float, executor: str, raw: bool, depth: int, pub_depth: int, seconds: float,
            warmup: float) -> dict:
    """One publisher child against the subscriber in this process."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped

    start = int(rate * warmup) * STAMP_STEP_NS // BIN_NS * BIN_NS
    end = start + int(rate * seconds) * STAMP_STEP_NS // BIN_NS * BIN_NS
    rclpy.init()
    node, ex, counters = subscriber_node({T.WRENCH: WrenchStamped}, executor, raw, depth, end,
                                         STAMP_STEP_NS, from_ns=start)
    pub = subprocess.Popen([sys.executable, __file__, "--role", "publisher", "--rate", str(rate),
                            "--count", str(end // STAMP_STEP_NS), "--pub-depth", str(pub_depth)],
                           stdout=subprocess.PIPE, text=True, env=child_env())
    counter = counters[T.WRENCH]
    cpu = []

    def until() -> bool:
        if counter.first_wall is not None and not cpu:
            cpu.append(time.process_time())
        return pub.poll() is not None or counter.done(end)
    try:
        spin_until(node, ex, until)
        cpu_s = time.process_time() - cpu[0] if cpu else float("nan")
        out = pub.communicate(timeout=60)[0]
    finally:
        if pub.poll() is None:
            pub.send_signal(signal.SIGINT)
            pub.wait(timeout=10)
        if ex is not None:
            ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    published = json.loads(out.strip().splitlines()[-1])
    received, expected = counter.received(start, end), counter.expected(start, end)
    wall = counter.last_wall - counter.first_wall
    return {"published_rate": published["rate"], "publisher_cpu": published["cpu"],
            "received": received, "expected": expected, "received_rate": received / wall,
            "subscriber_cpu": cpu_s / wall}


def node_subscriber(windows: list[tuple[float, float]], executor: str, raw: bool, depth: int,
                    step_ns: int, reliability: str = "reliable") -> int:
    """The subscriber child of ``bench_node.py``: wrench, ball_pose and socket_pose counted by
    stamp; prints ``ready`` once each topic has a publisher, and on SIGTERM/SIGINT one JSON line:
    per topic, received and published from its first stamp received (after the last SIGUSR1, the
    end of a warm-up) to its last, the same per window of simulated time (if any), its CPU and
    wall time (also from the last SIGUSR1)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.signals import SignalHandlerOptions

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    types = {T.WRENCH: WrenchStamped, T.BALL_POSE: PoseStamped, T.SOCKET_POSE: PoseStamped}
    end = int(round(windows[-1][1] * 1e9)) if windows else 0
    node, ex, counters = subscriber_node(types, executor, raw, depth, end + BIN_NS, step_ns,
                                         reliability=reliability)
    spin_until(node, ex, lambda: stop or all(node.count_publishers(t) for t in types))
    start = [time.perf_counter(), time.process_time()]

    def warmed_up(*_) -> None:
        for c in counters.values():
            c.count_from_next()
        start[:] = time.perf_counter(), time.process_time()
    signal.signal(signal.SIGUSR1, warmed_up)
    print("ready", flush=True)
    spin_until(node, ex, lambda: stop)
    wall, cpu = time.perf_counter() - start[0], time.process_time() - start[1]
    report = {"cpu_s": cpu, "wall_s": wall, "windows": [],
              "since_first": {t: c.since_first() for t, c in counters.items()},
              "restarts": {t: c.restarts for t, c in counters.items()}}
    for a, b in windows:
        a_ns, b_ns = (int(round(x * 1e9)) // BIN_NS * BIN_NS for x in (a, b))
        report["windows"].append({t: [c.received(a_ns, b_ns), c.expected(a_ns, b_ns)]
                                  for t, c in counters.items()})
    print(json.dumps(report), flush=True)
    if ex is not None:
        ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", default="10000", help="published messages per second, or a comma list")
    parser.add_argument("--executor", default="single",
                        help=f"how the subscriber spins: {', '.join(EXECUTORS)}, or a comma list")
    parser.add_argument("--raw", action="store_true", help="raw=True subscription (bytes, stamp by struct)")
    parser.add_argument("--both", action="store_true", help="each case with and without --raw")
    parser.add_argument("--depth", type=int, default=T.SAMPLE_QOS.depth,
                        help=f"the subscriber's keep-last depth ({T.SAMPLE_QOS.depth}: the node's; 0: keep all)")
    parser.add_argument("--pub-depth", type=int, default=T.SAMPLE_QOS.depth,
                        help="the publisher's keep-last depth (0: keep all)")
    parser.add_argument("--seconds", type=float, default=5.0, help="measured span of published messages [s]")
    parser.add_argument("--warmup", type=float, default=1.0, help="published before the measured span [s]")
    parser.add_argument("--role", choices=("bench", "publisher", "node-subscriber"), default="bench",
                        help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--reliability", choices=("reliable", "best_effort"), default="reliable",
                        help=argparse.SUPPRESS)
    parser.add_argument("--windows", help=argparse.SUPPRESS)
    parser.add_argument("--step-ns", type=int, default=STAMP_STEP_NS, help=argparse.SUPPRESS)
    parser.add_argument("--fastdds-profile", metavar="XML",
                        help="Fast DDS XML profile for the publisher and the subscriber "
                             "(FASTRTPS_DEFAULT_PROFILES_FILE), e.g. config/fastdds_large_shm.xml")
    args = parser.parse_args()
    private_ros()
    if args.fastdds_profile:                    # before rclpy.init; the publisher child inherits it
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(Path(args.fastdds_profile).resolve())
    if args.role == "publisher":
        return run_publisher(float(args.rate), args.count, args.pub_depth)
    if args.role == "node-subscriber":
        from spherical_joint_sim.analysis.bench import parse_windows
        windows = parse_windows(args.windows) if args.windows else []
        return node_subscriber(windows, args.executor, args.raw, args.depth, args.step_ns, args.reliability)
    rates = [float(r) for r in args.rate.split(",")]
    executors = args.executor.split(",")
    for e in executors:
        if e not in EXECUTORS:
            parser.error(f"--executor: {e!r} is not one of {', '.join(EXECUTORS)}")
    print(f"{args.seconds:g} s of messages after {args.warmup:g} s; publisher depth {args.pub_depth or 'keep all'}")
    print(f"{'executor':9s} {'raw':>5s} {'depth':>5s} {'asked/s':>8s} {'published/s':>11s} "
          f"{'received/s':>10s} {'missed':>15s} {'sub CPU':>7s} {'pub CPU':>7s}")
    for rate in rates:
        for executor in executors:
            for raw in ((False, True) if args.both else (args.raw,)):
                r = measure(rate, executor, raw, args.depth, args.pub_depth, args.seconds, args.warmup)
                missed = r["expected"] - r["received"]
                print(f"{executor:9s} {str(raw):>5s} {args.depth:5d} {rate:8.0f} {r['published_rate']:11.0f} "
                      f"{r['received_rate']:10.0f} {missed:7d} ({100 * missed / r['expected']:4.1f} %) "
                      f"{100 * r['subscriber_cpu']:6.0f}% {100 * r['publisher_cpu']:6.0f}%", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
