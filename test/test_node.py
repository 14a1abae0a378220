"""The ROS 2 node in a subprocess, observed from a probe node in the test process (DDS on loopback,
private ROS domain from conftest)."""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from spherical_joint_sim.interface import topics as T  # noqa: E402
from spherical_joint_sim.ros.qos import rclpy_qos as qos_profile  # noqa: E402
from spherical_joint_sim.core.scene import Scene  # noqa: E402
from spherical_joint_sim.simulation import Simulation, simulate  # noqa: E402

NODE = "/spherical_joint_sim"


# ---- harness -------------------------------------------------------------------------------------
class NodeProcess:
    """``python -m spherical_joint_sim.ros.node --ros-args --params-file F -p name:=value ...``."""

    def __init__(self, env, params_file, overrides: dict, cmd=None, ros_args=()):
        args = ["--ros-args", "--params-file", str(params_file), *ros_args]
        for name, value in overrides.items():
            args += ["-p", f"{name}:={value}"]
        self.cmd = (cmd or [sys.executable, "-m", "spherical_joint_sim.ros.node"]) + args
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.output = ""

    def stop(self, sig=signal.SIGINT, timeout=15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.output, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.output, _ = self.proc.communicate()
            pytest.fail(f"node did not stop within {timeout} s of {sig!r}:\n{self.output}")
        return self.proc.returncode


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Probe:
    """A test-side node: subscriptions that store (stamp_ns, values) per topic, a publisher, clients."""

    def __init__(self, context):
        self.node = rclpy.create_node("probe", context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.got = {T.WRENCH: [], T.BALL_POSE: [], T.SOCKET_POSE: [], "clock": [], "diag": []}
        self.frames = set()
        qos = {name: qos_profile(spec.qos) for name, spec in T.TOPICS.items()}
        n = self.node
        self.subs = [
            n.create_subscription(WrenchStamped, T.WRENCH, self._wrench, qos[T.WRENCH]),
            n.create_subscription(PoseStamped, T.BALL_POSE, lambda m: self._pose(T.BALL_POSE, m), qos[T.BALL_POSE]),
            n.create_subscription(PoseStamped, T.SOCKET_POSE, lambda m: self._pose(T.SOCKET_POSE, m),
                                  qos[T.SOCKET_POSE]),
            n.create_subscription(Clock, T.CLOCK, lambda m: self.got["clock"].append(_ns(m.clock)), qos[T.CLOCK]),
            n.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: self.got["diag"].append(m), 10),
        ]
        self.excitation = n.create_publisher(Vector3Stamped, T.EXCITATION, qos[T.EXCITATION])
        self.params = AsyncParameterClient(n, NODE)
        self.reset = n.create_client(Trigger, NODE + "/reset")

    def _wrench(self, m):
        f, t = m.wrench.force, m.wrench.torque
        self.frames.add((T.WRENCH, m.header.frame_id))
        self.got[T.WRENCH].append((_ns(m.header.stamp), (f.x, f.y, f.z, t.x, t.y, t.z)))

    def _pose(self, topic, m):
        p, q = m.pose.position, m.pose.orientation
        self.frames.add((topic, m.header.frame_id))
        self.got[topic].append((_ns(m.header.stamp), (p.x, p.y, p.z, q.x, q.y, q.z, q.w)))

    def spin_until(self, condition, timeout: float, what: str, proc: NodeProcess | None = None):
        end = time.monotonic() + timeout
        while not condition():
            if proc is not None and proc.proc.poll() is not None:
                pytest.fail(f"node exited ({proc.proc.returncode}) while waiting for {what}:\n"
                            + proc.proc.communicate()[0])
            if time.monotonic() > end:
                pytest.fail(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait(self, future, timeout=10.0, what="a service response"):
        self.spin_until(future.done, timeout, what)
        return future.result()

    def clear(self):
        for v in self.got.values():
            v.clear()

    def array(self, topic):
        """(stamps_ns, values) of a topic as arrays."""
        data = self.got[topic]
        return np.array([s for s, _ in data], dtype=np.int64), np.array([v for _, v in data])

    def last_diagnostics(self) -> dict:
        status = self.got["diag"][-1].status[0]
        return {"message": status.message, "level": status.level, **{kv.key: kv.value for kv in status.values}}

    def destroy(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def probe(context):
    p = Probe(context)
    yield p
    p.destroy()


@pytest.fixture
def start_node(subprocess_env, default_params_file):
    started = []

    def start(**overrides):
        node = NodeProcess(subprocess_env, default_params_file,
                           {k.replace("__", "."): v for k, v in overrides.items()})
        started.append(node)
        return node

    yield start
    for node in started:
        if node.proc.poll() is None:
            node.proc.kill()
            node.proc.communicate()


def scene_of(default_params_file, **overrides) -> Scene:
    return Scene.from_yaml(default_params_file).with_values(
        {k.replace("__", "."): v for k, v in overrides.items()})


def offline_values(samples, dt_ns: int) -> tuple[dict, np.ndarray]:
    """Message values of an offline run per topic, and the sample index of each stamp."""
    return T.message_values(samples), T.stamp_ns(samples.t) // dt_ns


def assert_matches_offline(probe, samples, dt_ns, topics=(T.WRENCH, T.BALL_POSE, T.SOCKET_POSE), since=0):
    expected, _ = offline_values(samples, dt_ns)
    for topic in topics:
        stamps, values = probe.array(topic)
        stamps, values = stamps[since:], values[since:]
        assert len(stamps) > 0, f"no {topic} messages"
        k = stamps // dt_ns
        assert np.all(stamps == k * dt_ns), f"{topic}: stamps are not multiples of the period"
        keep = k < len(samples)
        assert keep.sum() > 0
        np.testing.assert_allclose(values[keep], expected[topic][k[keep]], rtol=1e-12, atol=1e-15,
                                   err_msg=f"{topic} differs from the offline simulation")


# ---- tests ---------------------------------------------------------------------------------------
def test_free_run_publishes_the_offline_simulation(start_node, probe, default_params_file):
    """realtime false: wrench/poses/clock at increasing sim-time stamps, finite, equal to simulate()."""
    node = start_node(node__realtime="false")
    probe.spin_until(lambda: len(probe.got[T.WRENCH]) > 500 and len(probe.got[T.SOCKET_POSE]) > 500
                     and probe.got["clock"], 30, "500 samples from the node", node)
    assert node.stop(signal.SIGINT) == 0, node.output
    scene = scene_of(default_params_file, node__realtime=False)
    dt_ns = int(T.stamp_ns(scene.sample_interval))
    for topic in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE):
        stamps, values = probe.array(topic)
        assert np.all(np.diff(stamps) > 0), f"{topic}: stamps not increasing"
        assert np.all(np.isfinite(values))
        # consecutive received messages are one period apart (most of them: none dropped in between)
        assert np.median(np.diff(stamps)) == dt_ns
    assert probe.frames == {(T.WRENCH, "socket"), (T.BALL_POSE, "world"), (T.SOCKET_POSE, "world")}
    clock = np.array(probe.got["clock"])
    assert np.all(np.diff(clock) > 0) and clock[-1] % dt_ns == 0
    last = max(probe.array(T.WRENCH)[0][-1], probe.array(T.SOCKET_POSE)[0][-1])
    samples = simulate(scene, last * 1e-9)
    assert_matches_offline(probe, samples, dt_ns)
    # the contact is exercised (the comparison is not between zeros)
    assert np.abs(probe.array(T.WRENCH)[1]).max() > 1.0


def test_realtime_rate_and_stale_input_fallback(start_node, probe):
    """realtime true at 200 Hz, topic input: messages at the configured rate; a held input decays to
    zero after node.input_timeout without messages."""
    node = start_node(node__realtime="true", node__rate=200.0, excitation__source="topic",
                      node__input_timeout=0.3)
    probe.spin_until(lambda: probe.excitation.get_subscription_count() > 0
                     and len(probe.got[T.SOCKET_POSE]) > 5, 30, "the node", node)
    probe.clear()
    t0 = time.monotonic()
    probe.spin_for(1.0)
    wall = time.monotonic() - t0
    stamps, _ = probe.array(T.WRENCH)
    assert 0.7 * 200 * wall < len(stamps) < 1.1 * 200 * wall + 5, f"{len(stamps)} messages in {wall:.2f} s"
    assert np.all(np.diff(stamps) == 5_000_000), "stamps are not one period (5 ms) apart"

    u = (4e-4, -2e-4, 1e-4)
    probe.excitation.publish(_vector(*u))
    probe.clear()
    probe.spin_for(0.2)                                       # inside the timeout: held
    held = probe.array(T.SOCKET_POSE)[1][-1, :3]
    np.testing.assert_allclose(held, u, rtol=1e-12)
    probe.spin_for(0.3 + 5 * 0.3)                             # timeout + 5 time constants
    _, poses = probe.array(T.SOCKET_POSE)
    r = np.linalg.norm(poses[:, :3], axis=1)
    assert r[-1] < 0.02 * np.linalg.norm(u), "the stale input did not decay to zero"
    assert np.all(np.diff(r[np.argmax(r):]) <= 0), "the decay is not monotonic"
    probe.spin_until(lambda: probe.got["diag"] and "stale" in probe.last_diagnostics()["message"], 3,
                     "a diagnostics warning about the stale input", node)
    assert node.stop(signal.SIGTERM) == 0, node.output
    assert "input decays to zero" in node.output


def _vector(x, y, z, frame="world"):
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = float(x), float(y), float(z)
    return msg


def test_lockstep_topic_excitation_matches_offline_and_drops_bad_input(start_node, probe, default_params_file):
    """realtime false + excitation topic: each accepted message advances one period (handshake);
    the response equals an offline Simulation fed the same inputs; bad messages change nothing."""
    node = start_node(node__realtime="false", excitation__source="topic")
    probe.spin_until(lambda: probe.excitation.get_subscription_count() > 0
                     and probe.subs[0].get_publisher_count() > 0, 30, "discovery", node)
    probe.spin_for(0.3)
    scene = scene_of(default_params_file, node__realtime=False, excitation__source="topic")
    dt_ns = int(T.stamp_ns(scene.sample_interval))
    sim = Simulation(scene)
    blocks = [sim.current_sample()]
    rng = np.random.default_rng(7)
    direction = np.array([0.8, 0.0, 0.6])
    bad = {20: (math.nan, 0, 0, "world"), 40: (0, 0, 2.0, ""), 60: (1e-4, 0, 0, "map"),
           61: (0, math.inf, 0, "base")}
    n = 80
    for k in range(n):
        if k in bad:
            probe.excitation.publish(_vector(*bad[k]))
        u = 1.5e-3 * math.sin(0.8 * k) * direction + 1e-4 * rng.standard_normal(3)
        probe.excitation.publish(_vector(*u, frame=("", "world", "base")[k % 3]))
        sim.set_input(u)
        blocks.append(sim.step(1))
        probe.spin_until(lambda: probe.got[T.WRENCH] and probe.got[T.WRENCH][-1][0] >= (k + 1) * dt_ns,
                         10, f"the response to input {k}", node)
    probe.spin_for(0.2)
    from spherical_joint_sim.core.samples import Samples
    samples = Samples.concatenate(blocks)
    stamps = probe.array(T.WRENCH)[0]
    assert stamps[-1] == n * dt_ns, "bad messages advanced the simulation"
    assert set((stamps // dt_ns).tolist()) >= set(range(1, n + 1))
    assert_matches_offline(probe, samples, dt_ns)
    probe.spin_until(lambda: probe.got["diag"] and probe.last_diagnostics()["inputs_received"] == str(n), 3,
                     "diagnostics after the last input", node)
    diag = probe.last_diagnostics()
    assert diag["mode"] == "lockstep" and diag["dropped_inputs"] == "4", diag
    assert node.stop(signal.SIGINT) == 0
    assert "excitation message dropped" in node.output


@pytest.mark.parametrize("override, name", [
    ({"joint.clearance": "-1e-3"}, "joint.clearance"),
    ({"model.friction": "sticky"}, "model.friction"),
    ({"joint.clearence": "1e-3"}, "joint.clearence"),
    ({"excitation.direction": "[1.0, 1.0, 0.0]"}, "excitation.direction"),
    ({"socket.angular_velocity": "[0.0, 0.0]"}, "socket.angular_velocity"),
    ({"node.record": "/proc/no/such/dir/run.mcap"}, "node.record"),
])
def test_invalid_parameters_refused_at_startup(subprocess_env, default_params_file, override, name):
    node = NodeProcess(subprocess_env, default_params_file, override)
    try:
        out, _ = node.proc.communicate(timeout=60)
    finally:
        if node.proc.poll() is None:
            node.proc.kill()
    assert node.proc.returncode == 2, out
    assert "invalid parameters" in out and name in out, out
    assert "Traceback" not in out, out
    if name == "joint.clearence":
        assert "did you mean 'joint.clearance'" in out, out


def test_parameters_declared_and_changed_at_run_time(start_node, probe):
    """Descriptors; int given for a float; refused changes keep the node running; accepted ones act."""
    node = start_node(node__realtime="false", joint__clearance=1, node__input_timeout=2,
                      excitation__arma_ma="[]")
    probe.spin_until(lambda: probe.params.services_are_ready() and len(probe.got[T.SOCKET_POSE]) > 10, 30,
                     "the node's parameter services", node)
    got = probe.wait(probe.params.get_parameters(["joint.clearance", "node.input_timeout"])).values
    assert [(v.type, v.double_value) for v in got] == [(Parameter.Type.DOUBLE.value, 1.0),
                                                       (Parameter.Type.DOUBLE.value, 2.0)]
    # `-p excitation.arma_ma:=[]` arrives untyped: declared as a double array *with* the value []
    # (issue 14: an unset parameter made GetParameters answer [] for every request naming it)
    empty = probe.wait(probe.params.describe_parameters(["excitation.arma_ma"])).descriptors[0]
    assert empty.type == Parameter.Type.DOUBLE_ARRAY.value
    got = probe.wait(probe.params.get_parameters(["excitation.arma_ma"])).values
    assert [(v.type, list(v.double_array_value)) for v in got] == [(Parameter.Type.DOUBLE_ARRAY.value, [])]
    # every declared name has a value (what `ros2 param dump` asks for)
    from spherical_joint_sim.core.parameters import PARAMETERS
    names = list(probe.wait(probe.params.list_parameters()).result.names)
    assert set(PARAMETERS) <= set(names)
    values = probe.wait(probe.params.get_parameters(names)).values
    assert len(values) == len(names) and all(v.type != Parameter.Type.NOT_SET.value for v in values)
    assert probe.wait(probe.params.get_parameters(["node.world_frame"])).values[0].string_value == "world"
    d = {x.name: x for x in probe.wait(probe.params.describe_parameters(
        ["joint.clearance", "solver.method", "model.contact_law", "excitation.seed"])).descriptors}
    r = d["joint.clearance"].floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 1.0) and "[m]" in d["joint.clearance"].description
    assert not d["joint.clearance"].read_only and d["solver.method"].read_only
    assert "hunt_crossley" in d["model.contact_law"].additional_constraints
    assert d["excitation.seed"].integer_range[0].from_value == 0

    def set_one(name, value):
        return probe.wait(probe.params.set_parameters([Parameter(name, value=value)])).results[0]

    refused = {"joint.clearance": 2.0, "solver.method": "rk4", "model.contact_law": "elastic",
               "joint.contact_damping": "high", "ball.link_stiffness": -5.0}
    for name, value in refused.items():
        result = set_one(name, value)
        assert not result.successful, name
        assert name in result.reason or "Wrong parameter type" in result.reason, result.reason
    misspelt = set_one("joint.clearence", 5e-4)                          # refused with a suggestion
    assert not misspelt.successful and "did you mean 'joint.clearance'" in misspelt.reason, misspelt.reason
    deleted = probe.wait(probe.params.delete_parameters(["joint.clearance"])).results[0]
    assert not deleted.successful, deleted.reason                       # rclpy: static parameter
    assert probe.wait(probe.params.get_parameters(["joint.clearance"])).values[0].double_value == 1.0
    assert not set_one("excitation.arma_ma", [0.5]).successful              # read-only, even when empty
    assert set_one("use_sim_time", False).successful                      # rclpy's own parameter passes
    assert set_one("node.input_timeout", 1).successful                    # int for a float
    assert probe.wait(probe.params.get_parameters(["node.input_timeout"])).values[0].double_value == 1.0
    before = probe.got[T.SOCKET_POSE][-1][0]
    # the socket moves before the change (checked on what arrived so far, not on what is still queued:
    # how many old messages are queued when the change lands is a race)
    assert np.any(probe.array(T.SOCKET_POSE)[1][:, :3] != 0.0), "the socket never moved"
    assert set_one("excitation.amplitude", 0.0).successful                # takes effect at the next step
    probe.clear()
    probe.spin_until(lambda: len(probe.got[T.SOCKET_POSE]) > 400, 10, "poses after the change", node)
    stamps, poses = probe.array(T.SOCKET_POSE)
    assert stamps[0] > before, "the node stopped or restarted"
    np.testing.assert_array_equal(poses[-100:, :3], 0.0)
    assert node.stop(signal.SIGINT) == 0
    assert "parameter change refused: model.contact_law" in node.output


def test_reset_sigterm_and_recording(start_node, probe, default_params_file, tmp_path):
    """reset restarts at t = 0 (same numbers as a fresh run) into a new MCAP file; SIGTERM exits 0 and
    leaves both recordings readable."""
    from mcap.reader import make_reader
    path = tmp_path / "run.mcap"
    node = start_node(node__realtime="false", node__record=str(path))
    probe.spin_until(lambda: probe.reset.service_is_ready() and len(probe.got[T.BALL_POSE]) > 200, 30,
                     "the node", node)
    result = probe.wait(probe.reset.call_async(Trigger.Request()))
    assert result.success and "run-1.mcap" in result.message
    mark = len(probe.got[T.BALL_POSE])
    probe.spin_until(lambda: len(probe.got[T.BALL_POSE]) > mark + 200, 20, "samples after the reset", node)
    all_stamps = probe.array(T.BALL_POSE)[0]
    stamps = all_stamps[mark:]
    restart = int(np.argmax(np.diff(stamps) < 0)) + 1 if np.any(np.diff(stamps) < 0) else 0
    # stamps jump back, within what arrived after the reset or against the last one before it (the
    # probe may miss the first samples after the reset when it lags: a free run outpaces it and the
    # sample QoS keeps the last 100; the recording below starts at t = 0)
    assert restart > 0 or stamps[0] < all_stamps[mark - 1], "no restart from t = 0 after the reset"
    scene = scene_of(default_params_file, node__realtime=False)
    dt_ns = int(T.stamp_ns(scene.sample_interval))
    samples = simulate(scene, stamps.max() * 1e-9)
    assert_matches_offline(probe, samples, dt_ns, topics=(T.BALL_POSE,), since=mark + restart)
    assert node.stop(signal.SIGTERM) == 0, node.output
    # the shutdown report of each run names its recording
    assert f"recording {path}" in node.output and f"recording {tmp_path / 'run-1.mcap'}" in node.output
    assert "stopped after" in node.output and "overruns" in node.output
    for f in (path, tmp_path / "run-1.mcap"):
        with open(f, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count > 0, f
            topics = {c.topic for c in summary.channels.values()}
            assert {"/wrench", "/ball_pose", "/socket_pose"} <= topics
            first = next(reader.iter_messages(topics=["/ball_pose"]))[2]
            assert first.log_time == 0, f"{f} does not start at t = 0"


def test_realtime_overruns_are_counted_and_reported(start_node, probe):
    """A period that costs more than the period (50000 Euler steps per 1 ms, ~3 ms of work): overruns
    and a real-time factor below 1 in /diagnostics (WARN), stamps still one period apart."""
    node = start_node(node__realtime="true", solver__method="paper_euler", solver__time_step=2e-8)
    probe.spin_until(lambda: len(probe.got["diag"]) >= 3, 30, "three diagnostics messages", node)
    diag = probe.last_diagnostics()
    assert int(diag["overruns"]) > 0 and float(diag["real_time_factor"]) < 0.9, diag
    assert diag["level"] == b"\x01" and "overruns" in diag["message"]
    stamps = probe.array(T.WRENCH)[0]
    assert len(stamps) > 10 and np.all(np.diff(stamps) == 1_000_000)
    assert node.stop(signal.SIGINT) == 0


def test_exception_in_a_step_leaves_a_readable_recording(tmp_path, default_params_file, monkeypatch):
    """main() in this process; the 5th step raises: the error propagates, the MCAP is complete."""
    from mcap.reader import make_reader

    from spherical_joint_sim.ros import node as node_module
    from spherical_joint_sim.ros.pacing import FREE_RUN_BATCH_SECONDS
    calls = []
    advance = node_module.SphericalJointSimNode._advance

    def failing(self, n):
        calls.append(n)
        if len(calls) == 5:
            raise RuntimeError("injected failure")
        advance(self, n)

    monkeypatch.setattr(node_module.SphericalJointSimNode, "_advance", failing)
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError, match="injected failure"):
        node_module.main(["node", "--ros-args", "--params-file", str(default_params_file),
                          "-p", "node.realtime:=false", "-p", f"node.record:={path}",
                          "-p", "node.marker_rate:=0.0"])    # the sample topics only (markers are recorded too)
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    batch = round(FREE_RUN_BATCH_SECONDS * scene_of(default_params_file)["node.rate"])
    samples = 1 + 4 * batch                   # t = 0, then four batches before the failure
    assert summary.statistics.message_count == len(T.RECORDED_TOPICS) * samples


def test_exception_in_a_realtime_tick_propagates(tmp_path, default_params_file, monkeypatch):
    """main() in this process, real time: the 5th tick raises in the pacing thread; main() raises
    it (as a callback's), the pacing thread is stopped and the MCAP is complete."""
    from mcap.reader import make_reader

    from spherical_joint_sim.ros import node as node_module
    calls, threads = [], set()
    advance = node_module.SphericalJointSimNode._advance

    def failing(self, n):
        calls.append(n)
        threads.add(threading.current_thread().name)
        if len(calls) == 5:
            raise RuntimeError("injected failure")
        advance(self, n)

    monkeypatch.setattr(node_module.SphericalJointSimNode, "_advance", failing)
    path = tmp_path / "crash.mcap"
    switch = sys.getswitchinterval()
    with pytest.raises(RuntimeError, match="injected failure"):
        node_module.main(["node", "--ros-args", "--params-file", str(default_params_file),
                          "-p", "node.realtime:=true", "-p", f"node.record:={path}",
                          "-p", "node.marker_rate:=0.0"])
    assert threads == {"pacing"}
    assert not any(t.name == "pacing" for t in threading.enumerate())
    assert sys.getswitchinterval() == switch              # restored when the node closed
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    samples = 1 + sum(calls[:4])              # t = 0, then the periods of the four good ticks
    assert summary.statistics.message_count == len(T.RECORDED_TOPICS) * samples


class _FakeHandle:
    """Stands for rclpy's publisher handle: a context (entered while publishing) with publish_raw."""

    def __init__(self, topic, sent):
        self.topic, self.sent, self.entered = topic, sent, 0

    def __enter__(self):
        self.entered += 1

    def __exit__(self, *exc):
        self.entered -= 1

    def publish_raw(self, data):
        assert self.entered == 1 and isinstance(data, bytes)
        self.sent.append((self.topic, data))


def test_free_run_publishes_every_sample(default_params_file, context):
    """In this process, free run: every sample of every batch reaches the publishers' C++ publish
    (what DDS then sends; a Python subscriber cannot keep up to check it), once, in stamp order,
    wrench, ball_pose, socket_pose per sample, with the bytes of the offline simulation."""
    from types import SimpleNamespace

    from spherical_joint_sim.recording.cdr import FRAME_LEN_OFFSET, RECORD_HEADER
    from spherical_joint_sim.ros import node as node_module
    argv = ["node", "--ros-args", "--params-file", str(default_params_file), "-p", "node.realtime:=false",
            "-p", "node.marker_rate:=0.0"]
    node = node_module.SphericalJointSimNode(argv, context=context, cli_args=argv[1:])
    assert not node.realtime and node.pacing is None
    try:
        sent = []
        node.out.sample_pubs = tuple((topic, SimpleNamespace(handle=_FakeHandle(topic, sent)))
                                     for topic, _ in node.out.sample_pubs)
        for _ in range(3):
            node.driver.on_free_run()          # a batch each (no stepping thread: driven here)
        node._advance(7)                       # and a block of another length
        n = node.samples - 1                   # the t = 0 sample went to the real publishers
    finally:
        node.close()
        node.destroy_node()
    topics = (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE)
    assert n > 3 * node.driver.batch and len(sent) == 3 * n
    assert [topic for topic, _ in sent] == list(topics) * n
    scene = scene_of(default_params_file, node__realtime=False)
    dt_ns = int(T.stamp_ns(scene.sample_interval))
    expected = T.message_values(simulate(scene, n * dt_ns * 1e-9))
    frame_len = FRAME_LEN_OFFSET - RECORD_HEADER
    for j, topic in enumerate(topics):
        payloads = [data for _, data in sent[j::3]]
        sec = np.array([int.from_bytes(d[4:8], "little", signed=True) for d in payloads])
        nanosec = np.array([int.from_bytes(d[8:12], "little") for d in payloads])
        np.testing.assert_array_equal(sec * 1_000_000_000 + nanosec, dt_ns * np.arange(1, n + 1))
        k = expected[topic].shape[1]
        values = np.array([np.frombuffer(d[-8 * k:], dtype="<f8") for d in payloads])
        np.testing.assert_allclose(values, expected[topic][1:n + 1], rtol=1e-12, atol=1e-15)
        frame = payloads[0][frame_len + 4:frame_len + 4 + int.from_bytes(payloads[0][frame_len:frame_len + 4], "little")]
        assert frame.rstrip(b"\0").decode() == node.frames[topic]


def test_package_log_goes_to_the_node_alone_while_it_lives(default_params_file, context):
    """The package's log (the kernels' compile notice) goes to the node's rclpy log alone while the
    node lives (not also to a handler the command line installed), and the previous handlers are
    back once it is destroyed: nodes made one after another in a process do not pile up handlers."""
    import logging

    from spherical_joint_sim.ros import node as node_module
    from spherical_joint_sim.ros.log import ToRclpyLog
    log = logging.getLogger("spherical_joint_sim")
    before = (log.handlers[:], log.level, log.propagate)
    argv = ["node", "--ros-args", "--params-file", str(default_params_file), "-p", "node.realtime:=false",
            "-p", "node.marker_rate:=0.0"]
    for _ in range(2):
        node = node_module.SphericalJointSimNode(argv, context=context, cli_args=argv[1:])
        try:
            assert [type(h) for h in log.handlers] == [ToRclpyLog] and not log.propagate
        finally:
            node.close()
            node.destroy_node()
        assert (log.handlers, log.level, log.propagate) == before


def test_payload_buffers_are_the_recorders_bytes(default_params_file):
    """The node's preallocated serialization gives cdr_payloads' bytes, for every block length and
    when a length's buffers are reused; namespaced frames too."""
    from spherical_joint_sim.recording import cdr_payloads
    from spherical_joint_sim.ros.publishing import PayloadBuffers
    from spherical_joint_sim.simulation.supervisor import select_rows
    samples = simulate(scene_of(default_params_file), 0.12)
    for frames in (T.sample_frames(), T.sample_frames("cell1/world", "cell1/socket")):
        payloads = PayloadBuffers(frames)
        for a, b in ((0, 50), (50, 100), (100, 107), (107, 108), (3, 53), (0, 1)):
            block = select_rows(samples, np.arange(len(samples))[a:b])
            got, expected = payloads(block), cdr_payloads(block, frames)
            for topic in T.SAMPLE_TOPICS:
                assert got[topic].tobytes() == expected[topic].tobytes(), (topic, a, b)


def test_pacing_thread_holds_an_absolute_schedule():
    """PacingThread: ticks on deadlines k * period from its start (monotonic clock), a slow tick
    makes the next one skip to the next deadline after it (the pacer counts the missed ones as
    overruns), stop() waits for the running tick, an exception goes to on_error."""
    from spherical_joint_sim.ros.pacing import PacingThread, RealTimePacer
    period = 10_000_000
    pacer = RealTimePacer(period * 1e-9)
    ticks, errors = [], []

    def tick(now, next_deadline):
        ticks.append((now, next_deadline, pacer.due(now, next_deadline)))
        if len(ticks) == 10:
            time.sleep(5.5 * period * 1e-9)    # a slow tick: five deadlines pass
        if len(ticks) == 30:
            raise ValueError("tick failed")

    thread = PacingThread(period, tick, errors.append)
    thread.start()
    end = time.monotonic() + 5
    while not errors and time.monotonic() < end:
        time.sleep(0.01)
    thread.stop()
    assert not thread.running
    assert [str(e) for e in errors] == ["tick failed"] and len(ticks) == 30
    nows, deadlines, due = (np.array(c) for c in zip(*ticks))
    assert np.all(np.diff(deadlines) % period == 0) and np.all(nows < deadlines)
    assert np.all(deadlines - nows <= period)
    steps = np.diff(deadlines) // period      # 1 when on time (a loaded machine may add some)
    assert steps[9] >= 5, steps              # after the slow 10th tick: the deadline after it
    # the missed periods are caught up (at most max_catch_up at once: a loaded machine may stretch
    # the slow tick past it, the rest are lost periods) and counted
    np.testing.assert_array_equal(due[1:], np.minimum(steps, pacer.max_catch_up))
    assert pacer.overruns == int((steps - 1).sum())
    assert pacer.lost_periods == int(np.maximum(steps - pacer.max_catch_up, 0).sum())
    assert pacer.intervals.values().size == 29


def test_markers_in_a_namespaced_world_frame(subprocess_env, default_params_file, context):
    """Two cells on one graph: in namespace /cell1 the markers are in frame cell1/world; the ball
    sphere sits on ball_pose, the shell is 2 (R2 + clearance) wide, the arrow is the world force."""
    from visualization_msgs.msg import Marker, MarkerArray
    from spherical_joint_sim.ros.markers import force_scale
    node = NodeProcess(subprocess_env, default_params_file,
                       {"node.realtime": "true", "node.rate": "200.0", "node.marker_rate": "100.0",
                        "node.qos_reliability": "best_effort"}, ros_args=("-r", "__ns:=/cell1"))
    probe = rclpy.create_node("marker_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    markers, poses, wrenches = [], {}, {}
    best_effort = qos_profile(T.with_reliability(T.SAMPLE_QOS, "best_effort"))
    probe.create_subscription(MarkerArray, "/cell1/markers", markers.append, best_effort)
    probe.create_subscription(PoseStamped, "/cell1/ball_pose",
                              lambda m: poses.__setitem__(_ns(m.header.stamp), m), best_effort)
    probe.create_subscription(PoseStamped, "/cell1/socket_pose",
                              lambda m: poses.__setitem__(("s", _ns(m.header.stamp)), m), best_effort)
    probe.create_subscription(WrenchStamped, "/cell1/wrench",
                              lambda m: wrenches.__setitem__(_ns(m.header.stamp), m), best_effort)
    try:
        end = time.monotonic() + 60
        while len(markers) < 80 and time.monotonic() < end and node.proc.poll() is None:
            executor.spin_once(timeout_sec=0.02)
        offered = probe.get_publishers_info_by_topic("/cell1/ball_pose")
        assert node.stop(signal.SIGINT) == 0, node.output
    finally:
        executor.shutdown()
        probe.destroy_node()
    assert len(markers) >= 80, node.output
    assert [p.qos_profile.reliability for p in offered] == [best_effort.reliability]
    marker_stamps = np.array([_ns(a.markers[0].header.stamp) for a in markers])
    assert np.all(np.diff(marker_stamps) >= 10_000_000), "markers faster than node.marker_rate"
    scene = scene_of(default_params_file)
    r2, clearance = scene["joint.ball_radius"], scene["joint.clearance"]
    checked = contact = 0
    for array in markers:
        ball, shell, arrow = array.markers
        assert {m.header.frame_id for m in array.markers} == {"cell1/world"}
        assert (ball.type, shell.type, arrow.type) == (Marker.SPHERE, Marker.SPHERE, Marker.ARROW)
        assert shell.scale.x == pytest.approx(2 * (r2 + clearance)) and shell.color.a < 1.0
        assert ball.scale.x == pytest.approx(2 * r2)
        stamp = _ns(ball.header.stamp)
        if stamp not in poses or ("s", stamp) not in poses or stamp not in wrenches:
            continue
        # the sample topics are in the cell's own frames too
        assert poses[stamp].header.frame_id == poses[("s", stamp)].header.frame_id == "cell1/world"
        assert wrenches[stamp].header.frame_id == "cell1/socket"
        p, s = poses[stamp].pose, poses[("s", stamp)].pose
        assert (ball.pose.position.x, ball.pose.position.y, ball.pose.position.z) == (
            p.position.x, p.position.y, p.position.z)
        w, q = wrenches[stamp].wrench.force, s.orientation
        force = T.from_socket_axes(np.array([[w.x, w.y, w.z]]), np.array([[q.x, q.y, q.z, q.w]]))[0]
        start, end = arrow.points
        np.testing.assert_allclose([end.x - start.x, end.y - start.y, end.z - start.z],
                                   force * force_scale(scene), rtol=1e-9, atol=1e-15)
        d = np.array([p.position.x - s.position.x, p.position.y - s.position.y, p.position.z - s.position.z])
        in_contact = np.linalg.norm(d) - clearance >= 0
        contact += in_contact
        assert (ball.color.r > ball.color.g) == in_contact, "contact colour"
        checked += 1
    assert checked >= 40 and 0 < contact < checked, (checked, contact)


def test_disk_warning_and_shutdown_report(tmp_path):
    from spherical_joint_sim.ros.diagnostics import disk_warning, shutdown_report
    path = tmp_path / "run.mcap"
    assert disk_warning(path, 1.0) is None                                   # 1 B/s: years
    warning = disk_warning(path, 1e15)                                      # fills any disk in seconds
    assert warning is not None and str(path) in warning and "full" in warning
    report = shutdown_report(path, 1000, 1.0, 0.5, 3, 1, 2_000_000)
    assert "1000 samples" in report and "3 overruns" in report and str(path) in report and "2 MB" in report


def test_command_line_parameter_names(tmp_path):
    """The names the node checks for typos: the params-file sections that apply to the node (its
    fully qualified name, a key from the root, * and ** globs, its plain name under any
    namespace, as the README promises) and every -p; each file read once."""
    from spherical_joint_sim.ros.parameters import parse_command_line
    f = tmp_path / "p.yaml"
    f.write_text("spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: 1.0e-3}\n"
                 "/cell1/spherical_joint_sim:\n  ros__parameters:\n    ball: {mass: 0.1}\n"
                 "/**:\n  ros__parameters:\n    use_sim_time: false\n"
                 "/other:\n  ros__parameters:\n    not_ours: 1\n")
    argv = ["node", "--ros-args", "--params-file", str(f), "-p", "node.rate:=500.0", "--", "plain"]
    parsed = parse_command_line(argv)
    assert set(parsed.given("/spherical_joint_sim")) == {"joint.clearance", "use_sim_time", "node.rate"}
    # the plain name applies in /cell1 too (rcl would take it from the root only: the README's
    # `--params-file config/truss_cell.yaml -r __ns:=/cell1` ran on the defaults, issue 22)
    assert set(parsed.given("/cell1/spherical_joint_sim")) == {"joint.clearance", "ball.mass", "use_sim_time",
                                                               "node.rate"}
    assert parsed.rcl_args == ["node", "--ros-args", "-p", "node.rate:=500.0", "--", "plain"]   # no file for rcl
    assert parse_command_line(["node", "-p", "x:=1"]).given("/spherical_joint_sim") == {}   # not inside --ros-args



@pytest.mark.parametrize("body, remaps, rules, clearance, warned", [
    ("spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: 5.0e-4}\n", ["-r", "__ns:=/cell1"], [],
     5e-4, False),
    ("/**:\n  ros__parameters:\n    joint: {clearance: 5.0e-4}\n", ["-r", "__node:=cellA"], [], 5e-4, False),
    ("cell1:\n  spherical_joint_sim:\n    ros__parameters:\n      joint: {clearance: 5.0e-4}\n",
     ["-r", "__ns:=/cell1"], [], 5e-4, False),
    ("spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: 5.0e-4}\n", ["-r", "__node:=cellA"], [],
     1e-3, True),
    ("spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: 5.0e-4}\n", [],
     ["-p", "joint.clearance:=7.0e-4"], 7e-4, False),
], ids=["plain name in a namespace", "/** renamed", "nested namespace map", "renamed: warned", "-p after the file"])
def test_parameters_file_sections_that_apply(tmp_path, context, capfd, body, remaps, rules, clearance, warned):
    """The file applies by the node's fully qualified name, the wildcards or its plain name in any
    namespace (issue 22: -r __ns:=/cell1 ran on the defaults); when no section applies the node
    says so, naming the sections; a later -p wins over the file."""
    from spherical_joint_sim.ros import node as node_module
    path = tmp_path / "p.yaml"
    path.write_text(body)
    argv = ["node", "--ros-args", "--params-file", str(path), *rules, "-p", "node.realtime:=false"]
    node = node_module.SphericalJointSimNode(argv, context=context, cli_args=["--ros-args", *remaps])
    try:
        assert node.get_parameter("joint.clearance").value == clearance == node.sim.scene["joint.clearance"]
    finally:
        node.close()
        node.destroy_node()
    err = capfd.readouterr().err
    assert ("no section applies to node /cellA (its sections: 'spherical_joint_sim')" in err) is warned, err


def test_a_reset_reports_the_run_it_ends(default_params_file, context, capfd):
    """Every reset logs what the run before it did, recording or not (it logged "0 s simulated",
    and nothing without a recording, issue 21), then starts at t = 0."""
    from std_srvs.srv import Trigger as T_
    from spherical_joint_sim.ros import node as node_module
    argv = ["node", "--ros-args", "--params-file", str(default_params_file), "-p", "node.realtime:=false"]
    node = node_module.SphericalJointSimNode(argv, context=context)
    try:
        for _ in range(4):
            node.driver.on_free_run()             # no stepping thread: driven here, 4 batches
        ran = node.sim.t
        response = node.on_reset(T_.Request(), T_.Response())
        assert response.success and response.message == "reset to t = 0" and node.sim.t == 0.0
    finally:
        node.close()
        node.destroy_node()
    err = capfd.readouterr().err
    assert ran == pytest.approx(0.2)
    assert f"stopped after {1 + 4 * node.driver.batch} samples, {ran:.6g} s simulated" in err, err
    assert "not recording" in err


def test_applied_and_rolled_back_changes_go_to_the_recording(default_params_file, context, tmp_path, monkeypatch):
    """Each run-time change the run applies, and each rollback, is handed to the recorder with the
    simulated time it takes effect at (McapRecorder.write_parameter_change, issue 21)."""
    from rclpy.parameter import Parameter as P_
    from spherical_joint_sim.recording import McapRecorder
    from spherical_joint_sim.ros import node as node_module
    written = []
    monkeypatch.setattr(McapRecorder, "write_parameter_change",
                        lambda self, log_time_ns, changes: written.append((log_time_ns, dict(changes))), raising=False)
    argv = ["node", "--ros-args", "--params-file", str(default_params_file), "-p", "node.realtime:=false",
            "-p", f"node.record:={tmp_path / 'run.mcap'}", "-p", "joint.contact_stiffness:=10.0",
            "-p", "joint.contact_damping:=0.0", "-p", "ball.link_stiffness:=1.0"]
    monkeypatch.setattr(node_module, "TRIAL_PERIODS", 0)     # the diverging change below is not tried
    node = node_module.SphericalJointSimNode(argv, context=context)
    try:
        node.driver.on_free_run()
        assert node.set_parameters([P_("joint.clearance", value=2e-3)])[0].successful
        node.driver.on_free_run()
        assert written == [(50_000_000, {"joint.clearance": 2e-3})]       # applied at the next batch
        assert node.set_parameters([P_("excitation.amplitude", value=0.5)])[0].successful
        while node.faults["rolled_back_changes"] == 0 and node.sim.t < 5.0:
            node.driver.on_free_run()
        assert [c for _, c in written[1:]] == [{"excitation.amplitude": 0.5}, {"excitation.amplitude": 1.5e-3}]
        assert written[1][0] == 100_000_000 and written[2][0] >= written[1][0]   # (the block it failed in)
    finally:
        node.close()
        node.destroy_node()

# ---- faults: nothing kills the node, nothing non-finite is published (issue 15) ------------------
@pytest.mark.parametrize("content, args, expected", [
    (None, (), "does not exist"),
    ("", (), "is empty"),
    ("a: [\n", (), "not valid YAML"),
    ("other: {x: 1}\n", (), "ros__parameters"),
    ("spherical_joint_sim:\n  ros__parameters:\n    excitation:\n      direction: [0, 0.5, 1]\n", (),
     "excitation.direction mixes integers and floats"),
    ("spherical_joint_sim:\n  ros__parameters: {}\n", ("-p", "excitation.direction:=[0, 0.5, 1]"),
     "excitation.direction mixes integers and floats"),
])
def test_command_line_refused_before_rclpy_init(subprocess_env, tmp_path, content, args, expected):
    """What rcl refuses with an RCLError traceback: one line naming the file or parameter, exit 2."""
    path = tmp_path / "params.yaml"
    if content is not None:
        path.write_text(content)
    cmd = [sys.executable, "-m", "spherical_joint_sim.ros.node", "--ros-args", "--params-file", str(path), *args]
    result = subprocess.run(cmd, env=subprocess_env, capture_output=True, text=True, timeout=60)
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert expected in out and "invalid parameters" in out, out
    assert "Traceback" not in out and "RCLError" not in out, out
    assert len(out.strip().splitlines()) == 1, out
    if content is None or "-p" not in args:
        assert str(path) in out, out


def test_input_limit_from_the_scene_and_sequence_gaps(default_params_file):
    from spherical_joint_sim.ros.inputs import MAX_INPUT, SequenceGaps, input_limit, input_problem
    scene = scene_of(default_params_file)
    # delta + delta/2 + Kp (delta/2) / Ks = 1 + 0.5 + 25 mm
    assert input_limit(scene) == pytest.approx(0.0265)
    assert input_limit(scene.with_values({"joint.clearance": 2e-3})) == pytest.approx(0.053)
    dynamic = scene.with_values({"socket.mode": "dynamic"})
    assert input_limit(dynamic) == pytest.approx(0.0265 + 250.0 / 1e4)          # K1 in series
    assert input_limit(scene.with_values({"ball.link_stiffness": 0.0})) == MAX_INPUT
    assert input_problem("world", (0.02, 0, 0), input_limit(scene)) is None
    assert "above" in input_problem("world", (0.05, 0, 0), input_limit(scene))
    gaps = SequenceGaps()
    assert [gaps.seen({"publication_sequence_number": s}) for s in (5, 6, 9, 10)] == [0, 0, 2, 0]
    assert gaps.first == 5
    assert [gaps.seen({"publication_sequence_number": s}) for s in (1, 2)] == [0, 0]
    assert (gaps.lost, gaps.restarts, gaps.first) == (2, 1, 1)
    gaps.seen(None)
    gaps.seen({"publication_sequence_number": None})
    assert gaps.unknown == 2 and gaps.lost == 2


def test_non_finite_samples_are_found(default_params_file):
    from spherical_joint_sim.simulation.supervisor import finite_rows, select_rows
    samples = simulate(scene_of(default_params_file), 0.005)
    assert finite_rows(samples).all()
    samples.force[2, 1] = math.nan
    samples.ball_orientation[4, 0] = math.inf
    ok = finite_rows(samples)
    assert ok.tolist() == [True, True, False, True, False, True]
    kept = select_rows(samples, ok)
    assert len(kept) == 4 and np.isfinite(kept.force).all()


def _wait_error(probe, node, text, timeout):
    def found():
        return any(d.status[0].level == b"\x02" and text in d.status[0].message for d in probe.got["diag"])
    probe.spin_until(found, timeout, f"an ERROR diagnostics saying {text!r}", node)
    return next(d.status[0] for d in probe.got["diag"] if d.status[0].level == b"\x02"
                and text in d.status[0].message)


def test_input_that_cannot_be_integrated_is_rejected(start_node, probe):
    """Lockstep; a soft link (no drop limit below 1 m) and a weak contact: a 0.5 m input makes the
    ball leave the socket (DivergenceError): that input is rejected, the period is integrated with
    the last good input, ERROR diagnostics, and the node goes on with the next inputs."""
    node = start_node(node__realtime="false", excitation__source="topic", ball__link_stiffness=0.0,
                      joint__contact_stiffness=10.0, joint__contact_damping=0.0)
    probe.spin_until(lambda: probe.excitation.get_subscription_count() > 0
                     and probe.subs[2].get_publisher_count() > 0, 30, "discovery", node)
    probe.spin_for(0.3)
    dt_ns = 1_000_000
    for k, u in enumerate([(1e-3, 0, 0)] * 3 + [(0.5, 0, 0)] + [(2e-3, 0, 0)] * 3):
        probe.excitation.publish(_vector(*u))
        probe.spin_until(lambda: probe.got[T.SOCKET_POSE] and probe.got[T.SOCKET_POSE][-1][0] >= (k + 1) * dt_ns,
                         60, f"the response to input {k}", node)
    stamps, poses = probe.array(T.SOCKET_POSE)
    by_stamp = dict(zip((stamps // dt_ns).tolist(), poses[:, 0].tolist()))
    assert by_stamp[4] == pytest.approx(1e-3), "the rejected input was not replaced by the last good one"
    assert by_stamp[7] == pytest.approx(2e-3)
    status = _wait_error(probe, node, "rejected", 5)
    values = {kv.key: kv.value for kv in status.values}
    assert values["rejected_inputs"] == "1" and values["state"] == "running", values
    for topic in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE):
        assert np.isfinite(probe.array(topic)[1]).all()
    assert node.stop(signal.SIGINT) == 0
    assert "excitation input (0.5, 0.0, 0.0) rejected" in node.output


def test_stiff_scene_at_start_falls_back_to_rodas4(start_node, probe):
    """contact_stiffness 1e13 and contact_damping 1e9 stopped dop853 at t = 3 ms and killed the
    node: now the step is retried with rodas4 and the node goes on publishing (ERROR reported)."""
    node = start_node(node__realtime="true", joint__contact_stiffness=1e13, joint__contact_damping=1e9)
    status = _wait_error(probe, node, "stiff method rodas4", 120)
    probe.clear()
    probe.spin_until(lambda: len(probe.got[T.WRENCH]) >= 3, 60, "samples after the fallback", node)
    assert np.isfinite(probe.array(T.WRENCH)[1]).all()
    probe.spin_until(lambda: probe.got["diag"] and probe.last_diagnostics().get("method.method") == "rodas4",
                     10, f"diagnostics naming rodas4 (last: {probe.got['diag'] and probe.last_diagnostics()})", node)
    assert node.stop(signal.SIGINT) == 0, node.output
    assert "retrying with the stiff method rodas4" in node.output
    assert "Traceback" not in node.output


def test_divergence_puts_the_node_in_an_error_state(start_node, probe):
    """A ball thrown out of a weak socket (10 m/s, Kp = 1 N/m): DivergenceError at ~13 ms, nothing to
    undo: ERROR state, sample topics stop (no NaN), /diagnostics goes on, ~/reset restarts."""
    node = start_node(node__realtime="false", joint__contact_stiffness=1.0, joint__contact_damping=0.0,
                      ball__link_stiffness=1.0, ball__initial_velocity="[10.0, 0.0, 0.0]")
    _wait_error(probe, node, "ERROR state: diverged", 60)
    stamps, values = probe.array(T.WRENCH)       # (the first samples may precede discovery)
    assert np.isfinite(values).all() and (len(stamps) == 0 or stamps.max() < 13_000_000)
    probe.spin_until(lambda: probe.got["diag"] and probe.last_diagnostics()["state"] == "error", 5,
                     "diagnostics in the error state", node)
    assert 0.01 <= float(probe.last_diagnostics()["sim_time_s"]) < 0.013   # the last good period
    count = len(probe.got[T.WRENCH])
    probe.spin_for(1.5)
    assert len(probe.got[T.WRENCH]) == count, "samples published in the ERROR state"
    assert probe.last_diagnostics()["state"] == "error"
    probe.spin_until(probe.reset.service_is_ready, 10, "the reset service", node)
    assert probe.wait(probe.reset.call_async(Trigger.Request())).success
    probe.spin_until(lambda: len(probe.got[T.WRENCH]) > count, 10, "samples after the reset", node)
    assert node.stop(signal.SIGINT) == 0


def test_burst_of_input_messages_lost_are_counted(start_node, probe):
    """20 000 messages at once into a keep-last queue: what never reached the callback is counted
    from the publisher's sequence numbers (received + lost = published, less the messages before
    the first received)."""
    node = start_node(node__realtime="true", node__rate=200.0, excitation__source="topic")
    probe.spin_until(lambda: probe.excitation.get_subscription_count() > 0
                     and len(probe.got[T.SOCKET_POSE]) > 5, 30, "the node", node)
    n = 20_000
    for k in range(n):
        probe.excitation.publish(_vector(1e-4 * (k % 7), 0, 0))

    def accounted():
        if not probe.got["diag"]:
            return False
        d = probe.last_diagnostics()
        return int(d["inputs_received"]) + int(d["lost_inputs"]) + int(d["input_first_sequence_number"]) - 1 >= n
    try:
        probe.spin_until(accounted, 30, "diagnostics accounting for every message", node)
    except BaseException:
        print(probe.got["diag"] and probe.last_diagnostics())
        raise
    d = probe.last_diagnostics()
    # (messages before the first received are not counted: the first number says how many)
    assert int(d["inputs_received"]) + int(d["lost_inputs"]) + int(d["input_first_sequence_number"]) - 1 == n, d
    assert int(d["lost_inputs"]) > 0 and "lost before the callback" in d["message"], d
    assert node.stop(signal.SIGINT) == 0



@pytest.mark.parametrize("overrides, named", [
    ({"excitation.amplitude": "1.0"}, "excitation.amplitude = 1"),
    ({"joint.clearance": "1.0e-9", "joint.contact_stiffness": "1.0e13"}, "joint.contact_stiffness = 1e+13"),
], ids=["amplitude 1 m", "clearance 1 nm, Kp 1e13"])
def test_a_scene_that_cannot_keep_up_leaves_the_node_answering(subprocess_env, default_params_file, probe,
                                                               overrides, named):
    """Issue 22's reproducers (a 33.7 s blackout of samples and /diagnostics; a parameter service
    that timed out and 12 s to stop): the physics steps on its own thread under a wall-clock budget,
    so parameter requests are answered, /diagnostics comes at its rate at ERROR naming the parameter
    that makes the scene stiff (the run is degraded, or stopped in the ERROR state once the steps
    collapse), and SIGINT ends the node at once. (Bounds loose for a loaded test machine;
    ``python tools/bench_node.py --latency`` gives the p99.)"""
    node = NodeProcess(subprocess_env, default_params_file, {"node.realtime": "true", **overrides})
    try:
        probe.spin_until(lambda: probe.params.services_are_ready(), 60, "the node's parameter services", node)
        probe.spin_until(lambda: any(d.status[0].level == b"\x02" and named in d.status[0].message
                                     for d in probe.got["diag"]), 60, f"ERROR diagnostics naming {named}", node)
        probe.got["diag"].clear()
        latencies, start = [], time.monotonic()
        while time.monotonic() - start < 6.0:
            sent = time.monotonic()
            future = probe.params.get_parameters(["joint.clearance"])
            probe.spin_until(future.done, 5.0, "a GetParameters answer", node)
            latencies.append(time.monotonic() - sent)
            probe.spin_for(0.1)
        assert max(latencies) < 1.0, latencies
        assert len(probe.got["diag"]) >= 4, len(probe.got["diag"])
        status = probe.got["diag"][-1].status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == b"\x02" and values["state"] in ("degraded", "error"), status.message
        assert named in status.message, status.message
        sent = time.monotonic()
        assert node.stop(signal.SIGINT, timeout=10.0) == 0, node.output
        assert time.monotonic() - sent < 5.0
    finally:
        if node.proc.poll() is None:
            node.proc.kill()
            node.proc.communicate()
    assert "Traceback" not in node.output

def test_disk_full_while_recording_keeps_publishing(tmp_path, default_params_file, monkeypatch):
    """main() in this process; the recorder's 3rd write raises OSError (disk full): the node closes
    the recording, reports ERROR and goes on publishing without it; exit 0."""
    import errno

    from spherical_joint_sim.recording import McapRecorder
    from spherical_joint_sim.ros import node as node_module
    nodes, writes = [], []
    write = McapRecorder.write

    def full(self, samples):
        writes.append(len(samples))
        if len(writes) == 3:
            raise OSError(errno.ENOSPC, f"writing MCAP file {self.path}: No space left on device")
        return write(self, samples)

    publish = node_module.SphericalJointSimNode._publish

    def counting(self, samples):
        if self not in nodes:
            nodes.append(self)
        publish(self, samples)
        if self.samples > 2000:
            self.on_diagnostics()
            self.stop_requested = True

    monkeypatch.setattr(McapRecorder, "write", full)
    monkeypatch.setattr(node_module.SphericalJointSimNode, "_publish", counting)
    path = tmp_path / "full.mcap"
    assert node_module.main(["node", "--ros-args", "--params-file", str(default_params_file),
                             "-p", "node.realtime:=false", "-p", f"node.record:={path}"]) == 0
    node = nodes[0]
    assert len(writes) == 3, "the recorder was written to after its error"
    assert node.recorder is None and "No space left on device" in node.recording_error
    assert node.samples > 2000


def test_run_time_changes_that_cannot_be_integrated(start_node, probe):
    """A weak socket (Kp = 10 N/m) in free run: excitation.amplitude 0.5 m (in its range) throws
    the ball out (DivergenceError): tried on a copy of the run first, the change is refused before
    it is applied; the node publishes on."""
    node = start_node(node__realtime="false", joint__contact_stiffness=10.0, joint__contact_damping=0.0,
                      ball__link_stiffness=1.0)
    probe.spin_until(lambda: probe.params.services_are_ready() and len(probe.got[T.WRENCH]) > 10, 30,
                     "the node's parameter services", node)

    def set_one(name, value):
        return probe.wait(probe.params.set_parameters([Parameter(name, value=value)])).results[0]

    result = set_one("excitation.amplitude", 0.5)                  # in its range, but diverges
    assert not result.successful and "cannot be integrated" in result.reason, result.reason
    assert "diverged" in result.reason and "excitation.amplitude = 0.5" in result.reason, result.reason
    got = probe.wait(probe.params.get_parameters(["excitation.amplitude"])).values[0].double_value
    assert got == 1.5e-3
    mark = probe.got[T.WRENCH][-1][0]
    probe.spin_until(lambda: probe.got[T.WRENCH][-1][0] > mark + 100_000_000, 10, "samples after the refusal", node)
    for topic in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE):
        assert np.isfinite(probe.array(topic)[1]).all()
    assert node.stop(signal.SIGINT) == 0, node.output
    assert "Traceback" not in node.output


def test_stiff_run_time_change_falls_back_to_rodas4(start_node, probe):
    """Default scene: SetParameters joint.contact_damping = 1e9 (in its range) stopped dop853 and
    killed the node ~130 ms later; now the step falls back to rodas4 and the node publishes on
    (real time: the change comes early in the run, before the permanent contact, where rodas4 at
    this damping costs ~0.1 s per 1 ms period; later it costs seconds per period)."""
    node = start_node(node__realtime="true")
    probe.spin_until(lambda: probe.params.services_are_ready() and len(probe.got[T.WRENCH]) > 10, 30,
                     "the node's parameter services", node)
    result = probe.wait(probe.params.set_parameters([Parameter("joint.contact_damping", value=1e9)])).results[0]
    assert result.successful
    _wait_error(probe, node, "stiff method rodas4", 60)
    mark = probe.got[T.WRENCH][-1][0]
    probe.spin_until(lambda: probe.got[T.WRENCH][-1][0] > mark, 30, "samples on rodas4", node)
    for topic in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE):
        assert np.isfinite(probe.array(topic)[1]).all()
    assert node.stop(signal.SIGINT) == 0, node.output
    assert "Traceback" not in node.output


def test_change_that_fails_later_is_rolled_back(default_params_file, monkeypatch):
    """main() in this process with the trial off (as for an ARMA excitation, or a change that fails
    after the trial's horizon): the change is applied, the run meets the divergence, the change is
    rolled back (scene and ROS parameter) and the run goes on."""
    from spherical_joint_sim.ros import node as node_module
    monkeypatch.setattr(node_module, "TRIAL_PERIODS", 0)
    nodes = []
    publish = node_module.SphericalJointSimNode._publish

    def driving(self, samples):
        publish(self, samples)
        if not nodes:
            nodes.append(self)
        if self.samples > 200 and not getattr(self, "_changed", False):
            self._changed = True
            assert self.set_parameters([Parameter("excitation.amplitude", value=0.5)])[0].successful
        if self.samples > 2000:
            self.stop_requested = True

    monkeypatch.setattr(node_module.SphericalJointSimNode, "_publish", driving)
    assert node_module.main(["node", "--ros-args", "--params-file", str(default_params_file),
                             "-p", "node.realtime:=false", "-p", "joint.contact_stiffness:=10.0",
                             "-p", "joint.contact_damping:=0.0", "-p", "ball.link_stiffness:=1.0"]) == 0
    node = nodes[0]
    assert node.faults["rolled_back_changes"] == 1 and node.error is None
    assert node.get_parameter("excitation.amplitude").value == 1.5e-3
    assert node.sim.scene["excitation.amplitude"] == 1.5e-3
    assert node.samples > 2000


def test_file_size_limit_while_recording(subprocess_env, default_params_file, probe, tmp_path):
    """A real write error: the node under RLIMIT_FSIZE 300 kB (EFBIG, as a full disk gives ENOSPC;
    SIGXFSZ ignored): ERROR diagnostics, samples keep coming, exit 0, the recording readable up to
    what was written (Fast DDS logs that its shared-memory transport cannot start: it uses UDP)."""
    import resource

    from spherical_joint_sim.recording import read_run

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    path = tmp_path / "limited.mcap"
    args = ["--ros-args", "--params-file", str(default_params_file), "-p", "node.realtime:=true",
            "-p", f"node.record:={path}"]
    node = NodeProcess.__new__(NodeProcess)
    node.cmd = [sys.executable, "-m", "spherical_joint_sim.ros.node", *args]
    node.proc = subprocess.Popen(node.cmd, env=subprocess_env, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True, preexec_fn=limit)
    node.output = ""
    try:
        _wait_error(probe, node, "recording stopped", 60)
        mark = len(probe.got[T.WRENCH])
        probe.spin_until(lambda: len(probe.got[T.WRENCH]) > mark + 200, 10, "samples after the error", node)
        assert probe.last_diagnostics()["recording"] == "failed"
        assert node.stop(signal.SIGINT) == 0, node.output
    finally:
        if node.proc.poll() is None:
            node.proc.kill()
            node.proc.communicate()
    assert "File too large" in node.output and "Traceback" not in node.output, node.output
    assert path.stat().st_size <= 300_000
    assert len(read_run(path)) > 100


def test_recorded_markers_read_back(tmp_path, subprocess_env, default_params_file):
    """The markers the node publishes are in its recording too (visualization_msgs/MarkerArray,
    rosbags reads them): the ball marker sits at the recorded ball pose of the same stamp, in the
    cell's namespaced world frame."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    path = tmp_path / "cell.mcap"
    node = NodeProcess(subprocess_env, default_params_file,
                       {"node.realtime": "false", "node.record": str(path), "node.marker_rate": 100.0},
                       ros_args=("-r", "__ns:=/cell3"))
    time.sleep(4.0)
    assert node.stop() == 0, node.output
    store = get_typestore(Stores.ROS2_JAZZY)
    markers, poses = [], {}
    with AnyReader([path], default_typestore=store) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/cell3/markers"] == "visualization_msgs/msg/MarkerArray"
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/cell3/markers":
                markers.append(msg)
            elif conn.topic == "/cell3/ball_pose":
                poses[_ns(msg.header.stamp)] = msg
    assert len(markers) >= 3
    matched = 0
    for array in markers:
        ball = array.markers[0]
        assert {m.header.frame_id for m in array.markers} == {"cell3/world"}
        pose = poses.get(_ns(ball.header.stamp))
        if pose is not None:
            assert (ball.pose.position.x, ball.pose.position.y, ball.pose.position.z) == (
                pose.pose.position.x, pose.pose.position.y, pose.pose.position.z)
            matched += 1
    assert matched >= 3
