"""RODAS4 step (numba): linearly implicit, L-stable, for very stiff contact (large Kp or Cp, sticking friction).

The Jacobian J = df/dy and f_t = df/dt of the mode-held field are forward differences, formed once
per accepted point and reused after rejections; I/(gamma h) - J is factorised by LU with partial
pivoting. A single joint (n <= 19) keeps the dense matrix (a small in-house kernel beats LAPACK
calls). A truss's Jacobian is banded: joint k's equations read only its own block and the
translational states of its base and anchor (the neighbouring joints), so its columns are differenced
in three groups of blocks three joints apart (their rows never overlap: Curtis, Powell and Reid's
grouping), 3 x the largest block of evaluations instead of one per state, and the matrix is stored and
factorised as a band (LAPACK's gbtrf layout: A(i, j) at AB[kl + ku + i - j, j]); cost and memory are
linear in the number of joints.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.jit import njit
from ..physics import truss_cell as tc
from ..physics.layout import L_ANCHOR, L_BASE, L_OFF, L_SIZE
from .base import C_EVALS
from .switched import M_SL, M_SP, contact_on, rhs_mode, switching
from .tableaus import RODAS4

_A, _G, _B, _E, _C, _D = RODAS4.A, RODAS4.G, RODAS4.B, RODAS4.E, RODAS4.C, RODAS4.D
_GAMMA = RODAS4.gamma
TIME_SCALE = 0.1   # [s] of the df/dt difference: dt = 1.5e-9 s at any t


def bandwidths(L: np.ndarray, nd: int) -> tuple[int, int]:
    """(kl, ku): how far below and above the diagonal the truss's Jacobian reaches (each joint's block,
    its base's and its anchor's position and velocity columns); (-1, -1): one joint (dense)."""
    if L.shape[0] == 1:
        return -1, -1
    kl = ku = 0
    for row in L:
        lo, hi = int(row[L_OFF]), int(row[L_OFF] + row[L_SIZE]) - 1
        cols = [lo, hi] + [int(s) + d for s in (row[L_BASE], row[L_ANCHOR]) if s >= 0 for d in (0, 2 * nd - 1)]
        kl = max(kl, hi - min(cols))
        ku = max(ku, max(cols) - lo)
    return kl, ku


def jacobian_arrays(n: int, band: tuple[int, int]) -> np.ndarray:
    """JM: J and the matrix to factorise, dense (2, n, n) or banded (2, 2 kl + ku + 1, n)."""
    kl, ku = band
    return np.zeros((2, n, n)) if kl < 0 else np.zeros((2, 2 * kl + ku + 1, n))


@njit
def _centre(t, y, P, L, D, k):
    """Joint k sits at its socket centre (|d| < 1 nm: zero clearance), where n = d/|d| is not
    differentiable."""
    lam, _, _ = switching(t, y, P[k], L[k], D[k])
    return lam + P[k, tc.P_DELTA] < 1e-9


@njit(inline="always")
def _difference(value):
    """The forward difference's step for a state component."""
    return 1.5e-8 * max(abs(value), 1e-3)


@njit
def jacobian(t, y, f0, P, L, D, modes, J, ft, ytmp, ftmp):
    """Forward-difference df/dy (columns, dense) and df/dt; returns the number of evaluations."""
    n = y.shape[0]
    for j in range(n):
        ytmp[j] = y[j]
    for j in range(n):
        d = _difference(y[j])
        ytmp[j] = y[j] + d
        rhs_mode(t, ytmp, P, L, D, modes, ftmp)
        ytmp[j] = y[j]
        for i in range(n):
            J[i, j] = (ftmp[i] - f0[i]) / d
    centre = False
    for k in range(P.shape[0]):
        if _centre(t, y, P, L, D, k):
            centre = True
            _linear_position_columns(P[k], L[k], contact_on(modes[k, M_SL], modes[k, M_SP], P[k]), J, -1)
    return n + 1 + _time_derivative(t, y, f0, P, L, D, modes, ft, ftmp, centre)


