"""ROS 2 node ``spherical_joint_sim``: the offline ``Simulation`` stepped at ``node.rate`` and published.

``ros2 run spherical_joint_sim node --ros-args --params-file config/truss_cell.yaml``. The node holds
no physics: each period it sets the input, calls ``Simulation.step`` and turns the sample into
messages (``topics``), so its numbers are those of ``spherical-joint-sim simulate``.

Stepping modes (see docs/node.md):

* ``node.realtime: true``: a steady-clock timer at ``node.rate`` (absolute schedule); one period per
  tick, missed deadlines caught up and counted as overruns (beyond 50 ms dropped: simulated time
  then falls behind the wall clock, real-time factor < 1).
* ``node.realtime: false``: free run, as fast as possible, ``/clock`` published; with
  ``excitation.source: topic`` it runs in *lockstep* instead: every accepted ``excitation``
  message advances exactly one period with that input (a deterministic handshake).
"""
from __future__ import annotations

import math
import signal
import time
from collections import Counter, deque
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ..interface import topics as T
from ..recording import cdr_payloads
from .qos import rclpy_qos
from ..core.samples import contact_onsets
from .. import NODE_NAME
from ..core.parameters import PARAMETERS, ParameterError, ParamSpec
from ..core.scene import Scene
from ..simulation import Simulation

#: frame_id values accepted on the excitation topic (displacement in world axes).
INPUT_FRAMES = ("", T.WORLD_FRAME, "base")
#: Largest accepted excitation displacement: min(1 m, 100 x clearance) (1 m when clearance is 0).
MAX_INPUT = 1.0
MAX_INPUT_CLEARANCES = 100.0
#: Free run: periods advanced per timer callback (a batch; each period is still one step).
FREE_RUN_BATCH_SECONDS = 0.05
#: Real time: missed deadlines are caught up (several periods in one tick) up to this much [s].
MAX_CATCH_UP = 0.05
#: Sample topics published every period.
#: Parameters rclpy itself may receive; not scene parameters.
_ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")

_ROS_TYPE = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
             "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
             "vec3": Parameter.Type.DOUBLE_ARRAY, "floats": Parameter.Type.DOUBLE_ARRAY}


# ---- parameters ----------------------------------------------------------------------------------
def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a scene parameter (range, unit, read-only, choices)."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    constraints = [spec.range_text()] if spec.choices or spec.low_open else []
    if spec.kind == "vec3":
        constraints.append("3 components [x, y, z]")
    constraints.append("changes take effect at the next step" if spec.runtime
                       else "read-only while running (restart to change)")
    d = ParameterDescriptor(description=spec.description + unit,
                            additional_constraints="; ".join(constraints),
                            read_only=not spec.runtime)
    if spec.kind == "float" and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    if spec.kind == "int" and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
    return d


def python_value(spec: ParamSpec, param: Parameter):
    """A ROS parameter's value for ``coerce``: arrays as lists, an untyped empty list as []."""
    if param.type_ == Parameter.Type.NOT_SET and spec.kind in ("vec3", "floats"):
        return []          # `arma_ma: []` in a params file arrives without a type
    value = param.value
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__len__") else value


def as_ros_type(spec: ParamSpec, param: Parameter) -> Parameter:
    """Integers given for a float parameter (``-p joint.clearance:=1``), integer or empty lists for a
    float list, become doubles; anything else is left for validation to refuse."""
    want = _ROS_TYPE[spec.kind]
    if param.type_ == want:
        return param
    if want == Parameter.Type.DOUBLE and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, want, float(param.value))
    if want == Parameter.Type.DOUBLE_ARRAY:
        value = python_value(spec, param)
        if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return Parameter(param.name, want, [float(v) for v in value])
    return param


