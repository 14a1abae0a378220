"""The event-driven adaptive loop (numba): step in a held mode, locate the switch, restart there.

Per step: an embedded step of the chosen scheme on the mode-held field (``switched.rhs_mode``);
rejected (error norm > 1) -> smaller step; accepted -> ``events.locate`` on the step's interpolant;
an event at theta -> the step is redone to t + theta h (full order, not the interpolant), the
mode flips there and integration restarts with a fresh derivative. Output times are hit exactly
(the last step before t_end is shortened). ``drive_many`` runs n output intervals in one call.

Arrays shared with the Python side (one set per method instance):
  st  float64[12]: h (proposed next step), rtol, atol, max_step (0 = none), s_lambda, s_phi,
                   t of the last return (signs are reused when the caller hands back that state),
                   -, last accepted step out of / in contact (the first trial after a switch)
  cnt int64[8]:    steps, rhs evaluations, rejected steps, events, status, Jacobian valid, -, -
  W   float64[32 + 2n, n]: K stages (rows 0-15), f0, ytmp, ynew, fnew, yint, ylast, ft, -,
                   dense output F (rows 24-30), -, J (n rows), LU (n rows);
  piv int64[n];  gs float64[3, NS + 1]: ``events.locate``'s scratch and its switching values at the step ends
Status: 0 ok, 1 step size underflow, 2 non-finite state, 3 too many steps, 4 too stiff for an
explicit scheme (STIFF_STEPS consecutive accepted steps limited by stability, not accuracy).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jit import njit
from ..physics import truss_cell as tc
from .events import DENSE_DOP853, DENSE_DOPRI5, HERMITE, NS, interpolate, locate, refine
from .explicit_rk import dop853_dense_prepare, dop853_step, dopri5_dense_prepare, dopri5_step
from .rosenbrock import rodas4_step
from .switched import contact_on, monitors_phi, rhs_mode, signs_of, switching

DOP853, DOPRI5, RODAS4 = 0, 1, 2
ERROR_EXPONENT = np.array([-1.0 / 8.0, -1.0 / 5.0, -1.0 / 4.0])   # -1 / (error order + 1)
STIFF_BOUND = np.array([6.1, 3.3, np.inf])                        # h |lambda| at the stability boundary
STIFF_STEPS = 1000                 # consecutive stability-limited steps before status 4 (too stiff)
MAX_STEPS = 50_000_000
PI_BETA = 0.04                                                    # 0: plain I controller
S_H, S_RTOL, S_ATOL, S_HMAX, S_LAM, S_PHI, S_TLAST, S_HMODE = 0, 1, 2, 3, 4, 5, 6, 8
C_STEPS, C_EVALS, C_REJ, C_EVENTS, C_STATUS, C_JAC = 0, 1, 2, 3, 4, 5
ROW_YLAST = 21                     # W row: the state at the last return (or where it stopped)


def work_arrays(n: int):
    """(st, cnt, W, piv, gs) for a state of size n."""
    st = np.zeros(12)
    st[S_TLAST] = np.nan
    return st, np.zeros(8, dtype=np.int64), np.zeros((32 + 2 * n, n)), np.zeros(n, dtype=np.int64), \
        np.zeros((3, NS + 1))


@njit
def _step(scheme, t, y, f0, h, p, cfg, sl, sp, rtol, atol, W, piv, cnt):
    n = y.shape[0]
    K = W[0:16]
    ytmp, ynew, fnew, ft = W[17], W[18], W[19], W[22]
    if scheme == DOP853:
        cnt[C_EVALS] += 12
        err = dop853_step(t, y, f0, h, p, cfg, sl, sp, rtol, atol, K, ytmp, ynew, fnew, W[23, 0:1])
    elif scheme == DOPRI5:
        cnt[C_EVALS] += 6
        err = dopri5_step(t, y, f0, h, p, cfg, sl, sp, rtol, atol, K, ytmp, ynew, fnew, W[23, 0:1])
    else:                             # RODAS4
        err = rodas4_step(t, y, f0, h, p, cfg, sl, sp, rtol, atol, K, ytmp, ynew, fnew,
                          W[32:32 + n], W[32 + n:32 + 2 * n], piv, ft, cnt[C_JAC:C_JAC + 1], cnt)
    return err


@njit
def _stays_crossed(gs, theta):
    """The lambda samples after theta all keep the crossed sign (no second crossing in the step)."""
    for k in range(NS + 1):
        if k / NS >= theta and gs[0, k] >= 0.0:
            return False
    return True


@njit
def _translational(cfg):
    nd = cfg[tc.C_ND]
    return 4 * nd if cfg[tc.C_DYN] else 2 * nd


_KIND = np.array([DENSE_DOP853, DENSE_DOPRI5, HERMITE])


@njit
def _dense_event(scheme, t, y, f0, hs, theta, which, sl, sp, p, cfg, W, m, cnt):
    """The event's theta on the method's dense output (DOP853: 3 more stages), or -1.0."""
    kind = _KIND[scheme]
    if kind == HERMITE:
        return -1.0
    K, F = W[0:16], W[24:31]
    if kind == DENSE_DOP853:
        dop853_dense_prepare(t, y, hs, p, cfg, sl, sp, K, W[17], W[18], F)
        cnt[C_EVALS] += 3
    else:
        dopri5_dense_prepare(hs, K, F)
    return refine(kind, theta, which, sl if which == 0 else sp, t, hs, y, f0, W[18], W[19], F, W[20], m,
                  p, cfg)


@njit
def _newton_event(scheme, t, y, f0, he, hs, p, cfg, sl, sp, rtol, atol, W, piv, cnt):
    """Refine the contact time on the integrator's own solution: tau <- tau - lambda / (dlambda/dt).

    The interpolant places the root to ~h^4; the velocity jump at onset (Cp dU/dt / m) turns that
    time error into a state error, so the step to the event is redone until the time moves < 1e-13 s.
    The final state is past the surface (the new mode's side), as the root finder returns it."""
    ynew = W[18]
    for _ in range(3):
        lam, _, rate = switching(t + he, ynew, p, cfg)
        if rate == 0.0:
            break
        dtau = -lam / rate
        if abs(dtau) < 1e-13 * max(1.0, abs(t)):
            break
        hn = he + dtau + 1e-14 * max(1.0, abs(t))   # a hair past the surface
        if not (0.0 < hn <= hs):
            break
        _step(scheme, t, y, f0, hn, p, cfg, sl, sp, rtol, atol, W, piv, cnt)
        cnt[C_STEPS] += 1
        he = hn
    return he


@njit
def _start_derivative(t, y, p, cfg, sl, sp, f0, ytmp, cnt):
    """f at a (re)start. Exactly at the socket centre (|d| = 0, zero clearance) the contact
    direction is undefined and the field jumps: take its limit along the motion (one tiny Euler
    predictor), so that the first step's error estimate does not see a spurious jump."""
    rhs_mode(t, y, p, cfg, sl, sp, f0)
    cnt[C_EVALS] += 1
    lam, _, _ = switching(t, y, p, cfg)
    if lam + p[tc.P_DELTA] == 0.0:
        eps = 1e-12 * max(1.0, abs(t))
        for i in range(y.shape[0]):
            ytmp[i] = y[i] + eps * f0[i]
        rhs_mode(t + eps, ytmp, p, cfg, sl, sp, f0)
        cnt[C_EVALS] += 1


@njit
def drive(scheme, t, y, t_end, p, cfg, st, cnt, W, piv, gs):
    """Advance y in place from t to exactly t_end (the last step is cut to land on it); status 0 ok."""
    n = y.shape[0]
    f0, ytmp, ynew, fnew, yint, ylast = W[16], W[17], W[18], W[19], W[20], W[21]
    m = _translational(cfg)
    kind = _KIND[scheme]
    # theta tolerance on the Hermite interpolant: loose where the dense output refines the root
    coarse = 1e-7 if kind != HERMITE else 0.0
    same = st[S_TLAST] == t
    if same:
        for i in range(n):
            if y[i] != ylast[i]:
                same = False
                break
    if same:
        sl, sp = st[S_LAM], st[S_PHI]
    else:
        sl, sp = signs_of(t, y, p, cfg)
    watch = monitors_phi(p, cfg)
    tc.set_phase_reference(t, p)                   # the excitation's phase, cheap within the interval
    rtol, atol, hmax = st[S_RTOL], st[S_ATOL], st[S_HMAX]
    expo = ERROR_EXPONENT[scheme]
    _start_derivative(t, y, p, cfg, sl, sp, f0, ytmp, cnt)
    cnt[C_JAC] = 0
    gs[2, NS] = 0.0                                # y, p may have changed since the last call
    h = st[S_H]
    status = 0
    steps = 0
    zero_events = 0
    err_prev_beta = 1.0                            # err_prev ** PI_BETA of the last accepted step
    first_in_mode = False
    stiff = 0
    while t < t_end:
        if hmax > 0.0 and h > hmax:
            h = hmax
        hmin = 1e-14 * max(1.0, abs(t))
        hs = h
        last = False
        if t + 1.0001 * hs >= t_end:
            hs = t_end - t
            last = True
        err = _step(scheme, t, y, f0, hs, p, cfg, sl, sp, rtol, atol, W, piv, cnt)
        steps += 1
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
        theta, which = locate(t, hs, y, f0, ynew, fnew, yint, m, p, cfg, sl, sp,
                              watch and zero_events < 8, gs, max(1e-13 / hs * max(1.0, abs(t)), coarse))
        if which == 0 and sl > 0.0 and not contact_on(sl, sp, cfg) and _stays_crossed(gs, theta):
            which = -1                             # lambda < 0 after a clamped separation: no force
            sl = -1.0                              # on either side, so no restart is needed
            cnt[C_EVENTS] += 1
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
            if W[23, 0] > 0.9 * STIFF_BOUND[scheme]:
                stiff += 1
                if stiff >= STIFF_STEPS:
                    status = 4
                    break
            else:
                stiff = 0
            # PI step-size control (Gustafsson): err^-(alpha) err_prev^beta, growth <= 6
            fac = 6.0 if err == 0.0 else min(6.0, 0.9 * err ** (expo + 0.75 * PI_BETA) * err_prev_beta)
            if not last:
                err_prev_beta = max(err, 1e-4) ** PI_BETA
            if first_in_mode and not last:         # (a step cut at the sample says nothing)
                st[S_HMODE + int(contact_on(sl, sp, cfg))] = hs
                first_in_mode = False
            if not last or hs * fac > h:
                h = hs * fac
            continue
        # a switch at theta: move to it, flip the mode, restart
        was_on = contact_on(sl, sp, cfg)
        he = theta * hs
        if he > hmin:
            cnt[C_STEPS] += 1
            th = _dense_event(scheme, t, y, f0, hs, theta, which, sl, sp, p, cfg, W, m, cnt)
            if th > 0.0:                           # the state at the event from the dense output
                he = th * hs
                t_new = t_end if (last and th >= 1.0) else t + he
                interpolate(kind, th, hs, y, f0, ynew, fnew, W[24:31], yint, n)
                for i in range(n):
                    y[i] = yint[i]
            else:                                  # no dense output: step to the event, Newton on it
                _step(scheme, t, y, f0, he, p, cfg, sl, sp, rtol, atol, W, piv, cnt)
                if which == 0:
                    he = _newton_event(scheme, t, y, f0, he, hs, p, cfg, sl, sp, rtol, atol, W, piv, cnt)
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
                _, phi, _ = switching(t, y, p, cfg)
                sp = 1.0 if phi >= 0.0 else -1.0
        else:
            sp = -sp
        cnt[C_EVENTS] += 1
        now_on = contact_on(sl, sp, cfg)
        if now_on != was_on:                       # first trial: the first step of the last visit
            if st[S_HMODE + int(now_on)] > 0.0:
                h = st[S_HMODE + int(now_on)]
            first_in_mode = True
        _start_derivative(t, y, p, cfg, sl, sp, f0, ytmp, cnt)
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
def drive_many(scheme, k0, dt, y, Y, p, cfg, st, cnt, W, piv, gs):
    """n = len(Y) output intervals from t = k0 dt; Y[i] = state at (k0 + 1 + i) dt.

    Every interval is one ``drive`` to its sample (steps land on the samples, the step size and
    mode carry over), so a block of n gives bit for bit the states of n calls of one interval:
    the node (one interval per tick) and ``simulate`` (blocks) agree exactly.
    Returns (status, intervals done)."""
    for i in range(Y.shape[0]):
        status = drive(scheme, (k0 + i) * dt, y, (k0 + 1 + i) * dt, p, cfg, st, cnt, W, piv, gs)
        for j in range(y.shape[0]):
            Y[i, j] = y[j]
        if status != 0:
            return status, i
    return 0, Y.shape[0]


def mode_is_contact(sl: float, sp: float, cfg) -> bool:
    """Python view of the held mode (diagnostics)."""
    return bool(contact_on(sl, sp, cfg))
