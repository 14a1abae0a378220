"""One joint of the truss (eq. 19 as a first-order state equation, eq. 20-23), reduced per scene.

Bodies: the ball (mass m, inertia I) on its link (Ks, Cs) to its anchor, and the socket, either
prescribed (its motion is the excitation, eq. 20-24) or dynamic (m1 on K1, C1 to its base):

    m r2''  = F_c + F_f - Ks (r2 - a) - Cs (r2' - a')                 (eq. 13a-c, 19)
    I w2'   = R2 n x F_f                                              (eq. 13d-f, sphere: no gyroscopic term)
    m1 r1'' = -(F_c + F_f) - K1 (r1 - b) - C1 (r1' - b')              (dynamic socket)

For the cell the anchor a is the ground and the base b moves with the excitation; in a truss
(``physics.layout``) the anchor is the next socket and the base the previous ball. Every kernel here
takes one joint's constants ``p`` (a row of ``P``), its layout row ``lay`` (of ``L``: where its states
and its base and anchor are in y) and its per-run data row ``data`` (of ``D``).

"Model only what a scene needs": a joint's block of the state holds only what the scene uses.

    [ r2 (nd) | v2 (nd) | r1, v1 (nd each, dynamic socket) | w2 (nr), orientation (no) (friction) ]

with nd = 2 (planar) or 3, nr = 1 or 3 spin components, and the orientation a rotation angle about z
(planar) or a unit quaternion (x, y, z, w) (spatial). A frictionless scene has no rotational states:
the ball's spin stays at its initial value and its orientation is known in closed form.

The excitation (socket displacement, or base displacement for a dynamic socket) is
``c + v (t - t0) + a sin(w t)`` with vectors c, v, a: harmonic (a = A dir) and piecewise linear
sampled sources (ARMA, topic) share one kernel. These and the friction coefficient in effect are
per-run data (``data``, the ``D_*`` fields), written by the excitation source and the run loop; the
scene's constants are the model's ``P`` (``P_*``), never written during a run (MuJoCo's mjData /
mjModel). The integrators' held modes (contact signs, friction mode) are the integrators' own state.
"""
from __future__ import annotations

import math
from collections import namedtuple

from ..core.jit import njit
from . import contact, friction
from .layout import (D_EXA, D_EXC, D_EXT0, D_EXV, D_EXW, D_MU, D_PHC, D_PHS, D_PHT, L_ANCHOR, L_BASE,  # noqa: F401
                     L_OFF, L_W, N_DATA, N_PARAMS, P_ALPHA, P_C1, P_CONTACT, P_CP, P_CS, P_DELTA, P_DYN,
                     P_EXP, P_FRICTION, P_I, P_K1, P_KCOS0, P_KORDER, P_KP, P_KS, P_KSIN0, P_KVAR, P_M,
                     P_M1, P_MC, P_MU, P_ND, P_R2, P_ROT, P_VREG, P_W1, P_W2, P_ZETA, Layout, new_data)

PHASE_SPAN = 1.0   # [rad]: |w (t - t_r)| up to which ``harmonic`` uses its polynomials
_S3, _S5, _S7, _S9, _S11, _S13, _S15, _S17 = (1.0 / math.factorial(k) for k in range(3, 18, 2))
_C4, _C6, _C8, _C10, _C12, _C14, _C16, _C18 = (1.0 / math.factorial(k) for k in range(4, 19, 2))


@njit
def set_phase_reference(t, data):
    """Make t the phase reference of ``harmonic``: the integrators call it where an interval starts."""
    data[D_PHT] = t
    data[D_PHS] = math.sin(data[D_EXW] * t)
    data[D_PHC] = math.cos(data[D_EXW] * t)


