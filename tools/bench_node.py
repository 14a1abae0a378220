"""Benchmark the node (not a test): real-time factor of a free run, tick jitter of a real-time run.

    python tools/bench_node.py --realtime false --seconds 10
    python tools/bench_node.py --realtime true --seconds 10
    python tools/bench_node.py --breakdown        # free run's cost per sample by part, in-process
    python tools/bench_node.py --windows 0:10,25:35,290:300   # free run's cost per simulated second
                                                              # in windows of simulated time
    python tools/bench_node.py --latency 30 -p excitation.amplitude:=1.0   # services, diagnostics and
                                                              # stop while the physics cannot keep up

Starts ``python -m spherical_joint_sim.ros.node`` on config/truss_cell.yaml in a private ROS domain
(loopback only), subscribes to /diagnostics (or /clock) from this process, and prints the node's own
diagnostics (real-time factor, overruns, tick-interval jitter p99). The subscriber to wrench,
ball_pose and socket_pose is a third process, ``tools/bench_subscriber.py``'s (what a user would
write: rclpy's EventsExecutor, raw callbacks counting each message by its header stamp, unless
``--sub-executor`` / ``--sub-messages`` say otherwise): it reports, per topic, how many of the messages
the node published it received (the stamps are a sequence: none skipped), so whether it kept up.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "truss_cell.yaml"


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads) from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def private_ros() -> None:
    """A ROS domain of this process's own (0-101, as the tests), loopback only; the checkout importable."""
    os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 102))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    sys.path.insert(0, str(ROOT))


def on_cpu(cpu: int | None):
    """A ``preexec_fn`` that keeps a child (all its threads) on one CPU; None: no pinning."""
    return None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))


#: The checkout whose node is measured (``--checkout``; default this one).
NODE_ROOT = ROOT


def child_env(profile: str | None = None) -> dict:
    """A child's environment: the measured checkout importable; a Fast DDS XML profile if given."""
    env = dict(os.environ, PYTHONPATH=str(NODE_ROOT))
    if profile:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(Path(profile).resolve())
    return env


def start_node(realtime: str, extra: list[str], fifo: int | None = None, cpu: int | None = None,
               profile: str | None = None) -> subprocess.Popen:
    """The node on config/truss_cell.yaml in a subprocess (under ``chrt -f fifo`` if given, on
    ``cpu`` alone if given, with a Fast DDS profile if given)."""
    cmd = (["chrt", "-f", str(fifo)] if fifo else []) + [
        sys.executable, "-m", "spherical_joint_sim.ros.node", "--ros-args", "--params-file",
        str(NODE_ROOT / "config" / "truss_cell.yaml"), "-p", f"node.realtime:={realtime}"]
    for e in extra:
        cmd += ["-p", e]
    return subprocess.Popen(cmd, env=child_env(profile), preexec_fn=on_cpu(cpu), cwd=NODE_ROOT)


def node_rate(extra: list[str]) -> float:
    """node.rate [Hz] of the run: a ``-p node.rate:=X`` given, else config/truss_cell.yaml's."""
    for e in extra:
        name, _, value = e.partition(":=")
        if name == "node.rate":
            return float(value)
    import yaml
    return float(yaml.safe_load(CONFIG.read_text())["spherical_joint_sim"]["ros__parameters"]["node"]["rate"])


