"""The paper's recursive algorithm (eq. 24): Z(n+1) = (A(n) Z(n) + V(n)) dt + Z(n).

With the coefficient matrices frozen over a step, A(n) Z(n) + V(n) is the state derivative at Z(n),
so eq. 24 is the forward Euler method with a fixed step ``solver.time_step`` (first order). The last
step before an output sample is shortened to land on it. It is the baseline, not the default: it
is only conditionally stable (lightly damped oscillations grow by sqrt(1 + (w h)^2) per step).
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..physics import truss_cell as tc
from .base import Method, register


@njit
def euler_advance(t, y, t_end, h, p, cfg, f):
    """Fixed steps of size h from t to t_end (eq. 24); returns the number of steps."""
    n = int(math.ceil((t_end - t) / h * (1.0 - 1e-12)))
    if n < 1:
        n = 1
    for k in range(n):
        tk = t + k * h
        hk = h if k < n - 1 else t_end - tk
        tc.rhs(tk, y, p, cfg, f)
        for i in range(y.shape[0]):
            y[i] += hk * f[i]
    return n


@register
class PaperEuler(Method):
    name = "paper_euler"
    order = 1
    description = "eq. 24, forward Euler with frozen coefficient matrices, fixed step solver.time_step"

    def configure(self, scene):
        self.h = scene["solver.time_step"]
        self._f = np.empty(self.model.n_states)

    def diagnose(self):
        p = self.model.p
        w = math.sqrt((p[tc.P_KP] + p[tc.P_KS]) / p[tc.P_M])
        return (f"solver.time_step = {self.h:.3g} s; contact frequency sqrt((Kp+Ks)/m) = {w:.4g} rad/s, "
                f"so steps well below 1/w = {1 / w:.3g} s are needed, or choose another solver.method")

    def _advance_impl(self, t, y, t_end):
        n = euler_advance(t, y, t_end, self.h, self.model.p, self.model.cfg, self._f)
        return n, n, 0
