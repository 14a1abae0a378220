"""Embedded explicit Runge-Kutta steps (numba) on the mode-held field of ``switched``.

Each step function takes (t, y, f0 = f(t, y), h, the truss's rows P, L, D and the held modes) and
writes the new state into ``ynew`` and f(t + h, ynew) into ``fnew`` (FSAL: the next step's f0), and
returns the error norm (<= 1 accepts): the largest over the joints of each joint's scaled RMS error
with the scale atol + rtol max(|y|, |ynew|) per component (Hairer's norm per joint, so one joint's
error is not diluted by the others': with one joint it is Hairer's norm).

Stiffness detection (Hairer & Wanner's DOP853/DOPRI5 codes): the last two stages both sit at
t + h, so h |lambda| ~ h |f(ynew) - f(Y_s)| / |ynew - Y_s| estimates where the step sits in the
stability region; it is returned in ``hlam[0]`` (boundary ~6.1 for DOP853, ~3.3 for DOPRI5).
"""
from __future__ import annotations

import math

from ..core.jit import njit
from ..physics.layout import L_OFF, L_SIZE
from .switched import rhs_mode
from .tableaus import DOP853, DOPRI5

_A8, _B8, _C8, _E3, _E5 = DOP853.A, DOP853.B, DOP853.C, DOP853.E3, DOP853.E5
_A8X, _C8X, _D8 = DOP853.A_EXTRA, DOP853.C_EXTRA, DOP853.D
_A5, _B5, _C5, _E, _P5 = DOPRI5.A, DOPRI5.B, DOPRI5.C, DOPRI5.E, DOPRI5.P


@njit
def _stages(t, y, h, P, L, D, modes, K, ytmp, A, C, s_count):
    """Stages 1..s_count-1 (K[0] = f0 given): axpy form, zero coefficients skipped."""
    n = y.shape[0]
    for s in range(1, s_count):
        for i in range(n):
            ytmp[i] = y[i]
        for j in range(s):
            a = h * A[s, j]
            if a != 0.0:
                for i in range(n):
                    ytmp[i] += a * K[j, i]
        rhs_mode(t + C[s] * h, ytmp, P, L, D, modes, K[s])


@njit
def _lincomb(K, coef, s_count, out):
    """out = sum_j coef_j K_j over the first s_count stages (zero coefficients skipped)."""
    for i in range(out.shape[0]):
        out[i] = 0.0
    for j in range(s_count):
        c = coef[j]
        if c != 0.0:
            for i in range(out.shape[0]):
                out[i] += c * K[j, i]


@njit
def _scaled_rms(v, y, ynew, rtol, atol, L):
    """The largest over the joints of sqrt(mean over the joint's block of (v_i / (atol + rtol
    max(|y_i|, |ynew_i|)))^2); NaN when any is."""
    worst = 0.0
    for k in range(L.shape[0]):
        lo, hi = L[k, L_OFF], L[k, L_OFF] + L[k, L_SIZE]
        acc = 0.0
        for i in range(lo, hi):
            acc += (v[i] / (atol + rtol * max(abs(y[i]), abs(ynew[i])))) ** 2
        e = math.sqrt(acc / (hi - lo))
        if not e <= worst:
            worst = e
    return worst


@njit
def _stiffness(h, f1, fs, y1, ys):
    num = 0.0
    den = 0.0
    for i in range(y1.shape[0]):
        num += (f1[i] - fs[i]) ** 2
        den += (y1[i] - ys[i]) ** 2
    return h * math.sqrt(num / den) if den > 0.0 else 0.0


@njit
def _advance(t, y, f0, h, P, L, D, modes, K, ytmp, ynew, fnew, hlam, A, B, C, s_count):
    """Stages, the new state, its derivative (stored as stage s_count: FSAL), stiffness estimate."""
    for i in range(y.shape[0]):
        K[0, i] = f0[i]
    _stages(t, y, h, P, L, D, modes, K, ytmp, A, C, s_count)
    _lincomb(K, B, s_count, ynew)
    for i in range(y.shape[0]):
        ynew[i] = y[i] + h * ynew[i]
    rhs_mode(t + h, ynew, P, L, D, modes, fnew)
    for i in range(y.shape[0]):
        K[s_count, i] = fnew[i]
    hlam[0] = _stiffness(h, fnew, K[s_count - 1], ynew, ytmp)