class Subscriber:
    """The subscriber to the sample topics in a process of its own (``bench_subscriber.py --role
    node-subscriber``): started before the node, ``ready`` once it sees the node's three
    publishers; ``finish`` stops it and returns its report (per topic received and published)."""

    def __init__(self, args, rate: float, windows: list[tuple[float, float]] | None = None):
        cmd = [sys.executable, str(ROOT / "tools" / "bench_subscriber.py"), "--role", "node-subscriber",
               "--executor", args.sub_executor, "--depth", str(args.sub_depth),
               "--step-ns", str(int(round(1e9 / rate))), "--reliability", args.sub_reliability]
        cmd += [] if args.sub_messages else ["--raw"]
        cmd += ["--windows", ",".join(f"{a!r}:{b!r}" for a, b in windows)] if windows else []
        self.kind = (f"{args.sub_executor} executor, {'message' if args.sub_messages else 'raw'} "
                     f"callbacks, keep last {args.sub_depth or 'all'}, {args.sub_reliability}"
                     f"{', on CPU 1' if args.pin else ''}"
                     f"{', Fast DDS profile ' + Path(args.fastdds_profile).name if args.fastdds_profile else ''}")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=child_env(args.fastdds_profile),
                                     preexec_fn=on_cpu(1 if args.pin else None))
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def ready(self) -> bool:
        return "ready\n" in self.lines

    def warmed_up(self) -> None:
        """Count from here on (the report's ``since_first``, CPU and wall time)."""
        self.proc.send_signal(signal.SIGUSR1)

    def finish(self, timeout: float = 30) -> dict | None:
        """SIGTERM (it reports and exits); None if it died or said nothing."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._reader.join(timeout=5)
        reports = [line for line in self.lines if line.startswith("{")]
        return json.loads(reports[-1]) if reports else None


def print_kept_up(counts: dict[str, list[int]], indent: str = "    ") -> bool:
    """Per topic received / published; whether every message was received."""
    for topic, (received, published) in counts.items():
        print(f"{indent}{topic:12s} received {received:7d} of {published:7d} published, missed "
              f"{published - received} ({100 * (published - received) / max(published, 1):.2f} %)")
    return all(r == p for r, p in counts.values())


def spin_while(probe, condition) -> None:
    import rclpy
    while condition():
        rclpy.spin_once(probe, timeout_sec=0.05)


def stop(node: subprocess.Popen, probe, timeout: float, subscriber: Subscriber | None = None) -> dict | None:
    """SIGINT to the node (it closes cleanly), then the probe and rclpy down; the subscriber's report
    after 0.5 s more to take what is still queued (None without a subscriber)."""
    import rclpy
    node.send_signal(signal.SIGINT)
    try:
        node.wait(timeout=timeout)
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        report = None
        if subscriber is not None:
            time.sleep(0.5)
            report = subscriber.finish()
    return report


def breakdown(rounds: int = 7, reps: int = 20) -> int:
    """Free run in this process, no subscriber: thread CPU time per sample of each part of a batch
    (best of ``rounds``), a one-sample step as a real-time tick does it, the executor's cost per
    callback (a guard condition doing nothing), and a full garbage collection after start-up with
    and without ``gc.freeze`` (what the node does before a real-time run)."""
    private_ros()
    import gc

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from spherical_joint_sim.interface import topics as T
    from spherical_joint_sim.recording import cdr_payloads
    from spherical_joint_sim.ros import node as N
    from spherical_joint_sim.simulation.supervisor import finite_rows
    argv = ["node", "--ros-args", "--params-file", str(CONFIG),
            "-p", "node.realtime:=false", "-p", "node.marker_rate:=0.0"]
    rclpy.init(args=argv)
    node = N.SphericalJointSimNode(argv)                 # not started: driven by hand below
    node.diag_timer.cancel()
    batch, sim, out = node.driver.batch, node.sim, node.out

    def per_call(f, calls: int = reps) -> float:
        best = float("inf")
        for _ in range(rounds):
            t = time.thread_time()
            for _ in range(calls):
                f()
            best = min(best, (time.thread_time() - t) / calls)
        return best * 1e6

    def per_sample(f) -> float:
        return per_call(f) / batch

    def full_collection_ms() -> float:
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            gc.collect()
            best = min(best, time.perf_counter() - t)
        return best * 1e3

    collect_ms = full_collection_ms()
    gc.freeze()
    frozen_collect_ms = full_collection_ms()
    gc.unfreeze()

    samples = sim.step(batch)
    payloads = cdr_payloads(samples, node.frames)

    def publish():                         # rclpy's Publisher.publish per message (for reference)
        for i in range(batch):
            for topic, pub in out.sample_pubs:
                pub.publish(payloads[topic][i].tobytes())

    rows = {"Simulation.step (physics, samples)": per_sample(lambda: sim.step(batch)),
            "finite_rows (non-finite check)": per_sample(lambda: finite_rows(samples)),
            "interface.topics.message_values": per_sample(lambda: T.message_values(samples)),
            "publishing._payloads (serialization, kept buffers)": per_sample(lambda: out._payloads(samples)),
            "  same with recording.cdr_payloads": per_sample(lambda: cdr_payloads(samples, node.frames)),
            "publishing._send: 3 publishes (no subscriber)": per_sample(lambda: out._send(payloads)),
            "  same with 3 x Publisher.publish": per_sample(publish),
            "whole _advance (all but the reference)": per_sample(lambda: node._advance(batch))}
    single = {"Simulation.step(1)": per_call(lambda: sim.step(1), 200),
              "_advance(1) (a real-time tick's work)": per_call(lambda: node._advance(1), 200)}
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    guard = node.create_guard_condition(lambda: guard.trigger())
    guard.trigger()
    best = float("inf")
    for _ in range(rounds):
        t = time.thread_time()
        for _ in range(200):
            executor.spin_once(timeout_sec=0.1)
        best = min(best, (time.thread_time() - t) / 200)
    print(f"free run, batch of {batch} samples, thread CPU per sample, best of {rounds}:")
    for name, us in rows.items():
        print(f"  {name:50s} {us:6.2f} us")
    print(f"  {'executor wait + dispatch, per callback':50s} {best * 1e6:6.1f} us")
    print(f"one sample per call (a real-time tick), thread CPU per call, best of {rounds}:")
    for name, us in single.items():
        print(f"  {name:50s} {us:6.1f} us")
    print(f"full gc.collect() after start-up: {collect_ms:.1f} ms, after gc.freeze(): {frozen_collect_ms:.2f} ms")
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def parse_windows(text: str) -> list[tuple[float, float]]:
    """``0:10,25:35`` -> [(0, 10), (25, 35)]: the windows of ``spherical-joint-sim bench --windows``."""
    from spherical_joint_sim.analysis.bench import parse_windows as bench_windows
    try:
        return bench_windows(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def windows_bench(windows: list[tuple[float, float]], args) -> int:
    """Free run of the node until the last window's end; the node process's CPU time and the wall
    time per simulated second in each window of simulated time. The node's /clock (once per batch,
    every 50 ms of simulated time) marks where it is: each message is timestamped on arrival with
    the node's CPU time (/proc, 10 ms ticks) and the wall clock. The free run starts before this
    process has discovered the node, so the run is restarted (``~/reset``) once /clock arrives:
    the windows are measured from that t = 0 (same state and numbers as a fresh start), once the
    subscriber (if any) sees the node's publishers; it counts what it received per window."""
    private_ros()
    import rclpy
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    from spherical_joint_sim.interface import topics as T
    from spherical_joint_sim.ros.qos import rclpy_qos as qos_profile

    extra = args.p
    subscriber = Subscriber(args, node_rate(extra), windows) if args.subscriber else None
    node = start_node("false", extra, cpu=0 if args.pin else None, profile=args.fastdds_profile)
    rclpy.init()
    probe = rclpy.create_node("bench_probe")
    marks = []                               # (simulated s, node CPU s, wall s, subscriber CPU s)
    restarted = [False]                      # a /clock mark after the reset has been seen

    def on_clock(m):
        t = m.clock.sec + 1e-9 * m.clock.nanosec
        if reset_sent and not restarted[0]:
            if t > 1.0:
                return                       # still the run before the reset
            restarted[0] = True
            marks.clear()
        marks.append((t, cpu_seconds(node.pid), time.perf_counter(),
                      cpu_seconds(subscriber.proc.pid) if subscriber else 0.0))

    reset_sent = False
    probe.create_subscription(Clock, T.CLOCK, on_clock, qos_profile(T.TOPICS[T.CLOCK].qos))
    reset = probe.create_client(Trigger, "/spherical_joint_sim/reset")
    end = windows[-1][1]
    report = None
    try:
        spin_while(probe, lambda: (not marks or not reset.service_is_ready()
                                   or (subscriber and not subscriber.ready())) and node.poll() is None)
        future = reset.call_async(Trigger.Request())
        reset_sent = True
        spin_while(probe, lambda: not (future.done() and restarted[0]) and node.poll() is None)
        spin_while(probe, lambda: (not marks or marks[-1][0] < end) and node.poll() is None)
    finally:
        report = stop(node, probe, timeout=30, subscriber=subscriber)
    if not marks or marks[-1][0] < end:
        print(f"the node stopped at {marks[-1][0] if marks else 0:.3g} s of simulated time", file=sys.stderr)
        return 1
    sim, cpu, wall, sub_cpu = (np.array(c) for c in zip(*marks))
    print(f"node free run, {'one subscriber (' + subscriber.kind + ')' if subscriber else 'no subscriber'} "
          f"on the sample topics, {len(marks)} /clock marks (first at {sim[0]:.3g} s simulated)")
    print(f"  {'window [s simulated]':22s} {'CPU ms / sim s':>15s} {'wall ms / sim s':>16s} {'RTF':>7s}")
    first = None
    for i, (a, b) in enumerate(windows):
        a = max(a, sim[0])                   # /clock before discovery is not seen
        c = np.interp([a, b], sim, cpu)
        w = np.interp([a, b], sim, wall)
        cost, wall_cost = 1e3 * (c[1] - c[0]) / (b - a), 1e3 * (w[1] - w[0]) / (b - a)
        first = first or cost
        print(f"  {f'{a:.3g}-{b:.3g}':22s} {cost:15.2f} {wall_cost:16.2f} {1e3 / wall_cost:7.3g}"
              f"   ({cost / first:.2f}x the first window)")
        if report is not None:
            kept = print_kept_up(report["windows"][i])
            s = np.interp([a, b], sim, sub_cpu)
            print(f"    subscriber {'kept up' if kept else 'did NOT keep up'} at RTF {1e3 / wall_cost:.3g}; its "
                  f"process's CPU {1e3 * (s[1] - s[0]) / (b - a):.2f} ms / sim s, "
                  f"{100 * (s[1] - s[0]) / (w[1] - w[0]):.0f} % of one core")
    if subscriber is not None and report is None:
        print("the subscriber gave no report", file=sys.stderr)
        return 1
    return 0


