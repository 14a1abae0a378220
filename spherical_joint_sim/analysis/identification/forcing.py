"""Forced lines apart from natural modes: what drove the record, and which poles its forcing explains.

A sine-driven response is periodic (a nonlinear one holds the forcing's harmonics too): an ARMA/ARMAX
fit puts stable poles on the forcing frequency w0 and its harmonics k w0, and a harmonic input carries
no power anywhere else, so the fit identifies no natural mode from it. ``forcing_of`` learns the
excitation from the recording's parameters (``excitation.source: harmonic`` at
``excitation.frequency``) or, without them, from the fitted input's Welch spectrum (at least
``NARROW_BAND`` of its power within +-10 % of its peak). ``Forcing.line_of`` names the line a pole
sits on: k w0 for k = 1..``HARMONICS``, or its alias when k w0 lies above the recording's Nyquist
frequency (the samples are taken without an anti-alias filter), within ``LINE_TOL`` w0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NARROW_BAND = 0.8          # share of the power within +-10 % of the peak frequency
HARMONICS = 10             # lines k w0, k = 1..HARMONICS
LINE_TOL = 0.05            # a pole within LINE_TOL w0 of a line is on it


def band_concentration(f: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(share of the power of the Welch PSD p(f) within +-10 % of its peak frequency, the power centroid
    of that band [rad/s], finer than the Welch bins)."""
    if p.size < 3 or not np.any(p[1:] > 0):
        return 0.0, float("nan")
    k = int(np.argmax(p[1:]) + 1)
    near = np.abs(f - f[k]) <= 0.1 * f[k]
    centre = float(np.sum(f[near] * p[near]) / np.sum(p[near]))     # power centroid of the peak
    return float(p[near].sum() / p[1:].sum()), 2 * np.pi * centre


@dataclass(frozen=True)
class Line:
    """A forcing line: harmonic k of w0 at ``frequency`` [rad/s] as sampled (the alias when aliased)."""

    harmonic: int
    frequency: float
    aliased: bool

    def describe(self, w0: float) -> str:
        k = self.harmonic
        name = "the forcing frequency" if k == 1 else f"harmonic {k} ({k} x {w0:.4g} rad/s)"
        if self.aliased:
            name = f"the alias of {name} = {self.harmonic * w0:.4g} rad/s, folded to {self.frequency:.4g} rad/s"
        return name

    def to_dict(self) -> dict:
        return {"harmonic": self.harmonic, "frequency": float(self.frequency), "aliased": self.aliased}


@dataclass(frozen=True)
class Forcing:
    """A narrow-band drive of a record: fundamental ``frequency`` w0 [rad/s]; ``kind`` ``harmonic``
    (the parameters say so) or ``narrow-band`` (the input's spectrum says so); ``evidence`` says how
    it is known; ``sample_interval`` [s] of the recording (where its lines alias)."""

    kind: str
    frequency: float
    evidence: str
    sample_interval: float

    def lines(self) -> list[Line]:
        ws = 2.0 * np.pi / self.sample_interval
        out = []
        for k in range(1, HARMONICS + 1):
            w = k * self.frequency
            folded = abs((w + ws / 2.0) % ws - ws / 2.0)
            out.append(Line(k, float(folded), bool(w > ws / 2.0)))
        return out

    def line_of(self, omega: float) -> Line | None:
        """The nearest line within LINE_TOL w0 of omega [rad/s], or None."""
        near = [(abs(omega - ln.frequency), ln.harmonic, ln) for ln in self.lines()
                if abs(omega - ln.frequency) <= LINE_TOL * self.frequency]
        return min(near)[2] if near else None

    def describe(self) -> str:
        return f"{self.kind} excitation at {self.frequency:.4g} rad/s ({self.evidence})"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "frequency": float(self.frequency), "evidence": self.evidence}


def forcing_of(parameters: dict | None, input_spectrum: tuple | None, sample_interval: float,
               where: str = "the recording's parameters") -> Forcing | None:
    """The record's forcing: from ``parameters`` (a harmonic source with an amplitude and a frequency),
    else, unless they name a random or no source (``arma``, ``none``: nothing periodic, whatever the
    band), from the input's Welch spectrum (f [Hz], PSD) when it is narrow-band (a CSV without
    parameters, a ``topic`` input); None when broadband or unknown. ``where`` names the parameters'
    origin in the evidence."""
    p = parameters or {}
    if p.get("excitation.source") in ("arma", "none"):
        return None
    if p.get("excitation.source") == "harmonic":
        w0, amp = float(p.get("excitation.frequency", 0.0)), float(p.get("excitation.amplitude", 0.0))
        if w0 > 0 and amp > 0:
            return Forcing("harmonic", w0, f"excitation.source: harmonic, excitation.frequency: {w0:g} rad/s, "
                           f"in {where}", sample_interval)
    if input_spectrum is not None:
        share, w = band_concentration(*input_spectrum)
        if share >= NARROW_BAND and np.isfinite(w):
            return Forcing("narrow-band", w, f"the input's spectrum: {share:.0%} of its power within +-10 % of "
                           f"{w:.4g} rad/s", sample_interval)
    return None
