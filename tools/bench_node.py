"""Benchmark the node (not a test): real-time factor of a free run, tick jitter of a real-time run.

    python tools/bench_node.py --realtime false --seconds 10
    python tools/bench_node.py --realtime true --seconds 10

Starts ``python -m spherical_joint_sim.ros.node`` on config/truss_cell.yaml in a private ROS domain
(loopback only), subscribes to wrench, ball_pose, socket_pose and /diagnostics from this process,
and prints the node's own diagnostics (real-time factor, overruns, tick-interval jitter p99) and what
the subscriber saw (messages per second, inter-arrival p99).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads) from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realtime", choices=("true", "false"), required=True)
    parser.add_argument("--seconds", type=float, default=10.0, help="measured wall time")
    parser.add_argument("--warmup", type=float, default=2.0, help="wall time skipped after the first sample")
    parser.add_argument("--no-subscriber", action="store_true", help="do not subscribe to the sample topics")
    parser.add_argument("--fifo", type=int, metavar="PRIO",
                        help="run the node under SCHED_FIFO at this priority (chrt -f PRIO; needs the right)")
    parser.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE", help="extra parameter")
    args = parser.parse_args()

    os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 102))   # 0-101, as the tests
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    sys.path.insert(0, str(ROOT))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    from spherical_joint_sim.interface import topics as T
    from spherical_joint_sim.ros.qos import rclpy_qos as qos_profile

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = (["chrt", "-f", str(args.fifo)] if args.fifo else []) + [sys.executable, "-m", "spherical_joint_sim.ros.node", "--ros-args", "--params-file",
           str(ROOT / "config" / "truss_cell.yaml"), "-p", f"node.realtime:={args.realtime}"]
    for extra in args.p:
        cmd += ["-p", extra]
    node = subprocess.Popen(cmd, env=env)
    rclpy.init()
    probe = rclpy.create_node("bench_probe")
    arrivals, diags = [], []
    qos = qos_profile(T.SAMPLE_QOS)
    if not args.no_subscriber:
        probe.create_subscription(WrenchStamped, T.WRENCH, lambda m: arrivals.append(time.perf_counter()), qos)
        probe.create_subscription(PoseStamped, T.BALL_POSE, lambda m: None, qos)
        probe.create_subscription(PoseStamped, T.SOCKET_POSE, lambda m: None, qos)
    probe.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: diags.append(
        {"cpu": cpu_seconds(node.pid), "t": time.perf_counter(), **{kv.key: kv.value for kv in m.status[0].values}}), 10)
    try:
        while not diags and node.poll() is None:
            rclpy.spin_once(probe, timeout_sec=0.05)
        end_warmup = time.perf_counter() + args.warmup
        while time.perf_counter() < end_warmup:
            rclpy.spin_once(probe, timeout_sec=0.05)
        arrivals.clear()
        diags.clear()
        end = time.perf_counter() + args.seconds
        while time.perf_counter() < end:
            rclpy.spin_once(probe, timeout_sec=0.05)
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=15)
        probe.destroy_node()
        rclpy.try_shutdown()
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
    if arrivals:
        gaps = np.diff(arrivals) * 1e3
        print(f"subscriber: {len(arrivals) / args.seconds:.0f} wrench msg/s, inter-arrival "
              f"p50 {np.percentile(gaps, 50):.3f} ms, p99 {np.percentile(gaps, 99):.3f} ms, max {gaps.max():.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
