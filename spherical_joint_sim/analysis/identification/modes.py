"""Modes from the roots of the AR part (paper eq. 28-29).

The transfer function is H(B) = phi12(B)/phi11(B) (eq. 28); the characteristic roots lambda_k of
phi11 (the inverses of statsmodels' lag-polynomial roots) give the natural frequencies and damping
ratios with the impulse invariance relation (eq. 29)::

    omega_k = sqrt(ln(l) ln(conj l)) / dt,   zeta_k = -ln(l conj l) / (2 sqrt(ln(l) ln(conj l)))
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def eq29(lam: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency [rad/s] and damping ratio of discrete poles lambda (eq. 29a, 29b)."""
    lam = np.asarray(lam, dtype=complex)
    prod = np.real(np.log(lam) * np.log(np.conj(lam)))
    root = np.sqrt(prod)
    omega = root / dt
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = -np.log(np.real(lam * np.conj(lam))) / (2.0 * root)
    return omega, zeta


@dataclass(frozen=True)
class Mode:
    """One identified mode: natural frequency [rad/s], damping ratio, discrete pole, evidence, and the
    scatter of frequency and damping over the orders that found it (its uncertainty; NaN from one)."""

    frequency: float                 # omega_n [rad/s] (eq. 29a)
    damping_ratio: float             # zeta (eq. 29b)
    pole: complex = 0j               # lambda_k at the fitted sample interval
    stable_orders: int = 1           # consecutive model orders that found it
    axes: tuple[str, ...] = ()       # which axes / projections found it
    frequency_std: float = float("nan")      # [rad/s] over the stable orders (and axes)
    damping_ratio_std: float = float("nan")

    @property
    def frequency_hz(self) -> float:
        return self.frequency / (2.0 * np.pi)

    def to_dict(self) -> dict:
        return {"frequency": float(self.frequency), "frequency_hz": float(self.frequency_hz),
                "damping_ratio": float(self.damping_ratio), "stable_orders": int(self.stable_orders),
                "axes": list(self.axes), "frequency_std": _number(self.frequency_std),
                "damping_ratio_std": _number(self.damping_ratio_std)}


def _number(x: float) -> float | None:
    """A JSON number: None for NaN."""
    return float(x) if np.isfinite(x) else None


def poles_to_modes(poles: np.ndarray, dt: float, max_damping: float = 0.5,
                   max_frequency: float = np.inf) -> list[tuple[float, float, complex]]:
    """Underdamped (complex, upper half-plane) poles as (omega, zeta, lambda), sorted by omega."""
    poles = np.asarray(poles, dtype=complex)
    out = []
    for lam in poles:
        if lam.imag <= 1e-10 * max(1.0, abs(lam)) or abs(lam) >= 1.0 or abs(lam) == 0.0:
            continue
        omega, zeta = eq29(np.array([lam]), dt)
        omega, zeta = float(omega[0]), float(zeta[0])
        if 0.0 < zeta < max_damping and omega <= max_frequency:
            out.append((omega, zeta, complex(lam)))
    return sorted(out)
