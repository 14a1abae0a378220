"""Adaptive event-driven methods: ``dop853``, ``dopri5`` (explicit) and ``rodas4`` (stiff).

Settings: ``solver.rtol``, ``solver.atol`` (error per component <= atol + rtol |y|),
``solver.time_step`` (first trial step only), ``solver.max_step`` (0 = bounded by the output
interval only). Contact onset/separation and the sign changes of the normal force are located
inside the step and the integration restarts there (``driver``), so no step straddles a switch.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics import friction
from ..physics import truss_cell as tc
from . import driver
from .base import C_EVENTS, IntegrationError, Method, register


class EventDriven(Method):
    """Common part: numba work arrays, settings, statistics, the fast path ``advance_many``."""

    scheme = -1

    def configure(self, options):
        super().configure(options)
        if not hasattr(self, "_st"):
            self._st, self._W, self._piv, self._gs = driver.work_arrays(self.model.n_states)
            self._st[driver.S_H] = options.time_step
        self._st[driver.S_RTOL] = options.rtol
        self._st[driver.S_ATOL] = options.atol
        self._st[driver.S_HMAX] = options.max_step
        self._st[driver.S_TLAST] = np.nan         # parameters changed: re-derive the mode

    def reset(self):
        del self._st                              # fresh work arrays: first trial step, mode unknown
        super().reset()

    @property
    def events(self) -> int:
        """Mode switches located so far (contact onsets, separations, force sign changes)."""
        return int(self.counters[C_EVENTS])

    def stats(self) -> dict:
        return {**super().stats(), "events": self.events}

    def _check(self, status, t_from, t_to, data):
        if status == 0:
            return
        h = self._st[driver.S_H]
        reason = {1: f"the step size fell below 1e-14 s (last trial {h:.3g} s)",
                  2: "the state became non-finite",
                  3: f"more than {driver.MAX_STEPS} steps in one call",
                  4: f"{driver.STIFF_STEPS} consecutive steps were limited by stability, not accuracy "
                     f"(h = {h:.3g} s): the scene is stiff"}[status]
        raise IntegrationError(
            f"solver.method = {self.name!r}: {reason} between t = {t_from:.9g} s and {t_to:.9g} s "
            f"(solver.rtol = {self.options.rtol:g}, solver.atol = {self.options.atol:g}); {self.diagnose(data)}")

    def _at_centre(self, data) -> bool:
        """The state sits at the socket centre with zero clearance (n = d/|d| undefined, eq. 3)."""
        y = self._W[driver.ROW_YLAST]
        return (self.model.p[tc.P_DELTA] == 0.0 and data is not None
                and self.model.gap(self._st[driver.S_TLAST], y, data) < 1e-9)

    def diagnose(self, data=None):
        if self._at_centre(data):
            return ("the ball is at the socket centre with joint.clearance = 0, where the contact "
                    "direction d/|d| (eq. 3) and the damping of eq. 1 jump; use solver.method: dop853 "
                    "or a joint.clearance > 0")
        if self.scheme == driver.RODAS4:
            return "check joint.contact_stiffness / joint.contact_damping for extreme values"
        if self._friction_is_stiffer(data):
            return (f"the regularised friction is stiffer than the contact: joint.friction_regularization "
                    f"= {self.model.p[tc.P_VREG]:g} m/s; use one below {friction.STICK_SPEED:g} m/s (a stick "
                    "state instead of the creep through the regularisation; 0: the exact Coulomb law) or "
                    "solver.method: rodas4")
        return "the contact is too stiff for this explicit method: use solver.method: rodas4 or relax solver.rtol"

    def _friction_is_stiffer(self, data) -> bool:
        """At the last state: the regularised friction relaxes the slip faster than the contact
        spring oscillates (kappa mu |F_n| / v_reg > sqrt(Kp / m))."""
        if data is None:
            return False
        p, t, y = self.model.p, self._st[driver.S_TLAST], self._W[driver.ROW_YLAST]
        return tc.friction_relaxation_rate(t, y, p, data) > math.sqrt(p[tc.P_KP] / p[tc.P_M])

    def _advance_impl(self, t, y, t_end, data):
        status = driver.ENTRY[self.scheme][0](t, y, t_end, self.model.p, data,
                              self._st, self.counters, self._W, self._piv, self._gs)
        self._check(status, t, t_end, data)

    def advance_many(self, k0, dt, y, n, data):
        Y = np.empty((n, y.size))
        status, done = driver.ENTRY[self.scheme][1](int(k0), float(dt), y, Y, self.model.p, data,
                                         self._st, self.counters, self._W, self._piv,
                                         self._gs)
        self._check(status, (k0 + done) * dt, (k0 + done + 1) * dt, data)
        return Y


@register
class Dop853(EventDriven):
    name = "dop853"
    order = 8
    scheme = driver.DOP853
    description = "Dormand-Prince 8(5,3), adaptive, contact events located and restarted (default)"


@register
class Dopri5(EventDriven):
    name = "dopri5"
    order = 5
    scheme = driver.DOPRI5
    description = "Dormand-Prince 5(4), adaptive, contact events located and restarted"


@register
class Rodas4(EventDriven):
    name = "rodas4"
    order = 4
    scheme = driver.RODAS4
    description = "RODAS4 Rosenbrock (L-stable, finite-difference Jacobian), contact events, for stiff contact"


__all__ = ["Dop853", "Dopri5", "Rodas4", "IntegrationError"]
