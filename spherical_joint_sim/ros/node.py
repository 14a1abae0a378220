"""ROS 2 node ``spherical_joint_sim``: the offline ``Simulation`` stepped at ``node.rate`` and published.

``ros2 run spherical_joint_sim node --ros-args --params-file config/truss_cell.yaml`` (or
``spherical-joint-sim node --ros-args ...``). Message -> core call -> message: the node steps its
run's ``simulation.supervisor.Supervisor`` (the ``Simulation`` and its fault ladder) on a stepping
thread (``pacing.Driver``) and turns the samples into messages, so its numbers are those of
``simulate``. The executor's callbacks hand their work to the stepping thread between two steps,
so services, /diagnostics and shutdown answer whatever the physics does. Parts: :mod:`.parameters`,
:mod:`.pacing`, :mod:`.publishing`, :mod:`.session`, :mod:`.inputs`, :mod:`.diagnostics` (docs/node.md).
"""
from __future__ import annotations

import collections
import signal
import sys
import time
from concurrent.futures import TimeoutError as CallTimeout

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

try:
    from rclpy.experimental import EventsExecutor
except ImportError:                                   # an rclpy without it
    EventsExecutor = None

from .. import NODE_NAME
from ..core.parameters import ParameterError
from ..interface import topics as T
from ..simulation import Simulation
from ..simulation.supervisor import TRIAL_PERIODS, Supervisor
from . import parameters as P
from .diagnostics import DiagnosticsWindow, RunStats, diagnostic_array, node_status
from .inputs import INPUT_FRAMES, InputWatch, input_limit
from .log import restore_package_log, route_package_log
from .pacing import STEP_BUDGET, Driver
from .publishing import SamplePublisher
from .qos import rclpy_qos
from .session import RecordingSession

#: What a callback waits at most for the stepping thread to run its call between two steps [s]: a
#: fork for a trial; a reset (it closes and opens a recording, ~35 ms here)
CALL_TIMEOUT, RESET_TIMEOUT = 0.06, 1.0