@njit(inline="always")
def harmonic(t, data):
    """(sin w t, cos w t) of the excitation.

    Within PHASE_SPAN of the reference t_r, by angle addition from the stored sin, cos(w t_r) and
    Taylor polynomials of d = w (t - t_r) (truncation < 1e-17 for |d| <= 1 rad): about half the cost
    of the libm call, which every right-hand side and switching function pays otherwise. Farther away,
    libm. Invariant: data[D_PHS], data[D_PHC] = sin, cos(w t_r) for the current w (the excitation
    source and ``set_phase_reference`` keep it)."""
    w = data[D_EXW]
    d = w * (t - data[D_PHT])
    if abs(d) > PHASE_SPAN:
        return math.sin(w * t), math.cos(w * t)
    d2 = d * d                                     # Estrin's scheme: short dependency chains
    d4 = d2 * d2
    d8 = d4 * d4
    sd = d * ((1.0 - d2 * _S3) + d4 * (_S5 - d2 * _S7)
              + d8 * ((_S9 - d2 * _S11) + d4 * (_S13 - d2 * _S15) + d8 * _S17))
    cd = ((1.0 - 0.5 * d2) + d4 * (_C4 - d2 * _C6)
          + d8 * ((_C8 - d2 * _C10) + d4 * (_C12 - d2 * _C14) + d8 * (_C16 - d2 * _C18)))
    s0 = data[D_PHS]
    c0 = data[D_PHC]
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@njit(inline="always")
def excitation(t, data):
    """Excitation displacement and velocity at time t (socket or base)."""
    s, c = harmonic(t, data)
    c *= data[D_EXW]
    dt = t - data[D_EXT0]
    return (data[D_EXC] + data[D_EXV] * dt + data[D_EXA] * s,
            data[D_EXC + 1] + data[D_EXV + 1] * dt + data[D_EXA + 1] * s,
            data[D_EXC + 2] + data[D_EXV + 2] * dt + data[D_EXA + 2] * s,
            data[D_EXV] + data[D_EXA] * c, data[D_EXV + 1] + data[D_EXA + 1] * c, data[D_EXV + 2] + data[D_EXA + 2] * c)


@njit(inline="always")
def _load3(y, start, nd):
    if nd == 3:
        return y[start], y[start + 1], y[start + 2]
    return y[start], y[start + 1], 0.0


@njit(inline="always")
def spins(y, p, lay):
    """Ball spin w2: from the state, or the constant initial spin of a frictionless scene."""
    nd = int(p[P_ND])
    if (p[P_ROT] != 0.0) == 0:
        return p[P_W2], p[P_W2 + 1], p[P_W2 + 2]
    k = lay[L_W]
    if nd == 3:
        return y[k], y[k + 1], y[k + 2]
    return 0.0, 0.0, y[k]


#: Relative kinematics of the joint (eq. 2a): d = r2 - r1, dv = v2 - v1, the socket r1, v1, its base
#: b, db/dt (the excitation for the first socket: its base's motion when dynamic, its own when
#: prescribed; the previous ball in a truss) and the ball's anchor a, da/dt (the ground, zero, for the
#: last joint; the next socket in a truss).
Relative = namedtuple("Relative", "dx dy dz dvx dvy dvz r1x r1y r1z v1x v1y v1z bx by bz bdx bdy bdz "
                                  "ax ay az adx ady adz")

#: Everything the derivatives and the outputs need: ``Relative``'s socket, base and anchor, the
#: penetration lambda (eq. 5) and the contact + friction force on the ball (eq. 1, 11) and its torque
#: about the ball centre (eq. 13).
JointState = namedtuple("JointState", "r1x r1y r1z v1x v1y v1z bx by bz bdx bdy bdz ax ay az adx ady adz "
                                      "lam fx fy fz tx ty tz kp")