@njit
def _time_derivative(t, y, f0, P, L, D, modes, ft, ftmp, centre):
    """df/dt. The field's own time scale is the excitation's (and the socket's spin), not |t|: a step
    relative to |t| (1.5e-8 t) made f_t wrong by ~1e-8 w t (relative) at late times and RODAS4 crawl
    (1.5e6 steps per simulated second at t = 60 s against 6.6e4 at t = 0.2 s)."""
    dt = 1.5e-8 * TIME_SCALE
    rhs_mode(t + dt, y, P, L, D, modes, ftmp)
    for i in range(y.shape[0]):
        ft[i] = 0.0 if centre else (ftmp[i] - f0[i]) / ((t + dt) - t)
    return 0


@njit
def band_jacobian(t, y, f0, P, L, D, modes, J, ku, ft, ytmp, ftmp):
    """The truss's banded df/dy (J(i, c) at J[ku + i - c, c]) in three groups of joint blocks, and
    df/dt; returns the number of evaluations."""
    n = y.shape[0]
    N = P.shape[0]
    for i in range(n):
        ytmp[i] = y[i]
    for r in range(J.shape[0]):
        for c in range(n):
            J[r, c] = 0.0
    widest = 0
    for k in range(N):
        widest = max(widest, L[k, L_SIZE])
    evals = 0
    for group in range(3):
        for local in range(widest):
            any_column = False
            for k in range(group, N, 3):          # perturb column `local` of every block in the group
                if local < L[k, L_SIZE]:
                    c = L[k, L_OFF] + local
                    ytmp[c] = y[c] + _difference(y[c])
                    any_column = True
            if not any_column:
                continue
            rhs_mode(t, ytmp, P, L, D, modes, ftmp)
            evals += 1
            for k in range(group, N, 3):
                if local < L[k, L_SIZE]:
                    c = L[k, L_OFF] + local
                    d = _difference(y[c])
                    ytmp[c] = y[c]
                    for b in range(max(k - 1, 0), min(k + 2, N)):   # the rows it can reach
                        for i in range(L[b, L_OFF], L[b, L_OFF] + L[b, L_SIZE]):
                            J[ku + i - c, c] = (ftmp[i] - f0[i]) / d
    centre = False
    for k in range(N):
        if _centre(t, y, P, L, D, k):
            centre = True
            _linear_position_columns(P[k], L[k], contact_on(modes[k, M_SL], modes[k, M_SP], P[k]), J, ku)
    return evals + 1 + _time_derivative(t, y, f0, P, L, D, modes, ft, ftmp, centre)


@njit(inline="always")
def _set(J, ku, i, c, value):
    """J(i, c) = value, dense (ku < 0) or banded."""
    if ku < 0:
        J[i, c] = value
    else:
        J[ku + i - c, c] = value


@njit
def _linear_position_columns(p, lay, on, J, ku):
    """At the socket centre (|d| < 1 nm, zero clearance) n = d/|d| is not differentiable and the
    difference quotients blow up; the joint's position columns within its block are replaced by the
    springs' linear part (Ks, K1, and Kp when in contact) and f_t by 0, which keeps the method stable
    (a W-method step there, lower order for that one step)."""
    nd = int(p[tc.P_ND])
    o = lay[L_OFF]
    kp = p[tc.P_KP] if on else 0.0
    cols = 2 if (p[tc.P_DYN] != 0.0) else 1
    for b in range(cols):
        for i in range(nd):
            j = o + 2 * nd * b + i
            for r in range(o, o + lay[L_SIZE]):
                _set(J, ku, r, j, 0.0)
            _set(J, ku, o + nd + i, j, (-(p[tc.P_KS] + kp) if b == 0 else kp) / p[tc.P_M])
            if cols == 2:
                _set(J, ku, o + 3 * nd + i, j, (kp if b == 0 else -(p[tc.P_K1] + kp)) / p[tc.P_M1])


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
def band_lu_factor(AB, kl, ku, piv):
    """In-place LU with partial pivoting of a band matrix (LAPACK gbtf2, unblocked): A(i, c) at
    AB[kl + ku + i - c, c], the first kl rows the room the row interchanges fill. False when singular."""
    n = AB.shape[1]
    kv = kl + ku
    for r in range(kl):
        for c in range(n):
            AB[r, c] = 0.0
    ju = 0
    for j in range(n):
        km = min(kl, n - 1 - j)
        jp = 0
        big = abs(AB[kv, j])
        for r in range(1, km + 1):
            if abs(AB[kv + r, j]) > big:
                big = abs(AB[kv + r, j])
                jp = r
        piv[j] = j + jp
        if big == 0.0:
            return False
        ju = max(ju, min(j + ku + jp, n - 1))
        if jp != 0:
            for c in range(j, ju + 1):
                a, b = kv + j - c, kv + j + jp - c
                AB[a, c], AB[b, c] = AB[b, c], AB[a, c]
        inv = 1.0 / AB[kv, j]
        for r in range(1, km + 1):
            AB[kv + r, j] *= inv
        for c in range(j + 1, ju + 1):
            u = AB[kv + j - c, c]
            if u != 0.0:
                for r in range(1, km + 1):
                    AB[kv + j + r - c, c] -= AB[kv + r, j] * u
    return True


