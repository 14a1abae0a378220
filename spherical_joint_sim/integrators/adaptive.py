"""Adaptive event-driven methods: ``dop853``, ``dopri5`` (explicit) and ``rodas4`` (stiff).

Settings: ``solver.rtol``, ``solver.atol`` (error per component <= atol + rtol |y|),
``solver.time_step`` (first trial step only), ``solver.max_step`` (0 = bounded by the output
interval only). Contact onset/separation and the sign changes of the normal force are located
inside the step and the integration restarts there (``driver``), so no step straddles a switch.
"""
from __future__ import annotations

import numpy as np

from . import driver
from .base import IntegrationError, Method, register


class EventDriven(Method):
    """Common part: numba work arrays, settings, statistics, the fast path ``advance_many``."""

    scheme = -1

    def configure(self, scene):
        n = self.model.n_states
        if not hasattr(self, "_st"):
            self._st, self._cnt, self._W, self._piv, self._gs = driver.work_arrays(n)
            self._st[driver.S_H] = scene["solver.time_step"]
        self.rtol = scene["solver.rtol"]
        self.atol = scene["solver.atol"]
        self.max_step = scene["solver.max_step"]
        self._st[driver.S_RTOL] = self.rtol
        self._st[driver.S_ATOL] = self.atol
        self._st[driver.S_HMAX] = self.max_step
        self._st[driver.S_TLAST] = np.nan         # parameters changed: re-derive the mode

    def reset(self):
        del self._st                              # fresh work arrays: first trial step, mode unknown
        super().reset()

    @property
    def events(self) -> int:
        """Mode switches located so far (contact onsets, separations, force sign changes)."""
        return int(self._cnt[driver.C_EVENTS])

    def stats(self) -> dict:
        return {**super().stats(), "events": self.events}

    def _collect(self):
        c = self._cnt
        steps, evals, rej = int(c[driver.C_STEPS]), int(c[driver.C_EVALS]), int(c[driver.C_REJ])
        c[driver.C_STEPS] = c[driver.C_EVALS] = c[driver.C_REJ] = 0
        return steps, evals, rej

    def _check(self, status, t_from, t_to):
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
            f"(solver.rtol = {self.rtol:g}, solver.atol = {self.atol:g}); {self.diagnose()}")

    def _at_centre(self) -> bool:
        """The state sits at the socket centre with zero clearance (n = d/|d| undefined, eq. 3)."""
        y = self._W[driver.ROW_YLAST]
        return self.model.scene["joint.clearance"] == 0.0 and self.model.gap(self._st[driver.S_TLAST], y) < 1e-9

    def diagnose(self):
        if self._at_centre():
            return ("the ball is at the socket centre with joint.clearance = 0, where the contact "
                    "direction d/|d| (eq. 3) and the damping of eq. 1 jump; use solver.method: dop853 "
                    "or a joint.clearance > 0")
        return ("the contact is too stiff for this explicit method: use solver.method: rodas4 "
                "or relax solver.rtol" if self.scheme != driver.RODAS4 else
                "check joint.contact_stiffness / joint.contact_damping for extreme values")

    def _advance_impl(self, t, y, t_end):
        status = driver.drive(self.scheme, t, y, t_end, self.model.p, self.model.cfg,
                              self._st, self._cnt, self._W, self._piv, self._gs)
        counts = self._collect()
        if status != 0:
            self.steps += counts[0]
            self.rhs_evals += counts[1]
            self.rejected += counts[2]
        self._check(status, t, t_end)
        return counts

    def advance_many(self, k0, dt, y, n):
        Y = np.empty((n, y.size))
        status, done = driver.drive_many(self.scheme, int(k0), float(dt), y, Y, self.model.p,
                                         self.model.cfg, self._st, self._cnt, self._W, self._piv, self._gs)
        steps, evals, rej = self._collect()
        self.steps += steps
        self.rhs_evals += evals
        self.rejected += rej
        self._check(status, (k0 + done) * dt, (k0 + done + 1) * dt)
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
