"""Normal contact with clearance (eq. 1-5) and the physical alternatives to the printed law.

All functions are scalar numba kernels. ``lam`` is the penetration lambda = U - delta (eq. 5),
``lam_dot`` its rate dU/dt (eq. 2c). They return the compressive force magnitude F_n: the force on
the ball is -F_n n (eq. 1), n = d/U the contact direction (eq. 3).
"""
from __future__ import annotations

from ..core.jit import njit

KELVIN_VOIGT = 0          # eq. 1 as printed: F_n = Cp dU/dt + Kp lambda, may be negative (tensile)
KELVIN_VOIGT_CLAMPED = 1  # eq. 1 with F_n >= 0: the damper cannot pull the surfaces together
HUNT_CROSSLEY = 2         # F_n = Kp lambda^n (1 + alpha dlambda/dt), >= 0, continuous at lambda = 0

LAW_CODES = {"kelvin_voigt": KELVIN_VOIGT, "kelvin_voigt_clamped": KELVIN_VOIGT_CLAMPED,
             "hunt_crossley": HUNT_CROSSLEY}


@njit(inline="always")
def normal_force(law, lam, lam_dot, kp, cp, exponent, alpha):
    """F_n of eq. 1 (S(lambda) = 1 is the caller's test). Positive pushes the ball back to the centre."""
    if law == HUNT_CROSSLEY:
        if lam <= 0.0:
            return 0.0
        f = kp * lam ** exponent * (1.0 + alpha * lam_dot)
        return f if f > 0.0 else 0.0
    f = cp * lam_dot + kp * lam
    if law == KELVIN_VOIGT_CLAMPED and f < 0.0:
        return 0.0
    return f


@njit
def contact_potential(law, lam, kp, exponent):
    """Elastic energy stored in the contact spring (zero out of contact)."""
    if lam <= 0.0:
        return 0.0
    if law == HUNT_CROSSLEY:
        return kp * lam ** (exponent + 1.0) / (exponent + 1.0)
    return 0.5 * kp * lam * lam
