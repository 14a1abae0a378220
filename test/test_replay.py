"""``replay`` in a subprocess republishes a recording; an rclpy subscriber here receives it."""
from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")      # a machine without ROS skips these instead of erroring

from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock

from recording_helpers import synthetic_samples
from spherical_joint_sim.interface import topics as T
from spherical_joint_sim.recording import McapRecorder
from spherical_joint_sim.ros.qos import rclpy_qos

N = 400                                   # 0.4 s at 1 kHz


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    samples = synthetic_samples(N, seed=3)
    with McapRecorder(path, {"replay": True}, chunk_size=8 * 1024) as rec:
        rec.write(samples)
    return path, samples


@pytest.fixture
def ros():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("replay_listener", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def listen(node, types: dict[str, type]) -> dict[str, list]:
    got: dict[str, list] = {name: [] for name in types}
    for name, msg_type in types.items():
        qos = QoSProfile(depth=10 * N, reliability=ReliabilityPolicy.BEST_EFFORT
                         if name == T.CLOCK else ReliabilityPolicy.RELIABLE)
        node.create_subscription(msg_type, name,
                                 lambda m, name=name: got[name].append((time.monotonic(), m)), qos)
    return got


def spin_until(executor, done, child, timeout):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        if child.poll() not in (None, 0):
            break
    end = time.monotonic() + 0.3                  # stragglers
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def stamps(msgs):
    return [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in msgs]


def test_replay_republishes_in_order_with_values(bag, ros, python, subprocess_env):
    path, s = bag
    node, executor = ros
    got = listen(node, {"/wrench": WrenchStamped, "/ball_pose": PoseStamped,
                        "/socket_pose": PoseStamped, "/excitation": Vector3Stamped,
                        T.CLOCK: Clock})
    child = subprocess.Popen([python, "-m", "spherical_joint_sim.ros.replay", str(path), "--clock",
                              "--wait-subscribers", "15", "--delay", "0.3"],
                             env=subprocess_env, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: all(len(got[k]) >= N for k in got if k != T.CLOCK),
                   child, 30)
        _, err = child.communicate(timeout=15)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0, err
    assert f"replayed {4 * N} messages" in err
    expected = (np.arange(N) * 1_000_000).tolist()
    for name in ("/wrench", "/ball_pose", "/socket_pose", "/excitation"):
        assert stamps(got[name]) == expected, name           # all, in order
    ball = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                     for _, m in got["/ball_pose"]])
    np.testing.assert_array_equal(ball, s.ball_position)
    force = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
                      for _, m in got["/wrench"]])
    np.testing.assert_array_equal(force, T.to_socket_axes(s.force, s.socket_orientation))
    assert {m.header.frame_id for _, m in got["/wrench"]} == {"socket"}
    # /clock follows log time (best effort: most, not necessarily all, arrive).
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in got[T.CLOCK]]
    assert len(clock) > N // 2 and clock == sorted(clock) and set(clock) <= set(expected)
    # Original timing: 0.4 s of data takes about 0.4 s.
    arrival = [t for t, _ in got["/ball_pose"]]
    assert 0.3 < arrival[-1] - arrival[0] < 2.0


def test_replay_rate_topics_loop_and_qos(bag, ros, python, subprocess_env):
    path, _ = bag
    node, executor = ros
    got = listen(node, {"/ball_pose": PoseStamped, "/wrench": WrenchStamped})
    child = subprocess.Popen([python, "-m", "spherical_joint_sim.ros.replay", str(path), "--rate",
                              "4", "--loop", "--topics", "ball_pose", "--wait-subscribers", "15"],
                             env=subprocess_env, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: len(got["/ball_pose"]) >= 2 * N + 10, child, 30)
        publishers = node.get_publishers_info_by_topic("/ball_pose")
    finally:
        child.terminate()
        child.wait(10)
    assert len(got["/ball_pose"]) >= 2 * N + 10                # looped past the end
    assert got["/wrench"] == []                                  # filtered out
    first = stamps(got["/ball_pose"])
    assert first[:N] == (np.arange(N) * 1_000_000).tolist() and first[N] == 0
    arrival = [t for t, _ in got["/ball_pose"]][:N]
    assert arrival[-1] - arrival[0] < 0.4                        # 0.4 s at 4x ~ 0.1 s
    offered = [p.qos_profile for p in publishers if p.node_name == "replay"]
    assert len(offered) == 1
    assert offered[0].reliability == rclpy_qos(T.SAMPLE_QOS).reliability
    assert offered[0].durability == rclpy_qos(T.SAMPLE_QOS).durability


