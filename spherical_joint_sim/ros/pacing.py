"""Pacing: how many periods a tick advances, the timing statistics of the ticks, and the thread
that paces real time (no rclpy).

* Real time (``node.realtime: true``): a dedicated thread (:class:`PacingThread`) on an absolute
  schedule of the monotonic clock: it sleeps until the deadline (under a real-time scheduling
  policy: until ``SPIN_BEFORE`` s before it, then spins on the clock) and ticks; one period per
  tick when on time, missed
  deadlines caught up (counted as overruns) up to ``MAX_CATCH_UP`` s, beyond that dropped
  (simulated time then falls behind the wall clock).
* Free run: batches of ``FREE_RUN_BATCH_SECONDS`` of periods, as fast as possible, for
  ``FREE_RUN_SLICE`` s of wall time per callback.
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np

#: Free run: periods advanced per batch (each period is still one step; /clock once per batch).
FREE_RUN_BATCH_SECONDS = 0.05
#: Free run: batches follow each other in one callback for this much wall time [s] before the
#: executor serves services, parameters and diagnostics (its wait costs ~0.1-0.3 ms per callback).
FREE_RUN_SLICE = 0.01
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
#: Real time: a pacing thread that is behind sleeps this long between ticks [s] (without it, it
#: would take the node's lock back at once and starve diagnostics and services).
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


class PacingThread:
    """Calls ``tick(now_ns, next_deadline_ns)`` once per ``period_ns`` on an absolute schedule of
    the monotonic clock (``time.monotonic_ns``, the steady clock): sleeps until ``spin`` s before
    the deadline (0 unless the thread runs under SCHED_FIFO or SCHED_RR, e.g. the process started
    with ``chrt -f``: ``realtime_policy``), spins until it, ticks. A tick that ends after one or
    more deadlines goes on at once with the next deadline after now (``RealTimePacer.due`` counts
    what was missed). A tick's exception stops the thread and is handed to ``on_error``."""

    def __init__(self, period_ns: int, tick, on_error, spin: float = SPIN_BEFORE):
        self.period_ns = int(period_ns)
        self.spin = spin
        self.spin_ns = 0                         # set in the thread from its scheduling policy
        self.realtime_policy = False
        self._tick, self._on_error = tick, on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pacing", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop after the running tick (never cuts one in half) and wait for it."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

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
                    sleep(YIELD)                 # the waiting executor callbacks take the lock
        except BaseException as exc:             # noqa: BLE001 - handed to the node's main thread
            self._on_error(exc)
