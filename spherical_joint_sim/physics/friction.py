"""Friction on the ball at the contact point (eq. 6-13) and the dissipative default law.

Vectors are 3-tuples of floats (numba-friendly). Each law returns the friction force on the ball F_f;
its torque about the ball centre is R2 n x F_f (eq. 13).

* ``PAPER`` (eq. 8-12): F_f = mu |F_c| sigma, sigma = (d x dphi) / |d x dphi|, dphi the relative
  angular velocity (eq. 7). sigma is 0/0 at zero relative spin (perpendicular to n); we regularise
  it: sigma = (d x dphi) / sqrt(|d x dphi|^2 + (U v_reg / R2)^2), i.e. the rotational slip speed
  R2 |dphi x n| is compared with v_reg. Without relative spin the printed law exerts no friction.
  The direction ignores the translational slip, so the law can do positive work.
* ``COULOMB``: F_f = -mu |F_c| v_t / sqrt(|v_t|^2 + v_reg^2), v_t the tangential part of the full slip
  velocity of the ball's contact point against the socket's (translation + rotation of both). Its
  power F_f . v_t <= 0: it never gains energy. Smooth (C-infinity) regularised Coulomb.
* ``COULOMB`` with v_reg below v_s = STICK_SPEED (0: exact, set-valued Coulomb friction): a stick
  state, |F_f| <= mu |F_c|, static and kinetic coefficients equal (the paper's "no sticktion": no
  static excess). Three modes, decided by the state (``truss_cell.coulomb_mode_force``) or held by the
  event-driven integrators: ``SLIP`` (|v_t| >= v_s): the regularised law above (-mu |F_c| v_t / |v_t|
  at v_reg = 0); ``STICK`` (|v_t| < v_s and the force that keeps v_t constant is within the cone):
  that force; ``DEPART`` (|v_t| < v_s, the force outside the cone): mu |F_c| along it, so the slip
  starts along the drive. Entering STICK removes the residual slip by a tangential impulse (it only
  takes kinetic energy out). Where the regularised law would creep at |v_t| <= v_reg, this one sticks.
"""
from __future__ import annotations

import math

from ..core import parameters
from ..core.jit import njit

NONE = 0
PAPER = 1
COULOMB = 2

LAW_CODES = {"none": NONE, "paper": PAPER, "coulomb": COULOMB}

# modes of the exact Coulomb law; AUTO: decide from the state
SLIP, STICK, DEPART, AUTO = 1.0, 0.0, -1.0, 2.0
#: [m/s] v_s: below this slip speed a law with a stick state (v_reg < v_s) sticks or departs. Leaving
#: the slip law there (the impulse that removes the residual slip) moves the contact by at most
#: ~v_s^2 / (2 kappa mu |F_c|), kappa = 1/m + R2^2/I: an estimate of 5e-10 m for the median kappa mu
#: |F_c| = 83 m/s^2 of the default scene's permanent contact (``tools/profile_contact_phase.py
#: --relaxation``); much smaller and the slip law's direction, stiff as |v_t| -> 0 (rate
#: |drive| / |v_t|), limits the step.
STICK_SPEED = parameters.STICK_SPEED


@njit(inline="always")
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(inline="always")
def friction_force(law, mu_fn, radius, U, nx, ny, nz, dvx, dvy, dvz,
                   w2x, w2y, w2z, w1x, w1y, w1z, v_reg):
    """F_f on the ball. mu_fn = mu |F_c|; dv = v_ball - v_socket; w2, w1 ball and socket spins."""
    if law == PAPER:
        # eq. 8, 10, 12: direction of d x dphi, d = U n
        sx, sy, sz = cross(nx, ny, nz, w2x - w1x, w2y - w1y, w2z - w1z)   # n x dphi
        scale = math.sqrt(sx * sx + sy * sy + sz * sz + (v_reg / radius) ** 2)
        if scale == 0.0:
            return 0.0, 0.0, 0.0
        k = mu_fn / scale
        return k * sx, k * sy, k * sz
    if law == COULOMB:
        vx, vy, vz = slip_velocity(radius, U, nx, ny, nz, dvx, dvy, dvz, w2x, w2y, w2z, w1x, w1y, w1z)
        return coulomb_slip_force(mu_fn, vx, vy, vz, v_reg)
    return 0.0, 0.0, 0.0


@njit(inline="always")
def coulomb_slip_force(mu_fn, vx, vy, vz, v_reg):
    """-mu |F_c| v_t / sqrt(|v_t|^2 + v_reg^2): the Coulomb law against the slip v_t (0 at v_t = 0)."""
    scale = math.sqrt(vx * vx + vy * vy + vz * vz + v_reg * v_reg)
    if scale == 0.0:
        return 0.0, 0.0, 0.0
    k = -mu_fn / scale
    return k * vx, k * vy, k * vz


@njit(inline="always")
def slip_velocity(radius, U, nx, ny, nz, dvx, dvy, dvz, w2x, w2y, w2z, w1x, w1y, w1z):
    """v_t: the tangential slip of the ball's material point at r2 + R2 n against the socket's
    there (translation and spin of both; dv = v_ball - v_socket)."""
    bx, by, bz = cross(w2x, w2y, w2z, radius * nx, radius * ny, radius * nz)
    arm = U + radius
    sx, sy, sz = cross(w1x, w1y, w1z, arm * nx, arm * ny, arm * nz)
    vx = dvx + bx - sx
    vy = dvy + by - sy
    vz = dvz + bz - sz
    vn = vx * nx + vy * ny + vz * nz
    return vx - vn * nx, vy - vn * ny, vz - vn * nz