def test_replay_reports_bad_file(tmp_path, python, subprocess_env):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"nothing")
    result = subprocess.run([python, "-m", "spherical_joint_sim.ros.replay", str(bad)],
                            env=subprocess_env, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "bad.mcap is not an MCAP file" in result.stderr     # a bad path: 2


def test_replay_waits_only_for_sample_topics(bag, ros, python, subprocess_env):
    """A listener of the sample topics only (nobody reads /excitation): replay starts as soon as they
    are matched instead of waiting out --wait-subscribers, and says nothing about missing ones."""
    path, _ = bag
    node, executor = ros
    got = listen(node, {"/wrench": WrenchStamped, "/ball_pose": PoseStamped, "/socket_pose": PoseStamped})
    start = time.monotonic()
    child = subprocess.Popen([python, "-m", "spherical_joint_sim.ros.replay", str(path),
                              "--wait-subscribers", "20"],
                             env=subprocess_env, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: all(len(v) >= N for v in got.values()), child, 40)
        _, err = child.communicate(timeout=15)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0, err
    assert time.monotonic() - start < 15, "replay waited for a subscriber on /excitation"
    assert "not every" not in err, err
    assert all(len(v) == N for v in got.values())


def test_replay_refuses_a_bad_rate(bag, python, subprocess_env):
    path, _ = bag
    result = subprocess.run([python, "-m", "spherical_joint_sim.ros.replay", str(path), "--rate", "0"],
                            env=subprocess_env, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "--rate" in result.stderr and "positive" in result.stderr
    assert "Traceback" not in result.stderr


def test_replay_refuses_payloads_that_are_not_their_recorded_type(tmp_path, ros, python, subprocess_env):
    """100 std_msgs/String payloads recorded under PoseStamped: none is published, the refusal is
    said once and counted; the good topic of the same file plays."""
    from mcap.writer import Writer
    from spherical_joint_sim.interface.msgdefs import DEFINITIONS
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("geometry_msgs/msg/PoseStamped", "ros2msg",
                                DEFINITIONS["geometry_msgs/msg/PoseStamped"].encode())
        bad = w.register_channel("/ball_pose", "cdr", sid)
        good = w.register_channel("/socket_pose", "cdr", sid)
        from spherical_joint_sim.recording import cdr_payloads
        payloads = cdr_payloads(synthetic_samples(100, seed=1))[T.SOCKET_POSE]
        for i in range(100):
            t = 1_000_000 * (i + 1)
            w.add_message(bad, log_time=t, publish_time=t, data=b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00")
            w.add_message(good, log_time=t, publish_time=t, data=bytes(payloads[i]))
        w.finish()
    node, executor = ros
    got = listen(node, {"/ball_pose": PoseStamped, "/socket_pose": PoseStamped})
    child = subprocess.Popen([python, "-m", "spherical_joint_sim.ros.replay", str(path), "--rate", "2",
                              "--wait-subscribers", "10"], env=subprocess_env, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: len(got["/socket_pose"]) >= 100, child, 40)
        _, err = child.communicate(timeout=15)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0, err
    assert len(got["/socket_pose"]) == 100 and got["/ball_pose"] == []
    assert err.count("does not decode") == 1 and "/ball_pose 100" in err
