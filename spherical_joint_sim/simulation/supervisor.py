"""A run that does not give up on the first failure: the fault ladder, and run-time changes tried
on a copy of the run before they are applied (no rclpy; the node steps its run through this).

The ladder of :meth:`Supervisor.step`, each rung starting again from the state before the call
(``Simulation.step`` is all or nothing on failure):

1. a step the method cannot integrate is retried with the stiff method ``rodas4``, which stays for
   the rest of the run (until ``reset``); a ``DivergenceError`` skips this rung (a stiffer method
   does not bring a ball back), and so does a method's refusal before it evaluated the scene
   (``paper_euler`` above its stability limit: the user's method is not silently replaced);
2. with topic input, the input that failed is rejected: back to the last input that integrated,
   then zero;
3. the last run-time parameter change is rolled back (``on_rollback`` tells the owner of the
   parameters);
4. else the ERROR state: no samples until ``reset`` (a block that failed as a whole is first retried
   period by period, so its good periods are kept).

Samples with a non-finite number are never handed out (dropped and counted). Every event goes to
``on_fault`` as one line.

Run-time changes: ``check`` validates them against the scene they would make, ``trial`` runs them on
a fork of the run (``Simulation.fork``: state, data, method, excitation and friction streams, so
ARMA runs are tried too), ``queue`` hands them to the stepping thread, which applies them between
two steps (``apply_pending``), never during one.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import fields
from typing import Callable

import numpy as np

from ..core.parameters import ParameterError
from ..core.samples import Samples
from ..integrators import IntegrationError
from .runner import DivergenceError, Simulation

#: The method a failed step is retried with.
STIFF_METHOD = "rodas4"
#: A run-time change is first tried on a copy of the run for this many periods, within
#: ``TRIAL_SECONDS`` of wall time; 0 = no trial (a failure is then rolled back when the run meets it).
TRIAL_PERIODS = 20
TRIAL_SECONDS = 0.05
ZERO = (0.0, 0.0, 0.0)
FAULT_COUNTERS = ("stiff_fallbacks", "rejected_inputs", "rolled_back_changes", "non_finite_dropped")

_FIELDS = tuple(f.name for f in fields(Samples))


def finite_rows(samples: Samples) -> np.ndarray:
    """Per sample, whether every number of it is finite."""
    n = len(samples)
    values = np.concatenate([getattr(samples, name).reshape(n, -1) for name in _FIELDS], axis=1)
    return np.isfinite(values).all(axis=1)


def select_rows(samples: Samples, keep: np.ndarray) -> Samples:
    return Samples(**{name: getattr(samples, name)[keep] for name in _FIELDS})


def stiff_parameters(scene) -> str:
    """The scene's fastest time scales and the parameters behind them, shortest first, for a run
    that cannot keep up (rough figures): the contact period 2 pi sqrt(m / Kp) (eq. 1), the contact
    damping time m / Cp, and the friction's relaxation time v_reg / (kappa mu F), kappa = 1/m +
    R2^2 / I, at the force F = Ks A + m A w^2 that a harmonic excitation of amplitude A drives
    (else F = Ks delta)."""
    m, kp, cp = scene["ball.mass"], scene["joint.contact_stiffness"], scene["joint.contact_damping"]
    scales = []
    if kp > 0:
        scales.append((2 * math.pi * math.sqrt(m / kp), f"contact period 2 pi sqrt(m/Kp) = {{:.2g}} s "
                       f"(joint.contact_stiffness = {kp:g}, ball.mass = {m:g})"))
    if cp > 0 and scene["joint.contact_damping_ratio"] == 0:
        scales.append((m / cp, f"contact damping time m/Cp = {{:.2g}} s (joint.contact_damping = {cp:g})"))
    if scene.has_friction and scene["joint.friction_regularization"] > 0:
        harmonic = scene["excitation.source"] == "harmonic"
        a, w = scene["excitation.amplitude"], scene["excitation.frequency"]
        force = (scene["ball.link_stiffness"] * a + m * a * w * w if harmonic
                 else scene["ball.link_stiffness"] * scene["joint.clearance"])
        kappa = 1 / m + scene["joint.ball_radius"] ** 2 / scene["ball.inertia"]
        rate = kappa * scene["joint.friction_coefficient"] * force / scene["joint.friction_regularization"]
        if rate > 0:
            driver = f", excitation.amplitude = {a:g}" if harmonic else ""
            scales.append((1 / rate, f"friction relaxation v_reg/(kappa mu F) = {{:.2g}} s "
                           f"(joint.friction_regularization = {scene['joint.friction_regularization']:g}, "
                           f"joint.friction_coefficient = {scene['joint.friction_coefficient']:g}{driver})"))
    return "; ".join(text.format(t) for t, text in sorted(scales)) or "none found"


def _stiff(error: IntegrationError, sim: Simulation, evals_before: int) -> bool:
    """Whether a failure may be one the stiff method integrates: not a divergence (a stiffer method
    does not bring a ball back), not a refusal before the scene was evaluated (``paper_euler``
    above its stability limit), not the stiff method's own."""
    return (not isinstance(error, DivergenceError) and sim.method.rhs_evals > evals_before
            and sim.method.name != STIFF_METHOD)


