"""Stick and slip of the Coulomb law with a stick state (``joint.friction_regularization`` below
v_s = ``friction.STICK_SPEED``; 0: exact) as events.

The regularised law turns every slip reversal into a force swing of 2 mu |F_c| within ~v_reg /
(kappa mu |F_c|) (kappa = 1/m + R2^2/I); at a small v_reg that is too fast for an explicit
method. A law with a stick state has a true switch there instead, which the event-driven integrators
locate and restart at, as they do contact onset. The friction mode (``friction.SLIP``, ``STICK``,
``DEPART``) of each joint is held over a step in the integrator's modes (``switched.M_FMODE``); each
mode's force is smooth, extended beyond its own switching surface:

* SLIP -> STICK or DEPART when |v_t| falls to v_s (stick if the force that keeps the slip
  constant is inside the cone |F| <= mu |F_c|, else a reversal through the band);
* STICK -> DEPART when that force leaves the cone (breakaway);
* DEPART -> SLIP when |v_t| reaches v_s, -> STICK when the force re-enters the cone.

Entering STICK, or DEPART from another mode, removes the residual slip by an impulse
(``enter_friction_mode``). The mode is re-derived from the state at the start of every call
(``settle_friction_mode``): between output intervals a sampled excitation's velocity jumps, and the
friction coefficient or the parameters may change. Without friction (mu F_n <= 0) nothing sticks.

Each switching function g is signed so that the held mode has g >= 0. Events are looked for at the
step's end (one more slip evaluation per step) and rooted on the cubic Hermite interpolant of the
joint's block and its neighbours' translational states; a crossing and recrossing inside one step is
not seen. Every function takes one joint's rows (constants, layout, data) and its signs.
"""
from __future__ import annotations

import math

from ..core.jit import njit
from ..physics import friction
from ..physics import truss_cell as tc
from ..physics.layout import L_ANCHOR, L_BASE, L_OFF, L_SIZE, L_W
from .events import hermite, illinois_point, illinois_update
from .switched import M_FMODE, contact_on, held_contact


@njit
def watches_friction(p):
    """Whether the scene's friction has stick and slip modes."""
    return p[tc.P_ROT] != 0.0 and tc.has_stick_state(p)


@njit(inline="always")
def _held_contact(t, y, p, lay, data, sp):
    """(j, U, n, F_n, mu F_n) with the contact mode held (``switched.held_contact``; U = 0: none)."""
    j = tc.relative_motion(t, y, p, lay, data)
    U, nx, ny, nz, fn, mu_fn = held_contact(t, j, p, data, sp)
    return j, U, nx, ny, nz, fn, mu_fn


@njit(inline="always")
def _slip_speed(t, y, p, lay, data):
    """|v_t| at (t, y): what the SLIP mode's margin needs (no normal or stick force); inf at U = 0."""
    j = tc.relative_motion(t, y, p, lay, data)
    U = math.sqrt(j.dx * j.dx + j.dy * j.dy + j.dz * j.dz)
    if U == 0.0:
        return math.inf
    w2x, w2y, w2z = tc.spins(y, p, lay)
    vx, vy, vz = friction.slip_velocity(p[tc.P_R2], U, j.dx / U, j.dy / U, j.dz / U, j.dvx, j.dvy, j.dvz,
                                        w2x, w2y, w2z, p[tc.P_W1], p[tc.P_W1 + 1], p[tc.P_W1 + 2])
    return math.sqrt(vx * vx + vy * vy + vz * vz)


@njit
def friction_margin(t, y, p, lay, data, sl, sp, mode):
    """g >= 0 while ``mode`` holds (``friction_mode_after`` names the mode that follows where g < 0).
    SLIP: (|v_t| - v_s) / v_s, or 1 while there is no friction to stick with (mu F_n <= 0); STICK:
    the cone's margin (mu F_n - |F_s|) / mu F_n; DEPART: the smaller of (v_s - |v_t|) / v_s and the
    cone's excess (|F_s| - mu F_n) / mu F_n; STICK and DEPART: -1 without friction."""
    vs = friction.STICK_SPEED
    if mode == friction.SLIP:                          # the mode held most of the time: cheapest
        g = (_slip_speed(t, y, p, lay, data) - vs) / vs
        if g >= 0.0:
            return g
        return g if _speed_force_cone(t, y, p, lay, data, sp)[2] > 0.0 else 1.0
    speed, force, mu_fn = _speed_force_cone(t, y, p, lay, data, sp)
    if mu_fn <= 0.0:
        return -1.0
    if mode == friction.STICK:
        return (mu_fn - force) / mu_fn
    return min((vs - speed) / vs, (force - mu_fn) / mu_fn)


@njit
def friction_mode_after(t, y, p, lay, data, sl, sp, mode):
    """The mode that follows ``mode`` at (t, y), where its margin has fallen below zero."""
    vs = friction.STICK_SPEED
    speed, force, mu_fn = _speed_force_cone(t, y, p, lay, data, sp)
    if mu_fn <= 0.0:
        return friction.SLIP                           # no friction: nothing sticks
    inside = force <= mu_fn
    if mode == friction.SLIP:
        return friction.STICK if inside else friction.DEPART
    if mode == friction.STICK:
        return friction.DEPART
    if (vs - speed) / vs <= (force - mu_fn) / mu_fn:
        return friction.SLIP
    return friction.STICK