@njit(inline="always")
def relative_motion(t, y, p, lay, data):
    """``Relative`` at (t, y) (eq. 2a)."""
    nd = int(p[P_ND])
    o = lay[L_OFF]
    r2x, r2y, r2z = _load3(y, o, nd)
    v2x, v2y, v2z = _load3(y, o + nd, nd)
    base = lay[L_BASE]
    if base < 0:
        bx, by, bz, bdx, bdy, bdz = excitation(t, data)
    else:
        bx, by, bz = _load3(y, base, nd)
        bdx, bdy, bdz = _load3(y, base + nd, nd)
    if (p[P_DYN] != 0.0):
        r1x, r1y, r1z = _load3(y, o + 2 * nd, nd)
        v1x, v1y, v1z = _load3(y, o + 3 * nd, nd)
    else:
        r1x, r1y, r1z, v1x, v1y, v1z = bx, by, bz, bdx, bdy, bdz
    anchor = lay[L_ANCHOR]
    if anchor < 0:
        ax = ay = az = adx = ady = adz = 0.0
    else:
        ax, ay, az = _load3(y, anchor, nd)
        adx, ady, adz = _load3(y, anchor + nd, nd)
    return Relative(r2x - r1x, r2y - r1y, r2z - r1z, v2x - v1x, v2y - v1y, v2z - v1z,
                    r1x, r1y, r1z, v1x, v1y, v1z, bx, by, bz, bdx, bdy, bdz, ax, ay, az, adx, ady, adz)


@njit(inline="always")
def _socket_axes(t, nx, ny, nz, p):
    """n in the socket's body axes: rotated back by the socket's constant spin w1 over t (Rodrigues)."""
    wx, wy, wz = p[P_W1], p[P_W1 + 1], p[P_W1 + 2]
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    if rate == 0.0:
        return nx, ny, nz
    kx, ky, kz = wx / rate, wy / rate, wz / rate
    c = math.cos(rate * t)
    s = -math.sin(rate * t)                               # the inverse rotation
    cx, cy, cz = friction.cross(kx, ky, kz, nx, ny, nz)
    kn = (kx * nx + ky * ny + kz * nz) * (1.0 - c)
    return nx * c + cx * s + kx * kn, ny * c + cy * s + ky * kn, nz * c + cz * s + kz * kn


@njit(inline="always")
def _lobes(nsx, nsy, p):
    """(Re w, Re k z^(k-1), Im k z^(k-1)) with z = (n_x + i n_y) e^(-i theta0), w = z^k, in the socket's axes."""
    zr = nsx * p[P_KCOS0] + nsy * p[P_KSIN0]
    zi = nsy * p[P_KCOS0] - nsx * p[P_KSIN0]
    k = int(p[P_KORDER])
    pr, pi = 1.0, 0.0                                     # z^(k-1)
    for _ in range(k - 1):
        pr, pi = pr * zr - pi * zi, pr * zi + pi * zr
    return pr * zr - pi * zi, k * pr, k * pi


@njit(inline="always")
def contact_coefficients(t, dx, dy, dz, U, p):
    """(Kp, Cp) of the contact in direction n = d / U: the constants, or the paper's assumptions when
    set (direction-dependent stiffness in the socket's axes; constant damping ratio). Costs two
    tests when they are off."""
    kp = p[P_KP]
    if p[P_KVAR] != 0.0 and U > 0.0:
        nsx, nsy, _ = _socket_axes(t, dx / U, dy / U, dz / U, p)
        kp *= 1.0 + p[P_KVAR] * _lobes(nsx, nsy, p)[0]
    cp = p[P_CP] if p[P_ZETA] == 0.0 else 2.0 * p[P_ZETA] * math.sqrt(kp * p[P_MC])
    return kp, cp


@njit(inline="always")
def contact_coefficient_rates(t, nx, ny, nz, ndx, ndy, ndz, kp, p):
    """d/dt of (Kp, Cp) along a motion with dn/dt = nd (zero unless the paper's assumptions are set)."""
    if p[P_KVAR] == 0.0:
        return 0.0, 0.0
    nsx, nsy, nsz = _socket_axes(t, nx, ny, nz, p)
    dsx, dsy, _ = _socket_axes(t, ndx, ndy, ndz, p)
    wx, wy, wz = p[P_W1], p[P_W1 + 1], p[P_W1 + 2]
    cx, cy, _ = friction.cross(wx, wy, wz, nsx, nsy, nsz)  # dn_s/dt = R^T dn/dt - w1 x n_s
    dsx -= cx
    dsy -= cy
    dzr = dsx * p[P_KCOS0] + dsy * p[P_KSIN0]
    dzi = dsy * p[P_KCOS0] - dsx * p[P_KSIN0]
    _, gr, gi = _lobes(nsx, nsy, p)                       # d Re(z^k)/dt = Re(k z^(k-1) dz/dt)
    dkp = p[P_KP] * p[P_KVAR] * (gr * dzr - gi * dzi)
    dcp = 0.0 if p[P_ZETA] == 0.0 else p[P_ZETA] * math.sqrt(p[P_MC] / kp) * dkp
    return dkp, dcp


