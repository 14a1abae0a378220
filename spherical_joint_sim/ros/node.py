"""ROS 2 node ``spherical_joint_sim``: the offline ``Simulation`` stepped at ``node.rate`` and published.

``ros2 run spherical_joint_sim node --ros-args --params-file config/truss_cell.yaml`` (or
``spherical-joint-sim node --ros-args ...``). The node holds no physics: each period it sets the
input, calls ``Simulation.step`` and turns the sample into messages, so its numbers are those of
``spherical-joint-sim simulate``. Its parts, each in its own module of this package:

* :mod:`.parameters`: the parameter table as ROS parameters (descriptors, overrides, run-time sets);
* :mod:`.pacing`: real-time schedule (periods due per tick, overruns, jitter) and free-run batches;
* :mod:`.inputs`: checks of the ``excitation`` messages and their staleness;
* :mod:`.markers`: the MarkerArray of the joint;
* :mod:`.diagnostics`: /diagnostics contents, the shutdown report, the disk-space check.

Stepping modes (see docs/node.md):

* ``node.realtime: true``: a pacing thread at ``node.rate`` (absolute schedule of the monotonic
  clock: sleep, then a short spin to the deadline; ``pacing.PacingThread``); one period per tick,
  missed deadlines caught up and counted as overruns (beyond 50 ms dropped: simulated time then
  falls behind the wall clock, real-time factor < 1). The executor serves services, parameters,
  diagnostics and the excitation topic in the main thread; one lock keeps a tick and a callback
  from running at once.
* ``node.realtime: false``: free run, as fast as possible, ``/clock`` published; with
  ``excitation.source: topic`` it runs in *lockstep* instead: every accepted ``excitation``
  message advances exactly one period with that input (a deterministic handshake).

Faults never end the process (see docs/node.md, "Faults"): a step the method cannot integrate is
retried with the stiff method (``rodas4``); if that fails too, the input that caused it is
rejected (back to the last input that integrated, else zero) or the run-time parameter change
rolled back; if nothing helps (or the run diverged with nothing to undo) the node enters an ERROR
state: sample topics stop (nothing made up), /diagnostics goes on at ERROR, ``~/reset`` restarts.
Non-finite samples are never published (dropped and counted); a recording that fails (disk full)
is closed and the node goes on without it. Every such event is logged and shown at ERROR level.
"""
from __future__ import annotations

import functools
import gc
import logging
import signal
import sys
import threading
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from .. import NODE_NAME
from ..core.parameters import ParameterError
from ..core.samples import Samples, contact_onsets
from ..integrators import IntegrationError
from ..interface import topics as T
from ..recording import cdr_payloads
from ..recording.cdr import fill_payloads, payload_blocks
from ..simulation import Simulation
from ..simulation.runner import DivergenceError
from . import parameters as P
from .diagnostics import diagnostic_array, disk_warning, shutdown_report, simulation_status
from .inputs import INPUT_FRAMES, InputWatch, input_limit, input_problem
from .markers import MarkerPublisher
from .pacing import (FREE_RUN_BATCH_SECONDS, FREE_RUN_SLICE, PacingThread, RealTimePacer,  # noqa: F401
                     free_run_batch)
from .qos import rclpy_qos

#: Topics whose reliability ``node.qos_reliability`` sets.
DATA_TOPICS = T.SAMPLE_TOPICS + (T.MARKERS,)
#: The method a failed step is retried with.
STIFF_METHOD = "rodas4"
#: A run-time change is first tried on a copy of the run for this many periods (at most
#: TRIAL_SECONDS of wall time); 0 = no trial (failures are then rolled back).
TRIAL_PERIODS = 20
TRIAL_SECONDS = 0.05
#: A fault keeps /diagnostics at ERROR for this long of wall time [s] (a late subscriber sees it).
ERROR_HOLD = 10.0
#: Real time: the interpreter's switch interval [s] (how long a thread waits for the GIL before
#: the holder is asked to drop it).
REALTIME_SWITCH_INTERVAL = 1e-4


_FIELDS = tuple(f.name for f in fields(Samples))


def finite_rows(samples: Samples) -> np.ndarray:
    """Per sample, whether every published number of it is finite."""
    n = len(samples)
    values = np.concatenate([getattr(samples, name).reshape(n, -1) for name in _FIELDS], axis=1)
    return np.isfinite(values).all(axis=1)


