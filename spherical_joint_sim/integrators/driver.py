"""The event-driven adaptive loop (numba): step in a held mode, locate the switch, restart there.

Per step: an embedded step of the chosen scheme on the mode-held field (``switched.rhs_mode``);
rejected (error norm > 1) -> smaller step; accepted -> ``events.locate`` on the step's interpolant,
for every joint of the truss; the earliest switch of any joint at theta -> the step is redone to
t + theta h (full order, or the method's dense output), that joint's mode flips there and
integration restarts with a fresh derivative. Output times are hit exactly (the last step before
t_end is shortened). ``drive_many`` runs n output intervals in one call.

Arrays shared with the Python side (one set per method instance):
  st    float64[ST_SIZE]: h (proposed next step), rtol, atol, max_step (0 = none), t of the last
                   return (the modes are reused when the caller hands back that state), the work
                   count and budget, and an interrupted call's loop state (S_RESUME ...)
  modes float64[N, N_MODES]: per joint, the held contact signs and friction mode (``switched.M_*``)
                   and what the loop keeps per joint: the first step of its last visit out of / in
                   contact (the first trial after its switch), its zero-length-event counters, the
                   friction margin at the step's start and at its end
  cnt   int64[N_COUNTERS]: the method's counters (``base.C_*``: steps, rhs evaluations, rejected
                   steps, events, status, Jacobian valid), incremented in place
  W     float64[W_ROWS, n]: stages, f0, ytmp, ynew, fnew, yint, ylast, ft, h|lambda|, the dense output
                   (the ROW_* constants below); JM: RODAS4's J and factorised matrix, dense for one
                   joint, banded for a truss (``rosenbrock``; ``band`` its (kl, ku), (-1, -1) dense)
  piv   int64[n];  gs float64[N, 3, NS + 1]: ``events.locate``'s scratch and each joint's switching
                   values at the step ends
Status: 0 ok, 1 step size underflow, 2 non-finite state, 3 too many steps, 4 too stiff for an
explicit scheme (most of the last ~STIFF_STEPS accepted steps limited by stability, not accuracy),
6 the steps collapsed (after COLLAPSE_STEPS trial steps in one interval their mean is below
COLLAPSE_STEP: a run that would take hours), 5 interrupted: the work budget ``st[S_BUDGET]`` (trial
steps counted in ``st[S_WORK]``) ran out. An interrupted call saves its whole loop state in ``st``
and ``modes`` (and keeps f0 and the event scratch), so the next call for the same t_end from the
state it left continues exactly where it stopped: the numbers do not depend on where or how often a
run is interrupted (tested). Python returns to the interpreter between the calls (signals,
deadlines); the entry points release the GIL.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jit import literally, njit, switch_on_literal
from ..physics import truss_cell as tc
from ..physics.layout import L_NTRANS, L_OFF
from .base import C_EVALS, C_EVENTS, C_JAC, C_REJ, C_STATUS, C_STEPS
from .events import DENSE_DOP853, DENSE_DOPRI5, HERMITE, NS, interpolate, locate, refine
from .explicit_rk import dop853_dense_prepare, dop853_step, dopri5_dense_prepare, dopri5_step
from .friction_events import (enter_friction_mode, friction_margin, friction_mode_after, locate_friction,
                              settle_friction_mode, watches_friction)
from .rosenbrock import rodas4_step
from .switched import M_FMODE, M_SL, M_SP, contact_on, monitors_phi, rhs_mode, signs_of, switching

DOP853, DOPRI5, RODAS4 = 0, 1, 2
ERROR_EXPONENT = np.array([-1.0 / 8.0, -1.0 / 5.0, -1.0 / 4.0])   # -1 / (error order + 1)
STIFF_BOUND = np.array([6.1, 3.3, np.inf])                        # h |lambda| at the stability boundary
STIFF_STEPS = 1000                 # steps of the running share of stability-limited steps (status 4 above 1/2)
MAX_STEPS = 50_000_000
COLLAPSE_STEPS = 200_000           # trial steps in one interval after which their mean step is checked:
COLLAPSE_STEP = 1e-8               # [s] below this a run needs > 1e8 steps per simulated second (status 6)
PI_BETA = 0.04                                                    # 0: plain I controller
S_H, S_RTOL, S_ATOL, S_HMAX, S_TLAST = 0, 1, 2, 3, 6
S_WORK, S_BUDGET = 10, 11          # trial steps since the caller zeroed S_WORK; the budget (0: none)
S_RESUME, S_TEND = 12, 13          # 1: an interrupted call to t_end S_TEND left its loop state below
S_EPB, S_FIRST, S_STIFF, S_STEPS = 14, 16, 17, 21
S_T0 = 22                          # where the interval's (first) call started
ST_SIZE = 24
INTERRUPTED, COLLAPSED = 5, 6
# the driver's columns of the per-joint modes (after switched's M_SL, M_SP, M_FMODE)
M_HMODE = 3                        # 2: the first step of the joint's last visit out of / in contact
M_ZERO, M_FZERO = 5, 6             # consecutive zero-length contact and friction events
M_GF0, M_GFOK, M_GF1, M_HASGF1 = 7, 8, 9, 10   # friction margin at the step's start (valid?), at its end
M_CROSSED = 11                     # theta of a clamped separation found in this step (2: none)
N_MODES = 12
# rows of the work array W (float64[W_ROWS, n])
ROW_K = 0                          # 16 rows: the Runge-Kutta / Rosenbrock stages K
N_STAGES = 16
ROW_F0, ROW_YTMP, ROW_YNEW, ROW_FNEW, ROW_YINT = 16, 17, 18, 19, 20   # f(t, y), stage state, step result, f at it, interpolant
ROW_YLAST = 21                     # the state at the last return (or where it stopped)
ROW_FT = 22                        # df/dt (Rosenbrock)
ROW_HLAM = 23                      # [0]: h |lambda| of the last step (stiffness estimate)
ROW_DENSE = 24                     # 7 rows: the dense output's coefficients F
N_DENSE = 7
W_ROWS = 32


def work_arrays(n: int, joints: int):
    """(st, W, piv, gs, modes) for a state of size n and ``joints`` joints (the counters are the
    method's own, JM RODAS4's: ``rosenbrock.jacobian_arrays``)."""
    st = np.zeros(ST_SIZE)
    st[S_TLAST] = np.nan
    return (st, np.zeros((W_ROWS, n)), np.zeros(n, dtype=np.int64), np.zeros((joints, 3, NS + 1)),
            np.zeros((joints, N_MODES)))


# One step of each scheme: ``_scheme_step`` is switched at compile time on the (literal) scheme, so
# a run compiles only its own scheme's step (about a third of the cold compile each).
def _dop853(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    cnt[C_EVALS] += 12
    return dop853_step(t, y, f0, h, P, L, D, modes, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], W[ROW_HLAM, 0:1])


def _dopri5(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    cnt[C_EVALS] += 6
    return dopri5_step(t, y, f0, h, P, L, D, modes, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], W[ROW_HLAM, 0:1])


def _rodas4(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    return rodas4_step(t, y, f0, h, P, L, D, modes, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], JM[0], JM[1], piv, W[ROW_FT], cnt[C_JAC:C_JAC + 1], cnt, band)


_STEPS = {DOP853: _dop853, DOPRI5: _dopri5, RODAS4: _rodas4}


def _scheme_step(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    return _STEPS[scheme](scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)


switch_on_literal(_scheme_step, _STEPS)


@njit
def _step(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    """One embedded step of ``scheme`` from (t, y, f0); the error norm (the result in W[ROW_YNEW])."""
    literally(scheme)
    return _scheme_step(scheme, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)


@njit
def _stays_crossed(gs, theta):
    """The lambda samples after theta all keep the crossed sign (no second crossing in the step)."""
    for k in range(NS + 1):
        if k / NS >= theta and gs[0, k] >= 0.0:
            return False
    return True


_KIND = np.array([DENSE_DOP853, DENSE_DOPRI5, HERMITE])


def _dop853_dense(scheme, t, y, hs, P, L, D, modes, W, cnt):
    dop853_dense_prepare(t, y, hs, P, L, D, modes, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP], W[ROW_YNEW],
                         W[ROW_DENSE:ROW_DENSE + N_DENSE])
    cnt[C_EVALS] += 3


def _dopri5_dense(scheme, t, y, hs, P, L, D, modes, W, cnt):
    dopri5_dense_prepare(hs, W[ROW_K:ROW_K + N_STAGES], W[ROW_DENSE:ROW_DENSE + N_DENSE])


def _no_dense(scheme, t, y, hs, P, L, D, modes, W, cnt):
    pass


_DENSE = {DOP853: _dop853_dense, DOPRI5: _dopri5_dense, RODAS4: _no_dense}


def _dense_prepare(scheme, t, y, hs, P, L, D, modes, W, cnt):
    """The dense output's coefficients of the step just taken (compile-time switch on the scheme)."""
    _DENSE[scheme](scheme, t, y, hs, P, L, D, modes, W, cnt)