@njit(inline="always")
def joint_wrench(t, fn, mu_fn, U, nx, ny, nz, j, y, p, lay, data, mode):
    """The joint force law: force and torque on the ball from a normal force F_n along -n (eq. 1)
    and a friction magnitude ``mu_fn`` (eq. 11) by the scene's friction law (eq. 8-12, the
    dissipative default, or exact Coulomb in friction mode ``mode``), torque R2 n x F_f (eq. 13).
    The one place both ``rhs`` (state-decided contact) and the event-driven integrators (mode-held
    contact) take the force from. j: ``Relative``."""
    fx = -fn * nx
    fy = -fn * ny
    fz = -fn * nz                                        # eq. 1
    tx = ty = tz = 0.0
    if (p[P_ROT] != 0.0) and mu_fn != 0.0:
        if has_stick_state(p):
            ffx, ffy, ffz, _ = coulomb_mode_force(t, y, p, lay, data, j, U, nx, ny, nz, fn, mu_fn, mode)
        else:
            w2x, w2y, w2z = spins(y, p, lay)
            ffx, ffy, ffz = friction.friction_force(
                p[P_FRICTION], mu_fn, p[P_R2], U, nx, ny, nz, j.dvx, j.dvy, j.dvz,
                w2x, w2y, w2z, p[P_W1], p[P_W1 + 1], p[P_W1 + 2], p[P_VREG])
        if int(p[P_ND]) == 2:
            ffz = 0.0
        fx += ffx
        fy += ffy
        fz += ffz
        r = p[P_R2]
        tx, ty, tz = friction.cross(r * nx, r * ny, r * nz, ffx, ffy, ffz)   # eq. 13
    return fx, fy, fz, tx, ty, tz


@njit(inline="always")
def has_stick_state(p):
    """The Coulomb law with v_reg below the stick band v_s (``friction.STICK_SPEED``; 0: exact):
    stick, slip and depart modes instead of the creep through the regularisation."""
    return p[P_FRICTION] == friction.COULOMB and p[P_VREG] < friction.STICK_SPEED


@njit(inline="always")
def slip_inverse_mass(p):
    """kappa: tangential slip acceleration per unit tangential force at the contact,
    1/m + R2^2/I (+ 1/m1 for a dynamic socket): translation and spin of a sphere (eq. 13)."""
    k = 1.0 / p[P_M] + p[P_R2] * p[P_R2] / p[P_I]
    if p[P_DYN] != 0.0:
        k += 1.0 / p[P_M1]
    return k


