"""Event location on a step: where lambda (eq. 5) or phi crosses zero, grazing contacts included.

The step's interpolant is the cubic Hermite polynomial through (y0, f0) and (y1, f1) of one joint's
translational states (indices lo..hi of y); the joint's switching functions are evaluated on it at NS
points. A sign change is
refined by the Illinois method; a dip between samples that does not change the sign at any sample
(a grazing contact that starts and ends inside the step) is caught by a parabola test on every
sampled local minimum (and a rate test at the ends), then a golden-section search for the minimum.
All values are signed so that the current mode has g >= 0: the first theta with g < 0 is the event.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jit import njit
from .explicit_rk import dop853_dense, dopri5_dense
from .switched import contact_on, rates, switching

NS = 8              # samples of the switching functions per step (>= 8: gs[2] holds 8 end values)
_GOLD = 0.3819660112501051


@njit
def hermite(theta, h, y0, f0, y1, f1, out, lo, hi):
    """Cubic Hermite interpolant of components lo..hi-1 at t0 + theta h."""
    t2 = theta * theta
    t3 = t2 * theta
    h00 = 2.0 * t3 - 3.0 * t2 + 1.0
    h10 = t3 - 2.0 * t2 + theta
    h01 = -2.0 * t3 + 3.0 * t2
    h11 = t3 - t2
    for i in range(lo, hi):
        out[i] = h00 * y0[i] + h01 * y1[i] + h * (h10 * f0[i] + h11 * f1[i])


HERMITE, DENSE_DOP853, DENSE_DOPRI5 = 0, 1, 2
_HERM = np.array([HERMITE])   # read at run time: one compiled _gk/_illinois for every kind, not a literal copy


@njit
def interpolate(kind, theta, h, y0, f0, y1, f1, F, out, lo, hi):
    """The step's interpolant of components lo..hi-1: cubic Hermite, or the method's own continuous
    extension (F)."""
    if kind == DENSE_DOP853:
        dop853_dense(theta, y0, F, out, lo, hi)
    elif kind == DENSE_DOPRI5:
        dopri5_dense(theta, y0, F, out, lo, hi)
    else:
        hermite(theta, h, y0, f0, y1, f1, out, lo, hi)


@njit
def refine(kind, theta, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data):
    """Sharpen an event found on the Hermite interpolant on the method's dense output F.

    lambda: Newton with dlambda/dt (eq. 2c); phi: Illinois in the bracket around theta. Returns the
    new theta just past the surface, or -1.0 when it does not converge (the caller re-steps instead)."""
    tol = 1e-13 * max(1.0, abs(t0)) / h
    if which == 0:
        th = theta
        for _ in range(8):
            interpolate(kind, th, h, y0, f0, y1, f1, F, yint, lo, hi)
            lam, _, rate = switching(t0 + th * h, yint, p, lay, data)
            if rate == 0.0:
                return -1.0
            d = -lam / (rate * h)
            th += d
            if not (0.0 < th <= 1.0 + tol):
                return -1.0
            if abs(d) < tol:
                return min(th + tol, 1.0)
        return -1.0
    a = max(theta - 1.0 / NS, 0.0)
    b = min(theta + 1.0 / NS, 1.0)
    ga = _gk(kind, a, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data) if a > 0.0 else 0.0
    gb = _gk(kind, b, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data)
    if ga < 0.0 or gb >= 0.0:
        return -1.0
    return _illinois(kind, a, ga, b, gb, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data, tol)


@njit
def _gk(kind, theta, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data):
    interpolate(kind, theta, h, y0, f0, y1, f1, F, yint, lo, hi)
    lam, phi, _ = switching(t0 + theta * h, yint, p, lay, data)
    return sgn * (lam if which == 0 else phi)


@njit(inline="always")
def illinois_point(a, ga, b, gb):
    """The next trial point of the Illinois method in the bracket [a, b] (g(a) >= 0 > g(b))."""
    c = (a * gb - b * ga) / (gb - ga) if gb != ga else 0.5 * (a + b)
    return c if a < c < b else 0.5 * (a + b)


@njit(inline="always")
def illinois_update(a, ga, b, gb, side, c, gc):
    """(a, ga, b, gb, side): the bracket after g(c) = gc, the far end's value halved when the same
    end moves twice (Illinois); side -1/1 names the end moved last."""
    if gc < 0.0:
        if side == -1:
            ga *= 0.5
        return a, ga, c, gc, -1
    if side == 1:
        gb *= 0.5
    return c, gc, b, gb, 1


@njit
def _illinois(kind, a, ga, b, gb, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data, tol):
    """Root of g in [a, b] with g(a) >= 0 > g(b); returns a theta with g(theta) < 0 or = 0."""
    side = 0
    for _ in range(80):
        if b - a <= tol:
            break
        c = illinois_point(a, ga, b, gb)
        gc = _gk(kind, c, which, sgn, t0, h, y0, f0, y1, f1, F, yint, lo, hi, p, lay, data)
        a, ga, b, gb, side = illinois_update(a, ga, b, gb, side, c, gc)
    return b


@njit
def _golden_min(a, b, which, sgn, t0, h, y0, f0, y1, f1, gs_dummy, yint, lo, hi, p, lay, data):
    """(theta, g) at the minimum of g on [a, b] (unimodal there), stopping early once g < 0."""
    x1 = a + _GOLD * (b - a)
    x2 = b - _GOLD * (b - a)
    g1 = _gk(_HERM[0], x1, which, sgn, t0, h, y0, f0, y1, f1, gs_dummy, yint, lo, hi, p, lay, data)
    g2 = _gk(_HERM[0], x2, which, sgn, t0, h, y0, f0, y1, f1, gs_dummy, yint, lo, hi, p, lay, data)
    for _ in range(40):
        if g1 < 0.0:
            return x1, g1
        if g2 < 0.0:
            return x2, g2
        if g1 < g2:
            b, x2, g2 = x2, x1, g1
            x1 = a + _GOLD * (b - a)
            g1 = _gk(_HERM[0], x1, which, sgn, t0, h, y0, f0, y1, f1, gs_dummy, yint, lo, hi, p, lay, data)
        else:
            a, x1, g1 = x1, x2, g2
            x2 = b - _GOLD * (b - a)
            g2 = _gk(_HERM[0], x2, which, sgn, t0, h, y0, f0, y1, f1, gs_dummy, yint, lo, hi, p, lay, data)
        if b - a < 1e-9:
            break
    return (x1, g1) if g1 < g2 else (x2, g2)


@njit
def _first_root(gs, which, sgn, rate0, rate1, t0, h, y0, f0, y1, f1, yint, lo, hi, p, lay, data, tol):
    """Earliest theta in (0, 1] where the signed function g = gs[which] turns negative, or 2.0."""
    for k in range(1, NS + 1):
        if gs[which, k] < 0.0:
            return _illinois(_HERM[0], (k - 1) / NS, max(gs[which, k - 1], 0.0), k / NS, gs[which, k],
                             which, sgn, t0, h, y0, f0, y1, f1, gs, yint, lo, hi, p, lay, data, tol)
    # no sign change at a sample: look for a dip between samples (grazing)
    for k in range(0, NS + 1):
        gk = gs[which, k]
        a = -1.0
        b = -1.0
        if 0 < k < NS:
            gl = gs[which, k - 1]
            gr = gs[which, k + 1]
            if gk <= gl and gk <= gr:
                curv = gl - 2.0 * gk + gr
                pred = gk - (gl - gr) ** 2 / (8.0 * curv) if curv > 0.0 else gk
                if pred < 0.5 * gk:
                    a, b = (k - 1) / NS, (k + 1) / NS
        elif which == 0 and k == 0 and rate0 < 0.0 and gk < -rate0 * h / NS and gs[0, 1] > gk:
            a, b = 0.0, 1.0 / NS
        elif which == 0 and k == NS and rate1 > 0.0 and gk < rate1 * h / NS and gs[0, NS - 1] > gk:
            a, b = (NS - 1.0) / NS, 1.0
        if a >= 0.0:
            tm, gm = _golden_min(a, b, which, sgn, t0, h, y0, f0, y1, f1, gs, yint, lo, hi, p, lay, data)
            if gm < 0.0:
                ga = _gk(_HERM[0], a, which, sgn, t0, h, y0, f0, y1, f1, gs, yint, lo, hi, p, lay, data) if a > 0.0 \
                    else 0.0
                return _illinois(_HERM[0], a, max(ga, 0.0), tm, gm, which, sgn, t0, h, y0, f0, y1, f1, gs,
                                 yint, lo, hi, p, lay, data, tol)
    return 2.0


@njit
def _near(g0, g1, d0, d1):
    """Pre-test on the cubic Hermite of g itself (values g0, g1, slopes h g'): could g reach zero?

    True when g1 < 0 or the cubic's minimum on [0, 1] comes within 5 % of max(|g0|, |g1|) of zero;
    the cubic is as accurate (O(h^4)) as the sampled state interpolant that decides afterwards."""
    if g1 < 0.0:
        return True
    c2 = -3.0 * g0 - 2.0 * d0 + 3.0 * g1 - d1
    c3 = 2.0 * g0 + d0 - 2.0 * g1 + d1
    lo = g1 if d0 >= 0.0 else min(g0, g1)     # right after a switch g0 ~ 0 moving away: not "near"
    # stationary points: d0 + 2 c2 x + 3 c3 x^2 = 0
    a, b, c = 3.0 * c3, 2.0 * c2, d0
    if a != 0.0:
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            r = math.sqrt(disc)
            for x in ((-b - r) / (2.0 * a), (-b + r) / (2.0 * a)):
                if 0.0 < x < 1.0:
                    lo = min(lo, g0 + x * (d0 + x * (c2 + x * c3)))
    elif b != 0.0:
        x = -c / b
        if 0.0 < x < 1.0:
            lo = min(lo, g0 + x * (d0 + x * (c2 + x * c3)))
    return lo <= 0.05 * max(abs(g0), abs(g1))


@njit
def _single_crossing(g0, g1, d0, d1):
    """The cubic Hermite of g falls from g0 >= 0 to g1 < 0 without a stationary point in (0, 1):
    one crossing, found without sampling (grazing dips need a turning point, so none hides here)."""
    if not (g0 >= 0.0 and g1 < 0.0 and d0 < 0.0 and d1 < 0.0):
        return False
    c2 = -3.0 * g0 - 2.0 * d0 + 3.0 * g1 - d1
    c3 = 2.0 * g0 + d0 - 2.0 * g1 + d1
    a, b, c = 3.0 * c3, 2.0 * c2, d0                 # g' = c + b x + a x^2, negative at both ends
    if a < 0.0:                                      # concave g': its maximum may rise to >= 0 inside
        x = -b / (2.0 * a)
        if 0.0 < x < 1.0 and c + x * (b + x * a) >= 0.0:
            return False
    return True                                      # convex or linear g' < 0 at both ends: < 0 between


@njit
def locate(t0, h, y0, f0, y1, f1, yint, lo, hi, p, lay, data, s_lam, s_phi, watch_phi, gs, tol):
    """(theta, which) of a joint's first switching event in the step, theta in (0, 1]; which = -1:
    none. lo..hi: the joint's translational states; p, lay, data: its rows.

    which 0: lambda crosses (contact onset or separation); 1: phi crosses (the normal force changes
    sign inside contact). ``gs`` is scratch (3, NS + 1); its row 2 keeps lambda, phi and their rates
    at both ends ([0:4] at t0, [4:8] at t0 + h); with row 2 [NS] = 1 (set by the caller after an
    accepted step without a switch) the end values of the last call are this call's start values.
    tol is the root tolerance in theta.
    """
    nf = 2 if (watch_phi and s_lam > 0.0) else 1
    ends = gs[2]
    if ends[NS] == 1.0:              # the caller vouches: y0 is where the last accepted step ended
        l0, p0, ld0, pd0 = ends[4], ends[5], ends[6], ends[7]
    else:
        l0, p0, ld0, pd0 = rates(t0, y0, f0, p, lay, data)
    l1, p1, ld1, pd1 = rates(t0 + h, y1, f1, p, lay, data)
    ends[0], ends[1], ends[2], ends[3] = l0, p0, ld0, pd0
    ends[4], ends[5], ends[6], ends[7] = l1, p1, ld1, pd1
    ends[NS] = 0.0
    near_l = _near(s_lam * l0, s_lam * l1, s_lam * h * ld0, s_lam * h * ld1)
    near_p = nf == 2 and _near(s_phi * p0, s_phi * p1, s_phi * h * pd0, s_phi * h * pd1)
    if not (near_l or near_p):
        return 2.0, -1
    # a plain crossing (no turning point of g in the step, the other function clear): no sampling.
    # Not with the force off inside lambda > 0, where the caller reads the lambda samples.
    if s_lam < 0.0 or contact_on(s_lam, s_phi, p):
        one_l = _single_crossing(s_lam * l0, s_lam * l1, s_lam * h * ld0, s_lam * h * ld1)
        one_p = nf == 2 and _single_crossing(s_phi * p0, s_phi * p1, s_phi * h * pd0, s_phi * h * pd1)
        if (one_l or not near_l) and (one_p or not near_p):
            best = 2.0
            which = -1
            if one_l:
                best = _illinois(_HERM[0], 0.0, s_lam * l0, 1.0, s_lam * l1, 0, s_lam, t0, h, y0, f0,
                                 y1, f1, gs, yint, lo, hi, p, lay, data, tol)
                which = 0
            if one_p:
                th = _illinois(_HERM[0], 0.0, s_phi * p0, 1.0, s_phi * p1, 1, s_phi, t0, h, y0, f0,
                               y1, f1, gs, yint, lo, hi, p, lay, data, tol)
                if th < best:
                    best = th
                    which = 1
            return best, which
    gs[0, 0] = s_lam * l0                            # switching() at the ends = rates()' first three
    gs[1, 0] = s_phi * p0
    rate0 = ld0
    for k in range(1, NS):
        theta = k / NS
        hermite(theta, h, y0, f0, y1, f1, yint, lo, hi)
        lam, phi, _ = switching(t0 + theta * h, yint, p, lay, data)
        gs[0, k] = s_lam * lam
        gs[1, k] = s_phi * phi
    gs[0, NS] = s_lam * l1
    gs[1, NS] = s_phi * p1
    rate1 = ld1
    best = 2.0
    which = -1
    for f in range(nf):
        sgn = s_lam if f == 0 else s_phi
        th = _first_root(gs, f, sgn, s_lam * rate0, s_lam * rate1, t0, h, y0, f0, y1, f1, yint, lo, hi,
                         p, lay, data, tol)
        if th < best:
            best = th
            which = f
    return best, which
