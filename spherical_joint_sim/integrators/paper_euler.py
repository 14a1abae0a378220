"""The paper's recursive algorithm (eq. 24): Z(n+1) = (A(n) Z(n) + V(n)) dt + Z(n).

With the coefficient matrices frozen over a step, A(n) Z(n) + V(n) is the state derivative at Z(n),
so eq. 24 is the forward Euler method with a fixed step ``solver.time_step`` (first order). The last
step before an output sample is shortened to land on it. It is the baseline, not the default: it
is only conditionally stable. On m x'' + c x' + k x = 0 one step multiplies the amplitude by
|1 + h lambda|, which is < 1 only for h < c / k (underdamped) or h < 2 / |lambda_max| (overdamped).
Before integrating, the link (Ks, Cs) and the contact (Ks + Kp, Cs + Cp; dynamic socket also
K1 + Kp, C1 + Cp) are checked: a step whose oscillation grows by more than ``MAX_GROWTH`` (1 %)
per half period raises ``IntegrationError`` naming the largest stable step (|1 + h lambda| = 1).
Undamped cells (c = 0, unstable for every h) stay usable at small steps, where the gain per
contact is tiny (friction's regularisation and the Hunt-Crossley damping are not in this check).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..core.jit import njit
from ..core.parameters import ParameterError
from ..physics import friction
from ..physics import truss_cell as tc
from .base import C_EVALS, C_STEPS, IntegrationError, Method, past

MAX_GROWTH = 1.01       # amplitude factor per half period above which a step is refused


def amplification(h, m, k, c):
    """|1 + h lambda| of forward Euler on m x'' + c x' + k x = 0 (the worse eigenvalue)."""
    lam = np.roots([m, c, k]) if k > 0 else np.array([-c / m, 0.0])
    return float(np.max(np.abs(1.0 + h * lam)))


def stable_step(m, k, c):
    """Largest h with |1 + h lambda| <= 1 for both eigenvalues (c/k when underdamped)."""
    if k <= 0.0:
        return 2.0 * m / c if c > 0 else math.inf
    if c * c < 4.0 * m * k:
        return c / k
    return 2.0 / float(np.max(np.abs(np.roots([m, c, k]))))


def growth_per_half_period(h, m, k, c):
    """Amplitude factor of Euler over pi / omega (one contact, or half a link period)."""
    if k <= 0.0:
        return 1.0
    n = math.pi / (math.sqrt(k / m) * h)
    return amplification(h, m, k, c) ** max(n, 1.0)


@njit(nogil=True)
def euler_advance(t, y, t_end, h, p, data, f, k_start, budget):
    """Fixed steps of size h from t to t_end (eq. 24), steps k_start.. of the interval, at most
    ``budget`` of them (<= 0: all); returns (steps done so far, steps of the interval). Step k starts
    at t + k h, so an interval done in pieces gives the numbers of one done at once."""
    n = int(math.ceil((t_end - t) / h * (1.0 - 1e-12)))
    if n < 1:
        n = 1
    if k_start == 0:
        tc.set_phase_reference(t, data)
    stop = n if budget <= 0 else min(n, k_start + budget)
    for k in range(k_start, stop):
        tk = t + k * h
        hk = h if k < n - 1 else t_end - tk
        tc.rhs(tk, y, p, data, f)
        for i in range(y.shape[0]):
            y[i] += hk * f[i]
    return stop, n


@njit(nogil=True)
def euler_many(k0, dt, y, Y, h, p, data, f, budget):
    """Y[i] = state at (k0 + 1 + i) dt, at most ``budget`` steps in all (<= 0: no bound); returns
    (intervals done, steps done in the next one when the budget ended inside it, steps in all)."""
    steps = 0
    for i in range(Y.shape[0]):
        left = budget - steps
        if budget > 0 and left <= 0:
            return i, 0, steps
        k, n = euler_advance((k0 + i) * dt, y, (k0 + 1 + i) * dt, h, p, data, f, 0, left if budget > 0 else 0)
        steps += k
        if k < n:
            return i, k, steps
        for j in range(y.shape[0]):
            Y[i, j] = y[j]
    return Y.shape[0], 0, steps