class Supervisor:
    """Steps a ``Simulation`` through the fault ladder (module docstring); ``on_fault(text)`` gets
    each fault's line, ``on_rollback(values)`` the previous values of a change rolled back."""

    def __init__(self, sim: Simulation, on_fault: Callable[[str], None] = lambda text: None,
                 on_rollback: Callable[[dict], None] = lambda values: None):
        self.sim = sim
        self.on_fault, self.on_rollback = on_fault, on_rollback
        self.topic_input = sim.scene["excitation.source"] == "topic"
        self.faults = dict.fromkeys(FAULT_COUNTERS, 0)
        self.error: str | None = None            # the ERROR state's reason
        self.input = self.good_input = ZERO
        self.rollback: dict | None = None        # the previous values of the last change applied
        self._pending: dict = {}                 # accepted changes, applied between two steps
        self._lock = threading.Lock()            # guards _pending only (never held during a step)

    @property
    def on_stiff_fallback(self) -> bool:
        """The run went on with the stiff method after a failure (until ``reset``)."""
        return self.sim.method.name != self.sim.scene["solver.method"]

    # ---- run-time changes (any thread) -------------------------------------------------------------
    def check(self, changes: dict):
        """The scene ``changes`` would make after those still queued, or ParameterError."""
        with self._lock:
            merged = {**self._pending, **changes}
        return self.sim.check_update(merged)

    def trial(self, fork: Simulation, changes: dict, periods: int = TRIAL_PERIODS,
              seconds: float = TRIAL_SECONDS) -> None:
        """ParameterError when ``changes`` cannot be integrated: tried on ``fork`` (a copy of the run
        taken between two steps) for up to ``periods`` periods within ``seconds`` with the run's
        method; if that fails for stiffness, one period with the stiff method (the run falls back to
        it when it meets the same). A change whose periods do not finish in time is accepted."""
        with self._lock:
            merged = {**self._pending, **changes}
        if merged:
            fork.update(merged)
        since, deadline, evals = fork.t, time.monotonic() + seconds, fork.method.rhs_evals
        try:
            done = 0
            while done < periods and time.monotonic() < deadline:
                done += len(fork.step(periods - done, deadline))
            return
        except IntegrationError as exc:
            error = exc
        if _stiff(error, fork, evals):
            fork.use_method(STIFF_METHOD)
            try:
                fork.step(1, time.monotonic() + seconds)
                return
            except IntegrationError as exc:
                error = exc
        named = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
        raise ParameterError(f"{named} cannot be integrated (tried on a copy of the run from t = "
                             f"{since:.6g} s): {error}")

    def check_start(self, seconds: float = TRIAL_SECONDS) -> None:
        """ParameterError when the scene's method refuses the scene before evaluating it
        (``paper_euler`` above its stability limit), as ``simulate`` does: its first period on a
        fork. A scene that fails while it is integrated is left to the ladder."""
        fork = self.sim.fork()
        evals = fork.method.rhs_evals
        try:
            fork.step(1, time.monotonic() + seconds)
        except IntegrationError as exc:
            if fork.method.rhs_evals == evals:
                raise ParameterError(str(exc)) from None

    def queue(self, changes: dict) -> None:
        """Accepted changes, for the stepping thread's next ``apply_pending``."""
        with self._lock:
            self._pending.update(changes)

    # ---- the stepping thread -----------------------------------------------------------------------
    def apply_pending(self) -> dict:
        """Apply the queued changes (between two steps); returns them ({} when none)."""
        with self._lock:
            changes, self._pending = self._pending, {}
        if changes:
            self.rollback = {name: self.sim.scene[name] for name in changes}
            self.sim.update(changes)
        return changes

    def set_input(self, displacement) -> None:
        self.sim.set_input(displacement)
        self.input = tuple(displacement)

    def decay_input(self, periods: int) -> None:
        """Stale input: decays to zero (``Simulation.decay_input``), which is then the fallback."""
        self.sim.decay_input(periods)
        self.input = self.good_input = ZERO

    def reset(self) -> None:
        """t = 0 with the scene's own method; the ERROR state, the input and the counters cleared."""
        self.sim.reset()
        if self.on_stiff_fallback:
            self.sim.use_method(self.sim.scene["solver.method"])
        self.error, self.rollback = None, None
        self.input = self.good_input = ZERO
        self.faults = dict.fromkeys(FAULT_COUNTERS, 0)

    def step(self, n: int, deadline: float | None = None) -> Samples | None:
        """Up to ``n`` periods (fewer when ``deadline``, a ``time.monotonic()`` value, comes first)
        through the ladder; their finite samples, or None (none, or the ERROR state)."""
        if self.error is not None:
            return None
        samples = self._ladder(n, deadline)
        if samples is None or len(samples) == 0:
            return None
        ok = finite_rows(samples)
        if not ok.all():
            dropped = int((~ok).sum())
            self.faults["non_finite_dropped"] += dropped
            self._fault(f"{dropped} samples with non-finite numbers not published (from "
                        f"t = {samples.t[~ok][0]:.6g} s)")
            samples = select_rows(samples, ok) if ok.any() else None
        return samples

    def _fault(self, text: str) -> None:
        self.on_fault(text)

    def _stepped(self, samples: Samples) -> Samples:
        """A step that integrated: its input is the last good one."""
        self.good_input = self.input
        return samples

    def _ladder(self, n: int, deadline: float | None) -> Samples | None:
        evals = self.sim.method.rhs_evals
        try:
            return self._stepped(self.sim.step(n, deadline))
        except IntegrationError as exc:
            error = exc
        t = f"t = {self.sim.t:.6g} s"
        if _stiff(error, self.sim, evals):
            self.faults["stiff_fallbacks"] += 1
            self._fault(f"integration failed at {t} ({error}); retrying with the stiff method "
                        f"{STIFF_METHOD} for the rest of the run (reset returns to "
                        f"{self.sim.scene['solver.method']})")
            self.sim.use_method(STIFF_METHOD)
            try:
                return self._stepped(self.sim.step(n, deadline))
            except IntegrationError as exc:
                error = exc
        if self.topic_input and self.input != self.good_input:
            for fallback in dict.fromkeys((self.good_input, ZERO)):
                self.faults["rejected_inputs"] += 1
                self._fault(f"excitation input {self.input} rejected at {t}: it cannot be integrated "
                            f"({error}); input back to {fallback}")
                self.set_input(fallback)
                try:
                    return self._stepped(self.sim.step(n, deadline))
                except IntegrationError as exc:
                    error = exc
        if self.rollback:
            old, self.rollback = self.rollback, None
            self.faults["rolled_back_changes"] += 1
            self._fault(f"parameter change rolled back at {t}: it cannot be integrated ({error}); "
                        "back to " + ", ".join(f"{k}={v!r}" for k, v in old.items()))
            self.sim.update(old)
            self.on_rollback(old)
            try:
                return self._stepped(self.sim.step(n, deadline))
            except IntegrationError as exc:
                error = exc
        good = []                        # the periods of the block that do integrate, one by one
        if n > 1:
            for _ in range(n):
                try:
                    block = self.sim.step(1, deadline)
                except IntegrationError as exc:
                    error = exc
                    break
                if not len(block):       # stopped by the deadline: the block's failure stands (it
                    break                # would restart here, fresh, every call, never reaching it)
                good.append(block)
            if len(good) == n:           # (the block failed as a whole, its periods did not)
                return self._stepped(Samples.concatenate(good))
            t = f"t = {self.sim.t:.6g} s"
        self.error = (f"{'diverged' if isinstance(error, DivergenceError) else 'integration failed'} "
                      f"at {t}: {error}")
        self._fault(f"ERROR state: {self.error}; sample topics stopped (the last published sample "
                    "is the last good one), reset restarts the run")
        return Samples.concatenate(good) if good else None
