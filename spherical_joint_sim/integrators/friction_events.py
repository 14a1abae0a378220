"""Stick and slip of the exact Coulomb law (``joint.friction_regularization: 0``) as events.

The regularised law turns every slip reversal into a force swing of 2 mu |F_c| within ~v_reg /
(kappa mu |F_c|) (12 us in the default scene); an order-8 method resolves it in ~15 steps and ~7
rejections at the default tolerance, however wide v_reg makes it. The exact law has a true switch
there instead, which the event-driven integrators locate and restart at, as they do contact onset.
The friction mode (``friction.SLIP``, ``STICK``, ``DEPART``) is held over a step in the run's data
(``truss_cell.D_FMODE``); each mode's force is smooth, extended beyond its own switching surface:

* SLIP -> STICK or DEPART when |v_t| falls to STICK_SPEED (stick if the force that keeps the slip
  constant is inside the cone |F| <= mu |F_c|); entering STICK removes the residual slip by an impulse;
* STICK -> DEPART when that force leaves the cone (breakaway);
* DEPART -> SLIP when |v_t| reaches STICK_SPEED, -> STICK when the force re-enters the cone.

Each switching function g is signed so that the held mode has g >= 0. Events are looked for at the
step's end (one more field evaluation per step) and rooted on the cubic Hermite interpolant of
the whole state; a crossing and recrossing inside one step is not seen (the SLIP law's stiffness
near |v_t| = 0 keeps steps short there).
"""
from __future__ import annotations

import math

from ..core.jit import njit
from ..physics import friction
from ..physics import truss_cell as tc
from .events import hermite
from .switched import contact_on, raw_normal_force


@njit
def watches_friction(p):
    """Whether the scene's friction has stick and slip modes."""
    return p[tc.P_ROT] != 0.0 and tc.exact_coulomb(p)


@njit(inline="always")
def _held_contact(t, y, p, data, sl, sp):
    """(j, U, n, F_n, mu F_n) with the contact mode held, as ``switched.rhs_mode`` takes them."""
    j = tc.relative_motion(t, y, p, data)
    U = math.sqrt(j.dx * j.dx + j.dy * j.dy + j.dz * j.dz)
    nx, ny, nz = j.dx / U, j.dy / U, j.dz / U
    u_dot = j.dvx * nx + j.dvy * ny + j.dvz * nz
    kp, cp = tc.contact_coefficients(t, j.dx, j.dy, j.dz, U, p)
    fn = raw_normal_force(p[tc.P_CONTACT], U - p[tc.P_DELTA], u_dot, kp, cp, p[tc.P_EXP], p[tc.P_ALPHA])
    return j, U, nx, ny, nz, fn, data[tc.D_MU] * sp * fn


@njit
def friction_switching(t, y, p, data, sl, sp, mode):
    """(g, next mode): g >= 0 while ``mode`` holds; the mode that follows where g crosses zero."""
    j, U, nx, ny, nz, fn, mu_fn = _held_contact(t, y, p, data, sl, sp)
    vx, vy, vz, fx, fy, fz = tc.slip_and_stick_force(t, y, p, data, j, U, nx, ny, nz, fn)
    vs = friction.STICK_SPEED
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    force = math.sqrt(fx * fx + fy * fy + fz * fz)
    inside = force <= mu_fn
    if mode == friction.SLIP:
        return (speed - vs) / vs, (friction.STICK if inside else friction.DEPART)
    if mu_fn <= 0.0:
        return -1.0, friction.DEPART if mode == friction.STICK else friction.SLIP
    if mode == friction.STICK:
        return (mu_fn - force) / mu_fn, friction.DEPART
    g_speed = (vs - speed) / vs
    g_cone = (force - mu_fn) / mu_fn
    if g_speed <= g_cone:
        return g_speed, friction.SLIP
    return g_cone, friction.STICK


