"""The truss cell (eq. 19, 23) with its contact mode held fixed over a step: smooth pieces + switching functions.

``truss_cell.rhs`` re-decides S(lambda) (eq. 4) at every evaluation, so a Runge-Kutta step that
straddles contact onset or separation differentiates a discontinuous field and its error estimate
is meaningless there. The event-driven methods instead hold the *mode* over a step and extend each
piece smoothly beyond its switching surface, locate the switch on the step's interpolant and
restart there. Two switching functions decide the mode:

* lambda = |r2 - r1| - delta (eq. 5): contact while lambda >= 0 (eq. 4);
* phi, the sign of the normal force inside contact: Cp dU/dt + Kp lambda (eq. 1, Kelvin-Voigt laws)
  or 1 + alpha dlambda/dt (Hunt-Crossley). ``kelvin_voigt_clamped`` and ``hunt_crossley`` carry no
  force while phi < 0; the printed ``kelvin_voigt`` pulls (tensile), and its friction mu |F_c|
  (eq. 11) has a kink at phi = 0.

In a held mode (``contact`` 1, ``s_phi`` = +-1) the normal force is the raw law F_n (extended to
lambda < 0, where it pulls) and the friction magnitude is mu s_phi F_n. With the mode that the state
itself implies, ``rhs_mode`` equals ``truss.rhs`` exactly (tested).

The held modes are the integrator's state, one row per joint of ``modes`` (float64 (N, N_MODES)): the
signs s_lambda, s_phi and the friction mode of the stick state (``friction.SLIP`` ...), with what the
event loop keeps per joint beside them (``driver``). Per-joint kernels take the joint's rows of the
constants, layout and data (``physics.layout``).
"""
from __future__ import annotations

import math

from ..core.jit import njit
from ..physics import contact, friction
from ..physics import truss_cell as tc
from ..physics.layout import L_OFF

#: columns of the per-joint modes array: the contact signs and the friction mode; driver adds its own
M_SL, M_SP, M_FMODE = 0, 1, 2


@njit(inline="always")
def raw_normal_force(law, lam, lam_dot, kp, cp, exponent, alpha):
    """F_n of eq. 1 without the clamp, extended smoothly to lambda < 0 (where it pulls)."""
    if law == contact.HUNT_CROSSLEY:
        lp = lam ** exponent if lam > 0.0 else -((-lam) ** exponent)
        return kp * lp * (1.0 + alpha * lam_dot)
    return cp * lam_dot + kp * lam


@njit
def switching(t, y, p, lay, data):
    """(lambda, phi, dlambda/dt) of a joint: penetration (eq. 5), the normal-force sign function, the
    rate (eq. 2c). Reads the joint's translational states (r, v) only."""
    j = tc.relative_motion(t, y, p, lay, data)
    dx, dy, dz, dvx, dvy, dvz = j.dx, j.dy, j.dz, j.dvx, j.dvy, j.dvz
    U = math.sqrt(dx * dx + dy * dy + dz * dz)
    lam = U - p[tc.P_DELTA]
    u_dot = (dx * dvx + dy * dvy + dz * dvz) / U if U > 0.0 else 0.0
    if p[tc.P_CONTACT] == contact.HUNT_CROSSLEY:
        return lam, 1.0 + p[tc.P_ALPHA] * u_dot, u_dot
    kp, cp = tc.contact_coefficients(t, dx, dy, dz, U, p)
    return lam, cp * u_dot + kp * lam, u_dot