class SphericalJointSimNode(Node):
    """Steps a ``Simulation`` at ``node.rate`` and publishes wrench, poses, markers, /clock and
    /diagnostics; ``~/reset`` restarts the run. ``start()`` starts the stepping thread."""

    def __init__(self, args=None, **kwargs):
        args = args if isinstance(args, P.NodeArguments) else P.parse_command_line(sys.argv if args is None else args)
        # undeclared names reach on_set_parameters, which refuses them with a suggestion
        super().__init__(NODE_NAME, allow_undeclared_parameters=True, **kwargs)
        self.scene, frames = P.declare_all(self, args)
        self._package_log = route_package_log(self.get_logger())     # the compile notice, below
        self.frames = T.sample_frames(frames["node.world_frame"], frames["node.socket_frame"])
        self.input_frames = tuple(dict.fromkeys(INPUT_FRAMES + (frames["node.world_frame"],)))
        self.realtime, self.topic_input = self.scene["node.realtime"], self.scene["excitation.source"] == "topic"
        self.mode = "realtime" if self.realtime else "lockstep" if self.topic_input else "free_run"
        self.window, self.inputs, self._rollbacks = DiagnosticsWindow(), InputWatch(), collections.deque()
        self.supervisor = Supervisor(Simulation(self.scene), self._fault, self._rolled_back)
        self.supervisor.check_start()            # what the method refuses outright, as simulate does
        self.out = SamplePublisher(self, self.frames, self.scene["node.qos_reliability"],
                                   self.scene["node.marker_rate"], clock=not self.realtime)
        qos = {name: rclpy_qos(T.TOPICS[name].qos) for name in (T.EXCITATION, T.DIAGNOSTICS)}
        self.input_sub = self.topic_input and self.create_subscription(Vector3Stamped, T.EXCITATION,
                                                                       self.on_excitation, qos[T.EXCITATION])
        self.reset_srv = self.create_service(Trigger, "~/reset", self.on_reset)
        self.diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos[T.DIAGNOSTICS])
        names = {**self.out.topic_names(), T.EXCITATION: self.resolve_topic_name(T.EXCITATION)}
        self.session = RecordingSession(self.scene["node.record"], names, self.frames, not self.topic_input, self._fault)
        self.session.open(self.sim.scene.to_parameters())
        self.driver = Driver(self.mode, self.sim.dt, self._advance, self._physics_failed, lambda: self.error is not None,
                             self._take_input, self._check_input_age if self.topic_input and self.realtime else None)
        self.pacing = self.driver.thread if self.realtime else None
        self.physics_error, self._rolling_back, self._closed = None, False, False
        self.input_limit = input_limit(self.scene)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics, clock=steady)
        self.rollback_timer = self.create_timer(0.1, self.on_rollbacks, clock=steady)
        self.add_pre_set_parameters_callback(P.pre_set)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self._new_run()
        self.get_logger().info(f"{1.0 / self.sim.dt:g} Hz, {self.mode.replace('_', ' ')}, method "
                               f"{self.scene['solver.method']}, excitation {self.scene['excitation.source']}"
                               + (f", recording to {self.recorder.path}" if self.session.recording else ""))

    sim = property(lambda self: self.supervisor.sim)
    samples = property(lambda self: self.run.samples)
    error = property(lambda self: self.supervisor.error)
    faults = property(lambda self: self.supervisor.faults)
    recorder = property(lambda self: self.session.recorder)
    recording_error = property(lambda self: self.session.error)
    stop_requested = property(lambda self: self.driver.stop_requested,
                              lambda self, value: setattr(self.driver, "stop_requested", value))

    def start(self) -> None:
        """Start stepping (``pacing.Driver.start``)."""
        self.driver.start(warm_up=lambda: node_status(self, restart=False))   # slow the first time

    # -- parameters (executor) --
    def on_set_parameters(self, params) -> SetParametersResult:
        """Validate run-time changes against the whole scene and try them on a copy of the run
        (taken between two steps; not tried when the run is in a long step: rolled back if it fails)."""
        if self._rolling_back:
            return SetParametersResult(successful=True)
        try:
            changes = P.scene_changes(params)
            self.supervisor.check(changes)
            if changes and TRIAL_PERIODS > 0 and self.error is None:
                try:
                    self.supervisor.trial(self.driver.between.call(self.sim.fork, CALL_TIMEOUT), changes, TRIAL_PERIODS)
                except CallTimeout:
                    pass
        except ParameterError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def on_parameters_set(self, params) -> None:
        """Accepted changes: queued for the stepping thread, effective at the next step."""
        changes = {} if self._rolling_back else P.scene_changes(params)
        if changes:
            self.supervisor.queue(changes)
            self.driver.between.wake.set()
            self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v!r}" for k, v in changes.items()))

    def on_rollbacks(self) -> None:
        """The ROS parameters back where the run rolled a change back (executor; also at close)."""
        while self._rollbacks:
            self._rolling_back = True
            try:
                self.set_parameters(P.ros_parameters(self._rollbacks.popleft()))
            finally:
                self._rolling_back = False

    # -- the stepping thread: core call -> messages --
    def _advance(self, n: int) -> int:
        """Core call: up to n periods within the step budget, then their messages and recording;
        returns how many finished."""
        changes = self.supervisor.apply_pending()
        if changes:
            self.input_limit = input_limit(self.sim.scene)
            self.session.write_parameter_change(int(T.stamp_ns(self.sim.t)), changes)
        samples = self.supervisor.step(n, time.monotonic() + STEP_BUDGET)
        done = 0 if samples is None else len(samples)
        if done:
            self._publish(samples)
        if self.realtime and self.error is None:
            self.driver.pacer.lost_periods += n - done
        return done

    def _publish(self, samples) -> None:
        """Publish and record a block (finite samples: the supervisor drops the others)."""
        markers = self.out.publish(samples, self.sim.scene)
        self.session.write(samples)
        if markers is not None:
            self.session.write_markers(int(T.stamp_ns(samples.t[-1])), markers)
        self.run.add(samples)

    def _take_input(self, u, stamp_ns: int, frame_id: str) -> None:
        """An input recorded as received (log time: the simulated time it takes effect), then held."""
        self.session.write_excitation(int(T.stamp_ns(self.sim.t)), u, stamp_ns, frame_id)
        self.supervisor.set_input(u)

    def _check_input_age(self, periods: int) -> None:
        """Stale input (none for node.input_timeout): the held value decays to zero, time constant
        node.input_timeout (``periods``: the periods this tick advances)."""
        if self.inputs.stale_after(self.sim.scene["node.input_timeout"], self.get_logger().warning):
            self.supervisor.decay_input(periods)

    # -- input (executor) --
    def on_excitation(self, msg: Vector3Stamped, info) -> None:
        """Excitation input: losses counted, checked, then handed to the run (lockstep: one period)."""
        u = (msg.vector.x, msg.vector.y, msg.vector.z)
        if self.inputs.take(info, msg.header.frame_id, u, self.input_limit, self.input_frames, self.get_logger()):
            self.driver.offer((u, T.join_stamp(msg.header.stamp), msg.header.frame_id))

    # -- faults --
    def _fault(self, text: str) -> None:
        """An ERROR event: the log, and /diagnostics at ERROR for a while (any thread)."""
        self.get_logger().error(text)
        self.window.fault(text)

    def _rolled_back(self, old: dict) -> None:
        self.input_limit = input_limit(self.sim.scene)
        self.session.write_parameter_change(int(T.stamp_ns(self.sim.t)), old)
        self._rollbacks.append(old)

    def _physics_failed(self, exc: BaseException) -> None:
        """The stepping thread raised: the main loop stops and raises it (as a callback's)."""
        self.physics_error, self.stop_requested = exc, True

    # -- reset, diagnostics --
    def on_reset(self, request, response):
        """Restart from t = 0 with the current parameters (same random streams, no integrator state
        carried over) into a new recording file, between two steps."""
        try:
            response.message = self.driver.between.call(self._reset, RESET_TIMEOUT)
        except CallTimeout:
            response.message = "reset queued: it happens when the running step ends"
        response.success = True
        self.get_logger().info(response.message)
        return response

    def _reset(self) -> str:
        self._log_summary()
        self.supervisor.reset()
        self.session.next_run(self.sim.scene.to_parameters())
        self._new_run()
        return "reset to t = 0" + (f", recording to {self.recorder.path}" if self.session.recording else "")

    def _new_run(self) -> None:
        """A new run (start or reset): statistics and schedule, the t = 0 sample published."""
        self.run = RunStats()
        self.driver.restart()
        self.out.restart()
        self.inputs.restart()
        self.window.restart(self.sim.t, 0)
        self._publish(self.sim.current_sample())

    def on_diagnostics(self) -> None:
        """~1 Hz: the status of the window ending now (docs/node.md, "Diagnostics")."""
        self.diag_pub.publish(diagnostic_array(*node_status(self)))
        self.session.check_disk(self.get_logger().warning)

    # -- stopping --
    def request_stop(self, signum=None, frame=None) -> None:
        """SIGINT/SIGTERM: the main loop ends; ``close`` stops the stepping thread after its step."""
        self.stop_requested = True

    def _log_summary(self) -> None:
        """What the run did (at a stop and before a reset), its recording named."""
        self.get_logger().info(self.run.report(self.recorder and self.recorder.path, self.sim.t,
                                               self.driver.pacer, self.session.size()))

    def close(self) -> None:
        """Stop the stepping thread, finish the recording, log what the run did (idempotent)."""
        self.driver.stop()
        self.on_rollbacks()
        self.session.close()
        self.diag_timer.cancel()
        if not self._closed:
            self._closed = True
            self._log_summary()

    def destroy_node(self):
        self.driver.stop()
        restore_package_log(self._package_log)
        return super().destroy_node()


def main(args=None) -> int:
    """``ros2 run spherical_joint_sim node``: exit 0 on SIGINT/SIGTERM, 2 on invalid parameters."""
    argv = list(sys.argv if args is None else args)
    try:
        parsed = P.parse_command_line(argv)        # the parameters files read once, here
        rclpy.init(args=parsed.rcl_args, signal_handler_options=SignalHandlerOptions.NO)
    except (ParameterError, _rclpy.RCLError) as exc:
        print(f"[ERROR] [{NODE_NAME}]: invalid parameters: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    node = None
    try:
        node = SphericalJointSimNode(parsed)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, node.request_stop)
        # rclpy's EventsExecutor (C++, a fraction of the default executor's cost per callback)
        # where it can: the excitation callback takes the message info (lost messages are counted
        # from its sequence numbers), on which this rclpy's EventsExecutor fails
        executor = SingleThreadedExecutor() if node.topic_input or EventsExecutor is None else EventsExecutor()
        executor.add_node(node)
        node.start()
        while not node.stop_requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if node.physics_error is not None:
            raise node.physics_error             # what the stepping thread raised, as a callback's
    except ParameterError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(f"invalid parameters: {' '.join(str(exc).split())}")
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