@njit
def slip_step_limit(t, y, p, data, sl, sp):
    """Longest step in SLIP that ends at most half-way from |v_t| = STICK_SPEED to 0 by the slip's
    present deceleration (inf when the slip grows). The SLIP law -mu F_n v_t / |v_t| is singular at
    v_t = 0: a step that overshoots its switch by more reads that singularity and is rejected."""
    j, U, nx, ny, nz, fn, mu_fn = _held_contact(t, y, p, data, sl, sp)
    vx, vy, vz, fx, fy, fz = tc.slip_and_stick_force(t, y, p, data, j, U, nx, ny, nz, fn)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed == 0.0:
        return math.inf
    # d|v_t|/dt = v_t/|v_t| . (g + kappa F_f) = -kappa (v_t/|v_t| . F_s + mu F_n) in SLIP
    rate = -tc.slip_inverse_mass(p) * ((vx * fx + vy * fy + vz * fz) / speed + mu_fn)
    if rate >= 0.0:
        return math.inf
    return (speed - 0.5 * friction.STICK_SPEED) / -rate


@njit
def friction_mode_of(t, y, p, data, sl, sp):
    """The mode the state implies (as ``truss_cell.coulomb_mode_force`` decides it)."""
    if not contact_on(sl, sp, p):
        return friction.SLIP
    j, U, nx, ny, nz, fn, mu_fn = _held_contact(t, y, p, data, sl, sp)
    _, _, _, mode = tc.coulomb_mode_force(t, y, p, data, j, U, nx, ny, nz, fn, mu_fn, friction.AUTO)
    return mode


@njit
def project_to_stick(t, y, p, data, sl, sp):
    """Remove the slip v_t by a tangential impulse P = -v_t / kappa at the contact point: the ball
    takes P (translation P/m, spin R2 n x P / I), a dynamic socket -P. Kinetic energy drops by
    |v_t|^2 / (2 kappa)."""
    j, U, nx, ny, nz, fn, _ = _held_contact(t, y, p, data, sl, sp)
    vx, vy, vz, _, _, _ = tc.slip_and_stick_force(t, y, p, data, j, U, nx, ny, nz, fn)
    k = -1.0 / tc.slip_inverse_mass(p)
    px, py, pz = k * vx, k * vy, k * vz
    nd = int(p[tc.P_ND])
    inv_m = 1.0 / p[tc.P_M]
    y[nd] += px * inv_m
    y[nd + 1] += py * inv_m
    if nd == 3:
        y[5] += pz * inv_m
    w = 2 * nd
    if p[tc.P_DYN] != 0.0:
        inv_m1 = 1.0 / p[tc.P_M1]
        y[3 * nd] -= px * inv_m1
        y[3 * nd + 1] -= py * inv_m1
        if nd == 3:
            y[3 * nd + 2] -= pz * inv_m1
        w = 4 * nd
    r = p[tc.P_R2]
    tx, ty, tz = friction.cross(r * nx, r * ny, r * nz, px, py, pz)
    inv_i = 1.0 / p[tc.P_I]
    if nd == 2:
        y[w] += tz * inv_i
    else:
        y[w] += tx * inv_i
        y[w + 1] += ty * inv_i
        y[w + 2] += tz * inv_i


@njit
def _g_at(theta, t0, h, y0, f0, y1, f1, yint, p, data, sl, sp, mode):
    hermite(theta, h, y0, f0, y1, f1, yint, y0.shape[0])
    return friction_switching(t0 + theta * h, yint, p, data, sl, sp, mode)


@njit
def locate_friction(t0, h, y0, f0, y1, f1, yint, p, data, sl, sp, mode, g0, tol):
    """(theta, next mode, g at the step's end) of the first friction event in (0, 1], theta 2.0
    when none. g0: g at the step's start (>= 0 unless the held mode is already violated)."""
    g1, nxt = friction_switching(t0 + h, y1, p, data, sl, sp, mode)
    if g1 >= 0.0:
        return 2.0, mode, g1
    if g0 < 0.0:                       # violated from the start: switch right there
        _, nxt = friction_switching(t0, y0, p, data, sl, sp, mode)
        return 0.0, nxt, g1
    a, ga, b, gb = 0.0, g0, 1.0, g1
    side = 0
    for _ in range(60):                # Illinois on the interpolant of the whole state
        if b - a <= tol:
            break
        c = (a * gb - b * ga) / (gb - ga) if gb != ga else 0.5 * (a + b)
        if not (a < c < b):
            c = 0.5 * (a + b)
        gc, nc = _g_at(c, t0, h, y0, f0, y1, f1, yint, p, data, sl, sp, mode)
        if gc < 0.0:
            b, gb, nxt = c, gc, nc
            if side == -1:
                ga *= 0.5
            side = -1
        else:
            a, ga = c, gc
            if side == 1:
                gb *= 0.5
            side = 1
    return b, nxt, g1