class PaperEuler(Method):
    name = "paper_euler"
    order = 1
    description = "eq. 24, forward Euler with frozen coefficient matrices, fixed step solver.time_step"
    locates_events = False


    def configure(self, options):
        p = self.model.p
        if tc.has_stick_state(p) and p[tc.P_ROT] != 0.0:
            from . import METHODS
            located = ", ".join(name for name, cls in METHODS.items() if cls.locates_events)
            raise ParameterError(
                f"joint.friction_regularization = {p[tc.P_VREG]!r} (below {friction.STICK_SPEED:g} m/s: "
                f"the Coulomb law with a stick state) needs a method that locates stick and slip as events: "
                f"solver.method {located}, not paper_euler")
        super().configure(options)
        self._resume = None          # (t stopped at, its t_end, the interval's start, steps done)
        self.h = options.time_step
        self._f = np.empty(self.model.n_states)
        self.oscillators = self._oscillators()
        self.largest_stable_step = min(stable_step(*o[1:]) for o in self.oscillators)
        self._unstable = self._stability_message()

    def _oscillators(self):
        """(name, m, k, c) of the linear oscillations eq. 24 must keep stable."""
        p = self.model.p
        kp = p[tc.P_KP] * (1.0 + p[tc.P_KVAR])                 # the stiffest contact direction
        cp = p[tc.P_CP] if p[tc.P_ZETA] == 0.0 else 2.0 * p[tc.P_ZETA] * math.sqrt(kp * p[tc.P_MC])
        out = [("link", p[tc.P_M], p[tc.P_KS], p[tc.P_CS]),
               ("contact", p[tc.P_M], p[tc.P_KS] + kp, p[tc.P_CS] + cp)]
        if self.model.layout.dynamic:
            out += [("socket link", p[tc.P_M1], p[tc.P_K1], p[tc.P_C1]),
                    ("socket contact", p[tc.P_M1], p[tc.P_K1] + kp, p[tc.P_C1] + cp)]
        return out

    def _stability_message(self):
        """The error text when solver.time_step is unstable for one of the oscillators, else ''."""
        for name, m, k, c in self.oscillators:
            g = growth_per_half_period(self.h, m, k, c)
            if g > MAX_GROWTH:
                return (
                    f"solver.method = 'paper_euler': solver.time_step = {self.h:.3g} s is above the stability "
                    f"limit of eq. 24 (forward Euler): the {name} oscillation (m = {m:.3g} kg, k = {k:.3g} N/m, "
                    f"c = {c:.3g} N s/m) grows x{g:.3g} per half period. The largest stable step is "
                    f"{self.largest_stable_step:.3g} s; reduce solver.time_step or use solver.method: dop853")
        return ""

    def diagnose(self, data=None):
        p = self.model.p
        w = math.sqrt((p[tc.P_KP] + p[tc.P_KS]) / p[tc.P_M])
        return (f"solver.time_step = {self.h:.3g} s; contact frequency sqrt((Kp+Ks)/m) = {w:.4g} rad/s, "
                f"so steps well below 1/w = {1 / w:.3g} s are needed, or choose another solver.method")

    def _count(self, steps: int) -> None:
        self.counters[C_STEPS] += steps
        self.counters[C_EVALS] += steps

    def _finite(self, values, t_from: float, t_to: float) -> None:
        if not np.all(np.isfinite(values)):
            raise IntegrationError(f"solver.method = 'paper_euler': the state became non-finite between "
                                   f"t = {t_from:.9g} s and {t_to:.9g} s ({self.diagnose()})")

    def advance_many(self, k0, dt, y, n, data, deadline=None):
        if self._unstable:
            raise IntegrationError(self._unstable)
        Y = np.empty((n, y.size))
        self.stopped_at = None
        done = 0
        while done < n:
            t0 = time.perf_counter()
            intervals, k, steps = euler_many(int(k0 + done), float(dt), y, Y[done:], self.h, self.model.p, data,
                                             self._f, self.slices.budget)
            self._count(steps)
            self._finite(Y[done:done + intervals], (k0 + done) * dt, (k0 + done + intervals) * dt)
            done += intervals
            if done == n:
                break
            self.slices.used_all(time.perf_counter() - t0)
            if k > 0:                              # interval k0 + done stopped after k steps
                start, end = (k0 + done) * dt, (k0 + done + 1) * dt
                self._resume = (start + k * self.h, end, start, k)
                if past(deadline):
                    self.stopped_at = self._resume[0]
                    return Y[:done]
                if not self._advance_impl(self._resume[0], y, end, data, deadline):
                    return Y[:done]
                Y[done] = y
                done += 1
            elif past(deadline):
                return Y[:done]
        return Y

    def _advance_impl(self, t, y, t_end, data, deadline):
        if self._unstable:
            raise IntegrationError(self._unstable)
        resume, self._resume = self._resume, None
        start, k = (resume[2], resume[3]) if resume is not None and resume[:2] == (t, t_end) else (t, 0)
        while True:
            t0 = time.perf_counter()
            k_new, n = euler_advance(start, y, t_end, self.h, self.model.p, data, self._f, k,
                                     self.slices.budget)
            self._count(k_new - k)
            self._finite(y, t, t_end)
            if k_new >= n:
                return True
            self.slices.used_all(time.perf_counter() - t0)
            k = k_new
            if past(deadline):
                self._resume = (start + k * self.h, t_end, start, k)
                self.stopped_at = self._resume[0]
                return False
