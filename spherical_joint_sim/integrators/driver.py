"""The event-driven adaptive loop (numba): step in a held mode, locate the switch, restart there.

Per step: an embedded step of the chosen scheme on the mode-held field (``switched.rhs_mode``);
rejected (error norm > 1) -> smaller step; accepted -> ``events.locate`` on the step's interpolant;
an event at theta -> the step is redone to t + theta h (full order, not the interpolant), the
mode flips there and integration restarts with a fresh derivative. Output times are hit exactly
(the last step before t_end is shortened). ``drive_many`` runs n output intervals in one call.

Arrays shared with the Python side (one set per method instance):
  st  float64[ST_SIZE]: h (proposed next step), rtol, atol, max_step (0 = none), s_lambda, s_phi,
                   t of the last return (signs are reused when the caller hands back that state),
                   -, last accepted step out of / in contact (the first trial after a switch),
                   the work count and budget, and an interrupted call's loop state (S_RESUME ...)
  cnt int64[N_COUNTERS]: the method's counters (``base.C_*``: steps, rhs evaluations, rejected
                   steps, events, status, Jacobian valid), incremented in place
  W   float64[W_ROWS + 2n, n]: stages, f0, ytmp, ynew, fnew, yint, ylast, ft, h|lambda|, the dense
                   output, J, LU (the ROW_* constants below);
  piv int64[n];  gs float64[3, NS + 1]: ``events.locate``'s scratch and its switching values at the step ends
Status: 0 ok, 1 step size underflow, 2 non-finite state, 3 too many steps, 4 too stiff for an
explicit scheme (most of the last ~STIFF_STEPS accepted steps limited by stability, not accuracy),
6 the steps collapsed (after COLLAPSE_STEPS trial steps in one interval their mean is below
COLLAPSE_STEP: a run that would take hours), 5 interrupted: the work budget ``st[S_BUDGET]`` (trial steps counted in ``st[S_WORK]``) ran out. An
interrupted call saves its whole loop state in ``st`` (and keeps f0 and the event scratch), so the
next call for the same t_end from the state it left continues exactly where it stopped: the numbers
do not depend on where or how often a run is interrupted (tested). Python returns to the
interpreter between the calls (signals, deadlines); the entry points release the GIL.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jit import literally, njit, switch_on_literal
from ..physics import friction
from ..physics import truss_cell as tc
from .base import C_EVALS, C_EVENTS, C_JAC, C_REJ, C_STATUS, C_STEPS
from .events import DENSE_DOP853, DENSE_DOPRI5, HERMITE, NS, interpolate, locate, refine
from .explicit_rk import dop853_dense_prepare, dop853_step, dopri5_dense_prepare, dopri5_step
from .friction_events import (enter_friction_mode, friction_margin, friction_mode_after, locate_friction,
                              settle_friction_mode, watches_friction)
from .rosenbrock import rodas4_step
from .switched import contact_on, monitors_phi, rhs_mode, signs_of, switching

DOP853, DOPRI5, RODAS4 = 0, 1, 2
ERROR_EXPONENT = np.array([-1.0 / 8.0, -1.0 / 5.0, -1.0 / 4.0])   # -1 / (error order + 1)
STIFF_BOUND = np.array([6.1, 3.3, np.inf])                        # h |lambda| at the stability boundary
STIFF_STEPS = 1000                 # steps of the running share of stability-limited steps (status 4 above 1/2)
MAX_STEPS = 50_000_000
COLLAPSE_STEPS = 200_000           # trial steps in one interval after which their mean step is checked:
COLLAPSE_STEP = 1e-8               # [s] below this a run needs > 1e8 steps per simulated second (status 6)
PI_BETA = 0.04                                                    # 0: plain I controller
S_H, S_RTOL, S_ATOL, S_HMAX, S_LAM, S_PHI, S_TLAST, S_HMODE = 0, 1, 2, 3, 4, 5, 6, 8   # S_HMODE: 2 slots
S_WORK, S_BUDGET = 10, 11          # trial steps since the caller zeroed S_WORK; the budget (0: none)
S_RESUME, S_TEND = 12, 13          # 1: an interrupted call to t_end S_TEND left its loop state below
S_EPB, S_ZERO, S_FIRST, S_STIFF, S_FZERO, S_GF0, S_GFOK, S_STEPS = 14, 15, 16, 17, 18, 19, 20, 21
S_T0 = 22                          # where the interval's (first) call started
ST_SIZE = 24
INTERRUPTED, COLLAPSED = 5, 6
# rows of the work array W (float64[W_ROWS + 2n, n])
ROW_K = 0                          # 16 rows: the Runge-Kutta / Rosenbrock stages K
N_STAGES = 16
ROW_F0, ROW_YTMP, ROW_YNEW, ROW_FNEW, ROW_YINT = 16, 17, 18, 19, 20   # f(t, y), stage state, step result, f at it, interpolant
ROW_YLAST = 21                     # the state at the last return (or where it stopped)
ROW_FT = 22                        # df/dt (Rosenbrock)
ROW_HLAM = 23                      # [0]: h |lambda| of the last step (stiffness estimate)
ROW_DENSE = 24                     # 7 rows: the dense output's coefficients F
N_DENSE = 7
W_ROWS = 32                        # then the Jacobian J (n rows) and its LU factors (n rows)


def work_arrays(n: int):
    """(st, W, piv, gs) for a state of size n (the counters are the method's own)."""
    st = np.zeros(ST_SIZE)
    st[S_TLAST] = np.nan
    return st, np.zeros((W_ROWS + 2 * n, n)), np.zeros(n, dtype=np.int64), np.zeros((3, NS + 1))


# One step of each scheme: ``_scheme_step`` is switched at compile time on the (literal) scheme, so
# a run compiles only its own scheme's step (about a third of the cold compile each).
def _dop853(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    cnt[C_EVALS] += 12
    return dop853_step(t, y, f0, h, p, data, sl, sp, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], W[ROW_HLAM, 0:1])


def _dopri5(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    cnt[C_EVALS] += 6
    return dopri5_step(t, y, f0, h, p, data, sl, sp, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], W[ROW_HLAM, 0:1])


def _rodas4(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    n = y.shape[0]
    return rodas4_step(t, y, f0, h, p, data, sl, sp, rtol, atol, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP],
                       W[ROW_YNEW], W[ROW_FNEW], W[W_ROWS:W_ROWS + n], W[W_ROWS + n:W_ROWS + 2 * n], piv,
                       W[ROW_FT], cnt[C_JAC:C_JAC + 1], cnt)


_STEPS = {DOP853: _dop853, DOPRI5: _dopri5, RODAS4: _rodas4}


def _scheme_step(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    return _STEPS[scheme](scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt)


switch_on_literal(_scheme_step, _STEPS)


@njit
def _step(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    """One embedded step of ``scheme`` from (t, y, f0); the error norm (the result in W[ROW_YNEW])."""
    literally(scheme)
    return _scheme_step(scheme, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt)


@njit
def _stays_crossed(gs, theta):
    """The lambda samples after theta all keep the crossed sign (no second crossing in the step)."""
    for k in range(NS + 1):
        if k / NS >= theta and gs[0, k] >= 0.0:
            return False
    return True


@njit
def _translational(p):
    nd = int(p[tc.P_ND])
    return 4 * nd if (p[tc.P_DYN] != 0.0) else 2 * nd


_KIND = np.array([DENSE_DOP853, DENSE_DOPRI5, HERMITE])


def _dop853_dense(scheme, t, y, hs, p, data, sl, sp, W, cnt):
    dop853_dense_prepare(t, y, hs, p, data, sl, sp, W[ROW_K:ROW_K + N_STAGES], W[ROW_YTMP], W[ROW_YNEW],
                         W[ROW_DENSE:ROW_DENSE + N_DENSE])
    cnt[C_EVALS] += 3


def _dopri5_dense(scheme, t, y, hs, p, data, sl, sp, W, cnt):
    dopri5_dense_prepare(hs, W[ROW_K:ROW_K + N_STAGES], W[ROW_DENSE:ROW_DENSE + N_DENSE])


def _no_dense(scheme, t, y, hs, p, data, sl, sp, W, cnt):
    pass


_DENSE = {DOP853: _dop853_dense, DOPRI5: _dopri5_dense, RODAS4: _no_dense}


def _dense_prepare(scheme, t, y, hs, p, data, sl, sp, W, cnt):
    """The dense output's coefficients of the step just taken (compile-time switch on the scheme)."""
    _DENSE[scheme](scheme, t, y, hs, p, data, sl, sp, W, cnt)


switch_on_literal(_dense_prepare, _DENSE)


@njit
def _dense_event(scheme, t, y, f0, hs, theta, which, sl, sp, p, data, W, m, cnt):
    """The event's theta on the method's dense output (DOP853: 3 more stages), or -1.0."""
    kind = _KIND[scheme]
    if kind == HERMITE:
        return -1.0
    _dense_prepare(scheme, t, y, hs, p, data, sl, sp, W, cnt)
    F = W[ROW_DENSE:ROW_DENSE + N_DENSE]
    return refine(kind, theta, which, sl if which == 0 else sp, t, hs, y, f0, W[ROW_YNEW], W[ROW_FNEW], F, W[ROW_YINT], m,
                  p, data)


@njit
def _newton_event(scheme, t, y, f0, he, hs, p, data, sl, sp, rtol, atol, W, piv, cnt):
    """Refine the contact time on the integrator's own solution: tau <- tau - lambda / (dlambda/dt).

    The interpolant places the root to ~h^4; the velocity jump at onset (Cp dU/dt / m) turns that
    time error into a state error, so the step to the event is redone until the time moves < 1e-13 s.
    The final state is past the surface (the new mode's side), as the root finder returns it."""
    ynew = W[ROW_YNEW]
    for _ in range(3):
        lam, _, rate = switching(t + he, ynew, p, data)
        if rate == 0.0:
            break
        dtau = -lam / rate
        if abs(dtau) < 1e-13 * max(1.0, abs(t)):
            break
        hn = he + dtau + 1e-14 * max(1.0, abs(t))   # a hair past the surface
        if not (0.0 < hn <= hs):
            break
        _step(scheme, t, y, f0, hn, p, data, sl, sp, rtol, atol, W, piv, cnt)
        cnt[C_STEPS] += 1
        he = hn
    return he


@njit
def _start_derivative(t, y, p, data, sl, sp, f0, ytmp, cnt):
    """f at a (re)start. Exactly at the socket centre (|d| = 0, zero clearance) the contact
    direction is undefined and the field jumps: take its limit along the motion (one tiny Euler
    predictor), so that the first step's error estimate does not see a spurious jump."""
    rhs_mode(t, y, p, data, sl, sp, f0)
    cnt[C_EVALS] += 1
    lam, _, _ = switching(t, y, p, data)
    if lam + p[tc.P_DELTA] == 0.0:
        eps = 1e-12 * max(1.0, abs(t))
        for i in range(y.shape[0]):
            ytmp[i] = y[i] + eps * f0[i]
        rhs_mode(t + eps, ytmp, p, data, sl, sp, f0)
        cnt[C_EVALS] += 1


@njit
def drive(scheme, t, y, t_end, p, data, st, cnt, W, piv, gs):
    """Advance y in place from t to exactly t_end (the last step is cut to land on it); status 0 ok."""
    literally(scheme)                              # compiled per scheme (see _scheme_step)
    n = y.shape[0]
    f0, ytmp, ynew, fnew = W[ROW_F0], W[ROW_YTMP], W[ROW_YNEW], W[ROW_FNEW]
    yint, ylast = W[ROW_YINT], W[ROW_YLAST]
    m = _translational(p)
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
    if same:
        sl, sp = st[S_LAM], st[S_PHI]
    else:
        sl, sp = signs_of(t, y, p, data)
    watch = monitors_phi(p, data)
    watch_f = watches_friction(p)                     # exact Coulomb: stick and slip are events too
    rtol, atol, hmax = st[S_RTOL], st[S_ATOL], st[S_HMAX]
    expo = ERROR_EXPONENT[scheme]
    h = st[S_H]
    status = 0
    budget = st[S_BUDGET]
    if resume:                                     # go on exactly where the interrupted call stopped
        gf0, gf_ok, fzero = st[S_GF0], st[S_GFOK] != 0.0, int(st[S_FZERO])
        steps, zero_events, stiff = int(st[S_STEPS]), int(st[S_ZERO]), st[S_STIFF]
        err_prev_beta, first_in_mode = st[S_EPB], st[S_FIRST] != 0.0
        t_start = st[S_T0]
    else:
        t_start = t
        tc.set_phase_reference(t, data)               # the excitation's phase, cheap within the interval
        if watch_f:                                   # a sampled source's velocity jumps between
            settle_friction_mode(t, y, p, data, sl, sp)   # intervals: the slip may have jumped too
        gf0 = 0.0
        gf_ok = False                                 # gf0 is g of the held friction mode at (t, y)
        fzero = 0
        _start_derivative(t, y, p, data, sl, sp, f0, ytmp, cnt)
        cnt[C_JAC] = 0
        gs[2, NS] = 0.0                               # y, p may have changed since the last call
        steps = 0
        zero_events = 0
        err_prev_beta = 1.0                           # err_prev ** PI_BETA of the last accepted step
        first_in_mode = False
        stiff = 0.0                                   # running share of stability-limited steps
    while t < t_end:
        if budget > 0.0 and st[S_WORK] >= budget:  # out of work: save the loop, return to Python
            st[S_GF0], st[S_GFOK], st[S_FZERO] = gf0, 1.0 if gf_ok else 0.0, fzero
            st[S_STEPS], st[S_ZERO], st[S_STIFF] = steps, zero_events, stiff
            st[S_EPB], st[S_FIRST] = err_prev_beta, 1.0 if first_in_mode else 0.0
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
        err = _step(scheme, t, y, f0, hs, p, data, sl, sp, rtol, atol, W, piv, cnt)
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
        theta, which = locate(t, hs, y, f0, ynew, fnew, yint, m, p, data, sl, sp,
                              watch and zero_events < 8, gs, max(1e-13 / hs * max(1.0, abs(t)), coarse))
        if which == 0 and sl > 0.0 and not contact_on(sl, sp, p) and _stays_crossed(gs, theta):
            which = -1                             # lambda < 0 after a clamped separation: no force
            sl = -1.0                              # on either side, so no restart is needed
            cnt[C_EVENTS] += 1
        if watch_f and fzero < 4 and contact_on(sl, sp, p):
            mode = data[tc.D_FMODE]
            if not gf_ok:
                gf0 = friction_margin(t, y, p, data, sl, sp, mode)
            thf, gf1 = locate_friction(t, hs, y, f0, ynew, fnew, yint, p, data, sl, sp, mode, gf0, 1e-12)
            if thf <= 1.0 and (which < 0 or thf < theta):   # a friction switch first: move there
                he = thf * hs
                if he > hmin:
                    _step(scheme, t, y, f0, he, p, data, sl, sp, rtol, atol, W, piv, cnt)
                    cnt[C_STEPS] += 1
                    t = t_end if (last and thf >= 1.0) else t + he
                    for i in range(n):
                        y[i] = ynew[i]
                    fzero = 0
                else:
                    fzero += 1
                enter_friction_mode(t, y, p, data, sl, sp, friction_mode_after(t, y, p, data, sl, sp, mode))
                cnt[C_EVENTS] += 1
                gs[2, NS] = 0.0
                gf_ok = False
                _start_derivative(t, y, p, data, sl, sp, f0, ytmp, cnt)
                cnt[C_JAC] = 0
                continue
            gf0 = gf1
            gf_ok = which < 0
        else:
            gf_ok = False
        if which < 0:                              # accepted, no switch inside
            t_new = t_end if last else t + hs
            t = t_new
            for i in range(n):
                y[i] = ynew[i]
                f0[i] = fnew[i]
            gs[2, NS] = 1.0                        # locate may start from this step's end values
            cnt[C_STEPS] += 1
            cnt[C_JAC] = 0
            zero_events = 0
            fzero = 0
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
            if first_in_mode and not last:         # (a step cut at the sample says nothing)
                st[S_HMODE + int(contact_on(sl, sp, p))] = hs
                first_in_mode = False
            if not last or hs * fac > h:
                h = hs * fac
            continue
        # a switch at theta: move to it, flip the mode, restart
        was_on = contact_on(sl, sp, p)
        he = theta * hs
        if he > hmin:
            cnt[C_STEPS] += 1
            th = _dense_event(scheme, t, y, f0, hs, theta, which, sl, sp, p, data, W, m, cnt)
            if th > 0.0:                           # the state at the event from the dense output
                he = th * hs
                t_new = t_end if (last and th >= 1.0) else t + he
                interpolate(kind, th, hs, y, f0, ynew, fnew, W[ROW_DENSE:ROW_DENSE + N_DENSE], yint, n)
                for i in range(n):
                    y[i] = yint[i]
            else:                                  # no dense output: step to the event, Newton on it
                _step(scheme, t, y, f0, he, p, data, sl, sp, rtol, atol, W, piv, cnt)
                if which == 0:
                    he = _newton_event(scheme, t, y, f0, he, hs, p, data, sl, sp, rtol, atol, W, piv, cnt)
                t_new = t_end if (last and he >= hs) else t + he
                for i in range(n):
                    y[i] = ynew[i]
            t = t_new
            zero_events = 0
        else:
            zero_events += 1
        if which == 0:
            sl = -sl
            if sl > 0.0:
                _, phi, _ = switching(t, y, p, data)
                sp = 1.0 if phi >= 0.0 else -1.0
        else:
            sp = -sp
        cnt[C_EVENTS] += 1
        now_on = contact_on(sl, sp, p)
        gf_ok = False
        if watch_f and now_on and not was_on:
            settle_friction_mode(t, y, p, data, sl, sp)
        if now_on != was_on:                       # first trial: the first step of the last visit
            if st[S_HMODE + int(now_on)] > 0.0:
                h = st[S_HMODE + int(now_on)]
            first_in_mode = True
        _start_derivative(t, y, p, data, sl, sp, f0, ytmp, cnt)
        cnt[C_JAC] = 0
    for i in range(n):
        if not math.isfinite(y[i]):
            status = 2
    st[S_H] = h
    st[S_LAM] = sl
    st[S_PHI] = sp
    st[S_TLAST] = t
    for i in range(n):
        ylast[i] = y[i]
    cnt[C_STATUS] = status
    return status


@njit
def drive_many(scheme, k0, dt, y, Y, p, data, st, cnt, W, piv, gs):
    """n = len(Y) output intervals from t = k0 dt; Y[i] = state at (k0 + 1 + i) dt.

    Every interval is one ``drive`` to its sample (steps land on the samples, the step size and
    mode carry over), so a block of n gives bit for bit the states of n calls of one interval:
    the node (one interval per tick) and ``simulate`` (blocks) agree exactly.
    Returns (status, intervals done)."""
    literally(scheme)
    for i in range(Y.shape[0]):
        status = drive(scheme, (k0 + i) * dt, y, (k0 + 1 + i) * dt, p, data, st, cnt, W, piv, gs)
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
def drive_dop853(t, y, t_end, p, data, st, cnt, W, piv, gs):
    return drive(DOP853, t, y, t_end, p, data, st, cnt, W, piv, gs)


@njit(nogil=True)
def drive_dopri5(t, y, t_end, p, data, st, cnt, W, piv, gs):
    return drive(DOPRI5, t, y, t_end, p, data, st, cnt, W, piv, gs)


@njit(nogil=True)
def drive_rodas4(t, y, t_end, p, data, st, cnt, W, piv, gs):
    return drive(RODAS4, t, y, t_end, p, data, st, cnt, W, piv, gs)


@njit(nogil=True)
def drive_many_dop853(k0, dt, y, Y, p, data, st, cnt, W, piv, gs):
    return drive_many(DOP853, k0, dt, y, Y, p, data, st, cnt, W, piv, gs)


@njit(nogil=True)
def drive_many_dopri5(k0, dt, y, Y, p, data, st, cnt, W, piv, gs):
    return drive_many(DOPRI5, k0, dt, y, Y, p, data, st, cnt, W, piv, gs)


@njit(nogil=True)
def drive_many_rodas4(k0, dt, y, Y, p, data, st, cnt, W, piv, gs):
    return drive_many(RODAS4, k0, dt, y, Y, p, data, st, cnt, W, piv, gs)


@njit
def step_dop853(t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    return _step(DOP853, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt)


@njit
def step_dopri5(t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    return _step(DOPRI5, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt)


@njit
def step_rodas4(t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt):
    return _step(RODAS4, t, y, f0, h, p, data, sl, sp, rtol, atol, W, piv, cnt)


#: scheme -> (drive, drive_many, one step): what the methods and the tests call
ENTRY = {DOP853: (drive_dop853, drive_many_dop853, step_dop853),
         DOPRI5: (drive_dopri5, drive_many_dopri5, step_dopri5),
         RODAS4: (drive_rodas4, drive_many_rodas4, step_rodas4)}