@njit(inline="always")
def slip_and_stick_force(t, y, p, lay, data, j, U, nx, ny, nz, fn):
    """(v_t, F_s): the tangential slip v_t and the friction force F_s that keeps it constant.

    dv_t/dt = g + kappa F_f for a tangential F_f, with g the slip acceleration without friction
    (normal force, links, socket motion; from eq. 13, 19): F_s = -g / kappa. v_t = P_n s with
    s = dv + w2 x R2 n - w1 x (U + R2) n, so dv_t/dt = P_n ds/dt - (s . n) dn/dt."""
    r = p[P_R2]
    w2x, w2y, w2z = spins(y, p, lay)
    w1x, w1y, w1z = p[P_W1], p[P_W1 + 1], p[P_W1 + 2]
    vtx, vty, vtz = friction.slip_velocity(r, U, nx, ny, nz, j.dvx, j.dvy, j.dvz,
                                           w2x, w2y, w2z, w1x, w1y, w1z)
    nd = int(p[P_ND])
    o = lay[L_OFF]
    r2x, r2y, r2z = _load3(y, o, nd)
    v2x, v2y, v2z = _load3(y, o + nd, nd)
    if lay[L_ANCHOR] >= 0:                                    # the link pulls to a moving anchor
        r2x, r2y, r2z = r2x - j.ax, r2y - j.ay, r2z - j.az
        v2x, v2y, v2z = v2x - j.adx, v2y - j.ady, v2z - j.adz
    inv_m = 1.0 / p[P_M]
    ax = (-fn * nx - p[P_KS] * r2x - p[P_CS] * v2x) * inv_m      # the ball without friction
    ay = (-fn * ny - p[P_KS] * r2y - p[P_CS] * v2y) * inv_m
    az = (-fn * nz - p[P_KS] * r2z - p[P_CS] * v2z) * inv_m
    if p[P_DYN] != 0.0:
        m1 = p[P_M1]
        ax -= (fn * nx - p[P_K1] * (j.r1x - j.bx) - p[P_C1] * (j.v1x - j.bdx)) / m1
        ay -= (fn * ny - p[P_K1] * (j.r1y - j.by) - p[P_C1] * (j.v1y - j.bdy)) / m1
        az -= (fn * nz - p[P_K1] * (j.r1z - j.bz) - p[P_C1] * (j.v1z - j.bdz)) / m1
    else:                                # the prescribed socket's acceleration, -w^2 a sin(w t)
        sn, _ = harmonic(t, data)        # (only the first socket is prescribed: data is its row)
        k = data[D_EXW] * data[D_EXW] * sn
        ax += k * data[D_EXA]
        ay += k * data[D_EXA + 1]
        az += k * data[D_EXA + 2]
    if nd == 2:
        az = 0.0
    u_dot = j.dvx * nx + j.dvy * ny + j.dvz * nz
    ndx = (j.dvx - u_dot * nx) / U
    ndy = (j.dvy - u_dot * ny) / U
    ndz = (j.dvz - u_dot * nz) / U
    arm = U + r
    bx, by, bz = friction.cross(w2x, w2y, w2z, r * ndx, r * ndy, r * ndz)
    cx, cy, cz = friction.cross(w1x, w1y, w1z, u_dot * nx + arm * ndx, u_dot * ny + arm * ndy,
                                u_dot * nz + arm * ndz)
    sdx = ax + bx - cx
    sdy = ay + by - cy
    sdz = az + bz - cz                                        # ds/dt without friction
    sdn = sdx * nx + sdy * ny + sdz * nz
    s_n = u_dot                                               # s . n = dU/dt (w x n is tangential)
    inv_k = -1.0 / slip_inverse_mass(p)
    return (vtx, vty, vtz, inv_k * (sdx - sdn * nx - s_n * ndx), inv_k * (sdy - sdn * ny - s_n * ndy),
            inv_k * (sdz - sdn * nz - s_n * ndz))


@njit(inline="always")
def coulomb_mode_force(t, y, p, lay, data, j, U, nx, ny, nz, fn, mu_fn, mode):
    """(F_f, mode) of the Coulomb law with a stick state in ``mode`` (friction.AUTO: the mode the state
    implies). SLIP is the regularised law itself (exact at v_reg = 0) and needs only the slip v_t;
    STICK and DEPART also the force F_s that keeps it constant."""
    if mode == friction.SLIP or mode == friction.AUTO:
        w2x, w2y, w2z = spins(y, p, lay)
        vtx, vty, vtz = friction.slip_velocity(p[P_R2], U, nx, ny, nz, j.dvx, j.dvy, j.dvz,
                                               w2x, w2y, w2z, p[P_W1], p[P_W1 + 1], p[P_W1 + 2])
        speed = math.sqrt(vtx * vtx + vty * vty + vtz * vtz)
        if mode == friction.SLIP or speed >= friction.STICK_SPEED:
            ffx, ffy, ffz = friction.coulomb_slip_force(mu_fn, vtx, vty, vtz, p[P_VREG])
            return ffx, ffy, ffz, friction.SLIP
    _, _, _, fsx, fsy, fsz = slip_and_stick_force(t, y, p, lay, data, j, U, nx, ny, nz, fn)
    size = math.sqrt(fsx * fsx + fsy * fsy + fsz * fsz)
    if mode == friction.AUTO:
        mode = friction.STICK if size <= mu_fn else friction.DEPART
    if mode == friction.STICK:
        return fsx, fsy, fsz, mode
    if size == 0.0:
        return 0.0, 0.0, 0.0, mode
    k = mu_fn / size
    return k * fsx, k * fsy, k * fsz, mode