class PayloadBuffers:
    """``recording.cdr_payloads`` for the node's blocks, the same bytes (tested) into buffers kept
    per block length: the parts of a message that never change (CDR header, frame id, padding)
    are written once (``recording.cdr.payload_blocks``), a block writes only stamps and values
    (``fill_payloads``): 1.19-1.21 against 1.32-1.36 us a sample for ``cdr_payloads`` in blocks of
    50, two runs of the ``node._payloads`` rows of ``python tools/bench_node.py --breakdown``. A
    block of one sample (real time) goes to ``cdr_payloads``, whose one-row path is cheaper still. The arrays returned are reused by the
    next block of the same length."""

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


def select_rows(samples: Samples, keep: np.ndarray) -> Samples:
    return Samples(**{f.name: getattr(samples, f.name)[keep] for f in fields(Samples)})


def _recording_path(path: Path, run: int) -> Path:
    """``run.mcap`` for the first run, ``run-1.mcap``, ``run-2.mcap``... after each reset."""
    return path if run == 0 else path.with_name(f"{path.stem}-{run}{path.suffix}")


class _ToRclpyLog(logging.Handler):
    """The package's Python log (the kernels' compile notice) into the node's rclpy log."""

    def __init__(self, logger):
        super().__init__()
        self._logger = logger

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if record.levelno >= logging.ERROR:
            self._logger.error(text)
        elif record.levelno >= logging.WARNING:
            self._logger.warning(text)
        else:
            self._logger.info(text)


def _route_package_log(logger) -> tuple:
    """The package's log into ``logger`` alone while the node lives (the ``spherical-joint-sim``
    command's stderr handler would print each line a second time); returns what to restore."""
    package_log = logging.getLogger("spherical_joint_sim")
    saved = (package_log.handlers[:], package_log.level, package_log.propagate)
    package_log.handlers = [_ToRclpyLog(logger)]
    package_log.setLevel(logging.INFO)
    package_log.propagate = False
    return saved


