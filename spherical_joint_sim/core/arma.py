"""ARMA random excitation (the paper's random input, eq. 27b) and the project's seed split.

Convention (the usual signal-processing sign, as in ``excitation.arma_ar``/``arma_ma``)::

    x_t = sum_i ar[i] x_{t-i} + e_t + sum_j ma[j] e_{t-j},    e_t ~ N(0, sigma^2)  [m]

``ar[0]`` multiplies x_{t-1}. The generator streams: its filter state survives between
:meth:`ArmaProcess.draw` calls, so ``draw(3)`` then ``draw(5)`` equals ``draw(8)`` for the same
generator seed. The first sample is already stationary: the initial filter state is drawn from its
exact stationary distribution (no burn-in).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["ArmaProcess", "rng_streams", "characteristic_roots", "check_arma_coefficients"]


def rng_streams(seed: int | None) -> tuple[np.random.Generator, np.random.Generator]:
    """``(excitation_rng, friction_rng)`` from ``SeedSequence(seed).spawn(2)``.

    Every consumer (simulation, sweeps, tests) splits a run's seed this way, so a seed means the
    same excitation and the same friction draws (eq. 26) everywhere.
    """
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"excitation.seed must be a non-negative integer or None, got {seed!r}")
    excitation_seq, friction_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(excitation_seq), np.random.default_rng(friction_seq)


def friction_streams(seed: int | None, joints: int) -> list[np.random.Generator]:
    """One random-friction stream per joint (eq. 26): joint 1's is ``rng_streams``' friction stream,
    joint k's (k >= 2) its (k-1)-th child, so a cell and a truss's first joint draw the same numbers
    and no joint's draws depend on how many joints there are."""
    friction_seq = np.random.SeedSequence(seed).spawn(2)[1]
    return [np.random.default_rng(friction_seq)] + [np.random.default_rng(s) for s in friction_seq.spawn(joints - 1)]


def characteristic_roots(ar: Sequence[float]) -> np.ndarray:
    """Roots lambda_k of z^p - ar[0] z^(p-1) - ... - ar[p-1]: the inverses of the lag-polynomial roots."""
    ar = np.asarray(ar, dtype=float)
    if ar.size == 0:
        return np.zeros(0, dtype=complex)
    return np.roots(np.r_[1.0, -ar]).astype(complex)


def _error(message: str) -> Exception:
    """The scene's ParameterError (a ValueError), so CLI and node report it like any parameter."""
    from .parameters import ParameterError
    return ParameterError(message)


def _coefficients(name: str, values) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values if values is not None else [], dtype=object))
    if arr.ndim != 1:
        raise _error(f"{name} must be a flat list of numbers, got shape {arr.shape}")
    try:
        out = arr.astype(float)
    except (TypeError, ValueError):
        raise _error(f"{name} must be a list of numbers, got {list(arr)!r}") from None
    if not np.all(np.isfinite(out)):
        raise _error(f"{name} has a non-finite coefficient: {out.tolist()}")
    return out


def check_arma_coefficients(ar, ma) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(ar, ma)`` arrays; a non-stationary AR part is refused with its offending root."""
    ar = _coefficients("excitation.arma_ar", ar)
    ma = _coefficients("excitation.arma_ma", ma)
    roots = characteristic_roots(ar)
    bad = roots[np.abs(roots) >= 1.0 - 1e-12]
    if bad.size:
        worst = bad[np.argmax(np.abs(bad))]
        raise _error(
            f"excitation.arma_ar={ar.tolist()} is not stationary: characteristic root "
            f"{worst:.6g} has |root| = {abs(worst):.6g} >= 1 (all roots of "
            f"z^p - ar[0] z^(p-1) - ... must lie strictly inside the unit circle)")
    return ar, ma


class ArmaProcess:
    """Stationary Gaussian ARMA(p, q) generator with exact stationary start.

    Parameters
    ----------
    ar, ma : AR coefficients ``excitation.arma_ar`` (x_{t-1} first) and MA coefficients
        ``excitation.arma_ma`` (e_{t-1} first); either may be empty.
    sigma : innovation standard deviation ``excitation.arma_sigma`` [m], >= 0 (0 gives zeros).
    rng : ``numpy.random.Generator``, consumed only by this process.
    """

    def __init__(self, ar: Sequence[float], ma: Sequence[float], sigma: float,
                 rng: np.random.Generator):
        self.ar, self.ma = check_arma_coefficients(ar, ma)
        try:
            sigma = float(sigma)
        except (TypeError, ValueError):
            raise _error(f"excitation.arma_sigma must be a number [m], got {sigma!r}") from None
        if not np.isfinite(sigma) or sigma < 0:
            raise _error(f"excitation.arma_sigma must be finite and >= 0 [m], got {sigma}")
        self.sigma = sigma
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        self.roots = characteristic_roots(self.ar)
        # scipy.signal.lfilter form: a = [1, -ar...], b = [1, ma...]; state of transposed form II.
        self._b = np.r_[1.0, self.ma]
        self._a = np.r_[1.0, -self.ar]
        self._zi = self._stationary_state()

    # -- construction of the exact stationary start -------------------------------------------
    def _stationary_state(self) -> np.ndarray:
        """Draw the lfilter state z from its stationary distribution N(0, P), P = A P A' + s^2 B B'."""
        n = max(self.ar.size, self.ma.size)
        if n == 0:
            return np.zeros(0)
        phi = np.zeros(n)
        phi[: self.ar.size] = self.ar
        theta = np.zeros(n)
        theta[: self.ma.size] = self.ma
        # z[t] = S z[t-1] + phi * y[t] + theta * e[t], y[t] = z_0[t-1] + e[t]
        a_mat = np.eye(n, k=1)
        a_mat[:, 0] += phi
        b_vec = phi + theta
        cov = self._state_covariance(a_mat, b_vec)
        w, v = np.linalg.eigh(0.5 * (cov + cov.T))
        root = v * np.sqrt(np.clip(w, 0.0, None))
        return root @ self._rng.standard_normal(n)

    def _state_covariance(self, a_mat: np.ndarray, b_vec: np.ndarray) -> np.ndarray:
        """P = A P A' + s^2 B B'; ParameterError when it is beyond float64 (``arma_ma: [1e300]``,
        where scipy's solver would raise a ValueError about infs)."""
        from scipy.linalg import solve_discrete_lyapunov   # here: scipy's import is ~0.5 s
        with np.errstate(all="ignore"):
            q = self.sigma ** 2 * np.outer(b_vec, b_vec)
            cov = solve_discrete_lyapunov(a_mat, q) if np.isfinite(q).all() else None
        if cov is None or not np.isfinite(cov).all():
            raise _error(f"excitation.arma_ar = {self.ar.tolist()}, excitation.arma_ma = {self.ma.tolist()}, "
                         f"excitation.arma_sigma = {self.sigma:g}: the ARMA excitation's variance is beyond "
                         "the float range (coefficients too large)")
        return cov

    # -- sampling ------------------------------------------------------------------------------
    def draw(self, n: int) -> np.ndarray:
        """Next ``n`` samples [m] (stream continues across calls)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"draw(n) needs a non-negative integer, got {n!r}")
        e = self.sigma * self._rng.standard_normal(int(n))
        if self._zi.size == 0:
            return e
        if n == 0:
            return e
        from scipy.signal import lfilter
        x, self._zi = lfilter(self._b, self._a, e, zi=self._zi)
        return x

    def __repr__(self) -> str:
        return f"ArmaProcess(ar={self.ar.tolist()}, ma={self.ma.tolist()}, sigma={self.sigma:g})"
