"""Checks of the excitation input (``excitation`` topic), its staleness and its losses (no rclpy)."""
from __future__ import annotations

import math
import time
from collections import Counter

from ..interface import topics as T

#: frame_id values accepted on the excitation topic (displacement in world axes).
INPUT_FRAMES = ("", T.WORLD_FRAME, "base")
#: Never more than this [m], whatever the scene.
MAX_INPUT = 1.0
#: The drop limit is the held displacement at which the joint, at rest, would carry this
#: penetration (in clearances): see :func:`input_limit`.
MAX_STATIC_PENETRATION = 0.5
#: Clearance counted at least this much [m] (a zero-clearance joint still has a limit).
MIN_CLEARANCE = 1e-4


def input_limit(scene) -> float:
    """Largest accepted excitation displacement [m], from the scene.

    A displacement u held on the socket (or the base of a dynamic socket) pushes the ball through
    the contact against its link spring. At rest the ball sits where the link force balances the
    contact force F = Kp lambda^n at penetration lambda, so

        u = delta + lambda + F / Ks (+ F / K1 for a dynamic socket, whose link spring is in series).

    The limit is that u for lambda = ``MAX_STATIC_PENETRATION`` clearances: beyond it the contact
    law is used far outside its range (a penetration of the order of the clearance) and the
    regularised friction becomes so stiff that no method follows it at a useful speed. Default
    scene: delta 1 mm, Kp 5e5, Ks 1e4: 1 + 0.5 + 25 mm = 26.5 mm (at most ``MAX_INPUT``)."""
    delta = max(float(scene["joint.clearance"]), MIN_CLEARANCE)
    lam = MAX_STATIC_PENETRATION * delta
    kp = float(scene["joint.contact_stiffness"])
    exponent = float(scene["joint.contact_exponent"]) if scene["model.contact_law"] == "hunt_crossley" else 1.0
    force = kp * lam ** exponent
    compliance = 0.0
    for name in ("ball.link_stiffness",) + (("socket.link_stiffness",) if scene["socket.mode"] == "dynamic" else ()):
        k = float(scene[name])
        compliance += 1.0 / k if k > 0.0 else math.inf
    deflection = force * compliance if force > 0.0 else 0.0
    limit = delta + lam + deflection
    return min(MAX_INPUT, limit) if math.isfinite(limit) else MAX_INPUT


def input_problem(frame_id: str, u, limit: float, frames: tuple = INPUT_FRAMES) -> str | None:
    """Why an excitation message is refused, or None when it is accepted (``limit``: from
    :func:`input_limit`; ``frames``: the accepted frame ids, the node's world frame among them)."""
    if frame_id not in frames:
        return f"frame_id not one of {frames}"
    if not all(math.isfinite(c) for c in u):
        return "non-finite component"
    if math.sqrt(sum(c * c for c in u)) > limit:
        return f"magnitude above {limit:.3g} m"
    return None


class SequenceGaps:
    """Messages lost before the callback, from the publishers' sequence numbers (rmw message info
    ``publication_sequence_number``: 1, 2, 3 ... per publisher). A jump forward counts the messages
    skipped (a keep-last queue that overflowed, a best-effort loss); a number not above the last one
    is a new publisher or a restarted one (counted, no loss assumed). rmw does not give the
    publisher's id in the message info, so with several publishers on the topic at once their
    numbers interleave and the count is not reliable. Messages before the first one received are
    not counted (a node started after its publisher cannot tell them from lost ones): ``first`` is
    the first sequence number received from the current publisher."""

    def __init__(self):
        self.lost = 0
        self.restarts = 0
        self.unknown = 0             # messages without a sequence number (rmw without support)
        self.first: int | None = None
        self._last: int | None = None

    def seen(self, info) -> int:
        """Count one message's info (a dict or None); returns the messages lost just before it."""
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if seq is None or seq <= 0 or seq >= 2 ** 63:
            self.unknown += 1
            return 0
        last, self._last = self._last, seq
        if last is None:
            self.first = seq
            return 0
        if seq <= last:
            self.restarts += 1
            self.first = seq
            return 0
        gap = seq - last - 1
        self.lost += gap
        return gap


class InputWatch:
    """Accepted, dropped and lost input counts, and whether the input went stale."""

    def __init__(self):
        self.received = 0
        self.dropped: Counter[str] = Counter()
        self.gaps = SequenceGaps()
        self.last = time.monotonic()
        self.stale = False

    def restart(self) -> None:
        """A new run (reset): counts of accepted inputs and staleness start over."""
        self.received = 0
        self.last = time.monotonic()
        self.stale = False

    def take(self, info, frame_id: str, u, limit: float, frames: tuple, log) -> bool:
        """One message (``info``: its message info): the messages lost before it counted
        (``SequenceGaps``), then checked (``input_problem``); whether it is accepted. Losses,
        drops (at most once a second) and a resumed input are logged on ``log`` (an rclpy logger)."""
        lost = self.gaps.seen(info)
        if lost:
            log.warning(f"{lost} excitation messages lost before the callback (queue overflow); "
                        f"{self.lost} so far", throttle_duration_sec=1.0)
        reason = input_problem(frame_id, u, limit, frames)
        if reason is not None:
            self.dropped[reason] += 1
            log.warning(f"excitation message dropped: {reason} (frame_id {frame_id!r}, vector {u}); "
                        f"{self.dropped_total} dropped so far", throttle_duration_sec=1.0)
            return False
        if self.accepted():
            log.info("excitation input resumed")
        return True

    def stale_after(self, timeout: float, warn) -> bool:
        """Whether the input is stale (no message for ``timeout`` s); ``warn(text)`` the first time."""
        first = self.went_stale(timeout)
        if first:
            warn(f"no excitation message for {timeout:g} s: input decays to zero")
        return first is not None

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

    @property
    def lost(self) -> int:
        return self.gaps.lost
