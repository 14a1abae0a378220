"""Pacing and the stepping thread: how many periods a tick advances, the timing statistics of the
ticks, the threads that step the run, and the calls they take between steps (no rclpy).

The physics never runs on the executor's thread: a stepping thread owns the run, so services,
/diagnostics and shutdown are served while it steps, and other threads hand it work through
:class:`BetweenSteps` (parameter changes, inputs, reset, a fork for a trial), which it runs between
two steps, never during one.

* Real time (``node.realtime: true``): :class:`PacingThread` on an absolute schedule of the
  monotonic clock: it sleeps until the deadline (under a real-time scheduling policy: until
  ``SPIN_BEFORE`` s before it, then spins on the clock) and ticks; one period per tick when on
  time, missed deadlines caught up (counted as overruns) up to ``MAX_CATCH_UP`` s, beyond that
  dropped (simulated time then falls behind the wall clock).
* Free run and lockstep: :class:`SteppingThread`, one round after the other (a batch of
  ``FREE_RUN_BATCH_SECONDS`` of periods; or the next input's period).
"""
from __future__ import annotations

import collections
import gc
import os
import sys
import threading
import time
from concurrent.futures import Future

import numpy as np

#: Free run: periods advanced per batch (each period is still one step; /clock once per batch).
FREE_RUN_BATCH_SECONDS = 0.05
#: Wall-time budget of one step call [s] (a deadline the run stops at, with what it finished):
#: what a reset, a trial's fork or a stop waits for at most.
STEP_BUDGET = 0.025
#: Real time: missed deadlines are caught up (several periods in one tick) up to this much [s].
MAX_CATCH_UP = 0.05
#: Tick statistics kept for the diagnostics' percentiles [s].
WINDOW_SECONDS = 10.0
#: Real time: the pacing thread sleeps until this long before a deadline, then spins on the clock
#: [s] (a sleep wakes late, ~50-100 us on an idle core in an ad-hoc check, not rerun; the spin
#: costs this much CPU per period).
#: Only under a real-time scheduling policy (``chrt -f``): under the default policy the spin's CPU
#: counts against the node when cores are contended, and measured more overruns than none (see
#: docs/node.md); there the thread sleeps to the deadline itself (timer slack 1 ns where Linux
#: lets it set that).
SPIN_BEFORE = 2.0e-4
#: Real time: the interpreter's switch interval while the pacing thread runs [s]: a thread waiting
#: for the GIL gets it within 0.1 ms of a deadline (the default, 5 ms, would be five periods).
REALTIME_SWITCH_INTERVAL = 1e-4
#: Real time: a pacing thread that is behind sleeps this long between ticks [s] (without it, it
#: would take the interpreter back at once and starve diagnostics and services).
YIELD = 2.0e-4


def free_run_batch(dt: float) -> int:
    return max(1, int(round(FREE_RUN_BATCH_SECONDS / dt)))


class RealTimePacer:
    """The real-time schedule of one run: periods due per tick, overruns, lost periods, jitter."""

    def __init__(self, dt: float):
        self.period_ns = int(round(dt * 1e9))
        self.max_catch_up = max(1, int(round(MAX_CATCH_UP / dt)))
        window = max(2, int(WINDOW_SECONDS / dt))
        self.intervals = _Ring(window)
        self.lateness = _Ring(window)
        self.overruns = 0
        self.lost_periods = 0
        self._ticks = 0
        self._first_call: int | None = None
        self._last_tick: int | None = None

    def due(self, now_ns: int, next_call_ns: int) -> int:
        """Periods to advance in a tick at ``now_ns`` whose timer next fires at ``next_call_ns``
        (steady clock): 1 when on time, more when catching up, never more than ``max_catch_up``."""
        if self._last_tick is not None:
            self.intervals.append(now_ns - self._last_tick)
        self._last_tick = now_ns
        if self._first_call is None:
            self._first_call = next_call_ns
        due = round((next_call_ns - self._first_call) / self.period_ns) + 1 - self._ticks
        self.lateness.append(now_ns - (next_call_ns - self.period_ns))
        if due > 1:
            self.overruns += due - 1
        if due > self.max_catch_up:
            self.lost_periods += due - self.max_catch_up
            self._ticks += due - self.max_catch_up
            due = self.max_catch_up
        due = max(due, 1)
        self._ticks += due
        return due

    def jitter_p99(self) -> float:
        """99th percentile of |tick interval - period| over the last 10 s [s]."""
        if not self.intervals:
            return 0.0
        dev = np.abs(self.intervals.values() - self.period_ns)
        return float(np.percentile(dev, 99)) * 1e-9

    def latency_p99(self) -> float | None:
        """99th percentile of how late a tick ran after its deadline [s] (None before the first)."""
        return float(np.percentile(self.lateness.values(), 99)) * 1e-9 if self.lateness else None