@njit
def joint_state(t, y, p, lay, data):
    """``JointState`` at (t, y): contact decided by the state itself, S(lambda) of eq. 4."""
    j = relative_motion(t, y, p, lay, data)
    U = math.sqrt(j.dx * j.dx + j.dy * j.dy + j.dz * j.dz)   # eq. 2b
    lam = U - p[P_DELTA]                                     # eq. 5
    fx = fy = fz = tx = ty = tz = 0.0
    if lam >= 0.0 and U > 0.0:                               # S(lambda), eq. 4
        nx = j.dx / U
        ny = j.dy / U
        nz = j.dz / U                                        # eq. 3
        u_dot = j.dvx * nx + j.dvy * ny + j.dvz * nz         # eq. 2c
        kp, cp = contact_coefficients(t, j.dx, j.dy, j.dz, U, p)
        fn = contact.normal_force(p[P_CONTACT], lam, u_dot, kp, cp, p[P_EXP], p[P_ALPHA])
        fx, fy, fz, tx, ty, tz = joint_wrench(t, fn, data[D_MU] * abs(fn), U, nx, ny, nz, j, y, p, lay,
                                              data, friction.AUTO)
    else:
        kp = 0.0
    return JointState(j.r1x, j.r1y, j.r1z, j.v1x, j.v1y, j.v1z, j.bx, j.by, j.bz, j.bdx, j.bdy, j.bdz,
                      j.ax, j.ay, j.az, j.adx, j.ady, j.adz, lam, fx, fy, fz, tx, ty, tz, kp)


@njit(inline="always")
def assemble(y, p, lay, j, fx, fy, fz, tx, ty, tz, out):
    """Derivatives of the joint's block from the joint force/torque on the ball (eq. 13, 19;
    dq/dt = 1/2 (0, w) q); j: a ``Relative`` or ``JointState`` (socket, base, anchor)."""
    nd = int(p[P_ND])
    o = lay[L_OFF]
    inv_m = 1.0 / p[P_M]
    for i in range(nd):
        out[o + i] = y[o + nd + i]
    if lay[L_ANCHOR] < 0:                               # the ground
        out[o + nd] = (fx - p[P_KS] * y[o] - p[P_CS] * y[o + nd]) * inv_m
        out[o + nd + 1] = (fy - p[P_KS] * y[o + 1] - p[P_CS] * y[o + nd + 1]) * inv_m
        if nd == 3:
            out[o + 5] = (fz - p[P_KS] * y[o + 2] - p[P_CS] * y[o + 5]) * inv_m
    else:                                               # the next socket
        out[o + nd] = (fx - p[P_KS] * (y[o] - j.ax) - p[P_CS] * (y[o + nd] - j.adx)) * inv_m
        out[o + nd + 1] = (fy - p[P_KS] * (y[o + 1] - j.ay) - p[P_CS] * (y[o + nd + 1] - j.ady)) * inv_m
        if nd == 3:
            out[o + 5] = (fz - p[P_KS] * (y[o + 2] - j.az) - p[P_CS] * (y[o + 5] - j.adz)) * inv_m
    k = o + 2 * nd
    if (p[P_DYN] != 0.0):
        m1 = p[P_M1]
        k1 = p[P_K1]
        c1 = p[P_C1]
        for i in range(nd):
            out[k + i] = y[k + nd + i]
        out[k + nd] = (-fx - k1 * (j.r1x - j.bx) - c1 * (j.v1x - j.bdx)) / m1
        out[k + nd + 1] = (-fy - k1 * (j.r1y - j.by) - c1 * (j.v1y - j.bdy)) / m1
        if nd == 3:
            out[k + nd + 2] = (-fz - k1 * (j.r1z - j.bz) - c1 * (j.v1z - j.bdz)) / m1
        k += 2 * nd
    if (p[P_ROT] != 0.0):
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
def joint_rhs(t, y, p, lay, data, out):
    """dy/dt of the joint's block of the reduced state into ``out`` (eq. 19, 23)."""
    j = joint_state(t, y, p, lay, data)
    assemble(y, p, lay, j, j.fx, j.fy, j.fz, j.tx, j.ty, j.tz, out)


