"""The one progress bar of the package: a line on stderr, rewritten at most twice a second.

``simulate`` reports simulated seconds, ``sweep`` finished runs. By default silent unless the stream
is a terminal; ``enabled`` forces it on or off."""
from __future__ import annotations

import sys
import time


class ProgressBar:
    """``bar(done, total)`` redraws ``label [####      ] 40.0%  4/10 runs  1.2 s elapsed, ~1.8 s left``."""

    def __init__(self, label: str, unit: str = "s simulated", *, stream=None, enabled: bool | None = None,
                 min_interval: float = 0.5, digits: int = 3):
        self.label, self.unit, self.digits = label, unit, digits
        self.stream = stream if stream is not None else sys.stderr
        # None: only when the stream is a terminal
        self.enabled = (getattr(self.stream, "isatty", lambda: False)() if enabled is None else enabled)
        self.min_interval = min_interval
        self._start = time.perf_counter()
        self._last = 0.0

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < self.min_interval and done < total:
            return
        self._last = now
        frac = done / total if total else 1.0
        elapsed = now - self._start
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        d = self.digits
        self.stream.write(f"\r{self.label} [{'#' * int(30 * frac):<30}] {100 * frac:5.1f}%  "
                          f"{done:.{d}f}/{total:.{d}f} {self.unit}  {elapsed:.1f} s elapsed, ~{eta:.1f} s left")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()