class _Ring:
    """The last ``size`` integers appended (a preallocated array: no per-tick allocation, no list
    to convert for the percentiles)."""

    def __init__(self, size: int):
        self._data = np.zeros(size, dtype=np.int64)
        self._n = 0

    def append(self, value: int) -> None:
        self._data[self._n % len(self._data)] = value
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, len(self._data))

    def values(self) -> np.ndarray:
        return self._data[:len(self)]


class SteppingThread:
    """Calls ``round()`` until stopped (free run and lockstep); a round's exception stops the thread
    and is handed to ``on_error``."""

    def __init__(self, round_, on_error, name: str = "stepping"):
        self._round, self._on_error = round_, on_error
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self.thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop after the running round and wait for it."""
        self._stop.set()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(timeout)

    @property
    def running(self) -> bool:
        return self.thread.is_alive()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._round()
        except BaseException as exc:             # noqa: BLE001 - handed to the node's main thread
            self._on_error(exc)


class PacingThread(SteppingThread):
    """Calls ``tick(now_ns, next_deadline_ns)`` once per ``period_ns`` on an absolute schedule of
    the monotonic clock (``time.monotonic_ns``, the steady clock): sleeps until ``spin`` s before
    the deadline (0 unless the thread runs under SCHED_FIFO or SCHED_RR, e.g. the process started
    with ``chrt -f``: ``realtime_policy``), spins until it, ticks. A tick that ends after one or
    more deadlines goes on at once with the next deadline after now (``RealTimePacer.due`` counts
    what was missed). A tick's exception stops the thread and is handed to ``on_error``."""

    def __init__(self, period_ns: int, tick, on_error, spin: float = SPIN_BEFORE):
        super().__init__(None, on_error, name="pacing")
        self.period_ns = int(period_ns)
        self.spin = spin
        self.spin_ns = 0                         # set in the thread from its scheduling policy
        self.realtime_policy = False
        self._tick = tick

    def _set_timing(self) -> None:
        """This thread's policy (pid 0: the calling thread, Linux; inherited from the process):
        the spin only under a real-time one, else a 1 ns timer slack (the default 50 us makes
        every sleep that much later)."""
        try:
            self.realtime_policy = os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
        except (AttributeError, OSError):
            self.realtime_policy = False
        if self.realtime_policy:
            self.spin_ns = int(self.spin * 1e9)
            return
        try:
            import ctypes
            ctypes.CDLL(None, use_errno=True).prctl(29, 1, 0, 0, 0)     # PR_SET_TIMERSLACK
        except (OSError, AttributeError):
            pass

    def _run(self) -> None:
        self._set_timing()
        now_ns, sleep, stopped = time.monotonic_ns, time.sleep, self._stop.is_set
        period, spin, tick = self.period_ns, self.spin_ns, self._tick
        deadline = now_ns() + period
        try:
            while not stopped():
                left = deadline - now_ns()
                if left > spin:
                    sleep((left - spin) * 1e-9)
                while now_ns() < deadline:
                    pass
                now = now_ns()
                deadline += ((now - deadline) // period + 1) * period
                tick(now, deadline)
                if now_ns() >= deadline:         # behind (a tick costs more than a period): let
                    sleep(YIELD)                 # the executor's thread have the interpreter
        except BaseException as exc:             # noqa: BLE001 - handed to the node's main thread
            self._on_error(exc)


class BetweenSteps:
    """Calls other threads hand the stepping thread, which runs them between two steps (``drain``),
    in order. ``call`` waits for the result; without a running stepping thread (or from it) the
    call runs at once."""

    def __init__(self):
        self._calls: collections.deque = collections.deque()
        self.wake = threading.Event()            # set by each call (a waiting stepping thread goes on)
        self.thread: threading.Thread | None = None

    def submit(self, fn) -> Future:
        future: Future = Future()
        self._calls.append((fn, future))
        self.wake.set()
        return future

    def call(self, fn, timeout: float):
        """``fn()`` run between two steps; its result, or ``TimeoutError`` after ``timeout`` s."""
        thread = self.thread
        if thread is None or not thread.is_alive() or thread is threading.current_thread():
            return fn()
        return self.submit(fn).result(timeout)

    def drain(self) -> None:
        while self._calls:
            fn, future = self._calls.popleft()
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn())
                except BaseException as exc:     # noqa: BLE001 - handed to the caller
                    future.set_exception(exc)