@njit
def dop853_step(t, y, f0, h, P, L, D, modes, rtol, atol, K, ytmp, ynew, fnew, hlam):
    """One DOP853 step; error = SciPy's blend of the 5th and 3rd order estimates (Hairer's DOP853).

    Written out stage by stage as in Hairer's dop853.f (only the non-zero tableau entries, the
    sums kept in registers), with the new state, both error estimates and the error norm in one
    pass: about a third faster than the generic tableau loop, and equal to it to rounding (tested)."""
    n = y.shape[0]
    A = _A8
    k1, k2, k3, k4, k5, k6 = K[0], K[1], K[2], K[3], K[4], K[5]
    k7, k8, k9, k10, k11, k12 = K[6], K[7], K[8], K[9], K[10], K[11]
    for i in range(n):
        k1[i] = f0[i]
        ytmp[i] = y[i] + h * A[1, 0] * k1[i]
    rhs_mode(t + _C8[1] * h, ytmp, P, L, D, modes, k2)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[2, 0] * k1[i] + A[2, 1] * k2[i])
    rhs_mode(t + _C8[2] * h, ytmp, P, L, D, modes, k3)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[3, 0] * k1[i] + A[3, 2] * k3[i])
    rhs_mode(t + _C8[3] * h, ytmp, P, L, D, modes, k4)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[4, 0] * k1[i] + A[4, 2] * k3[i] + A[4, 3] * k4[i])
    rhs_mode(t + _C8[4] * h, ytmp, P, L, D, modes, k5)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[5, 0] * k1[i] + A[5, 3] * k4[i] + A[5, 4] * k5[i])
    rhs_mode(t + _C8[5] * h, ytmp, P, L, D, modes, k6)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[6, 0] * k1[i] + A[6, 3] * k4[i] + A[6, 4] * k5[i] + A[6, 5] * k6[i])
    rhs_mode(t + _C8[6] * h, ytmp, P, L, D, modes, k7)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[7, 0] * k1[i] + A[7, 3] * k4[i] + A[7, 4] * k5[i] + A[7, 5] * k6[i]
                              + A[7, 6] * k7[i])
    rhs_mode(t + _C8[7] * h, ytmp, P, L, D, modes, k8)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[8, 0] * k1[i] + A[8, 3] * k4[i] + A[8, 4] * k5[i] + A[8, 5] * k6[i]
                              + A[8, 6] * k7[i] + A[8, 7] * k8[i])
    rhs_mode(t + _C8[8] * h, ytmp, P, L, D, modes, k9)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[9, 0] * k1[i] + A[9, 3] * k4[i] + A[9, 4] * k5[i] + A[9, 5] * k6[i]
                              + A[9, 6] * k7[i] + A[9, 7] * k8[i] + A[9, 8] * k9[i])
    rhs_mode(t + _C8[9] * h, ytmp, P, L, D, modes, k10)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[10, 0] * k1[i] + A[10, 3] * k4[i] + A[10, 4] * k5[i] + A[10, 5] * k6[i]
                              + A[10, 6] * k7[i] + A[10, 7] * k8[i] + A[10, 8] * k9[i] + A[10, 9] * k10[i])
    rhs_mode(t + _C8[10] * h, ytmp, P, L, D, modes, k11)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[11, 0] * k1[i] + A[11, 3] * k4[i] + A[11, 4] * k5[i] + A[11, 5] * k6[i]
                              + A[11, 6] * k7[i] + A[11, 7] * k8[i] + A[11, 8] * k9[i] + A[11, 9] * k10[i]
                              + A[11, 10] * k11[i])
    rhs_mode(t + h, ytmp, P, L, D, modes, k12)
    B, E5, E3 = _B8, _E5, _E3
    err = 0.0
    for k in range(L.shape[0]):                  # the state, and each joint's error norm
        lo, hi = L[k, L_OFF], L[k, L_OFF] + L[k, L_SIZE]
        e5 = 0.0
        e3 = 0.0
        for i in range(lo, hi):
            ynew[i] = y[i] + h * (B[0] * k1[i] + B[5] * k6[i] + B[6] * k7[i] + B[7] * k8[i] + B[8] * k9[i]
                                  + B[9] * k10[i] + B[10] * k11[i] + B[11] * k12[i])
            d5 = (E5[0] * k1[i] + E5[5] * k6[i] + E5[6] * k7[i] + E5[7] * k8[i] + E5[8] * k9[i]
                  + E5[9] * k10[i] + E5[10] * k11[i] + E5[11] * k12[i])
            d3 = (E3[0] * k1[i] + E3[5] * k6[i] + E3[6] * k7[i] + E3[7] * k8[i] + E3[8] * k9[i]
                  + E3[9] * k10[i] + E3[10] * k11[i] + E3[11] * k12[i])
            w = 1.0 / (atol + rtol * max(abs(y[i]), abs(ynew[i])))
            e5 += (d5 * w) ** 2
            e3 += (d3 * w) ** 2
        if not (e5 == 0.0 and e3 == 0.0):
            e = abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * (hi - lo))
            if not e <= err:
                err = e
    rhs_mode(t + h, ynew, P, L, D, modes, fnew)
    for i in range(n):
        K[12, i] = fnew[i]
    hlam[0] = _stiffness(h, fnew, k12, ynew, ytmp)
    return err


