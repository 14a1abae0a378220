"""Checks of the excitation input (``excitation`` topic) and its staleness (no rclpy)."""
from __future__ import annotations

import math
import time
from collections import Counter

from ..interface import topics as T

#: frame_id values accepted on the excitation topic (displacement in world axes).
INPUT_FRAMES = ("", T.WORLD_FRAME, "base")
#: Largest accepted excitation displacement: min(1 m, 100 x clearance) (1 m when clearance is 0).
MAX_INPUT = 1.0
MAX_INPUT_CLEARANCES = 100.0


def input_problem(frame_id: str, u, clearance: float) -> str | None:
    """Why an excitation message is refused, or None when it is accepted."""
    if frame_id not in INPUT_FRAMES:
        return f"frame_id not one of {INPUT_FRAMES}"
    if not all(math.isfinite(c) for c in u):
        return "non-finite component"
    limit = min(MAX_INPUT, MAX_INPUT_CLEARANCES * clearance) if clearance > 0 else MAX_INPUT
    if math.sqrt(sum(c * c for c in u)) > limit:
        return f"magnitude above {limit:g} m"
    return None


class InputWatch:
    """Accepted and dropped input counts, and whether the input went stale (none for a timeout)."""

    def __init__(self):
        self.received = 0
        self.dropped: Counter[str] = Counter()
        self.last = time.monotonic()
        self.stale = False

    def restart(self) -> None:
        """A new run (reset): counts of accepted inputs and staleness start over."""
        self.received = 0
        self.last = time.monotonic()
        self.stale = False

    def accepted(self) -> bool:
        """Count an accepted message; True when it ends a stale period."""
        self.received += 1
        self.last = time.monotonic()
        resumed, self.stale = self.stale, False
        return resumed

    def went_stale(self, timeout: float) -> bool | None:
        """None while fresh; True the first time it is older than ``timeout`` s, False after."""
        if time.monotonic() - self.last <= timeout:
            return None
        first, self.stale = not self.stale, True
        return first

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())