class SphericalJointSimNode(Node):
    """Steps a ``Simulation`` at ``node.rate`` and publishes wrench, poses, markers, /clock and
    /diagnostics; ``~/reset`` restarts the run."""

    def __init__(self, argv=None, **kwargs):
        # undeclared names reach on_set_parameters, which refuses them with a suggestion
        super().__init__(NODE_NAME, allow_undeclared_parameters=True, **kwargs)
        # one tick or one executor callback at a time (real time: the pacing thread ticks); reentrant:
        # a tick that rolls a change back sets parameters, which calls the parameter callbacks
        self.lock = threading.RLock()
        self.scene, self.ros_params = P.declare_all(self, sys.argv if argv is None else argv)
        self._package_log = _route_package_log(self.get_logger())     # the compile notice, below
        # the frames of the published and recorded messages: namespace-aware, so two cells do not collide
        self.frames = T.sample_frames(self.ros_params["node.world_frame"], self.ros_params["node.socket_frame"])
        self.input_frames = tuple(dict.fromkeys(INPUT_FRAMES + (self.ros_params["node.world_frame"],)))
        self.sim = Simulation(self.scene)
        try:
            self.sim.step(1)             # warm-up: kernels compiled before the clock starts
        except IntegrationError:
            pass                         # the first tick meets it again and falls back (see _step)
        self.sim.reset()
        # faults (see the module docstring): the ERROR state, this window's and lasting errors
        self.error: str | None = None
        self._recent_errors: list[tuple[float, str]] = []
        self.recording_error: str | None = None
        self.faults = {"stiff_fallbacks": 0, "rejected_inputs": 0, "rolled_back_changes": 0,
                       "non_finite_dropped": 0}
        self._input = self._good_input = (0.0, 0.0, 0.0)
        self._rollback: dict | None = None         # the last run-time change's previous values
        self._rolling_back = False
        self.input_limit = input_limit(self.scene)
        self.realtime = self.scene["node.realtime"]
        self.topic_input = self.scene["excitation.source"] == "topic"
        self.lockstep = self.topic_input and not self.realtime
        self.stop_requested = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        reliability = self.ros_params["node.qos_reliability"]
        qos = {name: rclpy_qos(T.with_reliability(spec.qos, reliability) if name in DATA_TOPICS
                               else spec.qos) for name, spec in T.TOPICS.items()}
        self.wrench_pub = self.create_publisher(WrenchStamped, T.WRENCH, qos[T.WRENCH])
        self.ball_pub = self.create_publisher(PoseStamped, T.BALL_POSE, qos[T.BALL_POSE])
        self.socket_pub = self.create_publisher(PoseStamped, T.SOCKET_POSE, qos[T.SOCKET_POSE])
        self.diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos[T.DIAGNOSTICS])
        self.clock_pub = None if self.realtime else self.create_publisher(ClockMsg, T.CLOCK, qos[T.CLOCK])
        self.sample_pubs = ((T.WRENCH, self.wrench_pub), (T.BALL_POSE, self.ball_pub),
                            (T.SOCKET_POSE, self.socket_pub))
        self._clock_msg = ClockMsg()
        self._payloads = PayloadBuffers(self.frames)
        self.markers = None
        marker_rate = self.ros_params["node.marker_rate"]
        if marker_rate > 0:
            self.markers = MarkerPublisher(
                self.create_publisher(MarkerArray, T.MARKERS, qos[T.MARKERS]),
                self.ros_params["node.world_frame"])
        self._marker_every_ns = int(round(1e9 / marker_rate)) if marker_rate > 0 else 0
        self.input_sub = None
        if self.topic_input:
            # (message, info): the info's publisher sequence numbers count what was lost before
            # the callback (a keep-last queue that overflowed)
            self.input_sub = self.create_subscription(Vector3Stamped, T.EXCITATION,
                                                      self._locked(self.on_excitation), qos[T.EXCITATION])
        self.reset_srv = self.create_service(Trigger, "~/reset", self._locked(self.on_reset))

        self.recorder = None
        self.run_index = 0
        self.inputs = InputWatch()
        self._new_run()

        self.pacing_error: BaseException | None = None
        self._switch_interval: float | None = None
        self.free_run = self.pacing = None
        if self.realtime:
            self.pacing = PacingThread(self.pacer.period_ns, self.on_tick, self._pacing_failed)
        elif not self.lockstep:
            self.batch = free_run_batch(self.sim.dt)
            self.free_run = self.create_guard_condition(self.on_free_run)
            self.free_run.trigger()
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics, clock=self.steady)
        self.add_pre_set_parameters_callback(P.pre_set)
        self.add_on_set_parameters_callback(self._locked(self.on_set_parameters))
        self.add_post_set_parameters_callback(self._locked(self.on_parameters_set))
        self._publish(self.sim.current_sample())
        if self.topic_input:
            self.get_logger().info(f"excitation messages above {self.input_limit:.3g} m are dropped "
                                   "(the held displacement at which the joint at rest would penetrate "
                                   "half a clearance)")
        mode = "real time" if self.realtime else ("lockstep with the excitation topic" if self.lockstep
                                                  else "free run (as fast as possible, /clock)")
        self.get_logger().info(
            f"{1.0 / self.sim.dt:g} Hz, {mode}, method {self.scene['solver.method']}, excitation "
            f"{self.scene['excitation.source']}" + (f", recording to {self.recorder.path}" if self.recorder else ""))
        if self.pacing is not None:
            self._prepare_realtime()
            self.pacing.start()

    # -- threads --
    def _prepare_realtime(self) -> None:
        """Before the pacing thread starts: the objects of start-up (modules, compiled kernels,
        rclpy) out of the garbage collector's reach (``gc.freeze``: a full collection then scans
        only what the run allocates, not start-up's objects: a full collection of them, which
        ``tools/bench_node.py --breakdown`` times, took 25-29 ms, and 48-129 ms in two runs on a
        loaded machine), and the interpreter's
        switch interval short, so the pacing thread gets the GIL within 0.1 ms of its deadline
        when the main thread runs Python (the default, 5 ms, would be five periods)."""
        gc.collect()
        gc.freeze()
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval, REALTIME_SWITCH_INTERVAL))
        self.on_diagnostics_warmup()

    def on_diagnostics_warmup(self) -> None:
        """The diagnostics path once before the run (its first call is slow, ~5 ms in an ad-hoc
        check, not rerun: numpy's percentile and the message classes, cold), without publishing or touching the window."""
        window = self._window
        diagnostic_array(*self._status(self.pacer.jitter_p99(), self.pacer.latency_p99()))
        self._window = window

    def _locked(self, callback):
        """An executor callback that waits for a running tick (and keeps the next one waiting)."""
        lock = self.lock

        @functools.wraps(callback)           # its signature too: rclpy passes the message info
        def locked(*args):                   # to a subscription callback of two parameters
            with lock:
                return callback(*args)
        return locked

    def _pacing_failed(self, exc: BaseException) -> None:
        """A tick raised in the pacing thread: the main loop stops and raises it (as a callback's)."""
        self.pacing_error = exc
        self.stop_requested = True

    # -- parameters --
    def on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate run-time changes against the whole scene; refuse with the reason."""
        if self._rolling_back:
            return SetParametersResult(successful=True)
        try:
            scene_changes, _ = P.split_changes(params)
            self.sim.check_update(scene_changes)
            if scene_changes:
                self._trial(scene_changes)
        except ParameterError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _trial(self, changes: dict) -> None:
        """ParameterError when the change cannot be integrated: the next periods are tried on a
        copy of the run (same state, data and time; a fresh method), with the run's method, then,
        if it fails for stiffness, one period with the stiff method (the run falls back to it when
        it meets the same). Not for an ARMA excitation (its generator's state cannot be copied):
        a failing change is then rolled back when the run meets it."""
        if TRIAL_PERIODS <= 0 or self.error is not None or self.scene["excitation.source"] == "arma":
            return
        copy = Simulation(self.sim.scene, method=self.sim.method.name)
        copy.k, copy.y, copy.data[:] = self.sim.k, self.sim.y.copy(), self.sim.data
        if self.topic_input:
            copy.set_input(self._input)
        copy.update(changes)
        deadline = time.perf_counter() + TRIAL_SECONDS
        try:
            for _ in range(TRIAL_PERIODS):
                copy.step(1)
                if time.perf_counter() > deadline:
                    break
            return
        except DivergenceError as exc:
            error = exc
        except IntegrationError as exc:
            error = exc
            if copy.method.name != STIFF_METHOD:
                copy.use_method(STIFF_METHOD)
                try:
                    copy.step(1)
                    return
                except IntegrationError as exc2:
                    error = exc2
        raise ParameterError(", ".join(f"{k} = {v!r}" for k, v in changes.items())
                             + f" cannot be integrated (tried on a copy of the run from t = "
                             f"{self.sim.t:.6g} s): {error}")

    def on_parameters_set(self, params: list[Parameter]) -> None:
        """Accepted changes take effect at the next step."""
        scene_changes, ros_changes = P.split_changes(params)
        if self._rolling_back:
            return
        if scene_changes:
            self._rollback = {name: self.sim.scene[name] for name in scene_changes}
            self.scene = self.sim.update(scene_changes)
            if self.topic_input:
                self.input_limit = input_limit(self.scene)
        self.ros_params.update(ros_changes)
        changed = {**scene_changes, **ros_changes}
        if changed:
            self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v!r}" for k, v in changed.items()))

    # -- stepping: message -> core call -> message --
    def on_tick(self, now_ns: int, next_deadline_ns: int) -> None:
        """Real time (pacing thread): the periods due at ``now_ns`` on the absolute schedule whose
        next deadline is ``next_deadline_ns`` (monotonic clock; see ``pacing``)."""
        with self.lock:
            if self.stop_requested:
                return
            due = self.pacer.due(now_ns, next_deadline_ns)
            if due > 1 and self.on_stiff_fallback:
                # the stiff method may cost more than a period per period: no catch-up (its periods
                # are lost, simulated time falls behind), so diagnostics and services are served
                self.pacer.lost_periods += due - 1
                due = 1
            if self.topic_input:
                self._check_input_age(due)
            self._advance(due)

    def on_free_run(self) -> None:
        """Free run: batches of periods for FREE_RUN_SLICE s of wall time, then re-trigger (queued
        behind waiting callbacks, so services, parameters and diagnostics are served between)."""
        deadline = time.perf_counter() + FREE_RUN_SLICE
        batch = 1 if self.on_stiff_fallback else self.batch    # the stiff method may be slow
        self._advance(batch)
        while not self.stop_requested and self.error is None and time.perf_counter() < deadline:
            self._advance(batch)
        if not self.stop_requested and self.error is None:     # ERROR state: idle until ~/reset
            self.free_run.trigger()

    def on_excitation(self, msg: Vector3Stamped, info) -> None:
        """Excitation input: losses counted, checked, recorded, held; in lockstep it advances one
        period."""
        lost = self.inputs.gaps.seen(info)
        if lost:
            self.get_logger().warning(f"{lost} excitation messages lost before the callback (queue "
                                      f"overflow); {self.inputs.lost} so far", throttle_duration_sec=1.0)
        u = (msg.vector.x, msg.vector.y, msg.vector.z)
        reason = input_problem(msg.header.frame_id, u, self.input_limit, self.input_frames)
        if reason is not None:
            self.inputs.dropped[reason] += 1
            self.get_logger().warning(f"excitation message dropped: {reason} (frame_id "
                                      f"{msg.header.frame_id!r}, vector {u}); {self.inputs.dropped_total} "
                                      "dropped so far", throttle_duration_sec=1.0)
            return
        self.sim.set_input(u)
        self._input = u
        if self.inputs.accepted():
            self.get_logger().info("excitation input resumed")
        if self.recorder is not None:
            try:
                self.recorder.write_excitation(int(T.stamp_ns(self.sim.t)), u,
                                               stamp_ns=T.join_stamp(msg.header.stamp),
                                               frame_id=msg.header.frame_id)
            except OSError as exc:
                self._recording_failed(exc)
        if self.lockstep:
            self._advance(1)

    def _check_input_age(self, periods: int) -> None:
        """Stale input (none for node.input_timeout): the held value decays to zero, time constant
        node.input_timeout, so the socket returns smoothly to the origin (``periods``: the periods
        this tick advances, so a catch-up tick decays as much as the ticks it stands for)."""
        timeout = self.sim.scene["node.input_timeout"]
        first = self.inputs.went_stale(timeout)
        if first is None:
            return
        if first:
            self.get_logger().warning(f"no excitation message for {timeout:g} s: input decays to zero")
        self.sim.decay_input(periods)
        self._input = self._good_input = (0.0, 0.0, 0.0)   # what a failed step falls back to

    def _advance(self, n: int) -> None:
        """Core call: n periods; then the messages (and the recording) of the n samples. Nothing
        in the ERROR state."""
        if self.error is not None:
            return
        samples = self._step(n)
        if samples is not None:
            self._publish(samples)
        if self.realtime and self.error is None:
            self.pacer.lost_periods += n - (0 if samples is None else len(samples))

    # -- faults --
    def _fault(self, text: str) -> None:
        """An ERROR event: the log, and /diagnostics at ERROR for the window it happened in."""
        self.get_logger().error(text)
        self._recent_errors.append((time.monotonic(), text))
        del self._recent_errors[:-20]

    @property
    def on_stiff_fallback(self) -> bool:
        """The run went on with the stiff method after a failure (until ~/reset)."""
        return self.sim.method.name != self.scene["solver.method"]

    def _step(self, n: int) -> Samples | None:
        """``sim.step(n)`` that does not give up on the first failure (the module docstring's
        ladder: stiff method, input rejected, parameter change rolled back, ERROR state). Each
        retry starts from the state before the call (``Simulation.step`` is all or nothing)."""
        try:
            return self._stepped(self.sim.step(n))
        except IntegrationError as exc:
            error = exc
        t = f"t = {self.sim.t:.6g} s"
        if not isinstance(error, DivergenceError) and self.sim.method.name != STIFF_METHOD:
            self.faults["stiff_fallbacks"] += 1
            self._fault(f"integration failed at {t} ({error}); retrying with the stiff method "
                        f"{STIFF_METHOD} for the rest of the run (~/reset returns to "
                        f"{self.scene['solver.method']})")
            self.sim.use_method(STIFF_METHOD)
            n = 1                        # the stiff method may cost far more than real time: one
            try:                         # period now (real time counts the rest as lost periods)
                return self._stepped(self.sim.step(n))
            except IntegrationError as exc:
                error = exc
        if self.topic_input and self._input != self._good_input:
            for fallback in dict.fromkeys((self._good_input, (0.0, 0.0, 0.0))):
                self.faults["rejected_inputs"] += 1
                self.inputs.dropped["cannot be integrated"] += 1
                self._fault(f"excitation input {self._input} rejected at {t}: it cannot be integrated "
                            f"({error}); input back to {fallback}")
                self.sim.set_input(fallback)
                self._input = fallback
                try:
                    return self._stepped(self.sim.step(n))
                except IntegrationError as exc:
                    error = exc
        if self._rollback:
            old, self._rollback = self._rollback, None
            self.faults["rolled_back_changes"] += 1
            self._fault(f"parameter change rolled back at {t}: it cannot be integrated ({error}); "
                        "back to " + ", ".join(f"{k}={v!r}" for k, v in old.items()))
            self._roll_back(old)
            try:
                return self._stepped(self.sim.step(n))
            except IntegrationError as exc:
                error = exc
        good = []                        # the periods of the block that do integrate, one by one
        if n > 1:
            for _ in range(n):
                try:
                    good.append(self.sim.step(1))
                except IntegrationError as exc:
                    error = exc
                    break
            if len(good) == n:           # (the block failed as a whole, its periods did not)
                return self._stepped(Samples.concatenate(good))
            t = f"t = {self.sim.t:.6g} s"
        self.error = (f"{'diverged' if isinstance(error, DivergenceError) else 'integration failed'} "
                      f"at {t}: {error}")
        self._fault(f"ERROR state: {self.error}; sample topics stopped (the last published sample "
                    "is the last good one), ~/reset restarts the run")
        return Samples.concatenate(good) if good else None

    def _stepped(self, samples: Samples) -> Samples:
        """A step that integrated: its input is the last good one."""
        self._good_input = self._input
        return samples

    def _roll_back(self, old: dict) -> None:
        """The scene and the ROS parameters back to ``old`` (a run-time change that failed)."""
        self.scene = self.sim.update(old)
        if self.topic_input:
            self.input_limit = input_limit(self.scene)
        self._rolling_back = True
        try:
            self.set_parameters([P.as_ros_type(P.TABLE[k], Parameter(k, value=v)) for k, v in old.items()])
        finally:
            self._rolling_back = False

    def _recording_failed(self, exc: OSError) -> None:
        """A write error (disk full): the file closed with what it holds, the run goes on without."""
        recorder, self.recorder = self.recorder, None
        try:
            recorder.close()
        except (OSError, ValueError):
            pass
        self.recording_error = f"recording stopped at t = {self.sim.t:.6g} s: {exc}"
        self._fault(f"{self.recording_error}; publishing goes on without recording")

    def _publish(self, samples) -> None:
        """Record (if recording) and publish a block: the bytes are serialized once for both.
        Samples with a non-finite number are dropped (counted, ERROR)."""
        ok = finite_rows(samples)
        if not ok.all():
            dropped = int((~ok).sum())
            self.faults["non_finite_dropped"] += dropped
            self._fault(f"{dropped} samples with non-finite numbers not published (from "
                        f"t = {samples.t[~ok][0]:.6g} s)")
            if not ok.any():
                return
            samples = select_rows(samples, ok)
        payloads = None
        if self.recorder is not None:
            try:
                payloads = self.recorder.write(samples)
            except OSError as exc:
                self._recording_failed(exc)
        if payloads is None:
            payloads = self._payloads(samples)
        self._send(payloads)
        stamp = int(T.stamp_ns(samples.t[-1]))
        if self.clock_pub is not None:
            clock = self._clock_msg
            clock.clock.sec, clock.clock.nanosec = T.stamp_fields(stamp)
            self.clock_pub.publish(clock)
        if self.markers is not None and stamp >= self._next_marker_ns:
            now = time.monotonic_ns()            # at most node.marker_rate per simulated and per wall second
            if now >= self._next_marker_wall:
                self.markers.publish(samples, -1, self.sim.scene)
                if self.recorder is not None:
                    try:                                 # the recording holds what was published
                        self.recorder.write_message(T.MARKERS, stamp, serialize_message(self.markers.msg))
                    except OSError as exc:
                        self._recording_failed(exc)
                self._next_marker_ns = stamp + self._marker_every_ns
                self._next_marker_wall = now + self._marker_every_ns
        self.contact_count += int(contact_onsets(samples.penetration, self._in_contact).size)
        self._in_contact = bool(samples.penetration[-1] >= 0.0)
        self.samples += len(samples)
        self._last = samples

    def _send(self, payloads: dict[str, np.ndarray]) -> None:
        """Publish a block's serialized messages, sample by sample (wrench, ball_pose, socket_pose
        of sample i, then of i + 1): the bytes of each message cut from the block at once, and
        rclpy's ``Publisher.publish`` unrolled: its type dispatch once, its handle (which keeps the
        publisher from being destroyed while in use) entered once per block, the C++ publish_raw
        per message (``Publisher.publish`` does the same per message: 4.45-4.47 against 1.98-2.00 us for the
        three messages of a sample, two runs of the ``node._send`` rows of
        ``python tools/bench_node.py --breakdown``)."""
        ha, hb, hc = (pub.handle for _, pub in self.sample_pubs)
        wrench, ball, socket = (payload_rows(payloads[topic]) for topic, _ in self.sample_pubs)
        with ha, hb, hc:
            pa, pb, pc = ha.publish_raw, hb.publish_raw, hc.publish_raw
            for x, y, z in zip(wrench, ball, socket):
                pa(x)
                pb(y)
                pc(z)

    # -- reset, recording --
    def on_reset(self, request, response):
        """Restart from the initial state at t = 0 with the current parameters (same random
        streams, no integrator state carried over); a new recording file."""
        self.sim.reset()
        if self.on_stiff_fallback:
            self.sim.use_method(self.scene["solver.method"])
        self._input = self._good_input = (0.0, 0.0, 0.0)
        self._rollback = None
        if self.recorder is not None:
            self._log_summary()
            self._close_recorder()
        if self.scene["node.record"]:
            self.run_index += 1
        was_stopped = self.error is not None
        self.error = None
        self._new_run()
        self._publish(self.sim.current_sample())
        if was_stopped and self.free_run is not None:
            self.free_run.trigger()
        response.success = True
        response.message = "reset to t = 0" + (f", recording to {self.recorder.path}" if self.recorder else "")
        self.get_logger().info(response.message)
        return response

    def _new_run(self) -> None:
        """Statistics of a new run (start or reset) and its recording."""
        self.pacer = RealTimePacer(self.sim.dt)
        self.contact_count = 0
        self._in_contact = False
        self.samples = 0
        self.run_started = time.monotonic()
        self._next_marker_ns = self._next_marker_wall = 0
        self._disk_warned = False
        self.inputs.restart()
        self._window = (time.monotonic(), self.sim.t, 0)
        self.recording_error = None
        for key in self.faults:
            self.faults[key] = 0
        self._open_recorder()

    def _open_recorder(self) -> None:
        path = self.scene["node.record"]
        if not path:
            return
        from ..recording import McapRecorder
        names = {T.WRENCH: self.wrench_pub.topic_name, T.BALL_POSE: self.ball_pub.topic_name,
                 T.SOCKET_POSE: self.socket_pub.topic_name,
                 T.EXCITATION: (self.input_sub.topic_name if self.topic_input
                                else self.resolve_topic_name(T.EXCITATION))}
        if self.markers is not None:
            names[T.MARKERS] = self.markers.publisher.topic_name
        path = _recording_path(Path(path), self.run_index)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.recorder = McapRecorder(path, self.sim.scene.to_parameters(), topics=names,
                                         excitation_from_samples=not self.topic_input, frames=self.frames)
        except OSError as exc:
            if self.run_index == 0:
                raise ParameterError(f"node.record = {str(path)!r}: cannot write the recording: {exc}") from None
            self.recorder = None              # after a reset: the run goes on without recording
            self.recording_error = f"cannot write the recording {path}: {exc}"
            self._fault(self.recording_error)

    def _close_recorder(self) -> None:
        """Close the recording; a write error at close is reported, not raised."""
        recorder, self.recorder = self.recorder, None
        try:
            recorder.close()
        except (OSError, ValueError) as exc:
            self.recording_error = f"closing the recording {recorder.path}: {exc}"
            self._fault(self.recording_error)

    def _recording_size(self) -> int | None:
        try:
            return self.recorder.path.stat().st_size if self.recorder is not None else None
        except OSError:
            return None

    def _check_disk(self) -> None:
        """Warn once per recording when its growth rate fills the disk within an hour."""
        elapsed = time.monotonic() - self.run_started
        size = self._recording_size()
        if self._disk_warned or size is None or elapsed < 2.0:
            return
        warning = disk_warning(self.recorder.path, size / elapsed)
        if warning is not None:
            self._disk_warned = True
            self.get_logger().warning(warning)

    # -- diagnostics --
    def on_diagnostics(self) -> None:
        """~1 Hz: real-time factor, overruns, jitter, contact, dropped inputs, energy, method stats.
        The node's state is read under the lock; the percentiles (over 10 s of ticks) are taken
        and the message built and published outside it, so a real-time tick waits less."""
        pacer = self.pacer
        percentiles = pacer.jitter_p99(), pacer.latency_p99()
        with self.lock:
            if pacer is not self.pacer:          # a reset meanwhile: the new run's (few) ticks
                percentiles = self.pacer.jitter_p99(), self.pacer.latency_p99()
            status = self._status(*percentiles)
        self.diag_pub.publish(diagnostic_array(*status))
        if self.recorder is not None:
            self._check_disk()

    def _status(self, jitter_p99: float, latency_p99: float | None) -> tuple:
        """The status of the window ending now, as ``diagnostic_array``'s arguments (under the lock:
        it reads and restarts the window)."""
        now = time.monotonic()
        w_start, t_start, overruns_start = self._window
        rtf = (self.sim.t - t_start) / (now - w_start) if now > w_start else 0.0
        self._window = (now, self.sim.t, self.pacer.overruns)
        mode = "realtime" if self.realtime else ("lockstep" if self.lockstep else "free_run")
        problems, values = simulation_status(
            mode, self.sim.t, self.sim.dt, rtf, self.pacer, jitter_p99, latency_p99, overruns_start,
            self.inputs, self._last, self.contact_count, self.sim.method.stats())
        errors = [e for e in (self.error and f"ERROR state: {self.error}", self.recording_error) if e]
        self._recent_errors = [(w, e) for w, e in self._recent_errors if now - w <= ERROR_HOLD]
        errors += [e for _, e in self._recent_errors if e not in errors][-5:]
        values.update({"state": "error" if self.error else "running",
                       "recording": ("failed" if self.recording_error else
                                     "on" if self.recorder is not None else "off"),
                       "input_limit_m": f"{self.input_limit:.6g}",
                       "pacing": ("n/a" if self.pacing is None else "realtime_policy" if
                                  self.pacing.realtime_policy else "default_policy"),
                       **{k: str(v) for k, v in self.faults.items()}})
        return (f"{self.get_name()}: simulation", NODE_NAME, problems, values,
                int(T.stamp_ns(self.sim.t)), errors)

    # -- stopping --
    def request_stop(self, signum=None, frame=None) -> None:
        """SIGINT/SIGTERM handler: stop the loop after the running callback (main then closes the
        recording and destroys the node; a callback is never cut in half)."""
        self.stop_requested = True

    def _log_summary(self) -> None:
        self.get_logger().info(shutdown_report(
            self.recorder.path if self.recorder is not None else None, self.samples, self.sim.t,
            time.monotonic() - self.run_started, self.pacer.overruns, self.pacer.lost_periods,
            self._recording_size()))

    def stop_pacing(self) -> None:
        """Stop the pacing thread after its running tick; the interpreter's settings back
        (idempotent)."""
        if self.pacing is not None:
            self.pacing.stop()
            if self._switch_interval is not None:
                sys.setswitchinterval(self._switch_interval)
                self._switch_interval = None
                gc.unfreeze()

    def raise_pacing_error(self) -> None:
        """Raise what a tick in the pacing thread raised (in the main thread, as a callback's)."""
        if self.pacing_error is not None:
            error, self.pacing_error = self.pacing_error, None
            raise error

    def destroy_node(self):
        self.stop_pacing()
        package_log = logging.getLogger("spherical_joint_sim")
        package_log.handlers, level, package_log.propagate = self._package_log
        package_log.setLevel(level)
        return super().destroy_node()

    def close(self) -> None:
        """Finish the recording (idempotent), stop the pacing and the timers, log what the run did."""
        self.stop_pacing()
        if self.recorder is not None:
            recorder = self.recorder
            self._close_recorder()
            if self.recording_error is None:
                self.recorder = recorder          # closed; the shutdown report names it
        self.diag_timer.cancel()
        if not getattr(self, "_closed", False):
            self._closed = True
            self._log_summary()


def make_executor(node: SphericalJointSimNode):
    """Real time and lockstep: rclpy's EventsExecutor (C++; at 1 kHz a fraction of the default
    executor's per-callback cost and tick jitter) where this rclpy has it. Free run: the
    SingleThreadedExecutor, which serves the re-triggered guard condition fairly (the
    EventsExecutor has no guard conditions and starves timers behind an always-ready one). With
    the excitation topic too: the input callback takes the message info (lost messages are
    counted from its sequence numbers), which this rclpy's EventsExecutor fails on
    ("SystemError: null argument to internal routine")."""
    if node.free_run is None and not node.topic_input:
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def main(args=None) -> int:
    """``ros2 run spherical_joint_sim node``: exit 0 on SIGINT/SIGTERM, 2 on invalid parameters."""
    argv = list(sys.argv if args is None else args)
    try:
        P.check_command_line(argv)            # what rcl would refuse with a traceback, in one line
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except (ParameterError, _rclpy.RCLError) as exc:
        print(f"[ERROR] [{NODE_NAME}]: invalid parameters: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    node = None
    try:
        node = SphericalJointSimNode(argv)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, node.request_stop)
        executor = make_executor(node)
        executor.add_node(node)
        while not node.stop_requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        node.raise_pacing_error()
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
