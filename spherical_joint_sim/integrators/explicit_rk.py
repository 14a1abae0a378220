"""Embedded explicit Runge-Kutta steps (numba) on the mode-held field of ``switched``.

Each step function takes (t, y, f0 = f(t, y), h, mode) and writes the new state into ``ynew`` and
f(t + h, ynew) into ``fnew`` (FSAL: the next step's f0), and returns the scaled RMS error norm
(<= 1 accepts) with the scale atol + rtol max(|y|, |ynew|) per component (Hairer's norm).

Stiffness detection (Hairer & Wanner's DOP853/DOPRI5 codes): the last two stages both sit at
t + h, so h |lambda| ~ h |f(ynew) - f(Y_s)| / |ynew - Y_s| estimates where the step sits in the
stability region; it is returned in ``hlam[0]`` (boundary ~6.1 for DOP853, ~3.3 for DOPRI5).
"""
from __future__ import annotations

import math

from .._jit import njit
from .switched import rhs_mode
from .tableaus import DOP853, DOPRI5

_A8, _B8, _C8, _E3, _E5 = DOP853.A, DOP853.B, DOP853.C, DOP853.E3, DOP853.E5
_A8X, _C8X, _D8 = DOP853.A_EXTRA, DOP853.C_EXTRA, DOP853.D
_A5, _B5, _C5, _E, _P5 = DOPRI5.A, DOPRI5.B, DOPRI5.C, DOPRI5.E, DOPRI5.P


@njit
def _stages(t, y, h, p, cfg, sl, sp, K, ytmp, A, C, s_count):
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
        rhs_mode(t + C[s] * h, ytmp, p, cfg, sl, sp, K[s])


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
def _scaled_square(v, y, ynew, rtol, atol):
    """sum_i (v_i / (atol + rtol max(|y_i|, |ynew_i|)))^2."""
    acc = 0.0
    for i in range(v.shape[0]):
        acc += (v[i] / (atol + rtol * max(abs(y[i]), abs(ynew[i])))) ** 2
    return acc


@njit
def _stiffness(h, f1, fs, y1, ys):
    num = 0.0
    den = 0.0
    for i in range(y1.shape[0]):
        num += (f1[i] - fs[i]) ** 2
        den += (y1[i] - ys[i]) ** 2
    return h * math.sqrt(num / den) if den > 0.0 else 0.0


@njit
def _advance(t, y, f0, h, p, cfg, sl, sp, K, ytmp, ynew, fnew, hlam, A, B, C, s_count):
    """Stages, the new state, its derivative (stored as stage s_count: FSAL), stiffness estimate."""
    K[0, :] = f0
    _stages(t, y, h, p, cfg, sl, sp, K, ytmp, A, C, s_count)
    _lincomb(K, B, s_count, ynew)
    for i in range(y.shape[0]):
        ynew[i] = y[i] + h * ynew[i]
    rhs_mode(t + h, ynew, p, cfg, sl, sp, fnew)
    K[s_count, :] = fnew
    hlam[0] = _stiffness(h, fnew, K[s_count - 1], ynew, ytmp)


@njit
def dop853_step(t, y, f0, h, p, cfg, sl, sp, rtol, atol, K, ytmp, ynew, fnew, hlam):
    """One DOP853 step; error = SciPy's blend of the 5th and 3rd order estimates (Hairer's DOP853)."""
    _advance(t, y, f0, h, p, cfg, sl, sp, K, ytmp, ynew, fnew, hlam, _A8, _B8, _C8, 12)
    _lincomb(K, _E5, 13, K[13])      # scratch rows (the dense-output stages overwrite them later)
    _lincomb(K, _E3, 13, K[14])
    e5 = _scaled_square(K[13], y, ynew, rtol, atol)
    e3 = _scaled_square(K[14], y, ynew, rtol, atol)
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * y.shape[0])


@njit
def dopri5_step(t, y, f0, h, p, cfg, sl, sp, rtol, atol, K, ytmp, ynew, fnew, hlam):
    """One Dormand-Prince 5(4) step (local extrapolation, FSAL)."""
    _advance(t, y, f0, h, p, cfg, sl, sp, K, ytmp, ynew, fnew, hlam, _A5, _B5, _C5, 6)
    _lincomb(K, _E, 7, K[7])
    return abs(h) * math.sqrt(_scaled_square(K[7], y, ynew, rtol, atol) / y.shape[0])


@njit
def dop853_dense_prepare(t, y, h, p, cfg, sl, sp, K, ytmp, ynew, F):
    """Order-7 continuous extension of the last DOP853 step (3 more stages): F (7, n)."""
    n = y.shape[0]
    for s in range(3):
        row = 13 + s
        for i in range(n):
            acc = 0.0
            for j in range(row):
                acc += _A8X[s, j] * K[j, i]
            ytmp[i] = y[i] + h * acc
        rhs_mode(t + _C8X[s] * h, ytmp, p, cfg, sl, sp, K[row])
    for i in range(n):
        dy = ynew[i] - y[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (K[12, i] + K[0, i])
        for r in range(4):
            acc = 0.0
            for j in range(16):
                acc += _D8[r, j] * K[j, i]
            F[3 + r, i] = h * acc


@njit
def dop853_dense(theta, y0, F, out, m):
    """y(t0 + theta h) from F (SciPy's Dop853DenseOutput), first m components."""
    for i in range(m):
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
def dopri5_dense(theta, y0, Q, out, m):
    for i in range(m):
        out[i] = y0[i] + theta * (Q[0, i] + theta * (Q[1, i] + theta * (Q[2, i] + theta * Q[3, i])))