@njit
def dopri5_step(t, y, f0, h, P, L, D, modes, rtol, atol, K, ytmp, ynew, fnew, hlam):
    """One Dormand-Prince 5(4) step (local extrapolation, FSAL)."""
    _advance(t, y, f0, h, P, L, D, modes, K, ytmp, ynew, fnew, hlam, _A5, _B5, _C5, 6)
    _lincomb(K, _E, 7, K[7])
    return abs(h) * _scaled_rms(K[7], y, ynew, rtol, atol, L)


@njit
def dop853_dense_prepare(t, y, h, P, L, D, modes, K, ytmp, ynew, F):
    """Order-7 continuous extension of the last DOP853 step (3 more stages, K[13:16]): F (7, n)."""
    n = y.shape[0]
    A, Dc = _A8X, _D8
    k1, k6, k7, k8, k9 = K[0], K[5], K[6], K[7], K[8]
    k10, k11, k12, k13 = K[9], K[10], K[11], K[12]
    k14, k15, k16 = K[13], K[14], K[15]
    for i in range(n):
        ytmp[i] = y[i] + h * (A[0, 0] * k1[i] + A[0, 6] * k7[i] + A[0, 7] * k8[i] + A[0, 8] * k9[i]
                              + A[0, 9] * k10[i] + A[0, 10] * k11[i] + A[0, 11] * k12[i] + A[0, 12] * k13[i])
    rhs_mode(t + _C8X[0] * h, ytmp, P, L, D, modes, k14)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[1, 0] * k1[i] + A[1, 5] * k6[i] + A[1, 6] * k7[i] + A[1, 7] * k8[i]
                              + A[1, 10] * k11[i] + A[1, 11] * k12[i] + A[1, 12] * k13[i] + A[1, 13] * k14[i])
    rhs_mode(t + _C8X[1] * h, ytmp, P, L, D, modes, k15)
    for i in range(n):
        ytmp[i] = y[i] + h * (A[2, 0] * k1[i] + A[2, 5] * k6[i] + A[2, 6] * k7[i] + A[2, 7] * k8[i]
                              + A[2, 8] * k9[i] + A[2, 12] * k13[i] + A[2, 13] * k14[i] + A[2, 14] * k15[i])
    rhs_mode(t + _C8X[2] * h, ytmp, P, L, D, modes, k16)
    for i in range(n):
        dy = ynew[i] - y[i]
        F[0, i] = dy
        F[1, i] = h * k1[i] - dy
        F[2, i] = 2.0 * dy - h * (k13[i] + k1[i])
        for r in range(4):
            F[3 + r, i] = h * (Dc[r, 0] * k1[i] + Dc[r, 5] * k6[i] + Dc[r, 6] * k7[i] + Dc[r, 7] * k8[i]
                               + Dc[r, 8] * k9[i] + Dc[r, 9] * k10[i] + Dc[r, 10] * k11[i] + Dc[r, 11] * k12[i]
                               + Dc[r, 12] * k13[i] + Dc[r, 13] * k14[i] + Dc[r, 14] * k15[i] + Dc[r, 15] * k16[i])


@njit
def dop853_dense(theta, y0, F, out, lo, hi):
    """y(t0 + theta h) from F (SciPy's Dop853DenseOutput), components lo..hi-1."""
    for i in range(lo, hi):
        acc = 0.0
        for r in range(6, -1, -1):
            acc += F[r, i]
            acc *= theta if (6 - r) % 2 == 0 else 1.0 - theta
        out[i] = y0[i] + acc


@njit
def dopri5_dense_prepare(h, K, Q):
    """Free order-4 continuous extension of the last DOPRI5 step: Q (4, n) = h K^T P."""
    n = K.shape[1]
    for r in range(4):
        for i in range(n):
            acc = 0.0
            for j in range(7):
                acc += K[j, i] * _P5[j, r]
            Q[r, i] = h * acc


@njit
def dopri5_dense(theta, y0, Q, out, lo, hi):
    for i in range(lo, hi):
        out[i] = y0[i] + theta * (Q[0, i] + theta * (Q[1, i] + theta * (Q[2, i] + theta * Q[3, i])))
