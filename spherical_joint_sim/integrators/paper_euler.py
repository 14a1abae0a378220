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

import numpy as np

from ..core.jit import njit
from ..physics import truss_cell as tc
from .base import C_EVALS, C_STEPS, IntegrationError, Method, register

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


@njit
def euler_advance(t, y, t_end, h, p, data, f):
    """Fixed steps of size h from t to t_end (eq. 24); returns the number of steps."""
    n = int(math.ceil((t_end - t) / h * (1.0 - 1e-12)))
    if n < 1:
        n = 1
    tc.set_phase_reference(t, data)
    for k in range(n):
        tk = t + k * h
        hk = h if k < n - 1 else t_end - tk
        tc.rhs(tk, y, p, data, f)
        for i in range(y.shape[0]):
            y[i] += hk * f[i]
    return n


@njit
def euler_many(k0, dt, y, Y, h, p, data, f):
    """Y[i] = state at (k0 + 1 + i) dt; returns the number of steps."""
    n = 0
    for i in range(Y.shape[0]):
        n += euler_advance((k0 + i) * dt, y, (k0 + 1 + i) * dt, h, p, data, f)
        for j in range(y.shape[0]):
            Y[i, j] = y[j]
    return n


@register
class PaperEuler(Method):
    name = "paper_euler"
    order = 1
    description = "eq. 24, forward Euler with frozen coefficient matrices, fixed step solver.time_step"

    def configure(self, options):
        super().configure(options)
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

    def advance_many(self, k0, dt, y, n, data):
        if self._unstable:
            raise IntegrationError(self._unstable)
        Y = np.empty((n, y.size))
        steps = euler_many(int(k0), float(dt), y, Y, self.h, self.model.p, data, self._f)
        self.counters[C_STEPS] += steps
        self.counters[C_EVALS] += steps
        if not np.all(np.isfinite(Y)):
            raise IntegrationError(f"solver.method = 'paper_euler': the state became non-finite after "
                                   f"t = {k0 * dt:.9g} s ({self.diagnose()})")
        return Y

    def _advance_impl(self, t, y, t_end, data):
        if self._unstable:
            raise IntegrationError(self._unstable)
        n = euler_advance(t, y, t_end, self.h, self.model.p, data, self._f)
        self.counters[C_STEPS] += n
        self.counters[C_EVALS] += n
        if not np.all(np.isfinite(y)):
            raise IntegrationError(f"solver.method = 'paper_euler': the state became non-finite between "
                                   f"t = {t:.9g} s and {t_end:.9g} s ({self.diagnose()})")