@njit
def gap(t, y, p, lay, data):
    """lambda(t, y) = |r2 - r1| - delta of the joint: contact starts/ends at its zeros (eq. 5)."""
    return joint_state(t, y, p, lay, data).lam


@njit
def friction_relaxation_rate(t, y, p, lay, data):
    """kappa mu |F_n| / v_reg [1/s]: the rate at which the regularised Coulomb law relaxes a slip
    below v_reg (its stiffness near v_t = 0); 0 without contact or friction, or with a stick state."""
    if p[P_FRICTION] != friction.COULOMB or has_stick_state(p) or p[P_ROT] == 0.0:
        return 0.0                         # (with a stick state the slip law is not used below v_s)
    s = joint_state(t, y, p, lay, data)
    if s.lam < 0.0:
        return 0.0
    j = relative_motion(t, y, p, lay, data)
    U = math.sqrt(j.dx * j.dx + j.dy * j.dy + j.dz * j.dz)
    fn = abs(s.fx * j.dx + s.fy * j.dy + s.fz * j.dz) / U
    return slip_inverse_mass(p) * data[D_MU] * fn / p[P_VREG]


@njit(inline="always")
def joint_energy(y, p, lay, j):
    """The joint's share of the mechanical energy: its ball's and socket's kinetic energy, its ball's
    link spring (to the anchor), the first socket's base spring (a later socket's base link is the
    previous ball's) and the contact spring (potential of the clearance law); j its ``JointState``."""
    nd = int(p[P_ND])
    o = lay[L_OFF]
    e = 0.0
    anchored = lay[L_ANCHOR] >= 0
    for i in range(nd):
        a = (j.ax, j.ay, j.az)[i] if anchored else 0.0
        e += 0.5 * p[P_M] * y[o + nd + i] ** 2 + 0.5 * p[P_KS] * (y[o + i] - a) ** 2
    if (p[P_DYN] != 0.0):
        k = o + 2 * nd
        base = (j.bx, j.by, j.bz)
        first = lay[L_BASE] < 0
        for i in range(nd):
            if first:
                e += 0.5 * p[P_M1] * y[k + nd + i] ** 2 + 0.5 * p[P_K1] * (y[k + i] - base[i]) ** 2
            else:
                e += 0.5 * p[P_M1] * y[k + nd + i] ** 2
    w2x, w2y, w2z = spins(y, p, lay)
    e += 0.5 * p[P_I] * (w2x * w2x + w2y * w2y + w2z * w2z)
    e += contact.contact_potential(p[P_CONTACT], j.lam, j.kp, p[P_EXP])   # Kp(n) when it varies
    return e


# ---- output columns of ``outputs`` (per joint) -----------------------------------------------
O_SOCKET, O_FORCE, O_TORQUE, O_EXCITATION = 0, 3, 6, 9   # 3 columns each
O_LAMBDA, O_ENERGY = 12, 13
N_OUT = 14


@njit(inline="always")
def joint_outputs(t, y, p, lay, data, row):
    """One joint's outputs at (t, y) into ``row``: socket position, force, torque, excitation
    (the socket's base: the excitation, or the previous ball), lambda, its share of the energy."""
    j = joint_state(t, y, p, lay, data)
    row[O_SOCKET], row[O_SOCKET + 1], row[O_SOCKET + 2] = j.r1x, j.r1y, j.r1z
    row[O_FORCE], row[O_FORCE + 1], row[O_FORCE + 2] = j.fx, j.fy, j.fz
    row[O_TORQUE], row[O_TORQUE + 1], row[O_TORQUE + 2] = j.tx, j.ty, j.tz
    row[O_EXCITATION], row[O_EXCITATION + 1], row[O_EXCITATION + 2] = j.bx, j.by, j.bz
    row[O_LAMBDA] = j.lam
    row[O_ENERGY] = joint_energy(y, p, lay, j)