def latency_bench(args) -> int:
    """Whether the node answers while it steps: a real-time node (``-p`` as given, e.g. a scene that
    cannot keep up) and, from this process, a GetParameters request every 0.1 s (each answered
    before the next is sent; 5 s without an answer counts as a timeout), /diagnostics counted with
    the largest gap between two, then SIGINT and the time until the node has exited."""
    private_ros()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter_client import AsyncParameterClient

    from spherical_joint_sim.interface import topics as T

    node = start_node(args.realtime or "true", args.p)
    rclpy.init()
    probe = rclpy.create_node("bench_probe")
    diags: list[tuple[float, str]] = []
    probe.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: diags.append(
        (time.monotonic(), {kv.key: kv.value for kv in m.status[0].values}.get("state", "?"))), 10)
    client = AsyncParameterClient(probe, "/spherical_joint_sim")
    latencies, timeouts, pending = [], 0, None
    try:
        spin_while(probe, lambda: not client.services_are_ready() and node.poll() is None)
        start = time.monotonic()
        next_request = start
        while time.monotonic() < start + args.latency and node.poll() is None:
            rclpy.spin_once(probe, timeout_sec=0.005)
            now = time.monotonic()
            if pending is None and now >= next_request:
                pending, next_request = (client.get_parameters(["joint.clearance"]), now), now + 0.1
            elif pending is not None and pending[0].done():
                latencies.append(now - pending[1])
                pending = None
            elif pending is not None and now - pending[1] > 5.0:
                timeouts, pending = timeouts + 1, None
        sent = time.monotonic()
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=120)
            stop_s = time.monotonic() - sent
        except subprocess.TimeoutExpired:
            stop_s = None                    # killed below
    finally:
        if node.poll() is None:
            node.kill()
        probe.destroy_node()
        rclpy.try_shutdown()
    seen = [t for t, _ in diags if t >= start]
    gaps = np.diff([start, *seen, sent])
    ms = 1e3 * np.array(latencies) if latencies else np.array([np.nan])
    print(f"node {' '.join('-p ' + e for e in args.p) or '(defaults)'}: {args.latency:g} s with a GetParameters "
          f"request every 0.1 s")
    print(f"  answered {len(latencies)}, timed out (5 s) {timeouts}; latency p50 {np.percentile(ms, 50):.3g} ms, "
          f"p99 {np.percentile(ms, 99):.3g} ms, max {ms.max():.3g} ms")
    print(f"  /diagnostics: {len(seen)} messages in {sent - start:.3g} s, largest gap {gaps.max():.3g} s; states "
          f"{sorted({state for t, state in diags if t >= start})}")
    print(f"  SIGINT to exit: {stop_s:.3g} s (exit status {node.returncode})" if stop_s is not None
          else "  SIGINT to exit: more than 120 s (killed)")
    return 0