@njit
def band_lu_solve(AB, kl, ku, piv, b):
    """Solve with ``band_lu_factor``'s factors (LAPACK gbtrs): L with the interchanges, then U."""
    n = AB.shape[1]
    kv = kl + ku
    for j in range(n):
        m = piv[j]
        if m != j:
            b[j], b[m] = b[m], b[j]
        km = min(kl, n - 1 - j)
        for r in range(1, km + 1):
            b[j + r] -= AB[kv + r, j] * b[j]
    for j in range(n - 1, -1, -1):
        b[j] /= AB[kv, j]
        for i in range(max(0, j - kv), j):
            b[i] -= AB[kv + i - j, j] * b[j]


@njit
def _factorise(J, M, piv, fac, band):
    """M = I/(gamma h) - J, factorised (dense or banded); False when singular."""
    kl, ku = band[0], band[1]
    if kl < 0:
        n = J.shape[0]
        for i in range(n):
            for j in range(n):
                M[i, j] = -J[i, j]
            M[i, i] += fac
        return lu_factor(M, piv)
    for r in range(kl + ku + 1):
        for c in range(J.shape[1]):
            M[kl + r, c] = -J[r, c]
    for c in range(J.shape[1]):
        M[kl + ku, c] += fac
    return band_lu_factor(M, kl, ku, piv)


@njit
def _solve(M, piv, b, band):
    if band[0] < 0:
        lu_solve(M, piv, b)
    else:
        band_lu_solve(M, band[0], band[1], piv, b)


@njit
def rodas4_step(t, y, f0, h, P, L, D, modes, rtol, atol, K, ytmp, ynew, fnew, J, M, piv, ft, jac_ok, cnt, band):
    """One RODAS4 step; returns the error norm (inf when I/(gamma h) - J is singular): the largest over
    the joints of each joint's scaled RMS error (``explicit_rk``)."""
    n = y.shape[0]
    if jac_ok[0] == 0:
        if band[0] < 0:
            cnt[C_EVALS] += jacobian(t, y, f0, P, L, D, modes, J, ft, ytmp, fnew)
        else:
            cnt[C_EVALS] += band_jacobian(t, y, f0, P, L, D, modes, J, band[1], ft, ytmp, fnew)
        jac_ok[0] = 1
    if not _factorise(J, M, piv, 1.0 / (_GAMMA * h), band):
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
            rhs_mode(t + _C[s] * h, ytmp, P, L, D, modes, fnew)
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _G[s, j] * K[j, i]
            K[s, i] = fnew[i] + acc / h + h * _D[s] * ft[i]
        _solve(M, piv, K[s], band)
    worst = 0.0
    for k in range(L.shape[0]):
        lo, hi = L[k, L_OFF], L[k, L_OFF] + L[k, L_SIZE]
        err = 0.0
        for i in range(lo, hi):
            acc = 0.0
            for j in range(6):
                acc += _B[j] * K[j, i]
            ynew[i] = y[i] + acc
            sc = atol + rtol * max(abs(y[i]), abs(ynew[i]))
            err += (K[5, i] / sc) ** 2
        e = math.sqrt(err / (hi - lo))
        if not e <= worst:
            worst = e
    rhs_mode(t + h, ynew, P, L, D, modes, fnew)
    cnt[C_EVALS] += 6
    return worst