def _set_stamp(header, ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = T.stamp_fields(ns)


def _recording_path(path: Path, run: int) -> Path:
    """``run.mcap`` for the first run, ``run-1.mcap``, ``run-2.mcap``... after each reset."""
    return path if run == 0 else path.with_name(f"{path.stem}-{run}{path.suffix}")


# ---- the node ------------------------------------------------------------------------------------
class SphericalJointSimNode(Node):
    """Steps a ``Simulation`` at ``node.rate`` and publishes wrench, poses, /clock and /diagnostics."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.scene = self._declare_scene()
        self.sim = Simulation(self.scene)
        self.sim.step(1)                 # warm-up: kernels compiled before the clock starts
        self.sim.reset()
        self.realtime = self.scene["node.realtime"]
        self.topic_input = self.scene["excitation.source"] == "topic"
        self.lockstep = self.topic_input and not self.realtime
        self.stop_requested = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        qos = {name: rclpy_qos(spec.qos) for name, spec in T.TOPICS.items()}
        self.wrench_pub = self.create_publisher(WrenchStamped, T.WRENCH, qos[T.WRENCH])
        self.ball_pub = self.create_publisher(PoseStamped, T.BALL_POSE, qos[T.BALL_POSE])
        self.socket_pub = self.create_publisher(PoseStamped, T.SOCKET_POSE, qos[T.SOCKET_POSE])
        self.diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos[T.DIAGNOSTICS])
        self.clock_pub = None if self.realtime else self.create_publisher(ClockMsg, T.CLOCK, qos[T.CLOCK])
        self.input_sub = None
        if self.topic_input:
            self.input_sub = self.create_subscription(Vector3Stamped, T.EXCITATION, self.on_excitation,
                                                      qos[T.EXCITATION])
        self.reset_srv = self.create_service(Trigger, "~/reset", self.on_reset)
        self.sample_pubs = ((T.WRENCH, self.wrench_pub), (T.BALL_POSE, self.ball_pub),
                            (T.SOCKET_POSE, self.socket_pub))

        self.recorder = None
        self.run_index = 0
        self.dropped = Counter()
        self._reset_statistics()
        self._open_recorder()

        period = self.sim.dt
        if self.realtime:
            self.step_timer = self.create_timer(period, self.on_tick, clock=self.steady)
        else:
            self.step_timer = None
        self.free_run = None
        if not self.realtime and not self.lockstep:
            self.batch = max(1, int(round(FREE_RUN_BATCH_SECONDS / period)))
            self.free_run = self.create_guard_condition(self.on_free_run)
            self.free_run.trigger()
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics, clock=self.steady)
        self.add_pre_set_parameters_callback(self.on_pre_set_parameters)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self._publish(self.sim.current_sample())
        mode = "real time" if self.realtime else ("lockstep with the excitation topic" if self.lockstep
                                                  else "free run (as fast as possible, /clock)")
        self.get_logger().info(
            f"{1.0 / period:g} Hz, {mode}, method {self.scene['solver.method']}, excitation "
            f"{self.scene['excitation.source']}" + (f", recording to {self.recorder.path}" if self.recorder else ""))

    # -- parameters --
    def _declare_scene(self) -> Scene:
        """Declare every scene parameter (descriptor, override or default); validate as a whole."""
        overrides = dict(getattr(self, "_parameter_overrides", {}))  # rclpy has no public reader
        unknown = sorted(n for n in overrides if n not in PARAMETERS and n not in _ROS_PARAMETERS
                         and not n.startswith("qos_overrides."))
        if unknown:
            raise ParameterError("unknown parameter(s): " + ", ".join(unknown)
                                 + " (the scene parameters are listed in docs/parameters.md)")
        given = {name: python_value(PARAMETERS[name], as_ros_type(PARAMETERS[name], p))
                 for name, p in overrides.items() if name in PARAMETERS}
        scene = Scene.from_parameters(given)
        for name, spec in PARAMETERS.items():
            value = scene[name]
            default = value if value != [] else _ROS_TYPE[spec.kind]   # an empty list has no type
            self.declare_parameter(name, default, descriptor(spec), ignore_override=True)
        return scene

    def on_pre_set_parameters(self, params: list[Parameter]) -> list[Parameter]:
        """Run-time sets: ints for floats (``ros2 param set ... joint.clearance 1``) become doubles."""
        return [as_ros_type(PARAMETERS[p.name], p) if p.name in PARAMETERS else p for p in params]

    def _changes(self, params: list[Parameter]) -> dict:
        changes = {}
        for p in params:
            spec = PARAMETERS.get(p.name)
            if spec is None:
                raise ParameterError(f"{p.name} is not a parameter of {NODE_NAME}")
            if not spec.runtime:
                raise ParameterError(f"{p.name} cannot change while running (restart with the new value)")
            changes[p.name] = python_value(spec, p)
        return changes

    def on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate run-time changes against the whole scene; refuse with the reason."""
        try:
            self.sim.check_update(self._changes(params))
        except ParameterError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def on_parameters_set(self, params: list[Parameter]) -> None:
        """Accepted changes take effect at the next step."""
        changes = self._changes(params)
        self.scene = self.sim.update(changes)
        self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v!r}" for k, v in changes.items()))

    # -- stepping --
    def on_tick(self) -> None:
        """Real time: the periods due by the timer's absolute schedule (one when on time); missed
        deadlines are caught up (counted as overruns) up to MAX_CATCH_UP s, beyond that dropped
        (simulated time then falls behind the wall clock)."""
        now = self.steady.now().nanoseconds
        next_call = now + self.step_timer.time_until_next_call()
        if self._last_tick is not None:
            self.intervals.append(now - self._last_tick)
        self._last_tick = now
        if self._first_call is None:
            self._first_call = next_call
        due = round((next_call - self._first_call) / self._period_ns) + 1 - self._ticks
        self.lateness.append(now - (next_call - self._period_ns))
        if due > 1:
            self.overruns += due - 1
        if due > self._max_catch_up:
            self.lost_periods += due - self._max_catch_up
            self._ticks += due - self._max_catch_up
            due = self._max_catch_up
        self._ticks += max(due, 1)
        if self.topic_input:
            self._check_input_age(max(due, 1))
        self._advance(max(due, 1))

    def on_free_run(self) -> None:
        """Free run: a batch of periods, then re-trigger (queued behind waiting callbacks, so
        services, parameters and diagnostics are served between batches)."""
        self._advance(self.batch)
        if not self.stop_requested:
            self.free_run.trigger()

    def on_excitation(self, msg: Vector3Stamped) -> None:
        """Excitation input: checked, recorded, held; in lockstep it advances one period."""
        u = (msg.vector.x, msg.vector.y, msg.vector.z)
        reason = self._input_problem(msg.header.frame_id, u)
        if reason is not None:
            self.dropped[reason] += 1
            self.get_logger().warning(f"excitation message dropped: {reason} (frame_id "
                                      f"{msg.header.frame_id!r}, vector {u}); {sum(self.dropped.values())} "
                                      "dropped so far", throttle_duration_sec=1.0)
            return
        self.sim.set_input(u)
        self.inputs += 1
        self._last_input = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info("excitation input resumed")
        if self.recorder is not None:
            stamp = T.join_stamp(msg.header.stamp)
            self.recorder.write_excitation(int(T.stamp_ns(self.sim.t)), u, stamp_ns=stamp,
                                           frame_id=msg.header.frame_id)
        if self.lockstep:
            self._advance(1)

    def _input_problem(self, frame_id: str, u) -> str | None:
        if frame_id not in INPUT_FRAMES:
            return f"frame_id not one of {INPUT_FRAMES}"
        if not all(math.isfinite(c) for c in u):
            return "non-finite component"
        clearance = self.sim.scene["joint.clearance"]
        limit = min(MAX_INPUT, MAX_INPUT_CLEARANCES * clearance) if clearance > 0 else MAX_INPUT
        if math.sqrt(sum(c * c for c in u)) > limit:
            return f"magnitude above {limit:g} m"
        return None

    def _check_input_age(self, periods: int) -> None:
        """Stale input (none for node.input_timeout): the held value decays to zero, time constant
        node.input_timeout, so the socket returns smoothly to the origin (``periods``: the periods
        this tick advances, so a catch-up tick decays as much as the ticks it stands for)."""
        timeout = self.sim.scene["node.input_timeout"]
        if time.monotonic() - self._last_input <= timeout:
            return
        if not self._stale:
            self._stale = True
            self.get_logger().warning(f"no excitation message for {timeout:g} s: input decays to zero")
        self.sim.decay_input(periods)

    def _advance(self, n: int) -> None:
        """Core call: n periods; then the messages (and the recording) of the n samples."""
        self._publish(self.sim.step(n))

    def _publish(self, samples) -> None:
        """Record (if recording) and publish a block: the bytes are serialized once for both."""
        payloads = cdr_payloads(samples) if self.recorder is None else self.recorder.write(samples)
        for i in range(len(samples)):
            for topic, pub in self.sample_pubs:
                pub.publish(payloads[topic][i].tobytes())
        if self.clock_pub is not None:
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = T.stamp_fields(T.stamp_ns(samples.t[-1]))
            self.clock_pub.publish(clock)
        self.contact_count += int(contact_onsets(samples.penetration, self._in_contact).size)
        self._in_contact = bool(samples.penetration[-1] >= 0.0)
        self._last = samples

    # -- reset, recording, diagnostics --
    def on_reset(self, request, response):
        """Restart from the initial state at t = 0 with the current parameters (same random
        streams, no integrator state carried over); a new recording file."""
        self.sim.reset()
        self._reset_statistics()
        if self.recorder is not None:
            self.recorder.close()
            self.run_index += 1
            self._open_recorder()
        self._publish(self.sim.current_sample())
        response.success = True
        response.message = "reset to t = 0" + (f", recording to {self.recorder.path}" if self.recorder else "")
        self.get_logger().info(response.message)
        return response

    def _open_recorder(self) -> None:
        path = self.scene["node.record"]
        if not path:
            return
        from ..recording import McapRecorder
        names = {T.WRENCH: self.wrench_pub.topic_name, T.BALL_POSE: self.ball_pub.topic_name,
                 T.SOCKET_POSE: self.socket_pub.topic_name}
        if self.topic_input:
            names[T.EXCITATION] = self.input_sub.topic_name
        else:
            names[T.EXCITATION] = self.resolve_topic_name(T.EXCITATION)
        path = _recording_path(Path(path), self.run_index)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.recorder = McapRecorder(path, self.sim.scene.to_parameters(), topics=names,
                                         excitation_from_samples=not self.topic_input)
        except OSError as exc:
            raise ParameterError(f"node.record = {str(path)!r}: cannot write the recording: {exc}") from None

    def _reset_statistics(self) -> None:
        self._period_ns = int(round(self.sim.dt * 1e9))
        self._last_tick = self._first_call = None
        self._ticks = 0
        self._max_catch_up = max(1, int(round(MAX_CATCH_UP / self.sim.dt)))
        self.intervals = deque(maxlen=max(2, int(10.0 / self.sim.dt)))
        self.lateness = deque(maxlen=max(2, int(10.0 / self.sim.dt)))
        self.overruns = 0
        self.lost_periods = 0
        self.contact_count = 0
        self._in_contact = False
        self.inputs = 0
        self._last_input = time.monotonic()
        self._stale = False
        self._window = (time.monotonic(), self.sim.t, 0)

    def on_diagnostics(self) -> None:
        """~1 Hz: real-time factor, overruns, jitter, contact, dropped inputs, energy, method stats."""
        now = time.monotonic()
        w_start, t_start, overruns_start = self._window
        rtf = (self.sim.t - t_start) / (now - w_start) if now > w_start else 0.0
        self._window = (now, self.sim.t, self.overruns)
        status = DiagnosticStatus(name=f"{self.get_name()}: simulation", hardware_id=NODE_NAME)
        problems = []
        if self.overruns > overruns_start:
            problems.append(f"{self.overruns - overruns_start} overruns")
        if self._stale:
            problems.append("excitation input stale")
        if self.dropped:
            problems.append(f"{sum(self.dropped.values())} excitation messages dropped")
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = "; ".join(problems) or "running"
        last = self._last
        values = {
            "mode": "realtime" if self.realtime else ("lockstep" if self.lockstep else "free_run"),
            "sim_time_s": f"{self.sim.t:.9g}",
            "real_time_factor": f"{rtf:.4g}",
            "rate_hz": f"{1.0 / self.sim.dt:g}",
            "overruns": str(self.overruns),
            "lost_periods": str(self.lost_periods),
            "period_jitter_p99_ms": f"{self.jitter_p99() * 1e3:.4g}" if self.realtime else "n/a",
            "tick_latency_p99_ms": (f"{np.percentile(self.lateness, 99) * 1e-6:.4g}"
                                    if self.realtime and self.lateness else "n/a"),
            "contact": str(bool(last.penetration[-1] >= 0.0)).lower(),
            "contact_count": str(self.contact_count),
            "penetration_m": f"{last.penetration[-1]:.6g}",
            "energy_j": f"{last.energy[-1]:.6g}",
            "inputs_received": str(self.inputs),
            "dropped_inputs": str(sum(self.dropped.values())),
            **{f"dropped: {reason}": str(n) for reason, n in self.dropped.items()},
            **{f"method.{k}": str(v) for k, v in self.sim.method.stats().items()},
        }
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        _set_stamp(msg.header, int(T.stamp_ns(self.sim.t)))
        self.diag_pub.publish(msg)

    def jitter_p99(self) -> float:
        """99th percentile of |tick interval - period| over the last 10 s [s]."""
        if not self.intervals:
            return 0.0
        dev = np.abs(np.asarray(self.intervals, dtype=np.int64) - self._period_ns)
        return float(np.percentile(dev, 99)) * 1e-9

    # -- stopping --
    def request_stop(self, signum=None, frame=None) -> None:
        """SIGINT/SIGTERM handler: stop the loop after the running callback (main then closes the
        recording and destroys the node; a callback is never cut in half)."""
        self.stop_requested = True

    def close(self) -> None:
        """Finish the recording (idempotent) and stop the timers."""
        if self.recorder is not None:
            self.recorder.close()
        for timer in (self.step_timer, self.diag_timer):
            if timer is not None:
                timer.cancel()


def make_executor(node: SphericalJointSimNode):
    """Real time and lockstep: rclpy's EventsExecutor (C++; at 1 kHz a fraction of the default
    executor's per-callback cost and tick jitter) where this rclpy has it. Free run: the
    SingleThreadedExecutor, which serves the re-triggered guard condition fairly (the
    EventsExecutor has no guard conditions and starves timers behind an always-ready one)."""
    if node.free_run is None:
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def main(args=None) -> int:
    """``ros2 run spherical_joint_sim node``: exit 0 on SIGINT/SIGTERM, 2 on invalid parameters."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = SphericalJointSimNode()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, node.request_stop)
        executor = make_executor(node)
        executor.add_node(node)
        while not node.stop_requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ParameterError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(f"invalid parameters: {exc}")
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
