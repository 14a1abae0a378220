"""RODAS4 step (numba): linearly implicit, L-stable, for very stiff contact (large Kp or Cp, sticking friction).

The Jacobian J = df/dy and f_t = df/dt of the mode-held field are forward differences (n + 1
evaluations), formed once per accepted point and reused after rejections; I/(gamma h) - J is
factorised by LU with partial pivoting (n <= 17, so a small in-house kernel beats LAPACK calls).
"""
from __future__ import annotations

import math

from ..core.jit import njit
from ..physics import truss_cell as tc
from .switched import contact_on, rhs_mode, switching
from .base import C_EVALS
from .tableaus import RODAS4

_A, _G, _B, _E, _C, _D = RODAS4.A, RODAS4.G, RODAS4.B, RODAS4.E, RODAS4.C, RODAS4.D
_GAMMA = RODAS4.gamma
TIME_SCALE = 0.1   # [s] of the df/dt difference: dt = 1.5e-9 s at any t


@njit
def jacobian(t, y, f0, p, data, sl, sp, J, ft, ytmp, ftmp):
    """Forward-difference df/dy (columns) and df/dt; returns the number of evaluations."""
    n = y.shape[0]
    for j in range(n):
        ytmp[j] = y[j]
    for j in range(n):
        d = 1.5e-8 * max(abs(y[j]), 1e-3)
        ytmp[j] = y[j] + d
        rhs_mode(t, ytmp, p, data, sl, sp, ftmp)
        ytmp[j] = y[j]
        for i in range(n):
            J[i, j] = (ftmp[i] - f0[i]) / d
    lam, _, _ = switching(t, y, p, data)
    centre = lam + p[tc.P_DELTA] < 1e-9
    if centre:
        _linear_position_columns(p, data, contact_on(sl, sp, p), J)
    # df/dt: the field's own time scale is the excitation's (and the socket's spin), not |t|; a step
    # relative to |t| (1.5e-8 t) made f_t wrong by ~1e-8 w t (relative) at late times and RODAS4 crawl
    # (1.5e6 steps per simulated second at t = 60 s against 6.6e4 at t = 0.2 s)
    dt = 1.5e-8 * TIME_SCALE
    rhs_mode(t + dt, y, p, data, sl, sp, ftmp)
    for i in range(n):
        ft[i] = 0.0 if centre else (ftmp[i] - f0[i]) / ((t + dt) - t)
    return n + 1


@njit
def _linear_position_columns(p, data, on, J):
    """At the socket centre (|d| < 1 nm, zero clearance) n = d/|d| is not differentiable and the
    difference quotients blow up; the position columns are replaced by the springs' linear part
    (Ks, K1, and Kp when in contact) and f_t by 0, which keeps the method stable (a W-method step
    there, lower order for that one step)."""
    nd = int(p[tc.P_ND])
    kp = p[tc.P_KP] if on else 0.0
    cols = 2 if (p[tc.P_DYN] != 0.0) else 1
    for b in range(cols):
        for i in range(nd):
            j = 2 * nd * b + i
            for r in range(J.shape[0]):
                J[r, j] = 0.0
            J[nd + i, j] = (-(p[tc.P_KS] + kp) if b == 0 else kp) / p[tc.P_M]
            if cols == 2:
                J[3 * nd + i, j] = (kp if b == 0 else -(p[tc.P_K1] + kp)) / p[tc.P_M1]


@njit
def lu_factor(M, piv):
    """In-place LU with partial pivoting; False when singular."""
    n = M.shape[0]
    for k in range(n):
        m = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big = abs(M[i, k])
                m = i
        piv[k] = m
        if big == 0.0:
            return False
        if m != k:
            for j in range(n):
                M[k, j], M[m, j] = M[m, j], M[k, j]
        inv = 1.0 / M[k, k]
        for i in range(k + 1, n):
            M[i, k] *= inv
            f = M[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    M[i, j] -= f * M[k, j]
    return True


@njit
def lu_solve(M, piv, b):
    n = M.shape[0]
    for k in range(n):
        m = piv[k]
        if m != k:
            b[k], b[m] = b[m], b[k]
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= M[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= M[i, j] * b[j]
        b[i] = acc / M[i, i]


@njit
def rodas4_step(t, y, f0, h, p, data, sl, sp, rtol, atol, K, ytmp, ynew, fnew, J, M, piv, ft, jac_ok, cnt):
    """One RODAS4 step; returns the error norm (inf when I/(gamma h) - J is singular)."""
    n = y.shape[0]
    if jac_ok[0] == 0:
        cnt[C_EVALS] += jacobian(t, y, f0, p, data, sl, sp, J, ft, ytmp, fnew)
        jac_ok[0] = 1
    fac = 1.0 / (_GAMMA * h)
    for i in range(n):
        for j in range(n):
            M[i, j] = -J[i, j]
        M[i, i] += fac
    if not lu_factor(M, piv):
        return math.inf
    for s in range(6):
        if s == 0:
            for i in range(n):
                fnew[i] = f0[i]
        else:
            for i in range(n):
                acc = 0.0
                for j in range(s):
                    acc += _A[s, j] * K[j, i]
                ytmp[i] = y[i] + acc
            rhs_mode(t + _C[s] * h, ytmp, p, data, sl, sp, fnew)
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _G[s, j] * K[j, i]
            K[s, i] = fnew[i] + acc / h + h * _D[s] * ft[i]
        lu_solve(M, piv, K[s])
    err = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(6):
            acc += _B[j] * K[j, i]
        ynew[i] = y[i] + acc
        sc = atol + rtol * max(abs(y[i]), abs(ynew[i]))
        err += (K[5, i] / sc) ** 2
    rhs_mode(t + h, ynew, p, data, sl, sp, fnew)
    cnt[C_EVALS] += 6
    return math.sqrt(err / n)
