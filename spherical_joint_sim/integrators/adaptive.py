"""Adaptive event-driven methods: ``dop853``, ``dopri5`` (explicit) and ``rodas4`` (stiff).

Settings: ``solver.rtol``, ``solver.atol`` (error per component <= atol + rtol |y|),
``solver.time_step`` (first trial step only), ``solver.max_step`` (0 = bounded by the output
interval only). Contact onset/separation and the sign changes of the normal force are located
inside the step and the integration restarts there (``driver``), so no step straddles a switch.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..core.scene import PENETRATION_LIMIT_CLEARANCES
from ..physics import friction
from ..physics import truss_cell as tc
from . import driver
from .base import C_EVENTS, IntegrationError, Method, past


#: A penetration of this many clearances (or 1 um at zero clearance) is no contact a law describes:
#: a failure there is blamed on what drives the ball that deep, not on the method.
DEEP_PENETRATION = 5.0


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
        st = self._st
        h = st[driver.S_H]
        reason = {1: f"the step size fell below 1e-14 s (last trial {h:.3g} s)",
                  2: "the state became non-finite",
                  3: f"more than {driver.MAX_STEPS} steps in one interval",
                  4: f"most of the last {driver.STIFF_STEPS} steps were limited by stability, not accuracy "
                     f"(h = {h:.3g} s): the scene is stiff",
                  driver.COLLAPSED: f"the steps collapsed: {st[driver.S_STEPS]:.0f} steps took it "
                     f"{st[driver.S_TLAST] - st[driver.S_T0]:.3g} s (each {(st[driver.S_TLAST] - st[driver.S_T0]) / max(st[driver.S_STEPS], 1.0):.2g} s "
                     f"on average, over 1e8 steps per simulated second)"}[status]
        raise IntegrationError(
            f"solver.method = {self.name!r}: {reason} between t = {t_from:.9g} s and {t_to:.9g} s "
            f"(solver.rtol = {self.options.rtol:g}, solver.atol = {self.options.atol:g}); {self.diagnose(data, status)}")

    def _last_gap(self, data) -> float:
        """lambda at the last state (eq. 5)."""
        return self.model.gap(self._st[driver.S_TLAST], self._W[driver.ROW_YLAST], data)

    def _at_centre(self, data) -> bool:
        """The state sits at the socket centre with zero clearance (n = d/|d| undefined, eq. 3)."""
        return self.model.p[tc.P_DELTA] == 0.0 and data is not None and self._last_gap(data) < 1e-9

    def _drivers(self, data) -> str:
        """What pushes the ball that deep: the harmonic excitation, the initial state."""
        delta = max(self.model.p[tc.P_DELTA], 1e-12)
        named = []                                       # (clearances, text), the largest first
        amplitude, w = float(np.linalg.norm(data[tc.D_EXA:tc.D_EXA + 3])), data[tc.D_EXW]
        if amplitude > delta:
            named.append((amplitude / delta, f"excitation.amplitude = {amplitude:.3g} m ({amplitude / delta:.3g} "
                          f"clearances; peak acceleration A w^2 = {amplitude * w * w:.3g} m/s^2 at "
                          f"excitation.frequency = {w:.4g} rad/s)"))
        y0 = self.model.initial_state()
        r0 = float(np.linalg.norm(y0[self.model.layout.r2]))
        if r0 > delta:
            named.append((r0 / delta, f"ball.initial_position at {r0:.3g} m from the socket centre "
                                      f"({r0 / delta:.3g} clearances)"))
        v0 = float(np.linalg.norm(y0[self.model.layout.v2]))
        if v0 > 0.0:
            named.append((0.0, f"ball.initial_velocity {v0:.3g} m/s"))
        p = self.model.p
        spin = float(np.linalg.norm(p[tc.P_W1:tc.P_W1 + 3]))
        if spin * p[tc.P_R2] > 1.0 or (spin > 0.0 and p[tc.P_FRICTION] == friction.PAPER):
            pumps = ", which the printed friction law (model.friction: paper) can turn into translation" \
                if p[tc.P_FRICTION] == friction.PAPER else ""
            named.append((np.inf if pumps else 0.0, f"socket.angular_velocity of {spin:.3g} rad/s (surface "
                          f"speed {spin * p[tc.P_R2]:.3g} m/s{pumps})"))
        named.sort(key=lambda item: -item[0])
        return "; ".join(text for _, text in named) if named else "the excitation or the initial state"

    def _contact_rates(self) -> str:
        """The contact's own rates, with the parameters behind them."""
        p = self.model.p
        kp, mc = p[tc.P_KP] * (1.0 + p[tc.P_KVAR]), p[tc.P_MC]
        cp = p[tc.P_CP] if p[tc.P_ZETA] == 0.0 else 2.0 * p[tc.P_ZETA] * math.sqrt(kp * mc)
        damping = ("joint.contact_damping" if p[tc.P_ZETA] == 0.0 else
                   f"joint.contact_damping_ratio = {p[tc.P_ZETA]:g}")
        return (f"the contact oscillates at sqrt(Kp/m) = {math.sqrt(kp / mc):.3g} rad/s (joint.contact_stiffness = "
                f"{p[tc.P_KP]:.3g} N/m, ball.mass = {p[tc.P_M]:.3g} kg) and damps at Cp/m = {cp / mc:.3g} 1/s "
                f"({damping}: Cp = {cp:.3g} N s/m), with joint.clearance = {p[tc.P_DELTA]:.3g} m")

    def diagnose(self, data=None, status=None):
        if self._at_centre(data):
            return ("the ball is at the socket centre with joint.clearance = 0, where the contact "
                    "direction d/|d| (eq. 3) and the damping of eq. 1 jump; use solver.method: dop853 "
                    "or a joint.clearance > 0")
        p = self.model.p
        if data is not None:
            lam, delta = self._last_gap(data), p[tc.P_DELTA]
            if lam > DEEP_PENETRATION * max(delta, 1e-6):
                diverged = "the run diverged: " if lam > max(PENETRATION_LIMIT_CLEARANCES * delta, p[tc.P_R2]) else ""
                return (f"{diverged}the ball is {lam:.3g} m into the socket wall ({lam / max(delta, 1e-12):.3g} clearances, "
                        f"F_n ~ {p[tc.P_KP] * lam:.3g} N): the contact law is far outside its range; it is driven "
                        f"there by {self._drivers(data)}")
        if status == driver.COLLAPSED:
            stiffer = (" (the regularised friction relaxes slips faster still: joint.friction_regularization = "
                       f"{p[tc.P_VREG]:g} m/s)") if self._friction_is_stiffer(data) else ""
            return (f"{self._contact_rates()}{stiffer}: resolving that takes steps near 1/rate with any method; "
                    "a softer contact (joint.contact_stiffness), more damping or a larger joint.clearance make "
                    "the scene affordable")
        if self.scheme == driver.RODAS4:
            return f"{self._contact_rates()}: check them for extreme values"
        if self._friction_is_stiffer(data):
            return (f"the regularised friction is stiffer than the contact: joint.friction_regularization "
                    f"= {self.model.p[tc.P_VREG]:g} m/s; use one below {friction.STICK_SPEED:g} m/s (a stick "
                    "state instead of the creep through the regularisation; 0: the exact Coulomb law) or "
                    "solver.method: rodas4")
        return (f"{self._contact_rates()}: too stiff for this explicit method; use solver.method: rodas4 "
                "(stiff damping), a softer or better damped contact, or relax solver.rtol")

    def _friction_is_stiffer(self, data) -> bool:
        """At the last state: the regularised friction relaxes the slip faster than the contact
        spring oscillates (kappa mu |F_n| / v_reg > sqrt(Kp / m))."""
        if data is None:
            return False
        p, t, y = self.model.p, self._st[driver.S_TLAST], self._W[driver.ROW_YLAST]
        return tc.friction_relaxation_rate(t, y, p, data) > math.sqrt(p[tc.P_KP] / p[tc.P_M])

    def _sliced(self, call):
        """One bounded call into the compiled loop (``driver``'s work budget); its status."""
        st = self._st
        st[driver.S_WORK] = 0.0
        st[driver.S_BUDGET] = self.slices.budget
        t0 = time.perf_counter()
        status = call()
        if status == driver.INTERRUPTED:
            self.slices.used_all(time.perf_counter() - t0)
        return status

    def _advance_impl(self, t, y, t_end, data, deadline):
        drive, p, st = driver.ENTRY[self.scheme][0], self.model.p, self._st
        t_from = t
        while True:
            status = self._sliced(lambda: drive(t, y, t_end, p, data, st, self.counters, self._W,
                                                self._piv, self._gs))
            if status != driver.INTERRUPTED:
                self._check(status, t_from, t_end, data)
                return True
            t = st[driver.S_TLAST]                # the interrupted call goes on from here, exactly
            if past(deadline):
                self.stopped_at = t
                return False

    def advance_many(self, k0, dt, y, n, data, deadline=None):
        Y = np.empty((n, y.size))
        drive_many, p, st = driver.ENTRY[self.scheme][1], self.model.p, self._st
        self.stopped_at = None
        done = 0
        while done < n:
            status, more = self._sliced(lambda: drive_many(int(k0 + done), float(dt), y, Y[done:], p, data, st,
                                                           self.counters, self._W, self._piv, self._gs))
            done += more
            if status != driver.INTERRUPTED:
                self._check(status, (k0 + done) * dt, (k0 + done + 1) * dt, data)
                continue
            # interval k0 + done was interrupted: finish it (exactly) before the next block call
            if past(deadline):
                self.stopped_at = st[driver.S_TLAST]
                return Y[:done]
            if not self._advance_impl(st[driver.S_TLAST], y, (k0 + done + 1) * dt, data, deadline):
                return Y[:done]
            Y[done] = y
            done += 1
        return Y


class Dop853(EventDriven):
    name = "dop853"
    order = 8
    scheme = driver.DOP853
    description = "Dormand-Prince 8(5,3), adaptive, contact events located and restarted (default)"


class Dopri5(EventDriven):
    name = "dopri5"
    order = 5
    scheme = driver.DOPRI5
    description = "Dormand-Prince 5(4), adaptive, contact events located and restarted"


class Rodas4(EventDriven):
    name = "rodas4"
    order = 4
    scheme = driver.RODAS4
    description = "RODAS4 Rosenbrock (L-stable, finite-difference Jacobian), contact events, for stiff contact"


__all__ = ["Dop853", "Dopri5", "Rodas4", "IntegrationError"]