def main() -> int:
    if "--breakdown" in sys.argv[1:]:
        return breakdown()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--breakdown", action="store_true",
                        help="per-part cost of a free-run batch in this process (no node subprocess)")
    parser.add_argument("--windows", type=parse_windows, default=None, metavar="A:B,C:D",
                        help="instead: the free run's cost per simulated second in windows of simulated "
                             "time, e.g. 0:10,25:35,290:300")
    parser.add_argument("--latency", type=float, default=None, metavar="SECONDS",
                        help="instead: the node's GetParameters latency, /diagnostics rate and time to stop "
                             "over this long (real time unless --realtime false; -p for the scene)")
    parser.add_argument("--checkout", type=Path, default=None, metavar="DIR",
                        help="run the node of another checkout (e.g. a git worktree of an older commit)")
    parser.add_argument("--subscriber", action="store_true",
                        help="with --windows: a subscriber to the sample topics (without --windows there is one "
                             "unless --no-subscriber)")
    parser.add_argument("--sub-executor", default="events", choices=("events", "single", "spin_once", "multi"),
                        help="how the subscriber spins (default events: rclpy.experimental.EventsExecutor)")
    parser.add_argument("--sub-messages", action="store_true",
                        help="the subscriber's callbacks take messages (default: raw=True, the serialized bytes)")
    parser.add_argument("--sub-depth", type=int, default=1000,
                        help="the subscriber's keep-last depth (default 1000; the node's is 100; 0: keep all)")
    parser.add_argument("--fastdds-profile", metavar="XML",
                        help="Fast DDS XML profile for the node and the subscriber (FASTRTPS_DEFAULT_PROFILES_FILE), "
                             "e.g. config/fastdds_large_shm.xml")
    parser.add_argument("--sub-reliability", choices=("reliable", "best_effort"), default="reliable",
                        help="the subscriber's reliability (best_effort takes a best-effort node too: "
                             "-p node.qos_reliability:=best_effort)")
    parser.add_argument("--pin", action="store_true",
                        help="the node on CPU 0 alone, the subscriber on CPU 1 alone (this process unpinned)")
    parser.add_argument("--realtime", choices=("true", "false"), help="pace to the wall clock or free run "
                        "(required without --windows / --breakdown)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured wall time")
    parser.add_argument("--warmup", type=float, default=2.0, help="wall time skipped after the first sample")
    parser.add_argument("--no-subscriber", action="store_true", help="do not subscribe to the sample topics")
    parser.add_argument("--fifo", type=int, metavar="PRIO",
                        help="run the node under SCHED_FIFO at this priority (chrt -f PRIO; needs the right)")
    parser.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE", help="extra parameter")
    args = parser.parse_args()
    if args.checkout is not None:
        global NODE_ROOT
        NODE_ROOT = args.checkout.resolve()
    if args.windows is not None:
        return windows_bench(args.windows, args)
    if args.latency is not None:
        return latency_bench(args)
    if args.realtime is None:
        parser.error("--realtime true|false is required (or --windows, or --breakdown)")

    private_ros()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from spherical_joint_sim.interface import topics as T

    subscriber = None if args.no_subscriber else Subscriber(args, node_rate(args.p))
    node = start_node(args.realtime, args.p, args.fifo, cpu=0 if args.pin else None, profile=args.fastdds_profile)
    rclpy.init()
    probe = rclpy.create_node("bench_probe")
    diags = []
    probe.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: diags.append(
        {"cpu": cpu_seconds(node.pid), "t": time.perf_counter(), **{kv.key: kv.value for kv in m.status[0].values}}), 10)
    try:
        spin_while(probe, lambda: not diags and node.poll() is None)
        end_warmup = time.perf_counter() + args.warmup
        spin_while(probe, lambda: time.perf_counter() < end_warmup
                   or (subscriber and not subscriber.ready() and subscriber.proc.poll() is None))
        if subscriber is not None:
            subscriber.warmed_up()
        diags.clear()
        end = time.perf_counter() + args.seconds
        spin_while(probe, lambda: time.perf_counter() < end)
    finally:
        report = stop(node, probe, timeout=15, subscriber=subscriber)
    rtf = [float(d["real_time_factor"]) for d in diags]
    print(f"node: realtime={args.realtime}, {len(diags)} diagnostics windows")
    print(f"  real-time factor per ~1 s window: median {np.median(rtf):.3g}, min {min(rtf):.3g}, max {max(rtf):.3g}")
    sim = float(diags[-1]["sim_time_s"]) - float(diags[0]["sim_time_s"])
    cpu = diags[-1]["cpu"] - diags[0]["cpu"]
    if args.realtime == "true":
        print(f"  node process CPU: {100 * cpu / (diags[-1]['t'] - diags[0]['t']):.0f} % of one core")
    else:
        print(f"  node process CPU: {sim / cpu:.3g} s simulated per CPU second (all threads)")
    print(f"  overruns during the measurement: {int(diags[-1]['overruns']) - int(diags[0]['overruns'])}")
    if args.realtime == "true":
        print(f"  tick-interval jitter p99 (node, last 10 s): {diags[-1]['period_jitter_p99_ms']} ms")
    if subscriber is not None:
        if report is None:
            print("the subscriber gave no report", file=sys.stderr)
            return 1
        print(f"subscriber ({subscriber.kind}), after the warm-up, from each topic's first stamp "
              f"received to its last:")
        kept = print_kept_up(report["since_first"], indent="  ")
        print(f"  {'kept up' if kept else 'did NOT keep up'}; subscriber process CPU "
              f"{100 * report['cpu_s'] / report['wall_s']:.0f} % of one core (all its threads)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
