"""The jointed truss cell of eq. 19 as a first-order state equation (eq. 20-23), reduced per scene.

Bodies: the ball (mass m, inertia I) on link 2 (Ks, Cs) to ground, and the socket, either prescribed
(its motion is the excitation, eq. 20-24) or dynamic (m1 on K1, C1 to a base moving with the excitation):

    m r2''  = F_c + F_f - Ks r2 - Cs r2'                              (eq. 13a-c, 19)
    I w2'   = R2 n x F_f                                              (eq. 13d-f, sphere: no gyroscopic term)
    m1 r1'' = -(F_c + F_f) - K1 (r1 - b) - C1 (r1' - b')              (dynamic socket)

"Model only what a scene needs": the state holds only what the scene uses.

    y = [ r2 (nd) | v2 (nd) | r1, v1 (nd each, dynamic socket) | w2 (nr), orientation (no) (friction) ]

with nd = 2 (planar) or 3, nr = 1 or 3 spin components, and the orientation a rotation angle about z
(planar) or a unit quaternion (x, y, z, w) (spatial). A frictionless scene has no rotational states:
the ball's spin stays at its initial value and its orientation is known in closed form.

The excitation (socket displacement, or base displacement for a dynamic socket) is
``c + v (t - t0) + a sin(w t)`` with vectors c, v, a: harmonic (a = A dir) and piecewise linear
sampled sources (ARMA, topic) share one kernel; the run loop updates c, v per output interval.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.jit import njit
from . import contact, friction

# ---- parameter vector p -----------------------------------------------------------------------
P_M, P_I, P_KS, P_CS, P_M1, P_K1, P_C1 = 0, 1, 2, 3, 4, 5, 6
P_DELTA, P_R2, P_KP, P_CP, P_EXP, P_ALPHA, P_MU, P_VREG = 7, 8, 9, 10, 11, 12, 13, 14
P_W1 = 15        # 3: socket spin
P_W2 = 18        # 3: ball spin (frictionless scenes: constant)
P_EXC = 21       # 3: c
P_EXV = 24       # 3: v
P_EXA = 27       # 3: a
P_EXW = 30       # w
P_EXT0 = 31      # t0
P_PHT, P_PHS, P_PHC = 32, 33, 34   # phase reference t_r and sin, cos(w t_r) (``set_phase_reference``)
N_PARAMS = 35

# ---- configuration vector cfg (int64) -------------------------------------------------------
C_ND, C_ROT, C_DYN, C_CONTACT, C_FRICTION = 0, 1, 2, 3, 4
N_CFG = 5


@dataclass(frozen=True)
class Layout:
    """Offsets of each block in the state vector; -1 where a block is absent."""

    nd: int
    rotation: bool
    dynamic: bool

    @property
    def nr(self) -> int:
        return (1 if self.nd == 2 else 3) if self.rotation else 0

    @property
    def no(self) -> int:
        return (1 if self.nd == 2 else 4) if self.rotation else 0

    @property
    def r2(self) -> slice:
        return slice(0, self.nd)

    @property
    def v2(self) -> slice:
        return slice(self.nd, 2 * self.nd)

    @property
    def r1(self) -> slice | None:
        return slice(2 * self.nd, 3 * self.nd) if self.dynamic else None

    @property
    def v1(self) -> slice | None:
        return slice(3 * self.nd, 4 * self.nd) if self.dynamic else None

    @property
    def _rot0(self) -> int:
        return (4 if self.dynamic else 2) * self.nd

    @property
    def w2(self) -> slice | None:
        return slice(self._rot0, self._rot0 + self.nr) if self.rotation else None

    @property
    def orientation(self) -> slice | None:
        return slice(self._rot0 + self.nr, self._rot0 + self.nr + self.no) if self.rotation else None

    @property
    def size(self) -> int:
        return self._rot0 + self.nr + self.no

    @property
    def position_indices(self) -> np.ndarray:
        """Indices of the translational displacements (r2, and r1 for a dynamic socket)."""
        idx = list(range(self.nd))
        if self.dynamic:
            idx += list(range(2 * self.nd, 3 * self.nd))
        return np.array(idx, dtype=np.int64)


PHASE_SPAN = 1.0   # [rad]: |w (t - t_r)| up to which ``harmonic`` uses its polynomials
_S3, _S5, _S7, _S9, _S11, _S13, _S15, _S17 = (1.0 / math.factorial(k) for k in range(3, 18, 2))
_C4, _C6, _C8, _C10, _C12, _C14, _C16, _C18 = (1.0 / math.factorial(k) for k in range(4, 19, 2))


@njit
def set_phase_reference(t, p):
    """Make t the phase reference of ``harmonic``: the integrators call it where an interval starts."""
    p[P_PHT] = t
    p[P_PHS] = math.sin(p[P_EXW] * t)
    p[P_PHC] = math.cos(p[P_EXW] * t)


@njit(inline="always")
def harmonic(t, p):
    """(sin w t, cos w t) of the excitation.

    Within PHASE_SPAN of the reference t_r, by angle addition from the stored sin, cos(w t_r) and
    Taylor polynomials of d = w (t - t_r) (truncation < 1e-17 for |d| <= 1 rad): about half the cost
    of the libm call, which every right-hand side and switching function pays otherwise. Farther away,
    libm. Invariant: p[P_PHS], p[P_PHC] = sin, cos(w t_r) for the current w (model and
    ``set_phase_reference`` keep it)."""
    w = p[P_EXW]
    d = w * (t - p[P_PHT])
    if abs(d) > PHASE_SPAN:
        return math.sin(w * t), math.cos(w * t)
    d2 = d * d                                     # Estrin's scheme: short dependency chains
    d4 = d2 * d2
    d8 = d4 * d4
    sd = d * ((1.0 - d2 * _S3) + d4 * (_S5 - d2 * _S7)
              + d8 * ((_S9 - d2 * _S11) + d4 * (_S13 - d2 * _S15) + d8 * _S17))
    cd = ((1.0 - 0.5 * d2) + d4 * (_C4 - d2 * _C6)
          + d8 * ((_C8 - d2 * _C10) + d4 * (_C12 - d2 * _C14) + d8 * (_C16 - d2 * _C18)))
    s0 = p[P_PHS]
    c0 = p[P_PHC]
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@njit(inline="always")
def excitation(t, p):
    """Excitation displacement and velocity at time t (socket or base)."""
    s, c = harmonic(t, p)
    c *= p[P_EXW]
    dt = t - p[P_EXT0]
    return (p[P_EXC] + p[P_EXV] * dt + p[P_EXA] * s,
            p[P_EXC + 1] + p[P_EXV + 1] * dt + p[P_EXA + 1] * s,
            p[P_EXC + 2] + p[P_EXV + 2] * dt + p[P_EXA + 2] * s,
            p[P_EXV] + p[P_EXA] * c, p[P_EXV + 1] + p[P_EXA + 1] * c, p[P_EXV + 2] + p[P_EXA + 2] * c)


@njit(inline="always")
def _load3(y, start, nd):
    if nd == 3:
        return y[start], y[start + 1], y[start + 2]
    return y[start], y[start + 1], 0.0


@njit(inline="always")
def _spins(y, p, cfg):
    nd = cfg[C_ND]
    if cfg[C_ROT] == 0:
        return p[P_W2], p[P_W2 + 1], p[P_W2 + 2]
    k = (4 if cfg[C_DYN] else 2) * nd
    if nd == 3:
        return y[k], y[k + 1], y[k + 2]
    return 0.0, 0.0, y[k]


@njit
def joint_state(t, y, p, cfg):
    """Kinematics and joint forces: everything the derivatives and the outputs need.

    Returns (r1 x3, v1 x3, b x3, bd x3, lam, Fx, Fy, Fz, Tx, Ty, Tz): socket position/velocity,
    base position/velocity (= socket for a prescribed socket), penetration (eq. 5), contact +
    friction force on the ball (eq. 1, 11) and its torque (eq. 13).
    """
    nd = cfg[C_ND]
    r2x, r2y, r2z = _load3(y, 0, nd)
    v2x, v2y, v2z = _load3(y, nd, nd)
    bx, by, bz, bdx, bdy, bdz = excitation(t, p)
    if cfg[C_DYN]:
        r1x, r1y, r1z = _load3(y, 2 * nd, nd)
        v1x, v1y, v1z = _load3(y, 3 * nd, nd)
    else:
        r1x, r1y, r1z, v1x, v1y, v1z = bx, by, bz, bdx, bdy, bdz
    dx = r2x - r1x
    dy = r2y - r1y
    dz = r2z - r1z
    U = math.sqrt(dx * dx + dy * dy + dz * dz)           # eq. 2b
    lam = U - p[P_DELTA]                                 # eq. 5
    fx = fy = fz = tx = ty = tz = 0.0
    if lam >= 0.0 and U > 0.0:                           # S(lambda), eq. 4
        nx = dx / U
        ny = dy / U
        nz = dz / U                                      # eq. 3
        dvx = v2x - v1x
        dvy = v2y - v1y
        dvz = v2z - v1z
        u_dot = dvx * nx + dvy * ny + dvz * nz           # eq. 2c
        fn = contact.normal_force(cfg[C_CONTACT], lam, u_dot, p[P_KP], p[P_CP], p[P_EXP], p[P_ALPHA])
        fx = -fn * nx
        fy = -fn * ny
        fz = -fn * nz                                    # eq. 1
        if cfg[C_ROT] and p[P_MU] != 0.0:
            w2x, w2y, w2z = _spins(y, p, cfg)
            ffx, ffy, ffz = friction.friction_force(
                cfg[C_FRICTION], p[P_MU] * abs(fn), p[P_R2], U, nx, ny, nz, dvx, dvy, dvz,
                w2x, w2y, w2z, p[P_W1], p[P_W1 + 1], p[P_W1 + 2], p[P_VREG])
            if nd == 2:
                ffz = 0.0
            fx += ffx
            fy += ffy
            fz += ffz
            r = p[P_R2]
            tx, ty, tz = friction.cross(r * nx, r * ny, r * nz, ffx, ffy, ffz)   # eq. 13
    return (r1x, r1y, r1z, v1x, v1y, v1z, bx, by, bz, bdx, bdy, bdz, lam, fx, fy, fz, tx, ty, tz)


@njit(inline="always")
def assemble(y, p, cfg, r1x, r1y, r1z, bx, by, bz, bdx, bdy, bdz, v1x, v1y, v1z,
             fx, fy, fz, tx, ty, tz, out):
    """Derivatives from the joint force/torque on the ball (eq. 13, 19; dq/dt = 1/2 (0, w) q)."""
    nd = cfg[C_ND]
    inv_m = 1.0 / p[P_M]
    for i in range(nd):
        out[i] = y[nd + i]
    out[nd] = (fx - p[P_KS] * y[0] - p[P_CS] * y[nd]) * inv_m
    out[nd + 1] = (fy - p[P_KS] * y[1] - p[P_CS] * y[nd + 1]) * inv_m
    if nd == 3:
        out[5] = (fz - p[P_KS] * y[2] - p[P_CS] * y[5]) * inv_m
    k = 2 * nd
    if cfg[C_DYN]:
        m1 = p[P_M1]
        k1 = p[P_K1]
        c1 = p[P_C1]
        for i in range(nd):
            out[k + i] = y[k + nd + i]
        out[k + nd] = (-fx - k1 * (r1x - bx) - c1 * (v1x - bdx)) / m1
        out[k + nd + 1] = (-fy - k1 * (r1y - by) - c1 * (v1y - bdy)) / m1
        if nd == 3:
            out[k + nd + 2] = (-fz - k1 * (r1z - bz) - c1 * (v1z - bdz)) / m1
        k += 2 * nd
    if cfg[C_ROT]:
        inv_i = 1.0 / p[P_I]
        if nd == 2:
            out[k] = tz * inv_i
            out[k + 1] = y[k]
        else:
            wx, wy, wz = y[k], y[k + 1], y[k + 2]
            qx, qy, qz, qw = y[k + 3], y[k + 4], y[k + 5], y[k + 6]
            out[k] = tx * inv_i
            out[k + 1] = ty * inv_i
            out[k + 2] = tz * inv_i
            out[k + 3] = 0.5 * (wx * qw + wy * qz - wz * qy)
            out[k + 4] = 0.5 * (wy * qw + wz * qx - wx * qz)
            out[k + 5] = 0.5 * (wz * qw + wx * qy - wy * qx)
            out[k + 6] = 0.5 * (-wx * qx - wy * qy - wz * qz)


@njit
def rhs(t, y, p, cfg, out):
    """dy/dt of the reduced truss-cell state into ``out`` (eq. 19, 23)."""
    (r1x, r1y, r1z, v1x, v1y, v1z, bx, by, bz, bdx, bdy, bdz,
     lam, fx, fy, fz, tx, ty, tz) = joint_state(t, y, p, cfg)
    assemble(y, p, cfg, r1x, r1y, r1z, bx, by, bz, bdx, bdy, bdz, v1x, v1y, v1z,
             fx, fy, fz, tx, ty, tz, out)


@njit
def gap(t, y, p, cfg):
    """lambda(t, y) = |r2 - r1| - delta: contact starts/ends at its zeros (eq. 5)."""
    return joint_state(t, y, p, cfg)[12]


@njit
def energy(t, y, p, cfg):
    """Mechanical energy: kinetic + link springs + contact spring (potential of the clearance law)."""
    return _energy(y, p, cfg, joint_state(t, y, p, cfg))


@njit(inline="always")
def _energy(y, p, cfg, j):
    """``energy`` from the state and its ``joint_state`` j (base position j[6:9], lambda j[12])."""
    nd = cfg[C_ND]
    e = 0.0
    for i in range(nd):
        e += 0.5 * p[P_M] * y[nd + i] ** 2 + 0.5 * p[P_KS] * y[i] ** 2
    if cfg[C_DYN]:
        k = 2 * nd
        base = (j[6], j[7], j[8])
        for i in range(nd):
            e += 0.5 * p[P_M1] * y[k + nd + i] ** 2 + 0.5 * p[P_K1] * (y[k + i] - base[i]) ** 2
    w2x, w2y, w2z = _spins(y, p, cfg)
    e += 0.5 * p[P_I] * (w2x * w2x + w2y * w2y + w2z * w2z)
    e += contact.contact_potential(cfg[C_CONTACT], j[12], p[P_KP], p[P_EXP])
    return e


@njit
def outputs(ts, Y, p, cfg, out):
    """Per sample: socket position (3), force (3), torque (3), excitation (3), lambda, energy -> out (N, 14).

    Each sample is its own phase reference, so an output does not depend on where the last
    integration interval started (the node's per-sample and ``simulate``'s block outputs agree)."""
    for i in range(ts.shape[0]):
        set_phase_reference(ts[i], p)
        j = joint_state(ts[i], Y[i], p, cfg)
        out[i, 0] = j[0]
        out[i, 1] = j[1]
        out[i, 2] = j[2]
        for c in range(6):
            out[i, 3 + c] = j[13 + c]
        out[i, 9] = j[6]
        out[i, 10] = j[7]
        out[i, 11] = j[8]
        out[i, 12] = j[12]
        out[i, 13] = _energy(Y[i], p, cfg, j)