class Driver:
    """Drives a node's run in its mode on the stepping thread, which runs the calls of other
    threads (``between``) between two steps:

    * ``realtime``: ``PacingThread`` ticks, each the periods due on the schedule (``pacer``);
    * ``free_run``: a batch of ``FREE_RUN_BATCH_SECONDS`` of periods after the other;
    * ``lockstep``: the period of each input offered (``offer``), in order, none without one.

    ``advance(n)`` steps and publishes up to n periods and returns how many finished (the node's
    core call); ``take_input(*entry)``
    holds an offered input; ``input_age(periods)`` deals with a stale one (real time, topic input);
    ``halted()`` is true in the ERROR state (free run and lockstep then idle)."""

    def __init__(self, mode: str, dt: float, advance, on_error, halted, take_input=None, input_age=None):
        self.mode, self.dt, self.batch = mode, dt, free_run_batch(dt)
        self.advance, self.halted, self.take_input, self.input_age = advance, halted, take_input, input_age
        self.between = BetweenSteps()
        self.owed: collections.deque = collections.deque()      # lockstep: inputs not yet stepped
        self.stop_requested = False
        self._switch_interval: float | None = None
        self.restart()
        if mode == "realtime":
            self.thread = PacingThread(self.pacer.period_ns, self.on_tick, on_error)
        else:
            self.thread = SteppingThread(self.on_lockstep if mode == "lockstep" else self.on_free_run, on_error)
        self.between.thread = self.thread.thread

    def start(self, warm_up=lambda: None) -> None:
        """Start the stepping thread. Real time, before it: start-up's objects out of the garbage
        collector's reach (``gc.freeze``: a full collection then scans only what the run allocates;
        one of start-up's objects took 25-29 ms, 48-129 ms on a loaded machine, in
        ``tools/bench_node.py --breakdown``), the switch interval ``REALTIME_SWITCH_INTERVAL``,
        ``warm_up()`` (what is slow the first time); ``stop`` undoes both."""
        if self.mode == "realtime":
            gc.collect()
            gc.freeze()
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_interval, REALTIME_SWITCH_INTERVAL))
            warm_up()
        self.thread.start()

    def stop(self) -> None:
        """Stop the stepping thread after its running step; the interpreter's settings back
        (idempotent)."""
        self.thread.stop()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None
            gc.unfreeze()

    def restart(self) -> None:
        """A new run (start, reset): a new schedule, no input owed."""
        self.pacer = RealTimePacer(self.dt)
        self.owed.clear()
        self.period_open = False                 # lockstep: an input's period not finished yet

    @property
    def busy(self) -> bool:
        """Whether the run should be making progress (lockstep: only with an input to step)."""
        return not self.halted() and (self.mode != "lockstep" or self.period_open or bool(self.owed))

    def offer(self, entry: tuple) -> None:
        """An accepted input: lockstep steps a period with it, the other modes hold it."""
        if self.mode == "lockstep":
            self.owed.append(entry)
            self.between.wake.set()
        else:
            self.between.submit(lambda: self.take_input(*entry))

    def on_tick(self, now_ns: int, next_deadline_ns: int) -> None:
        self.between.drain()
        if self.stop_requested:
            return
        due = self.pacer.due(now_ns, next_deadline_ns)
        if self.input_age is not None:
            self.input_age(due)
        self.advance(due)

    def on_free_run(self) -> None:
        self.between.drain()
        if self.halted() or self.stop_requested:
            self._idle()
        else:
            self.advance(self.batch)

    def on_lockstep(self) -> None:
        self.between.drain()
        if not self.period_open and (not self.owed or self.halted() or self.stop_requested):
            self._idle()
            return
        if not self.period_open:
            self.take_input(*self.owed.popleft())
        self.period_open = self.advance(1) == 0 and not self.halted()   # unfinished: go on with it

    def _idle(self) -> None:
        self.between.wake.wait(0.1)
        self.between.wake.clear()