@njit
def rates(t, y, f, p, lay, data):
    """(lambda, phi, dlambda/dt, dphi/dt) from a state and its derivative f (for the cubic pre-test).

    d^2U/dt^2 = (|dv|^2 - (dU/dt)^2) / U + n . (a2 - a1), a1 the socket acceleration (prescribed:
    the excitation's, -w^2 a sin(w t))."""
    nd = int(p[tc.P_ND])
    o = lay[L_OFF]
    j = tc.relative_motion(t, y, p, lay, data)
    dx, dy, dz, dvx, dvy, dvz = j.dx, j.dy, j.dz, j.dvx, j.dvy, j.dvz
    U = math.sqrt(dx * dx + dy * dy + dz * dz)
    lam = U - p[tc.P_DELTA]
    if U == 0.0:                      # as ``switching`` there (its first three values, always)
        phi0 = 1.0 if p[tc.P_CONTACT] == contact.HUNT_CROSSLEY else p[tc.P_KP] * lam
        return lam, phi0, 0.0, 0.0
    ax, ay, az = tc._load3(f, o + nd, nd)
    if (p[tc.P_DYN] != 0.0):
        a1x, a1y, a1z = tc._load3(f, o + 3 * nd, nd)
    else:                             # prescribed: a1 = -w^2 a sin(w t) = -w^2 (b - c - v (t - t0)),
        w2 = -data[tc.D_EXW] ** 2        # b as relative_motion evaluated it (no second sin)
        tau = t - data[tc.D_EXT0]
        a1x = w2 * (j.bx - data[tc.D_EXC] - data[tc.D_EXV] * tau)
        a1y = w2 * (j.by - data[tc.D_EXC + 1] - data[tc.D_EXV + 1] * tau)
        a1z = w2 * (j.bz - data[tc.D_EXC + 2] - data[tc.D_EXV + 2] * tau)
    u_dot = (dx * dvx + dy * dvy + dz * dvz) / U
    u_ddot = ((dvx * dvx + dvy * dvy + dvz * dvz - u_dot * u_dot)
              + dx * (ax - a1x) + dy * (ay - a1y) + dz * (az - a1z)) / U
    if p[tc.P_CONTACT] == contact.HUNT_CROSSLEY:
        return lam, 1.0 + p[tc.P_ALPHA] * u_dot, u_dot, p[tc.P_ALPHA] * u_ddot
    kp, cp = tc.contact_coefficients(t, dx, dy, dz, U, p)
    phi_rate = cp * u_ddot + kp * u_dot
    if p[tc.P_KVAR] != 0.0:           # the stiffness turns with the contact direction
        nx, ny, nz = dx / U, dy / U, dz / U
        dkp, dcp = tc.contact_coefficient_rates(t, nx, ny, nz, (dvx - nx * u_dot) / U, (dvy - ny * u_dot) / U,
                                                (dvz - nz * u_dot) / U, kp, p)
        phi_rate += dkp * lam + dcp * u_dot
    return lam, cp * u_dot + kp * lam, u_dot, phi_rate


@njit
def monitors_phi(p):
    """Whether phi changes the dynamics (a clamp, or the kink of mu |F_c| with the printed law)."""
    law = p[tc.P_CONTACT]
    if law == contact.KELVIN_VOIGT_CLAMPED:
        return True
    if law == contact.HUNT_CROSSLEY:
        return p[tc.P_ALPHA] != 0.0
    return p[tc.P_ROT] != 0.0 and p[tc.P_FRICTION] != friction.NONE


@njit(inline="always")
def contact_on(s_lam, s_phi, p):
    """Mode from the signs: force active in contact unless the law clamps a negative phi."""
    if s_lam < 0.0:
        return False
    return s_phi > 0.0 or p[tc.P_CONTACT] == contact.KELVIN_VOIGT


@njit
def signs_of(t, y, p, lay, data):
    """(s_lambda, s_phi) that the state implies for a joint: S(lambda) of eq. 4 and the force sign."""
    lam, phi, _ = switching(t, y, p, lay, data)
    return (1.0 if lam >= 0.0 else -1.0), (1.0 if phi >= 0.0 else -1.0)


@njit(inline="always")
def held_contact(t, j, p, data, s_phi):
    """(U, n, F_n, mu s_phi F_n) of a held contact at the relative motion j (eq. 1-3, 11): the raw
    normal law, its sign held; all zero when U = 0 (no contact direction)."""
    U = math.sqrt(j.dx * j.dx + j.dy * j.dy + j.dz * j.dz)
    if U == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    inv_u = 1.0 / U
    nx = j.dx * inv_u
    ny = j.dy * inv_u
    nz = j.dz * inv_u
    u_dot = j.dvx * nx + j.dvy * ny + j.dvz * nz
    kp, cp = tc.contact_coefficients(t, j.dx, j.dy, j.dz, U, p)
    fn = raw_normal_force(p[tc.P_CONTACT], U - p[tc.P_DELTA], u_dot, kp, cp, p[tc.P_EXP], p[tc.P_ALPHA])
    return U, nx, ny, nz, fn, data[tc.D_MU] * s_phi * fn


@njit
def joint_rhs_mode(t, y, p, lay, data, s_lam, s_phi, fmode, out):
    """dy/dt of a joint's block (eq. 19/23, as ``truss_cell.joint_rhs``) with its mode held."""
    j = tc.relative_motion(t, y, p, lay, data)
    fx = fy = fz = tx = ty = tz = 0.0
    if contact_on(s_lam, s_phi, p):
        U, nx, ny, nz, fn, mu_fn = held_contact(t, j, p, data, s_phi)
        if U > 0.0:
            fx, fy, fz, tx, ty, tz = tc.joint_wrench(t, fn, mu_fn, U, nx, ny, nz, j, y, p, lay, data, fmode)
    tc.assemble(y, p, lay, j, fx, fy, fz, tx, ty, tz, out)


@njit
def rhs_mode(t, y, P, L, D, modes, out):
    """dy/dt of the reduced truss state (eq. 19/23) with every joint's mode held (``modes``)."""
    for k in range(P.shape[0]):
        joint_rhs_mode(t, y, P[k], L[k], D[k], modes[k, M_SL], modes[k, M_SP], modes[k, M_FMODE], out)
