"""Pacing: how many periods a tick advances, and the timing statistics of the ticks (no rclpy).

* Real time (``node.realtime: true``): a steady-clock timer at ``node.rate`` on an absolute
  schedule; one period per tick when on time, missed deadlines caught up (counted as overruns) up to
  ``MAX_CATCH_UP`` s, beyond that dropped (simulated time then falls behind the wall clock).
* Free run: batches of ``FREE_RUN_BATCH_SECONDS`` of periods, as fast as possible, for
  ``FREE_RUN_SLICE`` s of wall time per callback.
"""
from __future__ import annotations

from collections import deque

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


def free_run_batch(dt: float) -> int:
    return max(1, int(round(FREE_RUN_BATCH_SECONDS / dt)))


class RealTimePacer:
    """The real-time schedule of one run: periods due per tick, overruns, lost periods, jitter."""

    def __init__(self, dt: float):
        self.period_ns = int(round(dt * 1e9))
        self.max_catch_up = max(1, int(round(MAX_CATCH_UP / dt)))
        window = max(2, int(WINDOW_SECONDS / dt))
        self.intervals: deque[int] = deque(maxlen=window)
        self.lateness: deque[int] = deque(maxlen=window)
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
        dev = np.abs(np.asarray(self.intervals, dtype=np.int64) - self.period_ns)
        return float(np.percentile(dev, 99)) * 1e-9

    def latency_p99(self) -> float | None:
        """99th percentile of how late a tick ran after its deadline [s] (None before the first)."""
        return float(np.percentile(self.lateness, 99)) * 1e-9 if self.lateness else None