switch_on_literal(_dense_prepare, _DENSE)


@njit
def _dense_event(scheme, t, y, f0, hs, theta, which, k, P, L, D, modes, W, cnt):
    """Joint k's event theta on the method's dense output (DOP853: 3 more stages), or -1.0."""
    kind = _KIND[scheme]
    if kind == HERMITE:
        return -1.0
    _dense_prepare(scheme, t, y, hs, P, L, D, modes, W, cnt)
    F = W[ROW_DENSE:ROW_DENSE + N_DENSE]
    lo = L[k, L_OFF]
    sgn = modes[k, M_SL] if which == 0 else modes[k, M_SP]
    return refine(kind, theta, which, sgn, t, hs, y, f0, W[ROW_YNEW], W[ROW_FNEW], F, W[ROW_YINT],
                  lo, lo + L[k, L_NTRANS], P[k], L[k], D[k])


@njit
def _newton_event(scheme, t, y, f0, he, hs, k, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    """Refine joint k's contact time on the integrator's own solution: tau <- tau - lambda / (dlambda/dt).

    The interpolant places the root to ~h^4; the velocity jump at onset (Cp dU/dt / m) turns that
    time error into a state error, so the step to the event is redone until the time moves < 1e-13 s.
    The final state is past the surface (the new mode's side), as the root finder returns it."""
    ynew = W[ROW_YNEW]
    for _ in range(3):
        lam, _, rate = switching(t + he, ynew, P[k], L[k], D[k])
        if rate == 0.0:
            break
        dtau = -lam / rate
        if abs(dtau) < 1e-13 * max(1.0, abs(t)):
            break
        hn = he + dtau + 1e-14 * max(1.0, abs(t))   # a hair past the surface
        if not (0.0 < hn <= hs):
            break
        _step(scheme, t, y, f0, hn, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)
        cnt[C_STEPS] += 1
        he = hn
    return he


@njit
def _start_derivative(t, y, P, L, D, modes, f0, ytmp, cnt):
    """f at a (re)start. Exactly at a socket centre (|d| = 0, zero clearance) the contact direction
    is undefined and the field jumps: take its limit along the motion (one tiny Euler predictor), so
    that the first step's error estimate does not see a spurious jump."""
    rhs_mode(t, y, P, L, D, modes, f0)
    cnt[C_EVALS] += 1
    centre = False
    for k in range(P.shape[0]):
        lam, _, _ = switching(t, y, P[k], L[k], D[k])
        if lam + P[k, tc.P_DELTA] == 0.0:
            centre = True
    if centre:
        eps = 1e-12 * max(1.0, abs(t))
        for i in range(y.shape[0]):
            ytmp[i] = y[i] + eps * f0[i]
        rhs_mode(t + eps, ytmp, P, L, D, modes, f0)
        cnt[C_EVALS] += 1


@njit
def _joint_on(modes, P, k):
    return contact_on(modes[k, M_SL], modes[k, M_SP], P[k])


@njit
def drive(scheme, t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    """Advance y in place from t to exactly t_end (the last step is cut to land on it); status 0 ok."""
    literally(scheme)                              # compiled per scheme (see _scheme_step)
    n = y.shape[0]
    N = P.shape[0]
    f0, ytmp, ynew, fnew = W[ROW_F0], W[ROW_YTMP], W[ROW_YNEW], W[ROW_FNEW]
    yint, ylast = W[ROW_YINT], W[ROW_YLAST]
    kind = _KIND[scheme]
    # theta tolerance on the Hermite interpolant: loose where the dense output refines the root
    coarse = 1e-7 if kind != HERMITE else 0.0
    same = st[S_TLAST] == t
    if same:
        for i in range(n):
            if y[i] != ylast[i]:
                same = False
                break
    resume = same and st[S_RESUME] == 1.0 and st[S_TEND] == t_end
    st[S_RESUME] = 0.0
    if not same:                                   # (the caller's own state: the modes it implies)
        for k in range(N):
            modes[k, M_SL], modes[k, M_SP] = signs_of(t, y, P[k], L[k], D[k])
    rtol, atol, hmax = st[S_RTOL], st[S_ATOL], st[S_HMAX]
    expo = ERROR_EXPONENT[scheme]
    h = st[S_H]
    status = 0
    budget = st[S_BUDGET]
    if resume:                                     # go on exactly where the interrupted call stopped
        steps, stiff = int(st[S_STEPS]), st[S_STIFF]
        err_prev_beta, first = st[S_EPB], int(st[S_FIRST])
        t_start = st[S_T0]
    else:
        t_start = t
        tc.set_phase_reference(t, D[0])               # the excitation's phase, cheap within the interval
        for k in range(N):
            if watches_friction(P[k]):                # exact Coulomb: stick and slip are events too. A
                settle_friction_mode(t, y, P[k], L[k], D[k], modes[k, M_SL], modes[k, M_SP], modes[k])
            modes[k, M_GF0] = 0.0                     # sampled source's velocity jumps between
            modes[k, M_GFOK] = 0.0                    # intervals: the slip may have jumped too
            modes[k, M_FZERO] = 0.0
            modes[k, M_ZERO] = 0.0
            gs[k, 2, NS] = 0.0                        # y, p may have changed since the last call
        _start_derivative(t, y, P, L, D, modes, f0, ytmp, cnt)
        cnt[C_JAC] = 0
        steps = 0
        err_prev_beta = 1.0                           # err_prev ** PI_BETA of the last accepted step
        first = -1                                    # the joint whose mode just changed (its first step)
        stiff = 0.0                                   # running share of stability-limited steps
    while t < t_end:
        if budget > 0.0 and st[S_WORK] >= budget:  # out of work: save the loop, return to Python
            st[S_STEPS], st[S_STIFF], st[S_EPB], st[S_FIRST] = steps, stiff, err_prev_beta, first
            st[S_RESUME], st[S_TEND], st[S_T0] = 1.0, t_end, t_start
            status = INTERRUPTED
            break
        if steps >= COLLAPSE_STEPS and steps % 4096 == 0 and t - t_start < steps * COLLAPSE_STEP:
            st[S_STEPS], st[S_T0] = steps, t_start
            status = COLLAPSED
            break
        if hmax > 0.0 and h > hmax:
            h = hmax
        hmin = 1e-14 * max(1.0, abs(t))
        hs = h
        last = False
        if t + 1.0001 * hs >= t_end:
            hs = t_end - t
            last = True
        err = _step(scheme, t, y, f0, hs, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)
        steps += 1
        st[S_WORK] += 1.0
        if steps > MAX_STEPS:
            status = 3
            break
        if not err <= 1.0:
            cnt[C_REJ] += 1
            fac = 0.2 if not math.isfinite(err) else max(0.2, 0.9 * err ** expo)
            h = hs * fac
            if h < hmin:
                status = 1
                break
            continue
        # every joint's switches in the step; the earliest of them is the event
        best = 2.0
        bk = -1
        which = -1
        tol = max(1e-13 / hs * max(1.0, abs(t)), coarse)
        for k in range(N):
            p, lay, data, g = P[k], L[k], D[k], gs[k]
            sl, sp = modes[k, M_SL], modes[k, M_SP]
            lo = lay[L_OFF]
            theta, wk = locate(t, hs, y, f0, ynew, fnew, yint, lo, lo + lay[L_NTRANS], p, lay, data, sl, sp,
                               monitors_phi(p) and modes[k, M_ZERO] < 8, g, tol)
            modes[k, M_CROSSED] = 2.0
            if wk == 0 and sl > 0.0 and not contact_on(sl, sp, p) and _stays_crossed(g, theta):
                modes[k, M_CROSSED] = theta            # lambda < 0 after a clamped separation: no force
                wk = -1                                # on either side, so no restart is needed
            if wk >= 0 and theta < best:
                best, bk, which = theta, k, wk
            modes[k, M_HASGF1] = 0.0
            if modes[k, M_FZERO] < 4 and watches_friction(p) and contact_on(sl, sp, p):
                mode = modes[k, M_FMODE]
                if modes[k, M_GFOK] == 0.0:
                    modes[k, M_GF0] = friction_margin(t, y, p, lay, data, sl, sp, mode)
                thf, gf1 = locate_friction(t, hs, y, f0, ynew, fnew, yint, p, lay, data, sl, sp, mode,
                                           modes[k, M_GF0], 1e-12)
                modes[k, M_GF1] = gf1
                modes[k, M_HASGF1] = 1.0
                if thf <= 1.0 and thf < best:      # a friction switch first
                    best, bk, which = thf, k, 2
        for k in range(N):                         # clamped separations before the event (or in the step)
            if modes[k, M_CROSSED] <= 1.0 and modes[k, M_CROSSED] <= best:
                modes[k, M_SL] = -1.0
                cnt[C_EVENTS] += 1
        if bk < 0:                                 # accepted, no switch inside
            t_new = t_end if last else t + hs
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
                f0[i] = fnew[i]
            for k in range(N):
                gs[k, 2, NS] = 1.0                 # locate may start from this step's end values
                modes[k, M_ZERO] = 0.0
                modes[k, M_FZERO] = 0.0
                modes[k, M_GF0] = modes[k, M_GF1]
                modes[k, M_GFOK] = modes[k, M_HASGF1]
            cnt[C_STEPS] += 1
            cnt[C_JAC] = 0
            # stiffness (Hairer's h |lambda| test): the share of stability-limited steps, averaged
            # over ~STIFF_STEPS steps; a scene hovering at the boundary is caught as one above it
            stiff += ((1.0 if W[ROW_HLAM, 0] > 0.9 * STIFF_BOUND[scheme] else 0.0) - stiff) / STIFF_STEPS
            if stiff > 0.5:
                status = 4
                break
            # PI step-size control (Gustafsson): err^-(alpha) err_prev^beta, growth <= 6
            fac = 6.0 if err == 0.0 else min(6.0, 0.9 * err ** (expo + 0.75 * PI_BETA) * err_prev_beta)
            if not last:
                err_prev_beta = max(err, 1e-4) ** PI_BETA
            if first >= 0 and not last:            # (a step cut at the sample says nothing)
                modes[first, M_HMODE + int(_joint_on(modes, P, first))] = hs
                first = -1
            if not last or hs * fac > h:
                h = hs * fac
            continue
        p, lay, data = P[bk], L[bk], D[bk]
        for k in range(N):                         # the state moves: no end value carries over
            modes[k, M_GFOK] = 0.0
        if which == 2:                             # a friction switch first: move there
            he = best * hs
            if he > hmin:
                _step(scheme, t, y, f0, he, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)
                cnt[C_STEPS] += 1
                t = t_end if (last and best >= 1.0) else t + he
                for i in range(n):
                    y[i] = ynew[i]
                modes[bk, M_FZERO] = 0.0
            else:
                modes[bk, M_FZERO] += 1.0
            sl, sp = modes[bk, M_SL], modes[bk, M_SP]
            enter_friction_mode(t, y, p, lay, data, sl, sp,
                                friction_mode_after(t, y, p, lay, data, sl, sp, modes[bk, M_FMODE]), modes[bk])
            cnt[C_EVENTS] += 1
            for k in range(N):
                gs[k, 2, NS] = 0.0
            _start_derivative(t, y, P, L, D, modes, f0, ytmp, cnt)
            cnt[C_JAC] = 0
            continue
        # a contact switch of joint bk at theta: move to it, flip its mode, restart
        was_on = _joint_on(modes, P, bk)
        he = best * hs
        if he > hmin:
            cnt[C_STEPS] += 1
            th = _dense_event(scheme, t, y, f0, hs, best, which, bk, P, L, D, modes, W, cnt)
            if th > 0.0:                           # the state at the event from the dense output
                he = th * hs
                t_new = t_end if (last and th >= 1.0) else t + he
                interpolate(kind, th, hs, y, f0, ynew, fnew, W[ROW_DENSE:ROW_DENSE + N_DENSE], yint, 0, n)
                for i in range(n):
                    y[i] = yint[i]
            else:                                  # no dense output: step to the event, Newton on it
                _step(scheme, t, y, f0, he, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)
                if which == 0:
                    he = _newton_event(scheme, t, y, f0, he, hs, bk, P, L, D, modes, rtol, atol, W, JM, piv,
                                       cnt, band)
                t_new = t_end if (last and he >= hs) else t + he
                for i in range(n):
                    y[i] = ynew[i]
            t = t_new
            modes[bk, M_ZERO] = 0.0
        else:
            modes[bk, M_ZERO] += 1.0
        if which == 0:
            modes[bk, M_SL] = -modes[bk, M_SL]
            if modes[bk, M_SL] > 0.0:
                _, phi, _ = switching(t, y, p, lay, data)
                modes[bk, M_SP] = 1.0 if phi >= 0.0 else -1.0
        else:
            modes[bk, M_SP] = -modes[bk, M_SP]
        cnt[C_EVENTS] += 1
        now_on = _joint_on(modes, P, bk)
        if watches_friction(p) and now_on and not was_on:
            settle_friction_mode(t, y, p, lay, data, modes[bk, M_SL], modes[bk, M_SP], modes[bk])
        if now_on != was_on:                       # first trial: the first step of its last visit
            hm = modes[bk, M_HMODE + int(now_on)]
            if hm > 0.0:                           # (in a truss no larger than the step others took)
                h = hm if N == 1 else min(h, hm)
            first = bk
        _start_derivative(t, y, P, L, D, modes, f0, ytmp, cnt)
        cnt[C_JAC] = 0
    for i in range(n):
        if not math.isfinite(y[i]):
            status = 2
    st[S_H] = h
    st[S_TLAST] = t
    for i in range(n):
        ylast[i] = y[i]
    cnt[C_STATUS] = status
    return status


@njit
def drive_many(scheme, k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    """n = len(Y) output intervals from t = k0 dt; Y[i] = state at (k0 + 1 + i) dt.

    Every interval is one ``drive`` to its sample (steps land on the samples, the step size and
    mode carry over), so a block of n gives bit for bit the states of n calls of one interval:
    the node (one interval per tick) and ``simulate`` (blocks) agree exactly.
    Returns (status, intervals done)."""
    literally(scheme)
    for i in range(Y.shape[0]):
        status = drive(scheme, (k0 + i) * dt, y, (k0 + 1 + i) * dt, P, L, D, st, modes, cnt, W, JM, piv, gs, band)
        for j in range(y.shape[0]):
            Y[i, j] = y[j]
        if status != 0:
            return status, i
    return 0, Y.shape[0]


# ---- entry points from Python, one per scheme ------------------------------------------------
# A Python int reaches numba as int64, not as a literal, and every call would first fail the
# ``literally`` check and dispatch again (milliseconds each). These pass the scheme as a constant.
# They release the GIL: a node's executor thread runs while another thread integrates.
@njit(nogil=True)
def drive_dop853(t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive(DOP853, t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit(nogil=True)
def drive_dopri5(t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive(DOPRI5, t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit(nogil=True)
def drive_rodas4(t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive(RODAS4, t, y, t_end, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit(nogil=True)
def drive_many_dop853(k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive_many(DOP853, k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit(nogil=True)
def drive_many_dopri5(k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive_many(DOPRI5, k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit(nogil=True)
def drive_many_rodas4(k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band):
    return drive_many(RODAS4, k0, dt, y, Y, P, L, D, st, modes, cnt, W, JM, piv, gs, band)


@njit
def step_dop853(t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    return _step(DOP853, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)


@njit
def step_dopri5(t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    return _step(DOPRI5, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)


@njit
def step_rodas4(t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band):
    return _step(RODAS4, t, y, f0, h, P, L, D, modes, rtol, atol, W, JM, piv, cnt, band)


#: scheme -> (drive, drive_many, one step): what the methods and the tests call
ENTRY = {DOP853: (drive_dop853, drive_many_dop853, step_dop853),
         DOPRI5: (drive_dopri5, drive_many_dopri5, step_dopri5),
         RODAS4: (drive_rodas4, drive_many_rodas4, step_rodas4)}