@njit(inline="always")
def _speed_force_cone(t, y, p, lay, data, sp):
    """(|v_t|, |F_s|, mu F_n): slip speed, the force that keeps the slip constant, the cone
    (inf, 0, 0 at U = 0: no contact direction, no friction)."""
    j, U, nx, ny, nz, fn, mu_fn = _held_contact(t, y, p, lay, data, sp)
    if U == 0.0:
        return math.inf, 0.0, 0.0
    vx, vy, vz, fx, fy, fz = tc.slip_and_stick_force(t, y, p, lay, data, j, U, nx, ny, nz, fn)
    return math.sqrt(vx * vx + vy * vy + vz * vz), math.sqrt(fx * fx + fy * fy + fz * fz), mu_fn


@njit
def enter_friction_mode(t, y, p, lay, data, sl, sp, mode, held):
    """Hold ``mode`` from (t, y) on (``held``: the joint's row of the modes). Entering STICK, or DEPART
    from another mode, first removes the residual slip (``project_to_stick``): a slip still moving
    inside the band must not meet a force that no longer opposes it (DEPART's force points along the
    drive), and a stick holds v_t = 0."""
    if mode == friction.STICK or (mode == friction.DEPART and held[M_FMODE] != friction.DEPART):
        project_to_stick(t, y, p, lay, data, sl, sp)
    held[M_FMODE] = mode


@njit
def settle_friction_mode(t, y, p, lay, data, sl, sp, held):
    """Hold the mode the state implies (as ``truss_cell.coulomb_mode_force`` decides it) from (t, y)
    on, entering it as an event would (``enter_friction_mode``)."""
    mode = friction.SLIP
    if contact_on(sl, sp, p):
        j, U, nx, ny, nz, fn, mu_fn = _held_contact(t, y, p, lay, data, sp)
        if U > 0.0 and mu_fn > 0.0:                    # (no friction: nothing sticks)
            _, _, _, mode = tc.coulomb_mode_force(t, y, p, lay, data, j, U, nx, ny, nz, fn, mu_fn,
                                                  friction.AUTO)
    enter_friction_mode(t, y, p, lay, data, sl, sp, mode, held)


@njit
def project_to_stick(t, y, p, lay, data, sl, sp):
    """Remove the slip v_t by a tangential impulse P = -v_t / kappa at the contact point: the ball
    takes P (translation P/m, spin R2 n x P / I), a dynamic socket -P. Kinetic energy drops by
    |v_t|^2 / (2 kappa)."""
    j, U, nx, ny, nz, fn, _ = _held_contact(t, y, p, lay, data, sp)
    if U == 0.0:
        return
    vx, vy, vz, _, _, _ = tc.slip_and_stick_force(t, y, p, lay, data, j, U, nx, ny, nz, fn)
    k = -1.0 / tc.slip_inverse_mass(p)
    px, py, pz = k * vx, k * vy, k * vz
    nd = int(p[tc.P_ND])
    o = lay[L_OFF]
    inv_m = 1.0 / p[tc.P_M]
    y[o + nd] += px * inv_m
    y[o + nd + 1] += py * inv_m
    if nd == 3:
        y[o + 5] += pz * inv_m
    if p[tc.P_DYN] != 0.0:
        inv_m1 = 1.0 / p[tc.P_M1]
        y[o + 3 * nd] -= px * inv_m1
        y[o + 3 * nd + 1] -= py * inv_m1
        if nd == 3:
            y[o + 3 * nd + 2] -= pz * inv_m1
    w = lay[L_W]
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
def interpolate_joint(theta, h, y0, f0, y1, f1, yint, p, lay):
    """The Hermite interpolant of what a joint's friction reads: its block and the translational
    states (position and velocity) of its base and anchor (the previous ball, the next socket)."""
    o = lay[L_OFF]
    hermite(theta, h, y0, f0, y1, f1, yint, o, o + lay[L_SIZE])
    span = 2 * int(p[tc.P_ND])
    for start in (lay[L_BASE], lay[L_ANCHOR]):
        if start >= 0:
            hermite(theta, h, y0, f0, y1, f1, yint, start, start + span)


@njit
def _g_at(theta, t0, h, y0, f0, y1, f1, yint, p, lay, data, sl, sp, mode):
    interpolate_joint(theta, h, y0, f0, y1, f1, yint, p, lay)
    return friction_margin(t0 + theta * h, yint, p, lay, data, sl, sp, mode)


@njit
def locate_friction(t0, h, y0, f0, y1, f1, yint, p, lay, data, sl, sp, mode, g0, tol):
    """(theta, g at the step's end): theta of the first friction event in (0, 1], 2.0 when none.
    g0: g at the step's start (>= 0 unless the held mode is already violated: theta 0)."""
    g1 = friction_margin(t0 + h, y1, p, lay, data, sl, sp, mode)
    if g1 >= 0.0:                      # (a start just short of the last switch's surface, where the
        return 2.0, g1                 # step to it landed, is not a new event)
    if g0 < 0.0:                       # violated from the start: switch right there
        return 0.0, g1
    a, ga, b, gb = 0.0, g0, 1.0, g1
    side = 0
    for _ in range(60):                # Illinois on the interpolant of the whole state
        if b - a <= tol:
            break
        c = illinois_point(a, ga, b, gb)
        gc = _g_at(c, t0, h, y0, f0, y1, f1, yint, p, lay, data, sl, sp, mode)
        a, ga, b, gb, side = illinois_update(a, ga, b, gb, side, c, gc)
    return b, g1
